//! How well can a ball that sees only a few LEDs know its pose? For development of the
//! `table-edge` scenario: `cargo run --release --example few_led_geometry -p
//! hiball-eval -- [seed]`.
//!
//! For candidate still poses it lists the (view, LED) pairs the selection could use (as
//! `sim::visibility`), linearises the pinhole projection in the pose (position, body-frame
//! rotation) and in each LED's position, and prints two figures of a long batch solution:
//! the pose error an LED map off by N(0, 0.5 mm) per axis leaves (it does not average away),
//! and the error 1 s of readings at 18 µm per axis (the filter's floor) leaves, each LED read
//! at the 1:50 duty's ≈ 100 Hz.

use hiball::ball::{CameraModel, ViewId};
use hiball::ceiling::Ceiling;
use hiball::motion::Trajectory;
use hiball::select::SelectParams;
use hiball::sim::{usable_pairs, Lab, LabConfig};
use nalgebra::{DMatrix, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// (view, LED index) pairs usable from `pose` (the scenarios' own count, [`usable_pairs`]).
fn pairs(lab: &Lab, camera: &CameraModel, pose: &Isometry3<f64>, usable: f64) -> Vec<(ViewId, usize)> {
    usable_pairs(lab, camera, pose, usable)
}

fn project(camera: &CameraModel, view: ViewId, pose: &Isometry3<f64>, led: &Point3<f64>) -> [f64; 2] {
    camera.project(view, &pose.inverse_transform_point(led)).unwrap_or([f64::NAN; 2])
}

/// (H: 2n×6 wrt [p, φ_body], G: 2n×3n wrt LED positions), numerically.
fn jacobians(camera: &CameraModel, pose: &Isometry3<f64>, leds: &[Point3<f64>], pairs: &[(ViewId, usize)], ids: &[usize]) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = pairs.len();
    let mut h = DMatrix::zeros(2 * n, 6);
    let mut g = DMatrix::zeros(2 * n, 3 * ids.len());
    let e = 1e-6;
    for (r, &(view, led)) in pairs.iter().enumerate() {
        let base = project(camera, view, pose, &leds[led]);
        for k in 0..6 {
            let mut d = Vector3::zeros();
            d[k % 3] = e;
            let moved = if k < 3 {
                Isometry3::from_parts(Translation3::from(pose.translation.vector + d), pose.rotation)
            } else {
                Isometry3::from_parts(pose.translation, pose.rotation * UnitQuaternion::from_scaled_axis(d))
            };
            let uv = project(camera, view, &moved, &leds[led]);
            h[(2 * r, k)] = (uv[0] - base[0]) / e;
            h[(2 * r + 1, k)] = (uv[1] - base[1]) / e;
        }
        let col = ids.iter().position(|&i| i == led).unwrap();
        for k in 0..3 {
            let mut p = leds[led];
            p[k] += e;
            let uv = project(camera, view, pose, &p);
            g[(2 * r, 3 * col + k)] = (uv[0] - base[0]) / e;
            g[(2 * r + 1, 3 * col + k)] = (uv[1] - base[1]) / e;
        }
    }
    (h, g)
}

