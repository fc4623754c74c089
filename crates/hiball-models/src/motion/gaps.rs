//! Capture drop-outs in recorded paths: detect them, bridge the short ones, split at the long
//! ones, and say which was done.
//!
//! Motion-capture systems lose the target now and then (occlusion, a marker out of view); the
//! recording then simply has no samples for a while. A low-pass filter or a resampler would
//! silently draw a straight line across any such hole, so they are found and handled first.
//!
//! **Detection.** A step between consecutive samples `dt = t[i+1] − t[i]` is a gap when
//! `dt > threshold + 1 µs`, with `threshold = max(gap_factor · median(dt), min_gap_s)`. The
//! median is the path's typical interval and is robust to the gaps themselves; the factor
//! (default 4) keeps ordinary sampling jitter out (TUM fr2's 99th percentile interval is 4× its
//! median); the floor `min_gap_s` (default 50 ms) keeps out short holes that the 2 Hz low-pass
//! would smooth over anyway (a tenth of the shortest period it keeps, 0.5 s). The 1 µs slack
//! keeps an interval of exactly `min_gap_s` (6 samples at 120 Hz) from counting or not on the
//! rounding of 10-digit epoch timestamps (their `f64` resolution is ~0.2 µs).
//!
//! **Handling.** A gap up to `max_bridge_s` (default 0.25 s, half the period of the 2 Hz cut-off,
//! over which a head moves little enough that a straight line and a slerp are a fair guess) is
//! *bridged*: samples at the median interval are inserted, linear in position and slerp in
//! orientation. At a longer gap the path is *split*; [`SplitPolicy`] says whether all segments
//! are returned or only the longest (by duration). The [`GapReport`] lists every gap with its
//! action and every segment, so a caller can print what happened.

use super::{interpolate_pose, Trajectory};
use crate::error::{Error, Result};

/// Slack added to the gap threshold, seconds (see the module docs).
pub const TIME_SLACK_S: f64 = 1e-6;

/// What to keep when a path is split at long drop-outs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SplitPolicy {
    /// Keep only the longest segment (by duration; the first of equals).
    #[default]
    KeepLongest,
    /// Return every segment, in time order.
    AllSegments,
}

/// Options of drop-out detection and handling (see the module docs for the reasoning).
#[derive(Debug, Clone, PartialEq)]
pub struct GapOptions {
    /// A step is a gap if longer than this many median intervals (and than `min_gap_s`).
    /// Default 4.
    pub gap_factor: f64,
    /// A step is a gap only if longer than this, seconds. Default 0.05 s.
    pub min_gap_s: f64,
    /// Gaps up to this long are bridged, longer ones split the path, seconds. Default 0.25 s.
    pub max_bridge_s: f64,
    /// What to return after splitting. Default [`SplitPolicy::KeepLongest`].
    pub split_policy: SplitPolicy,
}

impl Default for GapOptions {
    fn default() -> Self {
        GapOptions { gap_factor: 4.0, min_gap_s: 0.05, max_bridge_s: 0.25, split_policy: SplitPolicy::KeepLongest }
    }
}

/// What was done about one drop-out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GapAction {
    /// Interpolated across (linear position, slerp orientation).
    Bridged,
    /// The path was split here.
    Split,
}

impl GapAction {
    /// `"bridged"` or `"split"`.
    pub fn as_str(self) -> &'static str {
        match self {
            GapAction::Bridged => "bridged",
            GapAction::Split => "split",
        }
    }
}

/// One drop-out: the last sample before it, the first after it, and what was done.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gap {
    /// Time of the last sample before the drop-out, seconds.
    pub start_s: f64,
    /// Time of the first sample after it, seconds.
    pub end_s: f64,
    /// Bridged or split.
    pub action: GapAction,
}

impl Gap {
    /// Length of the drop-out, seconds.
    pub fn duration_s(&self) -> f64 {
        self.end_s - self.start_s
    }
}

/// What [`detect_gaps`] found and [`handle_gaps`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct GapReport {
    /// Median sample interval of the input, seconds.
    pub median_dt_s: f64,
    /// The gap threshold used, seconds (`max(gap_factor · median, min_gap_s)`).
    pub threshold_s: f64,
    /// Every drop-out, in time order.
    pub gaps: Vec<Gap>,
    /// `(start_s, end_s)` of every segment between split gaps, in time order.
    pub segments: Vec<(f64, f64)>,
    /// Index into `segments` of the one kept, under [`SplitPolicy::KeepLongest`].
    pub kept_segment: Option<usize>,
    /// Samples inserted by bridging.
    pub samples_inserted: usize,
}

