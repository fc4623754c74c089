//! The HiBall's design geometry (paper §4.1, §6.1.1): a dodecahedral body with six lenses in the
//! upper faces, six LEPDs on the insides of the opposite lower faces, and the 26 views between them.
//!
//! # The body
//! A regular dodecahedron centred on the ball origin, with one face normal along ball `+z` (the
//! top, or central, lens). Its twelve outward face normals are
//! - `+z` (top) and `−z` (bottom);
//! - five *upper-side* normals at polar angle `atan 2 = 63.435°` from `+z`, azimuths
//!   `0°, 72°, 144°, 216°, 288°` from ball `+x` (counter-clockwise seen from above);
//! - five *lower-side* normals, the negatives of the upper-side ones (polar angle 116.565°,
//!   azimuths `180°, 252°, 324°, 36°, 108°`).
//!
//! Neighbouring faces' normals are `acos(1/√5) = 63.435°` apart.
//!
//! # Numbering (stable; other modules and files rely on it)
//! - **Lenses** `0..6`: lens 0 is in the top face, lens `i = 1..=5` in the upper-side face at
//!   azimuth `(i − 1)·72°`.
//! - **LEPDs** `0..6`: LEPD `i` is on the face opposite lens `i` (LEPD 0 on the bottom face,
//!   LEPD `i = 1..=5` on the lower-side face at azimuth `(i − 1)·72° + 180°`).
//! - **Views** `0..26` ([`ViewId`]):
//!   - `0..6` primary: view `i` is lens `i` → LEPD `i` (straight across the ball);
//!   - `6..11` secondary through the top lens: view `6 + k` is lens 0 → LEPD `k + 1`, `k = 0..5`;
//!   - `11..26` secondary through the side lenses: for lens `i = 1..=5`, views `11 + 3(i − 1) + j`
//!     are lens `i` → LEPD 0 (`j = 0`), → LEPD `prev(i)` (`j = 1`) and → LEPD `next(i)` (`j = 2`),
//!     where `prev`/`next` step the side index cyclically (`prev(1) = 5`, `next(5) = 1`). These
//!     are the three faces neighbouring LEPD `i`'s face among the six lower faces.
//!
//! So lens 0 has 6 views and each side lens 4; LEPD 0 has 6 views and each side LEPD 4.
//!
//! # Dimensions and their reasoning
//! - **Active area of the LEPD** [`LEPD_ACTIVE_SIDE_M`] = 4 mm × 4 mm: the UDT Sensors DLS-4
//!   duo-lateral PSD named in §4.1 (the "4" is its side in millimetres).
//! - **Field of view < 6°** (§6.1.1) is set by that side and the lens-to-LEPD distance `d`:
//!   `fov = 2·atan(2 mm / d)` for a primary view, so `d > 38.2 mm` is needed. §6.1.1 says the focal
//!   length "is set by the size of the sensor housing, which is set by the diameter of the sensors
//!   themselves": the faces must be large enough to hold the LEPD packages, which sets the ball's
//!   size and so `d`.
//! - **Body** [`INRADIUS_M`] = 25.5 mm (centre to each face plane; 51 mm across flats, 64 mm across
//!   vertices, pentagon edge 22.9 mm, so each face holds a 31-mm circle, room for a LEPD package
//!   and its amplifiers): "slightly larger than a golf ball" (42.7 mm). Chosen so that the
//!   *secondary* views, which are shorter and so wider than the primary ones, stay 5% under 6°
//!   (5.72°), room for manufacturing tolerances; at 25.0 mm they would be 5.85°. (The real HiBall weighed about 300 g with its
//!   electronics and housing; a 1-mm aluminium dodecahedral shell of this size is only about 30 g,
//!   the rest is boards, lenses and the cable strain relief. Mass is not used by the simulator.)
//! - **Lens** in each upper face: a thin plano-convex lens (§4.1) of RG-780 filter glass, its
//!   principal plane [`LENS_DEPTH_M`] = 0.5 mm inside the outer face (seated at the bottom of a
//!   counterbore in a 1-mm wall), so the lens centre is 25.0 mm from the ball centre.
//!   Clear aperture diameter 2·[`LENS_APERTURE_RADIUS_M`] = 6 mm, chosen: energetics (§6.1.1) want
//!   the largest lens that fits, but the spherical aberration of a plano-convex singlet grows as the
//!   cube of the aperture and the lens must leave room in the face; 6 mm is f/7.8 at the 47-mm
//!   primary distance and collects 28 mm². The counterbore ([`LENS_BORE_DEPTH_M`] = 1 mm) vignettes
//!   oblique rays (see [`crate::ball::optics`]).
//! - **LEPD** on the inside of each lower face, its active surface [`LEPD_INSET_M`] = 3.5 mm inside
//!   the face plane (1.0-mm wall, 0.5-mm rigid-flex board, 2.0 mm from the package's back to its
//!   active surface), 22.0 mm from the ball centre.
//! - The lenses are fixed-focus; focus does not matter to a centroid detector (§4.1). For an LED at
//!   2 m to focus 47 mm behind the lens, `f = 45.9 mm`, i.e. a convex radius of 23.4 mm at the
//!   glass's index of about 1.51 — documentation only: the chief ray through a thin lens's centre is
//!   undeviated whatever `f` is, which is why a pinhole is the first part of the camera model.
//!
//! Resulting distances and fields of view (computed by [`HiBall::fov_rad`], checked by tests):
//! primary views 47.0 mm, 4.87° across either side. Secondary views 40.0 mm from lens centre to
//! LEPD centre, 29.5° off their lens's axis, the light meeting the LEPD 34.0° off its normal, so
//! the square is foreshortened along the tilt: 5.72° across the side perpendicular to the tilt
//! and 4.75° across the other when the LEPD's axes line up with the tilt (views 6–11);
//! 5.64°/4.85°, or 5.41°/5.11° (views 17 and 20), for the others, whose tilt runs obliquely across
//! the square. The largest, 5.72°, is the ball's widest view: every view is under 6°.
//!
//! # Primary view separation: 63.4°, not the paper's "57 deg"
//! A primary view looks out along its lens's face normal (lens and LEPD centres are on the same
//! line through the ball centre), so neighbouring primary views of a regular dodecahedron are
//! exactly `acos(1/√5) = 63.435°` apart — top to each side view and each side view to its two side
//! neighbours alike, so they *are* uniformly spaced. The paper's "uniformly spaced by 57 deg" cannot
//! come from a regular dodecahedron with lenses and LEPDs on opposite faces; we keep the regular
//! body that §4.1's construction describes ("dodecahedral symmetry", lenses in faces, LEPDs on the
//! opposing faces) and report 63.4°. (57° is close to one radian, 57.3°, which may be the source of
//! the figure; nothing downstream depends on the 6° difference.)
//!
//! # Secondary views come in near-parallel pairs
//! A secondary view from lens `a` to LEPD `b` (on the face opposite lens `b'`, a neighbour of `a`)
//! looks along `r_L·n_a + r_P·n_b'` (`r_L` = 25.0 mm, `r_P` = 22.0 mm the lens and LEPD radii),
//! between the two lens axes: 29.5° from `n_a`, 34.0° from `n_b'`. The view from lens `b'` onto
//! the LEPD opposite `a` looks along `r_L·n_b' + r_P·n_a`, 4.5° away, through a lens 26.3 mm
//! away. So the 20 secondary views form 10 pairs around the midpoints of the upper cap's edges,
//! whose (≈ 5° wide) fields partly overlap, each pair seen through two lenses onto two different
//! LEPDs. This is a property of the regular body, and one more source of the ambiguity that
//! acquisition must resolve (§5.5).

