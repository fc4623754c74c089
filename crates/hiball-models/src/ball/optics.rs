//! The HiBall's *true* optics: what the simulator treats as physical truth (paper §5.1, §6.2).
//!
//! A [`TrueOptics`] is one manufactured HiBall: the design geometry of [`HiBall::design`] moved by
//! small per-unit placement errors, plus a smooth per-view nonlinearity that a pinhole camera
//! cannot represent (§5.1: "nonlinearities in the silicon sensor and distortions in the lens (such
//! as spherical aberration) cause significant deviations from a simple pinhole camera model").
//! The runtime camera model ([`crate::ball::camera`]) must recover from those deviations through its
//! 25×25 table; the tracker never sees this struct.
//!
//! # The image of an LED in one view ([`TrueOptics::image`])
//! With lens centre `c`, outward lens axis `a`, LEPD centre `p₀`, axes `x, y` and inward normal `n`,
//! half-side `h`:
//! 1. `q = led − c`. The LED must be in front of the lens face: `a·q > 0`, else not seen (a point
//!    behind a lens face is never seen through that lens).
//! 2. **Lens distortion** (radial about the *lens* axis, odd terms of third and fifth order in
//!    the field angle `θ` between `q` and `a`): the apparent direction is
//!    `q' = (a·q)·a + (1 + κ₃·tan²θ + κ₅·tan⁴θ)·q⊥`, i.e.
//!    `tan θ' = tan θ·(1 + κ₃ tan²θ + κ₅ tan⁴θ)`. This stands for the centroid shift of the blur
//!    spot of a plano-convex singlet (spherical aberration and its off-axis relatives), which grows
//!    steeply with field angle: negligible for the primary views (θ ≤ 2.5°) and large for the
//!    oblique secondary views, whose whole field is 27–32° off the lens axis. Costs no
//!    transcendental function.
//! 3. The ray `c − t·q'` (`t > 0`) meets the LEPD plane at `t = n·(c − p₀) / n·q'`; the physical
//!    landing point `(u, v)` must lie in the active area `|u|, |v| ≤ h`, else not seen.
//! 4. **LEPD nonlinearity** (pincushion type, the classic distortion of lateral-effect
//!    photodiodes, largest in the corners): the reported centroid is
//!    `u_m = u·(1 + γᵤ·v²/h²)`, `v_m = v·(1 + γᵥ·u²/h²)`.
//! 5. `collecting_area = π r²·cos θ·η(θ)` (aperture seen from the LED, times the vignetting `η`
//!    of the counterbore: the overlap of two circles of radius `r` offset by
//!    `bore_depth·tan θ`), and `cos_incidence = n·q̂'`.
//!
//! The spot's finite size is not modelled (a centroid near the edge of the active area would in
//! truth be pulled inward as part of the spot falls off).
//!
//! # Per-unit differences ([`TrueOptics::unit`]), each an independent normal draw
//! | quantity | σ | reasoning (all chosen) |
//! |---|---|---|
//! | lens centre, each axis | 25 µm | seating of a lens in a milled counterbore, ±50 µm (2σ) |
//! | lens axis tilt, two axes | 0.2° | seating tilt; moves the distortion centre and vignetting |
//! | LEPD centre in its plane, each axis | 30 µm | die in package plus package on the flex board |
//! | LEPD centre along its normal | 30 µm | "focal distance" error: board and adhesive thickness |
//! | LEPD rotation about its normal | 0.3° | placement of the package on the board |
//! | LEPD tilt, two axes | 0.2° | board seating against the face |
//! | lens `κ₃`, `κ₅` | 10 % of design | glass and radius tolerance of the singlet |
//! | LEPD `γᵤ`, `γᵥ` | 15 % of design | sheet-resistance and electrode variation between dies |
//!
//! The "focal distance errors" are the axial components of the lens and LEPD placement errors: for
//! a thin lens the chief ray through the centre is undeviated whatever its focal length, so only
//! the lens-to-LEPD distance matters, and it scales the image.
//!
//! # Magnitudes of the nonlinearity (figures from the tests, unit seed 2001)
//! - Lens `[κ₃, κ₅]` = [`LENS_RADIAL_K`] = `[0.06, 0.2]` (chosen, so that the lens's share of the
//!   secondary views' error is a noticeable fraction of the LEPD's, as §5.1 names both). It moves
//!   the secondary views' centres by about 1° (0.8 mm on the LEPD) from the undistorted chief ray,
//!   which the fitted 3×4 absorbs entirely (a smooth shift and stretch over a 5° field is nearly
//!   projective); what is left after the fit is its curvature: 21″ RMS and 74″ at worst on the
//!   secondary views, 0.3″ on the primary ones. A third-order term alone is absorbed almost
//!   completely at a 30° field angle (κ₃ = 0.06 alone leaves 6″), hence the fifth-order term.
//! - LEPD `γ` = [`LEPD_PINCUSHION`] = 0.05 (chosen; duo-lateral PSDs are specified to a small
//!   fraction of a per cent near their centre and degrade to a few per cent towards the edges):
//!   100 µm in each axis at the corners before any fit; after the best linear fit the residual is
//!   about `0.17·γ·h` RMS = 17 µm (1.3′ at 47 mm) and up to `⅔·γ·h` = 67 µm (3.3% of the
//!   half-width, 5′) in the corners. Alone it leaves the fitted pinhole 106″ RMS, 394″ at worst on
//!   the primary views.
//!
//! Together the fitted pinhole alone misses by 110″ RMS (1.8′) and 462″ (7.7′) at worst, and the
//! 25×25 table brings that down to 2.7″ RMS, a 40-fold reduction. Its worst case, 65″, is in the
//! extreme corners, where the pincushion pushes the measured point past the table's edge and the
//! lookup is clamped; inside 90% of the side the table leaves 0.5″ RMS, 1.6″ at worst. The design
//! pinhole, which knows nothing of the unit, misses by 2,900″ RMS.
//!
//! [`HiBall::design`]: crate::ball::HiBall::design

