//! Scoring a closed-loop run as it goes, in memory that does not grow with the run's length.
//!
//! [`StreamScorer`] is an [`EstimateSink`]: fed each estimate with the truth at its time, it keeps
//! running sums, maxima and per-axis running moments, and a bounded block of recent samples for
//! the noise high-pass. It computes every figure the array reference
//! (`hiball.metrics.summarize`, Python) reports for one ball, with the same definitions and
//! windows:
//!
//! * position error `|p_est - p_true|` and orientation error `2 atan2(|v|, |w|)` of
//!   `q_true^-1 q_est`: RMS and peak over the estimates after the convergence window;
//! * the §6.2.2 error metric over the same estimates (8 points on a cube's corners, each
//!   `point_distance_m` from the ball centre): `rss`, `peak`, `rms`, and the mean and peak of the
//!   per-estimate sum over points;
//! * noise (§6.1.2): for a still ball the plain per-axis standard deviation of the estimates
//!   (orientation as rotation vectors from the truth); for a moving one the content above
//!   `cutoff_hz` of the tracking error (truth as reference) and, truth-free, of the estimates
//!   themselves (orientation relative to the low-passed estimate), each leaving out `edge_s` at
//!   both ends; RMS over axes of the per-axis standard deviations;
//! * the lock figures of [`crate::RunMetrics`], exactly as [`crate::RunLog::metrics`] defines them;
//! * the updates per LED (for the LED-calibration figures) and, optionally, the figures per equal
//!   time bin of the run (drift over a long run).
//!
//! **Windows.** The convergence window is `min(settle_s, span / 4)` and the noise filter's edge
//! `min(edge_s, (span - settle) / 4)`, `span` the ball's first-to-last estimate time. Both are
//! certain once the span passes `max(4 settle_s, settle_s + 4 edge_s)` (5 s by default); until then
//! the ball's samples are held (a few seconds' worth) and, if the run ends first, scored whole.
//!
//! **The high-pass, block-wise.** The reference filters the whole record at once: the samples,
//! resampled linearly onto a uniform grid at their mean rate, are low-passed by the zero-phase
//! (forward-backward) Butterworth filter and read back at the sample times; the residual is the
//! noise. Here the same is done on overlapping blocks of `block_s + 2 margin_s` seconds (each at
//! its own mean rate), and from each block only the samples more than `margin_s` from its inner
//! edges are kept: the filter's response to a block's cut has decayed by then (its impulse
//! response falls by about 14 time constants in 3 s at 2 Hz). The record's own first and last
//! samples are filtered as the reference filters them (point-reflection padding). Memory: one block.
//! Measured against the whole-record figure on the same runs: 1.3e-6 relative (1.2e-5 per axis)
//! on a 60 s vigorous run with the default blocks, 2.7e-5 with 4 s blocks on a 14 s walk (the
//! tests in `tests/score.rs` and the Python `tests/test_streamed_score.py` hold it).
//!
//! Moments use Welford's running update (the reference uses two passes); sums are plain `f64`.
//! No percentiles are reported, so no reservoir is kept.

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use hiball_models::motion::{butterworth_low_pass, filtfilt, format_tum, Trajectory};
use hiball_models::{Error, Result};
use hiball_tracking::session::{EstimateSink, SessionSummary, Step};
use hiball_tracking::tracker::{Estimate, Tracker};

use crate::run::{MeanMax, RunMetrics};

/// What and how a [`StreamScorer`] scores. The defaults are the array reference's
/// (`hiball.metrics`: `DEFAULT_POINT_DISTANCE_M`, `HIGHPASS_CUTOFF_HZ`, `FILTER_ORDER`, and
/// `summarize`'s `settle_s` and `edge_s`); a test holds them equal.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScoreOptions {
    /// The ball whose pose figures are scored (counts and lock figures cover every ball).
    pub ball: u8,
    /// The ball holds still: noise is the plain standard deviation, not the high-pass.
    pub stationary: bool,
    /// Distance of the error-metric points from the ball centre, metres.
    pub point_distance_m: f64,
    /// Convergence time left out of every pose figure, seconds (shrunk for short runs).
    pub settle_s: f64,
    /// Noise-filter edge left out at each end, seconds (shrunk for short runs).
    pub edge_s: f64,
    /// Noise is what lies above this frequency (§6.1.2), Hz.
    pub cutoff_hz: f64,
    /// Butterworth order of the low-pass each way.
    pub filter_order: usize,
    /// Samples kept from each high-pass block, seconds. Chosen: 30 s of estimates (~110,000
    /// at 3,700 cycles/s) is ~16 MB of block, and the margins cost 20 % extra filtering.
    pub block_s: f64,
    /// Filtered but discarded at each inner edge of a block, seconds (at least `edge_s`).
    /// Chosen: 3 s, the reflection padding the filter itself uses at 2 Hz (6 periods).
    pub margin_s: f64,
    /// Number of equal time bins over `bin_span_s` with their own figures (0: none).
    pub bins: usize,
    /// The time the bins cover from the run's start, seconds (the run's planned duration).
    pub bin_span_s: f64,
}

/// Distance of the error metric's 8 points from the ball's centre, metres (§6.2.2: "a set of
/// points fixed relative to the HiBall"; 1 m, the scale of a head-mounted display's optics).
pub const ERROR_METRIC_POINT_DISTANCE_M: f64 = 1.0;
/// Every pose figure leaves out this long after a run's first estimate, seconds: the filter's
/// convergence (shrunk for short runs).
pub const ERROR_METRIC_SETTLE_S: f64 = 1.0;

