//! The streaming scorer against the log it replaces: lock figures equal to the log's, pose and
//! error-metric figures equal to a direct computation over the log, the block-wise high-pass
//! close to the whole-record one, and the TUM files written as the run goes.

use hiball_models::ceiling::Ceiling;
use hiball_models::motion::{generated_path, read_tum, Room};
use hiball_sim::{run_closed_loop_streamed, CameraChoice, Lab, LabConfig, RunOptions, ScoreOptions, StreamOptions};
use hiball_tracking::tracker::TrackerConfig;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn lab(name: &str, duration_s: f64, seed: u64) -> Lab {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.79, 1.88], [4.9, 3.0], ceiling.height_m());
    let path = generated_path(name, duration_s + 0.5, seed, &room).unwrap();
    Lab::new(ceiling, vec![path], LabConfig { seed, ..LabConfig::default() }).unwrap()
}

fn opts(duration_s: f64) -> RunOptions {
    RunOptions { duration_s, camera: CameraChoice::TrueOptics, ..RunOptions::default() }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()) + 1e-300
}

fn quat(q: &[f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(q[3], q[0], q[1], q[2]))
}

#[test]
fn streaming_figures_equal_the_logs_and_the_blockwise_highpass_the_whole_record() {
    let duration = 20.0;
    let mut the_lab = lab("walk", duration, 3);
    let score = ScoreOptions { bins: 4, bin_span_s: duration, ..ScoreOptions::default() };
    let stream = StreamOptions { keep_log: true, score: Some(score.clone()), tum: None, predict: None };
    let (_, out) = run_closed_loop_streamed(&mut the_lab, TrackerConfig { seed: 3, ..TrackerConfig::default() }, &opts(duration), None, None, &stream).unwrap();
    let log = out.log.unwrap();
    let s = out.score.unwrap();

    // lock figures: the log's own definition
    let m = log.metrics();
    assert_eq!(s.lock.acquisitions, m.acquisitions);
    assert_eq!(s.lock.unlocked_intervals, m.unlocked_intervals);
    assert_eq!(s.lock.unlocked_at_end, m.unlocked_at_end);
    assert_eq!(s.lock.max_error_while_locked_mm, m.max_error_while_locked_mm);
    assert!(close(s.lock.time_unlocked_s, m.time_unlocked_s, 1e-12), "{} vs {}", s.lock.time_unlocked_s, m.time_unlocked_s);
    assert!(close(s.lock.locked_fraction, m.locked_fraction, 1e-12));
    assert_eq!(s.lock.time_to_lock_s.max, m.time_to_lock_s.max);
    assert_eq!(s.lock.time_to_lock_s.mean.is_some(), m.time_to_lock_s.mean.is_some());

    // pose figures: direct sums over the log's estimates after the convergence window
    assert_eq!(s.estimates as usize, log.len());
    let t0 = log.t_s[0];
    assert!(close(s.span_s, log.t_s[log.len() - 1] - t0, 1e-15));
    assert_eq!((s.settle_s, s.edge_s), (1.0, 1.0));
    let after: Vec<usize> = (0..log.len()).filter(|&i| log.t_s[i] >= t0 + 1.0).collect();
    assert_eq!(s.scored as usize, after.len());
    let pos: Vec<f64> = after.iter().map(|&i| log.position_error_m(i)).collect();
    let ori: Vec<f64> = after.iter().map(|&i| quat(&log.true_quat_xyzw[i]).angle_to(&quat(&log.quat_xyzw[i]))).collect();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert!(close(s.position_rmse_m.unwrap(), rms(&pos), 1e-10));
    assert!(close(s.position_peak_m.unwrap(), max(&pos), 1e-12));
    // nalgebra's angle_to is acos-based: agreement to ~1e-8 relative at these small angles
    assert!(close(s.orientation_rmse_rad.unwrap(), rms(&ori), 1e-6), "{} vs {}", s.orientation_rmse_rad.unwrap(), rms(&ori));
    // the error metric, from nalgebra's isometries rather than the scorer's own quaternion code
    let pts = hiball_sim::score::cube_points(1.0);
    let mut d2 = 0.0;
    let mut dmax = 0.0f64;
    for &i in &after {
        let (p, pt) = (Vector3::from(log.position_m[i]), Vector3::from(log.true_position_m[i]));
        for c in &pts {
            let c = Vector3::from(*c);
            let d = (quat(&log.quat_xyzw[i]) * c + p - (quat(&log.true_quat_xyzw[i]) * c + pt)).norm();
            d2 += d * d;
            dmax = dmax.max(d);
        }
    }
    assert!(close(s.error_metric.rss_m.unwrap(), d2.sqrt(), 1e-9));
    assert!(close(s.error_metric.rms_m.unwrap(), (d2 / (8 * after.len()) as f64).sqrt(), 1e-9));
    assert!(close(s.error_metric.peak_m.unwrap(), dmax, 1e-9));
    // bins partition the scored estimates
    assert_eq!(s.bins.iter().map(|b| b.estimates).sum::<u64>(), s.scored);

    // replaying the log gives the same figures as scoring the run live
    assert_eq!(log.score(&score).unwrap(), s);

    // the high-pass: 4 s blocks (+ 3 s margins, so several blocks) against one block (the
    // whole record at once, the array reference's method)
    let whole = log.score(&ScoreOptions { block_s: 1e9, ..score.clone() }).unwrap();
    let blocks = log.score(&ScoreOptions { block_s: 4.0, ..score.clone() }).unwrap();
    assert_eq!(whole.highpass_blocks, 1);
    assert!(blocks.highpass_blocks >= 3, "{} blocks", blocks.highpass_blocks);
    for (a, b) in [(&whole.noise, &blocks.noise), (whole.noise_truth_free.as_ref().unwrap(), blocks.noise_truth_free.as_ref().unwrap())] {
        assert_eq!(a.samples, b.samples);
        let (pa, pb) = (a.position_std_m.unwrap(), b.position_std_m.unwrap());
        let (oa, ob) = (a.orientation_std_rad.unwrap(), b.orientation_std_rad.unwrap());
        eprintln!("{:?}: position {pa:e} vs {pb:e} ({:e}), orientation {oa:e} vs {ob:e} ({:e})", a.kind, (pa - pb).abs() / pa, (oa - ob).abs() / oa);
        assert!(close(pa, pb, 2e-5) && close(oa, ob, 2e-5), "{a:?} vs {b:?}");
    }
}

