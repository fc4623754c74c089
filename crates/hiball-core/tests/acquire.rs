//! Integration tests of acquisition and reacquisition (paper §5.5): cold starts from
//! random poses in the default lab, loss of lock and recovery, and the promise that an estimate
//! marked locked is never wrong by more than 5 mm.
//!
//! Run with `cargo test --release -p hiball-core --test acquire`; the cold-start figure with
//! `cargo test --release -p hiball-core --test acquire cold_start_figure -- --ignored --nocapture`.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hiball::acquire::{central_views, cluster_sightings, AcquireParams, AcquireSummary, Sighting};
use hiball::ball::NUM_VIEWS;
use hiball::ceiling::{Ceiling, LedId};
use hiball::device::{Hardware, MeasureRequest, Measurement, Outcome};
use hiball::motion::{generated_path, Room, Trajectory};
use hiball::sim::{camera_for, views_seeing_leds, CameraChoice, Lab, LabConfig};
use hiball::tracker::{LockParams, Tracker, TrackerConfig};

/// The default lab's floor rectangle (python `lab.default_room` on the UNC ceiling), metres.
const FLOOR_MIN: [f64; 2] = [0.34, 0.38];
const FLOOR_MAX: [f64; 2] = [5.24, 3.38];

/// A ball standing still at `pose` for `duration_s`.
fn stationary(pose: Isometry3<f64>, duration_s: f64) -> Trajectory {
    Trajectory::new(vec![0.0, duration_s], vec![pose, pose]).unwrap()
}

/// A random cold-start pose: standing (1.7 m) or crouching (1.0 m), uniform yaw, tilt up to 30°
/// about a random horizontal axis, anywhere over the floor rectangle.
fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let x = rng.gen_range(FLOOR_MIN[0]..FLOOR_MAX[0]);
    let y = rng.gen_range(FLOOR_MIN[1]..FLOOR_MAX[1]);
    let z = if rng.gen::<bool>() { 1.7 } else { 1.0 };
    let yaw = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
    let a = rng.gen_range(0.0..std::f64::consts::TAU);
    let tilt = rng.gen_range(0.0..30f64.to_radians());
    let axis = Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0));
    let r = UnitQuaternion::from_axis_angle(&axis, tilt) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
    Isometry3::from_parts(Translation3::new(x, y, z), r)
}