// `!(x > 0.0)` is meant: it is also true for NaN, which must be rejected too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{Matrix3x4, Point3, Unit, Vector3};

use super::{ViewId, NUM_LENSES, NUM_LEPDS, NUM_VIEWS};
use crate::{Error, Result};

/// Distance from the ball centre to each face plane of the dodecahedron, metres (chosen, see the
/// module docs: smallest round size keeping every view under 6°).
pub const INRADIUS_M: f64 = 0.0255;
/// Depth of each lens's principal plane below its outer face, metres (chosen: lens seated at the
/// bottom of a counterbore in a 1-mm wall).
pub const LENS_DEPTH_M: f64 = 0.0005;
/// Depth of the counterbore in front of each lens, metres; its rim and the lens rim are two stops
/// 1 mm apart, which vignettes oblique rays (chosen, with [`LENS_DEPTH_M`]).
pub const LENS_BORE_DEPTH_M: f64 = 0.001;
/// Radius of each lens's clear aperture, metres (chosen: 6-mm diameter, energetics vs aberration
/// and room in the face, §6.1.1).
pub const LENS_APERTURE_RADIUS_M: f64 = 0.003;
/// Depth of each LEPD's active surface below the inside of its face plane, measured from the face
/// plane, metres (chosen: 1.0-mm wall + 0.5-mm board + 2.0 mm package back to active surface).
pub const LEPD_INSET_M: f64 = 0.0035;
/// Side of the LEPD's square active area, metres (UDT Sensors DLS-4, 4 mm × 4 mm; §4.1).
pub const LEPD_ACTIVE_SIDE_M: f64 = 0.004;

