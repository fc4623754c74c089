//! The bench-top calibration's fit (paper §5.1): from `(LED position in the ball frame, measured
//! image)` pairs of each view to a [`CameraModel`] — the 3×4 view matrix by normalised linear
//! least squares, then the deviations `measured − V-projection` resampled into the 25×25 table.
//!
//! This is the model-layer half of a bench: it knows nothing of how the pairs were measured (a
//! real goniometer or the simulator's, `sim::bench`), only the design ball, for the design lens
//! centre a single-distance bench holds fixed ([`BenchFit::hold_design_centre`]).
//!
//! # Example
//! ```
//! use hiball_models::ball::calibrate::{fit_view_matrix, BenchRay};
//! use hiball_models::ball::{CameraModel, HiBall, TrueOptics, ViewId};
//! use nalgebra::Point3;
//! // Noise-free rays of ideal optics at two ranges pin the design pinhole.
//! let (ball, optics) = (HiBall::design(), TrueOptics::ideal(&HiBall::design()));
//! let mut rays = Vec::new();
//! for r in [1.5, 3.0] {
//!     for i in -5..=5 {
//!         for j in -5..=5 {
//!             let p = Point3::new(i as f64 * 0.004 * r, j as f64 * 0.004 * r, r);
//!             if let Some(img) = optics.image(ViewId(0), &p) {
//!                 rays.push(BenchRay { point_in_ball: p, uv_m: img.uv_m });
//!             }
//!         }
//!     }
//! }
//! let v = fit_view_matrix(&rays).unwrap();
//! let design = CameraModel::pinhole(&ball).view_matrix(ViewId(0));
//! assert!((v - design).abs().max() < 1e-9);
//! ```

// `!(x > 0.0)` is meant: it is also true for NaN, which must be rejected too.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, Point3, Vector3};

use super::camera::{scan_convert_deviations, CameraModel, DeviationTable, TABLE_NODES};
use super::geometry::HiBall;
use super::optics::perpendicular_pair;
use super::{ViewId, NUM_VIEWS};
use crate::{Error, Result};

/// One calibration ray: where the bench puts the LED in the ball frame and the image the view
/// measured of it (sensor coordinates, metres, before any table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchRay {
    /// The LED's position in the ball frame, as the bench believes it (metres).
    pub point_in_ball: Point3<f64>,
    /// The measured image `(u, v)`, metres on the LEPD.
    pub uv_m: [f64; 2],
}

/// How the deviations become the 25×25 table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum TableFit {
    /// §5.1's scan conversion: each ray binned to the node nearest its measured position, a
    /// node's value the bin's mean corrected to the node by the bin's least-squares slope, empty
    /// nodes filled from their neighbours.
    ScanConvert,
    /// The table whose bilinear interpolation — the very lookup the tracker does — best
    /// reproduces the rays' deviations in least squares, plus `smoothing` times the discrete
    /// Laplacian of every node (node units; it decides nodes without rays and damps noise).
    LeastSquares {
        /// Weight of the Laplacian rows.
        smoothing: f64,
    },
}

/// How [`CameraModel::from_bench`] fits each view.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BenchFit {
    /// Hold each view's centre of projection at the design lens centre and fit only the 3×3
    /// ([`fit_view_matrix_with_centre`]); otherwise the full DLT ([`fit_view_matrix`]). A bench
    /// with its LED at one distance must hold it: its rays lie on a sphere cap a few degrees
    /// across, nearly a plane, and the DLT's centre is unobservable there.
    pub hold_design_centre: bool,
    /// How the deviations become the table.
    pub table: TableFit,
}

impl Default for BenchFit {
    /// The centre held (the bench's one LED distance) and the least-squares table with
    /// smoothing 0.3 (chosen: lower ray error than scan conversion on the simulated bench).
    fn default() -> Self {
        BenchFit { hold_design_centre: true, table: TableFit::LeastSquares { smoothing: 0.3 } }
    }
}

fn check_rays(rays: &[BenchRay], min: usize, what: &str) -> Result<()> {
    if rays.len() < min {
        return Err(Error::invalid(what, format!("needs at least {min} rays, got {}", rays.len())));
    }
    for (i, r) in rays.iter().enumerate() {
        if !(r.point_in_ball.coords.iter().all(|x| x.is_finite()) && r.uv_m.iter().all(|x| x.is_finite())) {
            return Err(Error::invalid(what, format!("ray {i} has a non-finite value")));
        }
    }
    Ok(())
}

