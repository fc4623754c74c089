//! Simulated measurements per second on one core: [`Lab::measure`] (the whole hardware
//! stand-in — pose from the path, true optics onto the LEPD, LED emission, dark-light-dark noise,
//! the host's interpretation, the pulse guard) for a realistic request stream, seeded.
//!
//! The stream: a ball standing at head height under the default ceiling (the built-in
//! `stationary` path, 600 s at 1 kHz, so the path lookup costs what it costs on a real path);
//! every (view, LED) pair the unit's true optics see from there, one pair per LED, in a seeded
//! random order, each with the drive the tracker's AGC would start with — read round-robin, so
//! no LED is flashed again before its duty cycle allows (§4.2). Criterion's throughput line gives
//! measurements per second.
//!
//! Run: `cargo bench -p hiball-eval --bench lab -- --warm-up-time 1 --measurement-time 3`
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hiball::ball::ViewId;
use hiball::ceiling::{Ceiling, LedId};
use hiball::device::{Hardware, MeasureRequest, Outcome};
use hiball::motion::{generated_path, Room};
use hiball::sensor::Agc;
use hiball::sim::{Lab, LabConfig};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// The lab and its request stream (module docs).
fn lab_and_requests() -> (Lab, Vec<MeasureRequest>) {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("stationary", 600.0, 1, &room).expect("built-in path");
    let lab = Lab::new(ceiling, vec![path], LabConfig::default()).expect("lab");
    let pose = lab.truth().world_from_ball(0, 0.0);
    let agc = Agc::new(lab.ceiling().len(), &lab.config().sensor);
    let mut requests = Vec::new();
    for (i, led) in lab.truth().led_positions_m().iter().enumerate() {
        let in_ball = pose.inverse_transform_point(led);
        let seen = ViewId::all().find(|v| lab.truth().optics(0).image(*v, &in_ball).is_some());
        if let Some(view) = seen {
            let drive = agc.drive_for(i, (led - pose.translation.vector).coords.norm());
            requests.push(MeasureRequest { ball: 0, view, led: LedId(i as u32), drive });
        }
    }
    requests.shuffle(&mut ChaCha8Rng::seed_from_u64(5));
    (lab, requests)
}

fn bench_lab(c: &mut Criterion) {
    let (mut lab, requests) = lab_and_requests();
    assert!(requests.len() >= 50, "only {} visible LEDs", requests.len());
    // the stream is what a tracker would ask for: nearly every reading is a sighting
    let (mut probe, _) = lab_and_requests();
    let seen = requests.iter().filter(|r| matches!(probe.measure(r).map(|m| m.outcome), Ok(Outcome::Seen { .. }))).count();
    eprintln!("request stream: {} (view, LED) pairs, {seen} seen", requests.len());

    let mut group = c.benchmark_group("lab");
    group.throughput(Throughput::Elements(1));
    let mut i = 0usize;
    group.bench_function("measure (realistic stream)", |b| {
        b.iter(|| {
            i = (i + 1) % requests.len();
            lab.measure(black_box(&requests[i])).expect("the stream respects the pulse limits")
        })
    });
    group.finish();
}

criterion_group!(benches, bench_lab);
criterion_main!(benches);
