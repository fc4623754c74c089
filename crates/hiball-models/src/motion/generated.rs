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

use super::filter::{butterworth_low_pass, filtfilt, DEFAULT_ORDER};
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

/// Longest generated path, seconds. Chosen: an hour at 1 kHz is 3.6 million poses (≈230 MB),
/// well beyond any tuning run; longer requests are refused rather than exhausting memory.
pub const MAX_GENERATED_DURATION_S: f64 = 3600.0;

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
/// at 1,000 Hz for `seed`, placed in `room` (see the module docs).
pub fn generated_path(name: &str, duration_s: f64, seed: u64, room: &Room) -> Result<Trajectory> {
    room.validate()?;
    if !(0.0..=MAX_GENERATED_DURATION_S).contains(&duration_s) {
        return Err(Error::invalid(
            "duration_s",
            format!("{duration_s} s must be between 0 and {MAX_GENERATED_DURATION_S} s"),
        ));
    }
    let n = (duration_s * GENERATED_RATE_HZ + 1e-6).floor() as usize + 1;
    let t: Vec<f64> = (0..n).map(|k| k as f64 / GENERATED_RATE_HZ).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let heads = match name {
        "stationary" => {
            let pose = Isometry3::from_parts(
                Translation3::new(room.centre_xy_m[0], room.centre_xy_m[1], STANDING_HEAD_HEIGHT_M),
                UnitQuaternion::identity(),
            );
            return finish(name, Trajectory { t_s: t, poses: vec![pose; n] }, room);
        }
        "slow" => slow(&t, &mut rng, room),
        "walk" => walking(&t, &mut rng, room, false)?,
        "vigorous" => walking(&t, &mut rng, room, true)?,
        other => {
            return Err(Error::invalid(
                "path name",
                format!("unknown generated path {other:?}; the built-in paths are {}", GENERATED_PATH_NAMES.join(", ")),
            ))
        }
    };
    let poses: Vec<Isometry3<f64>> = heads.iter().map(ball_pose).collect();
    let mut traj = Trajectory { t_s: t, poses };
    traj.make_quaternions_continuous();
    finish(name, traj, room)
}

/// Check the promises of the module docs (below the ceiling, inside the floor) rather than
/// hope for them.
fn finish(name: &str, traj: Trajectory, room: &Room) -> Result<Trajectory> {
    let limit = room.ceiling_height_m - DEFAULT_CEILING_MARGIN_M;
    let top = traj.poses.iter().map(|p| p.translation.vector.z).fold(f64::NEG_INFINITY, f64::max);
    if top > limit {
        return Err(Error::invalid(
            "room",
            format!(
                "the ceiling at {} m is too low for the {name:?} path, which reaches {top:.2} m and must stay \
                 {DEFAULT_CEILING_MARGIN_M} m below it",
                room.ceiling_height_m
            ),
        ));
    }
    if let Some(p) = traj.poses.iter().find(|p| !room.contains_xy(p.translation.vector.x, p.translation.vector.y)) {
        let v = p.translation.vector;
        return Err(Error::invalid(
            "room",
            format!("the floor rectangle is too small for the {name:?} path: it reached ({:.2}, {:.2}) m", v.x, v.y),
        ));
    }
    Ok(traj)
}

/// Standing near the centre, swaying and looking around.
fn slow(t: &[f64], rng: &mut ChaCha8Rng, room: &Room) -> Vec<Head> {
    let sx = Sines::new(rng, 10, 0.05, 0.8, 0.14);
    let sy = Sines::new(rng, 10, 0.05, 0.8, 0.14);
    let sh = Sines::new(rng, 5, 0.1, 0.8, 0.015);
    let syaw = Sines::new(rng, 10, 0.02, 0.5, 40f64.to_radians());
    let spitch = Sines::new(rng, 6, 0.05, 0.8, 8f64.to_radians());
    let sroll = Sines::new(rng, 6, 0.05, 0.8, 5f64.to_radians());
    let yaw0 = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    let (cx, cy) = (room.centre_xy_m[0], room.centre_xy_m[1]);
    t.iter()
        .map(|&t| Head {
            x: cx + soft_limit(sx.at(t), 0.35),
            y: cy + soft_limit(sy.at(t), 0.35),
            h: STANDING_HEAD_HEIGHT_M + soft_limit(sh.at(t), 0.04),
            yaw: yaw0 + soft_limit(syaw.at(t), 60f64.to_radians()),
            pitch: soft_limit(spitch.at(t), 15f64.to_radians()),
            roll: soft_limit(sroll.at(t), 15f64.to_radians()),
        })
        .collect()
}

