//! Which views see which LEDs from a pose: the footprint of each view on the ceiling (the
//! projection of its LEPD's four corners, §5.3) and, over a grid of poses in the room, the
//! distribution of how many views see LEDs and how many LEDs each sees (`hiball lab --coverage`).

use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hiball_models::ball::{CameraModel, HiBall, TrueOptics, ViewId, NUM_VIEWS};
use hiball_tracking::select::{footprint_box, view_footprint_on_ceiling};
use hiball_models::ceiling::{Ceiling, LedId};

/// For one pose, count per view the LEDs (at `led_positions_m`) that `optics` images onto that
/// view's LEPD. Candidates come from the ceiling's spatial index over each view's footprint,
/// enlarged by `margin_m` (for LED position errors and optical nonlinearity), so the cost does not
/// grow with the ceiling's size.
#[allow(clippy::too_many_arguments)]
pub fn views_seeing_leds(
    ceiling: &Ceiling,
    led_positions_m: &[Point3<f64>],
    camera: &CameraModel,
    optics: &TrueOptics,
    world_from_ball: &Isometry3<f64>,
    margin_m: f64,
    counts: &mut [u32; NUM_VIEWS],
    scratch: &mut Vec<LedId>,
) {
    let height_m = ceiling.height_m();
    for (v, count) in counts.iter_mut().enumerate() {
        *count = 0;
        let view = ViewId(v as u8);
        let Some(corners) = view_footprint_on_ceiling(camera, view, world_from_ball, height_m) else { continue };
        let (lo, hi) = footprint_box(&corners, margin_m);
        scratch.clear();
        ceiling.leds_in_box(lo, hi, scratch);
        for led in scratch.iter() {
            let led_in_ball = world_from_ball.inverse_transform_point(&led_positions_m[led.0 as usize]);
            if optics.image(view, &led_in_ball).is_some() {
                *count += 1;
            }
        }
    }
}

/// The grid of poses over which coverage is computed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoverageOptions {
    /// Heights of the ball centre above the floor, metres. Default: standing head height 1.7 m
    /// and crouching 1.0 m.
    pub heights_m: Vec<f64>,
    /// Grid spacing across the room, metres.
    pub grid_step_m: f64,
    /// Keep grid points at least this far inside the ceiling's outline, metres.
    pub inset_m: f64,
    /// Random yaw per pose (uniform over a full turn) from this seed; top lens up.
    pub seed: u64,
    /// Footprint margin for the candidate search, metres.
    pub margin_m: f64,
}

impl Default for CoverageOptions {
    fn default() -> Self {
        CoverageOptions { heights_m: vec![1.7, 1.0], grid_step_m: 0.25, inset_m: 0.0, seed: 1, margin_m: 0.05 }
    }
}

/// Coverage over a grid of poses: for each pose, its position, yaw and the LED count per view.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Coverage {
    /// Ball position per pose, world metres.
    pub positions_m: Vec<[f64; 3]>,
    /// Yaw per pose, radians.
    pub yaw_rad: Vec<f64>,
    /// LEDs seen per view, per pose.
    pub leds_per_view: Vec<[u32; NUM_VIEWS]>,
}

impl Coverage {
    /// Evaluate every grid pose that lies under the ceiling (some LED within half a grid step
    /// above it), with a random yaw and the top lens up.
    pub fn compute(ceiling: &Ceiling, led_positions_m: &[Point3<f64>], ball: &HiBall, optics: &TrueOptics, opts: &CoverageOptions) -> Coverage {
        let camera = CameraModel::pinhole(ball);
        let (lo, hi) = ceiling.bounds_xy();
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        let step = opts.grid_step_m.max(1e-3);
        let mut out = Coverage { positions_m: vec![], yaw_rad: vec![], leds_per_view: vec![] };
        let mut scratch = Vec::new();
        let mut counts = [0u32; NUM_VIEWS];
        for &z in &opts.heights_m {
            let mut y = lo[1] + opts.inset_m + 0.5 * step;
            while y <= hi[1] - opts.inset_m {
                let mut x = lo[0] + opts.inset_m + 0.5 * step;
                while x <= hi[0] - opts.inset_m {
                    scratch.clear();
                    ceiling.leds_in_box([x - 0.5 * step, y - 0.5 * step], [x + 0.5 * step, y + 0.5 * step], &mut scratch);
                    if !scratch.is_empty() {
                        let yaw = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
                        let pose = Isometry3::from_parts(Point3::new(x, y, z).into(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw));
                        views_seeing_leds(ceiling, led_positions_m, &camera, optics, &pose, opts.margin_m, &mut counts, &mut scratch);
                        out.positions_m.push([x, y, z]);
                        out.yaw_rad.push(yaw);
                        out.leds_per_view.push(counts);
                    }
                    x += step;
                }
                y += step;
            }
        }
        out
    }
}
