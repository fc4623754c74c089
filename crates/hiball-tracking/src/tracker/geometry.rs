//! How well the LEDs the ball has just read pin its pose, by themselves.
//!
//! The SCAAT filter's covariance (§5.3) rests on two things: the readings and the motion model.
//! With many LEDs in many views the readings dominate. With few — a probe laid on its side near
//! the ceiling's edge, seeing 3–4 LEDs through one or two views (§6.1.1) — the pose is carried
//! by the motion model alone, and an error in the LED map or a manoeuvre the process noise does
//! not expect moves the estimate along directions the readings barely see, while the covariance
//! still looks small (see docs/decisions.md, "Lock is lost when the LEDs read in the last 20 ms
//! pin the position worse than 2.5 mm").
//!
//! [`GeometryWindow`] asks a question the motion model cannot bias: how well would the distinct
//! (view, LED) pairs the ball read in the last [`crate::tracker::LockParams::geometry_window_s`]
//! determine its pose by themselves, each LED's map uncertainty counted once (a map error does
//! not average away over repeated readings of the same LED)? Each pair's latest reading
//! contributes `Hᵀ S⁻¹ H`, `H` the 2×6 Jacobian of eq. (3)–(4) in position and world-frame
//! rotation at the estimate, `S = R + J_l P_l J_lᵀ`; the position block of the inverse of their
//! sum is the batch covariance, and the lock monitor uses its largest axis. The window is short
//! (20 ms by default), so the pairs are the LEDs and views in use *now*; the check does not rely on
//! the filter's velocity, which is what goes wrong when few LEDs are in view.

use nalgebra::{Matrix2, Matrix3, SMatrix, UnitQuaternion, Vector3};

use crate::filter::measurement_jacobian;

/// The most distinct (view, LED) pairs kept. Chosen: in normal tracking the selector reads a
/// different LED almost every cycle, so 48 pairs are the last ≈ 16 ms of readings across many
/// views — far more geometry than the lock needs; with few LEDs in view every pair fits.
pub const GEOMETRY_PAIRS: usize = 48;

type Info = SMatrix<f64, 6, 6>;

#[derive(Debug, Clone, Copy)]
struct Pair {
    view: u8,
    led: u32,
    t_s: f64,
    /// `Hᵀ S⁻¹ H` of the reading.
    info: Info,
}

/// The readings of the last [`crate::tracker::LockParams::geometry_window_s`], one entry per
/// (view, LED) pair. Fixed capacity, no allocation per step.
#[derive(Debug, Clone)]
pub struct GeometryWindow {
    pairs: Vec<Pair>,
    /// The sum of the held pairs' information, kept as pairs come and go, and formed again from
    /// the pairs after every [`RESUM_EVERY`] changes (so that round-off from the subtractions
    /// cannot build up).
    sum: Info,
    changes: u32,
}

/// Changes to the window after which [`GeometryWindow`]'s running sum is formed again from scratch.
const RESUM_EVERY: u32 = 32;

impl Default for GeometryWindow {
    fn default() -> Self {
        GeometryWindow { pairs: Vec::with_capacity(GEOMETRY_PAIRS), sum: Info::zeros(), changes: 0 }
    }
}

impl GeometryWindow {
    /// Forget every reading (a fresh filter).
    pub fn clear(&mut self) {
        self.pairs.clear();
        self.sum = Info::zeros();
        self.changes = 0;
    }

    /// Count `n` changes to the pairs; after [`RESUM_EVERY`], form the sum again from the pairs.
    fn changed(&mut self, n: u32) {
        self.changes += n;
        if self.changes >= RESUM_EVERY {
            self.sum = self.pairs.iter().fold(Info::zeros(), |s, p| s + p.info);
            self.changes = 0;
        }
    }

    /// Drop the pairs `drop` says, taking their information out of the sum.
    fn drop_where(&mut self, drop: impl Fn(&Pair) -> bool) {
        let before = self.pairs.len();
        let mut sum = self.sum;
        self.pairs.retain(|p| {
            let gone = drop(p);
            if gone {
                sum -= p.info;
            }
            !gone
        });
        self.sum = sum;
        let removed = (before - self.pairs.len()) as u32;
        if removed > 0 {
            if self.pairs.is_empty() {
                self.clear();
            } else {
                self.changed(removed);
            }
        }
    }

