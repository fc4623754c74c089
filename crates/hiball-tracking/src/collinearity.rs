//! The multiple-constraint ("collinearity") method of the earlier UNC optoelectronic tracker,
//! the method SCAAT replaced.
//!
//! The paper's §2 describes the earlier system: its photogrammetric solution "gathered a complete
//! set of constraints" — enough LED sightings through enough views for a full 6-DoF pose — and
//! solved them together by the collinearity equations, as if every sighting had been made at one
//! instant. Welch & Bishop (SIGGRAPH 97, §1–2) argue that this *simultaneity assumption* is wrong
//! for a sensor that makes one sighting at a time: while the readings are gathered the user
//! moves, the batch solution fits a pose no single instant had, and the error grows with speed.
//! SCAAT instead fuses each sighting at its own time through a motion model.
//!
//! [`solve`] is that batch method on the same measurement model the SCAAT filter uses: each
//! reading's ideal sensor coordinates (the measured ones through the runtime camera model's
//! deviation table, §5.1) against eq. (3)–(4) ([`crate::filter::predict_uv`]), weighted by the
//! reading's predicted variance plus the LED's map covariance projected into the sensor
//! (`S = R + J_l P_l J_lᵀ`, as the filter's innovation covariance), and minimised over the six
//! pose parameters by Levenberg–Marquardt, starting from a given pose (the previous solution).
//! There is no motion model: every reading is taken as made at the same time. Nothing here knows
//! any truth.

use nalgebra::{Isometry3, Matrix2, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

use hiball_models::ball::{CameraModel, ViewId};
use hiball_models::error::{Error, Result};

use crate::filter::measurement_jacobian;

/// Readings per batch solution by default. Chosen by measurement (docs/decisions.md, "SCAAT
/// against the collinearity method"): over the built-in walk (20 s, seeds 1-3, from a learned
/// LED map), the position error of the batch solution at its last reading is least at 8
/// readings (1.45 mm RMS; 1.91 mm at 6, 1.68 at 12, 2.01 at 16), ≈ 2 ms of readings at the
/// lab's ≈ 3,900 readings/s: fewer leave the pose barely over-determined and noisy, more
/// average over more motion.
pub const DEFAULT_WINDOW_READINGS: usize = 8;

/// Fewest readings a solution is attempted from: three LED sightings are six constraints for
/// six unknowns (§2's "complete set"); one more makes it over-determined.
pub const MIN_READINGS: usize = 4;

/// Fewest readings in front of their views that still determine the pose at a solution (six
/// constraints for six unknowns): below it the iteration stops and the solution is refused.
const MIN_DETERMINING: usize = 3;

/// One LED sighting as the batch solver consumes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// When it was made, seconds (the solver ignores it but for the solution's time span).
    pub t_s: f64,
    /// The view it was made through.
    pub view: ViewId,
    /// Measured sensor coordinates (before the deviation table), metres.
    pub uv_measured_m: [f64; 2],
    /// Variance of `u` and `v`, m² (the reading's predicted variance, plus any floor).
    pub var_uv_m2: [f64; 2],
    /// The LED's estimated position in the world, metres.
    pub led_m: Vector3<f64>,
    /// The covariance of that estimate, m².
    pub led_cov_m2: Matrix3<f64>,
}

/// How the batch solver iterates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollinearityParams {
    /// Most Levenberg–Marquardt iterations.
    pub max_iterations: u32,
    /// Converged when a step moves the position by less than this, metres, and the orientation by
    /// less than this divided by one metre, radians.
    pub step_tolerance_m: f64,
    /// Initial damping (relative to the normal matrix's diagonal).
    pub initial_damping: f64,
}

impl Default for CollinearityParams {
    fn default() -> Self {
        // 1 nm: far below any reading's noise; a solution from the previous pose converges in
        // 2–4 iterations.
        CollinearityParams { max_iterations: 30, step_tolerance_m: 1e-9, initial_damping: 1e-6 }
    }
}