#[test]
fn tum_files_appear_only_complete() {
    let dir = std::env::temp_dir().join(format!("hiball-score-tum-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let header = "# test header\n".to_string();
    let stream = StreamOptions { keep_log: true, score: None, tum: Some((dir.clone(), 0, header)), predict: None };
    let mut the_lab = lab("slow", 2.0, 1);
    let (_, out) = run_closed_loop_streamed(&mut the_lab, TrackerConfig::default(), &opts(2.0), None, None, &stream).unwrap();
    let (est, truth) = out.tum.unwrap();
    let log = out.log.unwrap();
    let text = std::fs::read_to_string(&est).unwrap();
    assert!(text.starts_with("# test header\n# timestamp tx ty tz"), "{}", &text[..80]);
    let e = read_tum(&est).unwrap();
    let t = read_tum(&truth).unwrap();
    assert_eq!(e.len(), log.len());
    assert_eq!(e.t_s, log.t_s);
    for i in [0, log.len() / 2, log.len() - 1] {
        assert_eq!(e.poses[i].translation.vector, Vector3::from(log.position_m[i]));
        assert_eq!(t.poses[i].translation.vector, Vector3::from(log.true_position_m[i]));
        assert!(e.poses[i].rotation.angle_to(&quat(&log.quat_xyzw[i])) < 1e-7);
    }
    let names = |d: &std::path::Path| {
        let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    };
    assert_eq!(names(&dir), vec!["estimate.tum", "truth.tum"]);

    // a run that fails (scoring a ball the lab does not have) leaves nothing behind
    let dir2 = dir.join("failed");
    std::fs::create_dir_all(&dir2).unwrap();
    let stream = StreamOptions { keep_log: false, score: Some(ScoreOptions { ball: 3, ..ScoreOptions::default() }), tum: Some((dir2.clone(), 0, String::new())), predict: None };
    let mut the_lab = lab("slow", 1.0, 1);
    let err = run_closed_loop_streamed(&mut the_lab, TrackerConfig::default(), &opts(1.0), None, None, &stream).unwrap_err();
    assert!(err.to_string().contains("no estimates for ball 3"), "{err}");
    assert!(names(&dir2).is_empty(), "{:?}", names(&dir2));
    let _ = std::fs::remove_dir_all(&dir);
}
