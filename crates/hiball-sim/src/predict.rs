//! How wrong a predicted pose is (`hiball simulate --predict-ms`): after every estimate of the
//! scored ball in lock, the pose `L` seconds ahead — the tracker's own prediction
//! ([`Tracker::pose_at`]), today's constant-velocity extrapolation of the estimate (its pose
//! moved on with its velocity and angular velocity, what a VRPN client can do with the velocity
//! reports) and no prediction at all (the estimate as it is) — against the simulator's true pose
//! at `t + L`. Streaming: running sums and a fixed log-spaced histogram for the 99th percentile
//! ([`LogHistogram`]), so the memory is flat in the run's length.
//!
//! Orientation errors are the angle of `q_true⁻¹ · q`, `2·atan2(|v|, |w|)`: a quaternion and its
//! negative are one rotation, so a sign flip never shows as an error.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use hiball_models::motion::BallPath;
use hiball_models::{Error, Result};
use hiball_tracking::session::{EstimateSink, Step};
use hiball_tracking::tracker::{Estimate, Tracker, MAX_PREDICTION_S};

/// A streaming quantile estimate: counts in log-spaced bins, each 1 % wider than the one below,
/// from 10⁻⁹ to 10³ (of the unit the values come in); below and above go to the end bins. A
/// quantile is the geometric middle of the bin it falls in, so it is within 0.5 % of the value
/// a sorted list would give (nearest rank), for values inside the range. Fixed memory
/// (≈ 2,800 bins, 22 kB), whatever the number of values.
#[derive(Debug, Clone)]
pub struct LogHistogram {
    counts: Vec<u64>,
    n: u64,
}

const HIST_MIN: f64 = 1e-9;
const HIST_MAX: f64 = 1e3;
const HIST_RATIO: f64 = 1.01;

impl Default for LogHistogram {
    fn default() -> Self {
        let bins = ((HIST_MAX / HIST_MIN).ln() / HIST_RATIO.ln()).ceil() as usize + 2;
        LogHistogram { counts: vec![0; bins], n: 0 }
    }
}

impl LogHistogram {
    /// Count one value (NaN is not counted).
    pub fn push(&mut self, v: f64) {
        if v.is_nan() {
            return;
        }
        let last = self.counts.len() - 1;
        let k = if v < HIST_MIN { 0 } else { (((v / HIST_MIN).ln() / HIST_RATIO.ln()).floor() as usize + 1).min(last) };
        self.counts[k] += 1;
        self.n += 1;
    }

    /// The `p`-quantile (0–1, nearest rank); `None` when empty.
    pub fn quantile(&self, p: f64) -> Option<f64> {
        if self.n == 0 {
            return None;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (k, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(match k {
                    0 => HIST_MIN,
                    _ => HIST_MIN * HIST_RATIO.powf(k as f64 - 0.5),
                });
            }
        }
        None
    }

    /// Values counted.
    pub fn len(&self) -> u64 {
        self.n
    }

    /// Whether nothing was counted.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
}

/// Running figures of one error (mean, RMS, 99th percentile).
#[derive(Debug, Clone, Default)]
struct Running {
    sum: f64,
    sum2: f64,
    hist: LogHistogram,
}

impl Running {
    fn push(&mut self, v: f64) {
        self.sum += v;
        self.sum2 += v * v;
        self.hist.push(v);
    }
}

/// The errors of one predictor at one look-ahead.
#[derive(Debug, Clone, Default)]
struct PredictorSums {
    position_m: Running,
    orientation_rad: Running,
}

impl PredictorSums {
    fn push(&mut self, p: &Isometry3<f64>, truth: &Isometry3<f64>) {
        self.position_m.push((p.translation.vector - truth.translation.vector).norm());
        self.orientation_rad.push(rotation_angle_rad(&truth.rotation, &p.rotation));
    }

