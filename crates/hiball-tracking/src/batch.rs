//! Batch adjustment of a recorded session: every reading at once, solved for the balls'
//! continuous-time trajectories and (for a survey) every LED position together — the bundle
//! adjustment of the ceiling (`hiball survey`) and, with the LEDs held, the smoother that gives
//! the best trajectory the readings allow (`hiball smooth`).
//!
//! **Model.** Each reading is the filter's (§5.3): the measured sensor coordinates made ideal by
//! the runtime camera model ([`CameraModel::ideal_from_measured`]), predicted by eq. (3)–(4)
//! ([`measurement_jacobian`]) from the ball's pose at the reading's time and the LED's position,
//! with the reading's own predicted variance plus the filter's floor
//! ([`crate::filter::FilterParams::measurement_variance_floor_m2`]). A ball's trajectory is a
//! chain of poses (knots) at a fixed rate ([`BatchOptions::knot_rate_hz`]); the pose at a
//! reading's time is interpolated on SE(3) between the two knots around it (position linearly,
//! orientation along the geodesic, `R = R_k·Exp(α·Log(R_kᵀR_{k+1}))`, with its exact Jacobians).
//! The motion prior is the filter's own process model, white noise on acceleration (and on
//! angular acceleration) with the filter's tuned spectral densities: each knot's second
//! difference `p_{k+1} − 2p_k + p_{k−1}` has variance `⅔·q·Δt³` per axis (the integral of the
//! triangular kernel), the rotation's `Log(R_kᵀR_{k+1}) − Log(R_{k−1}ᵀR_k)` likewise. A gap in a
//! ball's tracking (no locked estimate for [`BatchOptions::max_gap_s`]) starts a new chain.
//!
//! **Gauge.** Bearings alone do not fix where the map is (its position, rotation and scale). A
//! survey fixes them by a prior on every LED at its design position with the installation σ
//! ([`Gauge::DesignPrior`], the default), or by a few surveyed reference LEDs
//! ([`Gauge::Reference`]); the smoother holds every LED ([`Gauge::Held`]).
//!
//! **Solver.** Levenberg–Marquardt on the whole problem: the normal equations are assembled
//! block by block into one sparse symmetric matrix, factored by `faer`'s sparse Cholesky
//! (supernodal, approximate-minimum-degree ordering, the symbolic factorisation done once and
//! reused), with a robust loss on each reading (Huber at [`BatchOptions::huber_k`] σ, and a
//! reading more than [`BatchOptions::outlier_sigma`] σ off is dropped: the LEPD cannot tell
//! through which lens the light came, so a few readings are gross). The map's covariance is the
//! LED blocks of the inverse of the normal matrix at the solution (exact marginals, solved
//! column by column from the factorisation). The solver never sees a simulator's truth.

use std::time::Instant;

use faer::prelude::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Mat, Side};
use nalgebra::{Isometry3, Matrix3, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::filter::measurement_jacobian;
use crate::filter::{right_jacobian, skew};
use hiball_models::ball::{CameraModel, ViewId};
use hiball_models::{Error, Result};

/// With [`Gauge::Reference`], the prior on every LED that is not a reference, metres per axis:
/// chosen, wide enough to fix nothing the readings measure (a 3 m room), narrow enough that an LED
/// read from one place only keeps a finite depth.
const REFERENCE_FREE_SIGMA_M: f64 = 1.0;

/// One reading: what the measurement chain made of one LED flash seen by one view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Time of the flash, seconds.
    pub t_s: f64,
    /// The ball.
    pub ball: u8,
    /// The view read.
    pub view: ViewId,
    /// The LED flashed.
    pub led: u32,
    /// Measured sensor coordinates, metres.
    pub uv_measured_m: [f64; 2],
    /// Their predicted variance, m².
    pub var_uv_m2: [f64; 2],
}

/// How the map's position, rotation and scale are fixed.
#[derive(Debug, Clone, PartialEq)]
pub enum Gauge {
    /// A prior on every LED at the given position with this standard deviation per axis, metres
    /// (the design positions and the installation σ).
    DesignPrior {
        /// Standard deviation per axis, metres.
        sigma_m: f64,
    },
    /// Priors on a few LEDs only: `(LED, surveyed position, σ per axis)`; the other LEDs are
    /// free. At least three LEDs not in a line are needed.
    Reference(Vec<(u32, Vector3<f64>, f64)>),
    /// Every LED held at the given position (the smoother).
    Held,
}

/// The solver's settings. Every default is stated here.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BatchOptions {
    /// Knots per second of each ball's trajectory. Default 100 Hz: chosen, linear interpolation
    /// between knots 10 ms apart is off by at most `a·Δt²/8` ≈ 25 µm at 2 m/s² (a walk), well
    /// under the readings' noise per pose, while each knot still has ≈ 20 readings.
    pub knot_rate_hz: f64,
    /// A gap of more than this between locked estimates starts a new trajectory chain, seconds.
    /// Default 0.1 s.
    pub max_gap_s: f64,
    /// Position process noise (white noise on acceleration), m²/s³ per world axis; `None`: the
    /// filter's (the recording's tuning).
    pub position_noise_m2_per_s3: Option<[f64; 3]>,
    /// Orientation process noise, rad²/s³ per ball axis; `None`: the filter's.
    pub orientation_noise_rad2_per_s3: Option<[f64; 3]>,
    /// Added to every reading's predicted variance, m²; `None`: the filter's floor. Default 0,
    /// chosen: the readings' own predicted variance fits them (a survey's χ²/dof ≈ 0.9, where
    /// the filter's tuned floor, which also absorbs the filter's own approximations, gives
    /// ≈ 0.1: every reading counted three times too noisy; docs/decisions.md).
    pub measurement_variance_floor_m2: Option<f64>,
    /// Huber threshold on a reading's normalised residual (its length in σ). Default 3.
    pub huber_k: f64,
    /// A reading whose normalised residual exceeds this (σ) is dropped at that iteration.
    /// Default 8.
    pub outlier_sigma: f64,
    /// Levenberg–Marquardt iterations at most. Default 20.
    pub max_iterations: usize,
    /// Stop when an iteration lowers the cost by less than this fraction. Default 1e-7.
    pub relative_tolerance: f64,
    /// ... or by less than this (the cost is ½χ²: a decrease of 0.5 is a step of about one
    /// standard deviation of the whole solution, in its own metric). Default 0.5.
    pub absolute_tolerance: f64,
    /// Compute the LEDs' marginal covariances at the end (a survey). Default true.
    pub covariance: bool,
    /// The fit check: refuse the solution when the normalised χ² per degree of freedom of the
    /// readings exceeds this. Default 4.
    pub max_chi2_per_dof: f64,
    /// The fit check: refuse when an LED read at least [`BatchOptions::check_min_readings`]
    /// times has a mean normalised χ² per reading (2 d.o.f. each, expected ≈ 2) above this.
    /// Default 12.
    pub max_led_chi2_per_reading: f64,
    /// See [`BatchOptions::max_led_chi2_per_reading`]. Default 10.
    pub check_min_readings: u32,
    /// The fit check: refuse when more than this fraction of the readings are dropped as gross.
    /// Default 0.05.
    pub max_outlier_fraction: f64,
    /// The fit check: refuse when an LED read at least [`BatchOptions::check_min_readings`]
    /// times has more than this fraction of its readings dropped as gross. Default 0.5.
    pub max_led_outlier_fraction: f64,
}

impl BatchOptions {
    /// The smoother's settings (`hiball smooth`): the defaults, but the readings weighted as
    /// the filter weighs them (its floor, which also stands for the held map's own error: the
    /// map a smoother holds is the tracker's, not a survey's), no covariance, and up to a
    /// quarter of the readings gross (the readings of LEDs the held map has wrong; each such
    /// LED is named by the fit check).
    pub fn smoother() -> Self {
        BatchOptions { measurement_variance_floor_m2: None, covariance: false, max_outlier_fraction: 0.25, ..BatchOptions::default() }
    }
}

