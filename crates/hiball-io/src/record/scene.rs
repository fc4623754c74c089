//! What a person looks at, in Foxglove's well-known schemas (<https://docs.foxglove.dev>, the
//! protobuf types and descriptors the [`foxglove`] crate ships): each ball's pose as a
//! `foxglove.FrameTransform` (`world` → `ball<N>`) and a `foxglove.PoseInFrame`, the LEDs as a
//! `foxglove.SceneUpdate` of spheres coloured by autocalibration confidence, and each ball's
//! uncertainty and lock as a [`BallStatus`] to plot. The recorder writes them beside its own
//! channels and `hiball serve --foxglove-port` publishes them live; both build them here.

use foxglove::messages::{Color, FrameTransform, Pose, PoseInFrame, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Vector3};
use foxglove::messages::Timestamp;

use hiball_tracking::filter::LedDatabase;
use hiball_tracking::tracker::{Estimate, Tracker};

use super::proto::BallStatus;

/// The world frame's id (the ceiling's frame, metres).
pub const WORLD_FRAME: &str = "world";
/// Topic of the balls' frame transforms (`foxglove.FrameTransform`).
pub const TOPIC_TF: &str = "/tf";
/// Topic of the LED scene (`foxglove.SceneUpdate`).
pub const TOPIC_LED_SCENE: &str = "/hiball/led_scene";
/// Diameter of an LED's sphere in the scene, metres (for the eye only).
pub const LED_SPHERE_DIAMETER_M: f64 = 0.02;

/// Frame id of ball `b`.
pub fn ball_frame(b: usize) -> String {
    format!("ball{b}")
}
/// Topic of ball `b`'s pose (`foxglove.PoseInFrame`).
pub fn topic_pose(b: usize) -> String {
    format!("/hiball/ball{b}/pose")
}
/// Topic of ball `b`'s status ([`BallStatus`], for plots).
pub fn topic_status(b: usize) -> String {
    format!("/hiball/ball{b}/status")
}

/// Unix nanoseconds as a Foxglove timestamp.
pub fn timestamp(unix_ns: u64) -> Timestamp {
    let sec = (unix_ns / 1_000_000_000).min(u32::MAX as u64) as u32;
    Timestamp::new(sec, (unix_ns % 1_000_000_000) as u32)
}

fn pose_of(e: &Estimate) -> Pose {
    let p = e.world_from_ball.translation.vector;
    let q = e.world_from_ball.rotation;
    Pose { position: Some(Vector3 { x: p.x, y: p.y, z: p.z }), orientation: Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }) }
}

/// `world` → `ball<N>` for estimate `e`.
pub fn frame_transform(e: &Estimate, unix_ns: u64) -> FrameTransform {
    let pose = pose_of(e);
    FrameTransform { timestamp: Some(timestamp(unix_ns)), parent_frame_id: WORLD_FRAME.into(), child_frame_id: ball_frame(e.ball as usize), translation: pose.position, rotation: pose.orientation }
}

/// Estimate `e`'s pose in the world frame.
pub fn pose_in_frame(e: &Estimate, unix_ns: u64) -> PoseInFrame {
    PoseInFrame { timestamp: Some(timestamp(unix_ns)), frame_id: WORLD_FRAME.into(), pose: Some(pose_of(e)) }
}

/// Ball `e.ball`'s uncertainty and lock after estimate `e`.
pub fn ball_status(e: &Estimate, tracker: &Tracker) -> BallStatus {
    let orientation_std_rad = tracker
        .filter(e.ball as usize)
        .map(|f| {
            let v = f.variances();
            (6..9).map(|i| v[i].max(0.0).sqrt()).fold(0.0, f64::max)
        })
        .unwrap_or(f64::NAN);
    BallStatus { t_s: e.t_s, position_std_m: e.position_std_m, orientation_std_rad, locked: e.locked, kind: e.kind.code() as u32 }
}

/// The colour of an LED whose position standard deviation is `sigma_m`, against the
/// design's `design_sigma_m`: green when autocalibration has pinned it down (σ → 0), through
/// yellow, to red at the design's uncertainty or more.
pub fn confidence_color(sigma_m: f64, design_sigma_m: f64) -> Color {
    let t = if design_sigma_m > 0.0 && sigma_m.is_finite() { (sigma_m / design_sigma_m).clamp(0.0, 1.0) } else { 1.0 };
    Color { r: (2.0 * t).min(1.0), g: (2.0 * (1.0 - t)).min(1.0), b: 0.0, a: 1.0 }
}

/// The LED database as one scene entity (`leds`, in the world frame): a sphere per LED at its
/// estimated position, coloured by [`confidence_color`] of its RMS position standard deviation
/// (`√(trace/3)`); it replaces the previous one.
pub fn led_scene(leds: &LedDatabase, design_sigma_m: f64, unix_ns: u64) -> SceneUpdate {
    let d = LED_SPHERE_DIAMETER_M;
    let spheres = leds
        .leds()
        .iter()
        .map(|l| {
            let p = l.position_m;
            let sigma_m = (l.covariance_m2.trace().max(0.0) / 3.0).sqrt();
            SpherePrimitive {
                pose: Some(Pose { position: Some(Vector3 { x: p.x, y: p.y, z: p.z }), orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }) }),
                size: Some(Vector3 { x: d, y: d, z: d }),
                color: Some(confidence_color(sigma_m, design_sigma_m)),
            }
        })
        .collect();
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![SceneEntity { timestamp: Some(timestamp(unix_ns)), frame_id: WORLD_FRAME.into(), id: "leds".into(), spheres, ..SceneEntity::default() }],
    }
}

/// Publishes at most one status per ball every `every_s` of hardware time (a person needs no
/// more; the full-rate estimates are on `/hiball/estimate`).
#[derive(Debug, Clone)]
pub struct Decimator {
    every_s: f64,
    next_s: Vec<f64>,
}

impl Decimator {
    /// One slot per ball, each due at once.
    pub fn new(every_s: f64) -> Self {
        Decimator { every_s, next_s: Vec::new() }
    }
    /// Whether ball `b`'s estimate at `t_s` is due (and if so, the next is `every_s` later).
    pub fn due(&mut self, b: usize, t_s: f64) -> bool {
        if self.next_s.len() <= b {
            self.next_s.resize(b + 1, f64::NEG_INFINITY);
        }
        if t_s >= self.next_s[b] {
            self.next_s[b] = t_s + self.every_s;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn confidence_runs_from_green_to_red() {
        let g = confidence_color(0.0, 0.01);
        assert_eq!((g.r, g.g), (0.0, 1.0));
        let y = confidence_color(0.005, 0.01);
        assert_eq!((y.r, y.g), (1.0, 1.0));
        let r = confidence_color(0.02, 0.01);
        assert_eq!((r.r, r.g), (1.0, 0.0));
        assert_eq!(confidence_color(f64::NAN, 0.01).g, 0.0);
    }

    #[test]
    fn decimator_passes_one_per_period_per_ball() {
        let mut d = Decimator::new(0.01);
        let passed: Vec<bool> = [0.0, 0.004, 0.0101, 0.015, 0.0202].iter().map(|&t| d.due(0, t)).collect();
        assert_eq!(passed, [true, false, true, false, true]);
        assert!(d.due(1, 0.004));
    }

    #[test]
    fn timestamps_split_seconds_and_nanoseconds() {
        let t = timestamp(1_700_000_000_123_456_789);
        assert_eq!((t.sec(), t.nsec()), (1_700_000_000, 123_456_789));
    }
}
