//! Built-in generated motion paths: `stationary`, `slow`, `walk`, `vigorous`.
//!
//! The paper tuned its filter on recorded paths of "both naive users … and experienced users"
//! and warns that "a run in which the target is very still would result in very different tuning
//! from a run in which the target moves very vigorously" (§6.2.2). These four built-in paths span
//! that range without needing a recording. Each is:
//! - **deterministic for a seed** (one `ChaCha8Rng`), any duration, sampled at 1,000 Hz
//!   ([`GENERATED_RATE_HZ`]), times from 0;
//! - **smooth**: built from sums of random sinusoids below 2 Hz, minimum-jerk transitions
//!   (`10τ³ − 15τ⁴ + 6τ⁵`, C2); the walking course, which comes from a
//!   steering law, is passed through the same 2 Hz zero-phase low-pass as recorded paths
//!   ([`super::filter`]), so it is band-limited and C∞ between samples;
//! - **already placed**: poses are `world_from_ball` in the lab, ball z (top lens) along the
//!   head's up axis, standing head height [`STANDING_HEAD_HEIGHT_M`], inside the caller's
//!   usable floor rectangle ([`Room`]) and at least [`super::place::DEFAULT_CEILING_MARGIN_M`]
//!   below the ceiling (else an error says the room is too small or low).
//!
//! The head is modelled as a rigid body turning about a pivot [`NECK_TO_BALL_M`] below the ball
//! (so nodding moves the ball), with orientation `Rz(yaw) · Ry(pitch) · Rx(roll)`; yaw 0 faces +x.
//!
//! | name | what | speed RMS / max (m/s) | turn rate RMS / max (deg/s) |
//! |---|---|---|---|
//! | `stationary` | perfectly still at 1.7 m, top lens up, facing +x | 0 / 0 | 0 / 0 |
//! | `slow` | standing at the room centre, swaying and shifting weight (within ±0.35 m), looking around: yaw within ±60° of a random direction, pitch and roll within ±15° | 0.22–0.24 / 0.53–0.64 | 21–25 / 58–80 |
//! | `walk` | walking round the floor at ≈1 m/s, keeping 0.5 m from its edges, 2 cm head bob at the ≈1.75 Hz step frequency, 2 cm lateral sway, looking around within ±45° | 0.96–0.99 / 1.43–1.45 | 37–39 / 84–104 |
//! | `vigorous` | quick steps at 0.3–1.7 m/s, fast whole-body turns of 60–160° in 0.7–1 s every 1.7–5 s, crouching to a 0.8–1.0 m head height and back (slowing down), jumps of 0.2–0.3 m, looking around within ±60°, pitch ±35° | 0.91–1.00 / 2.35–2.42 | 94–101 / 381–394 |
//!
//! (Figures from [`super::motion_stats`], 120 s, seeds 1–3; see the table in [`super`] for the
//! real recordings beside them.)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::filter::{butterworth_low_pass, Butterworth, DEFAULT_ORDER};
use super::place::DEFAULT_CEILING_MARGIN_M;
use super::Trajectory;
use crate::error::{Error, Result};

/// The built-in path names, for [`generated_path`].
pub const GENERATED_PATH_NAMES: [&str; 4] = ["stationary", "slow", "walk", "vigorous"];

/// Sample rate of the generated paths, Hz (the paper's usual simulator rate, §6.2.2).
pub const GENERATED_RATE_HZ: f64 = 1000.0;

/// Ball-centre height of a standing user, metres. Chosen: the ball rides on top of the head of
/// an adult of about 1.75 m (the paper's users wore it on a head-mounted display).
pub const STANDING_HEAD_HEIGHT_M: f64 = 1.7;

/// Distance from the head's pivot (the top of the neck) up to the ball centre, metres. Chosen:
/// the atlanto-occipital joint sits about 0.1 m below the crown, plus half the ball and its mount.
pub const NECK_TO_BALL_M: f64 = 0.12;

/// Longest generated path held in memory as a [`Trajectory`], seconds. Chosen: an hour at
/// 1 kHz is 3.6 million poses (≈230 MB), well beyond any tuning run; longer requests are
/// refused rather than exhausting memory ([`GeneratedPath`] streams longer ones).
pub const MAX_GENERATED_DURATION_S: f64 = 3600.0;

/// Longest streamed built-in path ([`GeneratedPath`]), seconds. Chosen: a week, beyond any
/// soak run; its restart points take ≈20 MB and the check of the room one pass of ≈10 minutes.
pub const MAX_STREAMED_DURATION_S: f64 = 7.0 * 86_400.0;

/// Smallest floor rectangle side for `walk` and `vigorous`, metres. Chosen: the walker keeps
/// 0.5 m from the edges and turns on a radius of ≈0.7 m, so it needs about 2.5 m to turn round.
pub const MIN_WALK_FLOOR_M: f64 = 2.5;

/// Where a generated path is placed: the lab's usable floor and its ceiling.
#[derive(Debug, Clone, PartialEq)]
pub struct Room {
    /// Where the standing paths stand, metres (normally the ceiling's centre).
    pub centre_xy_m: [f64; 2],
    /// Lower corner of the usable floor rectangle (x, y), metres; the ball stays above it.
    pub floor_min_xy_m: [f64; 2],
    /// Upper corner of the usable floor rectangle, metres.
    pub floor_max_xy_m: [f64; 2],
    /// Height of the ceiling (the LED plane) above the floor, metres.
    pub ceiling_height_m: f64,
}

impl Room {
    /// A room whose floor rectangle is centred on `centre_xy_m` with the given size.
    pub fn centred(centre_xy_m: [f64; 2], size_xy_m: [f64; 2], ceiling_height_m: f64) -> Room {
        Room {
            centre_xy_m,
            floor_min_xy_m: [centre_xy_m[0] - 0.5 * size_xy_m[0], centre_xy_m[1] - 0.5 * size_xy_m[1]],
            floor_max_xy_m: [centre_xy_m[0] + 0.5 * size_xy_m[0], centre_xy_m[1] + 0.5 * size_xy_m[1]],
            ceiling_height_m,
        }
    }