impl Default for BatchOptions {
    fn default() -> Self {
        BatchOptions {
            knot_rate_hz: 100.0,
            max_gap_s: 0.1,
            position_noise_m2_per_s3: None,
            orientation_noise_rad2_per_s3: None,
            measurement_variance_floor_m2: Some(0.0),
            huber_k: 3.0,
            outlier_sigma: 8.0,
            max_iterations: 20,
            relative_tolerance: 1e-7,
            absolute_tolerance: 0.5,
            covariance: true,
            max_chi2_per_dof: 4.0,
            max_led_chi2_per_reading: 12.0,
            check_min_readings: 10,
            max_outlier_fraction: 0.05,
            max_led_outlier_fraction: 0.5,
        }
    }
}

/// What the batch adjustment is given.
#[derive(Debug, Clone)]
pub struct BatchInput {
    /// The runtime camera model of each ball.
    pub cameras: Vec<CameraModel>,
    /// Every LED's starting (and, with [`Gauge::DesignPrior`], prior) position, world metres.
    pub led_positions_m: Vec<Vector3<f64>>,
    /// Where the LEDs start, when not at `led_positions_m` (e.g. the map online
    /// autocalibration learned during the session: closer, so fewer iterations); the gauge's
    /// prior stays at `led_positions_m`.
    pub led_start_m: Option<Vec<Vector3<f64>>>,
    /// How the gauge is fixed.
    pub gauge: Gauge,
    /// Every reading, any order.
    pub readings: Vec<Reading>,
    /// Per ball, the initial trajectory: `(t_s, world_from_ball)` in time order (the recorded
    /// estimates in lock); the knots start on it, and only readings within its chains are used.
    pub initial: Vec<Vec<(f64, Isometry3<f64>)>>,
    /// The filter's position process noise, m²/s³ (used unless the options give one).
    pub position_noise_m2_per_s3: [f64; 3],
    /// The filter's orientation process noise, rad²/s³.
    pub orientation_noise_rad2_per_s3: [f64; 3],
    /// The filter's measurement-variance floor, m².
    pub measurement_variance_floor_m2: f64,
}

/// The fit check's verdict and figures.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitCheck {
    /// Readings used (inside a chain, in front of their view).
    pub readings_used: usize,
    /// Readings dropped as outliers at the solution.
    pub readings_outliers: usize,
    /// Σ normalised residual² of the inlier readings.
    pub chi2: f64,
    /// Degrees of freedom: 2 per inlier reading, less the unknowns the readings determine (the
    /// gauge's priors count as measurements).
    pub dof: f64,
    /// `chi2 / dof`: ≈ 1 when the readings fit within their predicted noise.
    pub chi2_per_dof: f64,
    /// LEDs whose readings do not fit ([`BatchOptions::max_led_chi2_per_reading`],
    /// [`BatchOptions::max_led_outlier_fraction`]): `(LED, readings, gross readings, mean χ² per
    /// inlier reading)`.
    pub bad_leds: Vec<(u32, u32, u32, f64)>,
    /// `true` when the solution passes.
    pub passed: bool,
    /// `true` when the readings as a whole fit (χ²/dof and the fraction of gross readings),
    /// whatever single LEDs do: a smoother with a map that is wrong at a few LEDs still gives
    /// the trajectory, and says which.
    pub readings_fit: bool,
    /// Why not, when it did not.
    pub reason: Option<String>,
}

/// One Levenberg–Marquardt iteration.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IterationLog {
    /// Robust cost before the step (½ Σ ρ, priors included).
    pub cost: f64,
    /// The damping used.
    pub lambda: f64,
    /// Whether the step was taken.
    pub accepted: bool,
    /// Wall seconds of the iteration.
    pub wall_s: f64,
}

/// The result.
#[derive(Debug, Clone)]
pub struct BatchSolution {
    /// Every LED's position, world metres (held or not read: as given).
    pub led_positions_m: Vec<Vector3<f64>>,
    /// Every LED's marginal covariance, m² (`None` for an LED that was not solved for, or when
    /// [`BatchOptions::covariance`] is off).
    pub led_covariances_m2: Vec<Option<Matrix3<f64>>>,
    /// Readings of each LED used in the solution.
    pub led_readings: Vec<u32>,
    /// Per ball, the knots: `(t_s, world_from_ball)`, chains one after another.
    pub knots: Vec<Vec<(f64, Isometry3<f64>)>>,
    /// The fit check.
    pub fit: FitCheck,
    /// The iterations.
    pub iterations: Vec<IterationLog>,
    /// Unknowns solved for.
    pub unknowns: usize,
    /// Non-zeros of the normal matrix's upper triangle.
    pub nnz_normal: usize,
    /// The knot spacing, seconds.
    pub knot_dt_s: f64,
    /// Wall seconds of the covariance computation.
    pub covariance_wall_s: f64,
}

impl BatchSolution {
    /// The pose of ball `ball` at `t_s`, interpolated between its knots as the solver does;
    /// `None` outside its chains.
    pub fn pose_at(&self, ball: usize, t_s: f64) -> Option<Isometry3<f64>> {
        let k = self.knots.get(ball)?;
        let i = k.partition_point(|(t, _)| *t <= t_s);
        if i == 0 || i >= k.len() {
            return (i == k.len() && !k.is_empty() && (t_s - k[k.len() - 1].0).abs() < 1e-9).then(|| k[k.len() - 1].1);
        }
        let (t0, a) = k[i - 1];
        let (t1, b) = k[i];
        if t1 - t0 > 1.5 * self.knot_dt_s {
            return None;
        }
        let al = (t_s - t0) / (t1 - t0);
        let (p, r, _, _) = interpolate(&a.translation.vector, &a.rotation, &b.translation.vector, &b.rotation, al);
        Some(Isometry3::from_parts(Translation3::from(p), r))
    }
}

/// Inverse right Jacobian of SO(3).
fn jr_inv(phi: &Vector3<f64>) -> Matrix3<f64> {
    let th2 = phi.norm_squared();
    let k = skew(phi);
    if th2 < 1e-10 {
        return Matrix3::identity() + 0.5 * k + (1.0 / 12.0) * k * k;
    }
    let th = th2.sqrt();
    Matrix3::identity() + 0.5 * k + (1.0 / th2 - (1.0 + th.cos()) / (2.0 * th * th.sin())) * k * k
}

/// The pose at fraction `al` between two knots, and the Jacobians of the interpolated
/// orientation's right perturbation with respect to each knot's right perturbation.
#[allow(clippy::type_complexity)]
fn interpolate(pa: &Vector3<f64>, ra: &UnitQuaternion<f64>, pb: &Vector3<f64>, rb: &UnitQuaternion<f64>, al: f64) -> (Vector3<f64>, UnitQuaternion<f64>, Matrix3<f64>, Matrix3<f64>) {
    let w = (ra.inverse() * rb).scaled_axis();
    let aw = al * w;
    let e = UnitQuaternion::from_scaled_axis(aw);
    let r = ra * e;
    let p = pa + al * (pb - pa);
    let jra = right_jacobian(&aw);
    let ji = jr_inv(&w);
    // δR/δa = Exp(αω)ᵀ − α·J_r(αω)·J_l⁻¹(ω), J_l⁻¹(ω) = J_r⁻¹(ω)ᵀ; δR/δb = α·J_r(αω)·J_r⁻¹(ω).
    let da = e.to_rotation_matrix().into_inner().transpose() - al * jra * ji.transpose();
    let db = al * jra * ji;
    (p, r, da, db)
}

/// The variable layout: knots (6 unknowns each: position, right-perturbation angles) then free
/// LEDs (3 each).
struct Layout {
    /// Per ball: chains of knot indices `(first global knot, count, t0, dt)`.
    chains: Vec<Vec<(usize, usize, f64, f64)>>,
    n_knots: usize,
    /// LED → its block among the LED blocks (`u32::MAX`: not solved for).
    led_block: Vec<u32>,
    n_led_blocks: usize,
}

