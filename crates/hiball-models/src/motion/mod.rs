//! Motion paths (paper §6.2.2).
//!
//! CONTRACT (fixed; other modules use these names): [`Trajectory`] with `pose_at`. Everything else
//! in this module is owned by the `motion` work.
//!
//! The paper's simulator was driven by head-motion paths "recorded … at its 70 Hz maximum report
//! rate", filtered "with a noncausal zero-phase-shift, low-pass filter to eliminate energy above
//! 2 Hz" and "resampled at whatever rate we wanted to run the simulated tracker, usually 1,000 Hz"
//! (§6.2.2). This module does the same for recorded paths, and offers generated ones:
//!
//! - [`tum`] — read/write TUM trajectory files (`t tx ty tz qx qy qz qw`), with errors naming the
//!   file and line.
//! - [`gaps`] — capture drop-outs: detect them, bridge short ones (linear + slerp), split at long
//!   ones, and report which was done ([`GapReport`]).
//! - [`filter`] — the zero-phase Butterworth low-pass (forward–backward, edge-reflected),
//!   resampling, and [`preprocess`] = the paper's whole preprocessing.
//! - [`place`] — put a recorded path under the ceiling: world up-axis, centring, a mounting
//!   rotation so the ball's top lens points up on average, head height, ceiling clearance.
//! - [`generated`] — built-in smooth, seeded paths `stationary`, `slow`, `walk`, `vigorous`.
//! - [`stats`] — [`motion_stats`]: speed and turn-rate statistics, computed as the shared
//!   motion README does (5 Hz low-pass first).
//!
//! Poses are `world_from_body` (an [`Isometry3`]); after [`place_in_lab`] or for the generated
//! paths the body *is* the ball (`world_from_ball`, ball z up through the top lens).
//!
//! ## Statistics of the built-in paths and of the real recorded paths
//! Measured with [`motion_stats`] (speed after a 5 Hz zero-phase low-pass, cut at drop-outs),
//! built-in paths 120 s long, seeds 1–3, in a 5 m × 8 m floor under a 2.9 m ceiling; real paths
//! as stored in `/work/shared/motion` (`cargo test --release -p hiball-eval --test
//! motion_figures print_stats_table -- --ignored --nocapture`). The real paths' figures agree
//! with their README's to ±2 %.
//!
//! | path | speed RMS / max (m/s) | turn rate RMS / max (deg/s) | height min–max (m) |
//! |---|---|---|---|
//! | `stationary` | 0 / 0 | 0 / 0 | 1.70–1.70 |
//! | `slow` | 0.22–0.24 / 0.53–0.64 | 21–25 / 58–80 | 1.67–1.73 |
//! | `walk` | 0.96–0.99 / 1.43–1.45 | 37–39 / 84–104 | 1.67–1.71 |
//! | `vigorous` | 0.91–1.00 / 2.35–2.42 | 94–101 / 381–394 | 0.79–2.00 |
//! | real `tum_fr1_xyz` (desk, hand-held Kinect) | 0.33 / 0.58 | 18 / 52 | 1.32–1.76 |
//! | real `tum_fr2_desk` (office, hand-held Kinect) | 0.22 / 0.38 | 12 / 34 | 1.22–1.79 |
//! | real `tumvi_room1` (walking with a rig) | 1.14 / 2.51 | 88 / 221 | 0.89–1.90 |
//! | real `tumvi_room2` | 1.03 / 1.74 | 67 / 225 | 1.04–1.70 |
//! | real `bvh_cmu_01_01_head` (whole body) | 0.97 / 2.36 | 68 / 309 | 1.24–1.81 (its y) |
//!
//! `slow` matches the hand-held desk paths, `walk` is walking pace, `vigorous` sits with the
//! TUM-VI and CMU whole-body paths (its turn-rate peaks are higher: deliberate fast turns).

pub mod filter;
pub mod gaps;
pub mod generated;
pub mod place;
pub mod stats;
pub mod tum;

pub use filter::{butterworth_low_pass, filtfilt, preprocess, preprocess_with_report, resample, Butterworth, PreprocessOptions};
pub use gaps::{detect_gaps, handle_gaps, Gap, GapAction, GapOptions, GapReport, SplitPolicy};
pub use generated::{generated_path, GeneratedPath, Room, GENERATED_PATH_NAMES};
pub use place::{place_in_lab, Centring, Mounting, PlaceOptions, Placement, UpAxis};
pub use stats::{motion_stats, MotionStats};
pub use tum::{format_tum, parse_tum, parse_tum_detailed, read_tum, write_tum, TumReadReport};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use crate::error::{Error, Result};