    /// Check the room: finite, a non-empty rectangle containing the centre, a positive ceiling.
    pub fn validate(&self) -> Result<()> {
        let all = [self.centre_xy_m, self.floor_min_xy_m, self.floor_max_xy_m];
        if !all.iter().flatten().all(|x| x.is_finite()) || !self.ceiling_height_m.is_finite() {
            return Err(Error::invalid("room", "all coordinates must be finite"));
        }
        for k in 0..2 {
            if self.floor_min_xy_m[k] >= self.floor_max_xy_m[k] {
                return Err(Error::invalid("room", "floor_min_xy_m must be below floor_max_xy_m on both axes"));
            }
            if !(self.floor_min_xy_m[k]..=self.floor_max_xy_m[k]).contains(&self.centre_xy_m[k]) {
                return Err(Error::invalid("room", "centre_xy_m must lie inside the floor rectangle"));
            }
        }
        if self.ceiling_height_m <= 0.0 {
            return Err(Error::invalid("room", format!("ceiling height {} m must be positive", self.ceiling_height_m)));
        }
        Ok(())
    }

    fn contains_xy(&self, x: f64, y: f64) -> bool {
        (self.floor_min_xy_m[0]..=self.floor_max_xy_m[0]).contains(&x)
            && (self.floor_min_xy_m[1]..=self.floor_max_xy_m[1]).contains(&y)
    }
}

/// A sum of random sinusoids with log-spaced frequencies in a band and amplitudes falling as
/// `f^-1/2` (more slow motion than fast), scaled to a given RMS: a smooth, band-limited random
/// signal.
struct Sines {
    comps: Vec<(f64, f64, f64)>, // amplitude, angular frequency rad/s, phase rad
}

impl Sines {
    fn new(rng: &mut ChaCha8Rng, count: usize, f_lo_hz: f64, f_hi_hz: f64, rms: f64) -> Sines {
        // one frequency per log-spaced stratum of the band (less seed-to-seed spread than
        // independent draws)
        let mut comps: Vec<(f64, f64, f64)> = (0..count)
            .map(|k| {
                let u = (k as f64 + rng.gen::<f64>()) / count as f64;
                let f = f_lo_hz * (f_hi_hz / f_lo_hz).powf(u);
                let a = rng.gen_range(0.5..1.0) / f.sqrt();
                (a, std::f64::consts::TAU * f, rng.gen_range(0.0..std::f64::consts::TAU))
            })
            .collect();
        let power: f64 = comps.iter().map(|c| 0.5 * c.0 * c.0).sum();
        let scale = if power > 0.0 { rms / power.sqrt() } else { 0.0 };
        for c in &mut comps {
            c.0 *= scale;
        }
        Sines { comps }
    }

    fn at(&self, t: f64) -> f64 {
        self.comps.iter().map(|&(a, w, p)| a * (w * t + p).sin()).sum()
    }
}

/// `lim · tanh(x / lim)`: a smooth limit to `(−lim, lim)`, nearly the identity for small `x`.
fn soft_limit(x: f64, lim: f64) -> f64 {
    lim * (x / lim).tanh()
}

/// Minimum-jerk step from 0 to 1 over `τ ∈ [0, 1]` (C2: zero slope and curvature at both ends).
fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// A smooth step event: `amplitude · min_jerk((t − start) / duration)`.
#[derive(Clone, Copy)]
struct Step {
    start_s: f64,
    duration_s: f64,
    amplitude: f64,
}

/// A sequence of [`Step`]s in time order that do not overlap, and the running sums of their
/// amplitudes, so that the sum at a time costs a binary search instead of a pass over every
/// step (a long path has thousands).
struct Steps {
    steps: Vec<Step>,
    /// `done[k]`: the sum of the first `k` amplitudes, added in order from the empty sum.
    done: Vec<f64>,
}

impl Steps {
    fn new(steps: Vec<Step>) -> Steps {
        debug_assert!(steps.windows(2).all(|w| w[0].start_s + w[0].duration_s < w[1].start_s), "steps overlap");
        let mut done = Vec::with_capacity(steps.len() + 1);
        let mut sum: f64 = std::iter::empty::<f64>().sum();
        done.push(sum);
        for s in &steps {
            sum += s.amplitude;
            done.push(sum);
        }
        Steps { steps, done }
    }

    /// `Σ amplitude · min_jerk((t − start) / duration)`: the steps before the last one started
    /// are complete (`min_jerk` is exactly 1 there), those after it not begun (exactly 0), so this
    /// is the same sum, term for term, as adding every step's value in order.
    fn at(&self, t: f64) -> f64 {
        let m = self.steps.partition_point(|s| s.start_s <= t);
        match m.checked_sub(1) {
            None => self.done[0],
            Some(k) => {
                let s = &self.steps[k];
                self.done[k] + s.amplitude * min_jerk((t - s.start_s) / s.duration_s)
            }
        }
    }
}

/// One sample's head state before it becomes a ball pose.
#[derive(Clone, Copy, Default)]
struct Head {
    x: f64,
    y: f64,
    /// Ball-centre height when the head is upright, metres.
    h: f64,
    yaw: f64,
    pitch: f64,
    roll: f64,
}

fn ball_pose(h: &Head) -> Isometry3<f64> {
    let r = UnitQuaternion::from_euler_angles(h.roll, h.pitch, h.yaw);
    let neck = Vector3::new(h.x, h.y, h.h - NECK_TO_BALL_M);
    let p = neck + r * Vector3::new(0.0, 0.0, NECK_TO_BALL_M);
    Isometry3::from_parts(Translation3::from(p), r)
}

/// Generate the built-in path `name` (one of [`GENERATED_PATH_NAMES`]) of `duration_s` seconds
/// (at most [`MAX_GENERATED_DURATION_S`]) at 1,000 Hz for `seed`, placed in `room` (see the
/// module docs), as a whole [`Trajectory`] in memory. [`GeneratedPath`] gives the same poses,
/// bit for bit, for any duration in constant memory.
pub fn generated_path(name: &str, duration_s: f64, seed: u64, room: &Room) -> Result<Trajectory> {
    if !(0.0..=MAX_GENERATED_DURATION_S).contains(&duration_s) {
        return Err(Error::invalid(
            "duration_s",
            format!(
                "{duration_s} s must be between 0 and {MAX_GENERATED_DURATION_S} s for a path held in memory \
                 (a lab streams longer built-in paths, up to {MAX_STREAMED_DURATION_S} s)"
            ),
        ));
    }
    Ok(GeneratedPath::new(name, duration_s, seed, room)?.trajectory())
}

/// Samples per chunk of a [`GeneratedPath`]: what it keeps in memory at once (two chunks of
/// poses, ≈1 MB) and the spacing of its restart points. Any size gives the same poses.
const CHUNK_SAMPLES: usize = 8192;

/// Lab time of sample `k` of a generated path, seconds.
fn sample_time_s(k: usize) -> f64 {
    k as f64 / GENERATED_RATE_HZ
}