fn position_error_m(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

/// From `pose` (the coverage function, true LEDs and optics): (views that see LEDs, views of
/// the central LEPD that see LEDs, LEDs the central LEPD sees through all its views).
fn views_seeing(lab: &Lab, camera: &hiball::ball::CameraModel, pose: &Isometry3<f64>) -> (usize, usize, u32) {
    let mut counts = [0u32; NUM_VIEWS];
    let mut scratch = Vec::new();
    views_seeing_leds(lab.ceiling(), lab.truth().led_positions_m(), camera, lab.truth().optics(0), pose, 0.05, &mut counts, &mut scratch);
    let central = central_views().iter().filter(|v| counts[v.index()] > 0).count();
    let central_leds = central_views().iter().map(|v| counts[v.index()]).sum();
    (counts.iter().filter(|&&c| c > 0).count(), central, central_leds)
}

/// One cold start at `pose`: acquire, then track for `track_s`; returns the acquisition, the time
/// from its start to the first estimate marked locked (after the hand-over's confirmation) and
/// that estimate's position error, the largest error of any estimate marked locked, and the
/// number of views that see LEDs.
struct ColdStart {
    summary: AcquireSummary,
    time_to_lock_s: Option<f64>,
    error_at_lock_m: f64,
    max_locked_error_m: f64,
    views: usize,
    central_views: usize,
    central_leds: u32,
}

impl ColdStart {
    /// Whether an estimate was marked locked.
    fn locked(&self) -> bool {
        self.time_to_lock_s.is_some()
    }
    fn time_to_lock(&self) -> f64 {
        self.time_to_lock_s.unwrap_or(f64::NAN)
    }
}

/// Which LED map the tracker starts with.
#[derive(Clone, Copy, PartialEq, Debug)]
enum LedMap {
    /// The design positions (the lab's LEDs are off them by σ = 3 mm per axis), prior σ 5 mm.
    Design,
    /// A calibrated ceiling, as after autocalibration in daily use (§5.4): the true positions
    /// with a prior σ of 0.5 mm.
    Calibrated,
}

/// How many LEDs the central LEPD actually sees from `pose` (in a separate lab with the same
/// seed, so the experiment's clock is untouched): every LED that the true optics image onto one
/// of its views is flashed at full drive (AGC's drive for 10 m, clamped to the LED and
/// integration limits) and read; a sighting or a saturated reading counts. (The geometric count of [`views_seeing`] also counts LEDs imaged
/// at grazing angles too faint to be seen.)
fn central_leds_seen(pose: Isometry3<f64>, seed: u64) -> u32 {
    let mut lab = Lab::new(Ceiling::unc_default(), vec![stationary(pose, 60.0)], LabConfig { seed, ..LabConfig::default() }).unwrap();
    let camera = camera_for(&lab, 0, CameraChoice::Calibrated).unwrap();
    let agc = hiball::sensor::Agc::new(lab.ceiling().len(), &lab.config().sensor);
    let mut imaged = Vec::new();
    for view in central_views() {
        let Some(corners) = hiball::select::view_footprint_on_ceiling(&camera, view, &pose, lab.ceiling().height_m()) else { continue };
        let (lo, hi) = hiball::select::footprint_box(&corners, 0.05);
        let mut ids = Vec::new();
        lab.ceiling().leds_in_box(lo, hi, &mut ids);
        for id in ids {
            let led = lab.truth().led_positions_m()[id.0 as usize];
            if lab.truth().optics(0).image(view, &pose.inverse_transform_point(&led)).is_some() && !imaged.contains(&id) {
                imaged.push(id);
            }
        }
    }
    let mut seen = 0;
    for id in imaged {
        let drive = agc.drive_for(id.0 as usize, 10.0);
        lab.wait(0.01); // well clear of the LED pulse limits
        let m = lab.measure(&MeasureRequest { ball: 0, view: central_views()[0], led: id, drive }).unwrap();
        if !matches!(m.outcome, Outcome::NotSeen) {
            seen += 1;
        }
    }
    seen
}

fn cold_start(pose: Isometry3<f64>, seed: u64, track_s: f64, map: LedMap) -> ColdStart {
    let lab_cfg = LabConfig { seed, ..LabConfig::default() };
    let mut lab = Lab::new(Ceiling::unc_default(), vec![stationary(pose, 60.0)], lab_cfg).unwrap();
    let camera = camera_for(&lab, 0, CameraChoice::Calibrated).unwrap();
    let (views, central_views, _) = views_seeing(&lab, &camera, &pose);
    let central_leds = central_leds_seen(pose, seed);
    let config = TrackerConfig { seed, ..TrackerConfig::default() };
    let mut tracker = Tracker::new_unlocked(lab.ceiling().clone(), lab.config().sensor.clone(), vec![camera], 0.0, config).unwrap();
    if map == LedMap::Calibrated {
        let db = hiball::filter::LedDatabase::from_design(lab.truth().led_positions_m(), 0.5e-3).unwrap();
        tracker.set_led_database(db).unwrap();
    }
    // As the tracking loop does: attempt after bounded attempt (AcquireParams::max_duration_s),
    // one tracking step between, for up to 5 s; the summary spans them all.
    let first = tracker.acquire(&mut lab, 0, &AcquireParams::default()).unwrap();
    let mut summary = first;
    while !summary.locked && hiball::device::Hardware::now_s(&lab) < first.started_s + 5.0 {
        tracker.step(&mut lab).unwrap();
        let next = tracker.acquire(&mut lab, 0, &AcquireParams::default()).unwrap();
        summary = AcquireSummary { started_s: first.started_s, measurements: summary.measurements + next.measurements, hits: summary.hits + next.hits, hypotheses_verified: summary.hypotheses_verified + next.hypotheses_verified, patch_measurements: summary.patch_measurements + next.patch_measurements, verify_measurements: summary.verify_measurements + next.verify_measurements, ..next };
    }
    let mut error_at_lock_m = f64::NAN;
    let mut max_locked_error_m = 0.0f64;
    let mut time_to_lock_s = None;
    if summary.locked {
        let end = hiball::device::Hardware::now_s(&lab) + track_s;
        while hiball::device::Hardware::now_s(&lab) < end {
            let e = tracker.step(&mut lab).unwrap();
            if e.locked {
                let err = position_error_m(&e.world_from_ball, &pose);
                if time_to_lock_s.is_none() {
                    time_to_lock_s = Some(e.t_s - summary.started_s);
                    error_at_lock_m = err;
                }
                max_locked_error_m = max_locked_error_m.max(err);
            }
        }
    }
    ColdStart { summary, time_to_lock_s, error_at_lock_m, max_locked_error_m, views, central_views, central_leds }
}

#[test]
fn central_lepd_has_six_views_top_first() {
    let v = central_views();
    assert_eq!(v.len(), 6);
    assert_eq!(v[0].0, 0, "the top lens's primary view comes first");
    let ball = hiball::ball::HiBall::design();
    assert_eq!(ball.views_of_lepd(0), v.as_slice());
}

#[test]
fn clustering_separates_distant_groups() {
    use nalgebra::Point3;
    let pts = [Point3::new(0.0, 0.0, 3.0), Point3::new(0.08, 0.0, 3.0), Point3::new(1.0, 1.0, 3.0), Point3::new(0.16, 0.05, 3.0), Point3::new(1.05, 1.0, 3.0)];
    let s: Vec<Sighting> = (0..5).map(|i| Sighting { led: LedId(i), uv_measured_m: [0.0; 2] }).collect();
    let c = cluster_sightings(&s, &pts, 0.3);
    assert_eq!(c, vec![vec![0, 1, 3], vec![2, 4]]);
}

#[test]
fn bad_params_are_refused() {
    let p = AcquireParams { scan_stride: 0, ..AcquireParams::default() };
    assert!(p.validate().is_err());
    let p = AcquireParams { patch_radius_m: f64::NAN, ..AcquireParams::default() };
    assert!(p.validate().unwrap_err().to_string().contains("patch_radius_m"));
}

#[test]
fn cold_start_upright_in_the_middle() {
    let pose = Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7));
    let r = cold_start(pose, 11, 0.5, LedMap::Calibrated);
    eprintln!("{:?} err {:.2} mm max {:.2} mm views {}", r.summary, r.error_at_lock_m * 1e3, r.max_locked_error_m * 1e3, r.views);
    assert!(r.locked(), "{:?}", r.summary);
    assert!(r.error_at_lock_m < 5e-3);
    assert!(r.max_locked_error_m < 5e-3);
}

/// The cold-start experiment : 200 random poses, standing and crouching,
/// random yaw, tilt up to 30°, over the default lab's floor. Returns one result per pose.
fn cold_start_experiment(n: usize, track_s: f64, map: LedMap) -> Vec<(Isometry3<f64>, ColdStart)> {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    (0..n)
        .map(|i| {
            let pose = random_pose(&mut rng);
            (pose, cold_start(pose, 100 + i as u64, track_s, map))
        })
        .collect()
}

