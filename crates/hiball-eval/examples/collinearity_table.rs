//! Figure printer: SCAAT against the collinearity (multiple-constraint) method of the earlier
//! UNC system (paper §2; Welch & Bishop 1997) on the *same* readings.
//!
//! Each run is the shipped closed loop (SCAAT, from nothing, design LED map, autocalibration on)
//! on a built-in path. A sink taps every reading SCAAT's loop made, with the LED position and
//! covariance the tracker's database held when the reading was made and the reading's variance
//! plus the filter's floor (the filter's own measurement model). The readings are then cut into
//! consecutive groups of N and each group solved as one simultaneous pose
//! (`hiball::collinearity::solve_windows`, started from SCAAT's first estimate, then from the
//! previous solution). Errors against the simulator's truth after the first second: SCAAT at
//! every estimate; the batch solution at the time of its group's last reading (when it could be
//! reported) and at its group's middle (the instant it fits best).
//!
//! With `MAP=learned` (the default) each run starts from the LED map the tracker learned over a
//! 60 s walk in the same lab (other path and tracker seeds), so the map's error does not hide the
//! motion's; `MAP=design` starts from the design positions.
//!
//! `cargo run --release -p hiball-eval --example collinearity_table [DURATION_S] [SEEDS]`
//! (defaults 20 s, seeds 1-3).
use hiball::ceiling::Ceiling;
use hiball::collinearity::{solve_windows, CollinearityParams, Fix, Reading, DEFAULT_WINDOW_READINGS};
use hiball::device::Outcome;
use hiball::motion::{generated_path, Room, GENERATED_PATH_NAMES};
use hiball::session::{self, EstimateSink, Step};
use hiball::filter::LedDatabase;
use hiball::sim::{run_closed_loop, session_options, start_for_run, Lab, LabConfig, RunOptions};
use hiball::tracker::{Tracker, TrackerConfig};
use hiball::Result;
use nalgebra::{Isometry3, Matrix3, Vector3};
use std::sync::atomic::AtomicBool;

const WINDOWS: [usize; 8] = [6, 8, 12, 16, 24, 32, 48, 64];
const SETTLE_S: f64 = 1.0;
/// Length of the walk that learns the LED map the runs start from (`MAP=learned`), seconds.
const LEARN_S: f64 = 60.0;

/// Every reading of ball 0 the loop fused or rejected, as the batch solver takes it, and SCAAT's
/// estimate after each step.
#[derive(Default)]
struct Collect {
    leds: Vec<(Vector3<f64>, Matrix3<f64>)>,
    floor_m2: f64,
    readings: Vec<Reading>,
    scaat: Vec<(f64, Isometry3<f64>)>,
}

impl EstimateSink for Collect {
    fn begin(&mut self, tracker: &Tracker, _o: f64, _s: &session::SessionOptions, _n: &serde_json::Value) -> Result<()> {
        self.leds = tracker.led_database().leds().iter().map(|l| (l.position_m, l.covariance_m2)).collect();
        self.floor_m2 = tracker.config().filter.measurement_variance_floor_m2;
        Ok(())
    }
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        // Acquisition may have refined nothing, but keep the copy current for every LED it read.
        for (_, _, m) in step.acquisition {
            let i = m.request.led.0 as usize;
            if let Some(l) = step.tracker.led_database().get(i) {
                self.leds[i] = (l.position_m, l.covariance_m2);
            }
        }
        if step.estimate.ball != 0 {
            return Ok(());
        }
        if let Some((_, _, m)) = step.measurement {
            let i = m.request.led.0 as usize;
            if let Outcome::Seen { uv_m, var_uv_m2 } = m.outcome {
                // The LED as the tracker held it when the reading was made (before this step refined it).
                let (led_m, led_cov_m2) = self.leds[i];
                self.readings.push(Reading {
                    t_s: m.t_s,
                    view: m.request.view,
                    uv_measured_m: uv_m,
                    var_uv_m2: [var_uv_m2[0] + self.floor_m2, var_uv_m2[1] + self.floor_m2],
                    led_m,
                    led_cov_m2,
                });
            }
            if let Some(l) = step.tracker.led_database().get(i) {
                self.leds[i] = (l.position_m, l.covariance_m2);
            }
        }
        self.scaat.push((step.estimate.t_s, step.estimate.world_from_ball));
        Ok(())
    }
}