impl Default for ScoreOptions {
    fn default() -> Self {
        ScoreOptions {
            ball: 0,
            stationary: false,
            point_distance_m: ERROR_METRIC_POINT_DISTANCE_M,
            settle_s: ERROR_METRIC_SETTLE_S,
            edge_s: 1.0,
            cutoff_hz: 2.0,
            filter_order: 4,
            block_s: 30.0,
            margin_s: 3.0,
            bins: 0,
            bin_span_s: 0.0,
        }
    }
}

impl ScoreOptions {
    /// Refuse values that cannot score, naming the field.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| -> Result<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(name, format!("must be finite and > 0, got {v}")))
            }
        };
        pos("point_distance_m", self.point_distance_m)?;
        pos("cutoff_hz", self.cutoff_hz)?;
        pos("block_s", self.block_s)?;
        for (name, v) in [("settle_s", self.settle_s), ("edge_s", self.edge_s), ("margin_s", self.margin_s)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(name, format!("must be finite and >= 0, got {v}")));
            }
        }
        if self.margin_s < self.edge_s {
            return Err(Error::invalid("margin_s", format!("must be at least edge_s ({} s), got {} s", self.edge_s, self.margin_s)));
        }
        if !(1..=16).contains(&self.filter_order) {
            return Err(Error::invalid("filter_order", format!("{} is not in 1..=16", self.filter_order)));
        }
        if self.bins > 100_000 {
            return Err(Error::invalid("bins", format!("at most 100000, got {}", self.bins)));
        }
        if self.bins > 0 && !(self.bin_span_s.is_finite() && self.bin_span_s > 0.0) {
            return Err(Error::invalid("bin_span_s", format!("must be finite and > 0 with bins, got {}", self.bin_span_s)));
        }
        Ok(())
    }

    /// The span after which both windows are certain (see the module docs).
    fn certain_after_s(&self) -> f64 {
        (4.0 * self.settle_s).max(self.settle_s + 4.0 * self.edge_s)
    }

    /// `(settle, edge)` for a ball whose estimates span `span_s` (the reference's `windows`).
    pub fn windows(&self, span_s: f64) -> (f64, f64) {
        let settle = self.settle_s.min(0.25 * span_s);
        let edge = self.edge_s.min(0.25 * (span_s - settle));
        (settle, edge)
    }
}

/// The §6.2.2 error metric over the scored estimates, metres (`None` when there were none).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ErrorMetricScore {
    /// `sqrt(sum_kj d_kj^2)`.
    pub rss_m: Option<f64>,
    /// `max_kj d_kj`.
    pub peak_m: Option<f64>,
    /// `sqrt(mean_kj d_kj^2)`.
    pub rms_m: Option<f64>,
    /// Mean over estimates of `sum_j d_kj`.
    pub sum_mean_m: Option<f64>,
    /// Peak over estimates of `sum_j d_kj`.
    pub sum_peak_m: Option<f64>,
    /// Number of points.
    pub points: usize,
}

/// Which noise figure was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NoiseKind {
    /// Plain standard deviation of a still ball's estimates.
    Stationary,
    /// Content above the cutoff, the truth as reference.
    Highpass,
    /// Content above the cutoff, the low-passed estimate as reference (no truth used).
    HighpassTruthFree,
    /// A still ball with fewer than 2 estimates after convergence.
    TooShortStationary,
    /// A moving ball whose run leaves less than `2 / cutoff_hz` after the windows.
    TooShortHighpass,
}

/// A noise figure: per-axis standard deviations (metres, radians) and their RMS over axes.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct NoiseScore {
    /// How it was computed.
    pub kind: NoiseKind,
    /// `sqrt(mean over axes of std^2)`, metres (`None` when too short).
    pub position_std_m: Option<f64>,
    /// Per axis, metres.
    pub position_std_m_per_axis: Option<[f64; 3]>,
    /// As for position, radians (rotation vectors).
    pub orientation_std_rad: Option<f64>,
    /// Per axis, radians.
    pub orientation_std_rad_per_axis: Option<[f64; 3]>,
    /// Samples in the standard deviation.
    pub samples: u64,
    /// Mean sample rate of the high-passed series, Hz (`None` for the plain standard deviation).
    pub rate_hz: Option<f64>,
}

/// The figures of one equal time bin of the run (estimates of the scored ball after convergence).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct BinScore {
    /// Bin start from the run's start, seconds.
    pub from_s: f64,
    /// Bin end from the run's start, seconds.
    pub to_s: f64,
    /// Estimates scored in the bin.
    pub estimates: u64,
    /// Fraction of them marked locked (`None` when empty).
    pub locked_fraction: Option<f64>,
    /// Estimates marked not locked whose predecessor was locked (losses of lock seen in the log).
    pub lock_losses: u64,
    /// Position RMSE, metres.
    pub position_rmse_m: Option<f64>,
    /// Position peak, metres.
    pub position_peak_m: Option<f64>,
    /// Orientation RMSE, radians.
    pub orientation_rmse_rad: Option<f64>,
    /// Error-metric RMS point distance, metres.
    pub error_metric_rms_m: Option<f64>,
    /// Error-metric peak point distance, metres.
    pub error_metric_peak_m: Option<f64>,
}