impl Layout {
    fn knot_var(&self, k: usize) -> usize {
        6 * k
    }
    fn led_var(&self, b: u32) -> usize {
        6 * self.n_knots + 3 * b as usize
    }
    fn n(&self) -> usize {
        6 * self.n_knots + 3 * self.n_led_blocks
    }
}

/// A reading placed on the layout.
#[derive(Clone, Copy)]
struct Placed {
    r: Reading,
    /// Global index of the knot before it; the next is `k + 1`.
    k: usize,
    al: f64,
    /// z (ideal coordinates) and 1/σ per axis.
    z: [f64; 2],
    inv_sigma: [f64; 2],
    /// Blocks: (k,k), (k+1,k+1), (k,k+1), and with a free LED (L,L), (k,L), (k+1,L).
    blocks: [u32; 6],
}

/// The sparse pattern of the normal matrix's upper triangle, by blocks.
struct Pattern {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Per block: the value index of its (row 0, col c) entry, for each of its columns.
    base: Vec<[usize; 6]>,
    /// Value index of each diagonal entry.
    diag: Vec<usize>,
}

fn block_start(lay: &Layout, b: usize) -> (usize, usize) {
    if b < lay.n_knots {
        (6 * b, 6)
    } else {
        (6 * lay.n_knots + 3 * (b - lay.n_knots), 3)
    }
}

fn build_pattern(lay: &Layout, pairs: &[(u32, u32)]) -> Pattern {
    // pairs: (row block, col block), row ≤ col, sorted by (col, row), unique.
    let n = lay.n();
    let nb = lay.n_knots + lay.n_led_blocks;
    let mut by_col: Vec<Vec<(u32, usize)>> = vec![Vec::new(); nb];
    for (id, &(rb, cb)) in pairs.iter().enumerate() {
        by_col[cb as usize].push((rb, id));
    }
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::new();
    let mut base = vec![[usize::MAX; 6]; pairs.len()];
    let mut diag = vec![0; n];
    col_ptr.push(0);
    for (cb, list) in by_col.iter_mut().enumerate() {
        list.sort_unstable();
        let (c0, cw) = block_start(lay, cb);
        for c in 0..cw {
            for &(rb, id) in list.iter() {
                let (r0, rw) = block_start(lay, rb as usize);
                let rows = if rb as usize == cb { c + 1 } else { rw };
                base[id][c] = row_idx.len();
                for r in 0..rows {
                    row_idx.push(r0 + r);
                }
                if rb as usize == cb {
                    diag[c0 + c] = row_idx.len() - 1;
                }
            }
            col_ptr.push(row_idx.len());
        }
    }
    Pattern { col_ptr, row_idx, base, diag }
}

/// The state being solved.
#[derive(Clone)]
struct State {
    p: Vec<Vector3<f64>>,
    q: Vec<UnitQuaternion<f64>>,
    leds: Vec<Vector3<f64>>,
}

struct Problem<'a> {
    input: &'a BatchInput,
    opts: &'a BatchOptions,
    lay: Layout,
    placed: Vec<Placed>,
    /// Per chain knot triple (k−1, k, k+1) and the prior's 1/σ per axis (position, rotation).
    priors: Vec<(usize, [f64; 3], [f64; 3])>,
    pairs: Vec<(u32, u32)>,
    /// Block id of each knot's (k,k), (k,k+1), (k,k+2) pairs.
    knot_blocks: Vec<[u32; 3]>,
    led_diag_block: Vec<u32>,
    /// Gauge priors on LED blocks: (LED, position, 1/σ).
    led_priors: Vec<(u32, Vector3<f64>, f64)>,
}

/// A reading's residual (whitened) and its Jacobian rows (whitened) with respect to knot k,
/// knot k+1 (6 each) and the LED (3).
#[allow(clippy::type_complexity)]
fn linearize(pl: &Placed, st: &State, cam: &CameraModel, led: &Vector3<f64>, want_j: bool) -> Option<([f64; 2], SMatrix<f64, 2, 15>)> {
    let (k, al) = (pl.k, pl.al);
    let (p, r, da, db) = interpolate(&st.p[k], &st.q[k], &st.p[k + 1], &st.q[k + 1], al);
    let vm = cam.view_matrix(pl.r.view);
    let (uv, j_p, j_phi, j_l) = measurement_jacobian(&vm, &r, &p, &Vector3::zeros(), led)?;
    let res = [(pl.z[0] - uv[0]) * pl.inv_sigma[0], (pl.z[1] - uv[1]) * pl.inv_sigma[1]];
    let mut j = SMatrix::<f64, 2, 15>::zeros();
    if want_j {
        let ja_p = j_p * (1.0 - al);
        let jb_p = j_p * al;
        let ja_r = j_phi * da;
        let jb_r = j_phi * db;
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&ja_p);
        j.fixed_view_mut::<2, 3>(0, 3).copy_from(&ja_r);
        j.fixed_view_mut::<2, 3>(0, 6).copy_from(&jb_p);
        j.fixed_view_mut::<2, 3>(0, 9).copy_from(&jb_r);
        j.fixed_view_mut::<2, 3>(0, 12).copy_from(&j_l);
        for c in 0..15 {
            j[(0, c)] *= pl.inv_sigma[0];
            j[(1, c)] *= pl.inv_sigma[1];
        }
    }
    Some((res, j))
}

/// Huber's ρ (as ½s² inside) and its IRLS weight, with the outlier cut.
fn robust(s2: f64, k: f64, cut: f64) -> (f64, f64) {
    let s = s2.sqrt();
    if s > cut {
        (k * cut - 0.5 * k * k, 0.0)
    } else if s > k {
        (k * s - 0.5 * k * k, k / s)
    } else {
        (0.5 * s2, 1.0)
    }
}

/// The motion prior's residuals (whitened) at knot triple starting `k0` and their Jacobians with
/// respect to the three knots (6 each).
fn prior_residual(st: &State, k0: usize, isp: &[f64; 3], isr: &[f64; 3]) -> ([f64; 6], SMatrix<f64, 6, 18>) {
    let (a, b, c) = (k0, k0 + 1, k0 + 2);
    let ep = st.p[c] - 2.0 * st.p[b] + st.p[a];
    let w0 = (st.q[a].inverse() * st.q[b]).scaled_axis();
    let w1 = (st.q[b].inverse() * st.q[c]).scaled_axis();
    let er = w1 - w0;
    let mut res = [0.0; 6];
    let mut j = SMatrix::<f64, 6, 18>::zeros();
    let i3 = Matrix3::<f64>::identity();
    let ji0 = jr_inv(&w0);
    let ji1 = jr_inv(&w1);
    // dω/dδ_first = −J_l⁻¹(ω) = −J_r⁻¹(ω)ᵀ; dω/dδ_second = J_r⁻¹(ω).
    let blocks_p = [i3, -2.0 * i3, i3];
    let blocks_r = [ji0.transpose(), -ji0 - ji1.transpose(), ji1];
    for i in 0..3 {
        res[i] = ep[i] * isp[i];
        res[3 + i] = er[i] * isr[i];
        for (m, (bp, br)) in blocks_p.iter().zip(blocks_r.iter()).enumerate() {
            for cc in 0..3 {
                j[(i, 6 * m + cc)] = bp[(i, cc)] * isp[i];
                j[(3 + i, 6 * m + 3 + cc)] = br[(i, cc)] * isr[i];
            }
        }
    }
    (res, j)
}