    fn figures(&self) -> PredictionFigures {
        let n = self.position_m.hist.len();
        let nf = n.max(1) as f64;
        let p = &self.position_m;
        let o = &self.orientation_rad;
        let some = |v: f64| (n > 0).then_some(v);
        PredictionFigures {
            samples: n,
            position_mean_mm: some(p.sum / nf * 1e3),
            position_rms_mm: some((p.sum2 / nf).sqrt() * 1e3),
            position_p99_mm: p.hist.quantile(0.99).map(|v| v * 1e3),
            orientation_mean_deg: some((o.sum / nf).to_degrees()),
            orientation_rms_deg: some((o.sum2 / nf).sqrt().to_degrees()),
            orientation_p99_deg: o.hist.quantile(0.99).map(f64::to_degrees),
        }
    }
}

/// The angle between two rotations, radians: of `a⁻¹·b`, with `|w|`, so that `q` and `−q` are
/// the same rotation.
pub fn rotation_angle_rad(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    let d = a.inverse() * b;
    2.0 * d.imag().norm().atan2(d.w.abs())
}

/// One predictor's figures at one look-ahead.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PredictionFigures {
    /// Predictions scored.
    pub samples: u64,
    /// Position error, mm: mean, root mean square and 99th percentile.
    pub position_mean_mm: Option<f64>,
    /// See `position_mean_mm`.
    pub position_rms_mm: Option<f64>,
    /// See `position_mean_mm`.
    pub position_p99_mm: Option<f64>,
    /// Orientation error (the angle of `q_true⁻¹ q`), degrees: mean, RMS, 99th percentile.
    pub orientation_mean_deg: Option<f64>,
    /// See `orientation_mean_deg`.
    pub orientation_rms_deg: Option<f64>,
    /// See `orientation_mean_deg`.
    pub orientation_p99_deg: Option<f64>,
}

/// The figures at one look-ahead: the tracker's prediction ([`Tracker::pose_at`]) at the top
/// level, today's constant-velocity extrapolation under `baseline`, the estimate unchanged
/// under `hold`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LookaheadScore {
    /// The look-ahead, ms.
    pub lookahead_ms: f64,
    /// The tracker's prediction.
    #[serde(flatten)]
    pub predicted: PredictionFigures,
    /// The estimate's pose moved on with its velocity and angular velocity.
    pub baseline: PredictionFigures,
    /// No prediction: the estimate's pose as it is.
    pub hold: PredictionFigures,
}

/// The pose `dt_s` after estimate `e` moved on with the filter's velocity and angular velocity
/// (ball frame): today's constant-velocity extrapolation.
pub fn extrapolate(e: &Estimate, tracker: &Tracker, dt_s: f64) -> Option<Isometry3<f64>> {
    let f = tracker.filter(e.ball as usize)?;
    let v = f.velocity_m_per_s();
    let w = f.angular_velocity_rad_per_s();
    let p = &e.world_from_ball;
    Some(Isometry3::from_parts(Translation3::from(p.translation.vector + v * dt_s), p.rotation * UnitQuaternion::from_scaled_axis(w * dt_s)))
}

/// Check look-aheads given in ms (the error names `what`): each finite, > 0 and at most
/// [`MAX_PREDICTION_S`]; at least one, no repeats.
pub fn validate_lookaheads_ms(what: &str, ms: &[f64]) -> Result<()> {
    if ms.is_empty() {
        return Err(Error::invalid(what, "needs at least one look-ahead"));
    }
    for (i, &v) in ms.iter().enumerate() {
        if !(v.is_finite() && v > 0.0 && v <= MAX_PREDICTION_S * 1e3) {
            return Err(Error::invalid(what, format!("each look-ahead must be finite, > 0 and at most {} ms, got {v}", MAX_PREDICTION_S * 1e3)));
        }
        if ms[..i].contains(&v) {
            return Err(Error::invalid(what, format!("{v} ms is given twice")));
        }
    }
    Ok(())
}

