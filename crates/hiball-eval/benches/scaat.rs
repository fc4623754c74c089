//! The SCAAT filter's per-measurement cost (paper §5.3–§5.4), seeded:
//!
//! - `scaat/update_15_state_autocal`: one [`ScaatFilter::update`] with autocalibration — time
//!   update to the measurement, the 15-element augmented state (pose + the LED, §5.4), the 2-D
//!   Joseph update with gating, the LED extracted back, the increment folded into the quaternion.
//! - `scaat/update_12_state`: the same without autocalibration (the LED's covariance enters `S`).
//! - `scaat/closed_loop_cycle_{stationary,walk}`: one full [`Tracker::step`] on a [`Lab`] — pose
//!   extrapolation, view and LED selection (§5.3), AGC, the pulse guard, the simulated
//!   measurement and the update (select + simulate + update). Tracker and lab are built outside
//!   the timed loop; the paths last 1,800 s so the loop never runs out of them (a 2 µs cycle uses about 600 s of lab
//!   time per benchmark).
//!
//! Compare the median with the paper's 2,000 estimates per second (0.5 ms per estimate, §6.1) and
//! with the ~100 µs per update of the SCAAT paper (Welch & Bishop 1997): the ratios are
//! `500 µs / median` and `100 µs / median` (criterion writes the median to
//! `target/criterion/scaat/<bench>/new/estimates.json`).
//!
//! Run: `cargo bench -p hiball-eval --bench scaat -- --warm-up-time 1 --measurement-time 3`
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hiball::ball::{CameraModel, HiBall, ViewId};
use hiball::ceiling::Ceiling;
use hiball::device::Hardware;
use hiball::filter::{FilterParams, LedEstimate, Observation, ScaatFilter, UpdateOutcome};
use hiball::motion::{generated_path, Room};
use hiball::sim::{start_tracker, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// A steady stream of updates: a filter at head height with a typical tracking covariance and,
/// round-robin, 64 LEDs that the upward views see from there, each observed exactly where it
/// projects, a quarter millisecond apart. The filter stays converged and in cache, as in
/// tracking; every update passes the gate.
struct UpdateStream {
    filter: ScaatFilter,
    camera: CameraModel,
    leds: Vec<LedEstimate>,
    obs: Vec<Observation>,
    half_side_m: f64,
    next: usize,
}

impl UpdateStream {
    fn new(use_autocal: bool) -> UpdateStream {
        let camera = CameraModel::pinhole(&HiBall::design());
        let pose = Isometry3::from_parts(Translation3::new(2.7, 1.9, 1.7), UnitQuaternion::from_euler_angles(0.01, -0.02, 0.3));
        let p0 = ScaatFilter::diagonal_covariance(2e-4, 0.01, 0.01f64.to_radians(), 0.01);
        let filter = ScaatFilter::new(&pose, 0.0, p0, FilterParams { use_autocal, ..FilterParams::default() }).expect("filter");
        let (mut leds, mut obs) = (Vec::new(), Vec::new());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        while leds.len() < 64 {
            let view = ViewId(rng.gen_range(0..26));
            let uv = [rng.gen_range(-1.5e-3..1.5e-3), rng.gen_range(-1.5e-3..1.5e-3)];
            let (origin, dir) = camera.ray_in_ball(view, uv);
            let led_m = pose * (origin + 1.5 * dir.into_inner());
            if led_m.z < 2.5 {
                continue; // keep LEDs a ceiling could hold: above the ball
            }
            leds.push(LedEstimate { position_m: led_m.coords, covariance_m2: Matrix3::identity() * 1e-8, updates: 0, last_used_s: 0.0, gate_rejections: 0, relearn_readings: 0 });
            obs.push(Observation { t_s: 0.0, view, uv_measured_m: uv, var_uv_m2: [3e-12, 3e-12] });
        }
        let half_side_m = 0.5 * camera.active_side_m(ViewId(0));
        UpdateStream { filter, camera, leds, obs, half_side_m, next: 0 }
    }

    fn step(&mut self) -> UpdateOutcome {
        let k = self.next;
        self.next = (k + 1) % self.leds.len();
        let obs = Observation { t_s: self.filter.time_s() + 2.5e-4, ..self.obs[k] };
        self.filter.update(black_box(&obs), &self.camera, &mut self.leds[k], self.half_side_m)
    }
}

fn bench_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("scaat");
    group.throughput(Throughput::Elements(1));
    for (name, use_autocal) in [("update_15_state_autocal", true), ("update_12_state", false)] {
        let mut stream = UpdateStream::new(use_autocal);
        for _ in 0..1000 {
            stream.step();
        }
        group.bench_function(name, |b| b.iter(|| stream.step()));
        let s = stream.filter.stats();
        assert_eq!(s.rejected(), 0, "{name}: the benchmarked updates must all be accepted: {s:?}");
        eprintln!("{name}: {} updates", s.updates);
    }
    group.finish();
}

fn bench_cycle(c: &mut Criterion) {
    let mut group = c.benchmark_group("scaat");
    group.throughput(Throughput::Elements(1));
    for path_name in ["stationary", "walk"] {
        let ceiling = Ceiling::unc_default();
        let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
        let path = generated_path(path_name, 1800.0, 1, &room).expect("built-in path");
        let mut lab = Lab::new(ceiling, vec![path], LabConfig::default()).expect("lab");
        let mut tracker = start_tracker(&lab, TrackerConfig::default(), &RunOptions::default()).expect("tracker");
        // settle the filter and the AGC before timing
        for _ in 0..4000 {
            tracker.step(&mut lab).expect("step");
        }
        group.bench_function(format!("closed_loop_cycle_{path_name}"), |b| b.iter(|| tracker.step(&mut lab).expect("step")));
        let s = tracker.stats();
        assert!(lab.now_s() < lab.duration_s(), "the path ran out: {} s of {} s", lab.now_s(), lab.duration_s());
        let kept: Vec<(usize, u64)> = tracker.filter(0).map(|f| f.models().iter().map(|m| m.led_correlations()).collect()).unwrap_or_default();
        eprintln!("{path_name}: {} measurements, lost lock {} times, {:.1} s of lab time used; LED correlations kept and rebases per model {kept:?}", s.measurements, s.lost_lock, lab.now_s());
    }
    group.finish();
}

criterion_group!(benches, bench_update, bench_cycle);
criterion_main!(benches);
