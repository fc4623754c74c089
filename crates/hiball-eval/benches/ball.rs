//! Benchmarks of the ball module's per-measurement paths: the true optics' `image` (what the
//! simulator calls for every LED and view) and the camera model's `ideal_from_measured` and
//! `project` (what the tracker calls per measurement). Seeded inputs.
//!
//! Run: `cargo bench -p hiball-eval --bench ball -- --warm-up-time 1 --measurement-time 3`
use criterion::{criterion_group, criterion_main, Criterion};
use hiball::ball::{CameraModel, HiBall, TrueOptics, ViewId};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// 1,024 (view, LED) pairs, each LED inside its view's field (so `image` does the full work).
fn seen_inputs(ball: &HiBall, optics: &TrueOptics) -> Vec<(ViewId, Point3<f64>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut out = Vec::new();
    while out.len() < 1024 {
        let v = ViewId(rng.gen_range(0..26));
        let (lens, _) = ball.lens_and_lepd(v);
        let axis = ball.view_axis_in_ball(v).into_inner();
        let jitter = nalgebra::Vector3::new(rng.gen_range(-0.03..0.03), rng.gen_range(-0.03..0.03), rng.gen_range(-0.03..0.03));
        let p = lens.centre_in_ball + (axis + jitter) * rng.gen_range(1.0..4.0);
        if optics.image(v, &p).is_some() {
            out.push((v, p));
        }
    }
    out
}

fn bench_ball(c: &mut Criterion) {
    let ball = HiBall::design();
    let optics = TrueOptics::unit(&ball, &mut ChaCha8Rng::seed_from_u64(7));
    let model = CameraModel::from_true_optics(&optics, &ball).expect("fit");
    let inputs = seen_inputs(&ball, &optics);
    let measured: Vec<(ViewId, [f64; 2])> =
        inputs.iter().map(|(v, p)| (*v, optics.image(*v, p).map(|i| i.uv_m).unwrap_or([0.0; 2]))).collect();
    let mut i = 0usize;
    c.bench_function("TrueOptics::image (seen)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let (v, p) = &inputs[i];
            black_box(optics.image(black_box(*v), black_box(p)))
        })
    });
    let mut i = 0usize;
    c.bench_function("TrueOptics::image (all 26 views, one LED)", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let p = &inputs[i].1;
            let mut n = 0;
            for v in ViewId::all() {
                n += optics.image(v, black_box(p)).is_some() as u32;
            }
            black_box(n)
        })
    });
    let mut i = 0usize;
    c.bench_function("TrueOptics::images_on_lepd", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let (v, p) = &inputs[i];
            black_box(optics.images_on_lepd(ball.view(*v).lepd, black_box(p)))
        })
    });
    let mut i = 0usize;
    c.bench_function("CameraModel::ideal_from_measured", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let (v, uv) = measured[i];
            black_box(model.ideal_from_measured(black_box(v), black_box(uv)))
        })
    });
    let mut i = 0usize;
    c.bench_function("CameraModel::project", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let (v, p) = &inputs[i];
            black_box(model.project(black_box(*v), black_box(p)))
        })
    });
}

criterion_group!(benches, bench_ball);
criterion_main!(benches);
