//! The pose at any time (OpenXR's `xrLocateSpace` at a predicted display time): a bounded
//! history of each ball's recent estimates for a time in the past, the filter itself for the
//! present and the future ([`crate::tracker::Tracker::pose_at`]).
//!
//! The history is a ring of fixed size allocated once: recording an estimate copies a few
//! numbers the step has already formed (the pose, the velocities and the diagonal of the
//! combined covariance), so it costs the measurement loop nothing to speak of; everything else
//! is done on request.

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};

use crate::filter::PredictedState;
use crate::lock::LockState;

/// How far back [`crate::tracker::Tracker::pose_at`] answers, seconds: the last second of
/// estimates. Chosen: a display asks for the pose 10–50 ms ahead; a renderer or a logger that
/// re-projects a late frame asks at most a few frames back.
pub const POSE_HISTORY_S: f64 = 1.0;

/// How far ahead [`crate::tracker::Tracker::pose_at`] predicts, seconds. Chosen: a display
/// renders for the moment its photons leave the screen, 10–50 ms after the last reading, and at
/// 100 ms the motion model's error (docs/decisions.md, "The pose at any time") is already
/// centimetres for a walking head.
pub const MAX_PREDICTION_S: f64 = 0.1;

/// Estimates kept per ball: [`POSE_HISTORY_S`] at up to 8 kHz (one ball alone is estimated
/// ≈ 4,000 times a second with the default sensor timing; several share the cycles).
/// 8192 × 168 bytes ≈ 1.4 MB per ball, allocated once.
pub const POSE_HISTORY_LEN: usize = 8192;

/// Which part of the timeline a [`PoseAt`] came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseTime {
    /// Interpolated between the two kept estimates around the requested time.
    Past,
    /// The last estimate itself.
    Now,
    /// Predicted from the last estimate by the filter's process model.
    Predicted,
}

impl PoseTime {
    /// A short lower-case name (`past`, `now`, `predicted`).
    pub fn name(&self) -> &'static str {
        match self {
            PoseTime::Past => "past",
            PoseTime::Now => "now",
            PoseTime::Predicted => "predicted",
        }
    }
}

/// A ball's pose at a requested time ([`crate::tracker::Tracker::pose_at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseAt {
    /// The time asked for, seconds (device time).
    pub t_s: f64,
    /// Which HiBall.
    pub ball: u8,
    /// The pose.
    pub world_from_ball: Isometry3<f64>,
    /// Velocity, world frame, m/s.
    pub velocity_m_per_s: Vector3<f64>,
    /// Angular velocity, ball frame, rad/s.
    pub angular_velocity_rad_per_s: Vector3<f64>,
    /// The 6×6 covariance of the position (m, world frame; rows 0–2) and the orientation (a
    /// ball-frame rotation vector about `world_from_ball.rotation`, rad; rows 3–5). Now and
    /// predicted: the filter's whole pose covariance (the multiple-model filter's combination,
    /// the models' spread included). Past: its diagonal, interpolated between the two kept
    /// estimates (the history keeps the variances each step has formed, not the whole
    /// covariance, which the filter forms only when asked).
    pub covariance: Matrix6<f64>,
    /// Past, now or predicted.
    pub time: PoseTime,
    /// The lock state of the estimate it comes from (past: the worse of the two around it, in
    /// the order locked, degraded, fresh, lost, not tracked; now and predicted: the last one).
    pub state: LockState,
}

impl PoseAt {
    /// Whether the estimate it comes from was in lock.
    pub fn locked(&self) -> bool {
        self.state == LockState::Locked
    }

    pub(crate) fn from_predicted(p: &PredictedState, ball: u8, t_s: f64, time: PoseTime, state: LockState) -> PoseAt {
        let c = &p.covariance;
        // state order [p, v, φ, ω]: the pose block is rows/columns 0–2 and 6–8
        const POSE: [usize; 6] = [0, 1, 2, 6, 7, 8];
        let covariance = Matrix6::from_fn(|r, k| c[(POSE[r], POSE[k])]);
        PoseAt { t_s, ball, world_from_ball: p.world_from_ball, velocity_m_per_s: p.velocity_m_per_s, angular_velocity_rad_per_s: p.angular_velocity_rad_per_s, covariance, time, state }
    }
}

/// One kept estimate.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Kept {
    pub t_s: f64,
    pub position_m: Vector3<f64>,
    pub rotation: UnitQuaternion<f64>,
    pub velocity_m_per_s: Vector3<f64>,
    pub angular_velocity_rad_per_s: Vector3<f64>,
    /// The position and orientation variances (the combined covariance's diagonal).
    pub variances: [f64; 6],
    pub state: LockState,
}

impl Default for Kept {
    fn default() -> Self {
        Kept { t_s: f64::NEG_INFINITY, position_m: Vector3::zeros(), rotation: UnitQuaternion::identity(), velocity_m_per_s: Vector3::zeros(), angular_velocity_rad_per_s: Vector3::zeros(), variances: [0.0; 6], state: LockState::NotTracked }
    }
}

/// A ring of the last [`POSE_HISTORY_LEN`] estimates, in time order, allocated once.
#[derive(Debug, Clone)]
pub(crate) struct PoseHistory {
    ring: Box<[Kept]>,
    /// Slot of the oldest kept estimate.
    head: usize,
    len: usize,
}

