//! The closed-loop cycle of the `scaat` benchmark (`closed_loop_cycle_walk`), run a fixed number
//! of times: for counting instructions with callgrind, which is repeatable on a loaded machine
//! where wall-clock benchmarks are not.
//!
//! Run: `valgrind --tool=callgrind --collect-atstart=no --toggle-collect='*Tracker*step*'
//! target/release/examples/cycle_cost [walk|stationary] [STEPS]` and divide the total by STEPS.
use hiball::ceiling::Ceiling;
use hiball::motion::{generated_path, Room};
use hiball::sim::{start_tracker, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path_name = args.get(1).map(String::as_str).unwrap_or("walk");
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path(path_name, 60.0, 1, &room).expect("built-in path");
    let mut lab = Lab::new(ceiling, vec![path], LabConfig::default()).expect("lab");
    let mut tracker = start_tracker(&lab, TrackerConfig::default(), &RunOptions::default()).expect("tracker");
    for _ in 0..4000 {
        tracker.step(&mut lab).expect("step");
    }
    let t0 = std::time::Instant::now();
    for _ in 0..steps {
        tracker.step(&mut lab).expect("step");
    }
    let dt = t0.elapsed().as_secs_f64();
    let s = tracker.stats();
    let kept: Vec<(usize, u64)> = tracker.filter(0).map(|f| f.models().iter().map(|m| m.led_correlations()).collect()).unwrap_or_default();
    println!("{path_name}: {steps} steps, {:.3} us/step wall, {} measurements, lost lock {}, LED correlations kept and rebases per model {kept:?}", dt * 1e6 / steps as f64, s.measurements, s.lost_lock);
}
