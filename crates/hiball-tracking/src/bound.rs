//! The information bound (Cramér–Rao) of a still pose: how well the readings the tracker makes in
//! a given time can determine the pose at best, from the views' geometry and the readings' noise
//! alone.
//!
//! For readings `i` with the Jacobian `Hᵢ` of eq. (3)–(4) (§5.3) with respect to position and
//! world-frame rotation at the pose, and the sensor's noise covariance `Rᵢ` (§5.2, §6.2.1), the
//! Fisher information is `J = Σ nᵢ·Hᵢᵀ Rᵢ⁻¹ Hᵢ` (`nᵢ` the expected number of times reading `i` is
//! made) and no unbiased estimator of the pose from those readings has a covariance below `J⁻¹`.
//!
//! Which readings, and how many: [`ReadingPlan::Selection`] (the default) follows the tracker's
//! selection (§5.3, [`crate::select`]): each cycle a view at random among those whose footprint
//! holds a candidate (views without one cost nothing), and in it the least-recently-used
//! candidate, so over time each such view gets an equal share of the readings and each of its
//! candidates an equal share of the view's. [`ReadingPlan::EveryPair`] reads every visible
//! (view, LED) pair in turn instead. A candidate is an LED of the design map whose image through
//! the camera model lies inside the selector's usable part of the LEPD; its light comes from the
//! design optics ([`TrueOptics::ideal`]) and the LED's radiation pattern, its drive from AGC's
//! policy at the distance (§5.2: the LED current and integrations that bring the strength to the
//! target), and its noise from the sensor's noise budget at that drive ([`noise_budget`]); the
//! number of readings in `duration_s` from the cycle time of each drive. Nothing here depends on
//! the simulator or any truth: the ceiling design, the camera model, the design optics and the
//! sensor's parameters are all it needs.
//!
//! The bound concerns noise only: the LED map's error and the filter's measurement-variance
//! floor are not in it (a still ball's map error is a constant offset, not noise).

use nalgebra::{Isometry3, Matrix2, Point3, SMatrix, Vector3};

use hiball_models::ball::{CameraModel, HiBall, TrueOptics, ViewId};
use hiball_models::ceiling::{radiant_intensity_w_per_sr, Ceiling, LedId};
use hiball_models::error::{Error, Result};
use hiball_models::sensor::{self, agc::drive_for_factor, noise_budget, SensorParams, Spot};

use crate::filter::measurement_jacobian;
use crate::select::{footprint_box, view_footprint_on_ceiling, SelectParams};

/// The 6×6 information or covariance of a pose: position (m) then world-frame rotation (rad).
pub type PoseMatrix = SMatrix<f64, 6, 6>;

/// Which readings the bound assumes are made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReadingPlan {
    /// The tracker's selection: views with a candidate in equal shares, each view's candidates in
    /// equal shares of it (module docs).
    #[default]
    Selection,
    /// Every visible (view, LED) pair in equal shares.
    EveryPair,
}

/// What the bound is computed for.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundOptions {
    /// The time over which readings are gathered, seconds.
    pub duration_s: f64,
    /// Background photocurrent on each LEPD, amperes. `None`: [`SensorParams::typical_background_a`].
    pub background_a: Option<f64>,
    /// Which readings.
    pub plan: ReadingPlan,
    /// The selector's candidate rule (its usable fraction of the LEPD and footprint margin).
    pub select: SelectParams,
}

impl Default for BoundOptions {
    fn default() -> Self {
        // One second: the bound for T seconds is this one divided by √T.
        BoundOptions { duration_s: 1.0, background_a: None, plan: ReadingPlan::Selection, select: SelectParams::default() }
    }
}

/// One (view, LED) reading the bound counts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedReading {
    /// The view.
    pub view: ViewId,
    /// The LED.
    pub led: LedId,
    /// The expected number of times it is read in the duration.
    pub count: f64,
    /// Its noise variance of `u` and `v`, m² (zero when the design optics do not image it: a
    /// reading that costs a cycle and tells nothing).
    pub var_uv_m2: [f64; 2],
    /// Its cycle time, seconds.
    pub cycle_s: f64,
}