// `!(x > 0.0)` is meant: it is also true for NaN, which must be rejected too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Point3, Rotation3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::geometry::{HiBall, LENS_BORE_DEPTH_M, VIEW_TOPOLOGY};
use super::{ViewId, NUM_LENSES, NUM_LEPDS, NUM_VIEWS};
use crate::{Error, Result};

/// Design lens distortion coefficients `[κ₃, κ₅]` in `tan θ' = tan θ·(1 + κ₃ tan²θ + κ₅ tan⁴θ)`
/// (chosen, see the module docs).
pub const LENS_RADIAL_K: [f64; 2] = [0.06, 0.2];
/// Design LEPD pincushion coefficient `γ` in `u_m = u·(1 + γ v²/h²)` (chosen, see the module docs).
pub const LEPD_PINCUSHION: f64 = 0.05;

/// σ of each axis of a lens centre's placement error, metres.
pub const LENS_CENTRE_SIGMA_M: f64 = 25e-6;
/// σ of each of the two tilts of a lens axis, radians (0.2°).
pub const LENS_TILT_SIGMA_RAD: f64 = 0.2 * std::f64::consts::PI / 180.0;
/// σ of each axis of a LEPD centre's placement error (in plane and along the normal), metres.
pub const LEPD_CENTRE_SIGMA_M: f64 = 30e-6;
/// σ of a LEPD's rotation about its normal, radians (0.3°).
pub const LEPD_ROTATION_SIGMA_RAD: f64 = 0.3 * std::f64::consts::PI / 180.0;
/// σ of each of the two tilts of a LEPD, radians (0.2°).
pub const LEPD_TILT_SIGMA_RAD: f64 = 0.2 * std::f64::consts::PI / 180.0;
/// Relative σ of each of a lens's `κ₃`, `κ₅` about [`LENS_RADIAL_K`].
pub const LENS_RADIAL_K_REL_SIGMA: f64 = 0.10;
/// Relative σ of a LEPD's `γᵤ`, `γᵥ` about [`LEPD_PINCUSHION`].
pub const LEPD_PINCUSHION_REL_SIGMA: f64 = 0.15;