impl GapReport {
    /// Number of bridged gaps.
    pub fn bridged(&self) -> usize {
        self.gaps.iter().filter(|g| g.action == GapAction::Bridged).count()
    }
    /// Number of gaps the path was split at.
    pub fn split(&self) -> usize {
        self.gaps.iter().filter(|g| g.action == GapAction::Split).count()
    }
    /// The longest drop-out, seconds (0 without any).
    pub fn longest_gap_s(&self) -> f64 {
        self.gaps.iter().map(Gap::duration_s).fold(0.0, f64::max)
    }
    /// A one-paragraph human summary, for a command line.
    pub fn summary(&self) -> String {
        if self.gaps.is_empty() {
            return format!("no capture drop-outs (median interval {:.4} s)", self.median_dt_s);
        }
        let mut s = format!(
            "{} capture drop-out(s) longer than {:.3} s (longest {:.3} s): {} bridged by interpolation, {} split",
            self.gaps.len(),
            self.threshold_s,
            self.longest_gap_s(),
            self.bridged(),
            self.split()
        );
        if self.split() > 0 {
            s.push_str(&format!(" into {} segments", self.segments.len()));
            if let Some(k) = self.kept_segment {
                let (a, b) = self.segments[k];
                s.push_str(&format!("; kept the longest, {:.3}–{:.3} s ({:.3} s)", a, b, b - a));
            }
        }
        s
    }
}

fn check_options(opts: &GapOptions) -> Result<()> {
    if !(opts.gap_factor.is_finite() && opts.gap_factor >= 1.0) {
        return Err(Error::invalid("gap_factor", format!("{} must be a number ≥ 1", opts.gap_factor)));
    }
    if !(opts.min_gap_s.is_finite() && opts.min_gap_s >= 0.0) {
        return Err(Error::invalid("min_gap_s", format!("{} must be ≥ 0 s", opts.min_gap_s)));
    }
    if opts.max_bridge_s.is_nan() || opts.max_bridge_s < 0.0 {
        return Err(Error::invalid("max_bridge_s", format!("{} must be ≥ 0 s", opts.max_bridge_s)));
    }
    Ok(())
}

/// Find the drop-outs and decide, per the options, what [`handle_gaps`] would do; changes
/// nothing. Returns the report and the sample index `i` of each gap (between `i` and `i + 1`).
fn find(traj: &Trajectory, opts: &GapOptions) -> Result<(GapReport, Vec<usize>)> {
    traj.validate("trajectory")?;
    check_options(opts)?;
    let median_dt_s = traj.median_dt_s();
    let threshold_s = (opts.gap_factor * median_dt_s).max(opts.min_gap_s);
    let mut gaps = Vec::new();
    let mut at = Vec::new();
    for (i, w) in traj.t_s.windows(2).enumerate() {
        let dt = w[1] - w[0];
        if dt > threshold_s + TIME_SLACK_S {
            let action = if dt <= opts.max_bridge_s { GapAction::Bridged } else { GapAction::Split };
            gaps.push(Gap { start_s: w[0], end_s: w[1], action });
            at.push(i);
        }
    }
    let n = traj.len();
    let mut segments = Vec::new();
    let mut start = traj.t_s[0];
    for g in gaps.iter().filter(|g| g.action == GapAction::Split) {
        segments.push((start, g.start_s));
        start = g.end_s;
    }
    segments.push((start, traj.t_s[n - 1]));
    let kept_segment = match opts.split_policy {
        SplitPolicy::AllSegments => None,
        SplitPolicy::KeepLongest => {
            let mut best = 0;
            for (k, s) in segments.iter().enumerate() {
                if s.1 - s.0 > segments[best].1 - segments[best].0 {
                    best = k;
                }
            }
            Some(best)
        }
    };
    Ok((GapReport { median_dt_s, threshold_s, gaps, segments, kept_segment, samples_inserted: 0 }, at))
}

/// Detect the drop-outs of a path and say what [`handle_gaps`] would do with them (the
/// report's `samples_inserted` is 0 here).
pub fn detect_gaps(traj: &Trajectory, opts: &GapOptions) -> Result<GapReport> {
    find(traj, opts).map(|(r, _)| r)
}