/// The bound at one pose.
#[derive(Debug, Clone, PartialEq)]
pub struct InformationBound {
    /// `J`, per the whole duration.
    pub information: PoseMatrix,
    /// `J⁻¹` when `J` is invertible.
    pub covariance: Option<PoseMatrix>,
    /// `√tr` of the position block of `J⁻¹`, metres (infinite when not determined).
    pub sigma_position_m: f64,
    /// `√tr` of the rotation block of `J⁻¹`, radians (infinite when not determined).
    pub sigma_orientation_rad: f64,
    /// Readings per second the plan makes.
    pub readings_per_s: f64,
    /// Views with at least one candidate.
    pub views: usize,
    /// (view, LED) candidates.
    pub pairs: usize,
}

/// The 2×6 Jacobian of the ideal sensor coordinates with respect to position and world-frame
/// rotation (`R ← exp(θ)·R`) for LED `led_m` seen through `view` from `pose`; `None` behind the
/// view.
pub fn pose_jacobian(camera: &CameraModel, view: ViewId, pose: &Isometry3<f64>, led_m: &Vector3<f64>) -> Option<SMatrix<f64, 2, 6>> {
    let (_, j_p, j_phi, _) = measurement_jacobian(&camera.view_matrix(view), &pose.rotation, &pose.translation.vector, &Vector3::zeros(), led_m)?;
    // Body-frame increments φ with R·exp(φ) = exp(θ)·R: φ = Rᵀθ.
    let j_theta = j_phi * pose.rotation.to_rotation_matrix().into_inner().transpose();
    let mut h = SMatrix::<f64, 2, 6>::zeros();
    h.fixed_view_mut::<2, 3>(0, 0).copy_from(&j_p);
    h.fixed_view_mut::<2, 3>(0, 3).copy_from(&j_theta);
    Some(h)
}