/// One lens as built.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrueLens {
    /// Centre (the pinhole), ball frame, metres.
    pub centre_in_ball: Point3<f64>,
    /// Optical axis, unit, outward.
    pub axis_in_ball: Vector3<f64>,
    /// Clear aperture radius, metres.
    pub aperture_radius_m: f64,
    /// Depth of the counterbore in front of the lens (vignetting), metres.
    pub bore_depth_m: f64,
    /// Distortion coefficients `[κ₃, κ₅]` (dimensionless):
    /// `tan θ' = tan θ·(1 + κ₃ tan²θ + κ₅ tan⁴θ)`.
    pub radial_k: [f64; 2],
}

/// One LEPD as built.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrueLepd {
    /// Centre of the active area, ball frame, metres.
    pub centre_in_ball: Point3<f64>,
    /// Unit normal, inward.
    pub normal_in_ball: Vector3<f64>,
    /// Unit `u` direction.
    pub x_axis_in_ball: Vector3<f64>,
    /// Unit `v` direction.
    pub y_axis_in_ball: Vector3<f64>,
    /// Side of the square active area, metres.
    pub active_side_m: f64,
    /// Pincushion coefficients `[γᵤ, γᵥ]` (dimensionless).
    pub pincushion: [f64; 2],
}

/// Where and how an LED's light lands in one view.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Image {
    /// Apparent centroid on the LEPD `(u, v)`, metres, with all the nonlinearity: what a perfect
    /// current-ratio readout would report.
    pub uv_m: [f64; 2],
    /// Lens aperture area as seen from the LED (area × cos of the ray's angle to the lens axis ×
    /// counterbore vignetting), m².
    pub collecting_area_m2: f64,
    /// Cosine of the angle between the light and the LEPD's normal.
    pub cos_incidence: f64,
}

/// Every view of one LEPD that sees an LED, without heap allocation (at most 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LepdImages {
    len: u8,
    items: [(ViewId, Image); 6],
}

impl Default for LepdImages {
    fn default() -> Self {
        LepdImages { len: 0, items: [(ViewId(0), Image::default()); 6] }
    }
}

impl LepdImages {
    /// The `(view, image)` pairs, in view-id order.
    #[inline]
    pub fn as_slice(&self) -> &[(ViewId, Image)] {
        &self.items[..self.len as usize]
    }
    /// How many views see the LED.
    #[inline]
    pub fn len(&self) -> usize {
        self.len as usize
    }
    /// Whether no view of the LEPD sees the LED.
    #[inline]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Iterate over the `(view, image)` pairs.
    pub fn iter(&self) -> std::slice::Iter<'_, (ViewId, Image)> {
        self.as_slice().iter()
    }
}

impl<'a> IntoIterator for &'a LepdImages {
    type Item = &'a (ViewId, Image);
    type IntoIter = std::slice::Iter<'a, (ViewId, Image)>;
    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

/// The physical truth of one HiBall's optics (see the module docs).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrueOptics {
    lenses: [TrueLens; NUM_LENSES],
    lepds: [TrueLepd; NUM_LEPDS],
}

/// Fraction of a circle of radius `r` that overlaps an equal circle offset by `s` (vignetting of
/// two equal stops, §4.1 lens in a counterbore).
#[inline]
fn two_stop_overlap(s: f64, r: f64) -> f64 {
    let x = s / (2.0 * r);
    if x >= 1.0 {
        0.0
    } else if x <= 0.0 {
        1.0
    } else {
        (2.0 / std::f64::consts::PI) * (x.acos() - x * (1.0 - x * x).sqrt())
    }
}

impl TrueOptics {
    /// Exact pinholes on the design geometry: no placement errors, no nonlinearity (`κ = γ = 0`).
    /// The counterbore vignetting, which is geometry rather than error, is kept.
    pub fn ideal(ball: &HiBall) -> TrueOptics {
        let lenses = std::array::from_fn(|i| {
            let l = &ball.lenses()[i];
            TrueLens {
                centre_in_ball: l.centre_in_ball,
                axis_in_ball: l.axis_in_ball,
                aperture_radius_m: l.aperture_radius_m,
                bore_depth_m: LENS_BORE_DEPTH_M,
                radial_k: [0.0, 0.0],
            }
        });
        let lepds = std::array::from_fn(|i| {
            let l = &ball.lepds()[i];
            TrueLepd {
                centre_in_ball: l.centre_in_ball,
                normal_in_ball: l.normal_in_ball,
                x_axis_in_ball: l.x_axis_in_ball,
                y_axis_in_ball: l.y_axis_in_ball,
                active_side_m: l.active_side_m,
                pincushion: [0.0, 0.0],
            }
        });
        TrueOptics { lenses, lepds }
    }