/// Standing near the centre, swaying and looking around.
struct Slow {
    sx: Sines,
    sy: Sines,
    sh: Sines,
    syaw: Sines,
    spitch: Sines,
    sroll: Sines,
    yaw0: f64,
    centre_xy_m: [f64; 2],
}

impl Slow {
    fn new(rng: &mut ChaCha8Rng, room: &Room) -> Slow {
        Slow {
            sx: Sines::new(rng, 10, 0.05, 0.8, 0.14),
            sy: Sines::new(rng, 10, 0.05, 0.8, 0.14),
            sh: Sines::new(rng, 5, 0.1, 0.8, 0.015),
            syaw: Sines::new(rng, 10, 0.02, 0.5, 40f64.to_radians()),
            spitch: Sines::new(rng, 6, 0.05, 0.8, 8f64.to_radians()),
            sroll: Sines::new(rng, 6, 0.05, 0.8, 5f64.to_radians()),
            yaw0: rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
            centre_xy_m: room.centre_xy_m,
        }
    }

    fn head(&self, t: f64) -> Head {
        let (cx, cy) = (self.centre_xy_m[0], self.centre_xy_m[1]);
        Head {
            x: cx + soft_limit(self.sx.at(t), 0.35),
            y: cy + soft_limit(self.sy.at(t), 0.35),
            h: STANDING_HEAD_HEIGHT_M + soft_limit(self.sh.at(t), 0.04),
            yaw: self.yaw0 + soft_limit(self.syaw.at(t), 60f64.to_radians()),
            pitch: soft_limit(self.spitch.at(t), 15f64.to_radians()),
            roll: soft_limit(self.sroll.at(t), 15f64.to_radians()),
        }
    }
}

/// From a crouch's start to the start of its rise: (start, down, hold, up, depth).
type Crouch = (f64, f64, f64, f64, f64);
/// A jump: (start, stroke duration, height).
type Jump = (f64, f64, f64);

const JUMP_TAKEOFF_S: f64 = 0.35; // from the start of the dip to the start of the rise
const WALK_MARGIN_M: f64 = 0.5; // kept from the floor's edges by the steering
const WALK_LOOKAHEAD_M: f64 = 1.5;
const WALK_STEER_MAX_RAD_S: f64 = 1.5; // at 1 m/s a turn radius of ≈0.7 m

/// Walking round the floor (`vigorous = false`) or moving vigorously: quick steps, fast turns,
/// crouches and jumps (`vigorous = true`). The course is a steered walker (heading ψ, travel
/// direction ψ + turns(t)) integrated at 1 kHz, then low-passed at 2 Hz (zero phase); the head
/// rides on top of it.
struct Walking {
    vigorous: bool,
    v_mean: f64,
    v_swing: f64,
    sv: Sines,
    swander: Sines,
    /// Fast turns, added to the direction of travel.
    turns: Steps,
    /// Crouches, which follow one another without overlap.
    vertical: Vec<Crouch>,
    jumps: Vec<Jump>,
    lo: [f64; 2],
    hi: [f64; 2],
    centre: [f64; 2],
    /// The walker's state at the first sample: x, y, ψ.
    start: [f64; 3],
    slook: Sines,
    spitch: Sines,
    sroll: Sines,
    look_yaw_lim: f64,
    pitch_lim: f64,
    roll_lim: f64,
    step_phase0: f64,
    /// The 2 Hz low-pass of the course.
    lp: Butterworth,
}

impl Walking {
    /// Everything drawn from the seed, in the order the path has always drawn it.
    fn new(rng: &mut ChaCha8Rng, room: &Room, vigorous: bool, duration: f64) -> Result<Walking> {
        let size = [room.floor_max_xy_m[0] - room.floor_min_xy_m[0], room.floor_max_xy_m[1] - room.floor_min_xy_m[1]];
        if size[0] < MIN_WALK_FLOOR_M || size[1] < MIN_WALK_FLOOR_M {
            return Err(Error::invalid(
                "room",
                format!(
                    "the floor rectangle {:.2} m × {:.2} m is too small to walk in; it needs at least {MIN_WALK_FLOOR_M} m each way",
                    size[0], size[1]
                ),
            ));
        }
        // walking speed and wandering of the course
        let (v_mean, v_swing, v_rms, v_band, wander_rms) = if vigorous {
            (1.05, 0.6, 0.4, (0.1, 1.0), 40f64.to_radians())
        } else {
            (1.2, 0.25, 0.12, (0.03, 0.3), 25f64.to_radians())
        };
        let sv = Sines::new(rng, 8, v_band.0, v_band.1, v_rms);
        let swander = Sines::new(rng, 8, 0.05, 0.5, wander_rms);

        // vigorous events: fast turns (added to the direction of travel), crouches and jumps
        let mut turn_list: Vec<Step> = Vec::new();
        let mut vertical: Vec<Crouch> = Vec::new();
        let mut jumps: Vec<Jump> = Vec::new();
        if vigorous {
            let mut s = rng.gen_range(0.5..2.0);
            while s < duration {
                let d = rng.gen_range(0.7..1.0);
                let a = rng.gen_range(60f64..160.0).to_radians() * if rng.gen::<bool>() { 1.0 } else { -1.0 };
                turn_list.push(Step { start_s: s, duration_s: d, amplitude: a });
                s += d + rng.gen_range(1.0..4.0);
            }
            let mut s = rng.gen_range(1.0..3.0);
            while s < duration {
                if rng.gen::<bool>() {
                    let depth = STANDING_HEAD_HEIGHT_M - rng.gen_range(0.82..1.0);
                    let (down, hold, up) = (rng.gen_range(0.8..1.2), rng.gen_range(0.3..2.0), rng.gen_range(0.7..1.1));
                    vertical.push((s, down, hold, up, depth));
                    s += down + hold + up;
                } else {
                    let up = rng.gen_range(0.4..0.5);
                    jumps.push((s, up, rng.gen_range(0.2..0.3)));
                    s += JUMP_TAKEOFF_S + 2.0 * up;
                }
                s += rng.gen_range(1.0..4.0);
            }
        }
        let margin = WALK_MARGIN_M;
        let lo = [room.floor_min_xy_m[0] + margin, room.floor_min_xy_m[1] + margin];
        let hi = [room.floor_max_xy_m[0] - margin, room.floor_max_xy_m[1] - margin];
        let centre = [0.5 * (room.floor_min_xy_m[0] + room.floor_max_xy_m[0]), 0.5 * (room.floor_min_xy_m[1] + room.floor_max_xy_m[1])];
        let psi = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let lp = butterworth_low_pass(DEFAULT_ORDER, 2.0, GENERATED_RATE_HZ)?;
        // the head on top of the course: bob and sway with the steps, looking around
        let (look_yaw_lim, look_yaw_rms, look_band_hi) =
            if vigorous { (60f64.to_radians(), 25f64.to_radians(), 1.2) } else { (45f64.to_radians(), 20f64.to_radians(), 0.6) };
        let slook = Sines::new(rng, 8, 0.05, look_band_hi, look_yaw_rms);
        let spitch = Sines::new(rng, 6, 0.1, if vigorous { 1.5 } else { 1.0 }, if vigorous { 10f64 } else { 4.0 }.to_radians());
        let sroll = Sines::new(rng, 6, 0.1, 1.0, if vigorous { 6f64 } else { 3.0 }.to_radians());
        let step_phase0 = rng.gen_range(0.0..std::f64::consts::TAU);
        Ok(Walking {
            vigorous,
            v_mean,
            v_swing,
            sv,
            swander,
            turns: Steps::new(turn_list),
            vertical,
            jumps,
            lo,
            hi,
            centre,
            start: [room.centre_xy_m[0], room.centre_xy_m[1], psi],
            slook,
            spitch,
            sroll,
            look_yaw_lim,
            pitch_lim: if vigorous { 35f64 } else { 15.0 }.to_radians(),
            roll_lim: if vigorous { 20f64 } else { 10.0 }.to_radians(),
            step_phase0,
            lp,
        })
    }