impl<'a> Problem<'a> {
    fn new(input: &'a BatchInput, opts: &'a BatchOptions) -> Result<(Self, State)> {
        if !(opts.knot_rate_hz.is_finite() && opts.knot_rate_hz > 0.0) {
            return Err(Error::invalid("knot_rate_hz", format!("must be finite and > 0, got {}", opts.knot_rate_hz)));
        }
        if !(opts.huber_k > 0.0 && opts.outlier_sigma > opts.huber_k) {
            return Err(Error::invalid("huber_k", format!("need 0 < huber_k ({}) < outlier_sigma ({})", opts.huber_k, opts.outlier_sigma)));
        }
        if input.initial.len() != input.cameras.len() {
            return Err(Error::invalid("batch input", format!("{} initial trajectories for {} cameras", input.initial.len(), input.cameras.len())));
        }
        let dt = 1.0 / opts.knot_rate_hz;
        let floor = opts.measurement_variance_floor_m2.unwrap_or(input.measurement_variance_floor_m2);
        let qp = opts.position_noise_m2_per_s3.unwrap_or(input.position_noise_m2_per_s3);
        let qr = opts.orientation_noise_rad2_per_s3.unwrap_or(input.orientation_noise_rad2_per_s3);
        if !(qp.iter().chain(qr.iter()).all(|v| v.is_finite() && *v > 0.0) && floor.is_finite() && floor >= 0.0) {
            return Err(Error::invalid("process noise", "the motion prior needs finite process noise > 0 and a finite floor ≥ 0"));
        }
        // Chains of knots over each ball's initial trajectory.
        let leds = match (&input.led_start_m, &input.gauge) {
            (Some(start), g) if *g != Gauge::Held => {
                if start.len() != input.led_positions_m.len() || !start.iter().all(|p| p.iter().all(|v| v.is_finite())) {
                    return Err(Error::invalid("LED start", format!("{} finite positions needed, got {}", input.led_positions_m.len(), start.len())));
                }
                start.clone()
            }
            _ => input.led_positions_m.clone(),
        };
        let mut st = State { p: Vec::new(), q: Vec::new(), leds };
        let mut chains = Vec::new();
        for traj in &input.initial {
            let mut ball_chains = Vec::new();
            let mut i = 0;
            while i < traj.len() {
                let mut j = i;
                while j + 1 < traj.len() && traj[j + 1].0 - traj[j].0 <= opts.max_gap_s {
                    j += 1;
                }
                let (ta, tb) = (traj[i].0, traj[j].0);
                let count = (((tb - ta) / dt).ceil() as usize + 1).max(3);
                let first = st.p.len();
                let mut cursor = i;
                for n in 0..count {
                    let t = ta + n as f64 * dt;
                    while cursor + 1 < j && traj[cursor + 1].0 <= t {
                        cursor += 1;
                    }
                    let (t0, a) = traj[cursor];
                    let pose = if cursor < j {
                        let (t1, b) = traj[cursor + 1];
                        let al = if t1 > t0 { ((t - t0) / (t1 - t0)).clamp(0.0, 1.0) } else { 0.0 };
                        let (p, r, _, _) = interpolate(&a.translation.vector, &a.rotation, &b.translation.vector, &b.rotation, al);
                        (p, r)
                    } else {
                        (a.translation.vector, a.rotation)
                    };
                    st.p.push(pose.0);
                    st.q.push(pose.1);
                }
                ball_chains.push((first, count, ta, dt));
                i = j + 1;
            }
            chains.push(ball_chains);
        }
        let n_knots = st.p.len();
        let n_leds = input.led_positions_m.len();
        // Readings placed on their chains.
        let mut placed = Vec::new();
        let mut led_count = vec![0u32; n_leds];
        for r in &input.readings {
            let b = r.ball as usize;
            if b >= chains.len() || r.led as usize >= n_leds || r.view.0 as usize >= hiball_models::ball::NUM_VIEWS {
                return Err(Error::invalid("reading", format!("ball {} / LED {} / view {} out of range", r.ball, r.led, r.view.0)));
            }
            let ok = r.t_s.is_finite() && r.uv_measured_m.iter().chain(r.var_uv_m2.iter()).all(|v| v.is_finite()) && r.var_uv_m2.iter().all(|v| *v >= 0.0);
            if !ok {
                continue;
            }
            let Some(&(first, count, t0, dt)) = chains[b].iter().find(|c| r.t_s >= c.2 && r.t_s <= c.2 + (c.1 - 1) as f64 * c.3) else {
                continue;
            };
            let x = (r.t_s - t0) / dt;
            let kk = (x.floor() as usize).min(count - 2);
            let al = (x - kk as f64).clamp(0.0, 1.0);
            let cam = &input.cameras[b];
            let z = cam.ideal_from_measured(r.view, r.uv_measured_m);
            let inv_sigma = [1.0 / (r.var_uv_m2[0] + floor).sqrt(), 1.0 / (r.var_uv_m2[1] + floor).sqrt()];
            if !inv_sigma.iter().all(|v| v.is_finite()) {
                continue;
            }
            led_count[r.led as usize] += 1;
            placed.push(Placed { r: *r, k: first + kk, al, z, inv_sigma, blocks: [u32::MAX; 6] });
        }
        // Free LEDs: every LED read at least once, unless held.
        let mut led_block = vec![u32::MAX; n_leds];
        let mut n_led_blocks = 0;
        if input.gauge != Gauge::Held {
            for (l, &c) in led_count.iter().enumerate() {
                if c > 0 {
                    led_block[l] = n_led_blocks as u32;
                    n_led_blocks += 1;
                }
            }
        }
        let lay = Layout { chains, n_knots, led_block, n_led_blocks };
        let led_priors: Vec<(u32, Vector3<f64>, f64)> = match &input.gauge {
            Gauge::DesignPrior { sigma_m } => {
                if !(sigma_m.is_finite() && *sigma_m > 0.0) {
                    return Err(Error::invalid("LED sigma", format!("must be finite and > 0, got {sigma_m}")));
                }
                (0..n_leds).filter(|&l| lay.led_block[l] != u32::MAX).map(|l| (l as u32, input.led_positions_m[l], 1.0 / sigma_m)).collect()
            }
            Gauge::Reference(refs) => {
                let mut out = Vec::new();
                for &(l, p, s) in refs {
                    if l as usize >= n_leds || !(s.is_finite() && s > 0.0) || !p.iter().all(|v| v.is_finite()) {
                        return Err(Error::invalid("reference LEDs", format!("LED {l}: index out of range or σ/position not finite and > 0")));
                    }
                    if lay.led_block[l as usize] == u32::MAX {
                        return Err(Error::invalid("reference LEDs", format!("LED {l} is never read in the recording: it cannot fix the map's frame")));
                    }
                    out.push((l, p, 1.0 / s));
                }
                if out.len() < 3 {
                    return Err(Error::invalid("reference LEDs", format!("{} read reference LEDs; at least 3 not in a line are needed to fix the map's position, rotation and scale", out.len())));
                }
                // Every other LED gets a prior at its design position so wide that it fixes
                // nothing the readings measure (its weight is ≈ 1e-9 of a reference's), but an
                // LED read from one place only still has a depth.
                let refs: std::collections::HashSet<u32> = out.iter().map(|r| r.0).collect();
                for l in 0..n_leds {
                    if lay.led_block[l] != u32::MAX && !refs.contains(&(l as u32)) {
                        out.push((l as u32, input.led_positions_m[l], 1.0 / REFERENCE_FREE_SIGMA_M));
                    }
                }
                out
            }
            Gauge::Held => Vec::new(),
        };
        // Reference positions replace the starting ones.
        if let Gauge::Reference(refs) = &input.gauge {
            for &(l, p, _) in refs {
                st.leds[l as usize] = p;
            }
        }
        // Block pairs.
        let mut map: std::collections::HashMap<(u32, u32), u32> = std::collections::HashMap::new();
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        let mut get = |a: u32, b: u32, pairs: &mut Vec<(u32, u32)>| -> u32 {
            let key = if a <= b { (a, b) } else { (b, a) };
            *map.entry(key).or_insert_with(|| {
                pairs.push(key);
                (pairs.len() - 1) as u32
            })
        };
        let mut knot_blocks = vec![[u32::MAX; 3]; n_knots];
        let mut priors = Vec::new();
        let isig = |q: &[f64; 3]| -> [f64; 3] { std::array::from_fn(|i| 1.0 / ((2.0 / 3.0) * q[i] * dt * dt * dt).sqrt()) };
        let (isp, isr) = (isig(&qp), isig(&qr));
        for ball in &lay.chains {
            for &(first, count, _, _) in ball {
                for k in first..first + count {
                    knot_blocks[k][0] = get(k as u32, k as u32, &mut pairs);
                    if k + 1 < first + count {
                        knot_blocks[k][1] = get(k as u32, k as u32 + 1, &mut pairs);
                    }
                    if k + 2 < first + count {
                        knot_blocks[k][2] = get(k as u32, k as u32 + 2, &mut pairs);
                        priors.push((k, isp, isr));
                    }
                }
            }
        }
        let nk = n_knots as u32;
        let mut led_diag_block = vec![u32::MAX; n_led_blocks];
        for (b, d) in led_diag_block.iter_mut().enumerate() {
            *d = get(nk + b as u32, nk + b as u32, &mut pairs);
        }
        for pl in placed.iter_mut() {
            let k = pl.k as u32;
            pl.blocks[0] = knot_blocks[pl.k][0];
            pl.blocks[1] = knot_blocks[pl.k + 1][0];
            pl.blocks[2] = knot_blocks[pl.k][1];
            let lb = lay.led_block[pl.r.led as usize];
            if lb != u32::MAX {
                pl.blocks[3] = led_diag_block[lb as usize];
                pl.blocks[4] = get(k, nk + lb, &mut pairs);
                pl.blocks[5] = get(k + 1, nk + lb, &mut pairs);
            }
        }
        drop(map);
        Ok((Problem { input, opts, lay, placed, priors, pairs, knot_blocks, led_diag_block, led_priors }, st))
    }

