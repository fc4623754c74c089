//! Several HiBalls (head, hand, probe) share one ceiling (paper §1.3, §4.3): the tracker serves
//! them in turn, each gets an equal share of the measurement cycles, and each is tracked.

use hiball::ceiling::Ceiling;
use hiball::motion::{generated_path, Room};
use hiball::sim::{run_closed_loop, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;

/// The floor rectangle the built-in paths use on the UNC ceiling (the full-width arm of the L,
/// inset 0.3 m; python `hiball.lab.default_room`).
fn room(ceiling: &Ceiling) -> Room {
    Room { centre_xy_m: [2.79, 1.88], floor_min_xy_m: [0.34, 0.38], floor_max_xy_m: [5.24, 3.38], ceiling_height_m: ceiling.height_m() }
}

#[test]
fn three_balls_share_the_cycles_and_all_track() {
    let ceiling = Ceiling::unc_default();
    let r = room(&ceiling);
    let duration = 10.0;
    // a head walking, a hand moving slowly, a probe held still
    let paths = vec![
        generated_path("walk", duration, 1, &r).unwrap(),
        generated_path("slow", duration, 2, &r).unwrap(),
        generated_path("stationary", duration, 3, &r).unwrap(),
    ];
    let mut lab = Lab::new(ceiling, paths, LabConfig { seed: 5, ..LabConfig::default() }).unwrap();
    // The privileged start: this test studies how the balls share the cycles. (From nothing,
    // the balls are acquired one at a time while the others coast; see docs/decisions.md,
    // "Several balls are acquired one at a time".)
    let (tracker, log) = run_closed_loop(&mut lab, TrackerConfig::default(), &RunOptions { duration_s: duration, start_from_truth: true, ..RunOptions::default() }).unwrap();
    assert_eq!(tracker.num_balls(), 3);
    let mut count = [0usize; 3];
    let mut se = [0.0f64; 3];
    for i in 0..log.len() {
        let b = log.ball[i] as usize;
        count[b] += 1;
        if log.t_s[i] > 1.0 {
            se[b] += (0..3).map(|k| (log.position_m[i][k] - log.true_position_m[i][k]).powi(2)).sum::<f64>();
        }
    }
    let total: usize = count.iter().sum();
    println!("cycles per ball {count:?} of {total}; rates {:?} /s", count.map(|c| c as f64 / duration));
    // round-robin: equal shares, to within one cycle
    assert!(count.iter().max().unwrap() - count.iter().min().unwrap() <= 1, "{count:?}");
    // each ball still gets well over a thousand estimates a second
    assert!(count.iter().all(|&c| c as f64 / duration > 1000.0), "{count:?}");
    for b in 0..3 {
        let rmse = (se[b] / count[b] as f64).sqrt();
        println!("ball {b}: position RMSE {:.2} mm", rmse * 1e3);
        assert!(rmse < 5e-3, "ball {b} position RMSE {rmse:e} m");
    }
    assert_eq!(tracker.stats().lost_lock, 0);
    // estimate times are strictly increasing per ball
    for b in 0..3u8 {
        let t: Vec<f64> = (0..log.len()).filter(|&i| log.ball[i] == b).map(|i| log.t_s[i]).collect();
        assert!(t.windows(2).all(|w| w[1] > w[0]));
    }
}
