//! Spatial-index query time vs ceiling size (paper §5.3: the candidate LEDs of a view lie in a
//! bounding box on the ceiling plane). The same 0.3 m × 0.3 m box — about one view's footprint —
//! is queried on the UNC lab (3,008 LEDs) and on a synthetic 1,000,000-LED ceiling; the time
//! should not grow with the ceiling's size.
//!
//! Run: `cargo bench -p hiball-eval --bench ceiling -- --warm-up-time 1 --measurement-time 3`

use criterion::{criterion_group, criterion_main, Criterion};
use hiball::ceiling::{Ceiling, LedId};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Side of the query box, metres: a view's footprint on the ceiling (≈ 6° field of view at
/// ≈ 1–3 m).
const BOX_M: f64 = 0.3;
/// Box centres per ceiling, cycled through (seeded; centred on random LEDs so every box lies
/// on the populated part of the ceiling, as a real view's footprint does while tracking).
const N_BOXES: usize = 256;

fn boxes(ceiling: &Ceiling, seed: u64) -> Vec<([f64; 2], [f64; 2])> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..N_BOXES)
        .map(|_| {
            let led = ceiling.led(LedId(rng.gen_range(0..ceiling.len() as u32)));
            let (cx, cy) = (
                led.position_m.x + rng.gen_range(-0.1..0.1),
                led.position_m.y + rng.gen_range(-0.1..0.1),
            );
            (
                [cx - BOX_M / 2.0, cy - BOX_M / 2.0],
                [cx + BOX_M / 2.0, cy + BOX_M / 2.0],
            )
        })
        .collect()
}

fn bench_leds_in_box(c: &mut Criterion) {
    let unc = Ceiling::unc_default();
    let big = Ceiling::synthetic_grid(1_000_000, 2.95).expect("synthetic ceiling");
    let mut group = c.benchmark_group("leds_in_box_0.3m");
    for (name, ceiling) in [("unc_3008", &unc), ("synthetic_1002528", &big)] {
        assert!(name.ends_with(&ceiling.len().to_string()));
        let qs = boxes(ceiling, 7);
        let mut out = Vec::with_capacity(256);
        let mut k = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                let (lo, hi) = qs[k % N_BOXES];
                k += 1;
                ceiling.leds_in_box(black_box(lo), black_box(hi), &mut out);
                black_box(out.len())
            })
        });
        let mean = qs
            .iter()
            .map(|(lo, hi)| {
                ceiling.leds_in_box(*lo, *hi, &mut out);
                out.len()
            })
            .sum::<usize>() as f64
            / N_BOXES as f64;
        eprintln!(
            "{name}: {} LEDs, index cell {:.3} m, mean {mean:.1} LEDs per box",
            ceiling.len(),
            ceiling.index_cell_m()
        );
    }
    group.finish();
}

criterion_group!(benches, bench_leds_in_box);
criterion_main!(benches);
