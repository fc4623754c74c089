//! Integration tests of the SCAAT filter and the closed loop (paper §5.3–§5.4):
//! the measurement Jacobian against finite differences, the public update against a dense
//! textbook EKF, filter consistency (NEES) over many seeds, the quaternion staying unit, the
//! covariance staying symmetric positive definite, bit-identical runs, rejection of bad input and
//! of outliers, online LED autocalibration and the LED database through a tracker.
//!
//! Run with `cargo test --release -p hiball-core --test scaat` (the long closed-loop runs are
//! slow in a debug build).

use nalgebra::{Isometry3, Matrix2, Point3, SMatrix, SVector, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use hiball::ball::{CameraModel, HiBall, ViewId, NUM_VIEWS};
use hiball::ceiling::Ceiling;
use hiball::device::{Hardware, MeasureRequest, Measurement, Outcome};
use hiball::filter::{measurement_jacobian, predict_uv, FilterParams, LedDatabase, LedEstimate, Observation, Rejection, ScaatFilter, UpdateOutcome, STATE_DIM};
use hiball::motion::{generated_path, Room, Trajectory};
use hiball::sim::{run_closed_loop, start_tracker, CameraChoice, Lab, LabConfig, RunLog, RunOptions};
use hiball::tracker::{StepKind, Tracker, TrackerConfig};

type Cov12 = SMatrix<f64, STATE_DIM, STATE_DIM>;

// ---------------------------------------------------------------------------------------------
// helpers

/// The room the built-in paths are placed in under the default (UNC) ceiling, as `explore` does.
fn room(ceiling: &Ceiling) -> Room {
    Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m())
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// A random rotation (uniform on SO(3)).
fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    let q = nalgebra::Quaternion::new(normal(rng), normal(rng), normal(rng), normal(rng));
    UnitQuaternion::from_quaternion(q)
}

/// A world point that view `view` of a ball with rotation `r` at `p` sees at ideal sensor
/// coordinates `uv`, `range_m` from the view's centre of projection.
fn point_seen_at(camera: &CameraModel, view: ViewId, r: &UnitQuaternion<f64>, p: &Vector3<f64>, uv: [f64; 2], range_m: f64) -> Vector3<f64> {
    let (origin, dir) = camera.ray_in_ball(view, uv);
    let in_ball = origin.coords + range_m * dir.into_inner();
    p + r * in_ball
}

/// The 6-D pose error `[p_true − p_est, log(R_est⁻¹·R_true)]` in the filter's convention (body
/// increment, `R = q·exp(φ)`, so `R_true = R_est·exp(δφ)`).
fn pose_error(est: &Isometry3<f64>, truth: &Isometry3<f64>) -> SVector<f64, 6> {
    let dp = truth.translation.vector - est.translation.vector;
    let dphi = (est.rotation.inverse() * truth.rotation).scaled_axis();
    SVector::<f64, 6>::new(dp.x, dp.y, dp.z, dphi.x, dphi.y, dphi.z)
}

/// The `[p, φ]` block of the 12×12 covariance.
fn pose_block(p: &Cov12) -> SMatrix<f64, 6, 6> {
    let idx = [0, 1, 2, 6, 7, 8];
    SMatrix::<f64, 6, 6>::from_fn(|r, c| p[(idx[r], idx[c])])
}

/// Wilson–Hilferty approximation of the `p`-quantile of χ² with `dof` degrees of freedom, given
/// the standard normal quantile `z` of `p` (relative error below 1e-3 for `dof` ≥ 100).
fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}

/// Every number of a run log as bits, so two logs compare exactly (NaN included).
fn log_bits(log: &RunLog) -> Vec<u64> {
    let mut out = Vec::new();
    for i in 0..log.len() {
        out.push(log.t_s[i].to_bits());
        out.push(log.ball[i] as u64);
        out.extend(log.position_m[i].iter().map(|v| v.to_bits()));
        out.extend(log.quat_xyzw[i].iter().map(|v| v.to_bits()));
        out.extend(log.true_position_m[i].iter().map(|v| v.to_bits()));
        out.extend(log.true_quat_xyzw[i].iter().map(|v| v.to_bits()));
        out.push(log.kind[i] as u64);
        out.push(log.locked[i] as u64);
        out.push(log.position_std_m[i].to_bits());
        out.push(log.view[i] as u64);
        out.push(log.led[i] as u64);
    }
    out
}

fn filter_bits(f: &ScaatFilter) -> Vec<u64> {
    let w = f.world_from_ball();
    let mut out: Vec<u64> = f.state().iter().chain(f.covariance().iter()).map(|v| v.to_bits()).collect();
    out.extend(w.rotation.coords.iter().chain(w.translation.vector.iter()).map(|v| v.to_bits()));
    out.push(f.time_s().to_bits());
    out
}

fn led_bits(l: &LedEstimate) -> Vec<u64> {
    let mut out: Vec<u64> = l.position_m.iter().chain(l.covariance_m2.iter()).map(|v| v.to_bits()).collect();
    out.push(l.updates as u64);
    out.push(l.last_used_s.to_bits());
    out
}

/// A lab with one ball on the built-in path `name` under the default ceiling.
fn lab_on_path(name: &str, duration_s: f64, path_seed: u64, config: LabConfig) -> Lab {
    let ceiling = Ceiling::unc_default();
    let path = generated_path(name, duration_s, path_seed, &room(&ceiling)).unwrap();
    Lab::new(ceiling, vec![path], config).unwrap()
}

/// RMS error (m) against the truth of the design positions and of the estimates, over the LEDs
/// refined at least `min_updates` times, and how many there are.
fn led_rms(lab: &Lab, db: &LedDatabase, min_updates: u32) -> (f64, f64, usize) {
    let truth = lab.truth();
    let true_m = truth.led_positions_m();
    let (mut e0, mut e1, mut n) = (0.0, 0.0, 0usize);
    for (i, l) in db.leds().iter().enumerate() {
        if l.updates >= min_updates {
            e0 += (lab.ceiling().leds()[i].position_m - true_m[i]).norm_squared();
            e1 += (l.position_m - true_m[i].coords).norm_squared();
            n += 1;
        }
    }
    ((e0 / n as f64).sqrt(), (e1 / n as f64).sqrt(), n)
}

/// RMS position error of a run log, metres.
fn position_rmse(log: &RunLog) -> f64 {
    let se: f64 = (0..log.len()).map(|i| (0..3).map(|k| (log.position_m[i][k] - log.true_position_m[i][k]).powi(2)).sum::<f64>()).sum();
    (se / log.len() as f64).sqrt()
}

// ---------------------------------------------------------------------------------------------
// the measurement model

/// §5.3 eq. (3)–(4): the analytic Jacobians with respect to position, incremental angles
/// (including non-zero φ, where the right Jacobian of SO(3) matters) and LED position against
/// central finite differences, through real design view matrices of many views, with LEDs
/// placed across each view's field.
#[test]
fn measurement_jacobian_matches_central_differences_through_design_views() {
    let camera = CameraModel::pinhole(&HiBall::design());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut checked = 0;
    for view in (0..NUM_VIEWS as u8).map(ViewId) {
        let vm = camera.view_matrix(view);
        for _ in 0..4 {
            let q = random_rotation(&mut rng);
            let p = Vector3::new(rng.gen_range(0.0..5.0), rng.gen_range(0.0..8.0), rng.gen_range(0.5..2.0));
            let phi_scale = [0.0, 1e-3, 0.05, 0.4][checked % 4];
            let phi = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)) * phi_scale;
            let r = q * UnitQuaternion::from_scaled_axis(phi);
            let half = 0.5 * camera.active_side_m(view);
            let uv0 = [rng.gen_range(-half..half), rng.gen_range(-half..half)];
            let l = point_seen_at(&camera, view, &r, &p, uv0, rng.gen_range(0.8..4.0));
            let (uv, jp, jphi, jl) = measurement_jacobian(&vm, &q, &p, &phi, &l).expect("LED in front of the view");
            assert!((uv[0] - uv0[0]).abs() < 1e-12 && (uv[1] - uv0[1]).abs() < 1e-12, "the LED was placed at {uv0:?}, predicted {uv:?}");
            // the prediction agrees with the camera model's own projection of the LED in the ball
            let in_ball = Point3::from(r.inverse() * (l - p));
            let proj = camera.project(view, &in_ball).unwrap();
            assert!((proj[0] - uv[0]).abs() < 1e-15 && (proj[1] - uv[1]).abs() < 1e-15);

            for (what, j, h) in [("p", jp, 1e-5), ("phi", jphi, 1e-6), ("l", jl, 1e-5)] {
                let jmax = j.abs().max();
                assert!(jmax > 1e-4, "{what}: Jacobian suspiciously small ({jmax})");
                for k in 0..3 {
                    let mut d = Vector3::zeros();
                    d[k] = h;
                    let f = |s: f64| -> [f64; 2] {
                        match what {
                            "p" => predict_uv(&vm, &q, &(p + s * d), &phi, &l),
                            "phi" => predict_uv(&vm, &q, &p, &(phi + s * d), &l),
                            _ => predict_uv(&vm, &q, &p, &phi, &(l + s * d)),
                        }
                        .unwrap()
                    };
                    let (a, b) = (f(1.0), f(-1.0));
                    for i in 0..2 {
                        let fd = (a[i] - b[i]) / (2.0 * h);
                        let err = (fd - j[(i, k)]).abs();
                        assert!(err <= 1e-7 * jmax, "view {} {what}: d uv{i}/d{k}: analytic {} vs central difference {fd} (φ scale {phi_scale})", view.0, j[(i, k)]);
                    }
                }
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 4 * NUM_VIEWS);
}