/// A timed sequence of poses `world_from_body`, strictly increasing in time.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Sample times, seconds, strictly increasing.
    pub t_s: Vec<f64>,
    /// `world_from_body` at each time.
    pub poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    /// The pose at time `t_s`: linear in position, slerp in orientation between the two
    /// neighbouring samples; clamped to the first/last pose outside the path's time span.
    pub fn pose_at(&self, t_s: f64) -> Isometry3<f64> {
        let n = self.t_s.len();
        assert!(n > 0, "empty trajectory");
        if t_s <= self.t_s[0] {
            return self.poses[0];
        }
        if t_s >= self.t_s[n - 1] {
            return self.poses[n - 1];
        }
        let i = self.t_s.partition_point(|&t| t <= t_s); // t_s[i-1] <= t < t_s[i]
        let (a, b) = (&self.poses[i - 1], &self.poses[i]);
        let f = (t_s - self.t_s[i - 1]) / (self.t_s[i] - self.t_s[i - 1]);
        let p = a.translation.vector.lerp(&b.translation.vector, f);
        let q: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
        Isometry3::from_parts(Translation3::from(p), q)
    }

    /// Duration of the path, seconds.
    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// A checked trajectory: same number of times and poses, at least one, times finite and
    /// strictly increasing, poses finite.
    pub fn new(t_s: Vec<f64>, poses: Vec<Isometry3<f64>>) -> Result<Self> {
        let t = Trajectory { t_s, poses };
        t.validate("trajectory")?;
        Ok(t)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// Check the invariants of [`Trajectory::new`]; `what` names the trajectory in the error.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.t_s.len() != self.poses.len() {
            return Err(Error::invalid(
                what,
                format!("{} times but {} poses", self.t_s.len(), self.poses.len()),
            ));
        }
        if self.t_s.is_empty() {
            return Err(Error::invalid(what, "no samples"));
        }
        for (i, (t, p)) in self.t_s.iter().zip(&self.poses).enumerate() {
            let finite = t.is_finite()
                && p.translation.vector.iter().all(|x| x.is_finite())
                && p.rotation.coords.iter().all(|x| x.is_finite());
            if !finite {
                return Err(Error::invalid(what, format!("sample {i} is not finite")));
            }
            if i > 0 && *t <= self.t_s[i - 1] {
                return Err(Error::invalid(
                    what,
                    format!("time of sample {i} ({t} s) does not increase past {} s", self.t_s[i - 1]),
                ));
            }
        }
        Ok(())
    }

    /// The samples `range` as a new trajectory.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Trajectory {
        Trajectory { t_s: self.t_s[range.clone()].to_vec(), poses: self.poses[range].to_vec() }
    }

    /// Median sample interval, seconds (0 for fewer than two samples).
    pub fn median_dt_s(&self) -> f64 {
        let mut dt: Vec<f64> = self.t_s.windows(2).map(|w| w[1] - w[0]).collect();
        if dt.is_empty() {
            return 0.0;
        }
        dt.sort_by(f64::total_cmp);
        let m = dt.len() / 2;
        if dt.len() % 2 == 1 {
            dt[m]
        } else {
            0.5 * (dt[m - 1] + dt[m])
        }
    }

    /// Flip quaternion signs so consecutive ones have a non-negative dot product (the same
    /// rotations; makes the components continuous for filtering and interpolation).
    pub fn make_quaternions_continuous(&mut self) {
        for i in 1..self.poses.len() {
            let prev = self.poses[i - 1].rotation.coords;
            let q = &mut self.poses[i].rotation;
            if prev.dot(&q.coords) < 0.0 {
                *q = UnitQuaternion::new_unchecked(-q.into_inner());
            }
        }
    }
}

/// A ball's true motion in a simulated lab: a sampled [`Trajectory`] (a recorded path, or any
/// other), or a built-in path streamed as it is read ([`GeneratedPath`], constant memory for
/// any duration). Lab time 0 is the path's first sample.
#[derive(Debug, Clone)]
pub enum BallPath {
    /// Samples held in memory.
    Sampled(Trajectory),
    /// A built-in path, made a chunk at a time.
    Generated(GeneratedPath),
}

impl BallPath {
    /// `world_from_body` at `t_s` seconds after the path's first sample (clamped to its span).
    pub fn pose_at(&self, t_s: f64) -> Isometry3<f64> {
        match self {
            BallPath::Sampled(t) => t.pose_at(t.t_s[0] + t_s),
            BallPath::Generated(g) => g.pose_at(t_s),
        }
    }

    /// Duration, seconds.
    pub fn duration_s(&self) -> f64 {
        match self {
            BallPath::Sampled(t) => t.duration_s(),
            BallPath::Generated(g) => g.duration_s(),
        }
    }

    /// Whether it has no sample.
    pub fn is_empty(&self) -> bool {
        match self {
            BallPath::Sampled(t) => t.is_empty(),
            BallPath::Generated(_) => false,
        }
    }
}

impl From<Trajectory> for BallPath {
    fn from(t: Trajectory) -> Self {
        BallPath::Sampled(t)
    }
}

impl From<GeneratedPath> for BallPath {
    fn from(g: GeneratedPath) -> Self {
        BallPath::Generated(g)
    }
}

/// Shortest-path slerp from `a` to `b` at fraction `f` that never panics (falls back to
/// normalised linear interpolation when the two are numerically identical or opposite).
pub(crate) fn slerp_safe(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, f: f64) -> UnitQuaternion<f64> {
    match a.try_slerp(b, f, 1e-12) {
        Some(q) => q,
        None => {
            let bb = if a.coords.dot(&b.coords) < 0.0 { -b.into_inner() } else { b.into_inner() };
            let q = a.into_inner() * (1.0 - f) + bb * f;
            UnitQuaternion::try_new(q, 1e-300).unwrap_or(*a)
        }
    }
}

/// Pose between `a` and `b` at fraction `f`: linear in position, slerp in orientation.
pub(crate) fn interpolate_pose(a: &Isometry3<f64>, b: &Isometry3<f64>, f: f64) -> Isometry3<f64> {
    let p = a.translation.vector.lerp(&b.translation.vector, f);
    Isometry3::from_parts(Translation3::from(p), slerp_safe(&a.rotation, &b.rotation, f))
}

/// The project's read-only `shared/` folder, for tests: beside the repository (as CI lays it out),
/// else `/work/shared`. `None` when neither exists.
#[cfg(test)]
pub(crate) fn shared_dir(sub: &str) -> Option<std::path::PathBuf> {
    let beside = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared").join(sub);
    [beside, std::path::PathBuf::from("/work/shared").join(sub)].into_iter().find(|p| p.is_dir())
}