    /// One manufactured unit: the design with the per-unit differences and the design
    /// nonlinearity of the module docs, drawn from `rng` in a fixed order (bit-identical for a
    /// seed).
    pub fn unit(ball: &HiBall, rng: &mut ChaCha8Rng) -> TrueOptics {
        let std_normal = Normal::new(0.0, 1.0).expect("unit normal");
        let mut g = || std_normal.sample(rng);
        let mut optics = TrueOptics::ideal(ball);
        for lens in optics.lenses.iter_mut() {
            let a = lens.axis_in_ball;
            let (e1, e2) = perpendicular_pair(&a);
            lens.centre_in_ball +=
                Vector3::new(g(), g(), g()) * LENS_CENTRE_SIGMA_M;
            let tilt = (e1 * g() + e2 * g()) * LENS_TILT_SIGMA_RAD;
            lens.axis_in_ball = (Rotation3::new(tilt) * a).normalize();
            lens.radial_k = [
                LENS_RADIAL_K[0] * (1.0 + LENS_RADIAL_K_REL_SIGMA * g()),
                LENS_RADIAL_K[1] * (1.0 + LENS_RADIAL_K_REL_SIGMA * g()),
            ];
        }
        for lepd in optics.lepds.iter_mut() {
            let (x, y, n) = (lepd.x_axis_in_ball, lepd.y_axis_in_ball, lepd.normal_in_ball);
            lepd.centre_in_ball += (x * g() + y * g() + n * g()) * LEPD_CENTRE_SIGMA_M;
            let rot = Rotation3::new(
                n * (LEPD_ROTATION_SIGMA_RAD * g())
                    + x * (LEPD_TILT_SIGMA_RAD * g())
                    + y * (LEPD_TILT_SIGMA_RAD * g()),
            );
            lepd.x_axis_in_ball = rot * x;
            lepd.y_axis_in_ball = rot * y;
            lepd.normal_in_ball = rot * n;
            lepd.pincushion = [
                LEPD_PINCUSHION * (1.0 + LEPD_PINCUSHION_REL_SIGMA * g()),
                LEPD_PINCUSHION * (1.0 + LEPD_PINCUSHION_REL_SIGMA * g()),
            ];
        }
        optics
    }