/// Position (m) and orientation (rad) errors.
#[derive(Default, Clone)]
struct Errors {
    p: Vec<f64>,
    o: Vec<f64>,
    speed: Vec<f64>,
}

impl Errors {
    fn push(&mut self, est: &Isometry3<f64>, truth: &Isometry3<f64>, speed: f64) {
        self.p.push((est.translation.vector - truth.translation.vector).norm());
        self.o.push(est.rotation.angle_to(&truth.rotation));
        self.speed.push(speed);
    }
    fn extend(&mut self, o: &Errors) {
        self.p.extend_from_slice(&o.p);
        self.o.extend_from_slice(&o.o);
        self.speed.extend_from_slice(&o.speed);
    }
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn p99(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() as f64 * 0.99).ceil() as usize).clamp(1, s.len()) - 1]
}

struct PathResult {
    speed: Vec<f64>,
    ang_speed: Vec<f64>,
    scaat: Errors,
    /// Per window size: (at the last reading, at the middle).
    coll: Vec<(Errors, Errors)>,
    readings_per_s: f64,
}

/// The LED map a tracker learned over a `LEARN_S` walk in the lab of `seed` (the same true LEDs;
/// another path and tracker seed).
fn learned_map(seed: u64) -> Result<LedDatabase> {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.79, 1.88], [4.9, 3.0], ceiling.height_m());
    let path = generated_path("walk", LEARN_S + 0.5, seed + 1000, &room)?;
    let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed, ..LabConfig::default() })?;
    let config = TrackerConfig { seed: seed + 1000, ..TrackerConfig::default() };
    let (tracker, _) = run_closed_loop(&mut lab, config, &RunOptions { duration_s: LEARN_S, seed: seed + 1000, ..RunOptions::default() })?;
    Ok(tracker.led_database().clone())
}

