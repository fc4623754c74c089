//! Placing a recorded path under the HiBall ceiling.
//!
//! A recording's world frame and moving frame are its own: TUM and TUM-VI mocap worlds are
//! z up, a BVH world is y up; a Kinect's optical frame looks along its z axis, so its "up" is
//! −y. [`place_in_lab`] maps the path into the lab (world z up, crate conventions) and mounts
//! the ball on the moving body:
//!
//! `lab_from_ball(t) = lab_from_source · source_from_body(t) · body_from_ball`
//!
//! 1. **Up axis.** `lab_from_source`'s rotation is the minimal rotation taking the source's up
//!    axis onto +z (for `+y`: +90° about x, so y → z and z → −y; for `−z`: 180° about x).
//! 2. **Mounting** `body_from_ball` ([`Mounting::TopLensUp`]): the world's up direction seen
//!    from the body, `u_i = R_iᵀ ẑ`, is averaged over the samples, `ū = Σ u_i / |Σ u_i|` (the
//!    direction that minimises the mean squared chord to all `u_i`, i.e. maximises the mean
//!    cosine of the top lens's tilt from vertical), and `body_from_ball` is the
//!    minimal rotation (about `ẑ × ū`) taking the ball's z axis onto `ū`. The ball's top lens then
//!    points up on average; the remaining freedom, a twist about the ball's z, is left at zero.
//!    The ball's centre is at the body's origin (the recording's tracked point).
//! 3. **Centring.** The horizontal mean (or bounding-box centre) of the path is moved to the
//!    caller's point, normally the centre of the ceiling.
//! 4. **Height** (optional). The path is shifted vertically so its mean height is
//!    `head_height_m`; otherwise recorded heights are kept (mocap worlds have their origin on
//!    the floor).
//! 5. **Ceiling clearance** (optional). If the highest sample is above
//!    `ceiling_height_m − ceiling_margin_m`, the whole path is lowered by the excess. A rigid shift
//!    rather than per-sample clipping, which would put kinks (energy above 2 Hz) into the path.
//!
//! The returned [`Placement`] says what was applied, for the run's report.

use std::str::FromStr;

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use super::Trajectory;
use crate::error::{Error, Result};

/// Default clearance below the ceiling, metres. Chosen: each view's field is under 6° (paper
/// §4.1), so 0.5 m from the ceiling its footprint is ≈ 5 cm, less than one 7.6 cm LED period;
/// nearer than that the views starve of LEDs.
pub const DEFAULT_CEILING_MARGIN_M: f64 = 0.5;

/// The source world's up axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// +x up.
    PosX,
    /// −x up.
    NegX,
    /// +y up (BVH, many graphics tools).
    PosY,
    /// −y up.
    NegY,
    /// +z up (TUM, TUM-VI, the lab). The default.
    #[default]
    PosZ,
    /// −z up.
    NegZ,
}

impl UpAxis {
    /// The axis as a unit vector in the source frame.
    pub fn vector(self) -> Vector3<f64> {
        match self {
            UpAxis::PosX => Vector3::x(),
            UpAxis::NegX => -Vector3::x(),
            UpAxis::PosY => Vector3::y(),
            UpAxis::NegY => -Vector3::y(),
            UpAxis::PosZ => Vector3::z(),
            UpAxis::NegZ => -Vector3::z(),
        }
    }
    /// `"+x"`, `"-y"`, ...
    pub fn as_str(self) -> &'static str {
        match self {
            UpAxis::PosX => "+x",
            UpAxis::NegX => "-x",
            UpAxis::PosY => "+y",
            UpAxis::NegY => "-y",
            UpAxis::PosZ => "+z",
            UpAxis::NegZ => "-z",
        }
    }
}

impl FromStr for UpAxis {
    type Err = Error;
    /// `"+z"`, `"z"`, `"-y"`, ... (case-insensitive).
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s.trim().to_ascii_lowercase().as_str() {
            "+x" | "x" => UpAxis::PosX,
            "-x" => UpAxis::NegX,
            "+y" | "y" => UpAxis::PosY,
            "-y" => UpAxis::NegY,
            "+z" | "z" => UpAxis::PosZ,
            "-z" => UpAxis::NegZ,
            other => {
                return Err(Error::invalid("up axis", format!("{other:?}; expected one of +x -x +y -y +z -z")))
            }
        })
    }
}

