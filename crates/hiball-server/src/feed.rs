//! The live viewer's feed: an [`EstimateSink`] that turns the tracking loop's
//! estimates into the JSON messages the browser page reads from [`WebServer`]'s WebSocket.
//!
//! Messages (one JSON object each, `"type"` first):
//! - `hello` (first, to every client): the room, the ceiling's LEDs (design positions and
//!   autocalibration confidence), the balls, the display rate.
//! - `leds` (every [`FeedConfig::led_period_s`] and as the second greeting message): each LED's
//!   autocalibration confidence, 0–100.
//! - `pose` (per ball at most [`FeedConfig::display_rate_hz`]): the latest estimate, whether it
//!   is in lock, the LED it flashed and the view that read it, counters of *all* estimates, the
//!   filter's uncertainty and the measured jitter, and in simulation the error against the truth.
//! - `end`: the run is over, with its summary.
//!
//! Per estimate only counters and running averages are updated (no allocation); messages are
//! built at the display rate.

use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use serde::Serialize;

use super::serve::{EstimateSink, ServeSummary, Step};
use super::web::WebServer;
use hiball_models::ceiling::Ceiling;
use hiball_tracking::filter::LedDatabase;
use hiball_tracking::tracker::{StepKind, Tracker};
use hiball_models::{Error, Result};

/// Version of the message schema in `hello`.
pub const FEED_VERSION: u32 = 1;

/// Settings of a [`ViewerFeed`].
#[derive(Debug, Clone, PartialEq)]
pub struct FeedConfig {
    /// Pose messages per ball per second, at most. Default 60 Hz: chosen, a display's refresh
    /// rate; the tracker's ~2,000 estimates/s would only flood the browser.
    pub display_rate_hz: f64,
    /// Period of the LED-confidence messages, simulated seconds. Default 1 s: chosen,
    /// autocalibration changes an LED over seconds, and a message is ~12 kB.
    pub led_period_s: f64,
    /// Corner frequency of the high-pass that separates jitter from motion, Hz. Default 2 Hz:
    /// the paper's noise analysis high-passes at 2 Hz (§6.1.2), above human motion's main band.
    pub jitter_corner_hz: f64,
    /// Averaging time of the jitter's mean square, seconds. Default 0.5 s: chosen, long enough
    /// for ~500 estimates per ball, short enough to follow a change.
    pub jitter_window_s: f64,
    /// Prior standard deviation of an LED's position per axis, metres: confidence 0. Default
    /// 5 mm, [`hiball_tracking::tracker::TrackerConfig::led_sigma_m`]'s default; set it to the
    /// tracker's.
    pub led_prior_sigma_m: f64,
}

impl Default for FeedConfig {
    fn default() -> Self {
        FeedConfig { display_rate_hz: hiball_io::site::ServerOptions::DEFAULT_DISPLAY_RATE_HZ, led_period_s: 1.0, jitter_corner_hz: 2.0, jitter_window_s: 0.5, led_prior_sigma_m: 5e-3 }
    }
}

/// An LED's autocalibration confidence, 0–100: `100·(1 − σ/σ₀)` clamped, where σ is the RMS
/// per-axis standard deviation of its position estimate (√(trace P/3), §5.4) and σ₀ the prior
/// (`prior_sigma_m`). 0 = as uncertain as the design position; 100 = known exactly.
pub fn led_confidence(covariance_trace_m2: f64, prior_sigma_m: f64) -> u8 {
    if !covariance_trace_m2.is_finite() {
        return 0;
    }
    let sigma = (covariance_trace_m2 / 3.0).max(0.0).sqrt();
    let c = 100.0 * (1.0 - sigma / prior_sigma_m);
    if c.is_finite() {
        c.round().clamp(0.0, 100.0) as u8
    } else {
        0
    }
}

fn round_to(x: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (x * s).round() / s
}

fn r3(v: &Vector3<f64>, digits: i32) -> [f64; 3] {
    [round_to(v.x, digits), round_to(v.y, digits), round_to(v.z, digits)]
}

