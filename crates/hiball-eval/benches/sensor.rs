//! Per-measurement cost of the measurement chain: one simulated dark-light-dark reading
//! (`simulate_reading`) and the host's interpretation of it (`interpret`), seeded.
//!
//! Run: `cargo bench -p hiball-eval --bench sensor -- --warm-up-time 1 --measurement-time 3`
use criterion::{criterion_group, criterion_main, Criterion};
use hiball::sensor::{interpret, simulate_reading, Agc, LedDrive, SensorParams, Spot};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

fn bench_sensor(c: &mut Criterion) {
    let params = SensorParams::default();
    let spots = [Spot {
        uv_m: [0.8e-3, -0.4e-3],
        current_a: 2e-7,
    }];
    let mut group = c.benchmark_group("sensor");
    for n in [1u32, 4, 8] {
        let drive = LedDrive {
            current_a: 2.0,
            integrations: n,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        group.bench_function(format!("simulate_reading_n{n}"), |b| {
            b.iter(|| simulate_reading(&params, black_box(&spots), 5e-8, &drive, &mut rng))
        });
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        group.bench_function(format!("simulate_and_interpret_n{n}"), |b| {
            b.iter(|| {
                let raw = simulate_reading(&params, black_box(&spots), 5e-8, &drive, &mut rng);
                interpret(&params, black_box(&raw))
            })
        });
    }
    // The exact sample-by-sample path (the light phase clips at full scale), 8 integrations.
    let bright = [Spot {
        uv_m: [1.9e-3, 0.0],
        current_a: 4.1e-6,
    }];
    let drive = LedDrive {
        current_a: 2.0,
        integrations: 8,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    group.bench_function("simulate_reading_clipping_n8", |b| {
        b.iter(|| simulate_reading(&params, black_box(&bright), 5e-8, &drive, &mut rng))
    });
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let raw = simulate_reading(&params, &spots, 5e-8, &drive, &mut rng);
    group.bench_function("interpret", |b| {
        b.iter(|| interpret(&params, black_box(&raw)))
    });
    let mut agc = Agc::new(3000, &params);
    group.bench_function("agc_drive_and_update", |b| {
        b.iter(|| {
            let d = agc.drive_for(black_box(17), 2.3);
            agc.update(17, 2.3, &d, 9_000.0, false);
            d
        })
    });
    group.finish();
}

criterion_group!(benches, bench_sensor);
criterion_main!(benches);