/// One batch solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// The pose that best fits every reading at once.
    pub world_from_ball: Isometry3<f64>,
    /// Its covariance from the readings' weights, `(JᵀWJ)⁻¹`: position (m) then world-frame
    /// rotation (rad).
    pub covariance: SMatrix<f64, 6, 6>,
    /// The earliest and the latest reading's time, seconds.
    pub t_first_s: f64,
    /// See `t_first_s`.
    pub t_last_s: f64,
    /// `Σ rᵀS⁻¹r` at the solution (χ² with `2n − 6` degrees of freedom when the model holds).
    pub chi2: f64,
    /// Readings used (those in front of their view at the solution).
    pub readings: usize,
    /// Iterations taken.
    pub iterations: u32,
}

/// The residuals and normal equations of `readings` at `(rotation, position)`: `(cost, JᵀWJ,
/// JᵀWr, used)`, with the rotation parameterised by a body-frame increment.
fn normal_equations(
    readings: &[Reading],
    camera: &CameraModel,
    rotation: &UnitQuaternion<f64>,
    position: &Vector3<f64>,
) -> (f64, SMatrix<f64, 6, 6>, SVector<f64, 6>, usize) {
    let mut a = SMatrix::<f64, 6, 6>::zeros();
    let mut b = SVector::<f64, 6>::zeros();
    let mut cost = 0.0;
    let mut used = 0;
    for rd in readings {
        let vm = camera.view_matrix(rd.view);
        let Some((uv, j_p, j_phi, j_l)) = measurement_jacobian(&vm, rotation, position, &Vector3::zeros(), &rd.led_m) else { continue };
        let z = camera.ideal_from_measured(rd.view, rd.uv_measured_m);
        let r = nalgebra::Vector2::new(z[0] - uv[0], z[1] - uv[1]);
        let s = Matrix2::new(rd.var_uv_m2[0], 0.0, 0.0, rd.var_uv_m2[1]) + j_l * rd.led_cov_m2 * j_l.transpose();
        let Some(w) = s.try_inverse() else { continue };
        let mut h = SMatrix::<f64, 2, 6>::zeros();
        h.fixed_view_mut::<2, 3>(0, 0).copy_from(&j_p);
        h.fixed_view_mut::<2, 3>(0, 3).copy_from(&j_phi);
        let hw = h.transpose() * w;
        a += hw * h;
        b += hw * r;
        cost += (r.transpose() * w * r)[0];
        used += 1;
    }
    (cost, a, b, used)
}

