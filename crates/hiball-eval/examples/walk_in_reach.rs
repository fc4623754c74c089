//! Development probe: how many views of the `walk-in` ball see LEDs along its path (every 0.25 s).
//! `cargo run --release -p hiball-eval --example walk_in_reach -- SEED`
fn main() {
    if std::env::args().nth(1).as_deref() == Some("beyond") {
        beyond();
        return;
    }
    let seed: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1);
    let s = hiball::sim::Scenario::build("walk-in", seed).unwrap();
    let lab = hiball::sim::Lab::new(hiball::ceiling::Ceiling::unc_default(), vec![s.path.clone()], s.lab.clone()).unwrap();
    println!("entries {:?}, out of reach {:?}", s.light_back_s, s.out_of_reach_s);
    for k in 0..=(s.duration_s * 4.0) as usize {
        let t = k as f64 * 0.25;
        let p = s.path.pose_at(t);
        let (v, c, n) = hiball::sim::visibility(&lab, &p, 1.0);
        println!("{t:5.2} s y {:+.2} m: {v} views ({c} central) see {n} LEDs", p.translation.vector.y);
    }
}

/// Views seeing LEDs from a standing ball `d` metres beyond the footprint's low-y edge, facing
/// in (+y) and out (-y).
#[allow(dead_code)]
pub fn beyond() {
    let lab = hiball::sim::Lab::new(hiball::ceiling::Ceiling::unc_default(), vec![hiball::motion::Trajectory::new(vec![0.0], vec![nalgebra::Isometry3::identity()]).unwrap()], hiball::sim::LabConfig::default()).unwrap();
    let lo = lab.ceiling().bounds_xy().0;
    for d in [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0] {
        for yaw in [90f64, -90.0] {
            let p = nalgebra::Isometry3::from_parts(nalgebra::Translation3::new(2.8, lo[1] - d, 1.7), nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw.to_radians()));
            let (v, c, n) = hiball::sim::visibility(&lab, &p, 1.0);
            println!("{d} m out, yaw {yaw}: {v} views ({c} central) see {n} LEDs");
        }
    }
}