/// One lens: a thin plano-convex lens in an upper face (§4.1).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lens {
    /// Centre of the lens (its principal point; the pinhole), ball frame, metres.
    pub centre_in_ball: Point3<f64>,
    /// Optical axis, unit, pointing **outward** (away from the ball centre).
    pub axis_in_ball: Vector3<f64>,
    /// Radius of the clear aperture, metres.
    pub aperture_radius_m: f64,
}

/// One lateral-effect photodiode on the inside of a lower face (§4.1).
///
/// Sensor coordinates `(u, v)` are metres along [`Lepd::x_axis_in_ball`] and
/// [`Lepd::y_axis_in_ball`] from [`Lepd::centre_in_ball`]; `(x, y, normal)` is right-handed.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Lepd {
    /// Centre of the active area, ball frame, metres.
    pub centre_in_ball: Point3<f64>,
    /// Unit normal of the active surface, pointing **inward** (toward the ball centre, where the
    /// light comes from).
    pub normal_in_ball: Vector3<f64>,
    /// Unit direction of the sensor's `u` axis, ball frame.
    pub x_axis_in_ball: Vector3<f64>,
    /// Unit direction of the sensor's `v` axis, ball frame (`normal × x`).
    pub y_axis_in_ball: Vector3<f64>,
    /// Side of the square active area, metres.
    pub active_side_m: f64,
}

/// One sensor-lens view: light through `lens` onto `lepd` (§4.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct View {
    /// Its id (its index in [`HiBall::views`]).
    pub id: ViewId,
    /// Index of the lens, `0..NUM_LENSES`.
    pub lens: usize,
    /// Index of the LEPD, `0..NUM_LEPDS`.
    pub lepd: usize,
    /// Whether this is a primary view (LEPD straight across the ball from the lens).
    pub primary: bool,
}

impl ViewId {
    /// The view with index `i`, or [`Error::Invalid`] if `i >= NUM_VIEWS`.
    pub fn new(i: usize) -> Result<ViewId> {
        if i < NUM_VIEWS {
            Ok(ViewId(i as u8))
        } else {
            Err(Error::invalid("view", format!("{i} is not a view id (0..{NUM_VIEWS})")))
        }
    }
    /// The index `0..NUM_VIEWS`.
    #[inline]
    pub fn index(self) -> usize {
        self.0 as usize
    }
    /// All 26 views in order.
    pub fn all() -> impl Iterator<Item = ViewId> {
        (0..NUM_VIEWS as u8).map(ViewId)
    }
}

/// The lens → LEPD pairs of the 26 views, in [`ViewId`] order (see the module docs).
pub const VIEW_TOPOLOGY: [(usize, usize); NUM_VIEWS] = {
    let mut t = [(0usize, 0usize); NUM_VIEWS];
    let mut i = 0;
    while i < 6 {
        t[i] = (i, i);
        i += 1;
    }
    let mut k = 0;
    while k < 5 {
        t[6 + k] = (0, k + 1);
        k += 1;
    }
    let mut lens = 1;
    while lens <= 5 {
        let prev = if lens == 1 { 5 } else { lens - 1 };
        let next = if lens == 5 { 1 } else { lens + 1 };
        let base = 11 + 3 * (lens - 1);
        t[base] = (lens, 0);
        t[base + 1] = (lens, prev);
        t[base + 2] = (lens, next);
        lens += 1;
    }
    t
};