/// Normalised DLT (Hartley normalisation: 3-D points centred and scaled to mean distance √3,
/// image points to √2): minimise `‖A·p‖` over unit `p` (the 12 entries of `V`), each ray adding
/// the rows `[Xᵀ 0 −u·Xᵀ]`, `[0 Xᵀ −v·Xᵀ]`, solved by QR of `A` then SVD of `R`; then once more
/// with each ray's rows divided by its first-pass depth `cz`, so the residual approximates the
/// image error (§5.1: "linear least squares"). Returns `V` normalised as [`CameraModel`] stores
/// it (row 3's first three entries of unit norm, `cz > 0` for the rays). Errors if fewer than 6
/// rays, a non-finite value, or a degenerate design.
pub fn fit_view_matrix(rays: &[BenchRay]) -> Result<Matrix3x4<f64>> {
    check_rays(rays, 6, "DLT")?;
    super::camera::fit_dlt_points(rays.iter().map(|r| (r.point_in_ball, r.uv_m)))
        .ok_or_else(|| Error::invalid("DLT", "the rays are degenerate (rank-deficient design)"))
}

/// The 3×4 view matrix `V = M [I | −c]` with its centre of projection held at `centre` and the
/// 3×3 `M` fitted by normalised linear least squares: each ray adds the rows
/// `[qᵀ 0 −u·qᵀ]`, `[0 qᵀ −v·qᵀ]` for its unit direction `q` from the centre, in a frame turned so
/// the mean direction is +z and scaled to unit spread (image points centred and scaled to mean
/// distance √2), solved by SVD; then once more with each ray's rows divided by its first-pass
/// depth. Same conventions and errors as [`fit_view_matrix`] (at least 5 rays).
///
/// Why: with the bench's LED at one distance every ray lies on a sphere cap about the ball's
/// origin, and a centre error `δ` across the view only costs `δ (1/r − 1/D)` of ray angle at
/// range `r`, so the design centre is the better choice than an unobservable fitted one.
pub fn fit_view_matrix_with_centre(rays: &[BenchRay], centre: &Point3<f64>) -> Result<Matrix3x4<f64>> {
    check_rays(rays, 5, "centred fit")?;
    if !centre.coords.iter().all(|x| x.is_finite()) {
        return Err(Error::invalid("centred fit", "the centre has a non-finite value"));
    }
    let mut q: Vec<Vector3<f64>> = Vec::with_capacity(rays.len());
    for (i, r) in rays.iter().enumerate() {
        let d = r.point_in_ball - centre;
        let n = d.norm();
        if !(n > 0.0) {
            return Err(Error::invalid("centred fit", format!("ray {i} sits at the centre")));
        }
        q.push(d / n);
    }
    let z = q.iter().fold(Vector3::zeros(), |a, d| a + d);
    let z = z.try_normalize(0.0).ok_or_else(|| Error::invalid("centred fit", "the rays' mean direction is zero"))?;
    let (x, y) = perpendicular_pair(&z);
    let rot = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let qr: Vec<Vector3<f64>> = q.iter().map(|d| rot * d).collect();
    let n = qr.len() as f64;
    let sxy = (qr.iter().map(|d| d.x * d.x + d.y * d.y).sum::<f64>() / n).sqrt().max(1e-12);
    let t3 = Matrix3::from_diagonal(&Vector3::new(1.0 / sxy, 1.0 / sxy, 1.0)) * rot;
    let qn: Vec<Vector3<f64>> = q.iter().map(|d| t3 * d).collect();
    let c2 = rays.iter().fold([0.0; 2], |a, r| [a[0] + r.uv_m[0], a[1] + r.uv_m[1]]);
    let c2 = [c2[0] / n, c2[1] / n];
    let d2 = rays.iter().map(|r| (r.uv_m[0] - c2[0]).hypot(r.uv_m[1] - c2[1])).sum::<f64>() / n;
    if !(d2 > 0.0) {
        return Err(Error::invalid("centred fit", "the rays are degenerate (all at one image point)"));
    }
    let k2 = 2f64.sqrt() / d2;
    let t2_inv = Matrix3::new(1.0 / k2, 0.0, c2[0], 0.0, 1.0 / k2, c2[1], 0.0, 0.0, 1.0);
    let un: Vec<[f64; 2]> = rays.iter().map(|r| [k2 * (r.uv_m[0] - c2[0]), k2 * (r.uv_m[1] - c2[1])]).collect();
    let solve = |w: &[f64]| -> Result<Matrix3<f64>> {
        let mut a = DMatrix::<f64>::zeros(2 * qn.len(), 9);
        for (i, ((d, uv), &wi)) in qn.iter().zip(&un).zip(w).enumerate() {
            for k in 0..3 {
                a[(2 * i, k)] = wi * d[k];
                a[(2 * i, 6 + k)] = -wi * uv[0] * d[k];
                a[(2 * i + 1, 3 + k)] = wi * d[k];
                a[(2 * i + 1, 6 + k)] = -wi * uv[1] * d[k];
            }
        }
        let r = a.qr().r();
        let svd = r.svd(false, true);
        let v_t = svd.v_t.ok_or_else(|| Error::invalid("centred fit", "SVD failed"))?;
        let mut s: Vec<(usize, f64)> = svd.singular_values.iter().copied().enumerate().collect();
        s.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (imin, smin2) = (s[0].0, s[1].1);
        if !(smin2 > 1e-12 * s[s.len() - 1].1) {
            return Err(Error::invalid("centred fit", "the rays are degenerate (rank-deficient design)"));
        }
        let p = v_t.row(imin);
        Ok(t2_inv * Matrix3::from_fn(|r, k| p[3 * r + k]) * t3)
    };
    let m = solve(&vec![1.0; qn.len()])?;
    let w: Vec<f64> = q.iter().map(|d| 1.0 / (m.row(2) * d)[0].abs()).collect();
    let wmax = w.iter().copied().fold(0.0, f64::max);
    let w: Vec<f64> = if wmax.is_finite() && wmax > 0.0 { w.iter().map(|x| x / wmax).collect() } else { vec![1.0; q.len()] };
    let m = solve(&w)?;
    let mut v = Matrix3x4::zeros();
    v.fixed_view_mut::<3, 3>(0, 0).copy_from(&m);
    v.set_column(3, &(-(m * centre.coords)));
    let s = v.fixed_view::<1, 3>(2, 0).norm();
    if !(s > 0.0) {
        return Err(Error::invalid("centred fit", "the fitted matrix's third row is zero"));
    }
    v /= s;
    let mut cz: Vec<f64> = rays.iter().map(|r| (v.row(2) * r.point_in_ball.to_homogeneous())[0]).collect();
    cz.sort_by(f64::total_cmp);
    if cz[cz.len() / 2] < 0.0 {
        v = -v;
    }
    Ok(v)
}