/// The readings `opts.plan` makes from the still pose `pose` in `opts.duration_s` (module docs).
pub fn planned_readings(
    ceiling: &Ceiling,
    ball: &HiBall,
    optics: &TrueOptics,
    camera: &CameraModel,
    sensor_params: &SensorParams,
    pose: &Isometry3<f64>,
    opts: &BoundOptions,
) -> Result<Vec<PlannedReading>> {
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(Error::invalid("duration_s", format!("must be finite and > 0, got {}", opts.duration_s)));
    }
    let background_a = opts.background_a.unwrap_or(sensor_params.typical_background_a);
    if !(background_a.is_finite() && background_a >= 0.0) {
        return Err(Error::invalid("background_a", format!("must be finite and >= 0, got {background_a}")));
    }
    if !(pose.translation.vector.iter().all(|v| v.is_finite()) && pose.rotation.coords.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid("pose", "must be finite"));
    }
    let mut per_view: Vec<Vec<PlannedReading>> = Vec::new();
    let mut scratch = Vec::new();
    let ball_pos = pose.translation.vector;
    for view in ViewId::all() {
        let Some(corners) = view_footprint_on_ceiling(camera, view, pose, ceiling.height_m()) else { continue };
        let (lo, hi) = footprint_box(&corners, opts.select.footprint_margin_m);
        scratch.clear();
        ceiling.leds_in_box(lo, hi, &mut scratch);
        let limit = opts.select.usable_fraction * 0.5 * camera.active_side_m(view);
        let lens = &ball.lenses()[ball.view(view).lens];
        let mut here = Vec::new();
        for &id in &scratch {
            let led = ceiling.led(id);
            let led_in_ball = pose.inverse_transform_point(&led.position_m);
            let Some(uv) = camera.project(view, &led_in_ball) else { continue };
            if uv[0].abs() > limit || uv[1].abs() > limit {
                continue;
            }
            let distance_m = (led.position_m.coords - ball_pos).norm();
            let (var_uv_m2, drive) = match optics.image(view, &led_in_ball) {
                Some(image) => {
                    let lens_in_world: Point3<f64> = pose * lens.centre_in_ball;
                    let to_lens = lens_in_world - led.position_m;
                    let d2 = to_lens.norm_squared();
                    let cos_emit = (led.normal.dot(&to_lens) / d2.sqrt()).clamp(-1.0, 1.0);
                    let photo_per_a = sensor_params.photocurrent_a(radiant_intensity_w_per_sr(1.0, cos_emit.acos()) * image.collecting_area_m2 / d2);
                    // AGC's factor: strength per ampere of LED current × distance² (§5.2).
                    let strength_per_a = noise_budget(sensor_params, &[Spot { uv_m: image.uv_m, current_a: photo_per_a }], 0.0, 1).strength;
                    let drive = drive_for_factor(sensor_params, strength_per_a * distance_m * distance_m, distance_m);
                    let b = noise_budget(sensor_params, &[Spot { uv_m: image.uv_m, current_a: photo_per_a * drive.current_a }], background_a, drive.integrations);
                    ([b.u.total_m2, b.v.total_m2], drive)
                }
                None => ([0.0, 0.0], drive_for_factor(sensor_params, sensor_params.agc_initial_factor, distance_m)),
            };
            here.push(PlannedReading { view, led: id, count: 1.0, var_uv_m2, cycle_s: sensor::cycle_duration_s(sensor_params, &drive) });
        }
        if !here.is_empty() {
            per_view.push(here);
        }
    }
    let pairs: usize = per_view.iter().map(Vec::len).sum();
    let views = per_view.len();
    let mut out: Vec<PlannedReading> = Vec::with_capacity(pairs);
    for here in per_view {
        let n = here.len() as f64;
        for mut r in here {
            r.count = match opts.plan {
                ReadingPlan::Selection => 1.0 / (views as f64 * n),
                ReadingPlan::EveryPair => 1.0 / pairs as f64,
            };
            out.push(r);
        }
    }
    // The shares are per reading; the mean cycle turns them into counts in the duration.
    let mean_cycle_s: f64 = out.iter().map(|r| r.count * r.cycle_s).sum();
    if mean_cycle_s > 0.0 {
        let readings = opts.duration_s / mean_cycle_s;
        for r in &mut out {
            r.count *= readings;
        }
    }
    Ok(out)
}

/// `J = Σ nᵢ·Hᵢᵀ Rᵢ⁻¹ Hᵢ` of `readings` from `pose` (readings with no noise figure, behind their
/// view or with no LED in `ceiling` add nothing).
pub fn fisher_information(readings: &[PlannedReading], ceiling: &Ceiling, camera: &CameraModel, pose: &Isometry3<f64>) -> PoseMatrix {
    let mut j = PoseMatrix::zeros();
    for r in readings {
        if !(r.var_uv_m2[0] > 0.0 && r.var_uv_m2[1] > 0.0 && r.count > 0.0) || r.led.0 as usize >= ceiling.len() {
            continue;
        }
        let Some(h) = pose_jacobian(camera, r.view, pose, &ceiling.led(r.led).position_m.coords) else { continue };
        let w = Matrix2::new(1.0 / r.var_uv_m2[0], 0.0, 0.0, 1.0 / r.var_uv_m2[1]);
        j += r.count * h.transpose() * w * h;
    }
    j
}

