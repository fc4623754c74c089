//! A quick closed-loop run printed to the terminal, for development: `cargo run --release
//! --example explore -p hiball-eval -- walk 10` (path name, seconds). The product is `hiball simulate`.

use hiball::ceiling::Ceiling;
use hiball::motion::{generated_path, Room};
use hiball::sim::{run_closed_loop, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map(|s| s.as_str()).unwrap_or("stationary");
    let dur: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path(name, dur, 1, &room).unwrap();
    let mut lab = Lab::new(ceiling, vec![path], LabConfig::default()).unwrap();
    let t = std::time::Instant::now();
    let (tracker, log) = run_closed_loop(&mut lab, TrackerConfig::default(), &RunOptions { duration_s: dur, ..Default::default() }).unwrap();
    let wall = t.elapsed().as_secs_f64();
    let n = log.len();
    let mut se = 0.0;
    let mut peak: f64 = 0.0;
    let mut kinds = [0usize; 5];
    let mut oe = 0.0;
    for i in 0..n {
        let d: f64 = (0..3).map(|k| (log.position_m[i][k] - log.true_position_m[i][k]).powi(2)).sum();
        se += d;
        peak = peak.max(d.sqrt());
        kinds[log.kind[i] as usize] += 1;
        let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(log.quat_xyzw[i][3], log.quat_xyzw[i][0], log.quat_xyzw[i][1], log.quat_xyzw[i][2]));
        let qt = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(log.true_quat_xyzw[i][3], log.true_quat_xyzw[i][0], log.true_quat_xyzw[i][1], log.true_quat_xyzw[i][2]));
        oe += q.angle_to(&qt).powi(2);
    }
    println!("{name}: {n} estimates in {dur} s sim ({:.0}/s), wall {wall:.3}s ({:.2} us/cycle)", n as f64 / dur, wall / n as f64 * 1e6);
    println!("pos rmse {:.3} mm peak {:.3} mm, orient rmse {:.4} deg", (se / n as f64).sqrt() * 1e3, peak * 1e3, (oe / n as f64).sqrt().to_degrees());
    println!("kinds updated/rejected/notseen/sat/nocand {:?}", kinds);
    println!("tracker stats {:?}", tracker.stats());
    println!("filter stats {:?}", tracker.filter_stats(0));
    let tl = lab.truth();
    let tp = tl.led_positions_m();
    let db = tracker.led_database();
    let (mut e0, mut e1, mut c) = (0.0, 0.0, 0);
    for (i, l) in db.leds().iter().enumerate() {
        if l.updates >= 50 {
            let d = lab.ceiling().leds()[i].position_m;
            e0 += (d - tp[i]).norm_squared();
            e1 += (l.position_m - tp[i].coords).norm_squared();
            c += 1;
        }
    }
    if c > 0 { println!("LEDs >=50 updates: {c}, rms err design {:.2} mm -> est {:.2} mm", (e0 / c as f64).sqrt() * 1e3, (e1 / c as f64).sqrt() * 1e3); }
}