    /// Number of pairs held.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether no pair is held.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Record an accepted reading at `t_s` of LED `led` (estimated position `led_m`, covariance
    /// `led_cov_m2`) through `view` (view matrix `view_matrix`, measurement covariance `r_m2`)
    /// from the pose `(rotation, position_m)`. It replaces the pair's previous reading, or, with
    /// the window full, the oldest. A reading behind the view is ignored.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &mut self,
        t_s: f64,
        view: u8,
        led: u32,
        view_matrix: &nalgebra::Matrix3x4<f64>,
        rotation: &UnitQuaternion<f64>,
        position_m: &Vector3<f64>,
        led_m: &Vector3<f64>,
        led_cov_m2: &Matrix3<f64>,
        r_m2: &Matrix2<f64>,
    ) {
        let Some((_, j_p, j_phi, j_l)) = measurement_jacobian(view_matrix, rotation, position_m, &Vector3::zeros(), led_m) else { return };
        // Body-frame increments φ with R·exp(φ) = exp(θ)·R: φ = Rᵀθ, so ∂uv/∂θ = ∂uv/∂φ · Rᵀ.
        let j_theta = j_phi * rotation.to_rotation_matrix().into_inner().transpose();
        let s = r_m2 + j_l * led_cov_m2 * j_l.transpose();
        let mut h = SMatrix::<f64, 2, 6>::zeros();
        h.fixed_view_mut::<2, 3>(0, 0).copy_from(&j_p);
        h.fixed_view_mut::<2, 3>(0, 3).copy_from(&j_theta);
        let Some(s_inv) = s.try_inverse() else { return };
        let info = h.transpose() * s_inv * h;
        if !(info.as_slice().iter().fold(true, |ok, v| ok & v.is_finite()) && t_s.is_finite()) {
            return;
        }
        let entry = Pair { view, led, t_s, info };
        let slot = self.pairs.iter().position(|p| p.view == view && p.led == led).or_else(|| {
            (self.pairs.len() >= GEOMETRY_PAIRS).then(|| (0..self.pairs.len()).min_by(|&a, &b| self.pairs[a].t_s.total_cmp(&self.pairs[b].t_s)).unwrap_or(0))
        });
        match slot {
            Some(k) => {
                self.sum -= self.pairs[k].info;
                self.pairs[k] = entry;
            }
            None => self.pairs.push(entry),
        }
        self.sum += info;
        self.changed(1);
    }

    /// Drop the pairs read through `view` (it has just failed to see an LED: a hand over its
    /// lens, §6.1.1's occlusions; what it read before no longer describes the geometry in use).
    pub fn forget_view(&mut self, view: u8) {
        self.drop_where(|p| p.view == view);
    }

    /// Drop the pairs read before `t_s`.
    pub fn expire_before(&mut self, t_s: f64) {
        self.drop_where(|p| !(p.t_s >= t_s));
    }

    /// The largest per-axis standard deviation, metres, of the position the held pairs alone
    /// determine; infinite when they do not determine the pose (fewer than three pairs, or a
    /// degenerate geometry).
    pub fn position_std_m(&self) -> f64 {
        if self.pairs.len() < 3 {
            return f64::INFINITY;
        }
        let sum = self.sum;
        // Scale to unit diagonal so that the position (per m) and rotation (per rad) blocks
        // condition alike.
        let d: SMatrix<f64, 6, 1> = SMatrix::from_fn(|i, _| sum[(i, i)]);
        if d.iter().any(|&v| !(v > 0.0 && v.is_finite())) {
            return f64::INFINITY;
        }
        let scale: SMatrix<f64, 6, 1> = d.map(|v| 1.0 / v.sqrt());
        let scaled = Info::from_fn(|i, j| sum[(i, j)] * scale[i] * scale[j]);
        let Some(chol) = scaled.cholesky() else { return f64::INFINITY };
        let cov = chol.inverse();
        // A near-singular information (condition beyond what f64 resolves) is no geometry.
        if (0..6).any(|i| !(cov[(i, i)] > 0.0 && cov[(i, i)] < 1e12)) {
            return f64::INFINITY;
        }
        (0..3).map(|i| cov[(i, i)] * scale[i] * scale[i]).fold(0.0f64, f64::max).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hiball_models::ball::{CameraModel, HiBall, ViewId};
    use hiball_models::ceiling::Ceiling;
    use nalgebra::{Isometry3, Point3};

    /// The default ceiling, the design camera and a ball 1.5 m below the ceiling's centre.
    fn lab_centre() -> (Ceiling, CameraModel, Isometry3<f64>) {
        let ceiling = Ceiling::unc_default();
        let camera = CameraModel::pinhole(&HiBall::design());
        let (lo, hi) = ceiling.bounds_xy();
        let pose = Isometry3::translation(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), ceiling.height_m() - 1.5);
        (ceiling, camera, pose)
    }

    /// Readings of many LEDs through several views pin the pose to sub-millimetre; two LEDs never
    /// do; the same LEDs read again add nothing (their map error does not average away).
    #[test]
    fn distinct_leds_pin_the_pose_repeated_readings_do_not() {
        let (ceiling, camera, pose) = lab_centre();
        let led_cov = Matrix3::identity() * (0.5e-3f64).powi(2);
        let r = Matrix2::identity() * 3.3e-10;
        let mut readings = Vec::new();
        for view in ViewId::all() {
            for led in ceiling.leds() {
                let p = pose.inverse_transform_point(&Point3::from(led.position_m.coords));
                if let Some(uv) = camera.project(view, &p) {
                    if uv[0].abs() < 0.4 * camera.active_side_m(view) && uv[1].abs() < 0.4 * camera.active_side_m(view) {
                        readings.push((view, led));
                    }
                }
            }
        }
        assert!(readings.len() > 40, "{} readings", readings.len());
        let mut w = GeometryWindow::default();
        let step = readings.len() / 40;
        for (k, (view, led)) in readings.iter().step_by(step).take(40).enumerate() {
            w.record(k as f64 * 1e-3, view.0, led.id.0, &camera.view_matrix(*view), &pose.rotation, &pose.translation.vector, &led.position_m.coords, &led_cov, &r);
        }
        let many = w.position_std_m();
        assert!(many < 1e-3, "40 pairs: {many} m");

        let mut few = GeometryWindow::default();
        for (k, (view, led)) in readings.iter().take(2).enumerate() {
            few.record(k as f64 * 1e-3, view.0, led.id.0, &camera.view_matrix(*view), &pose.rotation, &pose.translation.vector, &led.position_m.coords, &led_cov, &r);
        }
        assert!(few.position_std_m().is_infinite());
        // Re-reading the same three pairs a hundred times changes nothing.
        let mut three = GeometryWindow::default();
        for rep in 0..100 {
            for (k, (view, led)) in readings.iter().step_by(step).take(3).enumerate() {
                three.record((rep * 3 + k) as f64 * 1e-3, view.0, led.id.0, &camera.view_matrix(*view), &pose.rotation, &pose.translation.vector, &led.position_m.coords, &led_cov, &r);
            }
            assert_eq!(three.len(), 3);
        }
        let once = {
            let mut once = GeometryWindow::default();
            for (k, (view, led)) in readings.iter().step_by(step).take(3).enumerate() {
                once.record(k as f64 * 1e-3, view.0, led.id.0, &camera.view_matrix(*view), &pose.rotation, &pose.translation.vector, &led.position_m.coords, &led_cov, &r);
            }
            once.position_std_m()
        };
        let again = three.position_std_m();
        assert!((once - again).abs() <= 1e-9 * once.max(1e-9) || (once.is_infinite() && again.is_infinite()), "{once} vs {again}");
        // A view that fails to see drops out of the geometry.
        let before = w.len();
        let view0 = readings[0].0 .0;
        let of_view0 = readings.iter().step_by(step).take(40).filter(|(v, _)| v.0 == view0).count();
        w.forget_view(view0);
        assert_eq!(w.len(), before - of_view0);
        // Expiry drops old pairs.
        w.expire_before(1e9);
        assert!(w.is_empty() && w.position_std_m().is_infinite());
    }

    /// The running sum of information is the sum over the held pairs, whatever sequence of
    /// readings, replacements, expiries and lost views made the window.
    #[test]
    fn the_running_sum_is_the_sum_of_the_held_pairs() {
        use rand::{Rng, SeedableRng};
        let (ceiling, camera, pose) = lab_centre();
        let r = Matrix2::identity() * 3.3e-10;
        let mut readings = Vec::new();
        for view in ViewId::all() {
            for led in ceiling.leds() {
                let p = pose.inverse_transform_point(&Point3::from(led.position_m.coords));
                if camera.project(view, &p).is_some() {
                    readings.push((view, led));
                }
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut w = GeometryWindow::default();
        let mut worst = 0.0f64;
        for k in 0..5000 {
            let t = k as f64 * 2.5e-4;
            let (view, led) = readings[rng.gen_range(0..readings.len().min(200))];
            // LED covariances spanning six orders of magnitude, so that large terms come and go.
            let led_cov = Matrix3::identity() * 10f64.powf(rng.gen_range(-14.0..-8.0));
            w.record(t, view.0, led.id.0, &camera.view_matrix(view), &pose.rotation, &pose.translation.vector, &led.position_m.coords, &led_cov, &r);
            if rng.gen_bool(0.02) {
                w.forget_view(view.0);
            }
            w.expire_before(t - 0.02);
            let exact = w.pairs.iter().fold(Info::zeros(), |s, p| s + p.info);
            let scale = exact.amax().max(1e-300);
            worst = worst.max((w.sum - exact).amax() / scale);
        }
        assert!(worst < 1e-12, "running sum off by {worst:e} of its largest element");
        w.expire_before(1e9);
        assert_eq!(w.sum, Info::zeros());
    }
}
