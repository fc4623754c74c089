//! Integration tests of acquisition and reacquisition (paper §5.5): cold starts from
//! random poses in the default lab, loss of lock and recovery, and the promise that an estimate
//! marked locked is never wrong by more than 5 mm.
//!
//! Run with `cargo test --release -p hiball-core --test acquire`; the cold-start figure with
//! `cargo test --release -p hiball-eval --test acquire_figures cold_start_figure -- --ignored --nocapture`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use hiball::acquire::{central_views, cluster_sightings, AcquireParams, Sighting};
use hiball::ceiling::{Ceiling, LedId};
use hiball::device::Hardware;
use hiball::motion::{generated_path, Room};
use hiball::sim::{camera_for, CameraChoice, Lab, LabConfig};
use hiball::tracker::{LockParams, Tracker, TrackerConfig};

mod support {
    pub mod acquire_lab;
}
use support::acquire_lab::*;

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

/// The cold-start acceptance (calibrated LED map): of 100 random poses, every eligible one
/// locks, the mean time to lock is under 1 s of simulated time, and no estimate marked locked is
/// more than 5 mm off. Prints the figure. (The 200-pose figure, of which these are the first
/// 100: `cargo test --release -p hiball-eval --test acquire_figures cold_start_figure -- --ignored --nocapture`.)
#[test]
fn cold_start_from_100_random_poses() {
    let results = cold_start_experiment(100, 0.2, LedMap::Calibrated);
    print_figure(&results);
    let el: Vec<_> = results.iter().filter(|(_, r)| eligible(r)).collect();
    let locked: Vec<_> = el.iter().filter(|(_, r)| r.locked()).collect();
    assert!(el.len() >= 90, "only {} of 100 poses eligible", el.len());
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