fn report(label: &str, lab: &Lab, camera: &CameraModel, pose: &Isometry3<f64>) {
    let usable = SelectParams::default().usable_fraction;
    let pr = pairs(lab, camera, pose, usable);
    let mut ids: Vec<usize> = pr.iter().map(|p| p.1).collect();
    ids.sort_unstable();
    ids.dedup();
    let views = {
        let mut v: Vec<u8> = pr.iter().map(|p| p.0 .0).collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    let leds = lab.truth().led_positions_m();
    let dist: f64 = ids.iter().map(|&i| (leds[i] - pose.translation.vector).coords.norm()).sum::<f64>() / ids.len().max(1) as f64;
    if pr.len() < 3 {
        println!("{label}: {} pairs — too few", pr.len());
        return;
    }
    let (h, g) = jacobians(camera, pose, leds, &pr, &ids);
    let info = h.transpose() * &h;
    let Some(inv) = info.clone().try_inverse() else {
        println!("{label}: singular");
        return;
    };
    let svd = info.clone().svd(false, false);
    let cond = svd.singular_values.max() / svd.singular_values.min();
    // Bias: δx = (HᵀH)⁻¹Hᵀ G δL, δL ~ N(0, σ²I) (equal weights: every pair read equally often).
    let sigma_led = 0.5e-3;
    let a = &inv * h.transpose() * &g;
    let cov_bias = &a * a.transpose() * (sigma_led * sigma_led);
    let pos_bias_mm = (cov_bias[(0, 0)] + cov_bias[(1, 1)] + cov_bias[(2, 2)]).sqrt() * 1e3;
    let rot_bias_deg = (cov_bias[(3, 3)] + cov_bias[(4, 4)] + cov_bias[(5, 5)]).sqrt().to_degrees();
    // Noise: each pair read rate_hz / (pairs of that LED) per second for 1 s at 18 µm.
    let per_led_hz = 100.0;
    let mut w = 0.0;
    for &(_, led) in &pr {
        let share = pr.iter().filter(|p| p.1 == led).count() as f64;
        w += per_led_hz / share;
    }
    let reads_per_pair = w / pr.len() as f64;
    let cov_noise = &inv * (18e-6f64.powi(2) / reads_per_pair);
    let pos_noise_mm = (cov_noise[(0, 0)] + cov_noise[(1, 1)] + cov_noise[(2, 2)]).sqrt() * 1e3;
    println!(
        "{label}: {views} views, {} LEDs, {} pairs, mean range {dist:.2} m, cond {cond:.1e}; LED-map bias pos {pos_bias_mm:.2} mm rot {rot_bias_deg:.3} deg; 1 s noise pos {pos_noise_mm:.3} mm",
        ids.len(),
        pr.len()
    );
}

fn main() {
    let seed: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let probe = Trajectory::new(vec![0.0], vec![Isometry3::identity()]).unwrap();
    let lab = Lab::new(Ceiling::unc_default(), vec![probe], LabConfig { seed, ..LabConfig::default() }).unwrap();
    let camera = CameraModel::pinhole(lab.design(0));
    let (spot, v, l) = hiball::sim::table_edge_spot(&LabConfig { seed, ..LabConfig::default() }).unwrap();
    println!("ceiling bounds {:?}", lab.ceiling().bounds_xy());
    report(&format!("current table-edge spot {:?} ({v} views {l} LEDs)", spot.translation.vector.as_slice()), &lab, &camera, &spot);
    if let Ok(sc) = hiball::sim::Scenario::build("table-edge", seed) {
        for t in [1.0, 1.5, 2.0, 2.2, 2.3, 2.4, 2.5, 2.6, 2.8, 3.0] {
            report(&format!("table-edge path at {t} s"), &lab, &camera, &sc.path.pose_at(t));
        }
    }
    report("standing 1.7 m room centre", &lab, &camera, &Isometry3::translation(2.79, 1.88, 1.7));
    report("crawl 0.3 m room centre", &lab, &camera, &Isometry3::translation(2.79, 1.88, 0.3));
    // Lying on its side on a table near and beyond the edges: top lens horizontal toward each
    // of 8 azimuths, then rolled about it to each of 12 angles; every spot with 3-4 LEDs.
    let (lo, hi) = lab.ceiling().bounds_xy();
    let mut found: Vec<(f64, String, Isometry3<f64>)> = Vec::new();
    let step = 0.25;
    let (nx, ny) = (((hi[0] - lo[0] + 3.0) / step) as usize, ((hi[1] - lo[1] + 3.0) / step) as usize);
    for iy in 0..=ny {
        for ix in 0..=nx {
            let (x, y) = (lo[0] - 1.5 + ix as f64 * step, lo[1] - 1.5 + iy as f64 * step);
            for az in 0..8 {
                for roll in 0..12 {
                    let a = az as f64 * std::f64::consts::FRAC_PI_4;
                    let r = roll as f64 * std::f64::consts::PI / 6.0;
                    // ball z (top lens) → horizontal direction a; roll about it.
                    let tilt = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
                    let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a) * tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), r);
                    let pose = Isometry3::from_parts(Translation3::new(x, y, 0.75), rot);
                    let pr = pairs(&lab, &camera, &pose, SelectParams::default().usable_fraction);
                    let mut ids: Vec<usize> = pr.iter().map(|p| p.1).collect();
                    ids.sort_unstable();
                    ids.dedup();
                    if (3..=4).contains(&ids.len()) {
                        found.push((0.0, format!("side ({x:.2},{y:.2}) az {} roll {}", az * 45, roll * 30), pose));
                    }
                }
            }
        }
    }
    println!("{} lying-on-side spots with 3-4 LEDs; every 40th:", found.len());
    for (i, (_, label, pose)) in found.iter().enumerate() {
        if i % 40 == 0 {
            report(label, &lab, &camera, pose);
        }
    }
}
