//! Figure printer: run scenarios over seeds and print one line per run — passed or not, the
//! largest locked error, the first lock, the relock after each time the LEDs came back (for
//! `walk-in`: the time to lock after each entry into the LEDs' reach) and any failed check.
//! `cargo run --release -p hiball-eval --example scenario_seeds -- NAMES FROM-TO`
//! (NAMES comma-separated scenario names or `all`; e.g. `walk-in 1-20`). Environment: `DETAIL`
//! prints every check, the locked estimates over 5 mm off and every acquisition; `ACQ_MAX_S=s`
//! overrides `AcquireParams::max_duration_s`.
use hiball::sim::{scenario_names, Scenario};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: scenario_seeds NAMES FROM-TO   (e.g. walk-in 1-20, or all 1-5)");
        std::process::exit(2);
    }
    let names: Vec<String> = if args[1] == "all" { scenario_names().iter().map(|s| s.to_string()).collect() } else { args[1].split(',').map(str::to_string).collect() };
    let (from, to) = args[2].split_once('-').map(|(a, b)| (a.parse::<u64>().expect("FROM"), b.parse::<u64>().expect("TO"))).expect("FROM-TO");
    for name in &names {
        let mut failed = 0;
        let mut relocks: Vec<f64> = Vec::new();
        for seed in from..=to {
            let mut scenario = Scenario::build(name, seed).expect("scenario");
            if let Some(v) = std::env::var("ACQ_MAX_S").ok().and_then(|v| v.parse().ok()) {
                scenario.run_options.acquire.max_duration_s = v;
            }
            let run = scenario.run().expect("scenario");
            let r = &run.report;
            let first = r.checks.iter().find(|c| c.what.starts_with("first lock after")).and_then(|c| c.value);
            let fails: Vec<String> = r.checks.iter().filter(|c| !c.passed).map(|c| format!("{}: {:?}", c.what, c.value)).collect();
            let back: Vec<String> = r.relock_after_s.iter().map(|x| x.map_or("never".to_string(), |v| format!("{v:.3}"))).collect();
            relocks.extend(r.relock_after_s.iter().flatten());
            println!(
                "{name:10} seed {seed:2}: {} max locked error {:.2} mm, first lock {}, back in lock after [{}] s, acquisitions {} {}",
                if r.passed { "pass" } else { "FAIL" },
                r.metrics.max_error_while_locked_mm.unwrap_or(0.0),
                first.map_or("-".to_string(), |v| format!("{v:.3} s")),
                back.join(", "),
                r.metrics.acquisitions,

                fails.join("; ")
            );
            if !r.passed {
                failed += 1;
            }
            if std::env::var("DETAIL").is_ok() {
                for c in &r.checks {
                    println!("   [{}] {}: {:?}", if c.passed { "pass" } else { "FAIL" }, c.what, c.value);
                }
                // Locked estimates more than 5 mm off, grouped into runs 50 ms apart.
                let log = &run.log;
                let mut last = f64::NEG_INFINITY;
                for i in 0..log.len() {
                    let e = log.position_error_m(i) * 1e3;
                    if log.locked[i] && e > 5.0 {
                        if log.t_s[i] - last > 0.05 {
                            println!("   {:.3} s: {e:.2} mm off, true {:?}, sigma {:.2} mm, geometry sigma {:.2} mm", log.t_s[i], log.true_position_m[i].map(|v| (v * 100.0).round() / 100.0), log.position_std_m[i] * 1e3, log.geometry_std_m[i] * 1e3);
                        }
                        last = log.t_s[i];
                    }
                }
                for a in &log.acquisitions {
                    println!("   acquisition {:.3}-{:.3} s locked {} hits {} local {}", a.started_s, a.ended_s, a.locked, a.hits, a.local);
                }
            }
        }
        relocks.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| relocks.get(((relocks.len().max(1) - 1) as f64 * f).round() as usize).copied().unwrap_or(f64::NAN);
        println!("{name}: {} of {} pass; back in lock after the LEDs came back: n {}, median {:.3} s, p90 {:.3} s, max {:.3} s", (to - from + 1) as usize - failed, to - from + 1, relocks.len(), q(0.5), q(0.9), q(1.0));
    }
}