    /// Crouch offset (≤ 0) at time t: the crouches follow one another without overlap, so only
    /// the last one begun can be under way.
    fn crouch(&self, t: f64) -> f64 {
        let mut z = 0.0;
        let m = self.vertical.partition_point(|v| v.0 <= t);
        if let Some(&(s, down, hold, up, depth)) = m.checked_sub(1).map(|k| &self.vertical[k]) {
            if t <= s + down + hold + up {
                z -= depth * (min_jerk((t - s) / down) - min_jerk((t - s - down - hold) / up));
            }
        }
        z
    }

    /// A jump: a 6 cm dip (two 0.25 s minimum-jerk strokes), then up by h and down again, each
    /// stroke `up` seconds: the head's path as a 2 Hz low-pass leaves it (a free flight's
    /// corners at take-off and landing are above 2 Hz). Only the last jump begun can be under
    /// way: the others add exactly 0.
    fn jump(&self, t: f64) -> f64 {
        let m = self.jumps.partition_point(|j| j.0 <= t);
        self.jumps[m.saturating_sub(1)..m]
            .iter()
            .map(|&(s, up, h)| {
                let dip = -0.06 * (min_jerk((t - s) / 0.25) - min_jerk((t - s - 0.25) / 0.25));
                let t1 = s + JUMP_TAKEOFF_S;
                dip + h * (min_jerk((t - t1) / up) - min_jerk((t - t1 - up) / up))
            })
            .sum()
    }

    fn speed(&self, t: f64) -> f64 {
        let v = self.v_mean + soft_limit(self.sv.at(t), self.v_swing);
        // crouching slows the feet down to 30 %
        if self.vigorous {
            v * (1.0 - 0.7 * (-self.crouch(t) / 0.9).min(1.0))
        } else {
            v
        }
    }

    fn outside(&self, x: f64, y: f64) -> f64 {
        let dx = (self.lo[0] - x).max(x - self.hi[0]).max(0.0);
        let dy = (self.lo[1] - y).max(y - self.hi[1]).max(0.0);
        dx.hypot(dy)
    }

    /// The course's sample at time `tk` (x, y, ψ from `state`), and the walker one step on.
    fn course_step(&self, state: &mut [f64; 3], tk: f64) -> [f64; 3] {
        let dt = 1.0 / GENERATED_RATE_HZ;
        let [x, y, psi] = *state;
        let travel = psi + self.turns.at(tk);
        let (c, s) = (travel.cos(), travel.sin());
        let ahead = self.outside(x + WALK_LOOKAHEAD_M * c, y + WALK_LOOKAHEAD_M * s).max(2.0 * self.outside(x, y));
        let w = (ahead / 0.5).min(1.0);
        let to_centre = (self.centre[1] - y).atan2(self.centre[0] - x);
        let delta = (to_centre - travel + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let omega = (1.0 - w) * self.swander.at(tk) + w * WALK_STEER_MAX_RAD_S * (0.5 * delta).sin();
        // near an edge, slow down the more the travel points away from the centre
        let v = self.speed(tk) * (1.0 - 0.9 * w * (0.5 - 0.5 * delta.cos()) - 0.3 * w);
        *state = [x + v * c * dt, y + v * s * dt, psi + omega * dt];
        [x, y, psi]
    }

    /// The head at time `tk` on the low-passed course sample `course` (x, y, ψ); `step_phase`
    /// advances one sample.
    fn head(&self, tk: f64, course: [f64; 3], step_phase: &mut f64) -> Head {
        let dt = 1.0 / GENERATED_RATE_HZ;
        let v = self.speed(tk);
        // step frequency ≈1.75 Hz at 1 m/s (human cadence), smoothly kept within 1.2–1.9 Hz,
        // under 2 Hz
        let f_step = 1.55 + soft_limit(0.2 + 0.25 * (v - 1.0), 0.35);
        let travel = course[2] + self.turns.at(tk);
        // bob and sway fade when slow (smoothly: a kink here would be a kink in the velocity)
        let gait = (v / 0.6).tanh();
        let phase = *step_phase;
        let sway = 0.02 * gait * (0.5 * phase).sin();
        let crouch_z = self.crouch(tk);
        let head = Head {
            x: course[0] - sway * travel.sin(),
            y: course[1] + sway * travel.cos(),
            h: STANDING_HEAD_HEIGHT_M - 0.01 + 0.02 * gait * phase.cos() + crouch_z + self.jump(tk),
            yaw: travel + soft_limit(self.slook.at(tk), self.look_yaw_lim),
            pitch: soft_limit(5f64.to_radians() + self.spitch.at(tk), self.pitch_lim) + 1.5f64.to_radians() * gait * phase.sin()
                + 15f64.to_radians() * (-crouch_z / 0.9),
            roll: soft_limit(self.sroll.at(tk), self.roll_lim) + 2f64.to_radians() * gait * (0.5 * phase).sin(),
        };
        *step_phase += std::f64::consts::TAU * f_step * dt;
        head
    }
}

/// What a built-in path draws from its seed before its first sample.
enum Kind {
    Stationary(Isometry3<f64>),
    Slow(Slow),
    Walking(Walking),
}

/// Where a pass over a path can start: what is known at the first sample of a chunk.
#[derive(Clone, Default)]
struct Checkpoint {
    /// The walker (x, y, ψ) before its sample at the chunk's start.
    walker: [f64; 3],
    /// The forward low-pass of each course channel, having taken the reflection padding in
    /// front of the path and every sample before the chunk.
    forward: [Vec<[f64; 2]>; 3],
    /// The backward low-pass of each course channel, having taken (from the path's far end,
    /// padding included) every sample after the chunk: what the whole-path filter holds there.
    backward: [Vec<[f64; 2]>; 3],
    step_phase: f64,
    /// The last orientation before the chunk (quaternion signs are made continuous).
    q_prev: Option<UnitQuaternion<f64>>,
}

/// What every pass over one path shares.
struct Shared {
    name: &'static str,
    /// Samples per chunk ([`CHUNK_SAMPLES`]; any size gives the same poses).
    chunk: usize,
    /// Number of samples.
    n: usize,
    kind: Kind,
    /// One per chunk.
    checkpoints: Vec<Checkpoint>,
}

impl Shared {
    fn span(&self, j: usize) -> std::ops::Range<usize> {
        j * self.chunk..((j + 1) * self.chunk).min(self.n)
    }