fn kind_name(k: &StepKind) -> &'static str {
    match k {
        StepKind::Updated => "updated",
        StepKind::Rejected(_) => "rejected",
        StepKind::NotSeen => "not_seen",
        StepKind::Saturated => "saturated",
        StepKind::NoCandidate => "no_candidate",
    }
}

#[derive(Serialize)]
struct Room {
    /// Floor corner under the ceiling's lowest x, y; metres.
    min_m: [f64; 3],
    /// Ceiling corner at the highest x, y; metres.
    max_m: [f64; 3],
    ceiling_height_m: f64,
}

#[derive(Serialize)]
struct BallInfo<'a> {
    index: usize,
    name: &'a str,
    vrpn_sensor: usize,
}

#[derive(Serialize)]
struct Hello<'a> {
    r#type: &'static str,
    version: u32,
    simulation: bool,
    ceiling: &'a str,
    room: Room,
    /// LED design positions, flattened x, y, z, ... metres (0.1 mm).
    led_position_m: Vec<f64>,
    led_confidence: Vec<u8>,
    led_prior_sigma_mm: f64,
    balls: Vec<BallInfo<'a>>,
    display_rate_hz: f64,
    truth_label: &'static str,
}

#[derive(Serialize)]
struct Leds<'a> {
    r#type: &'static str,
    t_s: f64,
    confidence: &'a [u8],
    /// LEDs refined by at least one measurement.
    refined: usize,
    mean_confidence: f64,
}

#[derive(Serialize)]
struct Flash {
    id: u32,
    /// The tracker's estimate of the LED's position, metres.
    position_m: [f64; 3],
    /// The view whose LEPD read it.
    view: u8,
}

#[derive(Serialize)]
struct Noise {
    /// Largest per-axis position standard deviation of the filter, mm.
    filter_std_mm: f64,
    /// RMS of the 2 Hz high-passed position over the last ~0.5 s, mm (§6.1.2; see `Jitter`).
    jitter_mm: f64,
}

#[derive(Serialize)]
struct Truth {
    label: &'static str,
    error_mm: f64,
    error_deg: f64,
    /// RMS of the 2 Hz high-passed error against the truth, mm: the noise with no motion in it.
    noise_mm: f64,
}

#[derive(Serialize)]
struct Pose<'a> {
    r#type: &'static str,
    ball: usize,
    name: &'a str,
    t_s: f64,
    t_unix_s: f64,
    position_m: [f64; 3],
    quat_xyzw: [f64; 4],
    locked: bool,
    kind: &'static str,
    flash: Option<Flash>,
    /// Estimates of this ball so far (every one, not only those sent).
    estimates: u64,
    /// Of those, successful updates.
    updates: u64,
    /// Estimates of all balls so far.
    estimates_all: u64,
    /// Pose messages of this ball sent so far, this one included.
    sent: u64,
    noise: Noise,
    truth: Option<Truth>,
}

#[derive(Serialize)]
struct End {
    r#type: &'static str,
    steps: u64,
    sim_duration_s: f64,
    stopped: bool,
}

const TRUTH_LABEL: &str = "simulation truth: the simulator's true pose (no real tracker has this)";

/// One second-order section of a Butterworth high-pass (bilinear transform), per axis.
#[derive(Debug, Clone, Copy, Default)]
struct Biquad {
    x1: Vector3<f64>,
    x2: Vector3<f64>,
    y1: Vector3<f64>,
    y2: Vector3<f64>,
}

impl Biquad {
    fn reset(&mut self, x: &Vector3<f64>) {
        (self.x1, self.x2, self.y1, self.y2) = (*x, *x, Vector3::zeros(), Vector3::zeros());
    }
    /// One sample: `k = tan(π f_c dt)`, `inv_q = 1/Q` of this section.
    fn push(&mut self, x: &Vector3<f64>, k: f64, inv_q: f64) -> Vector3<f64> {
        let norm = 1.0 / (1.0 + k * inv_q + k * k);
        let (a1, a2) = (2.0 * (k * k - 1.0) * norm, (1.0 - k * inv_q + k * k) * norm);
        let y = (x - 2.0 * self.x1 + self.x2) * norm - self.y1 * a1 - self.y2 * a2;
        (self.x2, self.x1, self.y2, self.y1) = (self.x1, *x, self.y1, y);
        y
    }
}