/// The bound from an information matrix: `(J⁻¹, σ_position m, σ_orientation rad)`, `None` and
/// infinities when `J` does not determine the pose.
pub fn bound_from_information(j: &PoseMatrix) -> (Option<PoseMatrix>, f64, f64) {
    // Scale to unit diagonal so that the metre and radian blocks condition alike.
    let d: [f64; 6] = std::array::from_fn(|i| j[(i, i)]);
    if d.iter().any(|&v| !(v > 0.0 && v.is_finite())) {
        return (None, f64::INFINITY, f64::INFINITY);
    }
    let s: [f64; 6] = d.map(|v| 1.0 / v.sqrt());
    let scaled = PoseMatrix::from_fn(|a, b| j[(a, b)] * s[a] * s[b]);
    let Some(chol) = scaled.cholesky() else { return (None, f64::INFINITY, f64::INFINITY) };
    let inv = chol.inverse();
    if (0..6).any(|i| !(inv[(i, i)] > 0.0 && inv[(i, i)] < 1e12)) {
        return (None, f64::INFINITY, f64::INFINITY);
    }
    let cov = PoseMatrix::from_fn(|a, b| inv[(a, b)] * s[a] * s[b]);
    let sp = (0..3).map(|i| cov[(i, i)]).sum::<f64>().sqrt();
    let so = (3..6).map(|i| cov[(i, i)]).sum::<f64>().sqrt();
    (Some(cov), sp, so)
}