    /// Chunk `j`'s poses, from its checkpoint alone, and the step phase after it.
    fn make_chunk(&self, j: usize) -> (Vec<Isometry3<f64>>, f64) {
        let span = self.span(j);
        let cp = &self.checkpoints[j];
        let mut step_phase = 0.0;
        let mut poses: Vec<Isometry3<f64>> = match &self.kind {
            Kind::Stationary(p) => return (vec![*p; span.len()], 0.0),
            Kind::Slow(sl) => span.map(|k| ball_pose(&sl.head(sample_time_s(k)))).collect(),
            Kind::Walking(w) => {
                // a one-sample path is not filtered (it has no filter states)
                let mut course = w.forward_chunk(cp, span.clone()).0;
                if self.n >= 2 {
                    let mut back = cp.backward.clone();
                    for y in course.iter_mut().rev() {
                        for c in 0..3 {
                            y[c] = w.lp.step(&mut back[c], y[c]);
                        }
                    }
                }
                let mut phase = cp.step_phase;
                let poses = span.zip(course).map(|(k, c)| ball_pose(&w.head(sample_time_s(k), c, &mut phase))).collect();
                step_phase = phase;
                poses
            }
        };
        // quaternion signs continuous across the whole path
        let mut prev = cp.q_prev;
        for p in &mut poses {
            if let Some(q) = prev {
                if q.coords.dot(&p.rotation.coords) < 0.0 {
                    p.rotation = UnitQuaternion::new_unchecked(-p.rotation.into_inner());
                }
            }
            prev = Some(p.rotation);
        }
        (poses, step_phase)
    }
}

impl Walking {
    /// The course samples `span` through the forward low-pass, from checkpoint `cp` (which
    /// stands at `span.start`), and the walker and filter states after them.
    fn forward_chunk(&self, cp: &Checkpoint, span: std::ops::Range<usize>) -> (Vec<[f64; 3]>, [f64; 3], [Vec<[f64; 2]>; 3]) {
        let (mut walker, mut forward) = (cp.walker, cp.forward.clone());
        let out = span
            .map(|k| {
                let raw = self.course_step(&mut walker, sample_time_s(k));
                if forward[0].is_empty() {
                    return raw; // a one-sample path is not filtered
                }
                [self.lp.step(&mut forward[0], raw[0]), self.lp.step(&mut forward[1], raw[1]), self.lp.step(&mut forward[2], raw[2])]
            })
            .collect();
        (out, walker, forward)
    }
}

/// The chunks a path's reader holds: the last one it read and the one before.
struct Cursor {
    /// Chunk held in `cur` (`usize::MAX`: none yet).
    chunk: usize,
    cur: Vec<Isometry3<f64>>,
    /// Chunk `chunk - 1`, or empty.
    prev: Vec<Isometry3<f64>>,
}

impl Cursor {
    fn new() -> Cursor {
        Cursor { chunk: usize::MAX, cur: Vec::new(), prev: Vec::new() }
    }

    /// Sample `k`, making the chunk it lies in when it is not held.
    fn sample(&mut self, sh: &Shared, k: usize) -> Isometry3<f64> {
        let j = k / sh.chunk;
        let s = j * sh.chunk;
        if j == self.chunk {
            return self.cur[k - s];
        }
        if j + 1 == self.chunk && !self.prev.is_empty() {
            return self.prev[k - s];
        }
        let next = sh.make_chunk(j).0;
        self.prev = if self.chunk.wrapping_add(1) == j { std::mem::replace(&mut self.cur, next) } else {
            self.cur = next;
            Vec::new()
        };
        self.chunk = j;
        self.cur[k - s]
    }
}

/// A walker's restart points (`checkpoints`, one per chunk of `chunk` samples; the first
/// holds the walker's start): the walker and the forward low-pass at each chunk's start, in
/// one pass forward, and the backward low-pass at each chunk's end, in one pass back over the
/// chunks (each made again from its forward state). The filters take exactly the samples, in
/// exactly the order, of [`super::filter::filtfilt`] over the whole course, point-reflection
/// padding at both ends included, so every chunk made from its restart point is the whole-path
/// filter's, bit for bit.
fn walker_checkpoints(w: &Walking, n: usize, chunk: usize, checkpoints: &mut [Checkpoint]) {
    let pad = w.lp.pad_len().min(n - 1);
    // the forward pass begins on the point reflection about the first sample,
    // 2 x[0] − x[k] for k = pad … 1
    let mut walker = w.start;
    let head: Vec<[f64; 3]> = (0..=pad).map(|k| w.course_step(&mut walker, sample_time_s(k))).collect();
    let front = |k: usize, c: usize| 2.0 * head[0][c] - head[k][c];
    let mut forward: [Vec<[f64; 2]>; 3] = std::array::from_fn(|c| {
        let mut z = w.lp.rest_state(front(pad, c));
        for k in (1..=pad).rev() {
            w.lp.step(&mut z, front(k, c));
        }
        z
    });
    // forward over the path: each chunk's starting states, and the last pad + 1 samples
    let mut walker = w.start;
    let mut tail = Vec::with_capacity(pad + 1);
    for k in 0..n {
        if k % chunk == 0 {
            let cp = &mut checkpoints[k / chunk];
            cp.walker = walker;
            cp.forward = forward.clone();
        }
        let raw = w.course_step(&mut walker, sample_time_s(k));
        if k + 1 + pad >= n {
            tail.push(raw);
        }
        for c in 0..3 {
            w.lp.step(&mut forward[c], raw[c]);
        }
    }
    // the padding after the end, 2 x[n−1] − x[n−1−k] for k = 1 … pad, forward then back
    let end: Vec<[f64; 3]> = (1..=pad)
        .map(|k| std::array::from_fn(|c| w.lp.step(&mut forward[c], 2.0 * tail[pad][c] - tail[pad - k][c])))
        .collect();
    let last = end.last().copied().unwrap_or([0.0; 3]);
    let mut backward: [Vec<[f64; 2]>; 3] = std::array::from_fn(|c| w.lp.rest_state(last[c]));
    for y in end.iter().rev() {
        for c in 0..3 {
            w.lp.step(&mut backward[c], y[c]);
        }
    }
    // back over the chunks
    for j in (0..checkpoints.len()).rev() {
        checkpoints[j].backward = backward.clone();
        let span = j * chunk..((j + 1) * chunk).min(n);
        for y in w.forward_chunk(&checkpoints[j], span).0.iter().rev() {
            for c in 0..3 {
                w.lp.step(&mut backward[c], y[c]);
            }
        }
    }
}

/// A built-in path made as it is read: the same poses as [`generated_path`], bit for bit, in
/// constant memory for any duration up to [`MAX_STREAMED_DURATION_S`] (a day's path at 1 kHz
/// is 86 million poses, 5.5 GB in a [`Trajectory`]). It holds two chunks of poses and, per
/// chunk of [`CHUNK_SAMPLES`], a restart point (≈300 bytes); reading in time order costs one
/// pass, and a read further back restarts at the nearest restart point. Making one checks the
/// whole path against the room (one pass), so a path that leaves it is refused before any
/// simulation starts.
pub struct GeneratedPath {
    shared: std::sync::Arc<Shared>,
    cursor: std::sync::Mutex<Cursor>,
}

impl Clone for GeneratedPath {
    fn clone(&self) -> Self {
        GeneratedPath { shared: self.shared.clone(), cursor: std::sync::Mutex::new(Cursor::new()) }
    }
}

impl std::fmt::Debug for GeneratedPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GeneratedPath({:?}, {} samples)", self.shared.name, self.shared.n)
    }
}