/// Running jitter of a position signal: a fourth-order Butterworth high-pass (two sections,
/// Q = 0.541 and 1.307; corner [`FeedConfig::jitter_corner_hz`], coefficients from each step's
/// time interval), its squared norm averaged over [`FeedConfig::jitter_window_s`]. The paper
/// (§6.1.2) takes what a 2 Hz high-pass leaves of the pose estimates as noise, "almost all of
/// the signal resulting from normal human motion" being below 2 Hz; fourth order, so motion
/// leaks in only as (f/f_c)⁴ (1 Hz: 1/16). No allocation.
#[derive(Debug, Clone, Copy, Default)]
struct Jitter {
    last_t_s: Option<f64>,
    sections: [Biquad; 2],
    mean_square_m2: f64,
}

impl Jitter {
    const INV_Q: [f64; 2] = [1.0 / 0.541_196_100_146_197, 1.0 / 1.306_562_964_876_377];

    fn push(&mut self, config: &FeedConfig, t_s: f64, x: &Vector3<f64>) {
        let Some(t_prev) = self.last_t_s else {
            for s in &mut self.sections {
                s.reset(x);
            }
            self.sections[1].reset(&Vector3::zeros());
            self.mean_square_m2 = 0.0;
            self.last_t_s = Some(t_s);
            return;
        };
        let dt = t_s - t_prev;
        if dt.is_nan() || dt <= 0.0 {
            return;
        }
        // tan(π f_c dt) stays finite below Nyquist; clamp for a long gap.
        let k = (std::f64::consts::PI * (config.jitter_corner_hz * dt).min(0.45)).tan();
        let y0 = self.sections[0].push(x, k, Self::INV_Q[0]);
        let y = self.sections[1].push(&y0, k, Self::INV_Q[1]);
        self.mean_square_m2 += (y.norm_squared() - self.mean_square_m2) * (1.0 - (-dt / config.jitter_window_s).exp());
        self.last_t_s = Some(t_s);
    }
    fn reset(&mut self) {
        self.last_t_s = None;
    }
    fn rms_mm(&self) -> f64 {
        self.mean_square_m2.sqrt() * 1e3
    }
}

/// Per-ball running state (no allocation per estimate).
#[derive(Debug, Clone, Default)]
struct BallFeed {
    name: String,
    estimates: u64,
    updates: u64,
    sent: u64,
    next_send_s: f64,
    /// The estimated position's jitter.
    jitter: Jitter,
    /// The jitter of the error against the truth (simulation only).
    truth_noise: Jitter,
}

/// The viewer's feed: builds the messages and hands them to a [`WebServer`].
pub struct ViewerFeed<'a> {
    web: &'a WebServer,
    config: FeedConfig,
    balls: Vec<BallFeed>,
    hello: Arc<str>,
    estimates_all: u64,
    next_leds_s: f64,
    confidence: Vec<u8>,
}

