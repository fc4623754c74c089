//! The runtime camera model: the paper's two-part model (§5.1), used by the tracker (§5.2–§5.3).
//!
//! Per view:
//! 1. **A 3×4 view matrix `V`** (pinhole). A point `p` in the ball frame maps to
//!    `[cx, cy, cz]ᵀ = V·[p; 1]` and to the *ideal* sensor coordinates `u = cx/cz`, `v = cy/cz`,
//!    metres on the LEPD (§5.3 eq. (3)–(4) with the pose `R`, `x` folded out: for an LED in the
//!    world, `p = Rᵀ(l − x)`). `V` is defined up to scale; we store it **normalised** so that the
//!    first three entries of its third row have unit norm and **points in front of the lens have
//!    `cz > 0`** (then `cz` is the point's depth along the LEPD normal, metres).
//! 2. **A 25×25 deviation table** over the LEPD's active area: node `(i, j)`, `i, j = 0..=24`,
//!    sits at sensor coordinates `(u_i, v_j) = (−a/2 + i·a/24, −a/2 + j·a/24)` for active side `a`
//!    (node spacing `a/24`, the outer nodes on the edges of the active area) and holds the deviation
//!    `[Δu, Δv]` of a *measured* position from the ideal one there. At runtime
//!    `ideal = measured − D(measured)`, with `D` bilinearly interpolated from the four nodes around
//!    the measured point; outside the active area the coordinates are clamped to its edge.
//!
//! [`CameraModel::from_true_optics`] builds both parts from the simulator's [`TrueOptics`] the way
//! §5.1's bench calibration does from goniometer measurements — a study shortcut; the bench's own
//! fit from measured rays is [`CameraModel::from_bench`] (`ball::calibrate`), and the simulated
//! goniometer that measures them is `sim::bench`.

// `!(x > 0.0)` is meant: it is also true for NaN, which must be rejected too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{DMatrix, Matrix3, Matrix3x4, Matrix4, Point3, Unit, Vector3, Vector4};

use super::geometry::HiBall;
use super::optics::{perpendicular_pair, TrueOptics};
use super::{ViewId, NUM_VIEWS};
use crate::{Error, Result};

/// Nodes per side of the deviation table (§5.1: "a 25×25 grid").
pub const TABLE_NODES: usize = 25;

/// A deviation table: `table[i][j] = [Δu, Δv]` (metres) at node `(u_i, v_j)` (module docs).
pub type DeviationTable = [[[f64; 2]; TABLE_NODES]; TABLE_NODES];

/// One view's two-part model, with cached quantities derived from the matrix.
#[derive(Debug, Clone, PartialEq)]
struct ViewCamera {
    view_matrix: Matrix3x4<f64>,
    active_side_m: f64,
    deviation_m: Box<DeviationTable>,
    /// Inverse of the left 3×3 block of `view_matrix`.
    m_inv: Matrix3<f64>,
    /// Centre of projection (the lens centre), ball frame.
    centre_in_ball: Point3<f64>,
}

impl ViewCamera {
    fn new(view_matrix: Matrix3x4<f64>, active_side_m: f64, deviation_m: Box<DeviationTable>) -> std::result::Result<ViewCamera, String> {
        Self::with_matrix(view_matrix, active_side_m, deviation_m, false)
    }

    /// [`ViewCamera::new`]; `stored`: the matrix was read from a file, and is kept as it is when
    /// already normalised.
    fn with_matrix(view_matrix: Matrix3x4<f64>, active_side_m: f64, deviation_m: Box<DeviationTable>, stored: bool) -> std::result::Result<ViewCamera, String> {
        if !view_matrix.iter().all(|x| x.is_finite()) {
            return Err("view_matrix has a non-finite entry".into());
        }
        if !(active_side_m > 0.0 && active_side_m.is_finite()) {
            return Err(format!("active_side_m must be > 0, got {active_side_m}"));
        }
        if !deviation_m.iter().flatten().flatten().all(|x| x.is_finite()) {
            return Err("deviation_m has a non-finite entry".into());
        }
        let mut v = view_matrix;
        let row3_norm = v.fixed_view::<1, 3>(2, 0).norm();
        if !(row3_norm > 0.0) {
            return Err("view_matrix third row is zero".into());
        }
        // A stored matrix (already normalised, to within rounding) is kept bit for bit, so that a
        // model written with `to_json` and read back is the same model (a replay depends on it).
        if !(stored && (row3_norm - 1.0).abs() <= 1e-12) {
            v /= row3_norm;
        }
        let m = v.fixed_view::<3, 3>(0, 0).into_owned();
        let scale = m.norm();
        let m_inv = match m.try_inverse() {
            Some(inv) if (m.determinant().abs() / scale.powi(3)) > 1e-12 => inv,
            _ => return Err("view_matrix left 3×3 block is singular".into()),
        };
        let centre = -(m_inv * v.column(3));
        Ok(ViewCamera {
            view_matrix: v,
            active_side_m,
            deviation_m,
            m_inv,
            centre_in_ball: Point3::from(centre),
        })
    }

    #[inline]
    fn project(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        let c = self.view_matrix * p.to_homogeneous();
        if !(c.z > 0.0) {
            return None;
        }
        Some([c.x / c.z, c.y / c.z])
    }

    #[inline]
    fn deviation(&self, uv: [f64; 2]) -> [f64; 2] {
        let a = self.active_side_m;
        let step = a / (TABLE_NODES - 1) as f64;
        let last = (TABLE_NODES - 1) as f64;
        let su = ((uv[0] + 0.5 * a) / step).clamp(0.0, last);
        let sv = ((uv[1] + 0.5 * a) / step).clamp(0.0, last);
        // NaN input clamps to NaN; `as usize` maps NaN to 0, and the NaN propagates below.
        let i = (su as usize).min(TABLE_NODES - 2);
        let j = (sv as usize).min(TABLE_NODES - 2);
        let (tu, tv) = (su - i as f64, sv - j as f64);
        let t = &self.deviation_m;
        let mut out = [0.0; 2];
        for (k, o) in out.iter_mut().enumerate() {
            *o = (1.0 - tu) * (1.0 - tv) * t[i][j][k]
                + tu * (1.0 - tv) * t[i + 1][j][k]
                + (1.0 - tu) * tv * t[i][j + 1][k]
                + tu * tv * t[i + 1][j + 1][k];
        }
        out
    }
}