impl Default for PoseHistory {
    fn default() -> Self {
        PoseHistory { ring: vec![Kept::default(); POSE_HISTORY_LEN].into_boxed_slice(), head: 0, len: 0 }
    }
}

/// How bad a lock state is, for the worse of two.
fn badness(s: LockState) -> u8 {
    match s {
        LockState::Locked => 0,
        LockState::Degraded => 1,
        LockState::Fresh => 2,
        LockState::Lost => 3,
        LockState::NotTracked => 4,
    }
}

impl PoseHistory {
    /// Forget everything (the filter was replaced).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    fn at(&self, i: usize) -> &Kept {
        &self.ring[(self.head + i) % self.ring.len()]
    }

    /// The oldest and the newest kept estimate's times.
    pub fn span_s(&self) -> Option<(f64, f64)> {
        (self.len > 0).then(|| (self.at(0).t_s, self.at(self.len - 1).t_s))
    }

    /// Keep `k`: O(1). An estimate at the time of the newest replaces it; an earlier one (never
    /// made) is ignored.
    pub fn push(&mut self, k: Kept) {
        let cap = self.ring.len();
        if self.len > 0 {
            let last = (self.head + self.len - 1) % cap;
            if k.t_s == self.ring[last].t_s {
                self.ring[last] = k;
                return;
            }
            if !(k.t_s > self.ring[last].t_s) {
                return;
            }
        }
        if self.len == cap {
            self.ring[self.head] = k;
            self.head = (self.head + 1) % cap;
        } else {
            self.ring[(self.head + self.len) % cap] = k;
            self.len += 1;
        }
    }

    /// The pose at `t_s`, interpolated between the two kept estimates around it (linear in
    /// position, velocities and variances; slerp in orientation, on the shorter arc whatever the
    /// quaternions' signs). `None` outside the kept span.
    pub fn interpolate(&self, ball: u8, t_s: f64) -> Option<PoseAt> {
        let (first, last) = self.span_s()?;
        if !(t_s >= first && t_s <= last) {
            return None;
        }
        // the first kept estimate later than t_s (or the last)
        let (mut lo, mut hi) = (0usize, self.len - 1);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if self.at(mid).t_s > t_s {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        let b = *self.at(lo);
        let a = if lo == 0 { b } else { *self.at(lo - 1) };
        let span = b.t_s - a.t_s;
        let s = if span > 0.0 { ((t_s - a.t_s) / span).clamp(0.0, 1.0) } else { 1.0 };
        let lerp = |x: &Vector3<f64>, y: &Vector3<f64>| x + (y - x) * s;
        // slerp takes the shorter arc (it flips a quaternion whose dot product is negative);
        // two rotations exactly half a turn apart (never two estimates a cycle apart) take the
        // nearer estimate's.
        let rotation = a.rotation.try_slerp(&b.rotation, s, 1e-12).unwrap_or(if s < 0.5 { a.rotation } else { b.rotation });
        let mut covariance = Matrix6::zeros();
        for i in 0..6 {
            covariance[(i, i)] = a.variances[i] + (b.variances[i] - a.variances[i]) * s;
        }
        let state = if badness(a.state) >= badness(b.state) { a.state } else { b.state };
        Some(PoseAt {
            t_s,
            ball,
            world_from_ball: Isometry3::from_parts(Translation3::from(lerp(&a.position_m, &b.position_m)), rotation),
            velocity_m_per_s: lerp(&a.velocity_m_per_s, &b.velocity_m_per_s),
            angular_velocity_rad_per_s: lerp(&a.angular_velocity_rad_per_s, &b.angular_velocity_rad_per_s),
            covariance,
            time: PoseTime::Past,
            state,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(t_s: f64, rotation: UnitQuaternion<f64>) -> Kept {
        Kept { t_s, rotation, state: LockState::Locked, ..Kept::default() }
    }

    /// A quaternion and its negative are one rotation: interpolating between estimates whose
    /// quaternions have opposite signs takes the short way, never a turn the other way round.
    #[test]
    fn sign_flips_never_make_an_outlier() {
        let qa = UnitQuaternion::from_euler_angles(0.3, -1.2, 2.9);
        let qb = qa * UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.01));
        let flipped = UnitQuaternion::new_unchecked(-qb.into_inner());
        for b in [qb, flipped] {
            let mut h = PoseHistory::default();
            h.push(kept(0.0, qa));
            h.push(kept(1e-3, b));
            let mid = h.interpolate(0, 0.5e-3).unwrap();
            let d = qa.inverse() * mid.world_from_ball.rotation;
            let angle = 2.0 * d.imag().norm().atan2(d.w.abs());
            assert!((angle - 0.005).abs() < 1e-9, "{angle}");
        }
    }

    /// The ring keeps the newest estimates, in order, in fixed memory.
    #[test]
    fn the_ring_keeps_the_newest() {
        let mut h = PoseHistory::default();
        for i in 0..(POSE_HISTORY_LEN + 10) {
            h.push(kept(i as f64, UnitQuaternion::identity()));
        }
        assert_eq!(h.span_s(), Some((10.0, (POSE_HISTORY_LEN + 9) as f64)));
        assert!(h.interpolate(0, 9.5).is_none());
        assert_eq!(h.interpolate(0, 100.25).unwrap().t_s, 100.25);
        h.push(kept(5.0, UnitQuaternion::identity()));
        assert_eq!(h.span_s(), Some((10.0, (POSE_HISTORY_LEN + 9) as f64)), "an earlier estimate is ignored");
    }
}