/// Views (of 26) that must see LEDs for a pose to count in the cold-start criterion...
const MIN_VIEWS_SEEING: usize = 8;
/// ... of which at least this many views of the central LEPD (the scan and the view
/// disambiguation work with the central LEPD alone, §5.5; one view alone does not fix the pose)...
const MIN_CENTRAL_VIEWS_SEEING: usize = 2;
/// ... seeing at least this many LEDs between them: each sighting gives two constraints, the pose
/// has six unknowns. With two LEDs every view assignment fits exactly (RMS 0) along a
/// two-parameter family of poses, and no scan of the central LEPD can tell them apart — the one
/// pose of the 200 that never locked, (4.63, 3.05, 1.7 m) tilted 24° under the L's inner corner,
/// is such a pose: its central LEPD sees one LED through the top lens and one through a side
/// lens (17 more LEDs are seen only by the other LEPDs, which §5.5's scan does not read).
const MIN_CENTRAL_LEDS_SEEN: u32 = 3;

fn eligible(r: &ColdStart) -> bool {
    r.views >= MIN_VIEWS_SEEING && r.central_views >= MIN_CENTRAL_VIEWS_SEEING && r.central_leds >= MIN_CENTRAL_LEDS_SEEN
}

fn print_figure(results: &[(Isometry3<f64>, ColdStart)]) {
    let n = results.len();
    let eligible: Vec<_> = results.iter().filter(|(_, r)| eligible(r)).collect();
    let locked: Vec<_> = eligible.iter().filter(|(_, r)| r.locked()).collect();
    let times: Vec<f64> = locked.iter().map(|(_, r)| r.time_to_lock()).collect();
    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
    let max = times.iter().cloned().fold(0.0, f64::max);
    let mut sorted = times.clone();
    sorted.sort_by(f64::total_cmp);
    let q = |f: f64| sorted.get(((sorted.len() as f64 - 1.0) * f).round() as usize).copied().unwrap_or(f64::NAN);
    let max_err = results.iter().filter(|(_, r)| r.locked()).map(|(_, r)| r.max_locked_error_m).fold(0.0, f64::max);
    let locked_all = results.iter().filter(|(_, r)| r.locked()).count();
    println!("cold start: {n} poses (standing 1.7 m / crouching 1.0 m, random yaw, tilt ≤ 30°)");
    println!("  eligible (≥ {MIN_VIEWS_SEEING} views see LEDs, ≥ {MIN_CENTRAL_VIEWS_SEEING} of them of the central LEPD, seeing ≥ {MIN_CENTRAL_LEDS_SEEN} LEDs): {} ({:.1} % excluded)", eligible.len(), 100.0 * (n - eligible.len()) as f64 / n as f64);
    println!("  locked: {} of {} eligible; {} of {} overall", locked.len(), eligible.len(), locked_all, n);
    println!("  time to lock, s: mean {mean:.3}, median {:.3}, p90 {:.3}, max {max:.3}", q(0.5), q(0.9));
    println!("  largest position error of any locked estimate: {:.2} mm", max_err * 1e3);
    let mut hist = [0usize; 8];
    for t in &times {
        hist[((t / 0.125) as usize).min(7)] += 1;
    }
    println!("  time-to-lock histogram (0.125 s bins, last ≥ 0.875 s): {hist:?}");
    let errs: Vec<f64> = results.iter().filter(|(_, r)| r.locked()).map(|(_, r)| r.error_at_lock_m).collect();
    println!("  position error at lock: mean {:.2} mm, max {:.2} mm", errs.iter().sum::<f64>() / errs.len().max(1) as f64 * 1e3, errs.iter().cloned().fold(0.0, f64::max) * 1e3);
    for (pose, r) in results.iter().filter(|(_, r)| r.locked() && r.max_locked_error_m > 5e-3).take(10) {
        let v = pose.translation.vector;
        println!("  large error: ({:.2}, {:.2}, {:.1}) views {} at lock {:.2} mm, max {:.2} mm {:?}", v.x, v.y, v.z, r.views, r.error_at_lock_m * 1e3, r.max_locked_error_m * 1e3, r.summary);
    }
    for (pose, r) in results.iter().filter(|(_, r)| !r.locked()) {
        let v = pose.translation.vector;
        println!("  not locked: ({:.2}, {:.2}, {:.1}) tilt {:.0}° views {} central {} ({} LEDs) {:?}", v.x, v.y, v.z, pose.rotation.angle_to(&UnitQuaternion::from_axis_angle(&Vector3::z_axis(), pose.rotation.euler_angles().2)).to_degrees(), r.views, r.central_views, r.central_leds, r.summary);
    }
}

#[test]
#[ignore]
fn cold_start_figure() {
    let maps = match std::env::var("LED_MAP").as_deref() {
        Ok("design") => vec![LedMap::Design],
        Ok("calibrated") => vec![LedMap::Calibrated],
        _ => vec![LedMap::Calibrated, LedMap::Design],
    };
    for map in maps {
        println!("LED map: {map:?}");
        print_figure(&cold_start_experiment(200, 0.3, map));
    }
}

/// The lab with every LED hidden from the ball between `from_s` and `to_s` (a blackout: the
/// LEDs flash, no light arrives, every reading is "not seen").
struct Blackout<'a> {
    lab: &'a mut Lab,
    from_s: f64,
    to_s: f64,
}