    /// The robust cost of `st` (½ Σ ρ over readings, ½ Σ r² over priors).
    fn cost(&self, st: &State, cut: f64) -> f64 {
        let mut c = 0.0;
        let k = self.opts.huber_k;
        for pl in &self.placed {
            let cam = &self.input.cameras[pl.r.ball as usize];
            match linearize(pl, st, cam, &st.leds[pl.r.led as usize], false) {
                Some((r, _)) => c += robust(r[0] * r[0] + r[1] * r[1], k, cut).0,
                // Behind its view: as a dropped reading.
                None => c += k * self.opts.outlier_sigma - 0.5 * k * k,
            }
        }
        for &(k, isp, isr) in &self.priors {
            let (r, _) = prior_residual(st, k, &isp, &isr);
            c += 0.5 * r.iter().map(|v| v * v).sum::<f64>();
        }
        for &(l, p, is) in &self.led_priors {
            c += 0.5 * ((st.leds[l as usize] - p) * is).norm_squared();
        }
        c
    }

    /// Assemble the normal equations `H`, `g = −Jᵀr` at `st` into `vals` and `g`.
    fn assemble(&self, st: &State, pat: &Pattern, vals: &mut [f64], g: &mut [f64], cut: f64) {
        vals.iter_mut().for_each(|v| *v = 0.0);
        g.iter_mut().for_each(|v| *v = 0.0);
        let lay = &self.lay;
        let add_block = |vals: &mut [f64], id: u32, h: &dyn Fn(usize, usize) -> f64, rows: usize, cols: usize, diag: bool| {
            let base = &pat.base[id as usize];
            for c in 0..cols {
                let b = base[c];
                let rmax = if diag { c + 1 } else { rows };
                for r in 0..rmax {
                    vals[b + r] += h(r, c);
                }
            }
        };
        for pl in &self.placed {
            let cam = &self.input.cameras[pl.r.ball as usize];
            let Some((r, j)) = linearize(pl, st, cam, &st.leds[pl.r.led as usize], true) else { continue };
            let (_, w) = robust(r[0] * r[0] + r[1] * r[1], self.opts.huber_k, cut);
            if w == 0.0 {
                continue;
            }
            let free = pl.blocks[3] != u32::MAX;
            let ncol = if free { 15 } else { 12 };
            let jt = j.transpose();
            let h: SMatrix<f64, 15, 15> = jt * j * w;
            let gv = jt * nalgebra::Vector2::new(r[0], r[1]) * w;
            let ka = lay.knot_var(pl.k);
            for i in 0..6 {
                g[ka + i] += gv[i];
                g[ka + 6 + i] += gv[6 + i];
            }
            add_block(vals, pl.blocks[0], &|a, b| h[(a, b)], 6, 6, true);
            add_block(vals, pl.blocks[1], &|a, b| h[(6 + a, 6 + b)], 6, 6, true);
            add_block(vals, pl.blocks[2], &|a, b| h[(a, 6 + b)], 6, 6, false);
            if free && ncol == 15 {
                let lv = lay.led_var(lay.led_block[pl.r.led as usize]);
                for i in 0..3 {
                    g[lv + i] += gv[12 + i];
                }
                add_block(vals, pl.blocks[3], &|a, b| h[(12 + a, 12 + b)], 3, 3, true);
                add_block(vals, pl.blocks[4], &|a, b| h[(a, 12 + b)], 6, 3, false);
                add_block(vals, pl.blocks[5], &|a, b| h[(6 + a, 12 + b)], 6, 3, false);
            }
        }
        for &(k, isp, isr) in &self.priors {
            let (r, j) = prior_residual(st, k, &isp, &isr);
            let h: SMatrix<f64, 18, 18> = j.transpose() * j;
            let gv = j.transpose() * nalgebra::SVector::<f64, 6>::from_column_slice(&r);
            for m in 0..3 {
                let v = lay.knot_var(k + m);
                for i in 0..6 {
                    g[v + i] -= gv[6 * m + i];
                }
            }
            // Blocks (k+a, k+b) for a ≤ b: (k,k),(k+1,k+1),(k+2,k+2),(k,k+1),(k+1,k+2),(k,k+2).
            for a in 0..3 {
                for b in a..3 {
                    let id = match b - a {
                        0 => self.knot_blocks[k + a][0],
                        1 => self.knot_blocks[k + a][1],
                        _ => self.knot_blocks[k + a][2],
                    };
                    add_block(vals, id, &|x, y| h[(6 * a + x, 6 * b + y)], 6, 6, a == b);
                }
            }
        }
        for &(l, p, is) in &self.led_priors {
            let b = lay.led_block[l as usize];
            let lv = lay.led_var(b);
            let r = (st.leds[l as usize] - p) * is;
            for i in 0..3 {
                g[lv + i] -= r[i] * is;
            }
            add_block(vals, self.led_diag_block[b as usize], &|x, y| if x == y { is * is } else { 0.0 }, 3, 3, true);
        }
        // g is Jᵀ(z − h) for the readings (J of h) and −Jᵀe for the priors (J of e): the step
        // solves H·δ = g for both.
    }

    /// Readings more than `cut` σ off at `st`.
    fn gross(&self, st: &State, cut: f64) -> usize {
        self.placed
            .iter()
            .filter(|pl| match linearize(pl, st, &self.input.cameras[pl.r.ball as usize], &st.leds[pl.r.led as usize], false) {
                Some((r, _)) => (r[0] * r[0] + r[1] * r[1]).sqrt() > cut,
                None => true,
            })
            .count()
    }

    fn apply(&self, st: &State, d: &[f64]) -> State {
        let mut out = st.clone();
        for k in 0..self.lay.n_knots {
            let v = self.lay.knot_var(k);
            out.p[k] += Vector3::new(d[v], d[v + 1], d[v + 2]);
            out.q[k] = st.q[k] * UnitQuaternion::from_scaled_axis(Vector3::new(d[v + 3], d[v + 4], d[v + 5]));
        }
        for (l, &b) in self.lay.led_block.iter().enumerate() {
            if b != u32::MAX {
                let v = self.lay.led_var(b);
                out.leds[l] += Vector3::new(d[v], d[v + 1], d[v + 2]);
            }
        }
        out
    }
}

