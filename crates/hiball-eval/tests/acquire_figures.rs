//! Figure printers of acquisition and reacquisition (paper §5.5), ignored tests that print: the
//! cold-start figure over 200 random poses, blackouts while the user moves, and what normal
//! tracking looks like to the lock monitor. Run one with
//! `cargo test --release -p hiball-eval --test acquire_figures NAME -- --ignored --nocapture`.

#[path = "../../hiball-core/tests/support/acquire_lab.rs"]
mod acquire_lab;

use hiball::acquire::AcquireParams;
use hiball::ceiling::Ceiling;
use hiball::device::Hardware;
use hiball::motion::{generated_path, Room};
use hiball::sim::{Lab, LabConfig};
use hiball::tracker::{LockParams, TrackerConfig};

use acquire_lab::*;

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