impl Hardware for Blackout<'_> {
    fn measure(&mut self, request: &MeasureRequest) -> hiball::Result<Measurement> {
        let mut m = self.lab.measure(request)?;
        if (self.from_s..self.to_s).contains(&m.t_s) {
            m.outcome = Outcome::NotSeen;
            m.strength = 0.0;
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

struct BlackoutRun {
    acquisitions: Vec<AcquireSummary>,
    stats: hiball::tracker::TrackerStats,
    /// Largest position error of an estimate marked locked, m.
    max_locked_error_m: f64,
    /// ... of those during the blackout (before the loss was noticed), m.
    max_coasting_error_m: f64,
    /// Estimates marked locked during the blackout (after the detection delay).
    locked_during: usize,
    /// Time from the end of the blackout to the first locked estimate, s.
    relock_after_s: f64,
}

/// A `slow` path (standing, swaying, looking around) with a blackout from `from_s` to `to_s`;
/// the tracker starts from nothing, with a calibrated LED map.
fn blackout_run(path_name: &str, from_s: f64, to_s: f64, duration_s: f64, seed: u64) -> BlackoutRun {
    blackout_run_with(path_name, from_s, to_s, duration_s, seed, &AcquireParams::default(), LockParams::default().max_position_std_m)
}

fn blackout_run_with(path_name: &str, from_s: f64, to_s: f64, duration_s: f64, seed: u64, params: &AcquireParams, lock_std_m: f64) -> BlackoutRun {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path(path_name, duration_s + 1.0, seed, &room).unwrap();
    let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed, ..LabConfig::default() }).unwrap();
    let camera = camera_for(&lab, 0, CameraChoice::Calibrated).unwrap();
    // Lock is declared lost once the position standard deviation passes `lock_std_m`
    // (`blackout_run` passes the default, `LockParams::max_position_std_m`).
    let lock = LockParams { max_position_std_m: lock_std_m, ..LockParams::default() };
    let mut tracker = Tracker::new_unlocked(lab.ceiling().clone(), lab.config().sensor.clone(), vec![camera], 0.0, TrackerConfig { seed, lock, ..TrackerConfig::default() }).unwrap();
    tracker.set_led_database(hiball::filter::LedDatabase::from_design(lab.truth().led_positions_m(), 0.5e-3).unwrap()).unwrap();
    let mut max_err = 0.0f64;
    let mut max_coast = 0.0f64;
    let mut locked_during = 0;
    let mut relock_after_s = f64::NAN;
    loop {
        let now = lab.now_s();
        if now >= duration_s {
            break;
        }
        let mut hw = Blackout { lab: &mut lab, from_s, to_s };
        if tracker.needs_acquisition(0) {
            tracker.acquire(&mut hw, 0, params).unwrap();
        }
        let e = tracker.step(&mut hw).unwrap();
        if e.locked {
            let truth = lab.truth().world_from_ball(0, e.t_s);
            let err = position_error_m(&e.world_from_ball, &truth);
            max_err = max_err.max(err);
            if std::env::var("DEBUG_ERR").is_ok() && err > 2.5e-3 {
                eprintln!("t {:.4} err {:.2} mm σ {:.2} mm kind {:?} d2 {:?}", e.t_s, err * 1e3, e.position_std_m * 1e3, e.kind, e.mahalanobis2);
            }
            if (from_s..to_s).contains(&e.t_s) {
                max_coast = max_coast.max(err);
            }
            // The lock monitor notices the loss within ≈ 12 ms (covariance growth, 1.5 mm).
            if e.t_s > from_s + 0.03 && e.t_s < to_s {
                locked_during += 1;
            }
            if e.t_s >= to_s && relock_after_s.is_nan() {
                relock_after_s = e.t_s - to_s;
            }
        }
    }
    BlackoutRun { acquisitions: tracker.acquisitions().to_vec(), stats: *tracker.stats(), max_locked_error_m: max_err, max_coasting_error_m: max_coast, locked_during, relock_after_s }
}

/// A 2 s blackout with the user standing still: the tracker notices, says "not locked"
/// throughout, and is back in lock within 0.5 s of the LEDs becoming visible, never claiming
/// lock with a pose more than 5 mm off.
#[test]
fn blackout_of_two_seconds_is_recovered() {
    let r = blackout_run("stationary", 1.0, 3.0, 4.5, 7);
    eprintln!("acquisitions {:?}\nmax locked error {:.2} mm, locked during {}, relock after {:.3} s", r.acquisitions, r.max_locked_error_m * 1e3, r.locked_during, r.relock_after_s);
    assert!(r.acquisitions.len() >= 2 && r.acquisitions[0].locked, "{:?}", r.acquisitions);
    assert_eq!(r.locked_during, 0, "estimates claimed lock during the blackout");
    // What a scenario report needs: acquisitions counted, lock lost once (by covariance growth),
    // and the time unlocked = the first acquisition + the blackout (less the ≈ 12 ms before the
    // loss is noticed) + the time to relock.
    let s = r.stats;
    assert_eq!(s.acquisitions as usize, r.acquisitions.len());
    assert_eq!(s.acquisitions_locked as usize, r.acquisitions.iter().filter(|a| a.locked).count());
    assert_eq!((s.lost_lock, s.lost_lock_coasting), (1, 1), "{s:?}");
    let expected = r.acquisitions[0].duration_s() + 2.0 + r.relock_after_s;
    assert!((s.time_unlocked_s - expected).abs() < 0.05, "time unlocked {:.3} s, expected ≈ {expected:.3} s", s.time_unlocked_s);
    assert!(r.relock_after_s < 0.5, "relocked {:.3} s after the blackout", r.relock_after_s);
    assert!(r.max_locked_error_m < 5e-3, "max locked error {:.2} mm", r.max_locked_error_m * 1e3);
}