/// Solve the batch adjustment (see the module docs). `progress` is called after each iteration
/// with a line to show (long work).
pub fn solve(input: &BatchInput, opts: &BatchOptions, progress: &mut dyn FnMut(&str)) -> Result<BatchSolution> {
    let (prob, mut st) = Problem::new(input, opts)?;
    if prob.placed.is_empty() {
        return Err(Error::invalid("batch input", "no reading falls inside a tracked stretch of the trajectory: nothing to adjust"));
    }
    let n = prob.lay.n();
    let pat = build_pattern(&prob.lay, &prob.pairs);
    let nnz = pat.row_idx.len();
    progress(&format!("{} readings, {} knots, {} LEDs solved for: {} unknowns, {} non-zeros", prob.placed.len(), prob.lay.n_knots, prob.lay.n_led_blocks, n, nnz));
    let sym = SymbolicSparseColMatRef::new_checked(n, n, &pat.col_ptr, None, &pat.row_idx);
    let symbolic = SymbolicLlt::try_new(sym, Side::Upper).map_err(|e| Error::invalid("batch solver", format!("symbolic factorisation failed: {e:?}")))?;
    let mut vals = vec![0.0; nnz];
    let mut g = vec![0.0; n];
    let mut iterations = Vec::new();
    // Two phases: Huber alone first (every reading pulls, with bounded influence, so an LED that
    // starts millimetres off is drawn in by its readings rather than dropped with them), then
    // with gross readings dropped at `outlier_sigma`.
    for (phase, cut) in [(1, f64::INFINITY), (2, opts.outlier_sigma)] {
        if phase == 2 && prob.gross(&st, cut) == 0 {
            // Nothing to drop: the second phase's cost is the first's, and so is its solution.
            break;
        }
        let mut lambda = 1e-4;
        let mut cost = prob.cost(&st, cut);
        for it in 0..opts.max_iterations {
            let t0 = Instant::now();
            prob.assemble(&st, &pat, &mut vals, &mut g, cut);
            let mut accepted = false;
            let mut converged = false;
            for _try in 0..8 {
                let mut damped = vals.clone();
                for &d in &pat.diag {
                    damped[d] += lambda * vals[d].max(1e-12);
                }
                let mat = SparseColMatRef::new(sym, &damped);
                let Ok(llt) = Llt::try_new_with_symbolic(symbolic.clone(), mat, Side::Upper) else {
                    lambda *= 10.0;
                    continue;
                };
                let mut rhs = Mat::<f64>::from_fn(n, 1, |i, _| g[i]);
                llt.solve_in_place(&mut rhs);
                let d: Vec<f64> = (0..n).map(|i| rhs[(i, 0)]).collect();
                drop(llt);
                let cand = prob.apply(&st, &d);
                let c = prob.cost(&cand, cut);
                if c.is_finite() && c <= cost {
                    let cost_before = cost;
                    let rel = (cost - c) / cost.max(1e-300);
                    iterations.push(IterationLog { cost, lambda, accepted: true, wall_s: t0.elapsed().as_secs_f64() });
                    progress(&format!("phase {phase} iteration {}: cost {:.6e} -> {:.6e} (lambda {:.0e}), {:.1} s", it + 1, cost, c, lambda, t0.elapsed().as_secs_f64()));
                    st = cand;
                    cost = c;
                    lambda = (lambda / 10.0).max(1e-9);
                    accepted = true;
                    converged = rel < opts.relative_tolerance || cost_before - c < opts.absolute_tolerance;
                    break;
                }
                lambda *= 10.0;
            }
            if !accepted {
                iterations.push(IterationLog { cost, lambda, accepted: false, wall_s: t0.elapsed().as_secs_f64() });
                break;
            }
            if converged {
                break;
            }
        }
    }
    // The gauge, as the prior states it: the readings measure the map's scale only through the
    // ball's few-centimetre lens baseline, which the bench calibration knows no better than
    // ≈ 1e-4, so the solved map is moved by the least-squares similarity (position, rotation,
    // scale) onto the gauge's positions (the design, or the reference LEDs), trajectory with it.
    let alignment = align_gauge(&prob, &mut st);
    if let Some((scale, _, _)) = alignment {
        progress(&format!("gauge: the solved map scaled by 1 {:+.2e} onto the {}", scale - 1.0, if matches!(input.gauge, Gauge::Reference(_)) { "reference LEDs" } else { "design" }));
    }
    // The covariance: LED blocks of H⁻¹ at the solution (undamped), from the Cholesky factor
    // with the LEDs ordered last (see `led_marginals`).
    let t_cov = Instant::now();
    let mut led_cov = vec![None; input.led_positions_m.len()];
    if opts.covariance && prob.lay.n_led_blocks > 0 {
        prob.assemble(&st, &pat, &mut vals, &mut g, opts.outlier_sigma);
        let m = led_marginals(sym, &vals, 6 * prob.lay.n_knots, progress)?;
        let (scale, rot) = alignment.map_or((1.0, Matrix3::identity()), |(s, r, _)| (s, r));
        for (l, &b) in prob.lay.led_block.iter().enumerate() {
            if b != u32::MAX {
                led_cov[l] = Some(scale * scale * rot * m[b as usize] * rot.transpose());
            }
        }
    }
    let covariance_wall_s = t_cov.elapsed().as_secs_f64();
    let fit = fit_check(&prob, &st);
    let mut led_readings = vec![0u32; input.led_positions_m.len()];
    for pl in &prob.placed {
        led_readings[pl.r.led as usize] += 1;
    }
    let mut knots = Vec::new();
    for ball in &prob.lay.chains {
        let mut v = Vec::new();
        for &(first, count, t0, dt) in ball {
            for i in 0..count {
                v.push((t0 + i as f64 * dt, Isometry3::from_parts(Translation3::from(st.p[first + i]), st.q[first + i])));
            }
        }
        knots.push(v);
    }
    Ok(BatchSolution {
        led_positions_m: st.leds.clone(),
        led_covariances_m2: led_cov,
        led_readings,
        knots,
        fit,
        iterations,
        unknowns: n,
        nnz_normal: nnz,
        knot_dt_s: 1.0 / opts.knot_rate_hz,
        covariance_wall_s,
    })
}

/// Move the solved map (and the trajectory) by the weighted least-squares similarity that best
/// maps the gauge's LEDs onto their prior positions (Umeyama 1991); returns `(scale, rotation,
/// translation)`, `None` when the gauge holds the LEDs or has fewer than three.
fn align_gauge(prob: &Problem<'_>, st: &mut State) -> Option<(f64, Matrix3<f64>, Vector3<f64>)> {
    let pts: Vec<(Vector3<f64>, Vector3<f64>, f64)> = prob.led_priors.iter().map(|&(l, p, is)| (st.leds[l as usize], p, is * is)).collect();
    if pts.len() < 3 {
        return None;
    }
    let wsum: f64 = pts.iter().map(|x| x.2).sum();
    let ca = pts.iter().map(|x| x.0 * x.2).sum::<Vector3<f64>>() / wsum;
    let cb = pts.iter().map(|x| x.1 * x.2).sum::<Vector3<f64>>() / wsum;
    let mut cov = Matrix3::zeros();
    let mut var_a = 0.0;
    for (a, b, w) in &pts {
        cov += *w * (b - cb) * (a - ca).transpose();
        var_a += w * (a - ca).norm_squared();
    }
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let d = if (u * vt).determinant() < 0.0 { -1.0 } else { 1.0 };
    let dm = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d));
    let rot = u * dm * vt;
    let scale = (svd.singular_values[0] + svd.singular_values[1] + d * svd.singular_values[2]) / var_a;
    if !(scale.is_finite() && scale > 0.0) {
        return None;
    }
    let t = cb - scale * rot * ca;
    let rq = UnitQuaternion::from_matrix(&rot);
    for l in 0..st.leds.len() {
        if prob.lay.led_block[l] != u32::MAX {
            st.leds[l] = scale * rot * st.leds[l] + t;
        }
    }
    for k in 0..st.p.len() {
        st.p[k] = scale * rot * st.p[k] + t;
        st.q[k] = rq * st.q[k];
    }
    Some((scale, rot, t))
}