/// Which horizontal centre of the path is moved to the target point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Centring {
    /// The mean of the samples' x and y. The default.
    #[default]
    Mean,
    /// The centre of the samples' x–y bounding box.
    BoundingBox,
}

/// How the ball is mounted on the recorded body.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Mounting {
    /// Minimal rotation so the top lens points up on average (see the module docs). Default.
    #[default]
    TopLensUp,
    /// The ball frame is the body frame.
    Identity,
    /// A given `body_from_ball` rotation.
    Given(UnitQuaternion<f64>),
}

/// Options of [`place_in_lab`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlaceOptions {
    /// The source world's up axis. Default +z.
    pub up_axis: UpAxis,
    /// Which centre is moved. Default the mean.
    pub centring: Centring,
    /// Lab point `(x, y)` the centre is moved to, metres (normally the ceiling's centre).
    pub centre_xy_m: [f64; 2],
    /// Set the path's mean height to this, metres (e.g. 1.7 for a standing head). Default None:
    /// keep the recorded heights.
    pub head_height_m: Option<f64>,
    /// How the ball is mounted. Default [`Mounting::TopLensUp`].
    pub mounting: Mounting,
    /// Lower the path if needed so it stays below `ceiling_height_m − ceiling_margin_m`, metres.
    /// Default None: no check.
    pub ceiling_height_m: Option<f64>,
    /// Clearance below the ceiling, metres. Default [`DEFAULT_CEILING_MARGIN_M`].
    pub ceiling_margin_m: f64,
}

impl Default for PlaceOptions {
    fn default() -> Self {
        PlaceOptions {
            up_axis: UpAxis::PosZ,
            centring: Centring::Mean,
            centre_xy_m: [0.0, 0.0],
            head_height_m: None,
            mounting: Mounting::TopLensUp,
            ceiling_height_m: None,
            ceiling_margin_m: DEFAULT_CEILING_MARGIN_M,
        }
    }
}

/// What [`place_in_lab`] applied.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// The whole world transform applied, `lab_from_source` (rotation, then translation).
    pub lab_from_source: Isometry3<f64>,
    /// Its rotation alone (the up-axis fix).
    pub world_rotation: UnitQuaternion<f64>,
    /// Its translation alone, metres (centring + height + ceiling shift).
    pub translation_m: Vector3<f64>,
    /// The mounting rotation applied on the right of every pose.
    pub body_from_ball: UnitQuaternion<f64>,
    /// The path's horizontal centre before moving it (after the up-axis rotation), metres.
    pub source_centre_xy_m: [f64; 2],
    /// How far the path was lowered to clear the ceiling, metres (0 if not needed).
    pub ceiling_shift_m: f64,
    /// Mean angle between the ball's top-lens axis and world up over the placed path, degrees.
    pub mean_tilt_deg: f64,
    /// Largest such angle, degrees.
    pub max_tilt_deg: f64,
    /// Lowest and highest ball-centre heights of the placed path, metres.
    pub height_range_m: [f64; 2],
}

/// Minimal rotation taking unit `from` onto unit `to` (180° about an axis ⟂ `from` if opposite).
fn minimal_rotation(from: &Vector3<f64>, to: &Vector3<f64>) -> UnitQuaternion<f64> {
    match UnitQuaternion::rotation_between(from, to) {
        Some(q) => q,
        None => {
            // opposite (or degenerate): any axis perpendicular to `from`
            let helper = if from.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
            let axis = Unit::new_normalize(from.cross(&helper));
            UnitQuaternion::from_axis_angle(&axis, std::f64::consts::PI)
        }
    }
}

/// The up-axis rotation `lab_from_source` (see the module docs).
pub fn up_axis_rotation(up: UpAxis) -> UnitQuaternion<f64> {
    match up {
        UpAxis::PosZ => UnitQuaternion::identity(),
        UpAxis::NegZ => UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        other => minimal_rotation(&other.vector(), &Vector3::z()),
    }
}