/// A short occlusion (0.4 s) of a still ball: recovered within 0.5 s (by the local search near
/// the last good pose or by the scan, whichever finds it first).
#[test]
fn short_occlusion_is_recovered() {
    let r = blackout_run("stationary", 1.0, 1.4, 2.5, 8);
    eprintln!("acquisitions {:?}\nmax locked error {:.2} mm, relock after {:.3} s", r.acquisitions, r.max_locked_error_m * 1e3, r.relock_after_s);
    assert!(r.acquisitions.len() >= 2, "{:?}", r.acquisitions);
    assert!(r.acquisitions[1..].iter().any(|a| a.locked), "{:?}", r.acquisitions);
    assert_eq!(r.locked_during, 0, "estimates claimed lock during the occlusion");
    assert!(r.relock_after_s < 0.5, "relocked {:.3} s after the occlusion", r.relock_after_s);
    assert!(r.max_locked_error_m < 5e-3, "max locked error {:.2} mm", r.max_locked_error_m * 1e3);
}

/// Blackouts while the user moves (back in lock within 0.5 s of the LEDs becoming
/// visible): `slow` and `walk`, blackouts of 0.5 s and 2 s from t = 1.5 s, five path seeds each.
/// Printed; [`moving_ball_is_reacquired_within_half_a_second`] asserts a subset.
#[test]
#[ignore]
fn blackout_while_moving_figure() {
    let params: AcquireParams = match std::env::var("ACQUIRE_PARAMS_JSON") {
        Ok(j) => serde_json::from_str(&j).unwrap(),
        Err(_) => AcquireParams::default(),
    };
    let seeds: u64 = std::env::var("SEEDS").map(|v| v.parse().unwrap()).unwrap_or(5);
    let first: u64 = std::env::var("FIRST_SEED").map(|v| v.parse().unwrap()).unwrap_or(1);
    let mut all = Vec::new();
    let paths: Vec<String> = std::env::var("PATHS").map(|v| v.split(',').map(String::from).collect()).unwrap_or(vec!["slow".into(), "walk".into()]);
    let lens: Vec<f64> = std::env::var("LENS").map(|v| v.split(',').map(|x| x.parse().unwrap()).collect()).unwrap_or(vec![0.5, 2.0]);
    for path in paths.iter().map(|s| s.as_str()) {
        for len in lens.iter().copied() {
            let mut worst = 0.0f64;
            for seed in first..first + seeds {
                let r = blackout_run_with(path, 1.5, 1.5 + len, 3.5 + len, seed, &params, LockParams::default().max_position_std_m);
                println!("{path} {len} s seed {seed}: relock after {:.3} s, max locked error {:.2} mm (coasting {:.2} mm), locked during {}", r.relock_after_s, r.max_locked_error_m * 1e3, r.max_coasting_error_m * 1e3, r.locked_during);
                for a in &r.acquisitions {
                    println!("    {:.3}-{:.3} s {:.3} s: {} cycles ({} patch, {} verify), {} hits, {} hyps, local {}, locked {}", a.started_s, a.ended_s, a.duration_s(), a.measurements, a.patch_measurements, a.verify_measurements, a.hits, a.hypotheses_verified, a.local, a.locked);
                }
                worst = worst.max(if r.relock_after_s.is_nan() { f64::INFINITY } else { r.relock_after_s });
                all.push(r.relock_after_s);
            }
            println!("{path} {len} s: worst relock {worst:.3} s");
        }
    }
    let ok = all.iter().filter(|t| **t < 0.5).count();
    println!("relocked within 0.5 s: {ok} of {}", all.len());
}

/// A moving ball: after blackouts of 0.5 s on `slow` and 2 s on `walk`, the tracker
/// says "not locked" throughout (after the ≈ 12 ms it takes to notice), is back in lock within
/// 0.5 s of the LEDs becoming visible, and never claims lock with a pose more than 5 mm off.
#[test]
fn moving_ball_is_reacquired_within_half_a_second() {
    for (path, len, seed) in [("slow", 0.5, 1), ("slow", 0.5, 2), ("walk", 2.0, 1), ("walk", 2.0, 2)] {
        let r = blackout_run(path, 1.5, 1.5 + len, 2.5 + len, seed);
        eprintln!("{path} {len} s seed {seed}: relock after {:.3} s, max locked error {:.2} mm, {:?}", r.relock_after_s, r.max_locked_error_m * 1e3, r.acquisitions);
        assert_eq!(r.locked_during, 0, "{path} seed {seed}: estimates claimed lock during the blackout");
        assert!(r.relock_after_s < 0.5, "{path} seed {seed}: relocked {:.3} s after the blackout", r.relock_after_s);
        assert!(r.max_locked_error_m < 5e-3, "{path} seed {seed}: max locked error {:.2} mm", r.max_locked_error_m * 1e3);
    }
}

/// The lock monitor's parameters are checked.
#[test]
fn bad_lock_params_are_refused() {
    let lab = Lab::new(Ceiling::unc_default(), vec![stationary(Isometry3::translation(2.7, 1.9, 1.7), 1.0)], LabConfig::default()).unwrap();
    let camera = camera_for(&lab, 0, CameraChoice::Calibrated).unwrap();
    let lock = LockParams { max_coast_std_m: 0.0, ..LockParams::default() };
    let err = Tracker::new_unlocked(lab.ceiling().clone(), lab.config().sensor.clone(), vec![camera], 0.0, TrackerConfig { lock, ..TrackerConfig::default() }).unwrap_err();
    assert!(err.to_string().contains("max_coast_std_m"), "{err}");
}