/// The pose that best fits all `readings` taken as simultaneous (module docs), by
/// Levenberg–Marquardt from `initial`. An error when there are fewer than [`MIN_READINGS`]
/// readings, an input is not finite, or the readings do not determine the pose.
pub fn solve(readings: &[Reading], camera: &CameraModel, initial: &Isometry3<f64>, params: &CollinearityParams) -> Result<Fix> {
    if readings.len() < MIN_READINGS {
        return Err(Error::invalid("readings", format!("{} readings cannot determine a pose (at least {MIN_READINGS})", readings.len())));
    }
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    for rd in readings {
        if !(rd.t_s.is_finite() && finite(&rd.uv_measured_m) && finite(&rd.var_uv_m2) && finite(rd.led_m.as_slice()) && finite(rd.led_cov_m2.as_slice()))
            || rd.var_uv_m2.iter().any(|&v| v <= 0.0)
            || rd.view.index() >= hiball_models::ball::NUM_VIEWS
        {
            return Err(Error::invalid("reading", "coordinates, variances and the LED must be finite, the variances positive"));
        }
    }
    if !(finite(initial.translation.vector.as_slice()) && finite(initial.rotation.coords.as_slice())) {
        return Err(Error::invalid("initial pose", "must be finite"));
    }
    let mut rotation = initial.rotation;
    let mut position = initial.translation.vector;
    let (mut cost, mut a, mut b, mut used) = normal_equations(readings, camera, &rotation, &position);
    let mut lambda = params.initial_damping;
    let mut iterations = 0;
    while iterations < params.max_iterations {
        iterations += 1;
        if used < MIN_DETERMINING {
            break;
        }
        let mut damped = a;
        for i in 0..6 {
            damped[(i, i)] += lambda * a[(i, i)].max(f64::MIN_POSITIVE);
        }
        let Some(chol) = damped.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let step = chol.solve(&b);
        let dp: Vector3<f64> = step.fixed_rows::<3>(0).into();
        let dphi: Vector3<f64> = step.fixed_rows::<3>(3).into();
        let new_rotation = rotation * UnitQuaternion::from_scaled_axis(dphi);
        let new_position = position + dp;
        let (c2, a2, b2, u2) = normal_equations(readings, camera, &new_rotation, &new_position);
        if c2.is_finite() && c2 <= cost && u2 >= used {
            rotation = new_rotation;
            position = new_position;
            (cost, a, b, used) = (c2, a2, b2, u2);
            lambda = (lambda * 0.1).max(1e-12);
            if dp.norm() < params.step_tolerance_m && dphi.norm() < params.step_tolerance_m {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    if used < MIN_DETERMINING {
        return Err(Error::invalid("readings", format!("only {used} readings lie in front of their views at the solution")));
    }
    // Covariance in (position, world-frame rotation): θ = R·φ.
    let cov_body = a.cholesky().map(|c| c.inverse()).ok_or_else(|| Error::invalid("readings", "they do not determine the pose (singular normal equations)"))?;
    let rm = rotation.to_rotation_matrix().into_inner();
    let mut t = SMatrix::<f64, 6, 6>::identity();
    t.fixed_view_mut::<3, 3>(3, 3).copy_from(&rm);
    let covariance = t * cov_body * t.transpose();
    let (t_first_s, t_last_s) = readings.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| (lo.min(r.t_s), hi.max(r.t_s)));
    Ok(Fix {
        world_from_ball: Isometry3::from_parts(Translation3::from(position), rotation),
        covariance,
        t_first_s,
        t_last_s,
        chi2: cost,
        readings: used,
        iterations,
    })
}

/// The batch method run over a stream of readings as the earlier system ran: each consecutive,
/// non-overlapping group of `window` readings solved once, initialised from the previous
/// solution (the first from `initial`). A group that fails to solve is skipped (the next starts
/// from the last good solution). Returns one [`Fix`] per solved group, in order.
pub fn solve_windows(readings: &[Reading], camera: &CameraModel, initial: &Isometry3<f64>, window: usize, params: &CollinearityParams) -> Result<Vec<Fix>> {
    if window < MIN_READINGS {
        return Err(Error::invalid("window", format!("{window} readings per solution; at least {MIN_READINGS}")));
    }
    let mut last = *initial;
    let mut out = Vec::with_capacity(readings.len() / window);
    for group in readings.chunks_exact(window) {
        if let Ok(fix) = solve(group, camera, &last, params) {
            last = fix.world_from_ball;
            out.push(fix);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hiball_models::ball::HiBall;
    use hiball_models::ceiling::Ceiling;
    use nalgebra::Point3;

    /// Exact readings of every LED well inside each view from `pose`, LED map exact.
    fn exact_readings(pose: &Isometry3<f64>, camera: &CameraModel, ceiling: &Ceiling) -> Vec<Reading> {
        let mut out = Vec::new();
        for view in ViewId::all() {
            for led in ceiling.leds() {
                let p = pose.inverse_transform_point(&Point3::from(led.position_m.coords));
                let Some(uv) = camera.project(view, &p) else { continue };
                if uv[0].abs() < 0.4 * camera.active_side_m(view) && uv[1].abs() < 0.4 * camera.active_side_m(view) {
                    out.push(Reading {
                        t_s: out.len() as f64 * 5e-4,
                        view,
                        uv_measured_m: camera.measured_from_ideal(view, uv),
                        var_uv_m2: [1e-12, 1e-12],
                        led_m: led.position_m.coords,
                        led_cov_m2: Matrix3::zeros(),
                    });
                }
            }
        }
        out
    }

    #[test]
    fn recovers_a_still_pose_from_exact_readings() {
        let ceiling = Ceiling::unc_default();
        let camera = CameraModel::pinhole(&HiBall::design());
        let (lo, hi) = ceiling.bounds_xy();
        let truth = Isometry3::from_parts(
            Translation3::new(0.4 * lo[0] + 0.6 * hi[0], 0.5 * (lo[1] + hi[1]), ceiling.height_m() - 1.3),
            UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7),
        );
        let all = exact_readings(&truth, &camera, &ceiling);
        // 16 sightings spread over the views (as the selector spreads them).
        assert!(all.len() >= 32, "{} sightings", all.len());
        let readings: Vec<Reading> = all.iter().step_by(all.len() / 16).take(16).copied().collect();
        assert_eq!(readings.len(), 16);
        let start = Isometry3::from_parts(
            Translation3::from(truth.translation.vector + Vector3::new(0.01, -0.008, 0.005)),
            truth.rotation * UnitQuaternion::from_euler_angles(0.02, 0.01, -0.03),
        );
        let fix = solve(&readings, &camera, &start, &CollinearityParams::default()).unwrap();
        let dp = (fix.world_from_ball.translation.vector - truth.translation.vector).norm();
        let da = fix.world_from_ball.rotation.angle_to(&truth.rotation);
        assert!(dp < 1e-9, "position off by {dp} m");
        assert!(da < 1e-9, "orientation off by {da} rad");
        assert!(fix.chi2 < 1e-12, "χ² {}", fix.chi2);
        assert_eq!(fix.readings, 16);
        // The start was wrong by 13 mm and 2°: the solution moved from it.
        assert!((start.translation.vector - truth.translation.vector).norm() > 0.01);
    }

    #[test]
    fn too_few_or_bad_readings_are_refused() {
        let ceiling = Ceiling::unc_default();
        let camera = CameraModel::pinhole(&HiBall::design());
        let (lo, hi) = ceiling.bounds_xy();
        let truth = Isometry3::translation(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), ceiling.height_m() - 1.5);
        let mut readings = exact_readings(&truth, &camera, &ceiling);
        assert!(solve(&readings[..3], &camera, &truth, &CollinearityParams::default()).is_err());
        readings[0].var_uv_m2[0] = f64::NAN;
        assert!(solve(&readings[..8], &camera, &truth, &CollinearityParams::default()).is_err());
        assert!(solve_windows(&readings, &camera, &truth, 2, &CollinearityParams::default()).is_err());
    }

    #[test]
    fn windows_chain_from_the_previous_solution() {
        let ceiling = Ceiling::unc_default();
        let camera = CameraModel::pinhole(&HiBall::design());
        let (lo, hi) = ceiling.bounds_xy();
        let truth = Isometry3::translation(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), ceiling.height_m() - 1.5);
        let readings = exact_readings(&truth, &camera, &ceiling);
        let start = Isometry3::from_parts(Translation3::from(truth.translation.vector + Vector3::new(0.02, 0.0, 0.0)), truth.rotation);
        let fixes = solve_windows(&readings, &camera, &start, 8, &CollinearityParams::default()).unwrap();
        assert_eq!(fixes.len(), readings.len() / 8);
        for f in &fixes {
            assert!((f.world_from_ball.translation.vector - truth.translation.vector).norm() < 1e-8);
        }
        // Each later window starts at the solution, so it needs fewer iterations than the first.
        assert!(fixes[1].iterations <= fixes[0].iterations);
    }
}