/// Walking round the floor (`vigorous = false`) or moving vigorously: quick steps, fast turns,
/// crouches and jumps (`vigorous = true`).
fn walking(t: &[f64], rng: &mut ChaCha8Rng, room: &Room, vigorous: bool) -> Result<Vec<Head>> {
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
    let n = t.len();
    let duration = t.last().copied().unwrap_or(0.0);
    let dt = 1.0 / GENERATED_RATE_HZ;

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
    let mut vertical: Vec<(f64, f64, f64, f64, f64)> = Vec::new(); // start, down, hold, up, depth | jump
    let mut jumps: Vec<(f64, f64, f64)> = Vec::new(); // start, stroke duration, height
    const JUMP_TAKEOFF_S: f64 = 0.35; // from the start of the dip to the start of the rise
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
    let turns = Steps::new(turn_list);
    // crouch offset (≤ 0) at time t: the crouches follow one another without overlap, so only
    // the last one begun can be under way
    let crouch = |t: f64| -> f64 {
        let mut z = 0.0;
        let m = vertical.partition_point(|v| v.0 <= t);
        if let Some(&(s, down, hold, up, depth)) = m.checked_sub(1).map(|k| &vertical[k]) {
            if t <= s + down + hold + up {
                z -= depth * (min_jerk((t - s) / down) - min_jerk((t - s - down - hold) / up));
            }
        }
        z
    };
    // a jump: a 6 cm dip (two 0.25 s minimum-jerk strokes), then up by h and down again, each
    // stroke `up` seconds: the head's path as a 2 Hz low-pass leaves it (a free flight's corners
    // at take-off and landing are above 2 Hz)
    // (Only the last jump begun can be under way: the others add exactly 0.)
    let jump = |t: f64| -> f64 {
        let m = jumps.partition_point(|j| j.0 <= t);
        jumps[m.saturating_sub(1)..m]
            .iter()
            .map(|&(s, up, h)| {
                let dip = -0.06 * (min_jerk((t - s) / 0.25) - min_jerk((t - s - 0.25) / 0.25));
                let t1 = s + JUMP_TAKEOFF_S;
                dip + h * (min_jerk((t - t1) / up) - min_jerk((t - t1 - up) / up))
            })
            .sum()
    };
    let speed = |t: f64| -> f64 {
        let v = v_mean + soft_limit(sv.at(t), v_swing);
        // crouching slows the feet down to 30 %
        if vigorous {
            v * (1.0 - 0.7 * (-crouch(t) / 0.9).min(1.0))
        } else {
            v
        }
    };

    // the course: a steered walker (heading ψ, travel direction ψ + turns(t)), integrated at
    // 1 kHz, then low-passed at 2 Hz
    let margin = 0.5; // m kept from the floor's edges by the steering
    let lookahead = 1.5; // m
    let steer_max = 1.5; // rad/s, at 1 m/s a turn radius of ≈0.7 m
    let lo = [room.floor_min_xy_m[0] + margin, room.floor_min_xy_m[1] + margin];
    let hi = [room.floor_max_xy_m[0] - margin, room.floor_max_xy_m[1] - margin];
    let centre = [0.5 * (room.floor_min_xy_m[0] + room.floor_max_xy_m[0]), 0.5 * (room.floor_min_xy_m[1] + room.floor_max_xy_m[1])];
    let outside = |x: f64, y: f64| -> f64 {
        let dx = (lo[0] - x).max(x - hi[0]).max(0.0);
        let dy = (lo[1] - y).max(y - hi[1]).max(0.0);
        dx.hypot(dy)
    };
    let (mut x, mut y) = (room.centre_xy_m[0], room.centre_xy_m[1]);
    let mut psi = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    let (mut xs, mut ys, mut psis) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    for &tk in t {
        xs.push(x);
        ys.push(y);
        psis.push(psi);
        let travel = psi + turns.at(tk);
        let (c, s) = (travel.cos(), travel.sin());
        let ahead = outside(x + lookahead * c, y + lookahead * s).max(2.0 * outside(x, y));
        let w = (ahead / 0.5).min(1.0);
        let to_centre = (centre[1] - y).atan2(centre[0] - x);
        let delta = (to_centre - travel + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let omega = (1.0 - w) * swander.at(tk) + w * steer_max * (0.5 * delta).sin();
        // near an edge, slow down the more the travel points away from the centre
        let v = speed(tk) * (1.0 - 0.9 * w * (0.5 - 0.5 * delta.cos()) - 0.3 * w);
        psi += omega * dt;
        x += v * c * dt;
        y += v * s * dt;
    }
    let lp = butterworth_low_pass(DEFAULT_ORDER, 2.0, GENERATED_RATE_HZ)?;
    let (xs, ys, psis) = (filtfilt(&lp, &xs), filtfilt(&lp, &ys), filtfilt(&lp, &psis));

    // the head on top of the course: bob and sway with the steps, looking around
    let (look_yaw_lim, look_yaw_rms, look_band_hi) =
        if vigorous { (60f64.to_radians(), 25f64.to_radians(), 1.2) } else { (45f64.to_radians(), 20f64.to_radians(), 0.6) };
    let slook = Sines::new(rng, 8, 0.05, look_band_hi, look_yaw_rms);
    let spitch = Sines::new(rng, 6, 0.1, if vigorous { 1.5 } else { 1.0 }, if vigorous { 10f64 } else { 4.0 }.to_radians());
    let sroll = Sines::new(rng, 6, 0.1, 1.0, if vigorous { 6f64 } else { 3.0 }.to_radians());
    let pitch_lim = if vigorous { 35f64 } else { 15.0 }.to_radians();
    let roll_lim = if vigorous { 20f64 } else { 10.0 }.to_radians();
    let mut step_phase = rng.gen_range(0.0..std::f64::consts::TAU);
    let mut heads = Vec::with_capacity(n);
    for k in 0..n {
        let tk = t[k];
        let v = speed(tk);
        // step frequency ≈1.75 Hz at 1 m/s (human cadence), smoothly kept within 1.2–1.9 Hz,
        // under 2 Hz
        let f_step = 1.55 + soft_limit(0.2 + 0.25 * (v - 1.0), 0.35);
        let travel = psis[k] + turns.at(tk);
        // bob and sway fade when slow (smoothly: a kink here would be a kink in the velocity)
        let gait = (v / 0.6).tanh();
        let sway = 0.02 * gait * (0.5 * step_phase).sin();
        let crouch_z = crouch(tk);
        heads.push(Head {
            x: xs[k] - sway * travel.sin(),
            y: ys[k] + sway * travel.cos(),
            h: STANDING_HEAD_HEIGHT_M - 0.01 + 0.02 * gait * step_phase.cos() + crouch_z + jump(tk),
            yaw: travel + soft_limit(slook.at(tk), look_yaw_lim),
            pitch: soft_limit(5f64.to_radians() + spitch.at(tk), pitch_lim) + 1.5f64.to_radians() * gait * step_phase.sin()
                + 15f64.to_radians() * (-crouch_z / 0.9),
            roll: soft_limit(sroll.at(tk), roll_lim) + 2f64.to_radians() * gait * (0.5 * step_phase).sin(),
        });
        step_phase += std::f64::consts::TAU * f_step * dt;
    }
    Ok(heads)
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