/// The information bound of the still pose `pose` (module docs).
pub fn information_bound(
    ceiling: &Ceiling,
    ball: &HiBall,
    optics: &TrueOptics,
    camera: &CameraModel,
    sensor_params: &SensorParams,
    pose: &Isometry3<f64>,
    opts: &BoundOptions,
) -> Result<InformationBound> {
    let readings = planned_readings(ceiling, ball, optics, camera, sensor_params, pose, opts)?;
    let information = fisher_information(&readings, ceiling, camera, pose);
    let (covariance, sigma_position_m, sigma_orientation_rad) = bound_from_information(&information);
    let total: f64 = readings.iter().map(|r| r.count).sum();
    let views = {
        let mut seen = [false; hiball_models::ball::NUM_VIEWS];
        readings.iter().for_each(|r| seen[r.view.index()] = true);
        seen.iter().filter(|&&s| s).count()
    };
    Ok(InformationBound { information, covariance, sigma_position_m, sigma_orientation_rad, readings_per_s: total / opts.duration_s, views, pairs: readings.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::predict_uv;
    use nalgebra::{Translation3, UnitQuaternion};

    fn setup() -> (Ceiling, HiBall, TrueOptics, CameraModel, SensorParams, Isometry3<f64>) {
        let ceiling = Ceiling::unc_default();
        let ball = HiBall::design();
        let optics = TrueOptics::ideal(&ball);
        let camera = CameraModel::pinhole(&ball);
        let (lo, hi) = ceiling.bounds_xy();
        let pose = Isometry3::from_parts(
            Translation3::new(0.45 * (lo[0] + hi[0]), 0.55 * (lo[1] + hi[1]), 1.7),
            UnitQuaternion::from_euler_angles(0.05, -0.03, 0.4),
        );
        (ceiling, ball, optics, camera, SensorParams::default(), pose)
    }

    /// `J` from the analytic Jacobian matches `J` from central differences of eq. (3)–(4).
    #[test]
    fn information_matches_finite_differences() {
        let (ceiling, ball, optics, camera, sp, pose) = setup();
        let readings = planned_readings(&ceiling, &ball, &optics, &camera, &sp, &pose, &BoundOptions::default()).unwrap();
        assert!(readings.len() > 20, "{} readings", readings.len());
        let j = fisher_information(&readings, &ceiling, &camera, &pose);
        let uv_at = |p: &Isometry3<f64>, r: &PlannedReading| {
            predict_uv(&camera.view_matrix(r.view), &p.rotation, &p.translation.vector, &Vector3::zeros(), &ceiling.led(r.led).position_m.coords).unwrap()
        };
        let mut j_fd = PoseMatrix::zeros();
        for r in readings.iter().filter(|r| r.var_uv_m2[0] > 0.0) {
            let mut h = SMatrix::<f64, 2, 6>::zeros();
            for k in 0..6 {
                let e = 1e-6;
                let mut d = Vector3::zeros();
                d[k % 3] = e;
                let (plus, minus) = if k < 3 {
                    (Isometry3::from_parts(Translation3::from(pose.translation.vector + d), pose.rotation), Isometry3::from_parts(Translation3::from(pose.translation.vector - d), pose.rotation))
                } else {
                    (
                        Isometry3::from_parts(pose.translation, UnitQuaternion::from_scaled_axis(d) * pose.rotation),
                        Isometry3::from_parts(pose.translation, UnitQuaternion::from_scaled_axis(-d) * pose.rotation),
                    )
                };
                let (a, b) = (uv_at(&plus, r), uv_at(&minus, r));
                h[(0, k)] = (a[0] - b[0]) / (2.0 * e);
                h[(1, k)] = (a[1] - b[1]) / (2.0 * e);
            }
            let w = Matrix2::new(1.0 / r.var_uv_m2[0], 0.0, 0.0, 1.0 / r.var_uv_m2[1]);
            j_fd += r.count * h.transpose() * w * h;
        }
        let rel = (j - j_fd).norm() / j.norm();
        assert!(rel < 1e-6, "relative difference {rel}");
        let (cov, sp_m, so_rad) = bound_from_information(&j);
        assert!(cov.is_some());
        // Sub-millimetre and well under a degree for a second of readings in the middle of the room.
        assert!(sp_m > 0.0 && sp_m < 1e-3, "σ_p {sp_m}");
        assert!(so_rad > 0.0 && so_rad < 1e-2, "σ_o {so_rad}");
    }

    /// More readings give more information: twice the time halves the covariance, and adding
    /// readings never makes any direction worse (J⁻¹ decreases in the Loewner order).
    #[test]
    fn bound_shrinks_as_readings_are_added() {
        let (ceiling, ball, optics, camera, sp, pose) = setup();
        let one = information_bound(&ceiling, &ball, &optics, &camera, &sp, &pose, &BoundOptions::default()).unwrap();
        let two = information_bound(&ceiling, &ball, &optics, &camera, &sp, &pose, &BoundOptions { duration_s: 2.0, ..BoundOptions::default() }).unwrap();
        assert!((two.sigma_position_m * 2f64.sqrt() / one.sigma_position_m - 1.0).abs() < 1e-9);
        assert!((two.sigma_orientation_rad * 2f64.sqrt() / one.sigma_orientation_rad - 1.0).abs() < 1e-9);
        let readings = planned_readings(&ceiling, &ball, &optics, &camera, &sp, &pose, &BoundOptions::default()).unwrap();
        let half = readings.len() / 2;
        let j_half = fisher_information(&readings[..half], &ceiling, &camera, &pose);
        let j_all = fisher_information(&readings, &ceiling, &camera, &pose);
        let (c_half, sp_half, _) = bound_from_information(&j_half);
        let (c_all, sp_all, _) = bound_from_information(&j_all);
        assert!(sp_all < sp_half, "{sp_all} vs {sp_half}");
        let diff = c_half.unwrap() - c_all.unwrap();
        let eig = diff.symmetric_eigen().eigenvalues;
        let scale = diff.norm();
        assert!(eig.iter().all(|&e| e > -1e-9 * scale), "{eig}");
        // Three readings of one view do not determine the pose.
        let (c3, sp3, _) = bound_from_information(&fisher_information(&readings[..1], &ceiling, &camera, &pose));
        assert!(c3.is_none() && sp3.is_infinite());
    }

    #[test]
    fn bad_options_are_refused() {
        let (ceiling, ball, optics, camera, sp, pose) = setup();
        for o in [BoundOptions { duration_s: 0.0, ..BoundOptions::default() }, BoundOptions { background_a: Some(f64::NAN), ..BoundOptions::default() }] {
            assert!(information_bound(&ceiling, &ball, &optics, &camera, &sp, &pose, &o).is_err());
        }
    }
}
