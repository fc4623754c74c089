//! The acquisition experiments shared by the integration tests (`tests/acquire.rs`) and the
//! figure printers (`crates/hiball-eval/tests/acquire_figures.rs`): cold starts from random poses
//! in the default lab and blackouts of the LEDs (paper §5.5).
#![allow(dead_code)]

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hiball::acquire::{central_views, AcquireParams, AcquireSummary};
use hiball::ball::NUM_VIEWS;
use hiball::ceiling::Ceiling;
use hiball::device::{Hardware, MeasureRequest, Measurement, Outcome};
use hiball::motion::{generated_path, Room, Trajectory};
use hiball::sim::{camera_for, views_seeing_leds, CameraChoice, Lab, LabConfig};
use hiball::tracker::{LockParams, Tracker, TrackerConfig};

/// The default lab's floor rectangle (python `lab.default_room` on the UNC ceiling), metres.
pub const FLOOR_MIN: [f64; 2] = [0.34, 0.38];
pub const FLOOR_MAX: [f64; 2] = [5.24, 3.38];

/// A ball standing still at `pose` for `duration_s`.
pub fn stationary(pose: Isometry3<f64>, duration_s: f64) -> Trajectory {
    Trajectory::new(vec![0.0, duration_s], vec![pose, pose]).unwrap()
}

/// A random cold-start pose: standing (1.7 m) or crouching (1.0 m), uniform yaw, tilt up to 30°
/// about a random horizontal axis, anywhere over the floor rectangle.
pub fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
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

pub fn position_error_m(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

/// From `pose` (the coverage function, true LEDs and optics): (views that see LEDs, views of
/// the central LEPD that see LEDs, LEDs the central LEPD sees through all its views).
pub fn views_seeing(lab: &Lab, camera: &hiball::ball::CameraModel, pose: &Isometry3<f64>) -> (usize, usize, u32) {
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
pub struct ColdStart {
    pub summary: AcquireSummary,
    pub time_to_lock_s: Option<f64>,
    pub error_at_lock_m: f64,
    pub max_locked_error_m: f64,
    pub views: usize,
    pub central_views: usize,
    pub central_leds: u32,
}

impl ColdStart {
    /// Whether an estimate was marked locked.
    pub fn locked(&self) -> bool {
        self.time_to_lock_s.is_some()
    }
    pub fn time_to_lock(&self) -> f64 {
        self.time_to_lock_s.unwrap_or(f64::NAN)
    }
}

/// Which LED map the tracker starts with.
#[derive(Clone, Copy, PartialEq, Debug)]
pub enum LedMap {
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
pub fn central_leds_seen(pose: Isometry3<f64>, seed: u64) -> u32 {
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

pub fn cold_start(pose: Isometry3<f64>, seed: u64, track_s: f64, map: LedMap) -> ColdStart {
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

/// The cold-start experiment: `n` random poses (the first `n` of one fixed sequence), standing
/// and crouching, random yaw, tilt up to 30°, over the default lab's floor. Returns one result
/// per pose, in order; the poses run on every available core (each has its own seed, so the
/// results do not depend on how many).
pub fn cold_start_experiment(n: usize, track_s: f64, map: LedMap) -> Vec<(Isometry3<f64>, ColdStart)> {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let poses: Vec<Isometry3<f64>> = (0..n).map(|_| random_pose(&mut rng)).collect();
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).clamp(1, n.max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<Option<ColdStart>> = (0..n).map(|_| None).collect();
    let done = std::sync::Mutex::new(&mut results);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if i >= n {
                    break;
                }
                let r = cold_start(poses[i], 100 + i as u64, track_s, map);
                done.lock().unwrap()[i] = Some(r);
            });
        }
    });
    poses.into_iter().zip(results).map(|(p, r)| (p, r.expect("every pose ran"))).collect()
}

/// Views (of 26) that must see LEDs for a pose to count in the cold-start criterion...
pub const MIN_VIEWS_SEEING: usize = 8;
/// ... of which at least this many views of the central LEPD (the scan and the view
/// disambiguation work with the central LEPD alone, §5.5; one view alone does not fix the pose)...
pub const MIN_CENTRAL_VIEWS_SEEING: usize = 2;
/// ... seeing at least this many LEDs between them: each sighting gives two constraints, the pose
/// has six unknowns. With two LEDs every view assignment fits exactly (RMS 0) along a
/// two-parameter family of poses, and no scan of the central LEPD can tell them apart — the one
/// pose of the 200 that never locked, (4.63, 3.05, 1.7 m) tilted 24° under the L's inner corner,
/// is such a pose: its central LEPD sees one LED through the top lens and one through a side
/// lens (17 more LEDs are seen only by the other LEPDs, which §5.5's scan does not read).
pub const MIN_CENTRAL_LEDS_SEEN: u32 = 3;

pub fn eligible(r: &ColdStart) -> bool {
    r.views >= MIN_VIEWS_SEEING && r.central_views >= MIN_CENTRAL_VIEWS_SEEING && r.central_leds >= MIN_CENTRAL_LEDS_SEEN
}

pub fn print_figure(results: &[(Isometry3<f64>, ColdStart)]) {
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

/// The lab with every LED hidden from the ball between `from_s` and `to_s` (a blackout: the
/// LEDs flash, no light arrives, every reading is "not seen").
pub struct Blackout<'a> {
    pub lab: &'a mut Lab,
    pub from_s: f64,
    pub to_s: f64,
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

pub struct BlackoutRun {
    pub acquisitions: Vec<AcquireSummary>,
    pub stats: hiball::tracker::TrackerStats,
    /// Largest position error of an estimate marked locked, m.
    pub max_locked_error_m: f64,
    /// ... of those during the blackout (before the loss was noticed), m.
    pub max_coasting_error_m: f64,
    /// Estimates marked locked during the blackout (after the detection delay).
    pub locked_during: usize,
    /// Time from the end of the blackout to the first locked estimate, s.
    pub relock_after_s: f64,
}

/// A `slow` path (standing, swaying, looking around) with a blackout from `from_s` to `to_s`;
/// the tracker starts from nothing, with a calibrated LED map.
pub fn blackout_run(path_name: &str, from_s: f64, to_s: f64, duration_s: f64, seed: u64) -> BlackoutRun {
    blackout_run_with(path_name, from_s, to_s, duration_s, seed, &AcquireParams::default(), LockParams::default().max_position_std_m)
}

pub fn blackout_run_with(path_name: &str, from_s: f64, to_s: f64, duration_s: f64, seed: u64, params: &AcquireParams, lock_std_m: f64) -> BlackoutRun {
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