/// The LED behind a view (`c_z ≤ 0`) gives no prediction.
#[test]
fn prediction_behind_the_view_is_none() {
    let camera = CameraModel::pinhole(&HiBall::design());
    let vm = camera.view_matrix(ViewId(0));
    let q = UnitQuaternion::identity();
    let p = Vector3::new(1.0, 1.0, 1.7);
    // view 0 looks up through the top lens: an LED above is seen, one below is not
    assert!(predict_uv(&vm, &q, &p, &Vector3::zeros(), &Vector3::new(1.0, 1.0, 3.0)).is_some());
    assert!(predict_uv(&vm, &q, &p, &Vector3::zeros(), &Vector3::new(1.0, 1.0, 0.5)).is_none());
}

// ---------------------------------------------------------------------------------------------
// the update, against a textbook EKF

struct UpdateCase {
    filter: ScaatFilter,
    camera: CameraModel,
    led: LedEstimate,
    obs: Observation,
    p0: Cov12,
}

/// A filter at a random pose with a random (dense, SPD) covariance, an LED in view 3 with a
/// dense covariance, and a measurement a little off the prediction, at the filter's own time
/// (so no time update happens and the measurement step is isolated).
fn update_case(seed: u64, use_autocal: bool) -> UpdateCase {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let camera = CameraModel::pinhole(&HiBall::design());
    let view = ViewId(3);
    let q = random_rotation(&mut rng);
    let p = Vector3::new(2.0, 3.0, 1.6);
    let pose = Isometry3::from_parts(Translation3::from(p), q);
    let a = Cov12::from_fn(|_, _| rng.gen_range(-1.0..1.0));
    let scale = SVector::<f64, STATE_DIM>::from_fn(|i, _| [1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 2e-3, 2e-3, 2e-3, 1e-2, 1e-2, 1e-2][i]);
    let p0 = Cov12::from_diagonal(&scale) * (a * a.transpose() + Cov12::identity()) * Cov12::from_diagonal(&scale);
    let params = FilterParams { use_autocal, gate_chi2: 1e300, ..FilterParams::default() };
    let filter = ScaatFilter::new(&pose, 5.0, p0, params).unwrap();
    let l = point_seen_at(&camera, view, &q, &p, [2e-4, -5e-4], 2.3);
    let b = nalgebra::Matrix3::from_fn(|_, _| rng.gen_range(-1.0..1.0)) * 2e-3;
    let led = LedEstimate { position_m: l, covariance_m2: b * b.transpose() + nalgebra::Matrix3::identity() * 1e-6, updates: 3, last_used_s: 4.0, gate_rejections: 0, relearn_readings: 0 };
    let obs = Observation { t_s: 5.0, view, uv_measured_m: [2e-4 + 3e-6, -5e-4 - 2e-6], var_uv_m2: [4e-12, 9e-12] };
    UpdateCase { filter, camera, led, obs, p0 }
}

/// One public [`ScaatFilter::update`] equals the textbook EKF step written out densely here:
/// `S = HPHᵀ + R`, `K = PHᵀS⁻¹`, `x⁺ = x + K(z − h(x))`, `P⁺ = (I − KH)P`, with `H` from the
/// public Jacobian — both without autocalibration (the LED's covariance enters `S`) and with it
/// (the state augmented with the LED, §5.4). The fold of the orientation increment is checked
/// too: the new quaternion is `q·exp(φ⁺)` and `φ` is zero afterwards.
#[test]
fn public_update_equals_the_dense_textbook_ekf_step() {
    for use_autocal in [false, true] {
        for seed in 1..6 {
            let UpdateCase { mut filter, camera, mut led, obs, p0 } = update_case(seed, use_autocal);
            let q0 = filter.world_from_ball().rotation;
            let x0 = *filter.state();
            let led0 = led;
            let vm = camera.view_matrix(obs.view);
            let p: Vector3<f64> = x0.fixed_rows::<3>(0).into();
            let (uv, jp, jphi, jl) = measurement_jacobian(&vm, &q0, &p, &Vector3::zeros(), &led.position_m).unwrap();
            let r_res = Vector2::new(obs.uv_measured_m[0] - uv[0], obs.uv_measured_m[1] - uv[1]);
            let floor = FilterParams::default().measurement_variance_floor_m2;
            let rm = Matrix2::new(obs.var_uv_m2[0] + floor, 0.0, 0.0, obs.var_uv_m2[1] + floor);

            // 15-state augmented problem; without autocal the LED is a nuisance whose covariance
            // enters S but which is not updated
            let mut pa = SMatrix::<f64, 15, 15>::zeros();
            pa.fixed_view_mut::<12, 12>(0, 0).copy_from(&p0);
            pa.fixed_view_mut::<3, 3>(12, 12).copy_from(&led.covariance_m2);
            let mut h = SMatrix::<f64, 2, 15>::zeros();
            h.fixed_view_mut::<2, 3>(0, 0).copy_from(&jp);
            h.fixed_view_mut::<2, 3>(0, 6).copy_from(&jphi);
            h.fixed_view_mut::<2, 3>(0, 12).copy_from(&jl);
            let s = h * pa * h.transpose() + rm;
            let s_inv = s.try_inverse().unwrap();
            let k = pa * h.transpose() * s_inv;
            let (dx, p_post) = if use_autocal {
                (k * r_res, (SMatrix::<f64, 15, 15>::identity() - k * h) * pa)
            } else {
                let k12 = k.fixed_view::<12, 2>(0, 0).into_owned();
                let h12 = h.fixed_view::<2, 12>(0, 0).into_owned();
                let mut dx = SVector::<f64, 15>::zeros();
                dx.fixed_rows_mut::<12>(0).copy_from(&(k12 * r_res));
                let mut pp = pa;
                pp.fixed_view_mut::<12, 12>(0, 0).copy_from(&((Cov12::identity() - k12 * h12) * p0));
                (dx, pp)
            };
            let d2_expected = r_res.dot(&(s_inv * r_res));

            let out = filter.update(&obs, &camera, &mut led, 0.5 * camera.active_side_m(obs.view));
            let UpdateOutcome::Updated { mahalanobis2 } = out else { panic!("autocal {use_autocal} seed {seed}: {out:?}") };
            assert!((mahalanobis2 - d2_expected).abs() <= 1e-10 * d2_expected, "d² {mahalanobis2} vs {d2_expected}");

            let x1 = filter.state();
            for i in [0, 1, 2, 3, 4, 5, 9, 10, 11] {
                let want = x0[i] + dx[i];
                let tol = 1e-12 * dx.fixed_rows::<12>(0).abs().max() + 1e-15 * x0[i].abs();
                assert!((x1[i] - want).abs() <= tol, "autocal {use_autocal} seed {seed}: x[{i}] {} vs {want}", x1[i]);
            }
            for i in 6..9 {
                assert_eq!(x1[i], 0.0, "φ must be zeroed by the fold");
            }
            let phi_post = Vector3::new(dx[6], dx[7], dx[8]);
            let q_want = q0 * UnitQuaternion::from_scaled_axis(phi_post);
            assert!(filter.world_from_ball().rotation.angle_to(&q_want) < 1e-13, "the fold must give q·exp(φ⁺)");
            let pmax = p0.abs().max();
            let p1 = filter.covariance();
            let diff = (p1 - p_post.fixed_view::<12, 12>(0, 0)).abs().max();
            assert!(diff <= 1e-12 * pmax, "autocal {use_autocal} seed {seed}: covariance differs by {diff:e} (max {pmax:e})");
            if use_autocal {
                let dl = Vector3::new(dx[12], dx[13], dx[14]);
                assert!((led.position_m - (led0.position_m + dl)).abs().max() <= 1e-12 * dl.abs().max() + 1e-15 * led0.position_m.abs().max());
                let lmax = led0.covariance_m2.abs().max();
                let dc = (led.covariance_m2 - p_post.fixed_view::<3, 3>(12, 12)).abs().max();
                assert!(dc <= 1e-12 * lmax, "LED covariance differs by {dc:e}");
                assert_eq!(led.updates, led0.updates + 1);
                assert!(dl.norm() > 1e-7, "the LED must move with autocalibration on");
            } else {
                assert_eq!(led_bits(&led), led_bits(&led0), "without autocalibration the LED estimate must not change");
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// consistency (NEES)

/// Sample a path from the filter's own process model (§5.3 eq. (1)–(2)): each of the six pose
/// elements an integrated random walk with spectral density `mu`, sampled exactly every `dt_s`
/// (`[pose, rate]` increments ~ N(F·x, Q)), orientation as body-frame increments `q ← q·exp(δφ)`
/// with the angular velocity in the ball frame — the filter's conventions.
#[allow(clippy::too_many_arguments)]
fn process_model_path(rng: &mut ChaCha8Rng, start: &Isometry3<f64>, v0: Vector3<f64>, w0: Vector3<f64>, mu_p: f64, mu_r: f64, dt_s: f64, duration_s: f64) -> Trajectory {
    let n = (duration_s / dt_s).ceil() as usize + 1;
    let (mut p, mut v, mut q, mut w) = (start.translation.vector, v0, start.rotation, w0);
    let mut t_s = Vec::with_capacity(n);
    let mut poses = Vec::with_capacity(n);
    // Cholesky factor of Q/μ = [[dt³/3, dt²/2], [dt²/2, dt]]
    let l11 = (dt_s.powi(3) / 3.0).sqrt();
    let l21 = (dt_s * dt_s / 2.0) / l11;
    let l22 = (dt_s - l21 * l21).sqrt();
    for k in 0..n {
        t_s.push(k as f64 * dt_s);
        poses.push(Isometry3::from_parts(Translation3::from(p), q));
        let mut dphi = Vector3::zeros();
        for i in 0..3 {
            let (a, b) = (normal(rng), normal(rng));
            p[i] += v[i] * dt_s + mu_p.sqrt() * l11 * a;
            v[i] += mu_p.sqrt() * (l21 * a + l22 * b);
            let (a, b) = (normal(rng), normal(rng));
            dphi[i] = w[i] * dt_s + mu_r.sqrt() * l11 * a;
            w[i] += mu_r.sqrt() * (l21 * a + l22 * b);
        }
        q *= UnitQuaternion::from_scaled_axis(dphi);
    }
    Trajectory::new(t_s, poses).unwrap()
}

/// NEES statistics of [`nees_runs`].
struct NeesStats {
    /// Average NEES over the runs at each step.
    anees: Vec<f64>,
    /// Mean over steps and runs of the 3-D position-only NEES.
    mean_position: f64,
    /// Measurements the filters rejected, all runs.
    rejected: u64,
}

/// `runs` closed-loop runs of `steps` measurement cycles each, in the consistency set-up of
/// [`nees_lies_in_its_chi_square_band_over_many_seeds`], with the filter's variance floor
/// `floor_m2`.
fn nees_runs(runs: usize, steps: usize, floor_m2: f64) -> NeesStats {
    let ceiling = Ceiling::unc_default();
    let mu = 1.0;
    let mut sum_nees = vec![0.0; steps];
    let mut sum_pos = 0.0;
    let mut rejected = 0u64;
    for run in 0..runs as u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + run);
        let yaw = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let start = Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw));
        let sv = 0.05; // the initial velocity σ that start_tracker's covariance states, m/s and rad/s
        let v0 = Vector3::from_fn(|_, _| sv * normal(&mut rng));
        let w0 = Vector3::from_fn(|_, _| sv * normal(&mut rng));
        let path = process_model_path(&mut rng, &start, v0, w0, mu, mu, 1e-4, 0.25);
        let lab_config = LabConfig { led_error_sigma_m: 0.0, use_unit_optics: false, seed: 2000 + run, ..LabConfig::default() };
        let mut lab = Lab::new(ceiling.clone(), vec![path], lab_config).unwrap();
        // The paper's single filter: the truth below samples its one process model (the
        // multiple-model filter mixes in stiffer ones the truth does not follow).
        let mut config = TrackerConfig { led_sigma_m: 1e-7, seed: 3000 + run, multiple_model: hiball::filter::MultipleModelParams::single(), ..TrackerConfig::default() };
        config.filter.use_autocal = false;
        config.filter.measurement_variance_floor_m2 = floor_m2;
        config.filter.position_noise_m2_per_s3 = [mu; 3];
        config.filter.orientation_noise_rad2_per_s3 = [mu; 3];
        let opts = RunOptions {
            initial_position_sigma_m: 1e-3,
            initial_orientation_sigma_rad: 0.05f64.to_radians(),
            seed: 4000 + run,
            camera: CameraChoice::DesignPinhole,
            ..RunOptions::default()
        };
        let mut tracker = start_tracker(&lab, config, &opts).unwrap();
        for nees_k in sum_nees.iter_mut() {
            let e = tracker.step(&mut lab).unwrap();
            let truth = lab.truth().world_from_ball(0, e.t_s);
            let err = pose_error(&e.world_from_ball, &truth);
            let pc = pose_block(&tracker.filter(0).unwrap().covariance());
            *nees_k += err.dot(&pc.cholesky().expect("SPD covariance").solve(&err));
            let pp = pc.fixed_view::<3, 3>(0, 0).into_owned();
            let ep = err.fixed_rows::<3>(0).into_owned();
            sum_pos += ep.dot(&pp.cholesky().unwrap().solve(&ep));
        }
        assert!(lab.now_s() < lab.duration_s(), "the path must outlast the run");
        rejected += tracker.filter_stats(0).unwrap().rejected();
    }
    let n = runs as f64;
    NeesStats { anees: sum_nees.iter().map(|s| s / n).collect(), mean_position: sum_pos / n / steps as f64, rejected }
}