/// The cold-start acceptance (calibrated LED map): of 200 random poses, every eligible
/// one but at most 1 % locks, the mean time to lock is under 1 s of simulated time, and no
/// estimate marked locked is more than 5 mm off. Prints the figure.
#[test]
fn cold_start_from_200_random_poses() {
    let results = cold_start_experiment(200, 0.2, LedMap::Calibrated);
    print_figure(&results);
    let el: Vec<_> = results.iter().filter(|(_, r)| eligible(r)).collect();
    let locked: Vec<_> = el.iter().filter(|(_, r)| r.locked()).collect();
    assert!(el.len() >= 180, "only {} of 200 poses eligible", el.len());
    assert_eq!(locked.len(), el.len(), "{} of {} eligible poses locked", locked.len(), el.len());
    let mean = locked.iter().map(|(_, r)| r.time_to_lock()).sum::<f64>() / locked.len() as f64;
    assert!(mean < 1.0, "mean time to lock {mean:.3} s");
    for (pose, r) in results.iter().filter(|(_, r)| r.locked()) {
        assert!(r.max_locked_error_m < 5e-3, "at {:?}: locked with a {:.2} mm error", pose.translation.vector, r.max_locked_error_m * 1e3);
    }
}

/// The closed-loop runner by default: the tracker starts from nothing, acquires, and every
/// logged estimate marked locked is within 5 mm of the truth.
#[test]
fn closed_loop_runner_acquires_from_nothing() {
    use hiball::sim::{run_closed_loop_with, RunOptions};
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("stationary", 2.0, 1, &room).unwrap();
    let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed: 5, ..LabConfig::default() }).unwrap();
    let db = hiball::filter::LedDatabase::from_design(lab.truth().led_positions_m(), 0.5e-3).unwrap();
    let opts = RunOptions { duration_s: 1.0, ..RunOptions::default() };
    assert!(!opts.start_from_truth, "a run starts from nothing unless a study asks otherwise");
    let (tracker, log) = run_closed_loop_with(&mut lab, TrackerConfig::default(), &opts, Some(db)).unwrap();
    let acq = tracker.acquisitions();
    assert!(!acq.is_empty() && acq[0].locked, "{acq:?}");
    assert!(acq[0].duration_s() < 1.0);
    assert!(log.locked.iter().filter(|&&l| l).count() > log.len() / 2);
    for i in 0..log.len() {
        if log.locked[i] {
            let d: f64 = (0..3).map(|k| (log.position_m[i][k] - log.true_position_m[i][k]).powi(2)).sum::<f64>().sqrt();
            assert!(d < 5e-3, "locked estimate {i} off by {:.2} mm", d * 1e3);
        }
    }
}

/// Diagnostic (printed): what normal tracking looks like to the lock monitor on the built-in
/// paths — position σ, gaps between updates, runs of failures, windowed NIS, errors.
#[test]
#[ignore]
fn lock_statistics_figure() {
    use hiball::sim::{start_tracker, RunOptions};
    use hiball::tracker::StepKind;
    let secs: f64 = std::env::var("SECS").map(|v| v.parse().unwrap()).unwrap_or(20.0);
    for name in ["stationary", "slow", "walk", "vigorous"] {
        for seed in 1..3u64 {
            let ceiling = Ceiling::unc_default();
            let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
            let path = generated_path(name, secs + 1.0, seed, &room).unwrap();
            let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed, ..LabConfig::default() }).unwrap();
            let mut tracker = start_tracker(&lab, TrackerConfig { seed, ..TrackerConfig::default() }, &RunOptions::default()).unwrap();
            if std::env::var("MAP").as_deref() == Ok("calibrated") {
                tracker.set_led_database(hiball::filter::LedDatabase::from_design(lab.truth().led_positions_m(), 0.5e-3).unwrap()).unwrap();
            }
            let (mut std_at_update, mut max_growth, mut max_sv) = (0.0f64, 0.0f64, 0.0f64);
            let (mut max_std, mut max_gap, mut last_up, mut run, mut max_run, mut max_err) = (0.0f64, 0.0f64, 0.0f64, 0u32, 0u32, 0.0f64);
            let mut win: std::collections::VecDeque<f64> = Default::default();
            let mut max_win = 0.0f64;
            let (mut n, mut nis_sum, mut nis_n, mut gate) = (0usize, 0.0, 0usize, 0usize);
            let mut stds = Vec::new();
            let mut errs = Vec::new();
            while lab.now_s() < secs {
                let e = tracker.step(&mut lab).unwrap();
                n += 1;
                let truth = lab.truth().world_from_ball(0, e.t_s);
                let err = position_error_m(&e.world_from_ball, &truth);
                let ev = match e.kind {
                    StepKind::Updated => Some(e.mahalanobis2.unwrap()),
                    StepKind::Rejected(hiball::filter::Rejection::Gate) => { gate += 1; Some(16.0) }
                    _ => None,
                };
                if let Some(d2) = ev {
                    win.push_back(d2.min(16.0));
                    if win.len() > 32 { win.pop_front(); }
                }
                let growth = (e.position_std_m.powi(2) - std_at_update * std_at_update).max(0.0).sqrt();
                if e.t_s > 0.5 {
                    max_growth = max_growth.max(growth);
                    let p = tracker.filter(0).unwrap().covariance();
                    max_sv = max_sv.max((3..6).map(|i| p[(i, i)]).fold(0.0, f64::max).sqrt());
                }
                if e.kind == StepKind::Updated {
                    std_at_update = e.position_std_m;
                    nis_sum += e.mahalanobis2.unwrap();
                    nis_n += 1;
                    if e.t_s > 0.5 { max_gap = max_gap.max(e.t_s - last_up); }
                    last_up = e.t_s;
                    run = 0;
                } else {
                    run += 1;
                    max_run = max_run.max(run);
                }
                if e.t_s > 0.5 {
                    max_std = max_std.max(e.position_std_m);
                    stds.push(e.position_std_m);
                    errs.push(err);
                    max_err = max_err.max(err);
                    if win.len() == 32 { max_win = max_win.max(win.iter().sum::<f64>() / 32.0); }
                }
            }
            stds.sort_by(f64::total_cmp);
            errs.sort_by(f64::total_cmp);
            let q = |v: &Vec<f64>, f: f64| v[((v.len() - 1) as f64 * f) as usize];
            println!("{name:10} seed {seed}: {n} est, lost {} | σ median {:.3} p99.9 {:.3} max {:.3} mm | max gap {:.1} ms, max run {max_run} | NIS mean {:.2}, max 32-window mean {:.2}, gate {gate} | err median {:.2} p99.9 {:.2} max {:.2} mm | max growth {:.3} mm, max σv {:.1} mm/s",
                tracker.stats().lost_lock, q(&stds, 0.5) * 1e3, q(&stds, 0.999) * 1e3, max_std * 1e3, max_gap * 1e3, nis_sum / nis_n as f64, max_win, q(&errs, 0.5) * 1e3, q(&errs, 0.999) * 1e3, max_err * 1e3, max_growth * 1e3, max_sv * 1e3);
        }
    }
}