/// The prediction scorer (see the module docs): an [`EstimateSink`] for the scored ball.
#[derive(Debug)]
pub struct PredictionScorer {
    ball: u8,
    lookaheads_ms: Vec<f64>,
    truth: BallPath,
    /// Per look-ahead: predicted, baseline, hold.
    sums: Vec<[PredictorSums; 3]>,
}

impl PredictionScorer {
    /// A scorer of ball `ball`'s predictions `lookaheads_ms` ahead against `truth`, its true
    /// path (lab time 0 at its first sample). Only estimates in lock whose `t + L` lies on the
    /// path are scored.
    pub fn new(ball: u8, lookaheads_ms: Vec<f64>, truth: BallPath) -> Result<PredictionScorer> {
        validate_lookaheads_ms("lookaheads_ms", &lookaheads_ms)?;
        let sums = vec![Default::default(); lookaheads_ms.len()];
        Ok(PredictionScorer { ball, lookaheads_ms, truth, sums })
    }

    /// Score the predictions made after estimate `e` of `tracker`.
    pub fn push(&mut self, e: &Estimate, tracker: &Tracker) -> Result<()> {
        if e.ball != self.ball || !e.locked {
            return Ok(());
        }
        let end = self.truth.duration_s();
        for (k, &ms) in self.lookaheads_ms.iter().enumerate() {
            let dt = ms * 1e-3;
            let t = e.t_s + dt;
            if t > end {
                continue;
            }
            let truth = self.truth.pose_at(t);
            let ours = tracker.pose_at(e.ball as usize, t)?;
            let [p, b, h] = &mut self.sums[k];
            p.push(&ours.world_from_ball, &truth);
            if let Some(x) = extrapolate(e, tracker, dt) {
                b.push(&x, &truth);
            }
            h.push(&e.world_from_ball, &truth);
        }
        Ok(())
    }

    /// The figures, in the order of the look-aheads given.
    pub fn finish(&self) -> Vec<LookaheadScore> {
        self.lookaheads_ms
            .iter()
            .zip(&self.sums)
            .map(|(&ms, [p, b, h])| LookaheadScore { lookahead_ms: ms, predicted: p.figures(), baseline: b.figures(), hold: h.figures() })
            .collect()
    }
}

impl EstimateSink for PredictionScorer {
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        self.push(step.estimate, step.tracker)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The histogram's quantile is within 0.5 % of the sorted list's nearest rank.
    #[test]
    fn log_histogram_quantiles_match_a_sorted_list() {
        let mut h = LogHistogram::default();
        let mut v: Vec<f64> = (1..=10_000).map(|i| 1e-4 * (i as f64).powf(1.7)).collect();
        for x in &v {
            h.push(*x);
        }
        v.sort_by(f64::total_cmp);
        for p in [0.5, 0.9, 0.99] {
            let exact = v[((p * v.len() as f64).ceil() as usize).max(1) - 1];
            let q = h.quantile(p).unwrap();
            assert!((q / exact - 1.0).abs() < 0.006, "{p}: {q} against {exact}");
        }
        assert!(LogHistogram::default().quantile(0.99).is_none());
    }

    #[test]
    fn quaternion_signs_do_not_count() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let r = q * UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(0.01, 0.0, 0.0));
        let neg = UnitQuaternion::new_unchecked(-r.into_inner());
        assert!((rotation_angle_rad(&q, &r) - 0.01).abs() < 1e-12);
        assert!((rotation_angle_rad(&q, &neg) - 0.01).abs() < 1e-12);
    }

    #[test]
    fn look_aheads_are_checked() {
        assert!(validate_lookaheads_ms("predict_ms", &[20.0, 50.0, 100.0]).is_ok());
        for bad in [vec![], vec![0.0], vec![-5.0], vec![150.0], vec![f64::NAN], vec![20.0, 20.0]] {
            let e = validate_lookaheads_ms("predict_ms", &bad).unwrap_err().to_string();
            assert!(e.contains("predict_ms"), "{e}");
        }
    }
}
