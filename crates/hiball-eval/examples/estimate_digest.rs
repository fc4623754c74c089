//! A digest of a closed-loop run's estimates (every bit of time, pose, step kind and lock), to
//! check that a change to the loop leaves the estimates bit for bit the same:
//! `cargo run --release -p hiball-eval --example estimate_digest -- [PATH] [SECONDS] [SEED]`.
//! Prints one line per start (the perturbed true pose, and a cold start with acquisition).

use hiball::ceiling::Ceiling;
use hiball::motion::{generated_path, Room};
use hiball::sim::{run_closed_loop, Lab, LabConfig, RunLog, RunOptions};
use hiball::tracker::TrackerConfig;

fn digest(log: &RunLog) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bits: u64| {
        for b in bits.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    for i in 0..log.len() {
        eat(log.t_s[i].to_bits());
        eat(log.ball[i] as u64);
        log.position_m[i].iter().chain(&log.quat_xyzw[i]).for_each(|v| eat(v.to_bits()));
        eat(log.kind[i] as u64);
        eat(log.locked[i] as u64);
        eat(log.position_std_m[i].to_bits());
    }
    h
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args.get(1).map(String::as_str).unwrap_or("walk");
    let seconds: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    for (name, start_from_truth) in [("perturbed-truth start", true), ("cold start", false)] {
        let ceiling = Ceiling::unc_default();
        let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
        let p = generated_path(path, seconds + 0.5, seed, &room).expect("path");
        let mut lab = Lab::new(ceiling, vec![p], LabConfig { seed, ..LabConfig::default() }).expect("lab");
        let opts = RunOptions { duration_s: seconds, seed, start_from_truth, ..RunOptions::default() };
        let (_, log) = run_closed_loop(&mut lab, TrackerConfig { seed, ..TrackerConfig::default() }, &opts).expect("run");
        println!("{path} {seconds} s seed {seed}, {name}: {} estimates, {} acquisitions, digest {:016x}", log.len(), log.acquisitions.len(), digest(&log));
    }
}