    /// [`TrueOptics::unit`] with `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn unit_from_seed(ball: &HiBall, seed: u64) -> TrueOptics {
        use rand::SeedableRng;
        TrueOptics::unit(ball, &mut ChaCha8Rng::seed_from_u64(seed))
    }

    /// A copy with every lens's `κ₃`, `κ₅` multiplied by `lens_scale` and every LEPD's `γ` by
    /// `lepd_scale` (0 removes that nonlinearity; for experiments on how much each matters).
    pub fn with_nonlinearity_scaled(&self, lens_scale: f64, lepd_scale: f64) -> TrueOptics {
        let mut o = self.clone();
        for l in o.lenses.iter_mut() {
            l.radial_k = l.radial_k.map(|k| k * lens_scale);
        }
        for l in o.lepds.iter_mut() {
            l.pincushion = l.pincushion.map(|g| g * lepd_scale);
        }
        o
    }

    /// The lenses as built.
    pub fn lenses(&self) -> &[TrueLens] {
        &self.lenses
    }
    /// The LEPDs as built.
    pub fn lepds(&self) -> &[TrueLepd] {
        &self.lepds
    }

    /// Where LED `led_in_ball` (ball frame, metres) appears in `view`, or `None` unless the LED is
    /// in front of the view's lens and its ray lands on the view's LEPD active area (module docs
    /// steps 1–5). Allocation-free. Panics if `view.0 >= 26`.
    #[inline]
    pub fn image(&self, view: ViewId, led_in_ball: &Point3<f64>) -> Option<Image> {
        let (li, ki) = VIEW_TOPOLOGY[view.index()];
        self.image_through(&self.lenses[li], &self.lepds[ki], led_in_ball)
    }

    #[inline]
    fn image_through(&self, lens: &TrueLens, lepd: &TrueLepd, led: &Point3<f64>) -> Option<Image> {
        let a = &lens.axis_in_ball;
        let q = led - lens.centre_in_ball;
        let qa = a.dot(&q);
        if !(qa > 0.0) {
            return None;
        }
        let q_perp = q - a * qa;
        let tan2 = q_perp.norm_squared() / (qa * qa);
        let d = a * qa + q_perp * (1.0 + tan2 * (lens.radial_k[0] + lens.radial_k[1] * tan2));
        let n = &lepd.normal_in_ball;
        let nd = n.dot(&d);
        if !(nd > 0.0) {
            return None;
        }
        let w = lens.centre_in_ball - lepd.centre_in_ball;
        let t = n.dot(&w) / nd;
        let half = 0.5 * lepd.active_side_m;
        let u = lepd.x_axis_in_ball.dot(&w) - t * lepd.x_axis_in_ball.dot(&d);
        let v = lepd.y_axis_in_ball.dot(&w) - t * lepd.y_axis_in_ball.dot(&d);
        if !(u.abs() <= half && v.abs() <= half) {
            return None;
        }
        let inv_h2 = 1.0 / (half * half);
        let uv_m = [
            u * (1.0 + lepd.pincushion[0] * v * v * inv_h2),
            v * (1.0 + lepd.pincushion[1] * u * u * inv_h2),
        ];
        let q_norm = q.norm();
        let cos_lens = qa / q_norm;
        let r = lens.aperture_radius_m;
        let vignetting = two_stop_overlap(lens.bore_depth_m * tan2.sqrt(), r);
        Some(Image {
            uv_m,
            collecting_area_m2: std::f64::consts::PI * r * r * cos_lens * vignetting,
            cos_incidence: nd / d.norm(),
        })
    }

    /// Every view of LEPD `lepd` that sees the LED, with its image (a LEPD cannot tell which lens
    /// its light came through). Allocation-free; empty if `lepd >= 6`.
    pub fn images_on_lepd(&self, lepd: usize, led_in_ball: &Point3<f64>) -> LepdImages {
        let mut out = LepdImages::default();
        for (i, &(li, ki)) in VIEW_TOPOLOGY.iter().enumerate() {
            if ki != lepd {
                continue;
            }
            if let Some(img) = self.image_through(&self.lenses[li], &self.lepds[ki], led_in_ball) {
                out.items[out.len as usize] = (ViewId(i as u8), img);
                out.len += 1;
            }
        }
        out
    }

    /// Serialise to pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("TrueOptics serialises")
    }

    /// Parse from JSON; `source` names the file (or string) in errors, with the line.
    pub fn from_json(text: &str, source: &str) -> Result<TrueOptics> {
        let optics: TrueOptics = serde_json::from_str(text)
            .map_err(|e| Error::parse(source, e.line(), e.to_string()))?;
        optics.validate().map_err(|msg| Error::parse(source, 0, msg))?;
        Ok(optics)
    }

    fn validate(&self) -> std::result::Result<(), String> {
        let unit = |v: &Vector3<f64>| (v.norm() - 1.0).abs() < 1e-6;
        for (i, l) in self.lenses.iter().enumerate() {
            if !unit(&l.axis_in_ball) || !l.centre_in_ball.coords.iter().all(|x| x.is_finite()) {
                return Err(format!("lenses[{i}]: axis must be a unit vector, centre finite"));
            }
            if !(l.aperture_radius_m > 0.0) || !(l.bore_depth_m >= 0.0) || !l.radial_k.iter().all(|k| k.is_finite()) {
                return Err(format!("lenses[{i}]: aperture must be > 0, bore >= 0, k finite"));
            }
        }
        for (i, l) in self.lepds.iter().enumerate() {
            let (x, y, n) = (l.x_axis_in_ball, l.y_axis_in_ball, l.normal_in_ball);
            if !(unit(&x) && unit(&y) && unit(&n)) || (x.cross(&y) - n).norm() > 1e-6 {
                return Err(format!("lepds[{i}]: axes must be orthonormal, x × y = normal"));
            }
            if !(l.active_side_m > 0.0) || !l.pincushion.iter().all(|g| g.is_finite()) {
                return Err(format!("lepds[{i}]: active side must be > 0, pincushion finite"));
            }
        }
        Ok(())
    }
}