/// Two-sided band of the average of `runs` independent χ²(6) variables at normal quantile `z`.
fn anees_band(runs: usize, z: f64) -> (f64, f64) {
    let n = runs as f64;
    (chi2_quantile(6.0 * n, -z) / n, chi2_quantile(6.0 * n, z) / n)
}

/// Filter consistency (Bar-Shalom, Li & Kirubarajan 2001, §5.4; OpenVINS `ov_eval`): the 6-D pose
/// error `e = [δp, δφ]` against the filter's own covariance, `ε = eᵀP⁻¹e`, averaged over N = 50
/// independent runs at each of 400 steps, `ε̄_k`, lies in the two-sided 95 % band of `χ²(6N)/N` at
/// (nearly) every step — about 5 % of the steps may fall outside; at most 10 % are allowed —
/// and its mean over the steps lies within the per-step 99 % band.
///
/// What is honest here: the truth is a sample of the filter's *own* process model (μ = the
/// default 1 m²/s³ and 1 rad²/s³, sampled exactly at 10 kHz), the initial error is a sample of the
/// initial covariance, the optics are ideal pinholes and the tracker has their exact model
/// (`use_unit_optics: false`, [`CameraChoice::DesignPinhole`]), the LEDs are where the design
/// says (`led_error_sigma_m = 0`) and the tracker knows it (`led_sigma_m` = 0.1 µm,
/// autocalibration off), and — because nothing here is miscalibrated — the measurement variance
/// floor is 0; the filter is the paper's single one (`MultipleModelParams::single()`), whose one
/// process model the truth samples. What remains to be consistent is exactly the filter: the process model and its
/// discretisation, the measurement model and its Jacobian, the sensor's predicted variance
/// (§6.2.1) against the simulated noise, the update, the fold and the selection's choice of
/// measurements. (LED errors the filter cannot know, or autocalibration, which drops the
/// LED–pose cross-covariance by design (§5.4), make it inconsistent for known reasons.)
#[test]
fn nees_lies_in_its_chi_square_band_over_many_seeds() {
    const RUNS: usize = 50;
    const STEPS: usize = 400;
    let st = nees_runs(RUNS, STEPS, 0.0);
    let (lo, hi) = anees_band(RUNS, 1.959964);
    let outside = st.anees.iter().filter(|&&a| a < lo || a > hi).count();
    let mean_all = st.anees.iter().sum::<f64>() / STEPS as f64;
    println!(
        "NEES over {RUNS} runs x {STEPS} steps: mean {mean_all:.3} (6 expected), position-only mean {:.3} (3 expected), \
         95% band per step [{lo:.3}, {hi:.3}], {outside} of {STEPS} steps outside, {} measurements rejected",
        st.mean_position, st.rejected
    );
    assert!(outside as f64 <= 0.10 * STEPS as f64, "{outside} of {STEPS} steps outside the 95% band [{lo:.3}, {hi:.3}]; mean ANEES {mean_all:.3}");
    let (lo99, hi99) = anees_band(RUNS, 2.575829);
    assert!((lo99..=hi99).contains(&mean_all), "mean ANEES {mean_all:.3} outside [{lo99:.3}, {hi99:.3}]");
    let (plo, phi) = (chi2_quantile(3.0 * RUNS as f64, -2.575829) / RUNS as f64, chi2_quantile(3.0 * RUNS as f64, 2.575829) / RUNS as f64);
    assert!((plo..=phi).contains(&st.mean_position), "position NEES {:.3} outside [{plo:.3}, {phi:.3}]", st.mean_position);
}