/// Outward unit normal of upper face `i` (`0` top, `1..=5` sides): the axis of lens `i`.
pub fn upper_face_normal(i: usize) -> Vector3<f64> {
    if i == 0 {
        return Vector3::z();
    }
    let cos_polar = 1.0 / 5f64.sqrt();
    let sin_polar = 2.0 / 5f64.sqrt();
    let azimuth = ((i - 1) as f64 * 72.0).to_radians();
    Vector3::new(sin_polar * azimuth.cos(), sin_polar * azimuth.sin(), cos_polar)
}

/// The 3×4 view matrix of a central projection through `lens_centre` onto a LEPD's plane
/// (paper §5.1, the first part of the camera model; §5.3 eq. (3)–(4) with `R` and `x` folded out).
///
/// Convention: for a point `p` in the ball frame, `[cx, cy, cz]ᵀ = V·[p; 1]` and the sensor
/// coordinates are `u = cx/cz`, `v = cy/cz` (metres on the LEPD). Rows:
/// `V = [r₁ᵀ −r₁·c; r₂ᵀ −r₂·c; nᵀ −n·c]` with `w = c − p₀`, `h = n·w`, `r₁ = (x·w)·n − h·x`,
/// `r₂ = (y·w)·n − h·y` (`c` lens centre, `p₀` LEPD centre, `x, y, n` its axes and inward normal).
/// So `cz = n·(p − c)` is the distance of the point in front of the lens along the LEPD normal:
/// **points in front of the lens have `cz > 0`**, and the third row's first three entries have
/// unit norm. Derivation: the ray `c + t·(c − p)` meets the plane `n·(s − p₀) = 0` at
/// `t = h / (n·(p − c))`, and `u = x·(s − p₀)`.
pub fn pinhole_view_matrix(lens_centre: &Point3<f64>, lepd: &Lepd) -> Matrix3x4<f64> {
    let c = lens_centre.coords;
    let n = lepd.normal_in_ball;
    let x = lepd.x_axis_in_ball;
    let y = lepd.y_axis_in_ball;
    let w = c - lepd.centre_in_ball.coords;
    let h = n.dot(&w);
    let r1 = n * x.dot(&w) - x * h;
    let r2 = n * y.dot(&w) - y * h;
    Matrix3x4::new(
        r1.x, r1.y, r1.z, -r1.dot(&c), //
        r2.x, r2.y, r2.z, -r2.dot(&c), //
        n.x, n.y, n.z, -n.dot(&c),
    )
}

/// The HiBall's design geometry: lenses, LEPDs and the 26 views (§4.1).
///
/// # Example
/// ```
/// use hiball_models::ball::{HiBall, ViewId};
/// let ball = HiBall::design();
/// assert_eq!(ball.views().len(), 26);
/// assert!(ball.views().iter().all(|v| ball.fov_rad(v.id).to_degrees() < 6.0));
/// assert_eq!(ball.views_of_lepd(0).len(), 6);
/// assert!(ball.view(ViewId(0)).primary);
/// ```
///
/// Serialisable for reports; not deserialisable, so every `HiBall` is a valid design.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HiBall {
    lenses: [Lens; NUM_LENSES],
    lepds: [Lepd; NUM_LEPDS],
    views: [View; NUM_VIEWS],
    views_of_lepd: [[ViewId; 6]; NUM_LEPDS],
    num_views_of_lepd: [u8; NUM_LEPDS],
}

impl HiBall {
    /// The design HiBall with the dimensions in the module docs.
    pub fn design() -> HiBall {
        let r_lens = INRADIUS_M - LENS_DEPTH_M;
        let r_lepd = INRADIUS_M - LEPD_INSET_M;
        let lenses: [Lens; NUM_LENSES] = std::array::from_fn(|i| {
            let n = upper_face_normal(i);
            Lens {
                centre_in_ball: Point3::from(n * r_lens),
                axis_in_ball: n,
                aperture_radius_m: LENS_APERTURE_RADIUS_M,
            }
        });
        let lepds: [Lepd; NUM_LEPDS] = std::array::from_fn(|i| {
            // LEPD i sits on the face opposite lens i, so its inward normal is lens i's axis.
            let n = upper_face_normal(i);
            let x = if i == 0 { Vector3::x() } else { Vector3::z().cross(&n).normalize() };
            let y = n.cross(&x);
            Lepd {
                centre_in_ball: Point3::from(-n * r_lepd),
                normal_in_ball: n,
                x_axis_in_ball: x,
                y_axis_in_ball: y,
                active_side_m: LEPD_ACTIVE_SIDE_M,
            }
        });
        HiBall::from_parts(lenses, lepds)
    }

