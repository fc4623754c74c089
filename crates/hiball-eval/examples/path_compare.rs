//! Development probe: position / orientation RMSE (after 1 s) of the closed loop on the built-in
//! paths, seeds 1-3, 20 s, from the design LED map, with tunables from the environment
//! (`CORR` = correlated_leds, `MM` = multiple-model scales, `MAX_STD` = lock σ limit).
//! `cargo run --release --example path_compare -p hiball-eval`
use hiball::ceiling::Ceiling;
use hiball::motion::{generated_path, Room};
use hiball::sim::{run_closed_loop, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;
use nalgebra::{Quaternion, UnitQuaternion};
fn main() {
    let dur = 20.0;
    for name in ["stationary", "slow", "walk", "vigorous"] {
        let (mut sp, mut so, mut locked, mut us) = (0.0, 0.0, 0.0, 0.0);
        for seed in 1..=3u64 {
            let ceiling = Ceiling::unc_default();
            let room = Room::centred([2.79, 1.88], [4.9, 3.0], ceiling.height_m());
            let path = generated_path(name, dur + 0.5, seed, &room).unwrap();
            let mut lab = Lab::new(ceiling, vec![path], LabConfig { seed, ..LabConfig::default() }).unwrap();
            let mut config = TrackerConfig { seed, ..TrackerConfig::default() };
            if let Ok(v) = std::env::var("CORR") { config.filter.correlated_leds = v.parse().unwrap(); }
            if let Ok(v) = std::env::var("MM") { config.multiple_model.noise_scales = v.split(',').map(|x| x.parse().unwrap()).collect(); }
            if let Ok(v) = std::env::var("MAX_STD") { config.lock.max_position_std_m = v.parse().unwrap(); }
            let t0 = std::time::Instant::now();
            let (_, log) = run_closed_loop(&mut lab, config, &RunOptions { duration_s: dur, seed, ..RunOptions::default() }).unwrap();
            us += t0.elapsed().as_secs_f64() / log.len() as f64 * 1e6;
            let (mut ep, mut eo, mut n, mut l) = (0.0, 0.0, 0usize, 0usize);
            for i in 0..log.len() {
                if log.t_s[i] < 1.0 { continue; }
                let e = log.position_error_m(i);
                let q = UnitQuaternion::from_quaternion(Quaternion::new(log.quat_xyzw[i][3], log.quat_xyzw[i][0], log.quat_xyzw[i][1], log.quat_xyzw[i][2]));
                let qt = UnitQuaternion::from_quaternion(Quaternion::new(log.true_quat_xyzw[i][3], log.true_quat_xyzw[i][0], log.true_quat_xyzw[i][1], log.true_quat_xyzw[i][2]));
                ep += e * e; eo += q.angle_to(&qt).powi(2); n += 1; if log.locked[i] { l += 1; }
            }
            sp += (ep / n as f64).sqrt() * 1e3 / 3.0; so += (eo / n as f64).sqrt().to_degrees() / 3.0; locked += l as f64 / n as f64 / 3.0;
        }
        println!("{name:10} position RMSE {sp:.3} mm, orientation RMSE {so:.4} deg, locked {locked:.3}, {:.1} us/estimate", us / 3.0);
    }
}