/// Without acquisition (a tracker started from a known pose, [`Tracker::new`]): a 50 ms
/// blackout of a still ball loses lock within ≈ 12 ms, the estimates say so, and lock comes back
/// only after the probation (40 consistent updates from 3 LEPDs), never with a pose more than
/// 5 mm off.
#[test]
fn without_acquisition_lock_returns_only_after_probation() {
    use hiball::sim::{start_tracker, RunOptions};
    let pose = Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3));
    let mut lab = Lab::new(Ceiling::unc_default(), vec![stationary(pose, 3.0)], LabConfig { seed: 4, ..LabConfig::default() }).unwrap();
    let mut tracker = start_tracker(&lab, TrackerConfig::default(), &RunOptions::default()).unwrap();
    tracker.set_led_database(hiball::filter::LedDatabase::from_design(lab.truth().led_positions_m(), 0.5e-3).unwrap()).unwrap();
    let (from_s, to_s) = (1.0, 1.05);
    let (mut lost_at, mut back_at, mut max_err) = (f64::NAN, f64::NAN, 0.0f64);
    let mut updates_unlocked = 0;
    // The start pose is confirmed first: locked within ≈ 30 ms, never before its readings say so.
    let mut first_locked_s = f64::NAN;
    while lab.now_s() < 2.0 {
        let mut hw = Blackout { lab: &mut lab, from_s, to_s };
        let e = tracker.step(&mut hw).unwrap();
        assert_eq!(e.locked, e.lock_loss.is_none());
        if first_locked_s.is_nan() {
            if e.locked {
                first_locked_s = e.t_s;
            } else {
                assert_eq!(e.lock_loss, Some(hiball::tracker::LockLoss::Recovering), "at {} s", e.t_s);
                continue;
            }
        }
        if e.locked {
            // (the first half second is the stand-in start's convergence from 2 mm off)
            if e.t_s > 0.5 {
                max_err = max_err.max(position_error_m(&e.world_from_ball, &pose));
            }
            if !lost_at.is_nan() && back_at.is_nan() {
                back_at = e.t_s;
            }
        } else {
            if lost_at.is_nan() {
                lost_at = e.t_s;
            }
            if e.kind == hiball::tracker::StepKind::Updated {
                updates_unlocked += 1;
            }
        }
    }
    let s = *tracker.stats();
    eprintln!("lost at {lost_at:.4} s, back at {back_at:.4} s after {updates_unlocked} updates; max locked error {:.2} mm; {s:?}", max_err * 1e3);
    assert!(first_locked_s > 0.0 && first_locked_s < 0.05, "first locked at {first_locked_s} s");
    assert!(lost_at > from_s && lost_at < from_s + 0.02, "lock lost at {lost_at} s");
    // Lost once, to whichever of the two notices first that nothing is seen: the coasting σ
    // growth, or the geometry window emptying as each view fails (with the three-model default
    // of the geometry criterion, at 1.006 s; with two models the coasting).
    assert_eq!(s.lost_lock, 1, "{s:?}");
    assert_eq!(s.lost_lock_coasting + s.lost_lock_geometry, 1, "{s:?}");
    assert!(back_at > to_s && s.relocked_by_probation == 1, "back at {back_at} s; {s:?}");
    // The 40th update of the probation is the one reported locked again.
    assert!(updates_unlocked + 1 >= 40, "relocked after only {updates_unlocked} updates");
    assert!(max_err < 5e-3, "max locked error {:.2} mm", max_err * 1e3);
}