    /// A HiBall with the standard topology (see the module docs) over given lenses and LEPDs.
    pub(crate) fn from_parts(lenses: [Lens; NUM_LENSES], lepds: [Lepd; NUM_LEPDS]) -> HiBall {
        let views: [View; NUM_VIEWS] = std::array::from_fn(|i| {
            let (lens, lepd) = VIEW_TOPOLOGY[i];
            View { id: ViewId(i as u8), lens, lepd, primary: i < NUM_LENSES }
        });
        let mut views_of_lepd = [[ViewId(0); 6]; NUM_LEPDS];
        let mut num_views_of_lepd = [0u8; NUM_LEPDS];
        for v in &views {
            let k = &mut num_views_of_lepd[v.lepd];
            views_of_lepd[v.lepd][*k as usize] = v.id;
            *k += 1;
        }
        HiBall { lenses, lepds, views, views_of_lepd, num_views_of_lepd }
    }

    /// The 26 views, in [`ViewId`] order.
    pub fn views(&self) -> &[View] {
        &self.views
    }
    /// The six lenses (lens 0 in the top face).
    pub fn lenses(&self) -> &[Lens] {
        &self.lenses
    }
    /// The six LEPDs (LEPD `i` opposite lens `i`).
    pub fn lepds(&self) -> &[Lepd] {
        &self.lepds
    }
    /// One view. Panics if `id.0 >= 26` (use [`ViewId::new`] to check input).
    #[inline]
    pub fn view(&self, id: ViewId) -> &View {
        &self.views[id.index()]
    }
    /// The views that land on LEPD `lepd` (6 for LEPD 0, 4 for the others), in id order.
    /// Panics if `lepd >= 6`.
    pub fn views_of_lepd(&self, lepd: usize) -> &[ViewId] {
        &self.views_of_lepd[lepd][..self.num_views_of_lepd[lepd] as usize]
    }
    /// The lens and LEPD of a view.
    #[inline]
    pub fn lens_and_lepd(&self, id: ViewId) -> (&Lens, &Lepd) {
        let v = &self.views[id.index()];
        (&self.lenses[v.lens], &self.lepds[v.lepd])
    }

    /// Direction a view looks in: unit vector from the LEPD centre through the lens centre, ball
    /// frame (outward).
    pub fn view_axis_in_ball(&self, id: ViewId) -> Unit<Vector3<f64>> {
        let (lens, lepd) = self.lens_and_lepd(id);
        Unit::new_normalize(lens.centre_in_ball - lepd.centre_in_ball)
    }

    /// Distance from the lens centre to the LEPD centre of a view, metres.
    pub fn lens_to_lepd_m(&self, id: ViewId) -> f64 {
        let (lens, lepd) = self.lens_and_lepd(id);
        (lens.centre_in_ball - lepd.centre_in_ball).norm()
    }

    /// Full angles subtended at the lens centre across the LEPD's active square, radians: `[across
    /// the u side, across the v side]`, i.e. the angle between the rays to the midpoints of the two
    /// sides perpendicular to `u` (resp. `v`). For an oblique LEPD (secondary views) the
    /// foreshortened direction gives the smaller angle.
    pub fn fov_uv_rad(&self, id: ViewId) -> [f64; 2] {
        let (lens, lepd) = self.lens_and_lepd(id);
        let half = 0.5 * lepd.active_side_m;
        let angle = |axis: &Vector3<f64>| {
            let a = lepd.centre_in_ball + axis * half - lens.centre_in_ball;
            let b = lepd.centre_in_ball - axis * half - lens.centre_in_ball;
            a.angle(&b)
        };
        [angle(&lepd.x_axis_in_ball), angle(&lepd.y_axis_in_ball)]
    }

    /// Field of view of a view, radians: the full angle across the LEPD square's side, the larger
    /// of the two in [`HiBall::fov_uv_rad`] (§6.1.1: every view under 6°).
    pub fn fov_rad(&self, id: ViewId) -> f64 {
        let [a, b] = self.fov_uv_rad(id);
        a.max(b)
    }

