//! Is the filter's covariance honest when hands leave one lens in view? For each
//! trial, the `blackout` scenario's standing, swaying path (seed = trial), but instead of the
//! blackout every lens except one is blocked from 2.0 s to 2.3 s. Prints the mean position NEES
//! `eᵀ P⁻¹ e` (3 when the covariance is honest) of the combined estimate at lags after the
//! hands come, over all trials, and the share of estimates more than 5 mm off.
//! `cargo run --release --example few_view_consistency -p hiball-eval -- TRIALS [MAP_SIGMA_M]`.
//! Environment: `CORR=N`, `NO_AUTOCAL`, `MM_SCALES=1,0.1`.
use hiball::ceiling::Ceiling;
use hiball::filter::LedDatabase;
use hiball::sim::{Lab, Occlusion, Scenario};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let trials: u64 = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let map_sigma: f64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.5e-3);
    let lags_s = [0.0, 0.01, 0.02, 0.04, 0.08, 0.15, 0.29];
    let mut sums = vec![(0.0f64, 0usize, 0usize); lags_s.len()];
    let mut whole = (0.0f64, 0usize);
    let mut all: Vec<f64> = Vec::new();
    let mut eig_locked: Vec<(f64, f64)> = Vec::new();
    let mut per_trial: Vec<(u64, f64)> = Vec::new();
    for trial in 1..=trials {
        let mut s = Scenario::build("blackout", trial).unwrap();
        if let Ok(v) = std::env::var("MM_SCALES") { s.tracker.multiple_model.noise_scales = v.split(',').map(|x| x.parse().unwrap()).collect(); }
        if let Ok(v) = std::env::var("CORR") { s.tracker.filter.correlated_leds = v.parse().unwrap(); }
        if std::env::var("NO_AUTOCAL").is_ok() { s.tracker.filter.use_autocal = false; }
        let scenario = std::env::var("SCENARIO").ok();
        let (t_from, t_to) = if let Some(name) = &scenario {
            s = Scenario::build(name, trial).unwrap();
            if let Ok(v) = std::env::var("MM_SCALES") { s.tracker.multiple_model.noise_scales = v.split(',').map(|x| x.parse().unwrap()).collect(); }
            if let Ok(v) = std::env::var("CORR") { s.tracker.filter.correlated_leds = v.parse().unwrap(); }
            if std::env::var("NO_AUTOCAL").is_ok() { s.tracker.filter.use_autocal = false; }
            (0.0, s.duration_s)
        } else {
            let keep = (trial % 6) as u8;
            s.faults.occlusions = vec![Occlusion { from_s: 2.0, to_s: 2.3, lenses: (0..6u8).filter(|&l| l != keep).collect(), ball: None }];
            (2.0, 2.3)
        };
        let mut lab = Lab::new(Ceiling::unc_default(), vec![s.path.clone()], s.lab.clone()).unwrap();
        lab.set_faults(s.faults.clone()).unwrap();
        let truth_leds = lab.truth().led_positions_m().to_vec();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(trial ^ 0xCA11_B4A7);
        let normal = Normal::new(0.0, map_sigma.max(1e-12)).unwrap();
        let map: Vec<nalgebra::Point3<f64>> = truth_leds.iter().map(|p| p + Vector3::new(normal.sample(&mut rng), normal.sample(&mut rng), normal.sample(&mut rng))).collect();
        let db = LedDatabase::from_design(&map, 0.5e-3).unwrap();
        let mut tracker = hiball::sim::start_for_run(&lab, s.tracker.clone(), &s.run_options, None).unwrap();
        tracker.set_led_database(db).unwrap();
        let mut next = 0usize;
        let mut worst_locked = (0.0f64, 0.0f64, 0.0f64);
        loop {
            if tracker.needs_acquisition(0) {
                tracker.acquire(&mut lab, 0, &s.run_options.acquire).unwrap();
            }
            let e = tracker.step(&mut lab).unwrap();
            if e.t_s > t_to {
                break;
            }
            if e.t_s < t_from {
                continue;
            }
            let truth = lab.truth().world_from_ball(0, e.t_s);
            let err = e.world_from_ball.translation.vector - truth.translation.vector;
            let p = tracker.filter(0).unwrap().covariance().fixed_view::<3, 3>(0, 0).into_owned();
            let Some(inv) = p.try_inverse() else { continue };
            let nees = (err.transpose() * inv * err)[(0, 0)];
            let eig = p.symmetric_eigenvalues().max().sqrt();
            if e.locked { eig_locked.push((eig, err.norm())); }
            if e.locked && err.norm() > worst_locked.0 { worst_locked = (err.norm(), nees, e.t_s); }
            if scenario.is_some() && !e.locked { continue; }
            all.push(nees);
            if per_trial.last().map(|x| x.0) != Some(trial) { per_trial.push((trial, 0.0)); }
            let last = per_trial.last_mut().unwrap(); last.1 = last.1.max(nees);
            whole.0 += nees;
            whole.1 += 1;
            while scenario.is_none() && next < lags_s.len() && e.t_s >= 2.0 + lags_s[next] {
                sums[next].0 += nees;
                sums[next].1 += 1;
                if err.norm() > 5e-3 {
                    sums[next].2 += 1;
                }
                next += 1;
            }
        }
        if scenario.is_some() {
            println!("  trial {trial}: worst locked {:.2} mm at {:.3} s, its NEES {:.1}", worst_locked.0 * 1e3, worst_locked.2, worst_locked.1);
        }
    }
    println!("map error {:.2} mm per axis, {trials} trials, one lens left from 2.0 s to 2.3 s", map_sigma * 1e3);
    for (lag, (s, n, over)) in lags_s.iter().zip(&sums) {
        println!("  {:5.0} ms after: mean NEES {:6.2} (n {n}), > 5 mm {over}", lag * 1e3, s / *n as f64);
    }
    let share = |x: f64| all.iter().filter(|&&v| v > x).count() as f64 / all.len() as f64;
    println!("  share of NEES > 7.8 / 11.3 / 16.3 (chi2(3): 0.05 / 0.01 / 0.001): {:.4} / {:.4} / {:.4}", share(7.81), share(11.34), share(16.27));
    println!("  largest NEES per trial: {:?}", per_trial.iter().map(|(t, v)| format!("{t}:{v:.0}")).collect::<Vec<_>>().join(" "));
    eig_locked.sort_by(|a, b| a.0.total_cmp(&b.0));
    if !eig_locked.is_empty() {
        let q = |f: f64| eig_locked[((eig_locked.len() - 1) as f64 * f) as usize].0 * 1e3;
        println!("  largest-eigenvalue sigma while locked, mm: p50 {:.2} p90 {:.2} p95 {:.2} p99 {:.2} max {:.2}", q(0.5), q(0.9), q(0.95), q(0.99), q(1.0));
        for b in [1.5e-3, 1.75e-3, 2.0e-3, 2.25e-3, 2.5e-3] {
            let over = eig_locked.iter().filter(|x| x.0 > b).count() as f64 / eig_locked.len() as f64;
            let worst = eig_locked.iter().filter(|x| x.0 <= b).map(|x| x.1).fold(0.0, f64::max);
            println!("    bound {:.2} mm: share of locked above {:.3}, worst error below {:.2} mm", b * 1e3, over, worst * 1e3);
        }
    }
    println!("  whole occlusion: mean NEES {:.2} over {} estimates", whole.0 / whole.1 as f64, whole.1);
}