/// The same set-up with a small measurement variance floor, (1 µm)² per axis — small beside the
/// sensor's own predicted variance (σ ≈ 5–7 µm at head height, mostly the amplifiers' flicker
/// residual): the filter stays consistent. And the test has the power to see a wrong `R`: with a
/// floor of (7 µm)², about doubling `R`, the filter is conservative and its NEES falls below the
/// band. The shipped default floor, (18 µm)², is tuned (§6.2.3) for a lab whose LEDs and camera
/// model are not exact; in this exact set-up it is deliberately conservative, and is seen to be.
#[test]
fn small_variance_floor_keeps_the_filter_consistent_and_a_large_one_is_detected() {
    const RUNS: usize = 50;
    const STEPS: usize = 400;
    let (lo, hi) = anees_band(RUNS, 2.575829);
    let st = nees_runs(RUNS, STEPS, 1e-12);
    let mean_small = st.anees.iter().sum::<f64>() / STEPS as f64;
    let big = nees_runs(RUNS, STEPS, 49e-12);
    let mean_big = big.anees.iter().sum::<f64>() / STEPS as f64;
    let floor = FilterParams::default().measurement_variance_floor_m2;
    let tuned = nees_runs(RUNS, STEPS, floor);
    let mean_tuned = tuned.anees.iter().sum::<f64>() / STEPS as f64;
    println!("NEES with a floor of (1 µm)^2: mean {mean_small:.3}; with (7 µm)^2: {mean_big:.3}; with the default {floor:e} m^2: {mean_tuned:.3} (6 for a consistent filter; band [{lo:.3}, {hi:.3}])");
    assert!((lo..=hi).contains(&mean_small), "with a (1 µm)^2 floor, mean ANEES {mean_small:.3} outside [{lo:.3}, {hi:.3}]");
    assert!(mean_big < lo, "a doubled R should make the filter conservative: mean ANEES {mean_big:.3}");
    assert!(floor > 49e-12 && mean_tuned < mean_big, "the tuned floor {floor:e} m^2 should be more conservative still: mean ANEES {mean_tuned:.3}");
}

// ---------------------------------------------------------------------------------------------
// long runs: unit quaternion, SPD covariance

/// Drive a tracker with the default configuration along 30 s of the `vigorous` path (quick steps,
/// fast turns, crouches and jumps; manufactured optics, 3 mm LED errors, autocalibration on)
/// for `steps` measurement cycles, calling `check` after every one.
fn vigorous_run(steps: usize, mut check: impl FnMut(&Tracker, &hiball::tracker::Estimate)) -> Tracker {
    let mut lab = lab_on_path("vigorous", 30.0, 3, LabConfig { seed: 3, ..LabConfig::default() });
    let mut tracker = start_tracker(&lab, TrackerConfig::default(), &RunOptions::default()).unwrap();
    for _ in 0..steps {
        let e = tracker.step(&mut lab).unwrap();
        check(&tracker, &e);
    }
    assert!(lab.now_s() < lab.duration_s(), "the path must outlast the run");
    tracker
}

/// The external quaternion is renormalised on every fold: after more than 100,000 updates of
/// vigorous motion every estimate's quaternion is unit to 1e-15 (a few ulp). The bound is tight
/// on purpose: without the renormalisation the round-off of one multiplication per update
/// random-walks |q| away from 1 by about 3e-14 over this run (measured), which a looser bound
/// such as 1e-12 would not notice.
#[test]
fn quaternion_stays_unit_over_a_long_vigorous_run() {
    let mut worst: f64 = 0.0;
    let tracker = vigorous_run(110_000, |t, e| {
        worst = worst.max((e.world_from_ball.rotation.coords.norm() - 1.0).abs());
        worst = worst.max((t.filter(0).unwrap().world_from_ball().rotation.coords.norm() - 1.0).abs());
    });
    let stats = *tracker.filter_stats(0).unwrap();
    println!("largest | |q| - 1 | over {} updates: {worst:e}", stats.updates);
    assert!(stats.updates >= 100_000, "only {} updates", stats.updates);
    assert_eq!(tracker.stats().lost_lock, 0, "the vigorous run must be tracked throughout");
    assert!(worst < 1e-15, "|q| drifted from 1 by {worst:e}");
}

/// The covariance stays symmetric (to 1e-12 relative) and positive definite (Cholesky succeeds)
/// after every one of 100,000 cycles of a vigorous run; so do the LED covariances that
/// autocalibration extracted from the augmented update.
#[test]
fn covariance_stays_symmetric_positive_definite_over_a_long_vigorous_run() {
    let (mut worst_asym, mut min_diag_rel): (f64, f64) = (0.0, f64::INFINITY);
    let tracker = vigorous_run(100_000, |t, _| {
        let p = t.filter(0).unwrap().covariance();
        let pmax = p.abs().max();
        let asym = (p - p.transpose()).abs().max() / pmax;
        worst_asym = worst_asym.max(asym);
        assert!(asym <= 1e-12, "asymmetry {asym:e}");
        let chol = p.cholesky().expect("covariance must stay positive definite");
        let l = chol.l();
        min_diag_rel = min_diag_rel.min((0..STATE_DIM).map(|i| l[(i, i)] * l[(i, i)]).fold(f64::INFINITY, f64::min) / pmax);
    });
    println!("worst relative asymmetry {worst_asym:e}; smallest Cholesky pivot² / max|P| {min_diag_rel:e}");
    let mut refined = 0;
    for l in tracker.led_database().leds().iter().filter(|l| l.updates > 0) {
        let c = &l.covariance_m2;
        assert!((c - c.transpose()).abs().max() <= 1e-12 * c.abs().max());
        assert!(c.cholesky().is_some(), "LED covariance must stay positive definite: {c}");
        refined += 1;
    }
    assert!(refined > 100, "only {refined} LEDs refined");
}

// ---------------------------------------------------------------------------------------------
// determinism

fn walk_run(lab_seed: u64, run_seed: u64, tracker_seed: u64) -> (RunLog, String) {
    let mut lab = lab_on_path("walk", 3.0, 1, LabConfig { seed: lab_seed, ..LabConfig::default() });
    let config = TrackerConfig { seed: tracker_seed, ..TrackerConfig::default() };
    // The privileged start, whose initial error `run_seed` draws (a start from nothing has none).
    let (tracker, log) = run_closed_loop(&mut lab, config, &RunOptions { duration_s: 3.0, seed: run_seed, start_from_truth: true, ..RunOptions::default() }).unwrap();
    (log, tracker.led_database().to_json())
}

/// Two closed-loop runs with the same seeds give identical logs, bit for bit, and identical LED
/// databases; changing any one seed (the lab's, the initial error's, the tracker's view order)
/// changes the run.
#[test]
fn same_seeds_give_bit_identical_runs_and_each_seed_matters() {
    let (a, da) = walk_run(1, 1, 1);
    let (b, db) = walk_run(1, 1, 1);
    assert!(a.len() > 10_000, "{} estimates", a.len());
    assert_eq!(log_bits(&a), log_bits(&b), "same seeds, different logs");
    assert_eq!(da, db, "same seeds, different LED databases");
    for (what, (c, dc)) in [("lab seed", walk_run(2, 1, 1)), ("initial-error seed", walk_run(1, 2, 1)), ("tracker seed", walk_run(1, 1, 2))] {
        assert_ne!(log_bits(&a), log_bits(&c), "changing the {what} must change the run");
        assert_ne!(da, dc, "changing the {what} must change the LED database");
    }
}

// ---------------------------------------------------------------------------------------------
// rejection of bad input and outliers

/// A converged-looking filter (σ 0.5 mm, 0.03°) at the head position with view 0 looking at an
/// LED 1.2 m above, the observation that agrees with it, and the camera.
fn filter_with_led(use_autocal: bool) -> (ScaatFilter, CameraModel, LedEstimate, Observation) {
    let camera = CameraModel::pinhole(&HiBall::design());
    let pose = Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::from_euler_angles(0.01, -0.02, 0.3));
    let p0 = ScaatFilter::diagonal_covariance(5e-4, 0.01, 0.03f64.to_radians(), 0.01);
    let params = FilterParams { use_autocal, ..FilterParams::default() };
    let filter = ScaatFilter::new(&pose, 1.0, p0, params).unwrap();
    let uv = [1e-4, 2e-4];
    let l = point_seen_at(&camera, ViewId(0), &pose.rotation, &pose.translation.vector, uv, 1.2);
    let led = LedEstimate { position_m: l, covariance_m2: nalgebra::Matrix3::identity() * 1e-6, updates: 0, last_used_s: 0.0, gate_rejections: 0, relearn_readings: 0 };
    let obs = Observation { t_s: 1.0 + 2.5e-4, view: ViewId(0), uv_measured_m: uv, var_uv_m2: [3e-12, 3e-12] };
    (filter, camera, led, obs)
}