/// Everything a [`StreamScorer`] computed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct RunScore {
    /// The scored ball.
    pub ball: u8,
    /// Estimates of every ball.
    pub estimates: u64,
    /// ... of which fused a measurement (`kind` updated).
    pub updated: u64,
    /// Estimates of the scored ball.
    pub ball_estimates: u64,
    /// Fraction of the scored ball's estimates marked locked.
    pub locked_fraction: Option<f64>,
    /// The scored ball's first-to-last estimate time, seconds.
    pub span_s: f64,
    /// Convergence window used, seconds.
    pub settle_s: f64,
    /// Noise-filter edge used, seconds.
    pub edge_s: f64,
    /// Estimates after convergence (those the pose figures cover).
    pub scored: u64,
    /// Position RMSE, metres.
    pub position_rmse_m: Option<f64>,
    /// Position peak, metres.
    pub position_peak_m: Option<f64>,
    /// Orientation RMSE, radians.
    pub orientation_rmse_rad: Option<f64>,
    /// Orientation peak, radians.
    pub orientation_peak_rad: Option<f64>,
    /// The §6.2.2 error metric.
    pub error_metric: ErrorMetricScore,
    /// Noise: the plain standard deviation (still) or the high-pass with the truth as reference.
    pub noise: NoiseScore,
    /// Truth-free high-pass noise (moving balls only).
    pub noise_truth_free: Option<NoiseScore>,
    /// Updates (fused measurements, every ball) per LED id, up to the largest id measured.
    pub led_updates: Vec<u64>,
    /// Lock figures, as [`crate::RunLog::metrics`].
    pub lock: RunMetrics,
    /// Per equal time bin (empty unless asked).
    pub bins: Vec<BinScore>,
    /// High-pass blocks filtered.
    pub highpass_blocks: u64,
    /// The noise cutoff used, Hz.
    pub cutoff_hz: f64,
}

// --- small quaternion helpers on [x, y, z, w], as the array reference writes them -------------

fn qmul(a: &[f64; 4], b: &[f64; 4]) -> [f64; 4] {
    let (av, aw) = ([a[0], a[1], a[2]], a[3]);
    let (bv, bw) = ([b[0], b[1], b[2]], b[3]);
    let c = [av[1] * bv[2] - av[2] * bv[1], av[2] * bv[0] - av[0] * bv[2], av[0] * bv[1] - av[1] * bv[0]];
    [aw * bv[0] + bw * av[0] + c[0], aw * bv[1] + bw * av[1] + c[1], aw * bv[2] + bw * av[2] + c[2], aw * bw - (av[0] * bv[0] + av[1] * bv[1] + av[2] * bv[2])]
}

fn qconj(q: &[f64; 4]) -> [f64; 4] {
    [-q[0], -q[1], -q[2], q[3]]
}

/// Rotation vector (axis times angle in `[0, pi]`) of a unit quaternion.
fn rotvec(q: &[f64; 4]) -> [f64; 3] {
    let q = if q[3] < 0.0 { [-q[0], -q[1], -q[2], -q[3]] } else { *q };
    let s = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
    let angle = 2.0 * s.atan2(q[3]);
    let scale = if s > 1e-12 { angle / s } else { 2.0 };
    [q[0] * scale, q[1] * scale, q[2] * scale]
}

fn qrotate(q: &[f64; 4], v: &[f64; 3]) -> [f64; 3] {
    let u = [q[0], q[1], q[2]];
    let w = q[3];
    let cross = |a: &[f64; 3], b: &[f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let t0 = cross(&u, v);
    let t = [2.0 * t0[0], 2.0 * t0[1], 2.0 * t0[2]];
    let c = cross(&u, &t);
    [v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2]]
}

fn pose_parts(p: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let v = p.translation.vector;
    let q = p.rotation;
    ([v.x, v.y, v.z], [q.i, q.j, q.k, q.w])
}

/// The 8 corners of a cube centred on the ball, each `distance_m` from its centre.
pub fn cube_points(distance_m: f64) -> [[f64; 3]; 8] {
    let s = distance_m / 3f64.sqrt();
    let mut out = [[0.0; 3]; 8];
    let mut k = 0;
    for x in [-s, s] {
        for y in [-s, s] {
            for z in [-s, s] {
                out[k] = [x, y, z];
                k += 1;
            }
        }
    }
    out
}

// --- running accumulators ---------------------------------------------------------------------

/// Running mean and second moment (Welford), population variance.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Moments {
    fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }
    fn std(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.m2 / self.n as f64).max(0.0).sqrt()
        }
    }
}

/// Per-axis moments of a position and a rotation-vector series.
#[derive(Debug, Clone, Copy, Default)]
struct AxisMoments {
    pos: [Moments; 3],
    rot: [Moments; 3],
}

impl AxisMoments {
    fn push(&mut self, p: &[f64; 3], r: &[f64; 3]) {
        for a in 0..3 {
            self.pos[a].push(p[a]);
            self.rot[a].push(r[a]);
        }
    }
    fn noise(&self, kind: NoiseKind, rate_hz: Option<f64>) -> NoiseScore {
        let axes = |m: &[Moments; 3]| [m[0].std(), m[1].std(), m[2].std()];
        let rms = |s: [f64; 3]| ((s[0] * s[0] + s[1] * s[1] + s[2] * s[2]) / 3.0).sqrt();
        let (ps, rs) = (axes(&self.pos), axes(&self.rot));
        NoiseScore { kind, position_std_m: Some(rms(ps)), position_std_m_per_axis: Some(ps), orientation_std_rad: Some(rms(rs)), orientation_std_rad_per_axis: Some(rs), samples: self.pos[0].n, rate_hz }
    }
}

fn too_short(kind: NoiseKind) -> NoiseScore {
    NoiseScore { kind, position_std_m: None, position_std_m_per_axis: None, orientation_std_rad: None, orientation_std_rad_per_axis: None, samples: 0, rate_hz: None }
}

fn max_opt(m: Option<f64>, v: f64) -> Option<f64> {
    Some(m.map_or(v, |m| m.max(v)))
}

/// Sums and maxima of the pose errors and the error metric.
#[derive(Debug, Clone, Copy, Default)]
struct PoseSums {
    n: u64,
    locked: u64,
    pos2: f64,
    pos_max: Option<f64>,
    ori2: f64,
    ori_max: Option<f64>,
    d2: f64,
    d_max: Option<f64>,
    s_sum: f64,
    s_max: Option<f64>,
}

