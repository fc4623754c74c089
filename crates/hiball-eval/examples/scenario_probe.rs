//! Development probe: run a scenario with overridden tunables, print figures.
//! `cargo run --release --example scenario_probe -p hiball-eval -- NAME SEEDS [MU_P MU_O FLOOR_M2 [INIT_P_M INIT_PHI_RAD]]`
//! (SEEDS comma-separated). Environment: `MM_SCALES=1,0.1` multiple-model scales, `MM_TAU`
//! sojourn s, `CORR=N` correlated LEDs, `MAX_STD=m` lock σ bound, `NO_LOSS` never drop lock,
//! `NO_AUTOCAL`, `GEOM_MAX=m` / `GEOM_WIN=s` the geometry criterion (1e9: computed, never
//! trips), `RELOCK_RISE=f` the levelled-off relock tolerance, `UNIT_OPTICS` ideal optics,
//! `STOP_AT=s` run only that long; output: `TIMELINE=dt` samples, `WINDOWS=from,to,step`
//! per-window counts, `READINGS=from,to` every reading, `LED_NEES` the refined map's honesty,
//! `LEDS=i,j,..` those LEDs' map errors at the end, `ACQ` every acquisition's summary. Always: the geometry and filter σ while
//! locked, and how often a locked estimate is more than 2/3/4 σ off.
use hiball::sim::Scenario;
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let name = &a[1];
    let seeds: Vec<u64> = a[2].split(',').map(|s| s.parse().unwrap()).collect();
    let f = |i: usize| a.get(i).and_then(|s| s.parse::<f64>().ok());
    for seed in seeds {
        let mut s = Scenario::build(name, seed).unwrap();
        if let Some(v) = f(3) { s.tracker.filter.position_noise_m2_per_s3 = [v; 3]; }
        if let Some(v) = f(4) { s.tracker.filter.orientation_noise_rad2_per_s3 = [v; 3]; }
        if let Some(v) = f(5) { s.tracker.filter.measurement_variance_floor_m2 = v; }
        if let Some(v) = f(6) { s.run_options.initial_position_sigma_m = v; s.run_options.initial_velocity_sigma_m_per_s = 1e-4; s.run_options.initial_angular_velocity_sigma_rad_per_s = 1e-4; }
        if let Some(v) = f(7) { s.run_options.initial_orientation_sigma_rad = v; }
        if let Ok(v) = std::env::var("MM_SCALES") { s.tracker.multiple_model.noise_scales = v.split(',').map(|x| x.parse().unwrap()).collect(); }
        if let Ok(v) = std::env::var("MAX_STD") { s.tracker.lock.max_position_std_m = v.parse().unwrap(); }
        if std::env::var("NO_LOSS").is_ok() { s.tracker.lock.max_position_std_m = 10.0; s.tracker.lock.max_coast_std_m = 10.0; }
        if std::env::var("NO_AUTOCAL").is_ok() { s.tracker.filter.use_autocal = false; }
        if let Ok(v) = std::env::var("CORR") { s.tracker.filter.correlated_leds = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("MM_TAU") { s.tracker.multiple_model.mean_sojourn_s = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("GEOM_MAX") { s.tracker.lock.max_geometry_position_std_m = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("GEOM_WIN") { s.tracker.lock.geometry_window_s = v.parse().unwrap(); }
        if let Ok(v) = std::env::var("RELOCK_RISE") { s.tracker.lock.relock_max_std_rise = v.parse().unwrap(); }
        if std::env::var("UNIT_OPTICS").is_ok() { s.lab.use_unit_optics = false; }
        if name == "blackout" {
            let (a0, b0) = (s.path.pose_at(2.0), s.path.pose_at(4.0));
            let d = a0.rotation.inverse() * b0.rotation;
            println!("   blackout moved the ball {:.1} mm and turned it {:.1} deg (yaw {:+.1} deg)", (b0.translation.vector - a0.translation.vector).norm() * 1e3, d.angle().to_degrees(), (b0.rotation.euler_angles().2 - a0.rotation.euler_angles().2).to_degrees());
        }
        if let Ok(v) = std::env::var("STOP_AT") { s.run_options.duration_s = v.parse().unwrap(); }
        let r = s.run().unwrap();
        if let Ok(v) = std::env::var("LEDS") {
            // The named LEDs' map error against the truth, and their claimed sigma.
            let db = r.tracker.led_database();
            let truth = r.lab.truth().led_positions_m();
            for id in v.split(',').map(|x| x.parse::<usize>().unwrap()) {
                let l = db.get(id).unwrap();
                let d = (l.position_m - truth[id].coords) * 1e3;
                let sd: Vec<String> = (0..3).map(|k| format!("{:.2}", l.covariance_m2[(k, k)].sqrt() * 1e3)).collect();
                let nees = l.covariance_m2.try_inverse().map(|inv| (d.transpose() * 1e-6 * inv * d)[(0, 0)] ).unwrap_or(f64::NAN);
                println!("   LED {id}: updates {} err [{:+.2},{:+.2},{:+.2}] mm sd [{}] mm nees {:.1}", l.updates, d.x, d.y, d.z, sd.join(","), nees);
            }
        }
        let log = &r.log;
        {
            // Geometry σ while locked: quantiles (GEOM_MAX must be set for it to be computed).
            let mut g: Vec<f64> = (0..log.len()).filter(|&i| log.locked[i]).map(|i| log.geometry_std_m[i] * 1e3).collect();
            g.sort_by(|x, y| x.total_cmp(y));
            if !g.is_empty() {
                let q = |f: f64| g[((g.len() - 1) as f64 * f) as usize];
                println!("   geometry sigma while locked, mm: p50 {:.2} p99 {:.2} p99.9 {:.2} max {:.2}", q(0.5), q(0.99), q(0.999), q(1.0));
            }
        }
        {
            let mut g: Vec<f64> = (0..log.len()).filter(|&i| log.locked[i]).map(|i| log.position_std_m[i] * 1e3).collect();
            g.sort_by(|x, y| x.total_cmp(y));
            if !g.is_empty() {
                let q = |f: f64| g[((g.len() - 1) as f64 * f) as usize];
                let over = |x: f64| g.iter().filter(|&&v| v > x).count() as f64 / log.len() as f64;
                let lk: Vec<usize> = (0..log.len()).filter(|&i| log.locked[i]).collect();
                let fr = |k: f64| lk.iter().filter(|&&i| log.position_error_m(i) > k * log.position_std_m[i]).count() as f64 / lk.len() as f64;
                println!("   consistency while locked: share with err > 2/3/4 sigma_max {:.4}/{:.4}/{:.5} (isotropic Gaussian: 0.26/0.029/0.0011)", fr(2.0), fr(3.0), fr(4.0));
                println!("   filter sigma while locked, mm: p50 {:.2} p90 {:.2} p99 {:.2} max {:.2}; share of all estimates locked with sigma > 1.0/1.25/1.5 mm: {:.3}/{:.3}/{:.3}", q(0.5), q(0.9), q(0.99), q(1.0), over(1.0), over(1.25), over(1.5));
            }
        }
        let mut worst = (0.0, 0.0);
        let mut e_all = Vec::new();
        for i in 0..log.len() { let e = log.position_error_m(i) * 1e3; e_all.push(e); if e > worst.0 { worst = (e, log.t_s[i]); } }
        e_all.sort_by(|x, y| x.total_cmp(y));
        let med = e_all.get(e_all.len() / 2).copied().unwrap_or(f64::NAN);
        println!("{name} seed {seed}: passed {} | max err {:.2} mm at {:.2} s, median {:.2} | {} estimates | locked {:.3} | {}", r.report.passed, worst.0, worst.1, med, log.len(), r.report.metrics.locked_fraction,
            r.report.checks.iter().filter(|c| !c.passed).map(|c| format!("{}={:?}", c.what, c.value)).collect::<Vec<_>>().join("; "));
        println!("   stats {:?}", r.tracker.stats());
        println!("   relock after {:?}", r.report.relock_after_s);
        if std::env::var("ACQ").is_ok() {
            for a in r.tracker.acquisitions() { println!("   acquisition {a:?}"); }
        }
        if std::env::var("LED_NEES").is_ok() {
            // Autocalibration's honesty: NEES of the refined LEDs against the lab's truth (3 when consistent).
            let db = r.tracker.led_database();
            let truth = r.lab.truth().led_positions_m();
            let (mut n, mut nees, mut e2, mut tr) = (0usize, 0.0, 0.0, 0.0);
            for i in 0..db.len() {
                let l = db.get(i).unwrap();
                if l.updates == 0 { continue; }
                let d = l.position_m - truth[i].coords;
                if let Some(inv) = l.covariance_m2.try_inverse() { nees += (d.transpose() * inv * d)[(0, 0)]; n += 1; e2 += d.norm_squared(); tr += l.covariance_m2.trace(); }
            }
            println!("   refined LEDs {n}: mean NEES {:.2} (3 if consistent), RMS error {:.3} mm vs claimed {:.3} mm", nees / n as f64, (e2 / n as f64).sqrt() * 1e3, (tr / n as f64).sqrt() * 1e3);
        }
        if let Some(i) = (0..log.len()).filter(|&i| log.locked[i]).max_by(|&a, &b| log.position_error_m(a).total_cmp(&log.position_error_m(b))) {
            println!("   worst locked: t {:.3} err {:.2} mm std {:.2} mm geom {:.2} mm (ratio {:.2})", log.t_s[i], log.position_error_m(i) * 1e3, log.position_std_m[i] * 1e3, log.geometry_std_m[i] * 1e3, log.position_error_m(i) / log.position_std_m[i]);
        }
        if std::env::var("TIMELINE").is_ok() {
            let mut next = 0.0;
            for i in 0..log.len() {
                if log.t_s[i] >= next {
                    next = log.t_s[i] + std::env::var("TIMELINE").ok().and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.25);
                    let e: Vec<String> = (0..3).map(|k| format!("{:+.1}", (log.position_m[i][k] - log.true_position_m[i][k]) * 1e3)).collect();
                    let tq = log.true_quat_xyzw[i];
                    let truth = nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(log.true_position_m[i][0], log.true_position_m[i][1], log.true_position_m[i][2]), nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(tq[3], tq[0], tq[1], tq[2])));
                    let (vv, _, vl) = hiball::sim::visibility(&r.lab, &truth, hiball::select::SelectParams::default().usable_fraction);
                    print!("   [truth sees {vv} views {vl} LEDs]");
                    println!("   t {:6.2} locked {} err {:7.2} mm [{}] std {:6.2} mm geom {:8.2} mm true ({:.2},{:.2},{:.2}) kind {}", log.t_s[i], log.locked[i] as u8, log.position_error_m(i) * 1e3, e.join(","), log.position_std_m[i] * 1e3, log.geometry_std_m[i] * 1e3, log.true_position_m[i][0], log.true_position_m[i][1], log.true_position_m[i][2], log.kind[i]);
                }
            }
            if let Some(f) = r.tracker.filter(0) { println!("   mode probabilities at end {:?}", f.mode_probabilities()); }
        }
        if let Ok(w) = std::env::var("READINGS") {
            let parts: Vec<f64> = w.split(',').map(|x| x.parse().unwrap()).collect();
            for i in 0..log.len() {
                if log.t_s[i] >= parts[0] && log.t_s[i] < parts[1] {
                    println!("   t {:.5} L{} kind {} view {:2} led {:4} d2 {:6.2} err {:.2} mm std {:.2} mm geom {:.2} mm", log.t_s[i], log.locked[i] as u8, log.kind[i], log.view[i], log.led[i], log.innovation_mahalanobis2[i], log.position_error_m(i) * 1e3, log.position_std_m[i] * 1e3, log.geometry_std_m[i] * 1e3);
                }
            }
        }
        if let Ok(w) = std::env::var("WINDOWS") {
            let parts: Vec<f64> = w.split(',').map(|x| x.parse().unwrap()).collect();
            let (from, to, step) = (parts[0], parts[1], parts[2]);
            let mut t0 = from;
            while t0 < to {
                let idx: Vec<usize> = (0..log.len()).filter(|&i| log.t_s[i] >= t0 && log.t_s[i] < t0 + step).collect();
                let mut kinds = [0usize; 5];
                let mut leds: Vec<u32> = Vec::new();
                let mut views: Vec<u8> = Vec::new();
                for &i in &idx { kinds[log.kind[i] as usize] += 1; if log.kind[i] == 0 { leds.push(log.led[i]); views.push(log.view[i]); } }
                leds.sort_unstable(); leds.dedup(); views.sort_unstable(); views.dedup();
                if let Some(&i) = idx.last() {
                    println!("   [{t0:.2}) kinds {kinds:?} leds {} views {:?} | err {:.2} mm std {:.2} mm locked {}", leds.len(), views, log.position_error_m(i) * 1e3, log.position_std_m[i] * 1e3, log.locked[i] as u8);
                }
                t0 += step;
            }
        }
    }
}