impl GeneratedPath {
    /// The built-in path `name` (one of [`GENERATED_PATH_NAMES`]) of `duration_s` seconds at
    /// 1,000 Hz for `seed`, placed in `room`; an error when the room is too small or low for it
    /// (checked over the whole path).
    pub fn new(name: &str, duration_s: f64, seed: u64, room: &Room) -> Result<GeneratedPath> {
        Self::build(name, duration_s, seed, room, CHUNK_SAMPLES)
    }

    fn build(name: &str, duration_s: f64, seed: u64, room: &Room, chunk: usize) -> Result<GeneratedPath> {
        room.validate()?;
        if !(0.0..=MAX_STREAMED_DURATION_S).contains(&duration_s) {
            return Err(Error::invalid("duration_s", format!("{duration_s} s must be between 0 and {MAX_STREAMED_DURATION_S} s")));
        }
        let n = (duration_s * GENERATED_RATE_HZ + 1e-6).floor() as usize + 1;
        let Some(&name) = GENERATED_PATH_NAMES.iter().find(|&&g| g == name) else {
            return Err(Error::invalid(
                "path name",
                format!("unknown generated path {name:?}; the built-in paths are {}", GENERATED_PATH_NAMES.join(", ")),
            ));
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let kind = match name {
            "stationary" => Kind::Stationary(Isometry3::from_parts(
                Translation3::new(room.centre_xy_m[0], room.centre_xy_m[1], STANDING_HEAD_HEIGHT_M),
                UnitQuaternion::identity(),
            )),
            "slow" => Kind::Slow(Slow::new(&mut rng, room)),
            _ => Kind::Walking(Walking::new(&mut rng, room, name == "vigorous", sample_time_s(n - 1))?),
        };
        let mut sh = Shared { name, chunk, n, kind, checkpoints: Vec::new() };
        let chunks = n.div_ceil(chunk);
        sh.checkpoints = vec![Checkpoint::default(); chunks];
        if let Kind::Walking(w) = &sh.kind {
            let first = &mut sh.checkpoints[0];
            first.walker = w.start;
            first.step_phase = w.step_phase0;
            if n >= 2 {
                walker_checkpoints(w, n, chunk, &mut sh.checkpoints);
            }
        }
        // the poses, once: each chunk's step phase and last orientation for the next, and the
        // room's checks
        let (mut top_m, mut first_outside) = (f64::NEG_INFINITY, None);
        for j in 0..chunks {
            let (poses, step_phase) = sh.make_chunk(j);
            for p in &poses {
                let v = p.translation.vector;
                top_m = top_m.max(v.z);
                if first_outside.is_none() && !room.contains_xy(v.x, v.y) {
                    first_outside = Some(v);
                }
            }
            if j + 1 < chunks {
                let next = &mut sh.checkpoints[j + 1];
                next.step_phase = step_phase;
                next.q_prev = poses.last().map(|p| p.rotation);
            }
        }
        let limit = room.ceiling_height_m - DEFAULT_CEILING_MARGIN_M;
        if top_m > limit {
            return Err(Error::invalid(
                "room",
                format!(
                    "the ceiling at {} m is too low for the {name:?} path, which reaches {top_m:.2} m and must stay \
                     {DEFAULT_CEILING_MARGIN_M} m below it",
                    room.ceiling_height_m
                ),
            ));
        }
        if let Some(v) = first_outside {
            return Err(Error::invalid(
                "room",
                format!("the floor rectangle is too small for the {name:?} path: it reached ({:.2}, {:.2}) m", v.x, v.y),
            ));
        }
        Ok(GeneratedPath { shared: std::sync::Arc::new(sh), cursor: std::sync::Mutex::new(Cursor::new()) })
    }

    /// [`GeneratedPath::new`] in chunks of `chunk` samples (any size gives the same poses).
    #[cfg(test)]
    fn with_chunk(name: &str, duration_s: f64, seed: u64, room: &Room, chunk: usize) -> Result<GeneratedPath> {
        Self::build(name, duration_s, seed, room, chunk)
    }

    /// The path's name.
    pub fn name(&self) -> &'static str {
        self.shared.name
    }

    /// Number of samples (one per millisecond, both ends included).
    pub fn len(&self) -> usize {
        self.shared.n
    }

