//! LED and view selection (paper §5.3).
//!
//! "At each estimation cycle, the next of the 26 possible views is chosen randomly. Four points
//! corresponding to the corners of the LEPD sensor associated with that view are projected into the
//! world using the 3×4 viewing matrix for that view, along with the current estimates of the HiBall
//! pose. [...] The intersection of these rays and the approximate plane of the ceiling determines a
//! 2-D bounding box on the ceiling, within which are the candidate LEDs for the current view. One of
//! the candidate LEDs is then chosen in a least-recently-used fashion to ensure a diversity of
//! constraints." (§5.3)
//!
//! Only the *estimated* pose and LED positions are used — never the truth. A view whose footprint
//! holds no usable LED is skipped at no cost (no measurement cycle is spent on it); candidates the
//! LED pulse limits would refuse now are skipped too.

use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hiball_models::ball::{CameraModel, ViewId, NUM_VIEWS};
use hiball_models::ceiling::{Ceiling, LedId};

/// The four corners of `view`'s LEPD projected through `camera` and `world_from_ball` onto the
/// ceiling plane `z = height_m` (§5.3), as world `(x, y)`; `None` if any corner's ray does not
/// rise to the plane (the view looks sideways or down).
pub fn view_footprint_on_ceiling(camera: &CameraModel, view: ViewId, world_from_ball: &Isometry3<f64>, height_m: f64) -> Option<[[f64; 2]; 4]> {
    let mut out = [[0.0; 2]; 4];
    for (k, uv) in camera.lepd_corners_uv(view).iter().enumerate() {
        let (origin_in_ball, dir_in_ball) = camera.ray_in_ball(view, *uv);
        let origin = world_from_ball * origin_in_ball;
        let dir: Vector3<f64> = world_from_ball.rotation * dir_in_ball.into_inner();
        if dir.z <= 1e-9 {
            return None;
        }
        let s = (height_m - origin.z) / dir.z;
        if s <= 0.0 {
            return None;
        }
        out[k] = [origin.x + s * dir.x, origin.y + s * dir.y];
    }
    Some(out)
}

/// The axis-aligned bounding box of a footprint, enlarged by `margin_m` on every side.
pub fn footprint_box(corners: &[[f64; 2]; 4], margin_m: f64) -> ([f64; 2], [f64; 2]) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for c in corners {
        for a in 0..2 {
            lo[a] = lo[a].min(c[a] - margin_m);
            hi[a] = hi[a].max(c[a] + margin_m);
        }
    }
    (lo, hi)
}

/// Selection tunables.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectParams {
    /// Keep only candidates whose predicted image lies within this fraction of the LEPD's
    /// half-side, so that pose error does not push the LED off the active area. Default 0.85.
    pub usable_fraction: f64,
    /// Enlarge each footprint's bounding box by this much, metres, for LED position error.
    /// Default 0.01 m.
    pub footprint_margin_m: f64,
}

impl Default for SelectParams {
    fn default() -> Self {
        SelectParams { usable_fraction: 0.85, footprint_margin_m: 0.01 }
    }
}

/// One selection: flash `led`, read `view`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Choice {
    /// The view to read.
    pub view: ViewId,
    /// The LED to flash.
    pub led: LedId,
}

/// The selector of one HiBall: a random view order and least-recently-used LEDs.
#[derive(Debug, Clone)]
pub struct Selector {
    rng: ChaCha8Rng,
    last_used_s: Vec<f64>,
    scratch: Vec<LedId>,
    params: SelectParams,
    /// Views tried that had no usable candidate, for statistics.
    pub empty_views: u64,
    /// Views to pass over (bit `i` for view `i`), e.g. views the tracker found blocked.
    skip_views: u32,
}

impl Selector {
    /// A selector for a ceiling of `n_leds` LEDs, its random view order seeded by `seed`.
    pub fn new(n_leds: usize, seed: u64, params: SelectParams) -> Self {
        Selector { rng: ChaCha8Rng::seed_from_u64(seed), last_used_s: vec![f64::NEG_INFINITY; n_leds], scratch: Vec::with_capacity(256), params, empty_views: 0, skip_views: 0 }
    }

    /// Record that `led` was flashed at `t_s`.
    pub fn mark_used(&mut self, led: LedId, t_s: f64) {
        if let Some(t) = self.last_used_s.get_mut(led.0 as usize) {
            *t = t_s;
        }
    }

    /// Pass over the views whose bit is set in `mask` (bit `i` for view `i`) until it is changed.
    pub fn set_skip_views(&mut self, mask: u32) {
        self.skip_views = mask;
    }

    /// Choose the next view (uniformly at random among those not yet tried this cycle) and, in its
    /// footprint, the least-recently-used LED that `available` allows and whose predicted image
    /// lies well inside the LEPD. Views with no such LED are skipped; `None` when no view has one.
    /// `led_position_m(id)` gives the current *estimate* of an LED's position.
    #[allow(clippy::too_many_arguments)]
    pub fn choose(
        &mut self,
        camera: &CameraModel,
        world_from_ball: &Isometry3<f64>,
        ceiling: &Ceiling,
        lepd_half_side_m: f64,
        led_position_m: impl Fn(LedId) -> Point3<f64>,
        mut available: impl FnMut(LedId) -> bool,
    ) -> Option<Choice> {
        let mut order: [u8; NUM_VIEWS] = std::array::from_fn(|i| i as u8);
        let limit = self.params.usable_fraction * lepd_half_side_m;
        for tried in 0..NUM_VIEWS {
            let k = self.rng.gen_range(tried..NUM_VIEWS);
            order.swap(tried, k);
            let view = ViewId(order[tried]);
            if self.skip_views & (1 << view.0) != 0 {
                continue;
            }
            let Some(corners) = view_footprint_on_ceiling(camera, view, world_from_ball, ceiling.height_m()) else {
                self.empty_views += 1;
                continue;
            };
            let (lo, hi) = footprint_box(&corners, self.params.footprint_margin_m);
            self.scratch.clear();
            ceiling.leds_in_box(lo, hi, &mut self.scratch);
            let mut best: Option<(f64, LedId)> = None;
            for &led in &self.scratch {
                let t_used = self.last_used_s[led.0 as usize];
                if best.is_some_and(|(t, _)| t_used >= t) {
                    continue;
                }
                let led_in_ball = world_from_ball.inverse_transform_point(&led_position_m(led));
                let Some(uv) = camera.project(view, &led_in_ball) else { continue };
                if uv[0].abs() > limit || uv[1].abs() > limit || !available(led) {
                    continue;
                }
                best = Some((t_used, led));
            }
            match best {
                Some((_, led)) => return Some(Choice { view, led }),
                None => self.empty_views += 1,
            }
        }
        None
    }
}