/// A start pose given to [`Tracker::new`] is not reported as tracked until the readings confirm
/// it (never report a wrong pose as tracked): started 8 mm off with a claimed σ of
/// 3 mm, every estimate says `Recovering` until the probation and the geometry window have
/// passed, and the first one marked locked is within 5 mm.
#[test]
fn a_start_pose_is_confirmed_before_it_is_reported_locked() {
    use hiball::filter::ScaatFilter;
    use hiball::tracker::LockLoss;
    let pose = Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3));
    let mut lab = Lab::new(Ceiling::unc_default(), vec![stationary(pose, 1.0)], LabConfig { seed: 6, ..LabConfig::default() }).unwrap();
    let camera = camera_for(&lab, 0, CameraChoice::Calibrated).unwrap();
    let wrong = Isometry3::from_parts(Translation3::from(pose.translation.vector + Vector3::new(0.008, 0.0, 0.0)), pose.rotation);
    let p0 = ScaatFilter::diagonal_covariance(3e-3, 1e-3, 1e-3, 1e-3);
    let mut tracker = Tracker::new(lab.ceiling().clone(), lab.config().sensor.clone(), vec![camera], vec![(wrong, p0)], 0.0, TrackerConfig::default()).unwrap();
    tracker.set_led_database(hiball::filter::LedDatabase::from_design(lab.truth().led_positions_m(), 0.5e-3).unwrap()).unwrap();
    let mut first_locked = None;
    let mut steps = 0;
    while lab.now_s() < 0.5 && first_locked.is_none() {
        let e = tracker.step(&mut lab).unwrap();
        steps += 1;
        if e.locked {
            first_locked = Some(e);
        } else {
            assert_eq!(e.lock_loss, Some(LockLoss::Recovering), "at {} s", e.t_s);
        }
    }
    let e = first_locked.expect("locked within 0.5 s");
    let err = position_error_m(&e.world_from_ball, &pose);
    eprintln!("first locked after {steps} steps at {:.4} s, {:.2} mm off, σ {:.2} mm, geometry σ {:.2} mm", e.t_s, err * 1e3, e.position_std_m * 1e3, e.geometry_position_std_m * 1e3);
    assert!(steps > 40, "locked after only {steps} steps");
    assert!(e.t_s >= TrackerConfig::default().lock.geometry_window_s, "locked at {} s, before a whole geometry window", e.t_s);
    assert!(err < 5e-3, "first locked estimate {:.2} mm off", err * 1e3);
    assert_eq!(tracker.stats().lost_lock, 0, "a start that is not yet confirmed is not a loss of lock");
}

// --- out of the LEDs' reach (walk-in and walk-out) ---------------------------------------------

/// A lab whose one ball stands still at `(x, y, 1.7)`, top lens up.
fn standing_lab(x: f64, y: f64, seed: u64) -> Lab {
    let pose = nalgebra::Isometry3::translation(x, y, 1.7);
    let path = hiball::motion::Trajectory::new(vec![0.0, 10.0], vec![pose, pose]).unwrap();
    Lab::new(Ceiling::unc_default(), vec![path], LabConfig { seed, ..LabConfig::default() }).unwrap()
}

/// A ball started from its true pose 4 m outside the ceiling's footprint, where no view sees an
/// LED, meets only no-candidate cycles. It is not left a fresh filter forever: within
/// `LockParams::no_led_handover_s` it is reported not tracked, with the reason, and handed to
/// acquisition, whose bounded attempts (`AcquireParams::max_duration_s`) fail cheaply and say
/// so. Never an estimate marked locked.
#[test]
fn a_fresh_filter_with_no_led_in_view_is_not_tracked_and_handed_to_acquisition() {
    use hiball::sim::{run_closed_loop, RunOptions};
    use hiball::tracker::{LockLoss, LockState};
    let probe = standing_lab(0.0, 0.0, 1);
    let lo = probe.ceiling().bounds_xy().0;
    let mut lab = standing_lab(2.8, lo[1] - 4.0, 1);
    let opts = RunOptions { duration_s: 2.0, start_from_truth: true, ..RunOptions::default() };
    let (tracker, log) = run_closed_loop(&mut lab, TrackerConfig::default(), &opts).unwrap();
    assert!(log.locked.iter().all(|&l| !l), "marked locked with no LED in view");
    let acq = tracker.acquisitions();
    // 2 s of 0.5 s attempts: about 4, each bounded, none found anything.
    assert!((3..=5).contains(&acq.len()), "{} acquisitions", acq.len());
    let limit = AcquireParams::default().max_duration_s;
    for a in acq {
        assert!(!a.locked && a.hits == 0, "{a:?}");
        assert!(a.duration_s() <= limit + 0.01, "an attempt took {} s", a.duration_s());
    }
    // The handover came within the limit, and the ball is reported not tracked, for the reason.
    let handover = LockParams::default().no_led_handover_s;
    assert!(acq[0].started_s <= handover + 0.01, "first acquisition at {} s", acq[0].started_s);
    assert_eq!(tracker.lock_state(0), Some(LockState::NotTracked));
    let last = *log.state.last().unwrap();
    assert_eq!(last, LockState::NotTracked.code());
    // The no-candidate cycles until the handover and one estimate between attempts: not the
    // thousands a second a fresh filter used to log while waiting for LEDs that never came.
    assert!(log.len() < 1000, "{} estimates logged", log.len());
    let mut hw = lab;
    let mut t = tracker;
    let e = t.step(&mut hw).unwrap();
    assert_eq!((e.locked, e.state, e.lock_loss), (false, LockState::NotTracked, Some(LockLoss::NoLedInView)));
}

/// The same ball started from nothing gives the same answer: not tracked, no LED in view.
#[test]
fn a_ball_out_of_reach_from_the_start_is_reported_not_tracked() {
    use hiball::sim::{run_closed_loop, RunOptions};
    use hiball::tracker::LockState;
    let probe = standing_lab(0.0, 0.0, 2);
    let lo = probe.ceiling().bounds_xy().0;
    let mut lab = standing_lab(2.8, lo[1] - 4.0, 2);
    let (tracker, log) = run_closed_loop(&mut lab, TrackerConfig::default(), &RunOptions { duration_s: 1.5, ..RunOptions::default() }).unwrap();
    assert!(log.locked.iter().all(|&l| !l));
    assert!(log.state.iter().all(|&s| s == LockState::NotTracked.code()), "{:?}", log.state);
    assert!(tracker.acquisitions().iter().all(|a| !a.locked && a.hits == 0));
}