    /// Always false: a path has at least its first sample.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Duration, seconds (the last sample's time; the first is at 0).
    pub fn duration_s(&self) -> f64 {
        sample_time_s(self.shared.n - 1)
    }

    /// Sample `k` (clamped to the last).
    pub fn sample(&self, k: usize) -> Isometry3<f64> {
        let k = k.min(self.shared.n - 1);
        self.cursor.lock().unwrap_or_else(|e| e.into_inner()).sample(&self.shared, k)
    }

    /// The pose at time `t_s`, exactly as [`Trajectory::pose_at`] gives it on the same samples:
    /// linear in position, slerp in orientation between the neighbouring samples, clamped
    /// outside the path's span.
    pub fn pose_at(&self, t_s: f64) -> Isometry3<f64> {
        let n = self.shared.n;
        if t_s.is_nan() || t_s <= 0.0 {
            return self.sample(0);
        }
        if t_s >= sample_time_s(n - 1) {
            return self.sample(n - 1);
        }
        // i: the first sample later than t_s (Trajectory::pose_at's partition point)
        let mut i = ((t_s * GENERATED_RATE_HZ) as usize).clamp(1, n - 1);
        while i > 1 && sample_time_s(i - 1) > t_s {
            i -= 1;
        }
        while sample_time_s(i) <= t_s {
            i += 1;
        }
        let (ta, tb) = (sample_time_s(i - 1), sample_time_s(i));
        let mut cursor = self.cursor.lock().unwrap_or_else(|e| e.into_inner());
        let a = cursor.sample(&self.shared, i - 1);
        let b = cursor.sample(&self.shared, i);
        let f = (t_s - ta) / (tb - ta);
        let p = a.translation.vector.lerp(&b.translation.vector, f);
        let q: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
        Isometry3::from_parts(Translation3::from(p), q)
    }

    /// Samples `range` as a [`Trajectory`] (times from the path's start).
    pub fn slice(&self, range: std::ops::Range<usize>) -> Trajectory {
        let range = range.start.min(self.shared.n)..range.end.min(self.shared.n);
        let mut cursor = Cursor::new();
        Trajectory { t_s: range.clone().map(sample_time_s).collect(), poses: range.map(|k| cursor.sample(&self.shared, k)).collect() }
    }