impl<'a> ViewerFeed<'a> {
    /// A feed for `num_balls` HiBalls under `ceiling` (`names` one per ball, or empty for
    /// `ball0`, `ball1`, ...) on `web`; `has_truth` says whether the device is a simulator whose
    /// steps carry a truth (the viewer then shows the error plots). Sets the server's greeting to
    /// the `hello` and the design LEDs' confidence (0).
    pub fn new(web: &'a WebServer, ceiling: &Ceiling, num_balls: usize, names: &[String], has_truth: bool, config: FeedConfig) -> Result<Self> {
        if !(config.display_rate_hz > 0.0 && config.display_rate_hz.is_finite()) {
            return Err(Error::invalid("display_rate_hz", format!("{} is not a positive rate", config.display_rate_hz)));
        }
        for (what, v) in [("led_period_s", config.led_period_s), ("jitter_window_s", config.jitter_window_s), ("jitter_corner_hz", config.jitter_corner_hz), ("led_prior_sigma_m", config.led_prior_sigma_m)] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::invalid(what, format!("{v} is not a positive number")));
            }
        }
        let n = num_balls;
        if n == 0 {
            return Err(Error::invalid("balls", "the feed needs at least one HiBall"));
        }
        if !names.is_empty() && names.len() != n {
            return Err(Error::invalid("ball names", format!("{} names for {n} balls", names.len())));
        }
        let balls: Vec<BallFeed> = (0..n)
            .map(|i| BallFeed { name: names.get(i).cloned().unwrap_or_else(|| format!("ball{i}")), ..BallFeed::default() })
            .collect();
        let (lo, hi) = ceiling.bounds_xy();
        let h = ceiling.height_m();
        let led_position_m = ceiling.leds().iter().flat_map(|l| [l.position_m.x, l.position_m.y, l.position_m.z]).map(|x| round_to(x, 4)).collect();
        let confidence = vec![0u8; ceiling.len()];
        let hello = Hello {
            r#type: "hello",
            version: FEED_VERSION,
            simulation: has_truth,
            ceiling: ceiling.name(),
            room: Room { min_m: [lo[0], lo[1], 0.0], max_m: [hi[0], hi[1], h], ceiling_height_m: h },
            led_position_m,
            led_confidence: confidence.clone(),
            led_prior_sigma_mm: config.led_prior_sigma_m * 1e3,
            balls: balls.iter().enumerate().map(|(i, b)| BallInfo { index: i, name: &b.name, vrpn_sensor: i }).collect(),
            display_rate_hz: config.display_rate_hz,
            truth_label: if has_truth { TRUTH_LABEL } else { "" },
        };
        let hello: Arc<str> = to_json(&hello)?.into();
        let feed = ViewerFeed { web, config, balls, hello, estimates_all: 0, next_leds_s: f64::NEG_INFINITY, confidence };
        let leds = feed.leds_message(0.0, 0)?;
        feed.web.set_greeting(vec![feed.hello.clone(), leds]);
        Ok(feed)
    }

    /// The `hello` message.
    pub fn hello(&self) -> &str {
        &self.hello
    }

    fn leds_message(&self, t_s: f64, refined: usize) -> Result<Arc<str>> {
        let mean = if self.confidence.is_empty() { 0.0 } else { self.confidence.iter().map(|&c| f64::from(c)).sum::<f64>() / self.confidence.len() as f64 };
        Ok(to_json(&Leds { r#type: "leds", t_s: round_to(t_s, 4), confidence: &self.confidence, refined, mean_confidence: round_to(mean, 2) })?.into())
    }

    fn send_leds(&mut self, t_s: f64, db: &LedDatabase) -> Result<()> {
        let prior = self.config.led_prior_sigma_m;
        let mut refined = 0;
        for (c, l) in self.confidence.iter_mut().zip(db.leds()) {
            *c = led_confidence(l.covariance_m2.trace(), prior);
            refined += usize::from(l.updates > 0);
        }
        let msg = self.leds_message(t_s, refined)?;
        self.web.set_greeting(vec![self.hello.clone(), msg.clone()]);
        self.web.broadcast(msg);
        Ok(())
    }

}

fn to_json<T: Serialize>(v: &T) -> Result<String> {
    serde_json::to_string(v).map_err(|e| Error::invalid("viewer message", e.to_string()))
}

/// Angle of the rotation between two orientations, degrees.
fn angle_between_deg(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    a.rotation.angle_to(&b.rotation).to_degrees()
}

impl EstimateSink for ViewerFeed<'_> {
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let e = step.estimate;
        self.estimates_all += 1;
        if e.t_s >= self.next_leds_s {
            self.next_leds_s = e.t_s + self.config.led_period_s;
            self.send_leds(e.t_s, step.tracker.led_database())?;
        }
        let i = e.ball as usize;
        let config = &self.config;
        let Some(b) = self.balls.get_mut(i) else {
            return Err(Error::invalid("ball", format!("estimate of ball {i}, the feed has {}", self.balls.len())));
        };
        b.estimates += 1;
        b.updates += u64::from(e.kind == StepKind::Updated);
        let p = e.world_from_ball.translation.vector;
        if e.locked {
            b.jitter.push(config, e.t_s, &p);
            match &step.truth {
                Some(t) => b.truth_noise.push(config, e.t_s, &(p - t.translation.vector)),
                None => b.truth_noise.reset(),
            }
        } else {
            b.jitter.reset();
            b.truth_noise.reset();
        }
        if e.t_s < b.next_send_s {
            return Ok(());
        }
        b.next_send_s = e.t_s + 1.0 / config.display_rate_hz;
        b.sent += 1;
        let q = e.world_from_ball.rotation;
        let db = step.tracker.led_database();
        let flash = e.choice.and_then(|c| db.get(c.led.0 as usize).map(|l| Flash { id: c.led.0, position_m: r3(&l.position_m, 4), view: c.view.0 }));
        let truth = step.truth.map(|t| Truth {
            label: TRUTH_LABEL,
            error_mm: round_to((t.translation.vector - p).norm() * 1e3, 4),
            error_deg: round_to(angle_between_deg(&t, &e.world_from_ball), 5),
            noise_mm: round_to(b.truth_noise.rms_mm(), 4),
        });
        let msg = Pose {
            r#type: "pose",
            ball: i,
            name: &b.name,
            t_s: round_to(e.t_s, 6),
            t_unix_s: round_to(step.t_unix_s, 6),
            position_m: r3(&p, 6),
            quat_xyzw: [round_to(q.i, 7), round_to(q.j, 7), round_to(q.k, 7), round_to(q.w, 7)],
            locked: e.locked,
            kind: kind_name(&e.kind),
            flash,
            estimates: b.estimates,
            updates: b.updates,
            estimates_all: self.estimates_all,
            sent: b.sent,
            noise: Noise { filter_std_mm: round_to(e.position_std_m * 1e3, 4), jitter_mm: round_to(b.jitter.rms_mm(), 4) },
            truth,
        };
        self.web.broadcast(to_json(&msg)?.into());
        Ok(())
    }

    fn finish(&mut self, _tracker: &Tracker, summary: &ServeSummary) -> Result<()> {
        let end = End { r#type: "end", steps: summary.steps, sim_duration_s: summary.sim_duration_s, stopped: summary.stopped };
        self.web.broadcast(to_json(&end)?.into());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_scale() {
        let prior = 5e-3;
        assert_eq!(led_confidence(3.0 * prior * prior, prior), 0);
        assert_eq!(led_confidence(0.0, prior), 100);
        assert_eq!(led_confidence(3.0 * (2.5e-3f64).powi(2), prior), 50);
        assert_eq!(led_confidence(3.0 * (9e-3f64).powi(2), prior), 0);
        assert_eq!(led_confidence(f64::NAN, prior), 0);
    }

    #[test]
    fn jitter_of_white_noise_approaches_its_rms() {
        // A stationary ball with ±1 mm alternating noise: the high-pass passes it (far above
        // 2 Hz at 1 kHz), the RMS is 1 mm.
        let config = FeedConfig::default();
        let mut j = Jitter::default();
        for k in 0..5000 {
            let x = if k % 2 == 0 { 1e-3 } else { -1e-3 };
            j.push(&config, k as f64 * 1e-3, &Vector3::new(x, 0.0, 1.5));
        }
        assert!((j.rms_mm() - 1.0).abs() < 0.05, "{}", j.rms_mm());
        // Motion below the corner is removed: a 0.5 Hz sway of 10 cm leaks (0.25)⁴ of itself.
        let mut j = Jitter::default();
        for k in 0..20000 {
            let t = k as f64 * 1e-3;
            let x = 0.1 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
            j.push(&config, t, &Vector3::new(x, 0.0, 1.5));
        }
        assert!(j.rms_mm() < 0.5, "{}", j.rms_mm());
        assert!(j.rms_mm() > 0.05, "the filter is not a zero: {}", j.rms_mm());
        j.reset();
        assert_eq!(j.last_t_s, None);
    }
}