/// The two-part camera model of all 26 views (module docs). Methods taking a [`ViewId`] panic if
/// `view.0 >= 26` (check input with [`ViewId::new`]).
///
/// # Example
/// ```
/// use hiball_models::ball::{CameraModel, HiBall, ViewId};
/// use nalgebra::Point3;
/// let model = CameraModel::pinhole(&HiBall::design());
/// let uv = model.project(ViewId(0), &Point3::new(0.0, 0.0, 2.0)).unwrap();
/// assert!(uv[0].abs() < 1e-12 && uv[1].abs() < 1e-12);
/// let (origin, dir) = model.ray_in_ball(ViewId(0), uv);
/// assert!((dir.z - 1.0).abs() < 1e-12 && (origin.z - 0.025).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    views: Vec<ViewCamera>,
}

/// Parameters of [`CameraModel::from_true_optics`]: how the simulated bench samples each view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSampling {
    /// Sample directions per side of the square grid over each view's field.
    pub grid_per_side: usize,
    /// Half-width of the direction grid as a multiple of the tangent of the view's half-FOV
    /// (> 1 so the whole LEPD is covered despite the secondary views' distortion shift).
    pub grid_half_width_fov: f64,
    /// LED ranges from the lens, metres (several, so the fit pins the centre of projection).
    pub ranges_m: [f64; 3],
}

impl Default for FitSampling {
    /// 121 × 121 directions over ±1.5 half-FOVs (about 6,500 rays landing on the LEPD per range,
    /// 3.7′ apart, a little denser than §5.1's "every six minutes of arc"), at 0.5, 1.5 and 4 m.
    fn default() -> Self {
        FitSampling { grid_per_side: 121, grid_half_width_fov: 1.5, ranges_m: [0.5, 1.5, 4.0] }
    }
}

impl CameraModel {
    /// The design pinholes of `ball` (its [`HiBall::design_view_matrix`]) with zero tables.
    pub fn pinhole(ball: &HiBall) -> CameraModel {
        let views = ViewId::all()
            .map(|v| {
                let (_, lepd) = ball.lens_and_lepd(v);
                ViewCamera::new(
                    ball.design_view_matrix(v),
                    lepd.active_side_m,
                    Box::new([[[0.0; 2]; TABLE_NODES]; TABLE_NODES]),
                )
                .expect("design view matrix is regular")
            })
            .collect();
        CameraModel { views }
    }

    /// Build the model from true optics, as §5.1's bench calibration does (with the default
    /// [`FitSampling`]). For each view: sample LED positions across its field at several ranges,
    /// keep those [`TrueOptics::image`] sees, fit `V` by normalised DLT linear least squares, then
    /// scan-convert the deviations `measured − V-projection` into the 25×25 table.
    pub fn from_true_optics(optics: &TrueOptics, ball: &HiBall) -> Result<CameraModel> {
        Self::from_true_optics_with(optics, ball, &FitSampling::default())
    }

    /// [`CameraModel::from_true_optics`] with explicit sampling.
    ///
    /// - **DLT** (Hartley normalisation: 3-D points centred and scaled to mean distance √3, image
    ///   points to √2): minimise `‖A·p‖` over unit `p` (the 12 entries of `V`), each sample adding
    ///   the rows `[Xᵀ 0 −u·Xᵀ]`, `[0 Xᵀ −v·Xᵀ]`; solved by QR of `A` then SVD of `R`. The
    ///   algebraic residual of a sample is its image error times its depth `cz`, so a second pass
    ///   divides each sample's rows by its first-pass `cz` (still linear least squares, now close to
    ///   the image error).
    /// - **Table**: each sample's deviation is binned to the node nearest its *measured* position
    ///   (scan conversion); a node's value is the average of its bin, corrected to the node itself
    ///   by the bin's own least-squares slope (samples do not sit centred on the nodes, and the edge
    ///   nodes' bins are only half inside the active area). Empty nodes are filled with the average
    ///   of their filled 4-neighbours, repeatedly.
    pub fn from_true_optics_with(optics: &TrueOptics, ball: &HiBall, sampling: &FitSampling) -> Result<CameraModel> {
        if sampling.grid_per_side < 2 || !(sampling.grid_half_width_fov > 0.0) {
            return Err(Error::invalid("sampling", "grid_per_side must be >= 2, half width > 0"));
        }
        let mut views = Vec::with_capacity(NUM_VIEWS);
        for v in ViewId::all() {
            let samples = sample_view(optics, ball, v, sampling);
            if samples.len() < 50 {
                return Err(Error::invalid(
                    "true optics",
                    format!("view {}: only {} sample rays land on its LEPD", v.0, samples.len()),
                ));
            }
            let side = ball.lens_and_lepd(v).1.active_side_m;
            let matrix = fit_dlt(&samples)
                .ok_or_else(|| Error::invalid("true optics", format!("view {}: DLT fit failed", v.0)))?;
            let provisional = ViewCamera::new(matrix, side, Box::new([[[0.0; 2]; TABLE_NODES]; TABLE_NODES]))
                .map_err(|m| Error::invalid("true optics", format!("view {}: {m}", v.0)))?;
            let table = scan_convert(&provisional, &samples);
            let cam = ViewCamera::new(provisional.view_matrix, side, table)
                .map_err(|m| Error::invalid("true optics", format!("view {}: {m}", v.0)))?;
            views.push(cam);
        }
        Ok(CameraModel { views })
    }

    /// The same matrices with all tables zero: the pinhole part alone.
    pub fn without_tables(&self) -> CameraModel {
        let views = self
            .views
            .iter()
            .map(|c| ViewCamera { deviation_m: Box::new([[[0.0; 2]; TABLE_NODES]; TABLE_NODES]), ..c.clone() })
            .collect();
        CameraModel { views }
    }

    #[inline]
    fn cam(&self, view: ViewId) -> &ViewCamera {
        &self.views[view.index()]
    }