impl PoseSums {
    fn rms(sum: f64, n: u64) -> Option<f64> {
        (n > 0).then(|| (sum / n as f64).sqrt())
    }
}

/// One estimate of the scored ball, with its truth.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t: f64,
    p: [f64; 3],
    q: [f64; 4],
    pt: [f64; 3],
    qt: [f64; 4],
    locked: bool,
}

/// One row of a high-pass block: time and the channels filtered (error 3, error rotation vector
/// 3, position 3, sign-continuous quaternion 4), and the quaternion itself.
#[derive(Debug, Clone, Copy)]
struct Row {
    t: f64,
    ch: [f64; CHANNELS],
    q: [f64; 4],
}

const CHANNELS: usize = 13;

/// Linear interpolation of `(xs, ys)` (xs increasing) at increasing points `at`, clamped at the
/// ends (as `numpy.interp`).
fn interp_sorted(at: impl Iterator<Item = f64>, xs: &[f64], ys: &[f64], out: &mut Vec<f64>) {
    out.clear();
    let n = xs.len();
    let mut i = 0usize;
    for x in at {
        if x <= xs[0] {
            out.push(ys[0]);
            continue;
        }
        if x >= xs[n - 1] {
            out.push(ys[n - 1]);
            continue;
        }
        while i + 1 < n && xs[i + 1] <= x {
            i += 1;
        }
        // xs[i] <= x < xs[i + 1]
        let (x0, x1) = (xs[i], xs[i + 1]);
        let f = (x - x0) / (x1 - x0);
        out.push(ys[i] + f * (ys[i + 1] - ys[i]));
    }
}

/// The block-wise high-pass of the moving ball's series (see the module docs).
#[derive(Debug)]
struct Highpass {
    cutoff_hz: f64,
    order: usize,
    block_s: f64,
    margin_s: f64,
    buf: Vec<Row>,
    /// Time of the last row whose residual was taken (`None`: none yet, the record's start).
    emitted_to: Option<f64>,
    /// The edge left out at both ends of the record, seconds.
    edge: f64,
    /// Keep residuals at `t >= keep_from` (the record's first time plus the edge).
    keep_from: f64,
    truth: AxisMoments,
    free: AxisMoments,
    blocks: u64,
    /// Samples and time span of the whole series, for its mean rate.
    n: u64,
    t_first: f64,
    t_last: f64,
    /// Sign continuity of the quaternions (the previous one as received, and the running flip).
    q_prev: Option<[f64; 4]>,
    flip: f64,
    failed: bool,
}

impl Highpass {
    fn new(o: &ScoreOptions, edge: f64) -> Highpass {
        Highpass {
            cutoff_hz: o.cutoff_hz,
            order: o.filter_order,
            block_s: o.block_s,
            margin_s: o.margin_s,
            buf: Vec::new(),
            emitted_to: None,
            edge,
            keep_from: f64::INFINITY,
            truth: AxisMoments::default(),
            free: AxisMoments::default(),
            blocks: 0,
            n: 0,
            t_first: f64::NAN,
            t_last: f64::NAN,
            q_prev: None,
            flip: 1.0,
            failed: false,
        }
    }

    fn push(&mut self, s: &Sample) {
        if self.n == 0 {
            self.t_first = s.t;
            self.keep_from = s.t + self.edge;
        }
        self.n += 1;
        self.t_last = s.t;
        if let Some(prev) = self.q_prev {
            if prev[0] * s.q[0] + prev[1] * s.q[1] + prev[2] * s.q[2] + prev[3] * s.q[3] < 0.0 {
                self.flip = -self.flip;
            }
        }
        self.q_prev = Some(s.q);
        let f = self.flip;
        let rv = rotvec(&qmul(&qconj(&s.qt), &s.q));
        let ch = [
            s.p[0] - s.pt[0],
            s.p[1] - s.pt[1],
            s.p[2] - s.pt[2],
            rv[0],
            rv[1],
            rv[2],
            s.p[0],
            s.p[1],
            s.p[2],
            f * s.q[0],
            f * s.q[1],
            f * s.q[2],
            f * s.q[3],
        ];
        self.buf.push(Row { t: s.t, ch, q: s.q });
        let span = self.buf.last().map(|r| r.t).unwrap_or(0.0) - self.buf[0].t;
        if span >= self.block_s + 2.0 * self.margin_s {
            self.process(None);
        }
    }

