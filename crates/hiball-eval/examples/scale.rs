//! Scale: how many balls one core tracks at 2,000 estimates per second each, and what a
//! building-sized ceiling costs per cycle.
//!
//! - **Balls per core.** `L` labs of four balls each (a CIB serves four, §4.3; the balls walk,
//!   each its own seeded path), every lab with its own tracker, all stepped in turn on this one
//!   thread as a server for many CIBs would. The tracker's compute per estimate is the wall time
//!   less what the labs spent simulating measurements; at 2,000 estimates per second a ball
//!   takes `2000 × that` of a core's second, so one core holds `1 / (2000 × that)` balls. The
//!   tracked balls are many, so the per-ball state is out of cache as it would be.
//! - **A 1,000,000-LED ceiling** (`Ceiling::synthetic_grid`) against the UNC lab: one walking
//!   ball, the tracker's compute per estimate on each, and their ratio.
//!
//! Every tracker runs the shipped defaults (`TrackerConfig::default()`), from the privileged
//! start of the criterion benchmark (`hiball_eval::setups::closed_loop_on`).
//!
//! Run: `cargo run --release -p hiball-eval --example scale [STEPS]`
use hiball::ceiling::Ceiling;
use hiball::sim::Lab;
use hiball::tracker::Tracker;
use hiball_eval::setups::closed_loop_on;

/// Tracker microseconds per estimate over `steps` rounds of one step of every `(lab, tracker)`.
fn tracker_us_per_estimate(set: &mut [(Lab, Tracker)], steps: usize) -> (f64, f64, u64) {
    let sim_before: f64 = set.iter().map(|(l, _)| l.simulator_compute_s()).sum();
    let lost_before: u64 = set.iter().map(|(_, t)| t.stats().lost_lock).sum();
    let t0 = std::time::Instant::now();
    for _ in 0..steps {
        for (lab, tracker) in set.iter_mut() {
            tracker.step(lab).expect("step");
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    let sim: f64 = set.iter().map(|(l, _)| l.simulator_compute_s()).sum::<f64>() - sim_before;
    let lost: u64 = set.iter().map(|(_, t)| t.stats().lost_lock).sum::<u64>() - lost_before;
    let n = (steps * set.len()) as f64;
    ((wall - sim) / n * 1e6, sim / n * 1e6, lost)
}

fn main() {
    let steps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(20_000);
    println!("balls per core at 2,000 estimates/s each (tracker compute; the simulator's is excluded)");
    println!("{:>6} {:>22} {:>24} {:>12} {:>10}", "balls", "tracker µs/estimate", "simulator µs/estimate", "balls/core", "lost lock");
    for labs in [1usize, 4, 16, 32] {
        let mut set: Vec<(Lab, Tracker)> = (0..labs).map(|i| closed_loop_on(Ceiling::unc_default(), Some([2.7, 1.9]), &["walk"; 4], 1 + 4 * i as u64, 30.0, 4000)).collect();
        // Enough rounds for at least `steps` estimates in all, and at most what the paths hold.
        let rounds = (steps / labs).max(2000);
        let (us, sim_us, lost) = tracker_us_per_estimate(&mut set, rounds);
        println!("{:>6} {:>22.3} {:>24.3} {:>12.0} {:>10}", 4 * labs, us, sim_us, 1e6 / (2000.0 * us), lost);
    }
    println!();
    println!("a 1,000,000-LED ceiling against the UNC lab (one walking ball)");
    let unc = {
        let mut set = vec![closed_loop_on(Ceiling::unc_default(), None, &["walk"], 1, 30.0, 4000)];
        tracker_us_per_estimate(&mut set, steps)
    };
    let big_ceiling = Ceiling::synthetic_grid(1_000_000, Ceiling::unc_default().height_m()).expect("synthetic ceiling");
    let n_big = big_ceiling.len();
    let big = {
        let mut set = vec![closed_loop_on(big_ceiling, None, &["walk"], 1, 30.0, 4000)];
        tracker_us_per_estimate(&mut set, steps)
    };
    println!("UNC lab ({} LEDs): {:.3} µs per estimate; {} LEDs: {:.3} µs; ratio {:.3} (lost lock {} and {})", Ceiling::unc_default().len(), unc.0, n_big, big.0, big.0 / unc.0, unc.2, big.2);
}