    /// The normalised 3×4 view matrix of a view (module docs). Panics if `view.0 >= 26`.
    pub fn view_matrix(&self, view: ViewId) -> Matrix3x4<f64> {
        self.cam(view).view_matrix
    }

    /// A view's deviation table (module docs for the node layout).
    pub fn deviation_table(&self, view: ViewId) -> &DeviationTable {
        &self.cam(view).deviation_m
    }

    /// Side of a view's LEPD active area, metres.
    pub fn active_side_m(&self, view: ViewId) -> f64 {
        self.cam(view).active_side_m
    }

    /// Centre of projection of a view (its lens centre as the matrix sees it), ball frame.
    pub fn centre_in_ball(&self, view: ViewId) -> Point3<f64> {
        self.cam(view).centre_in_ball
    }

    /// Bilinearly interpolated deviation `[Δu, Δv]` at sensor coordinates `uv` (metres), clamped
    /// to the active area (§5.1).
    #[inline]
    pub fn deviation(&self, view: ViewId, uv: [f64; 2]) -> [f64; 2] {
        self.cam(view).deviation(uv)
    }

    /// Ideal sensor coordinates from measured ones: `ideal = measured − D(measured)` (§5.1, §5.2).
    #[inline]
    pub fn ideal_from_measured(&self, view: ViewId, uv_measured: [f64; 2]) -> [f64; 2] {
        let d = self.cam(view).deviation(uv_measured);
        [uv_measured[0] - d[0], uv_measured[1] - d[1]]
    }

    /// Measured coordinates that [`CameraModel::ideal_from_measured`] maps to `uv_ideal`: the
    /// fixed point of `m = ideal + D(m)`, iterated from `m = ideal` (it contracts because the
    /// table's slope is far below 1) to 1e-15 m or 50 steps.
    pub fn measured_from_ideal(&self, view: ViewId, uv_ideal: [f64; 2]) -> [f64; 2] {
        let cam = self.cam(view);
        let mut m = uv_ideal;
        for _ in 0..50 {
            let d = cam.deviation(m);
            let next = [uv_ideal[0] + d[0], uv_ideal[1] + d[1]];
            let step = (next[0] - m[0]).abs().max((next[1] - m[1]).abs());
            m = next;
            if !(step > 1e-15) {
                break;
            }
        }
        m
    }

    /// Ideal sensor coordinates of a ball-frame point through the pinhole part (§5.3 eq. (3)–(4)),
    /// or `None` if it is not in front (`cz <= 0`). Does not check the active area.
    #[inline]
    pub fn project(&self, view: ViewId, p_in_ball: &Point3<f64>) -> Option<[f64; 2]> {
        self.cam(view).project(p_in_ball)
    }

    /// The ray of ideal sensor coordinates `uv_ideal`: origin at the centre of projection and unit
    /// direction out into the world, `d ∝ M⁻¹·[u, v, 1]ᵀ` (`M` the left 3×3 of `V`; then
    /// `cz = 1 > 0` along `d`, so it points in front). The inverse of [`CameraModel::project`];
    /// used to project a LEPD's corners onto the ceiling for LED selection (§5.3).
    #[inline]
    pub fn ray_in_ball(&self, view: ViewId, uv_ideal: [f64; 2]) -> (Point3<f64>, Unit<Vector3<f64>>) {
        let cam = self.cam(view);
        let d = cam.m_inv * Vector3::new(uv_ideal[0], uv_ideal[1], 1.0);
        (cam.centre_in_ball, Unit::new_normalize(d))
    }

    /// The four corners of a view's LEPD active area, `(u, v)` metres, counter-clockwise from
    /// `(−a/2, −a/2)`.
    pub fn lepd_corners_uv(&self, view: ViewId) -> [[f64; 2]; 4] {
        let h = 0.5 * self.cam(view).active_side_m;
        [[-h, -h], [h, -h], [h, h], [-h, h]]
    }

    /// Serialise to pretty JSON (format `hiball-camera-model`, version 1; view matrices as rows),
    /// with its `checksum` (`crate::files::seal_json`), which [`CameraModel::from_json`] checks.
    pub fn to_json(&self) -> String {
        let file = CameraModelFile {
            format: FORMAT.into(),
            version: 1,
            views: self
                .views
                .iter()
                .enumerate()
                .map(|(i, c)| ViewCameraFile {
                    view: i,
                    view_matrix: std::array::from_fn(|r| std::array::from_fn(|k| c.view_matrix[(r, k)])),
                    active_side_m: c.active_side_m,
                    deviation_m: c.deviation_m.clone(),
                })
                .collect(),
            identity: None,
            checksum: None,
        };
        let mut file = file;
        let sum = crate::files::json_checksum(&serde_json::to_value(&file).expect("camera model serialises"));
        file.checksum = Some(serde_json::Value::String(sum));
        serde_json::to_string_pretty(&file).expect("camera model serialises")
    }

    /// Parse a model written by [`CameraModel::to_json`]; errors name `source` and the line.
    pub fn from_json(text: &str, source: &str) -> Result<CameraModel> {
        let file: CameraModelFile =
            serde_json::from_str(text).map_err(|e| Error::parse(source, e.line(), e.to_string()))?;
        let line_of_view = |i: usize| line_of_nth(text, "\"view\"", i);
        if file.format != FORMAT {
            return Err(Error::parse(source, line_of_nth(text, "\"format\"", 0), format!("format must be \"{FORMAT}\", got {:?}", file.format)));
        }
        if file.version != 1 {
            return Err(Error::parse(source, line_of_nth(text, "\"version\"", 0), format!("unsupported version {}", file.version)));
        }
        if file.views.len() != NUM_VIEWS {
            return Err(Error::parse(source, line_of_nth(text, "\"views\"", 0), format!("expected {NUM_VIEWS} views, got {}", file.views.len())));
        }
        let mut views = Vec::with_capacity(NUM_VIEWS);
        for (i, f) in file.views.into_iter().enumerate() {
            if f.view != i {
                return Err(Error::parse(source, line_of_view(i), format!("views[{i}]: view must be {i}, got {}", f.view)));
            }
            let m = Matrix3x4::from_fn(|r, k| f.view_matrix[r][k]);
            let cam = ViewCamera::with_matrix(m, f.active_side_m, f.deviation_m, true)
                .map_err(|msg| Error::parse(source, line_of_view(i), format!("view {i}: {msg}")))?;
            views.push(cam);
        }
        // Checked last, so a malformed file gets the parser's message (line and key).
        crate::files::check_json(text, source, "camera file")?;
        Ok(CameraModel { views })
    }