/// The opt-outs are exact: with `correlated_leds = 0`, [`ScaatFilter::update_led`] is
/// `update_with` bit for bit; and a multiple-model filter of one model (the default) is the
/// single filter bit for bit — state, covariance, pose and the LED, over a run of readings, with
/// and without autocalibration.
#[test]
fn the_opt_outs_are_the_paper_filter_bit_for_bit() {
    use hiball::filter::{MultipleModelFilter, MultipleModelParams};
    for use_autocal in [true, false] {
        let (mut plain, camera, led0, obs0) = filter_with_led(use_autocal);
        let half = 0.5 * camera.active_side_m(ViewId(0));
        let mut params = plain.params().clone();
        params.correlated_leds = 0;
        plain = ScaatFilter::new(&plain.world_from_ball(), plain.time_s(), *plain.covariance(), params).unwrap();
        let mut by_id = plain.clone();
        let mut imm = MultipleModelFilter::new(plain.clone(), &MultipleModelParams::single()).unwrap();
        let (mut l1, mut l2, mut l3) = (led0, led0, led0);
        for k in 0..50 {
            let obs = Observation { t_s: obs0.t_s + k as f64 * 4e-4, uv_measured_m: [obs0.uv_measured_m[0] + 1e-7 * (k % 7) as f64, obs0.uv_measured_m[1] - 1e-7 * (k % 5) as f64], ..obs0 };
            let a = plain.update_with(&obs, &camera, &mut l1, half, true);
            let b = by_id.update_led(&obs, &camera, 7, &mut l2, half, true);
            let c = imm.update_with(&obs, &camera, &mut l3, half, true);
            assert_eq!(a, b);
            assert_eq!(a, c);
        }
        assert_eq!(filter_bits(&plain), filter_bits(&by_id));
        assert_eq!(led_bits(&l1), led_bits(&l2));
        assert_eq!(led_bits(&l1), led_bits(&l3));
        let (w, wi) = (plain.world_from_ball(), imm.world_from_ball());
        assert_eq!(w.translation.vector, wi.translation.vector);
        assert_eq!(w.rotation.coords, wi.rotation.coords);
        assert_eq!(*plain.covariance(), imm.covariance());
    }
}

/// With `correlated_leds > 0` repeated readings of one LED do not count its map error as fresh
/// noise: fused as independent (0), twenty readings of an LED known to 1 mm keep shrinking the
/// position σ across the ray (measured 0.466 mm after 1, 0.410 mm after 20); kept (64),
/// the σ after twenty is that after one (0.466 → 0.471 mm; the sensor's own noise is ≈ 1.7 µm, so the LED's
/// 1 mm is all the first reading could not tell, and repeating it tells nothing new).
#[test]
fn kept_correlations_stop_repeated_readings_of_one_led_from_overconfiding() {
    let (filter, camera, mut led, obs0) = filter_with_led(false);
    led.covariance_m2 = nalgebra::Matrix3::identity() * 1e-6; // 1 mm per axis
    let half = 0.5 * camera.active_side_m(ViewId(0));
    let sigma_along_x = |f: &ScaatFilter| {
        let r = f.world_from_ball().rotation.to_rotation_matrix();
        let ax = r * nalgebra::Vector3::x();
        let p = f.covariance().fixed_view::<3, 3>(0, 0).into_owned();
        (ax.transpose() * p * ax)[(0, 0)].sqrt()
    };
    let run = |corr: usize, n: usize| {
        let mut params = filter.params().clone();
        params.correlated_leds = corr;
        params.position_noise_m2_per_s3 = [0.0; 3];
        params.orientation_noise_rad2_per_s3 = [0.0; 3];
        let mut f = ScaatFilter::new(&filter.world_from_ball(), filter.time_s(), *filter.covariance(), params).unwrap();
        let mut l = led;
        for k in 0..n {
            let obs = Observation { t_s: obs0.t_s + k as f64 * 4e-4, ..obs0 };
            assert!(matches!(f.update_led(&obs, &camera, 3, &mut l, half, false), UpdateOutcome::Updated { .. }));
        }
        sigma_along_x(&f)
    };
    let (dropped1, dropped20, kept1, kept20) = (run(0, 1), run(0, 20), run(64, 1), run(64, 20));
    println!("position σ across the ray, readings of one LED known to 1 mm: dropped {:.3} -> {:.3} mm (1 -> 20), kept {:.3} -> {:.3} mm", dropped1 * 1e3, dropped20 * 1e3, kept1 * 1e3, kept20 * 1e3);
    assert!((dropped1 - kept1).abs() <= 1e-9 * dropped1, "one reading: the same update either way ({dropped1} vs {kept1})");
    assert!(dropped20 < 0.9 * dropped1, "dropped: {dropped1} -> {dropped20}");
    assert!(kept20 > 0.99 * kept1, "kept: {kept1} -> {kept20}");
}

/// NaN or infinite coordinates, time or variance, negative variance, a view that does not exist,
/// and coordinates off the LEPD are rejected with their counted reason, and touch nothing: the
/// state, the covariance, the quaternion and the filter's time are bit-identical afterwards (not
/// even the time update is made), and so is the LED estimate — with and without
/// autocalibration. The good observation is then accepted.
#[test]
fn bad_measurements_are_rejected_with_their_reason_and_touch_nothing() {
    for use_autocal in [true, false] {
        let (mut filter, camera, mut led, good) = filter_with_led(use_autocal);
        let half = 0.5 * camera.active_side_m(ViewId(0));
        let cases: Vec<(&str, Observation, Rejection)> = vec![
            ("NaN u", Observation { uv_measured_m: [f64::NAN, 0.0], ..good }, Rejection::InvalidInput),
            ("NaN v", Observation { uv_measured_m: [0.0, f64::NAN], ..good }, Rejection::InvalidInput),
            ("infinite u", Observation { uv_measured_m: [f64::INFINITY, 0.0], ..good }, Rejection::InvalidInput),
            ("NaN time", Observation { t_s: f64::NAN, ..good }, Rejection::InvalidInput),
            ("NaN variance", Observation { var_uv_m2: [f64::NAN, 1e-12], ..good }, Rejection::InvalidInput),
            ("infinite variance", Observation { var_uv_m2: [1e-12, f64::INFINITY], ..good }, Rejection::InvalidInput),
            ("negative variance", Observation { var_uv_m2: [1e-12, -1e-12], ..good }, Rejection::InvalidInput),
            ("view 26", Observation { view: ViewId(26), ..good }, Rejection::InvalidInput),
            ("view 255", Observation { view: ViewId(255), ..good }, Rejection::InvalidInput),
            ("u off the LEPD", Observation { uv_measured_m: [1.2 * half, 0.0], ..good }, Rejection::OutOfRange),
            ("v off the LEPD", Observation { uv_measured_m: [0.0, -1.5 * half], ..good }, Rejection::OutOfRange),
            ("far off the LEPD", Observation { uv_measured_m: [1.0, 1.0], ..good }, Rejection::OutOfRange),
        ];
        for (what, obs, reason) in cases {
            let (before, led_before, stats_before) = (filter_bits(&filter), led_bits(&led), *filter.stats());
            let out = filter.update(&obs, &camera, &mut led, half);
            assert_eq!(out, UpdateOutcome::Rejected(reason), "{what}");
            assert_eq!(filter_bits(&filter), before, "{what}: the filter changed");
            assert_eq!(led_bits(&led), led_before, "{what}: the LED estimate changed");
            let mut want = stats_before;
            match reason {
                Rejection::InvalidInput => want.rejected_invalid += 1,
                Rejection::OutOfRange => want.rejected_out_of_range += 1,
                _ => unreachable!(),
            }
            assert_eq!(*filter.stats(), want, "{what}: counted wrong");
        }
        let s = *filter.stats();
        assert_eq!((s.rejected_invalid, s.rejected_out_of_range, s.updates), (9, 3, 0));
        let before = filter_bits(&filter);
        assert!(matches!(filter.update(&good, &camera, &mut led, half), UpdateOutcome::Updated { .. }));
        assert_ne!(filter_bits(&filter), before, "the good measurement updates the filter");
        assert_eq!(filter.stats().updates, 1);
        assert_eq!(led.updates, u32::from(use_autocal));
    }
}