fn run(name: &str, seed: u64, duration_s: f64, learned: bool) -> Result<PathResult> {
    let map = if learned { Some(learned_map(seed)?) } else { None };
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.79, 1.88], [4.9, 3.0], ceiling.height_m());
    let path = generated_path(name, duration_s + 0.5, seed, &room)?;
    let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed, ..LabConfig::default() })?;
    let config = TrackerConfig { seed, ..TrackerConfig::default() };
    let opts = RunOptions { duration_s, seed, ..RunOptions::default() };
    let session = session_options(&lab, &opts, false);
    let mut tracker = start_for_run(&lab, config, &opts, None)?;
    if let Some(db) = map {
        tracker.set_led_database(db)?;
    }
    let mut sink = Collect::default();
    {
        let mut sinks: Vec<&mut dyn EstimateSink> = vec![&mut sink];
        session::run_scored(&mut lab, &mut tracker, &session, &mut sinks, &AtomicBool::new(false), &serde_json::Value::Null)?;
    }
    let camera = tracker.camera(0).expect("ball 0").clone();
    let truth = |t: f64| lab.truth().world_from_ball(0, t);
    let speeds = |t: f64| {
        let h = 5e-4;
        let (a, b) = (truth(t - h), truth(t + h));
        ((b.translation.vector - a.translation.vector).norm() / (2.0 * h), b.rotation.angle_to(&a.rotation) / (2.0 * h))
    };
    let mut out = PathResult { speed: Vec::new(), ang_speed: Vec::new(), scaat: Errors::default(), coll: Vec::new(), readings_per_s: 0.0 };
    let t0 = sink.scaat.first().map(|s| s.0).unwrap_or(0.0);
    for (t, est) in &sink.scaat {
        if *t < t0 + SETTLE_S {
            continue;
        }
        let (v, w) = speeds(*t);
        out.speed.push(v);
        out.ang_speed.push(w);
        out.scaat.push(est, &truth(*t), v);
    }
    let n_after = sink.readings.iter().filter(|r| r.t_s >= t0 + SETTLE_S).count();
    out.readings_per_s = n_after as f64 / (sink.scaat.last().map(|s| s.0).unwrap_or(t0) - t0 - SETTLE_S);
    // The batch method starts where SCAAT first had an estimate.
    let first = sink.readings.first().map(|r| r.t_s).unwrap_or(t0);
    let initial = sink.scaat.iter().find(|s| s.0 >= first).map(|s| s.1).unwrap_or_else(Isometry3::identity);
    for &n in &WINDOWS {
        let fixes: Vec<Fix> = solve_windows(&sink.readings, &camera, &initial, n, &CollinearityParams::default())?;
        let (mut end, mut mid) = (Errors::default(), Errors::default());
        for f in fixes.iter().filter(|f| f.t_first_s >= t0 + SETTLE_S) {
            let tm = 0.5 * (f.t_first_s + f.t_last_s);
            end.push(&f.world_from_ball, &truth(f.t_last_s), speeds(f.t_last_s).0);
            mid.push(&f.world_from_ball, &truth(tm), speeds(tm).0);
        }
        out.coll.push((end, mid));
    }
    Ok(out)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let duration_s: f64 = args.get(1).map(|s| s.parse().expect("DURATION_S")).unwrap_or(20.0);
    let seeds: u64 = args.get(2).map(|s| s.parse().expect("SEEDS")).unwrap_or(3);
    let learned = match std::env::var("MAP").as_deref() {
        Ok("design") => false,
        Ok("learned") | Err(_) => true,
        Ok(other) => panic!("MAP={other}: design or learned"),
    };
    let k_def = WINDOWS.iter().position(|&n| n == DEFAULT_WINDOW_READINGS).expect("default among the windows");
    println!("SCAAT against the collinearity method on the same readings: {duration_s} s per run, seeds 1-{seeds}, errors after {SETTLE_S} s");
    println!("LED map at the start: {}", if learned { format!("learned over a {LEARN_S} s walk in the same lab (MAP=learned)") } else { "the design positions (MAP=design)".to_string() });
    println!("collinearity N = {DEFAULT_WINDOW_READINGS} readings per solution; 'end' = against the truth at the group's last reading, 'mid' = at its middle\n");
    println!(
        "{:10} {:>7} {:>8} {:>8} | {:>13} {:>13} | {:>13} {:>13} | {:>13} {:>13} | {:>9} {:>9}",
        "path", "v m/s", "w deg/s", "reads/s", "SCAAT mm", "SCAAT deg", "coll end mm", "coll end deg", "coll mid mm", "coll mid deg", "end/SCAAT", "mid/SCAAT"
    );
    println!("{:10} {:>7} {:>8} {:>8} | {:>13} {:>13} | {:>13} {:>13} | {:>13} {:>13} | {:>9} {:>9}", "", "mean", "mean", "", "RMS / p99", "RMS / p99", "RMS / p99", "RMS / p99", "RMS / p99", "RMS / p99", "pos RMS", "pos RMS");
    let mut by_n: Vec<(String, Vec<(f64, f64, f64, f64)>)> = Vec::new();
    let mut pooled_scaat = Errors::default();
    let mut pooled_end = Errors::default();
    let mut pooled_mid = Errors::default();
    for name in GENERATED_PATH_NAMES {
        let mut speed = Vec::new();
        let mut ang = Vec::new();
        let mut scaat = Errors::default();
        let mut coll = vec![(Errors::default(), Errors::default()); WINDOWS.len()];
        let mut rate = 0.0;
        for seed in 1..=seeds {
            let r = run(name, seed, duration_s, learned)?;
            speed.extend(r.speed);
            ang.extend(r.ang_speed);
            scaat.extend(&r.scaat);
            for (k, (e, m)) in r.coll.iter().enumerate() {
                coll[k].0.extend(e);
                coll[k].1.extend(m);
            }
            rate += r.readings_per_s / seeds as f64;
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let (e, m) = &coll[k_def];
        let f = |x: &Errors| (rms(&x.p) * 1e3, p99(&x.p) * 1e3, rms(&x.o).to_degrees(), p99(&x.o).to_degrees());
        let (sp, sp99, so, so99) = f(&scaat);
        let (ep, ep99, eo, eo99) = f(e);
        let (mp, mp99, mo, mo99) = f(m);
        println!(
            "{name:10} {:7.3} {:8.1} {:8.0} | {sp:6.3} {sp99:6.3} {so:6.4} {so99:6.4} | {ep:6.3} {ep99:6.3} {eo:6.4} {eo99:6.4} | {mp:6.3} {mp99:6.3} {mo:6.4} {mo99:6.4} | {:9.2} {:9.2}",
            mean(&speed),
            mean(&ang).to_degrees(),
            rate,
            ep / sp,
            mp / sp
        );
        by_n.push((name.to_string(), coll.iter().map(|(e, m)| (rms(&e.p) * 1e3, rms(&m.p) * 1e3, rms(&e.o).to_degrees(), rms(&m.o).to_degrees())).collect()));
        pooled_scaat.extend(&scaat);
        pooled_end.extend(e);
        pooled_mid.extend(m);
        by_n.last_mut().unwrap().1.push((rms(&scaat.p) * 1e3, 0.0, rms(&scaat.o).to_degrees(), 0.0));
    }
    println!("\nposition RMS mm (end / mid) and orientation RMS deg (end) of the collinearity method against N; SCAAT last");
    print!("{:10}", "path");
    for n in WINDOWS {
        print!(" {:>19}", format!("N={n}"));
    }
    println!(" {:>19}", "SCAAT");
    for (name, row) in &by_n {
        print!("{name:10}");
        for (k, (e, m, eo, _)) in row.iter().enumerate() {
            if k < WINDOWS.len() {
                print!(" {:>19}", format!("{e:.3}/{m:.3} {eo:.4}"));
            } else {
                print!(" {:>19}", format!("{e:.3} {eo:.4}"));
            }
        }
        println!();
    }
    println!("\nposition RMS mm against the true speed at the estimate (all paths pooled; collinearity N = {DEFAULT_WINDOW_READINGS})");
    println!("{:>14} {:>8} {:>10} {:>8} {:>10} {:>10} {:>9}", "speed m/s", "SCAAT n", "SCAAT mm", "coll n", "end mm", "mid mm", "end/SCAAT");
    let edges = [0.0, 0.01, 0.1, 0.3, 0.6, 1.0, 1.5, f64::INFINITY];
    for w in edges.windows(2) {
        let sel = |x: &Errors| -> Vec<f64> { x.p.iter().zip(&x.speed).filter(|(_, &s)| s >= w[0] && s < w[1]).map(|(&p, _)| p).collect() };
        let (s, e, m) = (sel(&pooled_scaat), sel(&pooled_end), sel(&pooled_mid));
        if s.is_empty() && e.is_empty() {
            continue;
        }
        println!(
            "{:>14} {:8} {:10.3} {:8} {:10.3} {:10.3} {:9.2}",
            format!("{:.2}-{:.2}", w[0], w[1]),
            s.len(),
            rms(&s) * 1e3,
            e.len(),
            rms(&e) * 1e3,
            rms(&m) * 1e3,
            rms(&e) / rms(&s)
        );
    }
    Ok(())
}
