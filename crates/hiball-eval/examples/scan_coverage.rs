//! How often does one sweep of the acquisition scan (every `stride`-th LED, §5.5) flash an LED
//! that the central LEPD sees? For random upright-ish poses at standing height under the UNC
//! ceiling: the LEDs each central view sees (true optics), and for each of the `stride` sweep
//! offsets whether it contains one of them. `cargo run --release --example scan_coverage -p
//! hiball-eval -- [STRIDE] [HEIGHT_M]`.
use hiball::acquire::central_views;
use hiball::ball::CameraModel;
use hiball::ceiling::Ceiling;
use hiball::motion::Trajectory;
use hiball::select::{footprint_box, view_footprint_on_ceiling};
use hiball::sim::{Lab, LabConfig};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let stride: usize = a.get(1).and_then(|s| s.parse().ok()).unwrap_or(13);
    let height: f64 = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(1.7);
    let lab = Lab::new(Ceiling::unc_default(), vec![Trajectory::new(vec![0.0], vec![Isometry3::identity()]).unwrap()], LabConfig::default()).unwrap();
    let camera = CameraModel::pinhole(lab.design(0));
    let leds = lab.truth().led_positions_m();
    let (lo, hi) = lab.ceiling().bounds_xy();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let (mut poses, mut top_leds, mut sweeps_with_hit, mut sweeps_with_top_hit, mut central_leds) = (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut scratch = Vec::new();
    for _ in 0..300 {
        let (x, y) = (rng.gen_range(lo[0] + 0.5..hi[0] - 0.5), rng.gen_range(lo[1] + 0.5..hi[1] - 0.5));
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), rng.gen_range(-0.15..0.15)) * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), rng.gen_range(-0.15..0.15));
        let pose = Isometry3::from_parts(Translation3::new(x, y, height), tilt * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.gen_range(0.0..6.28)));
        let mut seen: Vec<(bool, usize)> = Vec::new();
        for view in central_views() {
            let Some(corners) = view_footprint_on_ceiling(&camera, view, &pose, lab.ceiling().height_m()) else { continue };
            let (l, h) = footprint_box(&corners, 0.05);
            scratch.clear();
            lab.ceiling().leds_in_box(l, h, &mut scratch);
            for led in &scratch {
                let p = pose.inverse_transform_point(&leds[led.0 as usize]);
                if lab.truth().optics(0).image(view, &p).is_some() {
                    seen.push((view.0 == 0, led.0 as usize));
                }
            }
        }
        if seen.iter().all(|s| !s.0) && seen.is_empty() {
            continue;
        }
        poses += 1;
        top_leds += seen.iter().filter(|s| s.0).count();
        central_leds += seen.len();
        for offset in 0..stride {
            if seen.iter().any(|s| s.1 % stride == offset) {
                sweeps_with_hit += 1;
            }
            if seen.iter().any(|s| s.0 && s.1 % stride == offset) {
                sweeps_with_top_hit += 1;
            }
        }
    }
    println!("stride {stride}, height {height} m, {poses} poses: LEDs seen by the top view {:.1}, by any central-LEPD view {:.1} per pose", top_leds as f64 / poses as f64, central_leds as f64 / poses as f64);
    println!("  share of sweeps that flash an LED the central LEPD sees: {:.2} (the top view: {:.2})", sweeps_with_hit as f64 / (poses * stride) as f64, sweeps_with_top_hit as f64 / (poses * stride) as f64);
}
