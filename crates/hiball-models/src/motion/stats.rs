//! Speed and turn-rate statistics of a path, computed the way the shared motion README states
//! its figures ("m/s, 5 Hz LP"), so built-in and recorded paths can be compared.
//!
//! Method: the path is cut at every capture drop-out ([`super::gaps`], default detection; no
//! bridging, so no speed is invented across a hole); each piece of at least
//! [`MIN_PIECE_S`] is resampled to a uniform grid at the path's median rate (linear + slerp),
//! low-passed by the zero-phase Butterworth of [`super::filter`] at [`STATS_CUTOFF_HZ`] (order
//! 4; the cut-off is lowered to 0.4 × the rate for paths sampled under 12.5 Hz), and
//! differentiated by central differences: speed `|p[k+1] − p[k−1]| / 2Δt`, turn rate the
//! angle of `q[k−1]⁻¹ q[k+1]` over `2Δt`. RMS and maximum are over all pieces' samples.
//! Heights are those of the raw samples.

use super::filter::{butterworth_low_pass, low_pass_trajectory, resample};
use super::gaps::{handle_gaps, GapOptions, SplitPolicy};
use super::Trajectory;
use crate::error::Result;

/// Low-pass cut-off applied before differentiating, Hz (the README's "5 Hz LP").
pub const STATS_CUTOFF_HZ: f64 = 5.0;

/// Pieces between drop-outs shorter than this are not used for speeds, seconds. Chosen: a
/// 5 Hz filter needs a few of its periods to say anything.
pub const MIN_PIECE_S: f64 = 1.0;

/// Statistics of a path; speeds of the ball centre, turn rates of its orientation.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionStats {
    /// Last minus first time, seconds.
    pub duration_s: f64,
    /// 1 / median sample interval, Hz.
    pub rate_hz: f64,
    /// RMS speed after the 5 Hz low-pass, m/s.
    pub speed_rms_m_s: f64,
    /// Largest speed after the low-pass, m/s.
    pub speed_max_m_s: f64,
    /// RMS angular rate after the low-pass, degrees/s.
    pub turn_rate_rms_deg_s: f64,
    /// Largest angular rate after the low-pass, degrees/s.
    pub turn_rate_max_deg_s: f64,
    /// Lowest world z of the samples, metres.
    pub height_min_m: f64,
    /// Highest world z of the samples, metres.
    pub height_max_m: f64,
    /// Number of drop-outs the path was cut at for the speed statistics.
    pub drop_outs: usize,
}

/// Statistics of a path (see the module docs for the method).
pub fn motion_stats(traj: &Trajectory) -> Result<MotionStats> {
    traj.validate("trajectory")?;
    let median = traj.median_dt_s();
    let rate_hz = if median > 0.0 { 1.0 / median } else { 0.0 };
    let (h0, h1) = traj
        .poses
        .iter()
        .map(|p| p.translation.vector.z)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), z| (a.min(z), b.max(z)));
    let mut stats = MotionStats {
        duration_s: traj.duration_s(),
        rate_hz,
        speed_rms_m_s: 0.0,
        speed_max_m_s: 0.0,
        turn_rate_rms_deg_s: 0.0,
        turn_rate_max_deg_s: 0.0,
        height_min_m: h0,
        height_max_m: h1,
        drop_outs: 0,
    };
    if traj.len() < 3 {
        return Ok(stats);
    }
    let gap_opts = GapOptions { max_bridge_s: 0.0, split_policy: SplitPolicy::AllSegments, ..GapOptions::default() };
    let (pieces, report) = handle_gaps(traj, &gap_opts)?;
    stats.drop_outs = report.gaps.len();
    let cutoff = STATS_CUTOFF_HZ.min(0.4 * rate_hz);
    let filter = butterworth_low_pass(4, cutoff, rate_hz)?;
    let (mut v2, mut w2, mut count) = (0.0, 0.0, 0usize);
    for piece in pieces.iter().filter(|p| p.duration_s() >= MIN_PIECE_S) {
        let uniform = resample(piece, rate_hz)?;
        let f = low_pass_trajectory(&uniform, &filter);
        let dt2 = 2.0 / rate_hz;
        for k in 1..f.len().saturating_sub(1) {
            let (a, b) = (&f.poses[k - 1], &f.poses[k + 1]);
            let v = (b.translation.vector - a.translation.vector).norm() / dt2;
            let w = a.rotation.angle_to(&b.rotation).to_degrees() / dt2;
            v2 += v * v;
            w2 += w * w;
            count += 1;
            stats.speed_max_m_s = stats.speed_max_m_s.max(v);
            stats.turn_rate_max_deg_s = stats.turn_rate_max_deg_s.max(w);
        }
    }
    if count > 0 {
        stats.speed_rms_m_s = (v2 / count as f64).sqrt();
        stats.turn_rate_rms_deg_s = (w2 / count as f64).sqrt();
    }
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    #[test]
    fn circle_at_constant_speed_and_spin() {
        // radius 1 m at 0.5 rad/s → 0.5 m/s; spinning about z at 0.5 rad/s → 28.6 deg/s
        let t: Vec<f64> = (0..2001).map(|k| k as f64 * 0.01).collect();
        let poses = t
            .iter()
            .map(|&t| {
                Isometry3::from_parts(
                    Translation3::new((0.5 * t).cos(), (0.5 * t).sin(), 1.5),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5 * t),
                )
            })
            .collect();
        let s = motion_stats(&Trajectory::new(t, poses).unwrap()).unwrap();
        assert!((s.rate_hz - 100.0).abs() < 1e-6);
        assert!((s.speed_rms_m_s - 0.5).abs() < 1e-3, "{s:?}");
        assert!((s.speed_max_m_s - 0.5).abs() < 2e-3, "{s:?}");
        assert!((s.turn_rate_rms_deg_s - 0.5f64.to_degrees()).abs() < 0.05, "{s:?}");
        assert_eq!((s.height_min_m, s.height_max_m), (1.5, 1.5));
    }

    /// The real recorded paths against the figures of /work/shared/motion/README.md.
    #[test]
    fn real_paths_match_the_readme() {
        let Some(dir) = crate::motion::shared_dir("motion") else {
            eprintln!("skipped: shared/motion absent");
            return;
        };
        let dir = dir.as_path();
        // file, speed rms, max, turn rms, max (README)
        let table = [
            ("tum_fr1_xyz.tum", 0.33, 0.58, 18.0, 52.0),
            ("tum_fr2_desk.tum", 0.22, 0.38, 12.0, 34.0),
            ("tumvi_room1.tum", 1.14, 2.49, 88.0, 221.0),
            ("tumvi_room2.tum", 1.02, 1.74, 68.0, 225.0),
            ("bvh_cmu_01_01_head.tum", 0.98, 2.36, 67.0, 310.0),
        ];
        for (name, vr, vm, wr, wm) in table {
            let s = motion_stats(&crate::motion::read_tum(dir.join(name)).unwrap()).unwrap();
            eprintln!("{name}: {s:?}");
            let close = |got: f64, want: f64| (got / want - 1.0).abs() < 0.05;
            assert!(close(s.speed_rms_m_s, vr) && close(s.speed_max_m_s, vm), "{name}: {s:?}");
            assert!(close(s.turn_rate_rms_deg_s, wr) && close(s.turn_rate_max_deg_s, wm), "{name}: {s:?}");
        }
    }
}