/// Ideal sensor coordinates of `p` through the 3×4 matrix `v` (`None` behind the lens).
pub fn project(v: &Matrix3x4<f64>, p: &Point3<f64>) -> Option<[f64; 2]> {
    let c = v * p.to_homogeneous();
    (c.z > 0.0).then(|| [c.x / c.z, c.y / c.z])
}

/// The least-squares table ([`TableFit::LeastSquares`]): nodes `(i, j)` as [`CameraModel`]'s,
/// positions outside the active area of side `active_side_m` clamped to its edge (as the runtime
/// lookup clamps). One row per ray (its four bilinear weights) plus `smoothing` times the
/// Laplacian of each node; the normal equations (625 unknowns, banded) are solved by Cholesky.
/// Errors on no rays, mismatched lengths, non-finite input or a bad side or smoothing.
pub fn fit_deviation_table(
    uv_measured_m: &[[f64; 2]],
    deviation_m: &[[f64; 2]],
    active_side_m: f64,
    smoothing: f64,
) -> Result<Box<DeviationTable>> {
    check_table_input(uv_measured_m, deviation_m, active_side_m)?;
    if !(smoothing > 0.0 && smoothing.is_finite()) {
        return Err(Error::invalid("table smoothing", format!("must be finite and > 0, got {smoothing}")));
    }
    let n = TABLE_NODES;
    let nn = n * n;
    let step = active_side_m / (n - 1) as f64;
    let last = (n - 1) as f64;
    let mut ata = DMatrix::<f64>::zeros(nn, nn);
    let mut atb = [DVector::<f64>::zeros(nn), DVector::<f64>::zeros(nn)];
    for (uv, d) in uv_measured_m.iter().zip(deviation_m) {
        let su = ((uv[0] + 0.5 * active_side_m) / step).clamp(0.0, last);
        let sv = ((uv[1] + 0.5 * active_side_m) / step).clamp(0.0, last);
        let i = (su as usize).min(n - 2);
        let j = (sv as usize).min(n - 2);
        let (tu, tv) = (su - i as f64, sv - j as f64);
        let idx = [i * n + j, (i + 1) * n + j, i * n + j + 1, (i + 1) * n + j + 1];
        let w = [(1.0 - tu) * (1.0 - tv), tu * (1.0 - tv), (1.0 - tu) * tv, tu * tv];
        for a in 0..4 {
            for b in 0..4 {
                ata[(idx[a], idx[b])] += w[a] * w[b];
            }
            atb[0][idx[a]] += w[a] * d[0];
            atb[1][idx[a]] += w[a] * d[1];
        }
    }
    // Laplacian rows L_k = s·(deg(k)·e_k − Σ_neighbours e_m); add Lᵀ L.
    let mut lap: Vec<Vec<(usize, f64)>> = Vec::with_capacity(nn);
    for k in 0..nn {
        let (ki, kj) = (k / n, k % n);
        let mut row = Vec::with_capacity(5);
        let nb: Vec<usize> = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .filter_map(|&(di, dj)| {
                let (a, b) = (ki as i64 + di, kj as i64 + dj);
                (0..n as i64).contains(&a).then_some(())?;
                (0..n as i64).contains(&b).then_some(a as usize * n + b as usize)
            })
            .collect();
        row.push((k, smoothing * nb.len() as f64));
        row.extend(nb.iter().map(|&m| (m, -smoothing)));
        lap.push(row);
    }
    for row in &lap {
        for &(a, va) in row {
            for &(b, vb) in row {
                ata[(a, b)] += va * vb;
            }
        }
    }
    let chol = ata
        .cholesky()
        .ok_or_else(|| Error::invalid("table fit", "the normal equations are not positive definite"))?;
    let x = [chol.solve(&atb[0]), chol.solve(&atb[1])];
    let mut table: Box<DeviationTable> = Box::new([[[0.0; 2]; TABLE_NODES]; TABLE_NODES]);
    for i in 0..n {
        for j in 0..n {
            table[i][j] = [x[0][i * n + j], x[1][i * n + j]];
        }
    }
    Ok(table)
}