/// The 3×3 diagonal blocks of `H⁻¹` for the unknowns from `first_led` on (3 per LED), `H` the
/// upper triangle `vals` on pattern `sym`.
///
/// With the LEDs ordered after every knot (a fill-reducing order for the knots, AMD's, kept
/// otherwise), `P·H·Pᵀ = L·Lᵀ` with `L = [[L₁₁, 0], [L₂₁, L₂₂]]` and the LED block of `H⁻¹` is
/// `(L₂₂·L₂₂ᵀ)⁻¹ = L₂₂⁻ᵀ·L₂₂⁻¹`: its diagonal blocks are those of `Wᵀ·W`, `W = L₂₂⁻¹`, whose
/// columns are solved from the dense trailing block of the factor alone (the inverse of the
/// Schur complement on the LEDs, exactly; the knots' part of the factor is never touched again).
fn led_marginals(sym: SymbolicSparseColMatRef<'_, usize>, vals: &[f64], first_led: usize, progress: &mut dyn FnMut(&str)) -> Result<Vec<Matrix3<f64>>> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt::factor::LltRegularization;
    use faer::sparse::linalg::cholesky::{factorize_symbolic_cholesky, supernodal::SupernodalLltRef, SymbolicCholeskyRaw, SymmetricOrdering};
    let n = sym.nrows();
    let nl = n - first_led;
    let fail = |what: &str| Error::invalid("batch covariance", what.to_string());
    let amd = factorize_symbolic_cholesky(sym, Side::Upper, SymmetricOrdering::Amd, Default::default()).map_err(|e| fail(&format!("ordering failed: {e:?}")))?;
    let order: Vec<usize> = match amd.perm() {
        Some(p) => p.arrays().0.to_vec(),
        None => (0..n).collect(),
    };
    let mut fwd: Vec<usize> = order.iter().copied().filter(|&v| v < first_led).collect();
    fwd.extend(order.iter().copied().filter(|&v| v >= first_led));
    let mut inv = vec![0usize; n];
    for (i, &v) in fwd.iter().enumerate() {
        inv[v] = i;
    }
    drop(amd);
    let perm = faer::perm::PermRef::new_checked(&fwd, &inv, n);
    let params = faer::sparse::linalg::cholesky::CholeskySymbolicParams { supernodal_flop_ratio_threshold: faer::sparse::linalg::SupernodalThreshold::FORCE_SUPERNODAL, ..Default::default() };
    let symbolic = factorize_symbolic_cholesky(sym, Side::Upper, SymmetricOrdering::Custom(perm), params).map_err(|e| fail(&format!("symbolic factorisation failed: {e:?}")))?;
    let par = faer::get_global_parallelism();
    let mut l_values = vec![0.0; symbolic.len_val()];
    {
        let mut mem = MemBuffer::try_new(symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default())).map_err(|_| fail("out of memory"))?;
        let mat = SparseColMatRef::new(sym, vals);
        symbolic
            .factorize_numeric_llt(&mut l_values, mat, Side::Upper, LltRegularization::default(), par, MemStack::new(&mut mem), Default::default())
            .map_err(|e| Error::invalid("batch solver", format!("the normal matrix at the solution is not positive definite ({e:?}): the map is not determined by the readings and the gauge")))?;
    }
    // The permutation kept the LEDs last? (faer may reorder further; then the trailing block
    // would not be the LEDs' and the figures would be wrong.)
    if let Some(p) = symbolic.perm() {
        let (f, _) = p.arrays();
        if f[first_led..].iter().any(|&v| v < first_led) {
            return Err(fail("the factorisation did not keep the LEDs last"));
        }
    }
    let (fwd_final, inv_final): (Vec<usize>, Vec<usize>) = match symbolic.perm() {
        Some(p) => (p.arrays().0.to_vec(), p.arrays().1.to_vec()),
        None => ((0..n).collect(), (0..n).collect()),
    };
    let _ = fwd_final;
    let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
        return Err(fail("the factorisation is not supernodal; its LED block cannot be read"));
    };
    // L₂₂, dense.
    let mut l22 = Mat::<f64>::zeros(nl, nl);
    let lref = SupernodalLltRef::new(sn, &l_values);
    for s in 0..sn.n_supernodes() {
        let (b, e) = (sn.supernode_begin()[s], sn.supernode_end()[s]);
        if e <= first_led {
            continue;
        }
        let node = lref.supernode(s);
        let m = node.val();
        let pattern = node.pattern();
        for c in b.max(first_led)..e {
            let cj = c - b;
            for r in c..e {
                l22[(r - first_led, c - first_led)] = m[(r - b, cj)];
            }
            for (k, &r) in pattern.iter().enumerate() {
                l22[(r - first_led, c - first_led)] = m[(e - b + k, cj)];
            }
        }
    }
    drop(l_values);
    progress(&format!("covariance: the LED block of the factor, {nl} unknowns"));
    // Columns of W = L₂₂⁻¹ for each LED's three unknowns, a chunk at a time; W is lower
    // triangular, so the chunk's solve needs only the rows from its first column on.
    let n_leds = nl / 3;
    let mut out = vec![Matrix3::zeros(); n_leds];
    // Positions (in the factor's order) of each LED's three unknowns.
    let pos: Vec<[usize; 3]> = (0..n_leds).map(|b| std::array::from_fn(|a| inv_final[first_led + 3 * b + a] - first_led)).collect();
    // Sort LEDs by their first position so a chunk's columns start late.
    let mut order_leds: Vec<usize> = (0..n_leds).collect();
    order_leds.sort_by_key(|&b| *pos[b].iter().min().expect("three"));
    const CHUNK: usize = 128;
    for (ci, chunk) in order_leds.chunks(CHUNK).enumerate() {
        let start = chunk.iter().map(|&b| *pos[b].iter().min().expect("three")).min().expect("non-empty chunk");
        let rows = nl - start;
        let mut x = Mat::<f64>::zeros(rows, 3 * chunk.len());
        for (j, &b) in chunk.iter().enumerate() {
            for a in 0..3 {
                x[(pos[b][a] - start, 3 * j + a)] = 1.0;
            }
        }
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l22.as_ref().submatrix(start, start, rows, rows), x.as_mut(), par);
        for (j, &b) in chunk.iter().enumerate() {
            let w = x.as_ref().subcols(3 * j, 3);
            let c = w.transpose() * w;
            out[b] = Matrix3::from_fn(|r, cc| c[(r, cc)]);
        }
        if ci % 8 == 7 {
            progress(&format!("covariance: {} of {n_leds} LEDs", ((ci + 1) * CHUNK).min(n_leds)));
        }
    }
    Ok(out)
}