/// Place a recorded path in the lab (see the module docs). Returns the placed path, whose body
/// frame is the ball frame, and what was applied.
pub fn place_in_lab(traj: &Trajectory, opts: &PlaceOptions) -> Result<(Trajectory, Placement)> {
    traj.validate("trajectory")?;
    if !opts.centre_xy_m.iter().all(|x| x.is_finite()) {
        return Err(Error::invalid("centre_xy_m", "must be finite"));
    }
    if let Some(h) = opts.head_height_m {
        if !h.is_finite() {
            return Err(Error::invalid("head_height_m", format!("{h} is not finite")));
        }
    }
    if !(opts.ceiling_margin_m.is_finite() && opts.ceiling_margin_m >= 0.0) {
        return Err(Error::invalid("ceiling_margin_m", format!("{} must be ≥ 0", opts.ceiling_margin_m)));
    }
    let world_rotation = up_axis_rotation(opts.up_axis);
    let rotated: Vec<Isometry3<f64>> = traj.poses.iter().map(|p| world_rotation * p).collect();
    let n = rotated.len() as f64;

    let body_from_ball = match opts.mounting {
        Mounting::Identity => UnitQuaternion::identity(),
        Mounting::Given(q) => q,
        Mounting::TopLensUp => {
            let sum: Vector3<f64> = rotated.iter().map(|p| p.rotation.inverse_transform_vector(&Vector3::z())).sum();
            let len = sum.norm() / n;
            if len < 0.1 {
                return Err(Error::invalid(
                    "trajectory",
                    format!(
                        "the world's up direction seen from the body averages to length {len:.3} (of 1): the \
                         body tumbles, so no mounting keeps the top lens up on average; give one"
                    ),
                ));
            }
            minimal_rotation(&Vector3::z(), &(sum / sum.norm()))
        }
    };

    let xs = rotated.iter().map(|p| p.translation.vector.x);
    let ys = rotated.iter().map(|p| p.translation.vector.y);
    let centre = match opts.centring {
        Centring::Mean => [xs.sum::<f64>() / n, ys.sum::<f64>() / n],
        Centring::BoundingBox => {
            let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
            let (y0, y1) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
            [0.5 * (x0 + x1), 0.5 * (y0 + y1)]
        }
    };
    let mean_z = rotated.iter().map(|p| p.translation.vector.z).sum::<f64>() / n;
    let max_z = rotated.iter().map(|p| p.translation.vector.z).fold(f64::NEG_INFINITY, f64::max);
    let dz = opts.head_height_m.map_or(0.0, |h| h - mean_z);
    let mut ceiling_shift_m = 0.0;
    if let Some(c) = opts.ceiling_height_m {
        if !c.is_finite() {
            return Err(Error::invalid("ceiling_height_m", format!("{c} is not finite")));
        }
        let limit = c - opts.ceiling_margin_m;
        if max_z + dz > limit {
            ceiling_shift_m = max_z + dz - limit;
        }
    }
    let translation_m = Vector3::new(opts.centre_xy_m[0] - centre[0], opts.centre_xy_m[1] - centre[1], dz - ceiling_shift_m);
    let shift = Translation3::from(translation_m);
    let lab_from_source = Isometry3::from_parts(shift, world_rotation);
    let mounting = Isometry3::from_parts(Translation3::identity(), body_from_ball);
    let poses: Vec<Isometry3<f64>> = rotated.iter().map(|p| shift * p * mounting).collect();

    let mut tilt_sum = 0.0;
    let mut max_tilt = 0.0f64;
    let (mut h0, mut h1) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in &poses {
        let up = p.rotation * Vector3::z();
        let tilt = up.z.clamp(-1.0, 1.0).acos().to_degrees();
        tilt_sum += tilt;
        max_tilt = max_tilt.max(tilt);
        h0 = h0.min(p.translation.vector.z);
        h1 = h1.max(p.translation.vector.z);
    }
    let mut out = Trajectory { t_s: traj.t_s.clone(), poses };
    out.make_quaternions_continuous();
    let placement = Placement {
        lab_from_source,
        world_rotation,
        translation_m,
        body_from_ball,
        source_centre_xy_m: centre,
        ceiling_shift_m,
        mean_tilt_deg: tilt_sum / n,
        max_tilt_deg: max_tilt,
        height_range_m: [h0, h1],
    };
    Ok((out, placement))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A y-up path whose body looks along its own z (like a camera), tilted 20° on average.
    fn camera_path_y_up() -> Trajectory {
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 20f64.to_radians());
        let t: Vec<f64> = (0..200).map(|k| k as f64 * 0.01).collect();
        let poses = t
            .iter()
            .map(|&t| {
                // source world y up; body frame "camera": up = -y_body
                let yaw = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 2.0 * t);
                let wob = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1 * (9.0 * t).sin());
                Isometry3::from_parts(Translation3::new(5.0 + t, 1.6 + 0.05 * t, -3.0), yaw * tilt * wob)
            })
            .collect();
        Trajectory::new(t, poses).unwrap()
    }

    #[test]
    fn up_axis_rotations() {
        for up in [UpAxis::PosX, UpAxis::NegX, UpAxis::PosY, UpAxis::NegY, UpAxis::PosZ, UpAxis::NegZ] {
            let r = up_axis_rotation(up);
            assert!((r * up.vector() - Vector3::z()).norm() < 1e-12, "{up:?}");
            assert_eq!(up.as_str().parse::<UpAxis>().unwrap(), up);
        }
        let r = up_axis_rotation(UpAxis::PosY);
        assert!((r * Vector3::z() - (-Vector3::y())).norm() < 1e-12);
        assert!("up".parse::<UpAxis>().is_err());
    }

    #[test]
    fn top_lens_points_up_on_average_and_path_is_centred() {
        let tr = camera_path_y_up();
        let opts = PlaceOptions {
            up_axis: UpAxis::PosY,
            centre_xy_m: [2.0, 3.0],
            head_height_m: Some(1.7),
            ..Default::default()
        };
        let (out, pl) = place_in_lab(&tr, &opts).unwrap();
        let n = out.len() as f64;
        // the mounting maximises the mean cosine of the top lens's tilt: any other nearby
        // mounting does worse
        let mean_cos = |extra: UnitQuaternion<f64>| {
            out.poses.iter().map(|p| (p.rotation * extra * Vector3::z()).z).sum::<f64>() / n
        };
        let best = mean_cos(UnitQuaternion::identity());
        assert!(best > 0.99, "{best}");
        for axis in [Vector3::x_axis(), Vector3::y_axis(), Unit::new_normalize(Vector3::new(1.0, -1.0, 0.0))] {
            for a in [-0.02, 0.02] {
                assert!(mean_cos(UnitQuaternion::from_axis_angle(&axis, a)) < best);
            }
        }
        let mx = out.poses.iter().map(|p| p.translation.vector.x).sum::<f64>() / n;
        let my = out.poses.iter().map(|p| p.translation.vector.y).sum::<f64>() / n;
        let mz = out.poses.iter().map(|p| p.translation.vector.z).sum::<f64>() / n;
        assert!((mx - 2.0).abs() < 1e-9 && (my - 3.0).abs() < 1e-9 && (mz - 1.7).abs() < 1e-9);
        // the original y-up height variation became z variation
        assert!((pl.height_range_m[1] - pl.height_range_m[0] - 0.05 * 1.99).abs() < 1e-9);
        assert!(pl.mean_tilt_deg < 10.0 && pl.ceiling_shift_m == 0.0);
        // the mounting is a minimal rotation: it takes ball z onto the mean up seen from the body
        let twist_axis = pl.body_from_ball.axis().map(|a| a.z.abs()).unwrap_or(0.0);
        assert!(twist_axis < 1e-9, "minimal rotation has no twist about z");
    }

    #[test]
    fn ceiling_clearance_lowers_the_path_rigidly() {
        let tr = camera_path_y_up();
        let opts = PlaceOptions {
            up_axis: UpAxis::PosY,
            head_height_m: Some(2.6),
            ceiling_height_m: Some(2.9),
            ceiling_margin_m: 0.5,
            ..Default::default()
        };
        let (out, pl) = place_in_lab(&tr, &opts).unwrap();
        assert!(pl.ceiling_shift_m > 0.0);
        assert!((pl.height_range_m[1] - 2.4).abs() < 1e-9);
        let (free, _) = place_in_lab(&tr, &PlaceOptions { ceiling_height_m: None, ..opts }).unwrap();
        let d = free.poses[7].translation.vector - out.poses[7].translation.vector;
        assert!((d.z - pl.ceiling_shift_m).abs() < 1e-12 && d.x.abs() < 1e-12);
    }

    #[test]
    fn tumbling_body_is_an_error() {
        let t: Vec<f64> = (0..400).map(|k| k as f64 * 0.01).collect();
        let poses = t
            .iter()
            .map(|&t| {
                Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), t * std::f64::consts::PI),
                )
            })
            .collect();
        let tr = Trajectory::new(t, poses).unwrap();
        let e = place_in_lab(&tr, &PlaceOptions::default()).unwrap_err();
        assert!(e.to_string().contains("tumbles"), "{e}");
        assert!(place_in_lab(&tr, &PlaceOptions { mounting: Mounting::Identity, ..Default::default() }).is_ok());
    }
}
