//! The pose at any time (`Tracker::pose_at`): the last estimate now, interpolation between kept
//! estimates in the past, the filter's own prediction ahead (mean and a covariance that grows),
//! a clear error outside the range, and no effect on the tracking itself.

use hiball::device::Hardware;
use hiball::motion::{generated_path, Room};
use hiball::sim::predict::rotation_angle_rad as angle_rad;
use hiball::sim::{start_tracker, Lab, LabConfig, RunOptions};
use hiball::tracker::{Estimate, PoseTime, Tracker, TrackerConfig, MAX_PREDICTION_S, POSE_HISTORY_S};
use hiball::ceiling::Ceiling;

fn walking(steps: usize) -> (Lab, Tracker, Vec<Estimate>) {
    let ceiling = Ceiling::unc_default();
    let (lo, hi) = ceiling.bounds_xy();
    let room = Room::centred([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("walk", 10.0, 3, &room).unwrap();
    let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed: 3, ..LabConfig::default() }).unwrap();
    let mut tracker = start_tracker(&lab, TrackerConfig::default(), &RunOptions { start_from_truth: true, ..RunOptions::default() }).unwrap();
    let mut estimates = Vec::new();
    for _ in 0..steps {
        estimates.push(tracker.step(&mut lab).unwrap());
    }
    (lab, tracker, estimates)
}

#[test]
fn now_past_and_future_agree_with_the_filter() {
    let (_lab, tracker, est) = walking(1500);
    let last = est.last().unwrap();
    assert!(last.locked, "the walk is in lock after 1500 steps");

    // now: the last estimate itself, with the filter's whole pose covariance
    let now = tracker.pose_at(0, last.t_s).unwrap();
    assert_eq!(now.time, PoseTime::Now);
    assert_eq!(now.world_from_ball, last.world_from_ball);
    let var = tracker.filter(0).unwrap().variances();
    for (i, k) in [0, 1, 2, 6, 7, 8].into_iter().enumerate() {
        assert!((now.covariance[(i, i)] - var[k]).abs() <= 1e-15 * var[k].abs().max(1e-30), "{i}");
    }
    assert!(now.locked());

    // ahead: exactly what predicting a copy of the filter gives, the original untouched
    let mut copy = tracker.filter(0).unwrap().clone();
    let t = last.t_s + 0.05;
    copy.predict(t);
    let ahead = tracker.pose_at(0, t).unwrap();
    assert_eq!(ahead.time, PoseTime::Predicted);
    let expected = copy.world_from_ball();
    assert!((ahead.world_from_ball.translation.vector - expected.translation.vector).norm() < 1e-12);
    assert!(angle_rad(&ahead.world_from_ball.rotation, &expected.rotation) < 1e-12);
    assert_eq!(tracker.filter(0).unwrap().time_s(), last.t_s, "pose_at must not move the filter");

    // the predicted covariance grows with the look-ahead, position and orientation alike
    let mut prev = (0.0, 0.0);
    for ms in [0.0, 10.0, 20.0, 50.0, 100.0] {
        let p = tracker.pose_at(0, last.t_s + ms * 1e-3).unwrap();
        let c = &p.covariance;
        let (pos, ori) = (c[(0, 0)] + c[(1, 1)] + c[(2, 2)], c[(3, 3)] + c[(4, 4)] + c[(5, 5)]);
        assert!(pos > prev.0 && ori > prev.1, "{ms} ms: {pos:e} {ori:e} after {prev:?}");
        assert!(c.cholesky().is_some(), "{ms} ms: the covariance is positive definite");
        prev = (pos, ori);
    }
    // the σ at 100 ms ahead is far larger than now's: the prediction says it is uncertain
    assert!(prev.0 > 10.0 * (now.covariance[(0, 0)] + now.covariance[(1, 1)] + now.covariance[(2, 2)]));

    // past: a kept estimate's time gives that estimate; between two, the interpolation
    let (a, b) = (&est[est.len() - 11], &est[est.len() - 10]);
    let pa = tracker.pose_at(0, a.t_s).unwrap();
    assert_eq!(pa.time, PoseTime::Past);
    assert!((pa.world_from_ball.translation.vector - a.world_from_ball.translation.vector).norm() < 1e-15);
    assert!(angle_rad(&pa.world_from_ball.rotation, &a.world_from_ball.rotation) < 1e-12);
    let mid = tracker.pose_at(0, 0.5 * (a.t_s + b.t_s)).unwrap();
    let want = 0.5 * (a.world_from_ball.translation.vector + b.world_from_ball.translation.vector);
    assert!((mid.world_from_ball.translation.vector - want).norm() < 1e-12);
    let (ra, rb, rm) = (&a.world_from_ball.rotation, &b.world_from_ball.rotation, &mid.world_from_ball.rotation);
    assert!((angle_rad(ra, rm) - angle_rad(rm, rb)).abs() < 1e-9, "slerp halves the rotation");
    assert!((angle_rad(ra, rm) + angle_rad(rm, rb) - angle_rad(ra, rb)).abs() < 1e-9);
    assert!(mid.covariance[(0, 0)] > 0.0 && mid.covariance[(0, 1)] == 0.0, "past: the diagonal kept");
}

#[test]
fn out_of_range_times_and_balls_are_named_errors() {
    let (_lab, tracker, est) = walking(300);
    let t = est.last().unwrap().t_s;
    for bad in [t + MAX_PREDICTION_S + 1e-3, t - POSE_HISTORY_S - 1e-3, f64::NAN, f64::INFINITY, est[0].t_s - 0.01] {
        let e = tracker.pose_at(0, bad).expect_err("out of range").to_string();
        assert!(e.contains("t_s"), "{bad}: {e}");
    }
    assert!(tracker.pose_at(0, t + MAX_PREDICTION_S).is_ok(), "the full look-ahead is allowed");
    assert!(tracker.pose_at(0, est[0].t_s).is_ok(), "the first estimate is kept");
    assert!(tracker.pose_at(1, t).unwrap_err().to_string().contains("ball"));
}

/// The history holds the whole last second of a ball tracked alone (its fastest rate).
#[test]
fn the_last_second_is_kept() {
    let (_lab, tracker, est) = walking(6000);
    let t = est.last().unwrap().t_s;
    assert!(t - est[0].t_s > 1.2, "the run spans more than the history: {} s", t - est[0].t_s);
    let p = tracker.pose_at(0, t - POSE_HISTORY_S).unwrap();
    assert_eq!(p.time, PoseTime::Past);
}

#[test]
fn asking_for_poses_changes_nothing_in_the_tracking() {
    let (mut lab_a, mut a, _) = walking(200);
    let (mut lab_b, mut b, _) = walking(200);
    for _ in 0..300 {
        let ea = a.step(&mut lab_a).unwrap();
        for ms in [-5.0, 0.0, 20.0, 100.0] {
            let _ = a.pose_at(0, ea.t_s + ms * 1e-3).unwrap();
        }
        let eb = b.step(&mut lab_b).unwrap();
        assert_eq!(ea, eb);
    }
    assert_eq!(lab_a.now_s(), lab_b.now_s());
}