fn check_table_input(uv: &[[f64; 2]], dev: &[[f64; 2]], side: f64) -> Result<()> {
    if uv.len() != dev.len() {
        return Err(Error::invalid("table fit", format!("{} positions but {} deviations", uv.len(), dev.len())));
    }
    if uv.is_empty() {
        return Err(Error::invalid("table fit", "no sample lands on the active area (no rays)"));
    }
    if !(side > 0.0 && side.is_finite()) {
        return Err(Error::invalid("active_side_m", format!("must be finite and > 0, got {side}")));
    }
    if !uv.iter().chain(dev).flatten().all(|x| x.is_finite()) {
        return Err(Error::invalid("table fit", "a position or deviation is not finite"));
    }
    Ok(())
}

/// §5.1's scan conversion ([`TableFit::ScanConvert`]) of deviations at measured positions into
/// the table, the same resampling [`CameraModel::from_true_optics`] uses: each sample binned to
/// its nearest node (positions beyond the edge to the edge node); a node's value the bin's mean
/// corrected to the node by the bin's least-squares slope when its samples spread well; empty
/// nodes the mean of their filled 4-neighbours, repeatedly. Errors if no sample lies within half
/// a node step of the active area, or on bad input.
pub fn scan_convert(uv_measured_m: &[[f64; 2]], deviation_m: &[[f64; 2]], active_side_m: f64) -> Result<Box<DeviationTable>> {
    check_table_input(uv_measured_m, deviation_m, active_side_m)?;
    let lim = 0.5 * active_side_m * (1.0 + 1.0 / (TABLE_NODES - 1) as f64);
    if !uv_measured_m.iter().any(|uv| uv[0].abs() <= lim && uv[1].abs() <= lim) {
        return Err(Error::invalid("table fit", "no sample lands on the active area"));
    }
    Ok(scan_convert_deviations(uv_measured_m.iter().copied().zip(deviation_m.iter().copied()), active_side_m))
}