/// Two unit vectors perpendicular to unit `a` and to each other.
pub(crate) fn perpendicular_pair(a: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if a.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let e1 = a.cross(&helper).normalize();
    let e2 = a.cross(&e1);
    (e1, e2)
}

/// Number of views, re-stated for array sizes in this file.
const _: () = assert!(NUM_VIEWS == VIEW_TOPOLOGY.len());

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn ball() -> HiBall {
        HiBall::design()
    }
    fn unit(seed: u64) -> TrueOptics {
        TrueOptics::unit(&ball(), &mut ChaCha8Rng::seed_from_u64(seed))
    }
    fn along_axis(b: &HiBall, v: ViewId, range_m: f64) -> Point3<f64> {
        let (lens, _) = b.lens_and_lepd(v);
        lens.centre_in_ball + b.view_axis_in_ball(v).into_inner() * range_m
    }

    #[test]
    fn ideal_axis_lands_on_the_lepd_centre() {
        let b = ball();
        let o = TrueOptics::ideal(&b);
        for v in ViewId::all() {
            for range in [0.5, 2.0, 10.0] {
                let img = o.image(v, &along_axis(&b, v, range)).expect("seen");
                assert!(img.uv_m[0].abs() < 1e-12 && img.uv_m[1].abs() < 1e-12, "{v:?} {img:?}");
                assert!((img.cos_incidence - b.design_cos_incidence(v)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn unit_axis_lands_near_the_lepd_centre() {
        let b = ball();
        let o = unit(7);
        for v in ViewId::all() {
            let img = o.image(v, &along_axis(&b, v, 3.0)).expect("seen");
            let r = img.uv_m[0].hypot(img.uv_m[1]);
            // Placement errors move it by tens of µm; the lens distortion shifts the oblique
            // secondary views' centres by about 0.8 mm (module docs).
            let limit = if b.view(v).primary { 150e-6 } else { 1.1e-3 };
            assert!(r < limit, "{v:?}: {r}");
        }
    }

    #[test]
    fn outside_the_fov_is_not_seen() {
        let b = ball();
        for o in [TrueOptics::ideal(&b), unit(3)] {
            for v in ViewId::all() {
                let (lens, _) = b.lens_and_lepd(v);
                let axis = b.view_axis_in_ball(v).into_inner();
                let (e1, e2) = perpendicular_pair(&axis);
                // 6 degrees off the axis is outside every field (half-angles < 2.9 deg, plus the
                // secondary views' 1-deg distortion shift).
                for e in [e1, -e1, e2, -e2] {
                    let dir = axis + e * 6f64.to_radians().tan();
                    assert!(o.image(v, &(lens.centre_in_ball + dir * 2.0)).is_none(), "{v:?}");
                }
            }
        }
    }

    #[test]
    fn only_through_the_right_lens() {
        let b = ball();
        for o in [TrueOptics::ideal(&b), unit(2)] {
            for v in ViewId::all() {
                let (lens, _) = b.lens_and_lepd(v);
                let axis = b.view_axis_in_ball(v).into_inner();
                let e = perpendicular_pair(&axis).0;
                for s in [0.02, 0.5, 3.0] {
                    // Seen in front of the lens ...
                    let p = lens.centre_in_ball + (axis + e * 0.01) * s;
                    assert!(o.image(v, &p).is_some(), "{v:?} {s}");
                    // ... but not its mirror image through the lens centre, behind the lens face:
                    // the same line, so a bare pinhole u = cx/cz would give the same (u, v).
                    let mirror = lens.centre_in_ball - (p - lens.centre_in_ball);
                    assert!(o.image(v, &mirror).is_none(), "{v:?} {s}");
                }
            }
        }
    }

    #[test]
    fn a_point_along_a_primary_is_seen_by_that_view_only() {
        let b = ball();
        let o = unit(11);
        for i in 0..6u8 {
            let v = ViewId(i);
            let p = along_axis(&b, v, 2.5);
            let seen: Vec<_> = ViewId::all().filter(|w| o.image(*w, &p).is_some()).collect();
            assert_eq!(seen, vec![v]);
        }
    }

    #[test]
    fn images_on_lepd_match_image() {
        let b = ball();
        let o = unit(5);
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        use rand::Rng;
        let mut total = 0;
        for _ in 0..20000 {
            let dir = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), rng.gen_range(0.0..1.0));
            let p = Point3::from(dir.normalize() * rng.gen_range(0.5..4.0));
            for k in 0..6 {
                let imgs = o.images_on_lepd(k, &p);
                let direct: Vec<_> = b
                    .views_of_lepd(k)
                    .iter()
                    .filter_map(|v| o.image(*v, &p).map(|im| (*v, im)))
                    .collect();
                assert_eq!(imgs.as_slice(), direct.as_slice());
                total += imgs.len();
            }
        }
        assert!(total > 100, "{total}");
        assert!(o.images_on_lepd(6, &Point3::new(0.0, 0.0, 2.0)).is_empty());
    }

    #[test]
    fn collecting_area_and_incidence() {
        let b = ball();
        let o = TrueOptics::ideal(&b);
        let full = std::f64::consts::PI * 0.003f64.powi(2);
        let p = o.image(ViewId(0), &Point3::new(0.0, 0.0, 2.0)).expect("seen");
        assert!((p.collecting_area_m2 - full).abs() < 1e-15);
        assert!((p.cos_incidence - 1.0).abs() < 1e-12);
        let s = o.image(ViewId(6), &along_axis(&b, ViewId(6), 2.0)).expect("seen");
        let theta = b.view_axis_in_ball(ViewId(6)).angle(&Vector3::z());
        let expect = full * theta.cos() * two_stop_overlap(0.001 * theta.tan(), 0.003);
        assert!((s.collecting_area_m2 - expect).abs() < 1e-15);
        assert!(s.collecting_area_m2 < 0.85 * full);
        assert!(two_stop_overlap(0.0, 1.0) == 1.0 && two_stop_overlap(2.0, 1.0) == 0.0);
    }

    #[test]
    fn determinism_for_a_seed() {
        assert_eq!(unit(42), unit(42));
        assert_ne!(unit(42), unit(43));
        // Bit-identical images.
        let p = Point3::new(0.01, -0.02, 2.0);
        assert_eq!(
            unit(42).image(ViewId(0), &p).map(|i| i.uv_m.map(f64::to_bits)),
            unit(42).image(ViewId(0), &p).map(|i| i.uv_m.map(f64::to_bits))
        );
    }

    /// Two JSON texts equal up to a relative 1e-15 in every number.
    fn close_json(a: &str, b: &str) -> bool {
        fn walk(a: &serde_json::Value, b: &serde_json::Value) -> bool {
            use serde_json::Value::*;
            match (a, b) {
                (Number(x), Number(y)) => {
                    let (x, y) = (x.as_f64().unwrap_or(f64::NAN), y.as_f64().unwrap_or(f64::NAN));
                    (x - y).abs() <= 1e-15 * x.abs().max(y.abs())
                }
                (Array(x), Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(p, q)| walk(p, q)),
                (Object(x), Object(y)) => x.len() == y.len() && x.iter().all(|(k, p)| y.get(k).is_some_and(|q| walk(p, q))),
                _ => a == b,
            }
        }
        match (serde_json::from_str(a), serde_json::from_str(b)) {
            (Ok(x), Ok(y)) => walk(&x, &y),
            _ => false,
        }
    }

    #[test]
    fn json_round_trip_and_errors() {
        let o = unit(1);
        let back = TrueOptics::from_json(&o.to_json(), "optics.json").expect("round trip");
        // serde_json's default float parser may be 1 ulp off, so compare to that.
        assert!(close_json(&o.to_json(), &back.to_json()));
        let e = TrueOptics::from_json("{\n \"lenses\": 3\n}", "bad.json").unwrap_err().to_string();
        assert!(e.starts_with("bad.json:2:"), "{e}");
        let mut bad = o.clone();
        bad.lepds[2].active_side_m = -1.0;
        let e = TrueOptics::from_json(&bad.to_json(), "neg.json").unwrap_err().to_string();
        assert!(e.contains("neg.json") && e.contains("lepds[2]"), "{e}");
    }
}