/// A gross outlier — the reading 1 mm off on the LEPD, hundreds of σ — fails the innovation gate:
/// it is counted as [`Rejection::Gate`] and the filter is left exactly as the time update alone
/// leaves it; the LED estimate is untouched. An LED behind the view is counted as
/// [`Rejection::BehindView`] the same way.
#[test]
fn innovation_gate_rejects_a_gross_outlier() {
    for use_autocal in [true, false] {
        let (mut filter, camera, mut led, good) = filter_with_led(use_autocal);
        let half = 0.5 * camera.active_side_m(ViewId(0));
        let led_before = led_bits(&led);
        let mut predicted = filter.clone();
        predicted.predict(good.t_s);
        let outlier = Observation { uv_measured_m: [good.uv_measured_m[0] + 1e-3, good.uv_measured_m[1]], ..good };
        assert_eq!(filter.update(&outlier, &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
        assert_eq!(filter.stats().rejected_gate, 1);
        assert_eq!(filter.stats().rejected(), 1);
        assert_eq!(filter_bits(&filter), filter_bits(&predicted), "a gated measurement must only leave the time update");
        assert_eq!(led_bits(&led), led_before);

        // behind the view: an LED below the ball, read through the top view
        let mut below = led;
        below.position_m.z = 0.5;
        let later = Observation { t_s: good.t_s + 2.5e-4, ..good };
        predicted.predict(later.t_s);
        assert_eq!(filter.update(&later, &camera, &mut below, half), UpdateOutcome::Rejected(Rejection::BehindView));
        assert_eq!(filter.stats().rejected_behind, 1);
        assert_eq!(filter_bits(&filter), filter_bits(&predicted));

        // and a reading a couple of σ off passes
        let near = Observation { t_s: later.t_s + 2.5e-4, uv_measured_m: [good.uv_measured_m[0] + 3e-6, good.uv_measured_m[1] - 2e-6], ..good };
        let out = filter.update(&near, &camera, &mut led, half);
        assert!(matches!(out, UpdateOutcome::Updated { mahalanobis2 } if mahalanobis2 < 16.0), "{out:?}");
    }
}

/// The reading of `led` moved by `shift_m` (world), through view 0 from the filter's pose.
fn reading_of_moved_led(filter: &ScaatFilter, camera: &CameraModel, led: &LedEstimate, shift_m: Vector3<f64>, t_s: f64) -> Observation {
    let pose = filter.world_from_ball();
    let uv = predict_uv(&camera.view_matrix(ViewId(0)), &pose.rotation, &pose.translation.vector, &Vector3::zeros(), &(led.position_m + shift_m)).unwrap();
    Observation { t_s, view: ViewId(0), uv_measured_m: uv, var_uv_m2: [3e-12, 3e-12] }
}

/// 1 cm across the ray from the filter's position to `led`.
fn across_the_ray(filter: &ScaatFilter, led: &LedEstimate) -> Vector3<f64> {
    let ray = led.position_m - filter.world_from_ball().translation.vector;
    ray.cross(&Vector3::x()).normalize() * 0.01
}

/// A panel bump (§5.4): an LED moved 1 cm across the ray, its estimate calibrated to σ 1 mm, is
/// far outside the gate. With the pose confirmed (the filter's recent readings consistent,
/// position σ 0.5 mm) its readings are explained by the LED re-opened to the installation prior:
/// the first is rejected and counted (one reading cannot tell a moved LED from a wild one; the
/// filter keeps only the time update), the second re-opens the LED and is fused — the LED moves
/// most of the way to its new place and the pose barely moves (the gain splits by covariance),
/// even when the caller holds the LED (`refine_led = false`). A neighbour of a re-opened LED needs
/// one such reading. No re-opening when it is off, when the pose itself is uncertain, or when
/// most recent readings were gated (then the pose is the suspect).
#[test]
fn a_moved_led_is_reopened_and_relearned_without_moving_the_pose() {
    for refine_led in [true, false] {
        let (mut filter, camera, mut led, good) = filter_with_led(true);
        let half = 0.5 * camera.active_side_m(ViewId(0));
        let shift = across_the_ray(&filter, &led);
        let old = led.position_m;
        let mut predicted = filter.clone();
        predicted.predict(good.t_s);
        let obs = reading_of_moved_led(&filter, &camera, &led, shift, good.t_s);
        assert_eq!(filter.update_with(&obs, &camera, &mut led, half, refine_led), UpdateOutcome::Rejected(Rejection::Gate));
        assert_eq!(filter_bits(&filter), filter_bits(&predicted), "the first reading only leaves the time update");
        assert_eq!((led.position_m, led.gate_rejections), (old, 1));
        let pose_before = filter.world_from_ball().translation.vector;
        let obs = reading_of_moved_led(&filter, &camera, &led, shift, good.t_s + 2.5e-4);
        let out = filter.update_with(&obs, &camera, &mut led, half, refine_led);
        assert!(matches!(out, UpdateOutcome::Updated { mahalanobis2 } if mahalanobis2 <= 16.0), "{out:?}");
        assert_eq!((filter.stats().led_reopens, filter.stats().rejected_gate, led.gate_rejections), (1, 1, 0));
        let moved_by = (led.position_m - old).norm();
        let to_new = (led.position_m - (old + shift)).norm();
        let pose_moved = (filter.world_from_ball().translation.vector - pose_before).norm();
        assert!(to_new < 0.3 * shift.norm(), "LED now {to_new:e} m from its new place, moved {moved_by:e} m");
        assert!(pose_moved < 0.05 * moved_by, "pose moved {pose_moved:e} m, the LED {moved_by:e} m");
        assert_eq!(led.relearn_readings, FilterParams::default().led_relearn_readings);
        // the next reading of it is consistent and goes on refining it, even if held
        let next = reading_of_moved_led(&filter, &camera, &LedEstimate { position_m: old, ..led }, shift, good.t_s + 5e-4);
        let before = led.position_m;
        assert!(matches!(filter.update_with(&next, &camera, &mut led, half, refine_led), UpdateOutcome::Updated { .. }));
        assert_ne!(led.position_m, before, "refined");
        let spent = u32::from(!refine_led); // only readings the caller held count against the budget
        assert_eq!(led.relearn_readings + spent, FilterParams::default().led_relearn_readings);
        assert_eq!(filter.stats().led_reopens, 1, "a re-opened LED is not re-opened again");
        // a neighbour 3 cm away, moved with it: its first explained reading re-opens it
        let mut mate = LedEstimate { position_m: old + Vector3::new(0.03, 0.0, 0.0), gate_rejections: 0, relearn_readings: 0, ..LedEstimate { covariance_m2: nalgebra::Matrix3::identity() * 1e-6, ..led } };
        let obs = reading_of_moved_led(&filter, &camera, &mate, shift, good.t_s + 7.5e-4);
        let out = filter.update_with(&obs, &camera, &mut mate, half, refine_led);
        assert!(matches!(out, UpdateOutcome::Updated { .. }), "{out:?}");
        assert_eq!(filter.stats().led_reopens, 2);
    }

    // re-opening off: the old behaviour, rejected for ever
    let (mut filter, camera, mut led, good) = filter_with_led(true);
    let half = 0.5 * camera.active_side_m(ViewId(0));
    let shift = across_the_ray(&filter, &led);
    let mut params = filter.params().clone();
    params.led_reopen_after_rejections = 0;
    let pose = filter.world_from_ball();
    let mut off = ScaatFilter::new(&pose, filter.time_s(), *filter.covariance(), params).unwrap();
    let led_before = led_bits(&led);
    for k in 0..5 {
        let obs = reading_of_moved_led(&off, &camera, &led, shift, good.t_s + k as f64 * 2.5e-4);
        assert_eq!(off.update(&obs, &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
    }
    assert_eq!(led_bits(&led), led_before);
    assert_eq!(off.stats().led_reopens, 0);

    // the pose uncertain (position σ 5 mm > half the 5 mm prior): the pose may be what is wrong.
    // 2.5 cm: outside the gate of the LED σ 1 mm + pose σ 5 mm, inside that of the re-opened LED,
    // so only the pose check keeps it from being re-opened
    let p0 = ScaatFilter::diagonal_covariance(5e-3, 0.01, 0.03f64.to_radians(), 0.01);
    let mut unsure = ScaatFilter::new(&pose, filter.time_s(), p0, FilterParams::default()).unwrap();
    for k in 0..5 {
        let obs = reading_of_moved_led(&unsure, &camera, &led, shift * 2.5, good.t_s + k as f64 * 2.5e-4);
        assert_eq!(unsure.update(&obs, &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
    }
    assert_eq!(unsure.stats().led_reopens, 0);
    assert_eq!(led_bits(&led), led_before);

    // most recent readings gated (gross outliers 2 mm off on the LEPD, which no move within
    // the prior explains, so they never count against the LED; all at one time, so that the
    // covariance does not grow): no re-open
    let t = good.t_s;
    for _ in 0..60 {
        let outlier = Observation { t_s: t, uv_measured_m: [good.uv_measured_m[0] + 2e-3, good.uv_measured_m[1]], ..good };
        assert_eq!(filter.update(&outlier, &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
        assert_eq!(led.gate_rejections, 0, "a gross outlier is not explained by a moved LED");
    }
    assert!(filter.recent_gate_rejection_rate() > 0.5, "{}", filter.recent_gate_rejection_rate());
    for _ in 0..3 {
        let obs = reading_of_moved_led(&filter, &camera, &led, shift, t);
        assert_eq!(filter.update(&obs, &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
    }
    assert_eq!(filter.stats().led_reopens, 0);
    assert_eq!(led_bits(&led), led_before, "the LED is untouched");
}

/// Two 0.5 mm outliers in a row on one LED at 1.2 m (within its re-opened gate) are taken for a
/// move; two separated by a good reading are not: the count is of consecutive readings.
#[test]
fn the_reopen_count_is_of_consecutive_readings() {
    let (mut filter, camera, mut led, good) = filter_with_led(true);
    let half = 0.5 * camera.active_side_m(ViewId(0));
    let off = |t: f64| Observation { t_s: t, uv_measured_m: [good.uv_measured_m[0] + 0.5e-3, good.uv_measured_m[1]], ..good };
    let mut t = good.t_s;
    for _ in 0..5 {
        assert_eq!(filter.update(&off(t), &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
        assert_eq!(led.gate_rejections, 1);
        let near = Observation { t_s: t + 2.5e-4, ..good };
        assert!(matches!(filter.update(&near, &camera, &mut led, half), UpdateOutcome::Updated { .. }));
        assert_eq!(led.gate_rejections, 0);
        t += 5e-4;
    }
    assert_eq!(filter.stats().led_reopens, 0);
    assert_eq!(filter.update(&off(t), &camera, &mut led, half), UpdateOutcome::Rejected(Rejection::Gate));
    assert!(matches!(filter.update(&off(t + 2.5e-4), &camera, &mut led, half), UpdateOutcome::Updated { .. }));
    assert_eq!(filter.stats().led_reopens, 1);
}

/// Hardware that moves every `every`-th sighting 1 mm across the LEPD (towards its centre, so
/// it stays on the active area): a reflection or a stray source.
struct Corrupting<'a> {
    lab: &'a mut Lab,
    every: u64,
    seen: u64,
    corrupted: u64,
    last_corrupted: bool,
}

impl Hardware for Corrupting<'_> {
    fn measure(&mut self, request: &MeasureRequest) -> hiball::Result<Measurement> {
        let mut m = self.lab.measure(request)?;
        self.last_corrupted = false;
        if let Outcome::Seen { uv_m, var_uv_m2 } = m.outcome {
            self.seen += 1;
            if self.seen.is_multiple_of(self.every) {
                let u = uv_m[0] - 1e-3 * uv_m[0].signum();
                m.outcome = Outcome::Seen { uv_m: [u, uv_m[1]], var_uv_m2 };
                self.corrupted += 1;
                self.last_corrupted = true;
            }
        }
        Ok(m)
    }
    fn now_s(&self) -> f64 {
        self.lab.now_s()
    }
    fn wait(&mut self, dt_s: f64) {
        self.lab.wait(dt_s)
    }
}

/// In the closed loop, outliers are gated: once the filter has converged (position σ under
/// 1 mm), every corrupted reading is rejected as [`Rejection::Gate`]; while it is still uncertain
/// (the first moments, LEDs not yet refined) the χ² gate is wide and a few may pass — at most 5 %.
/// Tracking stays as good as without them.
#[test]
fn closed_loop_gates_every_outlier_and_keeps_tracking() {
    let steps = 20_000;
    let run = |every: u64| {
        let mut lab = lab_on_path("slow", 8.0, 2, LabConfig { seed: 2, ..LabConfig::default() });
        let mut tracker = start_tracker(&lab, TrackerConfig::default(), &RunOptions::default()).unwrap();
        let mut hw = Corrupting { lab: &mut lab, every, seen: 0, corrupted: 0, last_corrupted: false };
        let mut se = 0.0;
        let (mut passed_uncertain, mut gated) = (0u64, 0u64);
        for _ in 0..steps {
            let e = tracker.step(&mut hw).unwrap();
            if hw.last_corrupted {
                if e.kind == StepKind::Rejected(Rejection::Gate) {
                    gated += 1;
                } else {
                    assert!(e.position_std_m > 1e-3, "a corrupted reading got through a converged filter (σ {} m, t {} s)", e.position_std_m, e.t_s);
                    passed_uncertain += 1;
                }
            }
            let truth = hw.lab.truth().world_from_ball(0, e.t_s);
            se += (e.world_from_ball.translation.vector - truth.translation.vector).norm_squared();
        }
        ((se / steps as f64).sqrt(), hw.corrupted, gated, passed_uncertain, *tracker.filter_stats(0).unwrap(), tracker.stats().lost_lock)
    };
    let (rmse_clean, _, _, _, clean, _) = run(u64::MAX);
    let (rmse, corrupted, gated, passed, stats, lost) = run(50);
    println!(
        "outliers: {corrupted} corrupted, {gated} gated, {passed} passed while the filter was uncertain; gate rejections {} (clean run {}), position RMSE {:.3} mm (clean {:.3} mm)",
        stats.rejected_gate,
        clean.rejected_gate,
        rmse * 1e3,
        rmse_clean * 1e3
    );
    assert!(corrupted >= 300, "{corrupted}");
    assert!(passed * 20 <= corrupted, "{passed} of {corrupted} outliers passed");
    assert!(stats.rejected_gate >= gated && stats.rejected_gate <= gated + clean.rejected_gate + 20);
    assert_eq!(lost, 0);
    assert!(rmse < 1.1 * rmse_clean + 1e-5, "outliers degraded tracking: {rmse:e} vs {rmse_clean:e} m");
}

// ---------------------------------------------------------------------------------------------
// autocalibration (§5.4) and the LED database

/// A 60 s `walk` (path seed 1) in a lab whose LEDs are off their design positions by σ = 5 mm per
/// axis (manufactured optics, the calibrated camera model), tracked with the default tuning
/// except autocalibration on/off and, when given, the orientation process noise μ (rad²/s³).
fn autocal_walk(orientation_mu: Option<f64>, use_autocal: bool) -> (Lab, Tracker, RunLog) {
    autocal_walk_with(orientation_mu, None, use_autocal)
}

/// [`autocal_walk`], and, when given, the measurement variance floor (m²).
fn autocal_walk_with(orientation_mu: Option<f64>, floor_m2: Option<f64>, use_autocal: bool) -> (Lab, Tracker, RunLog) {
    autocal_walk_config(orientation_mu, floor_m2, use_autocal, TrackerConfig::default(), false)
}

/// [`autocal_walk_with`] from a given tracker configuration.
/// (`start_from_truth`: the privileged start, for studies of the filter alone.)
fn autocal_walk_config(orientation_mu: Option<f64>, floor_m2: Option<f64>, use_autocal: bool, config: TrackerConfig, start_from_truth: bool) -> (Lab, Tracker, RunLog) {
    autocal_walk_camera(orientation_mu, floor_m2, use_autocal, config, RunOptions::default().camera, start_from_truth)
}

/// [`autocal_walk_config`] with a given camera model.
fn autocal_walk_camera(orientation_mu: Option<f64>, floor_m2: Option<f64>, use_autocal: bool, mut config: TrackerConfig, camera: CameraChoice, start_from_truth: bool) -> (Lab, Tracker, RunLog) {
    let duration = 60.0;
    let mut lab = lab_on_path("walk", duration, 1, LabConfig { led_error_sigma_m: 5e-3, seed: 1, ..LabConfig::default() });
    config.filter.use_autocal = use_autocal;
    if let Some(mu) = orientation_mu {
        config.filter.orientation_noise_rad2_per_s3 = [mu; 3];
    }
    if let Some(floor) = floor_m2 {
        config.filter.measurement_variance_floor_m2 = floor;
    }
    let (tracker, log) = run_closed_loop(&mut lab, config, &RunOptions { duration_s: duration, camera, start_from_truth, ..RunOptions::default() }).unwrap();
    (lab, tracker, log)
}

/// The acceptance figure, with the default tuning: from LED errors of σ = 5 mm per axis,
/// 60 s of `walk` reduce the RMS error of the LEDs measured at least 50 times at least five-fold,
/// and the pose error with autocalibration is clearly below that without.
#[test]
fn autocalibration_reaches_five_fold_with_the_default_tuning() {
    let (lab, tracker, log) = autocal_walk(None, true);
    let (d, e, n) = led_rms(&lab, tracker.led_database(), 50);
    let (_, _, log_off) = autocal_walk(None, false);
    let (on, off) = (position_rmse(&log), position_rmse(&log_off));
    println!("default tuning: {n} LEDs refined >= 50 times {:.2} -> {:.2} mm ({:.2}x); position RMSE {:.2} mm with autocal, {:.2} mm without", d * 1e3, e * 1e3, d / e, on * 1e3, off * 1e3);
    assert_eq!(tracker.stats().lost_lock, 0);
    assert!(n > 1000, "{n} LEDs measured >= 50 times");
    assert!(d / e >= 5.0, "LED RMS error {:.2} -> {:.2} mm is only {:.2}x", d * 1e3, e * 1e3, d / e);
    assert!(on < 0.5 * off, "pose error with autocal {:.2} mm, without {:.2} mm", on * 1e3, off * 1e3);
}

/// Keeping the pose–LED cross-covariance of the recently read LEDs
/// ([`FilterParams::correlated_leds`], default 64) instead of dropping it after each reading
/// (0, the paper's §5.4), in the paper's single filter: the same 60 s walk from LEDs 5 mm off
/// learns a better map and tracks better. A check of the correlated update under pinned
/// conditions, those it was measured under: the camera fitted to the unit's true optics
/// ([`CameraChoice::TrueOptics`]), the privileged start and the earlier tuning's position noise
/// (μ_p = 3.195 m²/s³). With the default camera, start or tuning, or in the multiple-model
/// filter, the comparison comes out otherwise (see docs/decisions.md, "The pose–LED
/// cross-covariances of the 64 most recently read LEDs are kept").
#[test]
fn keeping_pose_led_correlations_learns_a_better_map() {
    let mut single = TrackerConfig { multiple_model: hiball::filter::MultipleModelParams::single(), ..TrackerConfig::default() };
    single.filter.position_noise_m2_per_s3 = [3.195; 3];
    // From the privileged start (the true pose plus a small error): from nothing the map
    // comparison reverses (docs/decisions.md, as in the doc comment above).
    let (lab, tracker, log) = autocal_walk_camera(None, None, true, single.clone(), CameraChoice::TrueOptics, true);
    let (d, e, _) = led_rms(&lab, tracker.led_database(), 50);
    let mut dropped = single;
    dropped.filter.correlated_leds = 0;
    let (lab0, tracker0, log0) = autocal_walk_camera(None, None, true, dropped, CameraChoice::TrueOptics, true);
    let (d0, e0, _) = led_rms(&lab0, tracker0.led_database(), 50);
    let (p, p0) = (position_rmse(&log), position_rmse(&log0));
    println!("LED map {:.2} -> {:.2} mm kept, {:.2} -> {:.2} mm dropped; pose RMSE {:.2} vs {:.2} mm", d * 1e3, e * 1e3, d0 * 1e3, e0 * 1e3, p * 1e3, p0 * 1e3);
    assert!(e < 0.75 * e0, "kept {:.3} mm vs dropped {:.3} mm", e * 1e3, e0 * 1e3);
    assert!(p < p0, "pose RMSE kept {:.3} mm vs dropped {:.3} mm", p * 1e3, p0 * 1e3);
}

/// What makes it converge: a filter that does not over-trust single measurements. With the
/// hand-chosen variance floor of (1 µm)² and a stiff orientation model (μ = 1 rad²/s³) each newly
/// seen LED soaks up the current orientation error, and — the per-LED filter of §5.4 dropping
/// the LED–pose cross-covariance — keeps it; the map converges far less. (The hand-chosen
/// defaults cured that with a very loose orientation model, μ = 10⁴; Powell tuning (§6.2.3)
/// found the tuned floor, (18 µm)², cures it instead — here with μ = 1 as well as with the
/// tuned μ — and the stiffer orientation model halves the orientation noise.)
#[test]
fn a_tiny_variance_floor_with_a_stiff_orientation_model_slows_autocalibration() {
    let (lab, tracker, _) = autocal_walk(None, true);
    let (d, e, _) = led_rms(&lab, tracker.led_database(), 50);
    let (lab1, tracker1, _) = autocal_walk_with(Some(1.0), None, true);
    let (d1, e1, _) = led_rms(&lab1, tracker1.led_database(), 50);
    let (lab2, tracker2, _) = autocal_walk_with(Some(1.0), Some(1e-12), true);
    let (d2, e2, _) = led_rms(&lab2, tracker2.led_database(), 50);
    println!("LED error reduction: {:.2}x with the defaults, {:.2}x with mu = 1, {:.2}x with mu = 1 and a (1 µm)^2 floor", d / e, d1 / e1, d2 / e2);
    assert!(d / e > 2.0 * (d2 / e2));
    assert!(d1 / e1 > 2.0 * (d2 / e2));
}

/// The LED database a tracker learned is saved (atomically: no temporary file is left) and
/// loaded back exactly into another tracker through [`Tracker::set_led_database`]; a restarted
/// tracker that loads it tracks better from the first second than one that starts from the
/// design. A damaged, truncated or mis-sized file is refused whole with an error naming the file.
#[test]
fn led_database_round_trips_through_a_tracker_and_damage_is_refused() {
    let dir = std::env::temp_dir().join(format!("hiball-scaat-leddb-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("leds.json");
    let lab_config = LabConfig { led_error_sigma_m: 5e-3, seed: 4, ..LabConfig::default() };
    let config = TrackerConfig::default();

    // session 1: learn for 20 s, save
    let mut lab = lab_on_path("slow", 20.0, 4, lab_config.clone());
    let (learned, _) = run_closed_loop(&mut lab, config.clone(), &RunOptions { duration_s: 20.0, ..RunOptions::default() }).unwrap();
    learned.led_database().save(&path).unwrap();
    let names: Vec<String> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, vec!["leds.json".to_string()], "save must leave exactly the file");

    // session 2: a fresh tracker on the same lab loads it
    let n = lab.ceiling().len();
    let loaded = LedDatabase::load(&path, Some(n)).unwrap();
    let restart = |db: Option<LedDatabase>| -> (Tracker, f64) {
        let mut lab = lab_on_path("slow", 20.0, 4, lab_config.clone());
        let mut tracker = start_tracker(&lab, config.clone(), &RunOptions::default()).unwrap();
        if let Some(db) = db {
            tracker.set_led_database(db).unwrap();
        }
        let mut se = 0.0;
        let mut k = 0;
        while lab.now_s() < 1.0 {
            let e = tracker.step(&mut lab).unwrap();
            se += (e.world_from_ball.translation.vector - lab.truth().world_from_ball(0, e.t_s).translation.vector).norm_squared();
            k += 1;
        }
        (tracker, (se / k as f64).sqrt())
    };
    let (mut fresh, rmse_design) = restart(None);
    fresh.set_led_database(loaded.clone()).unwrap();
    for (a, b) in fresh.led_database().leds().iter().zip(learned.led_database().leds()) {
        assert_eq!(a.position_m, b.position_m);
        assert_eq!(a.covariance_m2, b.covariance_m2);
        assert_eq!(a.updates, b.updates);
    }
    let (_, rmse_learned) = restart(Some(loaded.clone()));
    println!("restart: position RMSE over the first second {:.3} mm with the learned LEDs, {:.3} mm from the design", rmse_learned * 1e3, rmse_design * 1e3);
    assert!(rmse_learned < rmse_design, "learned {rmse_learned:e} m vs design {rmse_design:e} m");
    // The benefit, over five labs (one seed's first second is a noisy figure; see
    // docs/decisions.md, "A learned LED database is judged over five labs, not one"): the mean
    // RMSE with the learned LEDs is under half that from the design.
    let (mut sum_learned, mut sum_design) = (rmse_learned, rmse_design);
    for seed in [1, 2, 3, 5] {
        let lab_config = LabConfig { led_error_sigma_m: 5e-3, seed, ..LabConfig::default() };
        let mut lab = lab_on_path("slow", 20.0, seed, lab_config.clone());
        let (learned, _) = run_closed_loop(&mut lab, config.clone(), &RunOptions { duration_s: 20.0, ..RunOptions::default() }).unwrap();
        for db in [None, Some(learned.led_database().clone())] {
            let mut lab = lab_on_path("slow", 20.0, seed, lab_config.clone());
            let mut tracker = start_tracker(&lab, config.clone(), &RunOptions::default()).unwrap();
            let is_learned = db.is_some();
            if let Some(db) = db {
                tracker.set_led_database(db).unwrap();
            }
            let (mut se, mut k) = (0.0, 0);
            while lab.now_s() < 1.0 {
                let e = tracker.step(&mut lab).unwrap();
                se += (e.world_from_ball.translation.vector - lab.truth().world_from_ball(0, e.t_s).translation.vector).norm_squared();
                k += 1;
            }
            let rmse = (se / k as f64).sqrt();
            println!("seed {seed}: first-second position RMSE {:.3} mm {}", rmse * 1e3, if is_learned { "learned" } else { "design" });
            *(if is_learned { &mut sum_learned } else { &mut sum_design }) += rmse;
        }
    }
    assert!(sum_learned < 0.5 * sum_design, "mean over 5 labs: learned {:.3} mm vs design {:.3} mm", sum_learned / 5e-3, sum_design / 5e-3);

    // damage: one digit of one LED's position
    let text = std::fs::read_to_string(&path).unwrap();
    let at = text.find("\"position_m\"").unwrap();
    let digit = at + text[at..].find(|c: char| c.is_ascii_digit()).unwrap();
    let mut damaged = text.clone().into_bytes();
    damaged[digit] = if damaged[digit] == b'9' { b'8' } else { damaged[digit] + 1 };
    let bad = dir.join("damaged.json");
    std::fs::write(&bad, &damaged).unwrap();
    let err = LedDatabase::load(&bad, Some(n)).unwrap_err().to_string();
    assert!(err.contains("damaged.json") && err.contains("checksum"), "{err}");
    // truncated
    std::fs::write(&bad, &text.as_bytes()[..text.len() / 2]).unwrap();
    let err = LedDatabase::load(&bad, Some(n)).unwrap_err().to_string();
    assert!(err.contains("damaged.json"), "{err}");
    // the wrong ceiling
    let err = LedDatabase::load(&path, Some(n + 1)).unwrap_err().to_string();
    assert!(err.contains("leds.json") && err.contains(&format!("{}", n + 1)), "{err}");
    let small = LedDatabase::from_design(&[Point3::new(0.0, 0.0, 3.0)], 5e-3).unwrap();
    assert!(matches!(fresh.set_led_database(small), Err(hiball::Error::Invalid { .. })));
    // a refused database leaves the tracker's as it was
    assert_eq!(fresh.led_database(), &loaded);
    std::fs::remove_dir_all(&dir).unwrap();
}
