//! The `update_15_state_autocal` stream (`hiball_eval::setups::UpdateStream`, the criterion
//! benchmark's) for a peer to run the same SCAAT step on, and our median time per update.
//!
//! Prints one JSON object: the stream (the design pinhole's 26 view matrices, the starting pose
//! and covariance, the filter's parameters, every LED's estimate and observation, the time
//! between readings), our median nanoseconds per update over `BATCHES` batches of `BATCH`
//! updates, and the state after the first `CHECK_STEPS_DEFAULT` (200) updates from the start, so that the peer
//! can show it computes the same thing. `scripts/eval/peer_filterpy.py` runs it.
//!
//! Run: `cargo run --release -p hiball-eval --example peer_stream`
use hiball::ball::ViewId;
use hiball_eval::setups::{UpdateStream, STREAM_DT_S};
use serde_json::json;

const BATCH: usize = 20_000;
const BATCHES: usize = 25;
const CHECK_STEPS_DEFAULT: usize = 200;

fn main() {
    // (PEER_CHECK_STEPS: how many updates the state check covers; for looking into a mismatch.)
    let check_steps: usize = std::env::var("PEER_CHECK_STEPS").ok().and_then(|v| v.parse().ok()).unwrap_or(CHECK_STEPS_DEFAULT);
    let mut check = UpdateStream::new(true);
    for _ in 0..check_steps {
        check.step();
    }
    let pose = check.filter.world_from_ball();
    let after = json!({
        "steps": check_steps,
        "position_m": pose.translation.vector.as_slice(),
        "quat_xyzw": pose.rotation.coords.as_slice(),
        "velocity_m_per_s": check.filter.velocity_m_per_s().as_slice(),
        "covariance_diagonal": check.filter.covariance().diagonal().as_slice(),
        "led0_position_m": check.leds[0].position_m.as_slice(),
        "led0_covariance_diagonal": check.leds[0].covariance_m2.diagonal().as_slice(),
        "rejected": check.filter.stats().rejected(),
    });

    let mut stream = UpdateStream::new(true);
    let views: Vec<Vec<f64>> = (0..26).map(|v| stream.camera.view_matrix(ViewId(v)).transpose().as_slice().to_vec()).collect();
    let leds: Vec<serde_json::Value> = stream
        .leds
        .iter()
        .zip(&stream.obs)
        .map(|(l, o)| json!({"position_m": l.position_m.as_slice(), "covariance_m2": l.covariance_m2.as_slice(), "view": o.view.0, "uv_m": o.uv_measured_m, "var_uv_m2": o.var_uv_m2}))
        .collect();
    let p = stream.filter.params().clone();
    let pose0 = UpdateStream::initial_pose();
    for _ in 0..1000 {
        stream.step();
    }
    let mut per_update_ns = Vec::with_capacity(BATCHES);
    for _ in 0..BATCHES {
        let t0 = std::time::Instant::now();
        for _ in 0..BATCH {
            stream.step();
        }
        per_update_ns.push(t0.elapsed().as_secs_f64() * 1e9 / BATCH as f64);
    }
    assert_eq!(stream.filter.stats().rejected(), 0, "every benchmarked update must be accepted");
    per_update_ns.sort_by(f64::total_cmp);
    let out = json!({
        "view_matrices_row_major": views,
        "initial_position_m": pose0.translation.vector.as_slice(),
        "initial_quat_xyzw": pose0.rotation.coords.as_slice(),
        "initial_covariance": UpdateStream::initial_covariance().as_slice(),
        "position_noise_m2_per_s3": p.position_noise_m2_per_s3,
        "orientation_noise_rad2_per_s3": p.orientation_noise_rad2_per_s3,
        "measurement_variance_floor_m2": p.measurement_variance_floor_m2,
        "gate_chi2": p.gate_chi2,
        "dt_s": STREAM_DT_S,
        "leds": leds,
        "after": after,
        "median_ns_per_update": per_update_ns[BATCHES / 2],
        "batches": BATCHES,
        "batch": BATCH,
    });
    println!("{out}");
}