fn fit_check(prob: &Problem<'_>, st: &State) -> FitCheck {
    let opts = prob.opts;
    let mut chi2 = 0.0;
    let mut inliers = 0usize;
    let mut outliers = 0usize;
    let n_leds = prob.input.led_positions_m.len();
    // Per LED: readings, gross readings, Σ χ² of the others.
    let mut per_led = vec![(0u32, 0u32, 0.0f64); n_leds];
    for pl in &prob.placed {
        let cam = &prob.input.cameras[pl.r.ball as usize];
        let s2 = match linearize(pl, st, cam, &st.leds[pl.r.led as usize], false) {
            Some((r, _)) => r[0] * r[0] + r[1] * r[1],
            None => f64::INFINITY,
        };
        let e = &mut per_led[pl.r.led as usize];
        e.0 += 1;
        if s2.sqrt() > opts.outlier_sigma {
            outliers += 1;
            e.1 += 1;
        } else {
            inliers += 1;
            chi2 += s2;
            e.2 += s2;
        }
    }
    let unknowns = prob.lay.n() as f64;
    let priors = 6.0 * prob.priors.len() as f64 + 3.0 * prob.led_priors.len() as f64;
    let prior_chi2: f64 = prob.priors.iter().map(|&(k, isp, isr)| prior_residual(st, k, &isp, &isr).0.iter().map(|v| v * v).sum::<f64>()).sum::<f64>()
        + prob.led_priors.iter().map(|&(l, p, is)| ((st.leds[l as usize] - p) * is).norm_squared()).sum::<f64>();
    let dof = 2.0 * inliers as f64 + priors - unknowns;
    let chi2_per_dof = if dof > 0.0 { (chi2 + prior_chi2) / dof } else { f64::NAN };
    let bad_leds: Vec<(u32, u32, u32, f64)> = per_led
        .iter()
        .enumerate()
        .filter(|(_, (n, gross, s))| {
            let good = n - gross;
            *n >= opts.check_min_readings && (*gross as f64 > opts.max_led_outlier_fraction * *n as f64 || (good > 0 && s / good as f64 > opts.max_led_chi2_per_reading))
        })
        .map(|(l, (n, gross, s))| (l as u32, *n, *gross, if *n > *gross { s / (n - gross) as f64 } else { f64::NAN }))
        .collect();
    let total = inliers + outliers;
    let readings_fit = chi2_per_dof.is_finite() && outliers as f64 <= opts.max_outlier_fraction * total as f64 && chi2_per_dof <= opts.max_chi2_per_dof;
    let reason = if !(chi2_per_dof.is_finite()) {
        Some(format!("too few readings ({inliers}) for the {unknowns} unknowns: the fit cannot be judged"))
    } else if outliers as f64 > opts.max_outlier_fraction * total as f64 {
        Some(format!("{outliers} of {total} readings ({:.1} %) lie more than {} sigma from the solution (at most {:.1} % allowed)", 100.0 * outliers as f64 / total as f64, opts.outlier_sigma, 100.0 * opts.max_outlier_fraction))
    } else if chi2_per_dof > opts.max_chi2_per_dof {
        Some(format!("the readings do not fit the solution: chi2/dof {chi2_per_dof:.2} > {} (their predicted noise would give about 1)", opts.max_chi2_per_dof))
    } else if !bad_leds.is_empty() {
        let list: Vec<String> = bad_leds.iter().take(10).map(|(l, n, gross, s)| format!("LED {l} ({n} readings, {gross} gross, chi2 {s:.1} per other reading)")).collect();
        Some(format!(
            "{} LEDs' readings do not fit their positions (more than {:.0} % gross, or chi2 above {} per reading where 2 is expected): {}",
            bad_leds.len(),
            100.0 * opts.max_led_outlier_fraction,
            opts.max_led_chi2_per_reading,
            list.join(", ")
        ))
    } else {
        None
    };
    FitCheck { readings_used: total, readings_outliers: outliers, chi2: chi2 + prior_chi2, dof, chi2_per_dof, bad_leds, passed: reason.is_none(), readings_fit, reason }
}

/// Judge a map against the readings: the readings' fit with the LEDs held at `leds` (the
/// trajectory solved again for them), by the same check as [`solve`]'s. For checking a map
/// written by another run, or a corrupted one.
pub fn check_map(input: &BatchInput, leds: &[Vector3<f64>], opts: &BatchOptions) -> Result<FitCheck> {
    let held = BatchInput { led_positions_m: leds.to_vec(), gauge: Gauge::Held, ..input.clone() };
    let o = BatchOptions { covariance: false, ..opts.clone() };
    Ok(solve(&held, &o, &mut |_| {})?.fit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_jacobians_match_finite_differences() {
        let ra = UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 0.5));
        let rb = ra * UnitQuaternion::from_scaled_axis(Vector3::new(0.05, 0.02, -0.04));
        let (pa, pb) = (Vector3::zeros(), Vector3::zeros());
        for al in [0.0, 0.3, 0.9] {
            let (_, r0, da, db) = interpolate(&pa, &ra, &pb, &rb, al);
            let h = 1e-7;
            for i in 0..3 {
                let mut d = Vector3::zeros();
                d[i] = h;
                let (_, ra1, _, _) = interpolate(&pa, &(ra * UnitQuaternion::from_scaled_axis(d)), &pb, &rb, al);
                let (_, rb1, _, _) = interpolate(&pa, &ra, &pb, &(rb * UnitQuaternion::from_scaled_axis(d)), al);
                let na = (r0.inverse() * ra1).scaled_axis() / h;
                let nb = (r0.inverse() * rb1).scaled_axis() / h;
                assert!((na - da.column(i)).norm() < 1e-5, "α {al}: ∂/∂a column {i}: {na} vs {}", da.column(i));
                assert!((nb - db.column(i)).norm() < 1e-5, "α {al}: ∂/∂b column {i}: {nb} vs {}", db.column(i));
            }
        }
    }

    #[test]
    fn led_marginals_are_the_diagonal_blocks_of_the_inverse() {
        use rand::{Rng, SeedableRng};
        // A sparse SPD matrix: a chain of 8 "knots" (6 each) and 5 "LEDs" (3 each), each knot
        // coupled to its neighbour and to two LEDs.
        let (nk, nl) = (8usize, 5usize);
        let n = 6 * nk + 3 * nl;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut a = nalgebra::DMatrix::<f64>::zeros(n, n);
        for k in 0..nk {
            let mut cols: Vec<usize> = (6 * k..6 * k + 6).collect();
            if k + 1 < nk {
                cols.extend(6 * (k + 1)..6 * (k + 1) + 6);
            }
            for l in [k % nl, (3 * k + 1) % nl] {
                cols.extend(6 * nk + 3 * l..6 * nk + 3 * l + 3);
            }
            // Several random rows over these columns: JᵀJ is SPD on them.
            for _ in 0..12 {
                let row: Vec<f64> = cols.iter().map(|_| rng.gen_range(-1.0..1.0)).collect();
                for (i, &ci) in cols.iter().enumerate() {
                    for (j, &cj) in cols.iter().enumerate() {
                        a[(ci, cj)] += row[i] * row[j];
                    }
                }
            }
        }
        for i in 0..n {
            a[(i, i)] += 0.1;
        }
        let mut col_ptr = vec![0usize];
        let mut row_idx = Vec::new();
        let mut vals = Vec::new();
        for c in 0..n {
            for r in 0..=c {
                if a[(r, c)] != 0.0 {
                    row_idx.push(r);
                    vals.push(a[(r, c)]);
                }
            }
            col_ptr.push(row_idx.len());
        }
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let m = led_marginals(sym, &vals, 6 * nk, &mut |_| {}).unwrap();
        let inv = a.clone().try_inverse().unwrap();
        for l in 0..nl {
            let v = 6 * nk + 3 * l;
            for r in 0..3 {
                for c in 0..3 {
                    let want = inv[(v + r, v + c)];
                    assert!((m[l][(r, c)] - want).abs() <= 1e-9 * want.abs().max(1e-3), "LED {l} ({r}, {c}): {} vs {want}", m[l][(r, c)]);
                }
            }
        }
    }

    #[test]
    fn prior_jacobian_matches_finite_differences() {
        let q = |v: [f64; 3]| UnitQuaternion::from_scaled_axis(Vector3::from(v));
        let st = State {
            p: vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(0.01, 0.0, 1.0), Vector3::new(0.021, 0.001, 1.0)],
            q: vec![q([0.1, 0.2, 0.3]), q([0.11, 0.19, 0.31]), q([0.125, 0.18, 0.33])],
            leds: vec![],
        };
        let (isp, isr) = ([1.0; 3], [1.0; 3]);
        let (r0, j) = prior_residual(&st, 0, &isp, &isr);
        let h = 1e-7;
        for m in 0..3 {
            for c in 0..6 {
                let mut s = st.clone();
                if c < 3 {
                    s.p[m][c] += h;
                } else {
                    let mut d = Vector3::zeros();
                    d[c - 3] = h;
                    s.q[m] *= UnitQuaternion::from_scaled_axis(d);
                }
                let (r1, _) = prior_residual(&s, 0, &isp, &isr);
                for i in 0..6 {
                    let fd = (r1[i] - r0[i]) / h;
                    assert!((fd - j[(i, 6 * m + c)]).abs() < 1e-5, "knot {m} unknown {c} residual {i}: {fd} vs {}", j[(i, 6 * m + c)]);
                }
            }
        }
    }
}