    /// Filter the buffered block; take the residuals of the rows after `emitted_to` up to
    /// `margin_s` before the block's end (or to its end at `last = Some(t_last)`, the record's
    /// end); keep the last rows needed as the next block's lead-in.
    fn process(&mut self, last: Option<f64>) {
        let n = self.buf.len();
        if n < 2 {
            return;
        }
        let (t0, tn) = (self.buf[0].t, self.buf[n - 1].t);
        let emit_to = match last {
            Some(t) => t,
            None => tn - self.margin_s,
        };
        let keep_to = match last {
            Some(t) => t - self.edge,
            None => f64::INFINITY,
        };
        let rate = (n - 1) as f64 / (tn - t0);
        let filter = match butterworth_low_pass(self.order, self.cutoff_hz, rate) {
            Ok(f) if n >= 16 => f,
            _ => {
                self.failed = true;
                self.buf.clear();
                return;
            }
        };
        self.blocks += 1;
        let ts: Vec<f64> = self.buf.iter().map(|r| r.t).collect();
        let step = (tn - t0) / (n - 1) as f64;
        let grid: Vec<f64> = (0..n).map(|k| if k == n - 1 { tn } else { t0 + k as f64 * step }).collect();
        // low-passed channels at the sample times
        let mut low = vec![[0.0f64; CHANNELS]; n];
        let mut col = Vec::with_capacity(n);
        let mut on_grid = Vec::with_capacity(n);
        let mut back = Vec::with_capacity(n);
        for c in 0..CHANNELS {
            col.clear();
            col.extend(self.buf.iter().map(|r| r.ch[c]));
            interp_sorted(grid.iter().copied(), &ts, &col, &mut on_grid);
            let lp = filtfilt(&filter, &on_grid);
            interp_sorted(ts.iter().copied(), &grid, &lp, &mut back);
            for (k, v) in back.iter().enumerate() {
                low[k][c] = *v;
            }
        }
        let from = self.emitted_to;
        for (k, r) in self.buf.iter().enumerate() {
            if from.is_some_and(|f| r.t <= f) || r.t > emit_to {
                continue;
            }
            if r.t < self.keep_from || r.t > keep_to {
                continue;
            }
            let l = &low[k];
            let hp = |c: usize| r.ch[c] - l[c];
            self.truth.push(&[hp(0), hp(1), hp(2)], &[hp(3), hp(4), hp(5)]);
            // the smooth orientation is the low-passed sign-continuous quaternion, normalised
            let qc = [r.ch[9], r.ch[10], r.ch[11], r.ch[12]];
            let sm = [qc[0] - (qc[0] - l[9]), qc[1] - (qc[1] - l[10]), qc[2] - (qc[2] - l[11]), qc[3] - (qc[3] - l[12])];
            let norm = (sm[0] * sm[0] + sm[1] * sm[1] + sm[2] * sm[2] + sm[3] * sm[3]).sqrt();
            let sm = [sm[0] / norm, sm[1] / norm, sm[2] / norm, sm[3] / norm];
            let rv = rotvec(&qmul(&qconj(&sm), &r.q));
            self.free.push(&[hp(6), hp(7), hp(8)], &rv);
        }
        self.emitted_to = Some(emit_to);
        // the next block starts `margin_s` before the first row not yet taken
        let lead = emit_to - self.margin_s;
        let first_kept = self.buf.partition_point(|r| r.t < lead);
        self.buf.drain(..first_kept);
    }

    fn finish(&mut self) -> (Option<f64>, bool) {
        let rate = if self.n >= 2 { Some((self.n - 1) as f64 / (self.t_last - self.t_first)) } else { None };
        let t_last = self.t_last;
        self.process(Some(t_last));
        (rate, !self.failed && self.truth.pos[0].n >= 2)
    }
}

/// Lock bookkeeping of every ball: the unlocked intervals of [`crate::RunLog::unlocked_intervals`].
#[derive(Debug, Clone, Default)]
struct Lock {
    started_locked: Vec<bool>,
    start_s: f64,
    open: Vec<Option<f64>>,
    relock_n: usize,
    relock_sum: f64,
    relock_max: Option<f64>,
    intervals: usize,
    unlocked_s: f64,
    max_err_locked_m: Option<f64>,
}

impl Lock {
    fn ensure(&mut self, b: usize) {
        while self.open.len() <= b {
            let k = self.open.len();
            let started = self.started_locked.get(k).copied().unwrap_or(true);
            self.open.push(if started { None } else { Some(self.start_s) });
        }
    }

    fn push(&mut self, b: usize, t: f64, locked: bool, err_m: f64) {
        self.ensure(b);
        match (self.open[b], locked) {
            (Some(from), true) => {
                let d = t - from;
                self.relock_n += 1;
                self.relock_sum += d;
                self.relock_max = max_opt(self.relock_max, d);
                self.intervals += 1;
                self.unlocked_s += d;
                self.open[b] = None;
            }
            (None, false) => self.open[b] = Some(t),
            _ => {}
        }
        if locked {
            self.max_err_locked_m = max_opt(self.max_err_locked_m, err_m);
        }
    }