impl CameraModel {
    /// A model from 26 view matrices and tables, each validated as [`CameraModel::from_json`]
    /// does (errors name the view).
    pub fn from_parts(matrices: &[Matrix3x4<f64>], tables: Vec<Box<DeviationTable>>, active_side_m: f64) -> Result<CameraModel> {
        if matrices.len() != NUM_VIEWS || tables.len() != NUM_VIEWS {
            return Err(Error::invalid(
                "camera model",
                format!("expected {NUM_VIEWS} views, got {} matrices and {} tables", matrices.len(), tables.len()),
            ));
        }
        CameraModel::from_view_parts(matrices.iter().copied().zip(tables).map(|(m, t)| (m, active_side_m, t)).collect())
    }

    /// The bench calibration's fit (§5.1) of all 26 views from their rays (`rays[v]` for view
    /// `v`): per view the 3×4 matrix ([`BenchFit::hold_design_centre`] decides which fit, the
    /// centre from `ball`'s design), then the deviations `measured − V-projection` of its rays
    /// into the table ([`BenchFit::table`]). Errors name the view.
    pub fn from_bench(rays: &[Vec<BenchRay>], ball: &HiBall, fit: &BenchFit) -> Result<CameraModel> {
        if rays.len() != NUM_VIEWS {
            return Err(Error::invalid("bench rays", format!("expected {NUM_VIEWS} views, got {}", rays.len())));
        }
        let mut matrices = Vec::with_capacity(NUM_VIEWS);
        let mut tables = Vec::with_capacity(NUM_VIEWS);
        for (v, view_rays) in ViewId::all().zip(rays) {
            let named = |e: Error| Error::invalid("bench calibration", format!("view {}: {e}", v.0));
            let (lens, lepd) = ball.lens_and_lepd(v);
            let m = if fit.hold_design_centre {
                fit_view_matrix_with_centre(view_rays, &lens.centre_in_ball)
            } else {
                fit_view_matrix(view_rays)
            }
            .map_err(named)?;
            let mut uv = Vec::with_capacity(view_rays.len());
            let mut dev = Vec::with_capacity(view_rays.len());
            for r in view_rays {
                if let Some(pred) = project(&m, &r.point_in_ball) {
                    uv.push(r.uv_m);
                    dev.push([r.uv_m[0] - pred[0], r.uv_m[1] - pred[1]]);
                }
            }
            let side = lepd.active_side_m;
            let table = match fit.table {
                TableFit::ScanConvert => scan_convert(&uv, &dev, side),
                TableFit::LeastSquares { smoothing } => fit_deviation_table(&uv, &dev, side, smoothing),
            }
            .map_err(named)?;
            matrices.push(m);
            tables.push(table);
        }
        let side = ball.lens_and_lepd(ViewId(0)).1.active_side_m;
        if ViewId::all().any(|v| ball.lens_and_lepd(v).1.active_side_m != side) {
            let views = ViewId::all().zip(matrices).zip(tables).map(|((v, m), t)| (m, ball.lens_and_lepd(v).1.active_side_m, t));
            return CameraModel::from_view_parts(views.collect());
        }
        CameraModel::from_parts(&matrices, tables, side)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ball::TrueOptics;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn ideal_rays(v: ViewId, ranges: &[f64]) -> Vec<BenchRay> {
        let ball = HiBall::design();
        let optics = TrueOptics::ideal(&ball);
        let axis = ball.view_axis_in_ball(v).into_inner();
        let (e1, e2) = perpendicular_pair(&axis);
        let mut out = Vec::new();
        for &r in ranges {
            for i in -20..=20 {
                for j in -20..=20 {
                    let d = (axis + e1 * (i as f64 * 0.002) + e2 * (j as f64 * 0.002)).normalize();
                    let p = Point3::from(d * r);
                    if let Some(img) = optics.image(v, &p) {
                        out.push(BenchRay { point_in_ball: p, uv_m: img.uv_m });
                    }
                }
            }
        }
        out
    }

    #[test]
    fn both_fits_reproduce_the_design_pinhole_on_ideal_optics() {
        let ball = HiBall::design();
        let design = CameraModel::pinhole(&ball);
        for v in [ViewId(0), ViewId(7), ViewId(20)] {
            let m = fit_view_matrix(&ideal_rays(v, &[1.5, 3.0])).unwrap();
            assert!((m - design.view_matrix(v)).abs().max() < 1e-9, "view {}", v.0);
            let rays = ideal_rays(v, &[3.0]);
            let m = fit_view_matrix_with_centre(&rays, &ball.lens_and_lepd(v).0.centre_in_ball).unwrap();
            assert!((m - design.view_matrix(v)).abs().max() < 1e-9, "view {}", v.0);
            for r in &rays {
                let uv = project(&m, &r.point_in_ball).unwrap();
                assert!((uv[0] - r.uv_m[0]).abs() < 1e-12 && (uv[1] - r.uv_m[1]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn fits_refuse_too_few_and_non_finite_rays() {
        let rays = ideal_rays(ViewId(0), &[3.0]);
        assert!(fit_view_matrix(&rays[..5]).unwrap_err().to_string().contains("at least 6"));
        let mut bad = rays.clone();
        bad[3].uv_m[0] = f64::NAN;
        assert!(fit_view_matrix_with_centre(&bad, &Point3::origin()).unwrap_err().to_string().contains("ray 3"));
        let same = vec![rays[0]; 10];
        assert!(fit_view_matrix_with_centre(&same, &Point3::origin()).is_err());
    }

    fn bilinear_field(uv: [f64; 2]) -> [f64; 2] {
        [1e-5 + 3e-3 * uv[0] - 2e-3 * uv[1] + 0.7 * uv[0] * uv[1], -2e-6 + 1e-3 * uv[1]]
    }

    #[test]
    fn both_tables_recover_a_smooth_field_through_the_runtime_lookup() {
        let ball = HiBall::design();
        let side = ball.lens_and_lepd(ViewId(0)).1.active_side_m;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let uv: Vec<[f64; 2]> = (0..20000).map(|_| [rng.gen_range(-0.5..0.5) * side, rng.gen_range(-0.5..0.5) * side]).collect();
        let dev: Vec<[f64; 2]> = uv.iter().map(|&p| bilinear_field(p)).collect();
        let mats: Vec<_> = ViewId::all().map(|v| ball.design_view_matrix(v)).collect();
        for table in [fit_deviation_table(&uv, &dev, side, 1e-3).unwrap(), scan_convert(&uv, &dev, side).unwrap()] {
            let model = CameraModel::from_parts(&mats, vec![table; NUM_VIEWS], side).unwrap();
            for _ in 0..500 {
                let p = [rng.gen_range(-0.5..0.5) * side, rng.gen_range(-0.5..0.5) * side];
                let (got, want) = (model.deviation(ViewId(3), p), bilinear_field(p));
                assert!((got[0] - want[0]).abs() < 2e-8 && (got[1] - want[1]).abs() < 2e-8);
            }
        }
    }

    #[test]
    fn tables_refuse_no_data_and_fill_empty_nodes() {
        let side = 0.01;
        let t = scan_convert(&[[0.0, 0.0]; 5], &[[1e-6, 1e-6]; 5], side).unwrap();
        assert!(t.iter().flatten().flatten().all(|&x| (x - 1e-6).abs() < 1e-18));
        let e = scan_convert(&[[1.0, 1.0]], &[[0.0, 0.0]], side).unwrap_err().to_string();
        assert!(e.contains("no sample"), "{e}");
        assert!(fit_deviation_table(&[], &[], side, 0.3).unwrap_err().to_string().contains("no sample"));
        assert!(fit_deviation_table(&[[0.0; 2]], &[[0.0; 2]], side, f64::NAN).is_err());
    }

    #[test]
    fn from_parts_validates_and_round_trips_the_pinhole() {
        let ball = HiBall::design();
        let side = ball.lens_and_lepd(ViewId(0)).1.active_side_m;
        let mut mats: Vec<_> = ViewId::all().map(|v| ball.design_view_matrix(v)).collect();
        let zero = || Box::new([[[0.0; 2]; TABLE_NODES]; TABLE_NODES]);
        let m = CameraModel::from_parts(&mats, (0..26).map(|_| zero()).collect(), side).unwrap();
        assert_eq!(m.to_json(), CameraModel::pinhole(&ball).to_json());
        assert!(CameraModel::from_parts(&mats[..3], (0..26).map(|_| zero()).collect(), side).is_err());
        mats[0] = Matrix3x4::zeros();
        let e = CameraModel::from_parts(&mats, (0..26).map(|_| zero()).collect(), side).unwrap_err().to_string();
        assert!(e.contains("view 0") && e.contains("third row is zero"), "{e}");
    }
}