    /// The whole path in memory.
    pub fn trajectory(&self) -> Trajectory {
        self.slice(0..self.shared.n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::motion_stats;

    fn lab() -> Room {
        Room::centred([3.0, 4.0], [5.0, 8.0], 2.9)
    }

    #[test]
    fn deterministic_for_a_seed_and_different_across_seeds() {
        for name in GENERATED_PATH_NAMES {
            let a = generated_path(name, 5.0, 7, &lab()).unwrap();
            let b = generated_path(name, 5.0, 7, &lab()).unwrap();
            assert_eq!(a, b, "{name}");
            assert_eq!(a.len(), 5001);
            assert_eq!(a.t_s[1], 0.001);
            let c = generated_path(name, 5.0, 8, &lab()).unwrap();
            assert_eq!(a == c, name == "stationary", "{name}");
        }
    }

    /// The running-sum lookup gives the sum over every step exactly (bit for bit), before,
    /// during, between and after the steps.
    #[test]
    fn steps_at_is_the_sum_over_every_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut list = Vec::new();
        let mut s = 0.3;
        while s < 200.0 {
            let d = rng.gen_range(0.7..1.0);
            list.push(Step { start_s: s, duration_s: d, amplitude: rng.gen_range(-3.0..3.0) });
            s += d + rng.gen_range(1.0..4.0);
        }
        let naive = |t: f64| -> f64 { list.iter().map(|s| s.amplitude * min_jerk((t - s.start_s) / s.duration_s)).sum() };
        let steps = Steps::new(list.clone());
        for k in 0..=210_000 {
            let t = k as f64 * 1e-3;
            assert_eq!(steps.at(t), naive(t), "t = {t}");
        }
    }

    /// The whole path the plain way: the course sample by sample, each channel through the
    /// library's whole-signal `filtfilt`, the head on it, quaternion signs made continuous.
    fn whole_path_reference(name: &str, duration_s: f64, seed: u64, room: &Room) -> Trajectory {
        use crate::motion::filter::filtfilt;
        let path = GeneratedPath::with_chunk(name, duration_s, seed, room, usize::MAX).unwrap();
        let n = path.len();
        let t: Vec<f64> = (0..n).map(sample_time_s).collect();
        let poses: Vec<Isometry3<f64>> = match &path.shared.kind {
            Kind::Stationary(p) => vec![*p; n],
            Kind::Slow(sl) => t.iter().map(|&t| ball_pose(&sl.head(t))).collect(),
            Kind::Walking(w) => {
                let mut walker = w.start;
                let raw: Vec<[f64; 3]> = t.iter().map(|&t| w.course_step(&mut walker, t)).collect();
                let f: Vec<Vec<f64>> = (0..3).map(|c| filtfilt(&w.lp, &raw.iter().map(|r| r[c]).collect::<Vec<_>>())).collect();
                let mut phase = w.step_phase0;
                (0..n).map(|k| ball_pose(&w.head(t[k], [f[0][k], f[1][k], f[2][k]], &mut phase))).collect()
            }
        };
        let mut traj = Trajectory { t_s: t, poses };
        if name != "stationary" {
            traj.make_quaternions_continuous();
        }
        traj
    }

    /// Made a chunk at a time from restart points, in chunks of any size, a path is the
    /// whole-path computation bit for bit (the low-pass's states at the chunk boundaries are
    /// those of one pass over everything, end padding included).
    #[test]
    fn chunked_generation_is_the_whole_path_bit_for_bit() {
        let room = lab();
        for name in GENERATED_PATH_NAMES {
            for (duration_s, seed) in [(0.0, 1), (0.7, 2), (1.6, 3), (40.0, 4)] {
                let reference = whole_path_reference(name, duration_s, seed, &room);
                for chunk in [1, 997, 1500, 8192, usize::MAX] {
                    if chunk == 1 && duration_s > 2.0 {
                        continue; // a restart point per sample is slow to check, not different
                    }
                    let path = GeneratedPath::with_chunk(name, duration_s, seed, &room, chunk).unwrap();
                    assert!(path.trajectory() == reference, "{name} {duration_s} s seed {seed}, chunks of {chunk}");
                }
                assert!(generated_path(name, duration_s, seed, &room).unwrap() == reference, "{name}");
            }
        }
    }

    /// Read at any time, in any order, a streamed path gives what `Trajectory::pose_at` gives
    /// on the whole path (restarting chunks when read backwards).
    #[test]
    fn streamed_pose_at_is_the_trajectory_pose_at() {
        let room = lab();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for name in ["slow", "vigorous"] {
            let path = GeneratedPath::with_chunk(name, 30.0, 5, &room, 2048).unwrap();
            let whole = path.trajectory();
            let mut times: Vec<f64> = (0..3000).map(|k| k as f64 * 0.0101).collect();
            times.extend((0..500).map(|_| rng.gen_range(-1.0..31.0)));
            times.extend([0.0, 0.0005, 2.048, 2.0475, 30.0, 29.9995, f64::INFINITY, f64::NEG_INFINITY]);
            for t in times {
                assert!(path.pose_at(t) == whole.pose_at(t), "{name} at {t} s");
            }
            assert_eq!(path.duration_s(), whole.duration_s());
        }
    }

    /// A streamed path is checked against the room as a whole one is, and longer paths than a
    /// trajectory may hold are streamed, not refused.
    #[test]
    fn streamed_paths_are_checked_and_may_be_long() {
        let low = Room::centred([0.0, 0.0], [5.0, 6.0], 2.2);
        let e = GeneratedPath::new("vigorous", 30.0, 0, &low).unwrap_err().to_string();
        assert!(e.contains("too low"), "{e}");
        let e = generated_path("walk", MAX_GENERATED_DURATION_S + 1.0, 0, &lab()).unwrap_err().to_string();
        assert!(e.contains("streams longer"), "{e}");
        assert!(GeneratedPath::new("walk", MAX_STREAMED_DURATION_S + 1.0, 0, &lab()).is_err());
        assert!(GeneratedPath::new("walk", f64::NAN, 0, &lab()).is_err());
    }

    #[test]
    fn unknown_name_and_bad_room_are_errors() {
        let e = generated_path("run", 1.0, 0, &lab()).unwrap_err().to_string();
        assert!(e.contains("\"run\"") && e.contains("stationary, slow, walk, vigorous"), "{e}");
        let e = generated_path("walk", 10.0, 0, &Room::centred([0.0, 0.0], [2.0, 6.0], 3.0)).unwrap_err().to_string();
        assert!(e.contains("too small"), "{e}");
        let e = generated_path("vigorous", 30.0, 0, &Room::centred([0.0, 0.0], [5.0, 6.0], 2.2)).unwrap_err().to_string();
        assert!(e.contains("too low"), "{e}");
        assert!(generated_path("slow", -1.0, 0, &lab()).is_err());
        assert!(generated_path("slow", f64::NAN, 0, &lab()).is_err());
    }

    #[test]
    fn stationary_is_still_with_top_lens_up() {
        let p = generated_path("stationary", 2.0, 0, &lab()).unwrap();
        for pose in &p.poses {
            assert_eq!(pose.translation.vector, Vector3::new(3.0, 4.0, 1.7));
            assert_eq!(pose.rotation, UnitQuaternion::identity());
        }
    }

    /// Every path stays in the floor rectangle and below the ceiling for many seeds, in the
    /// default-sized lab and in the smallest room allowed (generated_path checks and errors).
    #[test]
    fn walkers_stay_inside_for_many_seeds() {
        for seed in 0..12 {
            for room in [lab(), Room::centred([0.0, 0.0], [MIN_WALK_FLOOR_M, MIN_WALK_FLOOR_M], 2.9)] {
                for name in ["walk", "vigorous"] {
                    generated_path(name, 60.0, seed, &room).unwrap();
                }
            }
        }
    }

    /// C2: third differences (jerk) stay modest. A path only C1, with a step of 1 m/s² in its
    /// acceleration, would show a jerk of 1,000 m/s³ at 1 kHz; humans stay within ~2 g.
    #[test]
    fn paths_are_smooth() {
        for name in ["slow", "walk", "vigorous"] {
            let p = generated_path(name, 60.0, 3, &lab()).unwrap();
            let x: Vec<Vector3<f64>> = p.poses.iter().map(|p| p.translation.vector).collect();
            let dt = 1.0 / GENERATED_RATE_HZ;
            let mut max_jerk = 0.0f64;
            let mut max_acc = 0.0f64;
            for k in 3..x.len() {
                let j = (x[k] - 3.0 * x[k - 1] + 3.0 * x[k - 2] - x[k - 3]).norm() / dt.powi(3);
                let a = (x[k] - 2.0 * x[k - 1] + x[k - 2]).norm() / dt.powi(2);
                max_jerk = max_jerk.max(j);
                max_acc = max_acc.max(a);
            }
            eprintln!("{name}: max acceleration {max_acc:.1} m/s², max jerk {max_jerk:.0} m/s³");
            assert!(max_acc < 20.0, "{name}: max acceleration {max_acc} m/s²");
            assert!(max_jerk < 300.0, "{name}: max jerk {max_jerk} m/s³");
        }
    }

    /// The built-in paths are comparable to the real recordings of /work/shared/motion (their
    /// README): `slow` ~ TUM fr1/fr2 (speed RMS 0.22–0.33 m/s), `walk` ~ 1 m/s, `vigorous` ~
    /// TUM-VI / CMU (speed RMS ≈1 m/s, turn-rate peaks above 200 °/s).
    #[test]
    fn statistics_are_comparable_to_real_paths() {
        for seed in 1..=3 {
            let s = |name| motion_stats(&generated_path(name, 120.0, seed, &lab()).unwrap()).unwrap();
            let st = s("stationary");
            assert!(st.speed_max_m_s < 1e-9 && st.turn_rate_max_deg_s < 1e-9, "{st:?}");
            let sl = s("slow");
            assert!((0.2..0.35).contains(&sl.speed_rms_m_s), "slow {sl:?}");
            assert!((10.0..40.0).contains(&sl.turn_rate_rms_deg_s), "slow {sl:?}");
            assert!(sl.height_min_m > 1.55 && sl.height_max_m < 1.8, "slow {sl:?}");
            let w = s("walk");
            assert!((0.85..1.2).contains(&w.speed_rms_m_s), "walk {w:?}");
            assert!(w.speed_max_m_s < 1.8, "walk {w:?}");
            let v = s("vigorous");
            assert!((0.85..1.3).contains(&v.speed_rms_m_s), "vigorous {v:?}");
            assert!(v.turn_rate_max_deg_s > 200.0, "vigorous {v:?}");
            assert!((60.0..130.0).contains(&v.turn_rate_rms_deg_s), "vigorous {v:?}");
            assert!(v.height_min_m < 0.95 && v.height_max_m > 1.85, "vigorous {v:?}");
        }
    }
}