    /// Write [`CameraModel::to_json`] to `path` atomically.
    pub fn write_json(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        crate::error::write_atomic(path, self.to_json().as_bytes())
    }

    /// Read a model from a JSON file.
    pub fn read_json(path: impl AsRef<std::path::Path>) -> Result<CameraModel> {
        let path = path.as_ref();
        let text = crate::files::read_text(path, "camera file", crate::files::MAX_CONFIG_BYTES)?;
        CameraModel::from_json(&text, &path.display().to_string())
    }

    /// A model from each view's `(matrix, active side, table)`, validated as
    /// [`CameraModel::from_json`] does (errors name the view).
    pub(crate) fn from_view_parts(parts: Vec<(Matrix3x4<f64>, f64, Box<DeviationTable>)>) -> Result<CameraModel> {
        let views = parts
            .into_iter()
            .enumerate()
            .map(|(i, (m, side, t))| {
                let named = |msg: String| Error::invalid("camera model", format!("view {i}: {msg}"));
                let cam = ViewCamera::new(m, side, t).map_err(named)?;
                Ok(cam)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(CameraModel { views })
    }
}

const FORMAT: &str = "hiball-camera-model";

/// 1-based line of the `n`-th occurrence of `needle` in `text`, or 0 if absent.
fn line_of_nth(text: &str, needle: &str, n: usize) -> usize {
    text.match_indices(needle)
        .nth(n)
        .map(|(pos, _)| text[..pos].bytes().filter(|&b| b == b'\n').count() + 1)
        .unwrap_or(0)
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraModelFile {
    format: String,
    version: u32,
    views: Vec<ViewCameraFile>,
    /// What the model belongs to (`crate::identity::FileIdentity`: the unit calibrated); read
    /// and checked by `crate::identity`, kept here only so that a file carrying one parses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    identity: Option<serde_json::Value>,
    /// The document's checksum (`crate::files::json_checksum` of the rest), checked after
    /// parsing and validation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[allow(dead_code)] // written by `to_json`, checked on the text by `files::check_json`
    checksum: Option<serde_json::Value>,
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ViewCameraFile {
    view: usize,
    /// Rows of `V`.
    view_matrix: [[f64; 4]; 3],
    active_side_m: f64,
    /// `deviation_m[i][j] = [Δu, Δv]` at node `(u_i, v_j)`.
    deviation_m: Box<DeviationTable>,
}

impl serde::Serialize for CameraModel {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let v: serde_json::Value = serde_json::from_str(&self.to_json()).map_err(serde::ser::Error::custom)?;
        v.serialize(s)
    }
}

impl<'de> serde::Deserialize<'de> for CameraModel {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let v = serde_json::Value::deserialize(d)?;
        CameraModel::from_json(&v.to_string(), "camera model").map_err(serde::de::Error::custom)
    }
}

/// One calibration sample: LED position (ball frame) and its measured image.
#[derive(Debug, Clone, Copy)]
struct Sample {
    p: Point3<f64>,
    uv: [f64; 2],
}

fn sample_view(optics: &TrueOptics, ball: &HiBall, v: ViewId, s: &FitSampling) -> Vec<Sample> {
    let (lens, _) = ball.lens_and_lepd(v);
    let axis = ball.view_axis_in_ball(v).into_inner();
    let (e1, e2) = perpendicular_pair(&axis);
    let half = s.grid_half_width_fov * (0.5 * ball.fov_rad(v)).tan();
    let n = s.grid_per_side;
    let mut out = Vec::with_capacity(n * n);
    for (ri, &range) in s.ranges_m.iter().enumerate() {
        // Offset each range's grid by a third of a step, so the ranges fill in between.
        let offset = ri as f64 / s.ranges_m.len() as f64;
        for a in 0..n {
            for b in 0..n {
                let x = -half + 2.0 * half * ((a as f64 + offset) / (n - 1) as f64);
                let y = -half + 2.0 * half * ((b as f64 + offset) / (n - 1) as f64);
                let dir = (axis + e1 * x + e2 * y).normalize();
                let p = lens.centre_in_ball + dir * range;
                if let Some(img) = optics.image(v, &p) {
                    out.push(Sample { p, uv: img.uv_m });
                }
            }
        }
    }
    out
}

/// Normalised DLT (see [`CameraModel::from_true_optics_with`]); returns `V` with the convention
/// of the module docs, or `None` if degenerate.
fn fit_dlt(samples: &[Sample]) -> Option<Matrix3x4<f64>> {
    fit_dlt_points(samples.iter().map(|s| (s.p, s.uv)))
}

/// [`fit_dlt`] over `(point in ball, measured uv)` pairs (also `ball::calibrate`'s DLT).
pub(crate) fn fit_dlt_points(pairs: impl Iterator<Item = (Point3<f64>, [f64; 2])>) -> Option<Matrix3x4<f64>> {
    let samples: Vec<Sample> = pairs.map(|(p, uv)| Sample { p, uv }).collect();
    let samples = &samples[..];
    if samples.is_empty() {
        return None;
    }
    let n = samples.len() as f64;
    let c3 = samples.iter().fold(Vector3::zeros(), |acc, s| acc + s.p.coords) / n;
    let c2 = samples.iter().fold([0.0; 2], |acc, s| [acc[0] + s.uv[0], acc[1] + s.uv[1]]);
    let c2 = [c2[0] / n, c2[1] / n];
    let d3 = samples.iter().map(|s| (s.p.coords - c3).norm()).sum::<f64>() / n;
    let d2 = samples.iter().map(|s| (s.uv[0] - c2[0]).hypot(s.uv[1] - c2[1])).sum::<f64>() / n;
    if !(d3 > 0.0 && d2 > 0.0) {
        return None;
    }
    let k3 = 3f64.sqrt() / d3;
    let k2 = 2f64.sqrt() / d2;
    // T3: world normalisation (4×4), T2: image normalisation (3×3).
    let t3 = Matrix4::new(
        k3, 0.0, 0.0, -k3 * c3.x, //
        0.0, k3, 0.0, -k3 * c3.y, //
        0.0, 0.0, k3, -k3 * c3.z, //
        0.0, 0.0, 0.0, 1.0,
    );
    let t2 = Matrix3::new(k2, 0.0, -k2 * c2[0], 0.0, k2, -k2 * c2[1], 0.0, 0.0, 1.0);
    let t2_inv = t2.try_inverse()?;
    let norm: Vec<(Vector4<f64>, [f64; 2])> = samples
        .iter()
        .map(|s| (t3 * s.p.to_homogeneous(), [k2 * (s.uv[0] - c2[0]), k2 * (s.uv[1] - c2[1])]))
        .collect();

    let solve = |weights: &[f64]| -> Option<Matrix3x4<f64>> {
        let rows = 2 * norm.len();
        let mut a = DMatrix::<f64>::zeros(rows, 12);
        for (i, ((x, uv), w)) in norm.iter().zip(weights).enumerate() {
            for k in 0..4 {
                a[(2 * i, k)] = w * x[k];
                a[(2 * i, 8 + k)] = -w * uv[0] * x[k];
                a[(2 * i + 1, 4 + k)] = w * x[k];
                a[(2 * i + 1, 8 + k)] = -w * uv[1] * x[k];
            }
        }
        let r = a.qr().r();
        let svd = r.svd(false, true);
        let v_t = svd.v_t?;
        let (imin, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let p = v_t.row(imin);
        let pn = Matrix3x4::from_fn(|r, k| p[4 * r + k]);
        // Undo the normalisation: V = T2⁻¹ · Ṽ · T3.
        let mut v = t2_inv * pn * t3;
        let s = v.fixed_view::<1, 3>(2, 0).norm();
        if !(s > 0.0) {
            return None;
        }
        v /= s;
        // Sign: the samples are in front, so their cz must be positive.
        let cz_sum: f64 = samples.iter().map(|smp| (v.row(2) * smp.p.to_homogeneous())[0]).sum();
        if cz_sum < 0.0 {
            v = -v;
        }
        Some(v)
    };
    let first = solve(&vec![1.0; norm.len()])?;
    // Reweight by 1 / cz (in the normalised frame, up to a common factor) so the algebraic error
    // approximates the image error.
    let weights: Vec<f64> = norm
        .iter()
        .zip(samples)
        .map(|(_, s)| {
            let cz = (first.row(2) * s.p.to_homogeneous())[0];
            if cz > 0.0 {
                1.0 / cz
            } else {
                0.0
            }
        })
        .collect();
    let wmax = weights.iter().cloned().fold(0.0, f64::max);
    if !(wmax > 0.0) {
        return Some(first);
    }
    let weights: Vec<f64> = weights.iter().map(|w| w / wmax).collect();
    solve(&weights)
}

/// Scan-convert the deviations of `samples` from `cam`'s pinhole into a 25×25 table (see
/// [`CameraModel::from_true_optics_with`]).
fn scan_convert(cam: &ViewCamera, samples: &[Sample]) -> Box<DeviationTable> {
    let pairs = samples.iter().filter_map(|s| {
        let pred = cam.project(&s.p)?;
        Some((s.uv, [s.uv[0] - pred[0], s.uv[1] - pred[1]]))
    });
    scan_convert_deviations(pairs, cam.active_side_m)
}

/// The scan conversion of [`scan_convert`] over `(measured uv, deviation)` pairs on an active
/// area of side `a` (also `ball::calibrate::scan_convert`).
pub(crate) fn scan_convert_deviations(pairs: impl Iterator<Item = ([f64; 2], [f64; 2])>, a: f64) -> Box<DeviationTable> {
    let step = a / (TABLE_NODES - 1) as f64;
    // Per bin: normal equations of dev ≈ c + g·δ (δ = position − node, in steps), for Δu and Δv.
    #[derive(Clone, Copy, Default)]
    struct Bin {
        ata: [[f64; 3]; 3],
        atb: [[f64; 3]; 2],
        n: usize,
        sum: [f64; 2],
    }
    let mut bins = vec![Bin::default(); TABLE_NODES * TABLE_NODES];
    for (uv, dev) in pairs {
        let fu = (uv[0] + 0.5 * a) / step;
        let fv = (uv[1] + 0.5 * a) / step;
        let i = (fu.round().max(0.0) as usize).min(TABLE_NODES - 1);
        let j = (fv.round().max(0.0) as usize).min(TABLE_NODES - 1);
        let basis = [1.0, fu - i as f64, fv - j as f64];
        let b = &mut bins[i * TABLE_NODES + j];
        for r in 0..3 {
            for c in 0..3 {
                b.ata[r][c] += basis[r] * basis[c];
            }
            for (k, d) in dev.iter().enumerate() {
                b.atb[k][r] += basis[r] * d;
            }
        }
        b.n += 1;
        b.sum[0] += dev[0];
        b.sum[1] += dev[1];
    }
    let mut table: Box<DeviationTable> = Box::new([[[0.0; 2]; TABLE_NODES]; TABLE_NODES]);
    let mut filled = [[false; TABLE_NODES]; TABLE_NODES];
    for i in 0..TABLE_NODES {
        for j in 0..TABLE_NODES {
            let b = &bins[i * TABLE_NODES + j];
            if b.n == 0 {
                continue;
            }
            let mean = [b.sum[0] / b.n as f64, b.sum[1] / b.n as f64];
            let m = Matrix3::from_fn(|r, c| b.ata[r][c]);
            // Local linear fit when the bin's samples (at least 4) span it well; else the plain
            // average (biased where the field curves, as in a corner bin).
            let well_spread = b.n >= 4 && m.determinant() > 1e-6 * (b.n as f64).powi(3);
            table[i][j] = match (well_spread, m.try_inverse()) {
                (true, Some(inv)) => {
                    let cu = (inv * Vector3::from(b.atb[0]))[0];
                    let cv = (inv * Vector3::from(b.atb[1]))[0];
                    [cu, cv]
                }
                _ => mean,
            };
            filled[i][j] = true;
        }
    }
    // Fill empty nodes from their filled 4-neighbours, layer by layer.
    loop {
        let mut changed = false;
        let snapshot = filled;
        let mut any_empty = false;
        for i in 0..TABLE_NODES {
            for j in 0..TABLE_NODES {
                if snapshot[i][j] {
                    continue;
                }
                any_empty = true;
                let mut acc = [0.0; 2];
                let mut k = 0;
                let neighbours = [(i.wrapping_sub(1), j), (i + 1, j), (i, j.wrapping_sub(1)), (i, j + 1)];
                for (ni, nj) in neighbours {
                    if ni < TABLE_NODES && nj < TABLE_NODES && snapshot[ni][nj] {
                        acc[0] += table[ni][nj][0];
                        acc[1] += table[ni][nj][1];
                        k += 1;
                    }
                }
                if k > 0 {
                    table[i][j] = [acc[0] / k as f64, acc[1] / k as f64];
                    filled[i][j] = true;
                    changed = true;
                }
            }
        }
        if !any_empty || !changed {
            break;
        }
    }
    table
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn ball() -> HiBall {
        HiBall::design()
    }

    fn random_point_in_view(b: &HiBall, o: &TrueOptics, v: ViewId, rng: &mut ChaCha8Rng) -> (Point3<f64>, [f64; 2]) {
        let (lens, _) = b.lens_and_lepd(v);
        let axis = b.view_axis_in_ball(v).into_inner();
        let (e1, e2) = perpendicular_pair(&axis);
        let half = 1.5 * (0.5 * b.fov_rad(v)).tan();
        loop {
            let dir = (axis + e1 * rng.gen_range(-half..half) + e2 * rng.gen_range(-half..half)).normalize();
            let p = lens.centre_in_ball + dir * rng.gen_range(0.7..5.0);
            if let Some(img) = o.image(v, &p) {
                return (p, img.uv_m);
            }
        }
    }

    /// RMS and max angle (arcsec) between the model's ray of each measured image and the true
    /// line from the model's ray origin to the LED, over `n` random points per view; split into
    /// (primary, secondary, all).
    fn ray_error_arcsec(model: &CameraModel, b: &HiBall, o: &TrueOptics, n: usize, seed: u64) -> [(f64, f64); 3] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut acc = [(0.0, 0.0f64, 0usize); 3];
        for v in ViewId::all() {
            for _ in 0..n {
                let (p, uv) = random_point_in_view(b, o, v, &mut rng);
                let ideal = model.ideal_from_measured(v, uv);
                let (origin, dir) = model.ray_in_ball(v, ideal);
                let err = dir.angle(&(p - origin)).to_degrees() * 3600.0;
                for k in [if b.view(v).primary { 0 } else { 1 }, 2] {
                    acc[k].0 += err * err;
                    acc[k].1 = acc[k].1.max(err);
                    acc[k].2 += 1;
                }
            }
        }
        acc.map(|(s, m, c)| ((s / c as f64).sqrt(), m))
    }

    #[test]
    fn pinhole_matches_ideal_optics_exactly() {
        let b = ball();
        let o = TrueOptics::ideal(&b);
        let model = CameraModel::pinhole(&b);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for v in ViewId::all() {
            for _ in 0..200 {
                let (p, uv) = random_point_in_view(&b, &o, v, &mut rng);
                let pr = model.project(v, &p).expect("in front");
                assert!((pr[0] - uv[0]).abs() < 1e-13 && (pr[1] - uv[1]).abs() < 1e-13);
            }
            let c = model.centre_in_ball(v);
            assert!((c - b.lens_and_lepd(v).0.centre_in_ball).norm() < 1e-14);
        }
    }

    #[test]
    fn cz_positive_in_front_and_none_behind() {
        let b = ball();
        let model = CameraModel::pinhole(&b);
        for v in ViewId::all() {
            let (lens, _) = b.lens_and_lepd(v);
            let axis = b.view_axis_in_ball(v).into_inner();
            let m = model.view_matrix(v);
            let front = (lens.centre_in_ball + axis * 2.0).to_homogeneous();
            assert!((m * front).z > 0.0);
            assert!(((m * front).z - 2.0 * axis.dot(&b.lens_and_lepd(v).1.normal_in_ball)).abs() < 1e-12);
            assert!((m.fixed_view::<1, 3>(2, 0).norm() - 1.0).abs() < 1e-12);
            assert!(model.project(v, &(lens.centre_in_ball - axis * 2.0)).is_none());
        }
    }

    #[test]
    fn project_then_ray_passes_through_the_point() {
        let b = ball();
        let o = TrueOptics::unit(&b, &mut ChaCha8Rng::seed_from_u64(3));
        for model in [CameraModel::pinhole(&b), CameraModel::from_true_optics(&o, &b).expect("fit")] {
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            for v in ViewId::all() {
                for _ in 0..100 {
                    let (p, _) = random_point_in_view(&b, &o, v, &mut rng);
                    let uv = model.project(v, &p).expect("front");
                    let (origin, dir) = model.ray_in_ball(v, uv);
                    let to_p = p - origin;
                    let miss = (to_p - dir.into_inner() * to_p.dot(&dir)).norm();
                    assert!(miss < 1e-9, "{v:?}: {miss}");
                    assert!(to_p.dot(&dir) > 0.0);
                }
                // Corners back-project to rays that project back onto the corners.
                for c in model.lepd_corners_uv(v) {
                    let (origin, dir) = model.ray_in_ball(v, c);
                    let uv = model.project(v, &(origin + dir.into_inner() * 3.0)).expect("front");
                    assert!((uv[0] - c[0]).abs() < 1e-12 && (uv[1] - c[1]).abs() < 1e-12);
                }
            }
        }
    }

    fn model_with_table(f: impl Fn(f64, f64) -> [f64; 2]) -> CameraModel {
        let mut m = CameraModel::pinhole(&ball());
        let a = m.active_side_m(ViewId(0));
        let step = a / 24.0;
        for i in 0..TABLE_NODES {
            for j in 0..TABLE_NODES {
                m.views[0].deviation_m[i][j] = f(-0.5 * a + i as f64 * step, -0.5 * a + j as f64 * step);
            }
        }
        m
    }

    #[test]
    fn bilinear_lookup_is_exact_on_a_bilinear_field_and_at_nodes() {
        let f = |u: f64, v: f64| [1e-5 + 3e-3 * u - 2e-3 * v + 0.7 * u * v, -2e-6 + 1e-3 * v];
        let m = model_with_table(f);
        let v0 = ViewId(0);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..1000 {
            let (u, v) = (rng.gen_range(-0.002..0.002), rng.gen_range(-0.002..0.002));
            let d = m.deviation(v0, [u, v]);
            let e = f(u, v);
            assert!((d[0] - e[0]).abs() < 1e-18 && (d[1] - e[1]).abs() < 1e-18);
        }
        // Nodes of an arbitrary (non-linear) field.
        let g = |u: f64, v: f64| [(u * 3e3).sin() * 1e-5, (v * 1e3).cos() * u];
        let m = model_with_table(g);
        let a = 0.004;
        for i in 0..TABLE_NODES {
            for j in 0..TABLE_NODES {
                let (u, v) = (-0.5 * a + i as f64 * a / 24.0, -0.5 * a + j as f64 * a / 24.0);
                let d = m.deviation(v0, [u, v]);
                assert!((d[0] - g(u, v)[0]).abs() < 1e-18 && (d[1] - g(u, v)[1]).abs() < 1e-18, "{i} {j}");
            }
        }
        // Clamped outside the active area.
        assert_eq!(m.deviation(v0, [0.01, -0.01]), m.deviation(v0, [0.002, -0.002]));
        // ideal = measured - deviation, and its fixed-point inverse.
        let m = model_with_table(f);
        let meas = [0.0011, -0.0007];
        let ideal = m.ideal_from_measured(v0, meas);
        let d = f(meas[0], meas[1]);
        assert!((ideal[0] - (meas[0] - d[0])).abs() < 1e-18);
        let back = m.measured_from_ideal(v0, ideal);
        assert!((back[0] - meas[0]).abs() < 1e-14 && (back[1] - meas[1]).abs() < 1e-14);
    }

    #[test]
    fn dlt_on_ideal_optics_reproduces_the_pinhole() {
        let b = ball();
        let o = TrueOptics::ideal(&b);
        let fitted = CameraModel::from_true_optics(&o, &b).expect("fit");
        let design = CameraModel::pinhole(&b);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut worst = 0.0f64;
        for v in ViewId::all() {
            for _ in 0..200 {
                let (p, _) = random_point_in_view(&b, &o, v, &mut rng);
                let a = fitted.project(v, &p).expect("front");
                let e = design.project(v, &p).expect("front");
                worst = worst.max((a[0] - e[0]).abs()).max((a[1] - e[1]).abs());
            }
            let t = fitted.deviation_table(v);
            let max_dev = t.iter().flatten().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(max_dev < 1e-9, "{v:?}: {max_dev}");
            let dc = (fitted.centre_in_ball(v) - design.centre_in_ball(v)).norm();
            assert!(dc < 1e-9, "{v:?}: centre off by {dc}");
        }
        assert!(worst < 1e-9, "worst {worst}");
    }

    #[test]
    fn table_reduces_the_pinhole_only_ray_error_several_fold() {
        let b = ball();
        let o = TrueOptics::unit(&b, &mut ChaCha8Rng::seed_from_u64(2001));
        let full = CameraModel::from_true_optics(&o, &b).expect("fit");
        let pinhole_only = full.without_tables();
        let design = CameraModel::pinhole(&b);
        let e_full = ray_error_arcsec(&full, &b, &o, 400, 77);
        let e_pin = ray_error_arcsec(&pinhole_only, &b, &o, 400, 77);
        let e_design = ray_error_arcsec(&design, &b, &o, 400, 77);
        eprintln!(
            "ray error arcsec RMS/max [primary, secondary, all]: design pinhole {e_design:.1?}, \
             fitted pinhole only {e_pin:.1?}, pinhole + table {e_full:.1?}"
        );
        // The pinhole alone is measurably wrong: over an arc-minute RMS, several at the worst.
        assert!(e_pin[2].0 > 60.0, "{e_pin:?}");
        assert!(e_pin[2].1 > 180.0, "{e_pin:?}");
        // The table cuts it several-fold, for primaries and secondaries alike.
        for k in 0..3 {
            assert!(e_full[k].0 * 4.0 < e_pin[k].0, "{k}: {e_full:?} vs {e_pin:?}");
        }
        assert!(e_design[2].0 > e_pin[2].0);
    }

    #[test]
    fn table_is_arcsecond_accurate_away_from_the_corners() {
        // The largest table errors are where the pincushion pushes a measured point past the
        // edge of the table (|u| or |v| > a/2, clamped); inside 90% of the side it is exact to
        // about an arc-second.
        let b = ball();
        let o = TrueOptics::unit(&b, &mut ChaCha8Rng::seed_from_u64(2001));
        let m = CameraModel::from_true_optics(&o, &b).expect("fit");
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        let (mut worst_inner, mut sum2, mut n_inner, mut worst_edge) = (0.0f64, 0.0, 0usize, (0.0f64, [0.0; 2]));
        for v in ViewId::all() {
            for _ in 0..1000 {
                let (p, uv) = random_point_in_view(&b, &o, v, &mut rng);
                let (origin, dir) = m.ray_in_ball(v, m.ideal_from_measured(v, uv));
                let e = dir.angle(&(p - origin)).to_degrees() * 3600.0;
                if uv[0].abs() < 0.0018 && uv[1].abs() < 0.0018 {
                    worst_inner = worst_inner.max(e);
                    sum2 += e * e;
                    n_inner += 1;
                } else if e > worst_edge.0 {
                    worst_edge = (e, uv);
                }
            }
        }
        let rms_inner = (sum2 / n_inner as f64).sqrt();
        eprintln!("table ray error inside 90% of the side: RMS {rms_inner:.2}\" max {worst_inner:.2}\"; outside: max {:.1}\" at uv {:?}", worst_edge.0, worst_edge.1);
        assert!(rms_inner < 1.5 && worst_inner < 5.0, "{rms_inner} {worst_inner}");
        assert!(worst_edge.1[0].abs() > 0.0019 && worst_edge.1[1].abs() > 0.0019, "worst off-centre point is in a corner");
    }

    #[test]
    fn lens_term_is_stronger_for_the_secondary_views() {
        let b = ball();
        let o = TrueOptics::unit(&b, &mut ChaCha8Rng::seed_from_u64(2001));
        let mut figures = Vec::new();
        for (name, oo) in [("lens only", o.with_nonlinearity_scaled(1.0, 0.0)), ("LEPD only", o.with_nonlinearity_scaled(0.0, 1.0))] {
            let pin = CameraModel::from_true_optics(&oo, &b).expect("fit").without_tables();
            let e = ray_error_arcsec(&pin, &b, &oo, 300, 78);
            eprintln!("{name}: pinhole-only ray error arcsec RMS/max [primary, secondary, all] {e:.1?}");
            figures.push(e);
        }
        let lens = figures[0];
        assert!(lens[1].0 > 5.0 * lens[0].0, "{lens:?}");
    }

    #[test]
    fn from_true_optics_is_deterministic() {
        let b = ball();
        let o = TrueOptics::unit(&b, &mut ChaCha8Rng::seed_from_u64(9));
        let a = CameraModel::from_true_optics(&o, &b).expect("fit");
        let c = CameraModel::from_true_optics(&o, &b).expect("fit");
        assert_eq!(a.to_json(), c.to_json());
    }

    #[test]
    fn json_round_trip() {
        let b = ball();
        let o = TrueOptics::unit(&b, &mut ChaCha8Rng::seed_from_u64(10));
        let m = CameraModel::from_true_optics(&o, &b).expect("fit");
        let back = CameraModel::from_json(&m.to_json(), "cam.json").expect("parse");
        assert_models_close(&m, &back);
        // serde impls go through the same format.
        let via_serde: CameraModel = serde_json::from_str(&serde_json::to_string(&m).expect("ser")).expect("de");
        assert_models_close(&m, &via_serde);
    }

    /// Equal up to 1 ulp-ish (serde_json's default float parser is not always exact).
    fn assert_models_close(a: &CameraModel, b: &CameraModel) {
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-15 * x.abs().max(y.abs());
        for v in ViewId::all() {
            let (ma, mb) = (a.view_matrix(v), b.view_matrix(v));
            assert!(ma.iter().zip(mb.iter()).all(|(x, y)| close(*x, *y)), "{v:?}");
            let (ta, tb) = (a.deviation_table(v), b.deviation_table(v));
            assert!(ta.iter().flatten().flatten().zip(tb.iter().flatten().flatten()).all(|(x, y)| close(*x, *y)));
            assert_eq!(a.active_side_m(v), b.active_side_m(v));
        }
    }

    #[test]
    fn bad_json_errors_name_the_source_and_line() {
        let m = CameraModel::pinhole(&ball());
        let good = m.to_json();
        let e = CameraModel::from_json("{\n  \"format\": \"hiball-camera-model\",\n  \"version\": 1,\n  \"views\": [1,\n", "trunc.json")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("trunc.json:4:"), "{e}");
        let e = CameraModel::from_json(&good.replacen("\"version\": 1", "\"version\": 7", 1), "v.json").unwrap_err().to_string();
        assert!(e.starts_with("v.json:3:") && e.contains("version 7"), "{e}");
        // A singular view matrix in view 2.
        let mut text = String::new();
        let mut count = 0;
        for line in good.lines() {
            text.push_str(line);
            text.push('\n');
            if line.contains("\"view_matrix\"") {
                count += 1;
            }
        }
        let bad = zero_matrix_of_view(&text, 2);
        let e = CameraModel::from_json(&bad, "sing.json").unwrap_err().to_string();
        let expect_line = line_of_nth(&bad, "\"view\"", 2);
        assert!(e.starts_with(&format!("sing.json:{expect_line}:")) && e.contains("singular"), "{e}");
        assert_eq!(count, 26);
        let e = CameraModel::from_json("[]", "x.json").unwrap_err();
        assert!(matches!(e, Error::Parse { .. }));
        let e = CameraModel::read_json("/nonexistent/cam.json").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/cam.json"), "{e}");
    }

    #[test]
    fn a_one_digit_change_in_a_camera_file_is_refused() {
        // Defect: a changed digit in a camera file was accepted silently. The file now carries
        // a checksum; one without (written by hand) still loads.
        let good = CameraModel::pinhole(&ball()).to_json();
        assert!(good.contains("\"checksum\": \"crc32c:"), "{good}");
        let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
        let side = v["views"][3]["active_side_m"].as_f64().unwrap();
        v["views"][3]["active_side_m"] = serde_json::json!(side * 1.001);
        let damaged = serde_json::to_string_pretty(&v).unwrap();
        let e = CameraModel::from_json(&damaged, "cam.json").unwrap_err().to_string();
        assert!(e.starts_with("cam.json:") && e.contains("checksum does not match"), "{e}");
        v.as_object_mut().unwrap().remove("checksum");
        assert!(CameraModel::from_json(&serde_json::to_string(&v).unwrap(), "hand.json").is_ok());
    }

    fn zero_matrix_of_view(text: &str, view: usize) -> String {
        let mut v: serde_json::Value = serde_json::from_str(text).expect("json");
        v["views"][view]["view_matrix"] = serde_json::json!([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 0.0]]);
        serde_json::to_string_pretty(&v).expect("ser")
    }

    #[test]
    fn write_and_read_file() {
        let m = CameraModel::pinhole(&ball());
        let dir = std::env::temp_dir().join(format!("hiball-cam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("cam.json");
        m.write_json(&path).expect("write");
        let back = CameraModel::read_json(&path).expect("read");
        assert_models_close(&back, &m);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
