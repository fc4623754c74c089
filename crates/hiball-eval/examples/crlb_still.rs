//! Figure printer: the SCAAT filter's still noise against the information (Cramér–Rao) bound at
//! the same points.
//!
//! At each point (x, y, height) the ball stands still, upright, yaw 0 (the ball frame's axes
//! along the world's, as the built-in `stationary` path stands), in the default lab (seeded
//! installation error, bench-calibrated cameras, the shipped tracker, acquired from nothing).
//! After `SETTLE_S` the estimates' noise is their spread about their own mean (a still ball's map
//! error is a constant offset, not noise), per axis of position and of world-frame rotation.
//!
//! The filter averages its readings over some time; the bound for `T` seconds of readings falls
//! as `1/√T`, so the comparison needs the filter's averaging window. It is measured from the
//! estimates themselves: for a linear filter `h` acting on white reading noise, the variance of
//! its output is that of a plain average over `T_eff = ∫ρ(τ)dτ` (ρ the output's normalised
//! autocorrelation, integrated over both sides; `T_eff = (∫h)²/∫h²`), so an efficient filter
//! with that window has exactly the bound for `T_eff`, and the ratio `σ_filter / σ_bound(T_eff)`
//! says how far from efficient it is. `T_eff` is the integrated autocorrelation time with Sokal's
//! automatic window (lags up to 5·τ), from the estimates resampled every millisecond.
//!
//! With `MAP=exact` (the default) the lab has no installation error, so the tracker's design map
//! is exact and the estimates' noise comes from the readings alone, as the bound's does; with
//! `MAP=design` the lab's seeded installation error is in, and the selector's cycling over LEDs
//! turns the map's error into jitter far above the bound.
//!
//! The bound counts the readings the tracker's selection makes, in the lab's reading rate
//! (`hiball::bound`, `ReadingPlan::Selection`), with the lab's background light, the tracker's
//! camera model and the design optics.
//!
//! `cargo run --release -p hiball-eval --example crlb_still [DURATION_S] [SEED]` (defaults 60 s, 1)
use hiball::ball::{HiBall, TrueOptics};
use hiball::bound::{information_bound, BoundOptions};
use hiball::ceiling::Ceiling;
use hiball::motion::Trajectory;
use hiball::sim::{run_closed_loop, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;
use hiball::Result;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

const SETTLE_S: f64 = 3.0;

/// The points: the ceiling's centre, two inner points and one near the short edge, at standing
/// and crouching height.
const POINTS_XY: [[f64; 2]; 4] = [[2.79, 1.88], [1.5, 1.0], [4.0, 2.8], [0.7, 1.88]];
const HEIGHTS_M: [f64; 2] = [1.7, 1.0];

/// Integrated autocorrelation time (in samples) of `x` with Sokal's window (c = 5).
fn tau_int(x: &[f64]) -> f64 {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n as f64;
    let d: Vec<f64> = x.iter().map(|v| v - mean).collect();
    let c0 = d.iter().map(|v| v * v).sum::<f64>() / n as f64;
    if c0 <= 0.0 {
        return f64::NAN;
    }
    let mut tau = 1.0;
    for k in 1..n / 2 {
        let ck = d[..n - k].iter().zip(&d[k..]).map(|(a, b)| a * b).sum::<f64>() / n as f64;
        tau += 2.0 * ck / c0;
        if k as f64 >= 5.0 * tau {
            break;
        }
    }
    tau
}

fn variance(x: &[f64]) -> f64 {
    let m = x.iter().sum::<f64>() / x.len() as f64;
    x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (x.len() - 1) as f64
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let duration_s: f64 = args.get(1).map(|s| s.parse().expect("DURATION_S")).unwrap_or(60.0);
    let seed: u64 = args.get(2).map(|s| s.parse().expect("SEED")).unwrap_or(1);
    // MAP=exact (the default): no installation error, so the design map the tracker starts from is
    // the truth and the noise is the readings' alone (what the bound concerns); MAP=design: the
    // lab's seeded installation error, which the LRU cycling over LEDs turns into jitter.
    let exact = match std::env::var("MAP").as_deref() {
        Ok("exact") | Err(_) => true,
        Ok("design") => false,
        Ok(other) => panic!("MAP={other}: exact or design"),
    };
    let mut lab_config = if exact { LabConfig { seed, led_error_sigma_m: 0.0, ..LabConfig::default() } } else { LabConfig { seed, ..LabConfig::default() } };
    // Studies of where the excess over the bound comes from: OPTICS=ideal (no manufacturing error,
    // so the bench calibration is of ideal optics), FLOOR=m² (the filter's measurement-variance
    // floor), LED_SIGMA=m (the σ the tracker gives its starting map), SINGLE=1 (the paper's one filter instead of the multiple-model filter).
    let ideal_optics = std::env::var("OPTICS").as_deref() == Ok("ideal");
    if ideal_optics {
        lab_config.use_unit_optics = false;
    }
    let mut tracker_config = TrackerConfig { seed, ..TrackerConfig::default() };
    if let Ok(v) = std::env::var("FLOOR") {
        tracker_config.filter.measurement_variance_floor_m2 = v.parse().expect("FLOOR in m²");
    }
    if let Ok(v) = std::env::var("LED_SIGMA") {
        tracker_config.led_sigma_m = v.parse().expect("LED_SIGMA in m");
    }
    if std::env::var("SINGLE").is_ok() {
        tracker_config.multiple_model = hiball::filter::MultipleModelParams::single();
    }
    println!(
        "optics: {}; measurement-variance floor {:.3e} m²; the map's prior σ {:.3e} m (LED_SIGMA); {}",
        if ideal_optics { "ideal (OPTICS=ideal)" } else { "the unit's, manufacturing error in" },
        tracker_config.filter.measurement_variance_floor_m2,
        tracker_config.led_sigma_m,
        if tracker_config.multiple_model.noise_scales.len() == 1 { "one filter (SINGLE)" } else { "the multiple-model filter" }
    );
    let ball = HiBall::design();
    let optics = TrueOptics::ideal(&ball);
    println!("the filter's still noise against the Cramér–Rao bound: {duration_s} s per point, seed {seed}, noise after {SETTLE_S} s; ball upright, yaw 0");
    println!("LED map: {}", if exact { "exact (no installation error; MAP=exact)" } else { "the design positions, the lab's installation error (MAP=design)" });
    println!("bound: the tracker's selection at the lab's reading rate, background {:.0} nA, the tracker's camera, design optics\n", lab_config.background_a * 1e9);
    println!(
        "{:>5} {:>5} {:>4} | {:>7} {:>7} | {:>8} {:>8} | {:>8} {:>8} | {:>6} {:>6} | {:>8} {:>8} | {:>6} {:>6}",
        "x m", "y m", "z m", "bound", "lab", "bound1s", "bound1s", "filter", "filter", "T_eff", "T_eff", "bound", "bound", "ratio", "ratio"
    );
    println!(
        "{:>5} {:>5} {:>4} | {:>7} {:>7} | {:>8} {:>8} | {:>8} {:>8} | {:>6} {:>6} | {:>8} {:>8} | {:>6} {:>6}",
        "", "", "", "reads/s", "reads/s", "pos mm", "ori deg", "pos mm", "ori deg", "pos s", "ori s", "@T pos", "@T ori", "pos", "ori"
    );
    for z in HEIGHTS_M {
        for xy in POINTS_XY {
            let pose = Isometry3::from_parts(Translation3::new(xy[0], xy[1], z), UnitQuaternion::identity());
            let path = Trajectory::new(vec![0.0, duration_s + 1.0], vec![pose, pose])?;
            let mut lab = Lab::new(Ceiling::unc_default(), vec![path], lab_config.clone())?;
            let (tracker, log) = run_closed_loop(&mut lab, tracker_config.clone(), &RunOptions { duration_s, seed, ..RunOptions::default() })?;
            let camera = tracker.camera(0).expect("ball 0").clone();
            let b = information_bound(
                tracker.ceiling(),
                &ball,
                &optics,
                &camera,
                &lab_config.sensor,
                &pose,
                &BoundOptions { background_a: Some(lab_config.background_a), ..BoundOptions::default() },
            )?;
            let cov = b.covariance.expect("the bound exists under the ceiling");
            let t0 = log.t_s.first().copied().unwrap_or(0.0);
            let idx: Vec<usize> = (0..log.len()).filter(|&i| log.t_s[i] >= t0 + SETTLE_S && log.locked[i]).collect();
            let reads = idx.iter().filter(|&&i| log.kind[i] != 4).count();
            let span = log.t_s[*idx.last().expect("estimates")] - log.t_s[idx[0]];
            // Per-axis series: position, and world-frame rotation vector from the first estimate.
            let q_of = |i: usize| UnitQuaternion::from_quaternion(Quaternion::new(log.quat_xyzw[i][3], log.quat_xyzw[i][0], log.quat_xyzw[i][1], log.quat_xyzw[i][2]));
            let q_ref = q_of(idx[0]);
            let series: Vec<[f64; 6]> = idx
                .iter()
                .map(|&i| {
                    let th: Vector3<f64> = (q_of(i) * q_ref.inverse()).scaled_axis();
                    [log.position_m[i][0], log.position_m[i][1], log.position_m[i][2], th.x, th.y, th.z]
                })
                .collect();
            // Resampled every millisecond (the last estimate at or before each tick) for τ.
            let mut ticks: Vec<[f64; 6]> = Vec::new();
            let mut k = 0;
            let mut t = log.t_s[idx[0]];
            while t <= log.t_s[*idx.last().unwrap()] {
                while k + 1 < idx.len() && log.t_s[idx[k + 1]] <= t {
                    k += 1;
                }
                ticks.push(series[k]);
                t += 1e-3;
            }
            let (mut var_p, mut var_o, mut bound_p, mut bound_o) = (0.0, 0.0, 0.0, 0.0);
            let (mut tw_p, mut tw_o) = (0.0, 0.0);
            for a in 0..6 {
                let v = variance(&series.iter().map(|s| s[a]).collect::<Vec<_>>());
                let t_eff = tau_int(&ticks.iter().map(|s| s[a]).collect::<Vec<_>>()) * 1e-3;
                // The bound for T_eff seconds of readings on this axis.
                let bnd = cov[(a, a)] / t_eff;
                if a < 3 {
                    var_p += v;
                    bound_p += bnd;
                    tw_p += t_eff * v;
                } else {
                    var_o += v;
                    bound_o += bnd;
                    tw_o += t_eff * v;
                }
            }
            let (t_p, t_o) = (tw_p / var_p, tw_o / var_o);
            if std::env::var("DEBUG").is_ok() {
                for a in 0..3 {
                    let xs: Vec<f64> = series.iter().map(|s| s[a]).collect();
                    let m = xs.iter().sum::<f64>() / xs.len() as f64;
                    let mut dev: Vec<f64> = xs.iter().map(|v| (v - m).abs()).collect();
                    dev.sort_by(f64::total_cmp);
                    eprintln!("axis {a}: mean err {:.4} mm std {:.4} mm median|dev| {:.4} mm p99 {:.4} max {:.4}", (m - pose.translation.vector[a]) * 1e3, variance(&xs).sqrt() * 1e3, dev[dev.len() / 2] * 1e3, dev[dev.len() * 99 / 100] * 1e3, dev[dev.len() - 1] * 1e3);
                }
                for (j, w) in series.chunks(series.len() / 10).enumerate() {
                    let xs: Vec<f64> = w.iter().map(|s| s[0]).collect();
                    eprintln!("  chunk {j}: x mean {:.4} std {:.4}", (xs.iter().sum::<f64>() / xs.len() as f64 - pose.translation.vector[0]) * 1e3, variance(&xs).sqrt() * 1e3);
                }
            }
            println!(
                "{:5.2} {:5.2} {:4.1} | {:7.0} {:7.0} | {:8.4} {:8.5} | {:8.4} {:8.5} | {:6.3} {:6.3} | {:8.4} {:8.5} | {:6.2} {:6.2}",
                xy[0],
                xy[1],
                z,
                b.readings_per_s,
                reads as f64 / span,
                b.sigma_position_m * 1e3,
                b.sigma_orientation_rad.to_degrees(),
                var_p.sqrt() * 1e3,
                var_o.sqrt().to_degrees(),
                t_p,
                t_o,
                bound_p.sqrt() * 1e3,
                bound_o.sqrt().to_degrees(),
                var_p.sqrt() / bound_p.sqrt(),
                var_o.sqrt() / bound_o.sqrt()
            );
        }
    }
    println!("\nT_eff: the filter's averaging window per axis (integrated autocorrelation time), variance-weighted over the three axes;");
    println!("bound @T: the bound for T_eff seconds of readings per axis; ratio = filter σ / bound σ (1 = efficient for its window)");
    Ok(())
}