    /// Cosine of the angle between a view's axis and its LEPD's normal (1 for primary views,
    /// cos 31.7° for secondary ones).
    pub fn design_cos_incidence(&self, id: ViewId) -> f64 {
        let (_, lepd) = self.lens_and_lepd(id);
        self.view_axis_in_ball(id).dot(&lepd.normal_in_ball)
    }

    /// The design 3×4 view matrix of a view (see [`pinhole_view_matrix`] for the convention).
    pub fn design_view_matrix(&self, id: ViewId) -> Matrix3x4<f64> {
        let (lens, lepd) = self.lens_and_lepd(id);
        pinhole_view_matrix(&lens.centre_in_ball, lepd)
    }

    /// Smallest angle between the axes of two primary views, and the largest angle from a primary
    /// view to its nearest primary neighbour, radians (both `acos(1/√5)` = 63.43° for the regular
    /// body; the paper says 57°, see the module docs).
    pub fn primary_separation_rad(&self) -> (f64, f64) {
        let axes: Vec<_> = (0..NUM_LENSES).map(|i| self.view_axis_in_ball(ViewId(i as u8))).collect();
        let mut min_all = f64::INFINITY;
        let mut max_nearest = 0.0f64;
        for i in 0..axes.len() {
            let mut nearest = f64::INFINITY;
            for j in 0..axes.len() {
                if i != j {
                    nearest = nearest.min(axes[i].angle(&axes[j]));
                }
            }
            min_all = min_all.min(nearest);
            max_nearest = max_nearest.max(nearest);
        }
        (min_all, max_nearest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball() -> HiBall {
        HiBall::design()
    }

    #[test]
    fn twenty_six_views_six_primary() {
        let b = ball();
        assert_eq!(b.views().len(), NUM_VIEWS);
        assert_eq!(b.views().iter().filter(|v| v.primary).count(), 6);
        for (i, v) in b.views().iter().enumerate() {
            assert_eq!(v.id.index(), i);
        }
        // Primary view i is lens i -> LEPD i.
        for i in 0..6 {
            let v = b.view(ViewId(i as u8));
            assert!(v.primary && v.lens == i && v.lepd == i);
        }
        // No duplicate (lens, lepd) pair.
        let mut pairs: Vec<_> = b.views().iter().map(|v| (v.lens, v.lepd)).collect();
        pairs.sort();
        pairs.dedup();
        assert_eq!(pairs.len(), NUM_VIEWS);
    }

    #[test]
    fn per_lens_and_per_lepd_counts() {
        let b = ball();
        let per_lens: Vec<usize> =
            (0..6).map(|l| b.views().iter().filter(|v| v.lens == l).count()).collect();
        assert_eq!(per_lens, vec![6, 4, 4, 4, 4, 4]);
        let per_lepd: Vec<usize> = (0..6).map(|k| b.views_of_lepd(k).len()).collect();
        assert_eq!(per_lepd, vec![6, 4, 4, 4, 4, 4]);
        for k in 0..6 {
            for id in b.views_of_lepd(k) {
                assert_eq!(b.view(*id).lepd, k);
            }
        }
    }

    #[test]
    fn secondary_views_land_on_faces_neighbouring_the_antipode() {
        let b = ball();
        let n_lenses: Vec<_> = (0..6).map(upper_face_normal).collect();
        for v in b.views().iter().filter(|v| !v.primary) {
            // The LEPD's face is a neighbour (63.4 deg) of the face opposite the lens, and lies
            // among the six lower faces.
            let opposite = -n_lenses[v.lens];
            let lepd_face = -b.lepds()[v.lepd].normal_in_ball;
            let angle = opposite.angle(&lepd_face).to_degrees();
            assert!((angle - 63.434_948_8).abs() < 1e-6, "view {:?}: {angle}", v.id);
            assert!(lepd_face.z < 0.0);
        }
    }

    #[test]
    fn frames_are_orthonormal_and_right_handed() {
        let b = ball();
        for l in b.lepds() {
            let (x, y, n) = (l.x_axis_in_ball, l.y_axis_in_ball, l.normal_in_ball);
            assert!((x.norm() - 1.0).abs() < 1e-12 && (y.norm() - 1.0).abs() < 1e-12);
            assert!(x.dot(&y).abs() < 1e-12 && x.dot(&n).abs() < 1e-12);
            assert!((x.cross(&y) - n).norm() < 1e-12);
            // Inward: the normal points from the LEPD toward the ball centre.
            assert!(n.dot(&(-l.centre_in_ball.coords)) > 0.0);
        }
        for l in b.lenses() {
            assert!(l.axis_in_ball.dot(&l.centre_in_ball.coords) > 0.0);
        }
        assert_eq!(b.lenses()[0].axis_in_ball, Vector3::z());
    }

    #[test]
    fn every_fov_under_six_degrees() {
        let b = ball();
        for v in b.views() {
            let fov = b.fov_rad(v.id).to_degrees();
            assert!(fov < 6.0 && fov > 4.0, "view {:?}: {fov}", v.id);
            let [fu, fv] = b.fov_uv_rad(v.id);
            if v.primary {
                let expect = 2.0 * (0.002f64 / b.lens_to_lepd_m(v.id)).atan();
                assert!((fu - expect).abs() < 1e-12 && (fv - expect).abs() < 1e-12);
            } else {
                // Oblique: the two sides differ, the foreshortened one is narrower.
                assert!((fu - fv).abs() > 0.25f64.to_radians(), "{:?}", v.id);
            }
        }
        let primary = b.fov_rad(ViewId(0)).to_degrees();
        let secondary = b.fov_rad(ViewId(6)).to_degrees();
        assert!((primary - 4.87).abs() < 0.01, "{primary}");
        assert!((secondary - 5.72).abs() < 0.01, "{secondary}");
    }

    #[test]
    fn primary_separation_is_the_dodecahedral_63_43_not_57() {
        let (min, max_nearest) = ball().primary_separation_rad();
        let expect = (1.0 / 5f64.sqrt()).acos();
        assert!((min - expect).abs() < 1e-12);
        assert!((max_nearest - expect).abs() < 1e-12);
        assert!((min.to_degrees() - 57.0).abs() > 6.0);
    }

    #[test]
    fn secondary_views_are_29_5_degrees_off_their_lens_axis() {
        let b = ball();
        // In the plane of the lens axis n_a and the LEPD normal n_b (63.43 deg apart), the view
        // looks along r_L n_a + r_P n_b.
        let (r_l, r_p) = (INRADIUS_M - LENS_DEPTH_M, INRADIUS_M - LEPD_INSET_M);
        let (c, s) = (1.0 / 5f64.sqrt(), 2.0 / 5f64.sqrt());
        let off_expect = (r_p * s).atan2(r_l + r_p * c);
        let inc_expect = (r_l * s).atan2(r_p + r_l * c);
        for v in b.views().iter().filter(|v| !v.primary) {
            let off = b.view_axis_in_ball(v.id).angle(&b.lenses()[v.lens].axis_in_ball);
            assert!((off - off_expect).abs() < 1e-12, "{:?}", v.id);
            assert!((b.design_cos_incidence(v.id) - inc_expect.cos()).abs() < 1e-12);
            assert!((b.lens_to_lepd_m(v.id) - 0.040_012).abs() < 1e-6);
        }
        assert!((off_expect.to_degrees() - 29.46).abs() < 0.01);
        assert!((inc_expect.to_degrees() - 33.98).abs() < 0.01);
    }

    #[test]
    fn secondary_views_pair_up_4_5_degrees_apart() {
        let b = ball();
        // Lens 0 -> LEPD 1 (view 6) and lens 1 -> LEPD 0 (view 11).
        let a = b.view_axis_in_ball(ViewId(6)).angle(&b.view_axis_in_ball(ViewId(11)));
        assert!((a.to_degrees() - 4.52).abs() < 0.01, "{}", a.to_degrees());
        // Lens 1 -> LEPD 2 (view 13) and lens 2 -> LEPD 1 (view 15).
        let a = b.view_axis_in_ball(ViewId(13)).angle(&b.view_axis_in_ball(ViewId(15)));
        assert!((a.to_degrees() - 4.52).abs() < 0.01, "{}", a.to_degrees());
    }

    #[test]
    fn view_id_checks() {
        assert!(ViewId::new(25).is_ok());
        let e = ViewId::new(26).unwrap_err().to_string();
        assert!(e.contains("view") && e.contains("26"), "{e}");
        assert_eq!(ViewId::all().count(), 26);
    }
}