/// Bridge short drop-outs and split at long ones (see the module docs). Returns the segments
/// (one under [`SplitPolicy::KeepLongest`]) and the report of what was done.
pub fn handle_gaps(traj: &Trajectory, opts: &GapOptions) -> Result<(Vec<Trajectory>, GapReport)> {
    let (mut report, at) = find(traj, opts)?;
    let mut segments: Vec<Trajectory> = Vec::with_capacity(report.segments.len());
    let mut cur = Trajectory { t_s: Vec::with_capacity(traj.len()), poses: Vec::with_capacity(traj.len()) };
    let mut next_gap = 0usize;
    let n = traj.len();
    for i in 0..n {
        cur.t_s.push(traj.t_s[i]);
        cur.poses.push(traj.poses[i]);
        if next_gap < at.len() && at[next_gap] == i {
            let gap = report.gaps[next_gap];
            next_gap += 1;
            match gap.action {
                GapAction::Split => {
                    let done = std::mem::replace(&mut cur, Trajectory { t_s: Vec::new(), poses: Vec::new() });
                    segments.push(done);
                }
                GapAction::Bridged => {
                    let dt = gap.duration_s();
                    let m = ((dt / report.median_dt_s).round() as usize).max(1) - 1;
                    for k in 1..=m {
                        let f = k as f64 / (m + 1) as f64;
                        cur.t_s.push(gap.start_s + f * dt);
                        cur.poses.push(interpolate_pose(&traj.poses[i], &traj.poses[i + 1], f));
                    }
                    report.samples_inserted += m;
                }
            }
        }
    }
    segments.push(cur);
    if let Some(k) = report.kept_segment {
        let kept = segments.swap_remove(k);
        segments = vec![kept];
    }
    Ok((segments, report))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn path(times: &[f64]) -> Trajectory {
        let poses = times
            .iter()
            .map(|&t| Isometry3::from_parts(Translation3::new(t, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, t)))
            .collect();
        Trajectory::new(times.to_vec(), poses).unwrap()
    }

    fn regular(t0: f64, t1: f64, dt: f64) -> Vec<f64> {
        let n = ((t1 - t0) / dt).round() as usize;
        (0..=n).map(|k| t0 + k as f64 * dt).collect()
    }

    #[test]
    fn bridges_short_and_splits_long() {
        let mut t = regular(0.0, 1.0, 0.01);
        t.extend(regular(1.2, 2.0, 0.01)); // 0.2 s gap: bridged
        t.extend(regular(3.0, 5.5, 0.01)); // 1.0 s gap: split
        let tr = path(&t);
        let opts = GapOptions { split_policy: SplitPolicy::AllSegments, ..Default::default() };
        let (segs, rep) = handle_gaps(&tr, &opts).unwrap();
        assert_eq!(rep.gaps.len(), 2);
        assert_eq!(rep.gaps[0].action, GapAction::Bridged);
        assert_eq!(rep.gaps[1].action, GapAction::Split);
        assert_eq!(rep.samples_inserted, 19);
        assert_eq!(segs.len(), 2);
        assert_eq!(segs[0].len(), 101 + 19 + 81);
        segs[0].validate("seg").unwrap();
        // the bridge interpolates: x = t, yaw = t
        let p = segs[0].pose_at(1.1);
        assert!((p.translation.vector.x - 1.1).abs() < 1e-9);
        assert!((p.rotation.euler_angles().2 - 1.1).abs() < 1e-9);
        let keep = handle_gaps(&tr, &GapOptions::default()).unwrap();
        assert_eq!(keep.0.len(), 1);
        assert_eq!(keep.0[0].t_s[0], 3.0);
        assert_eq!(keep.1.kept_segment, Some(1));
        assert!(keep.1.summary().contains("1 bridged"), "{}", keep.1.summary());
    }

    #[test]
    fn jitter_is_not_a_gap_and_options_are_checked() {
        let t: Vec<f64> = (0..500).map(|k| k as f64 * 0.01 + if k % 2 == 0 { 0.003 } else { 0.0 }).collect();
        assert!(detect_gaps(&path(&t), &GapOptions::default()).unwrap().gaps.is_empty());
        let bad = GapOptions { gap_factor: 0.5, ..Default::default() };
        assert!(detect_gaps(&path(&t), &bad).is_err());
    }

    /// The real recorded paths (tests may read /work/shared; skipped if it is absent). The
    /// figures are those of /work/shared/motion/README.md.
    #[test]
    fn real_paths_drop_outs() {
        let Some(dir) = crate::motion::shared_dir("motion") else {
            eprintln!("skipped: shared/motion absent");
            return;
        };
        let dir = dir.as_path();
        let rep = |name: &str| {
            let tr = crate::motion::read_tum(dir.join(name)).unwrap();
            let opts = GapOptions { split_policy: SplitPolicy::AllSegments, ..Default::default() };
            let (segs, r) = handle_gaps(&tr, &opts).unwrap();
            for s in &segs {
                s.validate("segment").unwrap();
            }
            assert_eq!(segs.len(), r.split() + 1);
            r
        };
        let r = rep("tum_fr1_xyz.tum");
        assert_eq!(r.gaps.len(), 1);
        assert!((r.gaps[0].duration_s() - 0.11).abs() < 0.005);
        assert_eq!(r.bridged(), 1);
        let r = rep("tum_fr2_desk.tum");
        assert_eq!(r.gaps.len(), 55);
        assert!((r.longest_gap_s() - 12.0).abs() < 0.05, "{}", r.longest_gap_s());
        assert_eq!(r.split(), 10, "{}", r.summary());
        let r = rep("tumvi_room1.tum");
        assert!((r.longest_gap_s() - 1.1).abs() < 0.05, "{}", r.longest_gap_s());
        let r = rep("tumvi_room2.tum");
        assert!((r.longest_gap_s() - 2.5).abs() < 0.05, "{}", r.longest_gap_s());
        let r = rep("bvh_cmu_01_01_head.tum");
        assert!(r.gaps.is_empty());
    }
}