    fn metrics(&mut self, end_s: f64, acquisitions: usize, acquisitions_locked: usize) -> RunMetrics {
        let n = self.started_locked.len();
        if n > 0 {
            self.ensure(n - 1);
        }
        let mut unlocked = self.unlocked_s;
        let mut at_end = 0;
        for from in self.open.iter().flatten() {
            unlocked += end_s.max(*from) - from;
            at_end += 1;
        }
        let n_balls = n.max(1);
        let total = (end_s - self.start_s) * n_balls as f64;
        let unlocked = unlocked + 0.0;
        RunMetrics {
            acquisitions,
            acquisitions_locked,
            time_to_lock_s: if self.relock_n == 0 { MeanMax::default() } else { MeanMax { mean: Some(self.relock_sum / self.relock_n as f64), max: self.relock_max } },
            unlocked_intervals: self.intervals + at_end,
            time_unlocked_s: unlocked,
            unlocked_at_end: at_end,
            max_error_while_locked_mm: self.max_err_locked_m.map(|e| e * 1e3),
            locked_fraction: if total > 0.0 { (1.0 - unlocked / total).clamp(0.0, 1.0) } else { 0.0 },
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct BinSums {
    sums: PoseSums,
    lock_losses: u64,
}

/// The streaming scorer: an [`EstimateSink`] (or fed by hand with [`StreamScorer::push`]); its
/// memory is bounded by one high-pass block and a few seconds of start-up samples, whatever the
/// run's length. See the module docs.
#[derive(Debug)]
pub struct StreamScorer {
    opts: ScoreOptions,
    points: [[f64; 3]; 8],
    estimates: u64,
    updated: u64,
    led_updates: Vec<u64>,
    lock: Lock,
    end_s: Option<f64>,
    acquisitions: (usize, usize),
    // the scored ball
    n: u64,
    n_locked: u64,
    t_first: f64,
    t_last: f64,
    pending: Vec<Sample>,
    windows: Option<(f64, f64)>,
    sums: PoseSums,
    still: AxisMoments,
    highpass: Option<Highpass>,
    bins: Vec<BinSums>,
    bin_prev_locked: Option<bool>,
    last_error: Option<String>,
}

impl StreamScorer {
    /// A scorer for a run starting at lab time `start_s` with the balls' lock at the start
    /// (`started_locked`, as [`crate::RunLog::started_locked`]).
    pub fn new(opts: ScoreOptions, start_s: f64, started_locked: Vec<bool>) -> Result<StreamScorer> {
        opts.validate()?;
        let bins = vec![BinSums::default(); opts.bins];
        Ok(StreamScorer {
            points: cube_points(opts.point_distance_m),
            opts,
            estimates: 0,
            updated: 0,
            led_updates: Vec::new(),
            lock: Lock { started_locked, start_s, ..Lock::default() },
            end_s: None,
            acquisitions: (0, 0),
            n: 0,
            n_locked: 0,
            t_first: f64::NAN,
            t_last: f64::NAN,
            pending: Vec::new(),
            windows: None,
            sums: PoseSums::default(),
            still: AxisMoments::default(),
            highpass: None,
            bins,
            bin_prev_locked: None,
            last_error: None,
        })
    }

    /// Feed one estimate with the truth at its time.
    pub fn push(&mut self, e: &Estimate, truth: &Isometry3<f64>) -> Result<()> {
        let led = (e.kind.code() == 0).then(|| e.choice.map(|c| c.led.0)).flatten();
        self.push_parts(e.t_s, e.ball, &e.world_from_ball, truth, e.locked, e.kind.code() == 0, led)
    }

    /// Feed one estimate given by its parts: time, ball, estimated and true pose, whether it
    /// was marked locked, whether it fused a measurement (`updated`) and of which LED.
    #[allow(clippy::too_many_arguments)]
    pub fn push_parts(&mut self, t_s: f64, ball: u8, estimate: &Isometry3<f64>, truth: &Isometry3<f64>, locked: bool, updated: bool, led: Option<u32>) -> Result<()> {
        let (p, q) = pose_parts(estimate);
        let (pt, qt) = pose_parts(truth);
        let err_m = ((p[0] - pt[0]).powi(2) + (p[1] - pt[1]).powi(2) + (p[2] - pt[2]).powi(2)).sqrt();
        self.estimates += 1;
        if updated {
            self.updated += 1;
            if let Some(i) = led {
                let i = i as usize;
                if i >= self.led_updates.len() {
                    self.led_updates.resize(i + 1, 0);
                }
                self.led_updates[i] += 1;
            }
        }
        self.lock.push(ball as usize, t_s, locked, err_m);
        if ball != self.opts.ball {
            return Ok(());
        }
        if self.n > 0 && !(t_s > self.t_last) {
            let msg = format!("estimate times of ball {} are not strictly increasing ({} after {})", ball, t_s, self.t_last);
            self.last_error = Some(msg.clone());
            return Err(Error::invalid("run score", msg));
        }
        if self.n == 0 {
            self.t_first = t_s;
        }
        self.n += 1;
        self.n_locked += locked as u64;
        self.t_last = t_s;
        let s = Sample { t: t_s, p, q, pt, qt, locked };
        match self.windows {
            Some(_) => self.score(&s),
            None => {
                self.pending.push(s);
                if t_s - self.t_first >= self.opts.certain_after_s() {
                    self.resolve(self.opts.settle_s, self.opts.edge_s);
                }
            }
        }
        Ok(())
    }

    fn resolve(&mut self, settle: f64, edge: f64) {
        self.windows = Some((settle, edge));
        if !self.opts.stationary {
            self.highpass = Some(Highpass::new(&self.opts, edge));
        }
        for s in std::mem::take(&mut self.pending) {
            self.score(&s);
        }
    }

    /// Score one sample of the scored ball once the windows are known.
    fn score(&mut self, s: &Sample) {
        let (settle, _) = self.windows.expect("windows resolved");
        if s.t < self.t_first + settle {
            return;
        }
        let e2 = (0..3).map(|k| (s.p[k] - s.pt[k]).powi(2)).sum::<f64>();
        let d = qmul(&qconj(&s.qt), &s.q);
        let ori = 2.0 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().atan2(d[3].abs());
        let (mut d2, mut dmax, mut dsum) = (0.0, 0.0f64, 0.0);
        for c in &self.points {
            let a = qrotate(&s.q, c);
            let b = qrotate(&s.qt, c);
            let dd = ((a[0] + s.p[0]) - (b[0] + s.pt[0])).powi(2) + ((a[1] + s.p[1]) - (b[1] + s.pt[1])).powi(2) + ((a[2] + s.p[2]) - (b[2] + s.pt[2])).powi(2);
            d2 += dd;
            dmax = dmax.max(dd.sqrt());
            dsum += dd.sqrt();
        }
        let add = |m: &mut PoseSums| {
            m.n += 1;
            m.locked += s.locked as u64;
            m.pos2 += e2;
            m.pos_max = max_opt(m.pos_max, e2.sqrt());
            m.ori2 += ori * ori;
            m.ori_max = max_opt(m.ori_max, ori);
            m.d2 += d2;
            m.d_max = max_opt(m.d_max, dmax);
            m.s_sum += dsum;
            m.s_max = max_opt(m.s_max, dsum);
        };
        add(&mut self.sums);
        if !self.bins.is_empty() {
            let w = self.opts.bin_span_s / self.bins.len() as f64;
            let k = (((s.t - self.lock.start_s) / w).floor().max(0.0) as usize).min(self.bins.len() - 1);
            add(&mut self.bins[k].sums);
            if self.bin_prev_locked == Some(true) && !s.locked {
                self.bins[k].lock_losses += 1;
            }
            self.bin_prev_locked = Some(s.locked);
        }
        if self.opts.stationary {
            let rv = rotvec(&qmul(&qconj(&s.qt), &s.q));
            self.still.push(&s.p, &rv);
        } else if let Some(h) = self.highpass.as_mut() {
            h.push(s);
        }
    }

    /// The figures, once the run has ended at lab time `end_s` with these acquisitions (all,
    /// and those that locked). An error when the scored ball has no estimate.
    pub fn finish_at(&mut self, end_s: f64, acquisitions: usize, acquisitions_locked: usize) -> Result<RunScore> {
        if let Some(msg) = &self.last_error {
            return Err(Error::invalid("run score", msg.clone()));
        }
        if self.n == 0 {
            return Err(Error::invalid("run score", format!("the run has no estimates for ball {}", self.opts.ball)));
        }
        let span = self.t_last - self.t_first;
        if self.windows.is_none() {
            let (settle, edge) = self.opts.windows(span);
            self.resolve(settle, edge);
        }
        let (settle, edge) = self.windows.expect("resolved");
        let m = self.sums;
        let em = ErrorMetricScore {
            rss_m: (m.n > 0).then(|| m.d2.sqrt()),
            peak_m: m.d_max,
            rms_m: PoseSums::rms(m.d2, m.n * 8),
            sum_mean_m: (m.n > 0).then(|| m.s_sum / m.n as f64),
            sum_peak_m: m.s_max,
            points: 8,
        };
        let (noise, free, blocks) = if self.opts.stationary {
            let noise = if m.n >= 2 { self.still.noise(NoiseKind::Stationary, None) } else { too_short(NoiseKind::TooShortStationary) };
            (noise, None, 0)
        } else {
            let h = self.highpass.as_mut().expect("a moving ball has a high-pass");
            let (rate, ok) = h.finish();
            if span - settle - 2.0 * edge >= 2.0 / self.opts.cutoff_hz && ok {
                (h.truth.noise(NoiseKind::Highpass, rate), Some(h.free.noise(NoiseKind::HighpassTruthFree, rate)), h.blocks)
            } else {
                (too_short(NoiseKind::TooShortHighpass), Some(too_short(NoiseKind::TooShortHighpass)), h.blocks)
            }
        };
        let w = if self.bins.is_empty() { 0.0 } else { self.opts.bin_span_s / self.bins.len() as f64 };
        let bins = self
            .bins
            .iter()
            .enumerate()
            .map(|(k, b)| {
                let s = &b.sums;
                BinScore {
                    from_s: k as f64 * w,
                    to_s: (k + 1) as f64 * w,
                    estimates: s.n,
                    locked_fraction: (s.n > 0).then(|| s.locked as f64 / s.n as f64),
                    lock_losses: b.lock_losses,
                    position_rmse_m: PoseSums::rms(s.pos2, s.n),
                    position_peak_m: s.pos_max,
                    orientation_rmse_rad: PoseSums::rms(s.ori2, s.n),
                    error_metric_rms_m: PoseSums::rms(s.d2, s.n * 8),
                    error_metric_peak_m: s.d_max,
                }
            })
            .collect();
        Ok(RunScore {
            ball: self.opts.ball,
            estimates: self.estimates,
            updated: self.updated,
            ball_estimates: self.n,
            locked_fraction: Some(self.n_locked as f64 / self.n as f64),
            span_s: span,
            settle_s: settle,
            edge_s: edge,
            scored: m.n,
            position_rmse_m: PoseSums::rms(m.pos2, m.n),
            position_peak_m: m.pos_max,
            orientation_rmse_rad: PoseSums::rms(m.ori2, m.n),
            orientation_peak_rad: m.ori_max,
            error_metric: em,
            noise,
            noise_truth_free: free,
            led_updates: self.led_updates.clone(),
            lock: self.lock.metrics(end_s, acquisitions, acquisitions_locked),
            bins,
            highpass_blocks: blocks,
            cutoff_hz: self.opts.cutoff_hz,
        })
    }

    /// [`StreamScorer::finish_at`] with the end time and acquisitions the session reported
    /// to [`EstimateSink::finish`] (an error if it has not finished).
    pub fn finish(&mut self) -> Result<RunScore> {
        let end = self.end_s.ok_or_else(|| Error::invalid("run score", "the session has not finished"))?;
        let (a, l) = self.acquisitions;
        self.finish_at(end, a, l)
    }
}

impl EstimateSink for StreamScorer {
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let truth = step.truth.ok_or_else(|| Error::invalid("run score", "scoring needs the simulator's truth"))?;
        self.push(step.estimate, &truth)
    }

    fn finish(&mut self, tracker: &Tracker, summary: &SessionSummary) -> Result<()> {
        self.end_s = Some(summary.end_s);
        let acq = tracker.acquisitions();
        self.acquisitions = (acq.len(), acq.iter().filter(|a| a.locked).count());
        Ok(())
    }
}

// --- TUM files written as the run goes ------------------------------------------------------------

/// One TUM file being written under a temporary name beside its final one.
#[derive(Debug)]
struct TumFile {
    tmp: PathBuf,
    target: PathBuf,
    out: Option<std::io::BufWriter<std::fs::File>>,
    prev_q: Option<[f64; 4]>,
    /// CRC-32C of everything written, for the checksum line `commit` ends the file with.
    crc: Option<hiball_models::files::Crc32c>,
    line: String,
}

impl TumFile {
    fn create(target: PathBuf, header: &str) -> Result<TumFile> {
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = target.file_name().ok_or_else(|| Error::invalid("path", format!("{} has no file name", target.display())))?.to_string_lossy().into_owned();
        let mut attempt = 0;
        let (tmp, f) = loop {
            // exclusive (O_EXCL) under an unpredictable name: a planted file or link is never followed
            let tmp = dir.join(format!(".{name}.tmp-{:016x}", rand::random::<u64>()));
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp) {
                Ok(f) => break (tmp, f),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && attempt < 8 => attempt += 1,
                Err(e) => return Err(Error::io(&target, e)),
            }
        };
        let mut file = TumFile {
            tmp,
            target,
            out: Some(std::io::BufWriter::with_capacity(1 << 16, f)),
            prev_q: None,
            crc: Some(hiball_models::files::Crc32c::default()),
            line: String::with_capacity(256),
        };
        // the format's own header line, as `format_tum` writes it
        let own = format_tum(&Trajectory { t_s: Vec::new(), poses: Vec::new() });
        file.write(header.as_bytes())?;
        file.write(own.as_bytes())?;
        Ok(file)
    }

    fn write(&mut self, bytes: &[u8]) -> Result<()> {
        self.crc.as_mut().expect("open").update(bytes);
        self.out.as_mut().expect("open").write_all(bytes).map_err(|e| Error::io(&self.target, e))
    }

    fn row(&mut self, t: f64, pose: &Isometry3<f64>) -> Result<()> {
        // normalised as a trajectory built from the pose's components is (the tracker's
        // quaternion may be off unit by ~1e-12)
        let unit = nalgebra::UnitQuaternion::new_normalize(*pose.rotation.quaternion());
        let (p, mut q) = pose_parts(&Isometry3::from_parts(pose.translation, unit));
        if let Some(qp) = self.prev_q {
            if qp[0] * q[0] + qp[1] * q[1] + qp[2] * q[2] + qp[3] * q[3] < 0.0 {
                q = [-q[0], -q[1], -q[2], -q[3]];
            }
        }
        self.prev_q = Some(q);
        let mut line = std::mem::take(&mut self.line);
        line.clear();
        {
            use std::fmt::Write as _;
            let _ = writeln!(line, "{} {} {} {} {} {} {} {}", t, p[0], p[1], p[2], q[0], q[1], q[2], q[3]);
        }
        let r = self.write(line.as_bytes());
        self.line = line;
        r
    }

    fn commit(&mut self) -> Result<()> {
        // the checksum line (`hiball_models::files`) that `read_tum` checks
        let sum = self.crc.take().expect("open").line();
        self.out.as_mut().expect("open").write_all(sum.as_bytes()).map_err(|e| Error::io(&self.target, e))?;
        let w = self.out.take().expect("open");
        let f = w.into_inner().map_err(|e| Error::io(&self.target, e.into_error()))?;
        f.sync_all().map_err(|e| Error::io(&self.target, e))?;
        drop(f);
        std::fs::rename(&self.tmp, &self.target).map_err(|e| Error::io(&self.target, e))?;
        Ok(())
    }
}

impl Drop for TumFile {
    fn drop(&mut self) {
        // not committed: nothing half-written stays behind
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes one ball's estimates and the truth beside them as TUM files (`estimate.tum`,
/// `truth.tum`: `t tx ty tz qx qy qz qw`, `world_from_ball`, quaternion signs continuous) as the
/// run goes. Each is written to an exclusive, unpredictably named temporary file in the folder,
/// ends with the checksum line of `hiball_models::files` (CRC-32C of every byte before it,
/// checked by `read_tum`), and is renamed to its name by [`TumSink::commit`]; dropped uncommitted (an error), the
/// temporary files are removed and nothing exists under the final names.
#[derive(Debug)]
pub struct TumSink {
    ball: u8,
    estimate: TumFile,
    truth: TumFile,
    last_t: Option<f64>,
    rows: u64,
}

impl TumSink {
    /// Start writing `dir/estimate.tum` and `dir/truth.tum` for ball `ball`, each beginning
    /// with `header` (comment lines, each starting with `#` and ending with a newline).
    pub fn create(dir: &Path, ball: u8, header: &str) -> Result<TumSink> {
        if header.lines().any(|l| !l.starts_with('#')) || !(header.is_empty() || header.ends_with('\n')) {
            return Err(Error::invalid("TUM header", "every line must be a '#' comment ending with a newline"));
        }
        let estimate = TumFile::create(dir.join("estimate.tum"), header)?;
        let truth = TumFile::create(dir.join("truth.tum"), header)?;
        Ok(TumSink { ball, estimate, truth, last_t: None, rows: 0 })
    }

    /// The final paths `(estimate, truth)`.
    pub fn paths(&self) -> (PathBuf, PathBuf) {
        (self.estimate.target.clone(), self.truth.target.clone())
    }

    /// Rows written per file.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Finish both files and move them to their names (an error if the ball had no estimate).
    pub fn commit(mut self) -> Result<(PathBuf, PathBuf)> {
        if self.rows == 0 {
            return Err(Error::invalid("run", format!("the run has no estimates for ball {}", self.ball)));
        }
        self.estimate.commit()?;
        self.truth.commit()?;
        Ok(self.paths())
    }
}

impl EstimateSink for TumSink {
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let e = step.estimate;
        if e.ball != self.ball {
            return Ok(());
        }
        let truth = step.truth.ok_or_else(|| Error::invalid("truth.tum", "a closed-loop run needs the simulator's truth"))?;
        if let Some(prev) = self.last_t {
            if !(e.t_s > prev) {
                return Err(Error::invalid("estimate.tum", format!("estimate times of ball {} are not strictly increasing ({} after {prev})", e.ball, e.t_s)));
            }
        }
        self.last_t = Some(e.t_s);
        self.estimate.row(e.t_s, &e.world_from_ball)?;
        self.truth.row(e.t_s, &truth)?;
        self.rows += 1;
        Ok(())
    }
}
