//! Python binding of `hiball::ball`: `HiBall`, `TrueOptics`, `CameraModel`. Batches are numpy
//! arrays (points `(N, 3)`, sensor coordinates `(N, 2)`, metres, ball frame); rows that are not
//! seen / not in front come back as NaN. A bad view id or array shape raises
//! `InvalidInputError` (a `ValueError`).

use hiball::ball::calibrate::{fit_deviation_table, fit_view_matrix, fit_view_matrix_with_centre, scan_convert, BenchFit, BenchRay, TableFit};
use hiball::ball::{CameraModel, HiBall, TrueOptics, ViewId, NUM_VIEWS, TABLE_NODES};
use hiball::sim::bench::{self, BenchConfig};
use hiball::Error;
use nalgebra::Point3;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::errors::{py_result, to_py};
use crate::sensor::PySensorParams;

type Arr1<'py> = Bound<'py, PyArray1<f64>>;
type Arr2<'py> = Bound<'py, PyArray2<f64>>;

fn view_id(view: i64) -> PyResult<ViewId> {
    if view < 0 {
        return Err(to_py(Error::invalid("view", format!("{view} is not a view id (0..{NUM_VIEWS})"))));
    }
    py_result(ViewId::new(view as usize))
}

/// An `(N, C)` float array (anything `numpy.asarray` accepts) as rows.
fn rows<const C: usize>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<[f64; C]>> {
    let np = obj.py().import("numpy")?;
    let arr = np.call_method1("ascontiguousarray", (obj, "float64"))?;
    let arr = arr.cast_into::<PyArrayDyn<f64>>().map_err(PyErr::from)?;
    let shape = arr.shape().to_vec();
    if shape.len() != 2 || shape[1] != C {
        return Err(to_py(Error::invalid(name, format!("must have shape (N, {C}), got {shape:?}"))));
    }
    let ro = arr.readonly();
    let view = ro.as_array();
    Ok((0..shape[0]).map(|i| std::array::from_fn(|k| view[[i, k]])).collect())
}

fn to_array2<'py, const C: usize>(py: Python<'py>, data: &[[f64; C]]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = data.iter().flatten().copied().collect();
    Array2::from_shape_vec((data.len(), C), flat).expect("shape matches").into_pyarray(py)
}

fn vec3_rows<'py>(py: Python<'py>, it: impl Iterator<Item = nalgebra::Vector3<f64>>) -> Bound<'py, PyArray2<f64>> {
    let v: Vec<[f64; 3]> = it.map(|p| [p.x, p.y, p.z]).collect();
    to_array2(py, &v)
}

fn matrix3x4<'py>(py: Python<'py>, m: &nalgebra::Matrix3x4<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((3, 4), |(r, c)| m[(r, c)]).into_pyarray(py)
}

/// The HiBall's design geometry (paper §4.1): 6 lenses, 6 LEPDs, 26 views.
#[pyclass(name = "HiBall", module = "hiball._hiball", frozen)]
pub struct PyHiBall {
    pub inner: HiBall,
}

#[pymethods]
impl PyHiBall {
    /// The design HiBall.
    #[staticmethod]
    fn design() -> Self {
        PyHiBall { inner: HiBall::design() }
    }

    /// The 26 views in id order, each a dict with `id`, `lens`, `lepd`, `primary`.
    #[getter]
    fn views<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for v in self.inner.views() {
            let d = PyDict::new(py);
            d.set_item("id", v.id.0)?;
            d.set_item("lens", v.lens)?;
            d.set_item("lepd", v.lepd)?;
            d.set_item("primary", v.primary)?;
            list.append(d)?;
        }
        Ok(list)
    }

    /// Field of view of each view, degrees, shape (26,): the full angle across the LEPD
    /// square's side (the larger of the two).
    fn fov_deg<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(ViewId::all().map(|v| self.inner.fov_rad(v).to_degrees())).into_pyarray(py)
    }

    /// Full angles across the u and v sides of each view's LEPD, degrees, shape (26, 2).
    fn fov_uv_deg<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let v: Vec<[f64; 2]> =
            ViewId::all().map(|v| self.inner.fov_uv_rad(v).map(f64::to_degrees)).collect();
        to_array2(py, &v)
    }

    /// Design 3×4 view matrices, shape (26, 3, 4) (`[cx, cy, cz] = V @ [p, 1]`, `u = cx/cz`).
    fn view_matrices<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let ms: Vec<_> = ViewId::all().map(|v| self.inner.design_view_matrix(v)).collect();
        Array3::from_shape_fn((NUM_VIEWS, 3, 4), |(i, r, c)| ms[i][(r, c)]).into_pyarray(py)
    }

    /// Unit view directions (LEPD centre through lens centre, outward), shape (26, 3).
    fn view_axes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, ViewId::all().map(|v| self.inner.view_axis_in_ball(v).into_inner()))
    }

    /// Lens-centre to LEPD-centre distance of each view, metres, shape (26,).
    fn lens_to_lepd_m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(ViewId::all().map(|v| self.inner.lens_to_lepd_m(v))).into_pyarray(py)
    }

    /// The view ids that land on LEPD `lepd`.
    fn views_of_lepd(&self, lepd: i64) -> PyResult<Vec<u8>> {
        if !(0..6).contains(&lepd) {
            return Err(to_py(Error::invalid("lepd", format!("{lepd} is not a LEPD index (0..6)"))));
        }
        Ok(self.inner.views_of_lepd(lepd as usize).iter().map(|v| v.0).collect())
    }

    /// (smallest angle between two primary view axes, largest nearest-neighbour angle), degrees.
    fn primary_separation_deg(&self) -> (f64, f64) {
        let (a, b) = self.inner.primary_separation_rad();
        (a.to_degrees(), b.to_degrees())
    }

    /// Lens centres, ball frame, metres, shape (6, 3).
    fn lens_centres<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, self.inner.lenses().iter().map(|l| l.centre_in_ball.coords))
    }
    /// Lens axes (unit, outward), shape (6, 3).
    fn lens_axes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, self.inner.lenses().iter().map(|l| l.axis_in_ball))
    }
    /// Lens aperture radii, metres, shape (6,).
    fn lens_aperture_radius_m<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(self.inner.lenses().iter().map(|l| l.aperture_radius_m)).into_pyarray(py)
    }
    /// LEPD active-area centres, ball frame, metres, shape (6, 3).
    fn lepd_centres<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, self.inner.lepds().iter().map(|l| l.centre_in_ball.coords))
    }
    /// LEPD normals (unit, inward), shape (6, 3).
    fn lepd_normals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, self.inner.lepds().iter().map(|l| l.normal_in_ball))
    }
    /// LEPD u directions, shape (6, 3).
    fn lepd_x_axes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, self.inner.lepds().iter().map(|l| l.x_axis_in_ball))
    }
    /// LEPD v directions, shape (6, 3).
    fn lepd_y_axes<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        vec3_rows(py, self.inner.lepds().iter().map(|l| l.y_axis_in_ball))
    }
    /// Side of the LEPD active square, metres.
    #[getter]
    fn lepd_active_side_m(&self) -> f64 {
        self.inner.lepds()[0].active_side_m
    }

    fn __repr__(&self) -> String {
        format!(
            "HiBall(views=26, primary=6, max_fov_deg={:.3})",
            ViewId::all().map(|v| self.inner.fov_rad(v)).fold(0.0, f64::max).to_degrees()
        )
    }
}

fn design_or(ball: Option<PyRef<'_, PyHiBall>>) -> HiBall {
    ball.map(|b| b.inner.clone()).unwrap_or_else(HiBall::design)
}

/// The simulator's physical truth of one HiBall's optics (paper §5.1, §6.2).
#[pyclass(name = "TrueOptics", module = "hiball._hiball", frozen)]
pub struct PyTrueOptics {
    pub inner: TrueOptics,
}

#[pymethods]
impl PyTrueOptics {
    /// Exact pinholes on the design geometry, no nonlinearity.
    #[staticmethod]
    #[pyo3(signature = (ball=None))]
    fn ideal(ball: Option<PyRef<'_, PyHiBall>>) -> Self {
        PyTrueOptics { inner: TrueOptics::ideal(&design_or(ball)) }
    }

    /// One manufactured unit drawn with `ChaCha8Rng::seed_from_u64(seed)`.
    #[staticmethod]
    #[pyo3(signature = (seed, ball=None))]
    fn unit(seed: u64, ball: Option<PyRef<'_, PyHiBall>>) -> Self {
        PyTrueOptics { inner: TrueOptics::unit_from_seed(&design_or(ball), seed) }
    }

    /// Images of LEDs `points_in_ball` (N, 3) in `view`: `(uv_m (N, 2), collecting_area_m2 (N,),
    /// cos_incidence (N,))`, NaN where the view does not see the LED.
    fn image<'py>(
        &self,
        py: Python<'py>,
        view: i64,
        points_in_ball: &Bound<'py, PyAny>,
    ) -> PyResult<(Arr2<'py>, Arr1<'py>, Arr1<'py>)> {
        let v = view_id(view)?;
        let pts = rows::<3>(points_in_ball, "points_in_ball")?;
        let mut uv = Vec::with_capacity(pts.len());
        let mut area = Vec::with_capacity(pts.len());
        let mut cos = Vec::with_capacity(pts.len());
        for p in &pts {
            match self.inner.image(v, &Point3::from(*p)) {
                Some(img) => {
                    uv.push(img.uv_m);
                    area.push(img.collecting_area_m2);
                    cos.push(img.cos_incidence);
                }
                None => {
                    uv.push([f64::NAN; 2]);
                    area.push(f64::NAN);
                    cos.push(f64::NAN);
                }
            }
        }
        Ok((to_array2(py, &uv), Array1::from(area).into_pyarray(py), Array1::from(cos).into_pyarray(py)))
    }

    /// Which views of LEPD `lepd` see each LED: a list (one per point) of lists of
    /// `(view, u_m, v_m)` (a LEPD cannot tell which lens its light came through).
    fn images_on_lepd(&self, lepd: i64, points_in_ball: &Bound<'_, PyAny>) -> PyResult<Vec<Vec<(u8, f64, f64)>>> {
        if !(0..6).contains(&lepd) {
            return Err(to_py(Error::invalid("lepd", format!("{lepd} is not a LEPD index (0..6)"))));
        }
        let pts = rows::<3>(points_in_ball, "points_in_ball")?;
        Ok(pts
            .iter()
            .map(|p| {
                self.inner
                    .images_on_lepd(lepd as usize, &Point3::from(*p))
                    .iter()
                    .map(|(v, img)| (v.0, img.uv_m[0], img.uv_m[1]))
                    .collect()
            })
            .collect())
    }

    /// This unit as JSON.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// Parse JSON written by `to_json`; errors name `source` and the line.
    #[staticmethod]
    #[pyo3(signature = (text, source="<string>"))]
    fn from_json(text: &str, source: &str) -> PyResult<Self> {
        Ok(PyTrueOptics { inner: py_result(TrueOptics::from_json(text, source))? })
    }
}

/// The two-part runtime camera model (paper §5.1): per view a 3×4 matrix and a 25×25 deviation
/// table.
#[pyclass(name = "CameraModel", module = "hiball._hiball", frozen)]
pub struct PyCameraModel {
    pub inner: CameraModel,
}

#[pymethods]
impl PyCameraModel {
    /// Design pinholes, zero tables.
    #[staticmethod]
    #[pyo3(signature = (ball=None))]
    fn pinhole(ball: Option<PyRef<'_, PyHiBall>>) -> Self {
        PyCameraModel { inner: CameraModel::pinhole(&design_or(ball)) }
    }

    /// Fit from true optics (DLT matrix + scan-converted table), as the bench calibration would.
    #[staticmethod]
    #[pyo3(signature = (optics, ball=None))]
    fn from_true_optics(optics: PyRef<'_, PyTrueOptics>, ball: Option<PyRef<'_, PyHiBall>>) -> PyResult<Self> {
        Ok(PyCameraModel { inner: py_result(CameraModel::from_true_optics(&optics.inner, &design_or(ball)))? })
    }

    /// The same matrices with zero tables (the pinhole part alone).
    fn without_tables(&self) -> Self {
        PyCameraModel { inner: self.inner.without_tables() }
    }

    /// Ideal sensor coordinates (N, 2) of points (N, 3) through the pinhole part; NaN rows for
    /// points not in front (cz <= 0).
    fn project<'py>(&self, py: Python<'py>, view: i64, points_in_ball: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = view_id(view)?;
        let pts = rows::<3>(points_in_ball, "points_in_ball")?;
        let out: Vec<[f64; 2]> =
            pts.iter().map(|p| self.inner.project(v, &Point3::from(*p)).unwrap_or([f64::NAN; 2])).collect();
        Ok(to_array2(py, &out))
    }

    /// `ideal = measured − deviation(measured)` for measured coordinates (N, 2).
    fn ideal_from_measured<'py>(&self, py: Python<'py>, view: i64, uv_measured: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = view_id(view)?;
        let uv = rows::<2>(uv_measured, "uv_measured")?;
        let out: Vec<[f64; 2]> = uv.iter().map(|m| self.inner.ideal_from_measured(v, *m)).collect();
        Ok(to_array2(py, &out))
    }

    /// Inverse of `ideal_from_measured` (fixed-point iteration), (N, 2) → (N, 2).
    fn measured_from_ideal<'py>(&self, py: Python<'py>, view: i64, uv_ideal: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = view_id(view)?;
        let uv = rows::<2>(uv_ideal, "uv_ideal")?;
        let out: Vec<[f64; 2]> = uv.iter().map(|m| self.inner.measured_from_ideal(v, *m)).collect();
        Ok(to_array2(py, &out))
    }

    /// Bilinearly interpolated deviations (N, 2) at sensor coordinates (N, 2).
    fn deviation<'py>(&self, py: Python<'py>, view: i64, uv: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = view_id(view)?;
        let uv = rows::<2>(uv, "uv")?;
        let out: Vec<[f64; 2]> = uv.iter().map(|m| self.inner.deviation(v, *m)).collect();
        Ok(to_array2(py, &out))
    }

    /// Rays of ideal coordinates (N, 2): `(origins (N, 3), unit directions (N, 3))`, ball frame.
    fn ray_in_ball<'py>(&self, py: Python<'py>, view: i64, uv_ideal: &Bound<'py, PyAny>) -> PyResult<(Arr2<'py>, Arr2<'py>)> {
        let v = view_id(view)?;
        let uv = rows::<2>(uv_ideal, "uv_ideal")?;
        let rays: Vec<_> = uv.iter().map(|m| self.inner.ray_in_ball(v, *m)).collect();
        Ok((
            vec3_rows(py, rays.iter().map(|(o, _)| o.coords)),
            vec3_rows(py, rays.iter().map(|(_, d)| d.into_inner())),
        ))
    }

    /// The deviation table, shape (25, 25, 2): `[i, j] = [Δu, Δv]` at node
    /// `(u_i, v_j) = (−a/2 + i·a/24, −a/2 + j·a/24)`, metres.
    fn deviation_table<'py>(&self, py: Python<'py>, view: i64) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let v = view_id(view)?;
        let t = self.inner.deviation_table(v);
        Ok(Array3::from_shape_fn((25, 25, 2), |(i, j, k)| t[i][j][k]).into_pyarray(py))
    }

    /// The normalised 3×4 view matrix, shape (3, 4).
    fn view_matrix<'py>(&self, py: Python<'py>, view: i64) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = view_id(view)?;
        Ok(matrix3x4(py, &self.inner.view_matrix(v)))
    }

    /// The LEPD's four corners `(u, v)`, shape (4, 2), counter-clockwise from (−a/2, −a/2).
    fn lepd_corners_uv<'py>(&self, py: Python<'py>, view: i64) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v = view_id(view)?;
        Ok(to_array2(py, &self.inner.lepd_corners_uv(v)))
    }

    /// The model as JSON (format `hiball-camera-model`, version 1).
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// Parse JSON written by `to_json`; errors name `source` and the line.
    #[staticmethod]
    #[pyo3(signature = (text, source="<string>"))]
    fn from_json(text: &str, source: &str) -> PyResult<Self> {
        Ok(PyCameraModel { inner: py_result(CameraModel::from_json(text, source))? })
    }

    /// Write the JSON to `path` atomically.
    fn write_json(&self, path: std::path::PathBuf) -> PyResult<()> {
        py_result(self.inner.write_json(path))
    }

    /// Read a model from a JSON file.
    #[staticmethod]
    fn read_json(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(PyCameraModel { inner: py_result(CameraModel::read_json(path))? })
    }
}

// --- the bench calibration (§5.1): the fit in `hiball::ball::calibrate`, the simulated goniometer
// in `hiball::sim::bench` ---

fn bench_rays(points: &Bound<'_, PyAny>, uv: &Bound<'_, PyAny>) -> PyResult<Vec<BenchRay>> {
    let p = rows::<3>(points, "points_in_ball")?;
    let u = rows::<2>(uv, "uv_m")?;
    if p.len() != u.len() {
        return Err(to_py(Error::invalid("uv_m", format!("has {} rows but points_in_ball has {}", u.len(), p.len()))));
    }
    Ok(p.iter().zip(&u).map(|(p, u)| BenchRay { point_in_ball: Point3::from(*p), uv_m: *u }).collect())
}

fn bench_config(config_json: Option<&str>) -> PyResult<BenchConfig> {
    match config_json {
        None => Ok(BenchConfig::default()),
        Some(text) => serde_json::from_str(text).map_err(|e| to_py(Error::invalid("bench config", e.to_string()))),
    }
}

/// The default bench configuration (``hiball::sim::bench::BenchConfig``) as JSON; with
/// ``lab_seed``, the one the lab's default camera uses for ``ball`` (``CameraChoice::bench_config``).
#[pyfunction]
#[pyo3(signature = (lab_seed=None, ball=0))]
fn bench_config_default_json(lab_seed: Option<u64>, ball: u8) -> String {
    let cfg = match lab_seed {
        Some(s) => hiball::sim::CameraChoice::bench_config(s, ball),
        None => BenchConfig::default(),
    };
    serde_json::to_string(&cfg).expect("bench config serialises")
}

/// The 3×4 view matrix of one view's rays: the full normalised DLT, or with ``centre`` (3,) the
/// fit with the centre of projection held there (``hiball::ball::calibrate``).
#[pyfunction]
#[pyo3(signature = (points_in_ball, uv_m, centre=None))]
fn camera_fit_view_matrix<'py>(
    py: Python<'py>,
    points_in_ball: &Bound<'py, PyAny>,
    uv_m: &Bound<'py, PyAny>,
    centre: Option<[f64; 3]>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rays = bench_rays(points_in_ball, uv_m)?;
    let m = py.detach(|| match centre {
        Some(c) => fit_view_matrix_with_centre(&rays, &Point3::from(c)),
        None => fit_view_matrix(&rays),
    });
    Ok(matrix3x4(py, &py_result(m)?))
}

/// The 25×25×2 deviation table from measured positions (N, 2) and deviations (N, 2):
/// ``method`` "least-squares" (with ``smoothing``) or "scan-convert".
#[pyfunction]
#[pyo3(signature = (uv_measured_m, deviation_m, active_side_m, method, smoothing=None))]
fn camera_fit_table<'py>(
    py: Python<'py>,
    uv_measured_m: &Bound<'py, PyAny>,
    deviation_m: &Bound<'py, PyAny>,
    active_side_m: f64,
    method: &str,
    smoothing: Option<f64>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let uv = rows::<2>(uv_measured_m, "uv_measured_m")?;
    let dev = rows::<2>(deviation_m, "deviation_m")?;
    let table = match (method, smoothing) {
        ("least-squares", Some(s)) => py.detach(|| fit_deviation_table(&uv, &dev, active_side_m, s)),
        ("least-squares", None) => match BenchFit::default().table {
            TableFit::LeastSquares { smoothing } => py.detach(|| fit_deviation_table(&uv, &dev, active_side_m, smoothing)),
            TableFit::ScanConvert => py.detach(|| scan_convert(&uv, &dev, active_side_m)),
        },
        ("scan-convert", None) => py.detach(|| scan_convert(&uv, &dev, active_side_m)),
        ("scan-convert", Some(_)) => return Err(to_py(Error::invalid("smoothing", "applies to method 'least-squares' only"))),
        (other, _) => return Err(to_py(Error::invalid("method", format!("{other:?} is not 'least-squares' or 'scan-convert'")))),
    };
    let t = py_result(table)?;
    Ok(Array3::from_shape_fn((TABLE_NODES, TABLE_NODES, 2), |(i, j, k)| t[i][j][k]).into_pyarray(py))
}

/// A camera model from 26 view matrices (3, 4) and tables (25, 25, 2), each validated.
#[pyfunction]
fn camera_model_from_parts(matrices: Vec<Vec<Vec<f64>>>, tables: Vec<Vec<Vec<Vec<f64>>>>, active_side_m: f64) -> PyResult<PyCameraModel> {
    let mut ms = Vec::with_capacity(matrices.len());
    for (i, m) in matrices.iter().enumerate() {
        if m.len() != 3 || m.iter().any(|r| r.len() != 4) {
            return Err(to_py(Error::invalid("matrices", format!("view {i}: matrix must be (3, 4)"))));
        }
        ms.push(nalgebra::Matrix3x4::from_fn(|r, c| m[r][c]));
    }
    let mut ts = Vec::with_capacity(tables.len());
    for (i, t) in tables.iter().enumerate() {
        if t.len() != TABLE_NODES || t.iter().any(|r| r.len() != TABLE_NODES || r.iter().any(|c| c.len() != 2)) {
            return Err(to_py(Error::invalid("tables", format!("view {i}: table must be (25, 25, 2)"))));
        }
        ts.push(Box::new(std::array::from_fn(|a| std::array::from_fn(|b| [t[a][b][0], t[a][b][1]]))));
    }
    Ok(PyCameraModel { inner: py_result(CameraModel::from_parts(&ms, ts, active_side_m))? })
}

/// One view's measurements on the simulated bench (``hiball::sim::bench::measure_view``) with
/// the LED ``distance_m`` away: ``(points (N, 3), mean uv (N, 2), std uv (N, 2))``.
#[pyfunction]
#[pyo3(signature = (optics, view, distance_m, config_json=None, seed=0, sensor=None, ball=None))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
fn bench_measure_view<'py>(
    py: Python<'py>,
    optics: PyRef<'_, PyTrueOptics>,
    view: i64,
    distance_m: f64,
    config_json: Option<&str>,
    seed: u64,
    sensor: Option<PyRef<'_, PySensorParams>>,
    ball: Option<PyRef<'_, PyHiBall>>,
) -> PyResult<(Arr2<'py>, Arr2<'py>, Arr2<'py>)> {
    let v = view_id(view)?;
    let cfg = bench_config(config_json)?;
    let params = sensor.map(|s| s.inner.clone()).unwrap_or_default();
    py_result(cfg.validate(&params))?;
    if !(distance_m.is_finite() && distance_m > 0.1) {
        return Err(to_py(Error::invalid("distance_m", format!("must be > 0.1 m, got {distance_m}"))));
    }
    let design = design_or(ball);
    let o = optics.inner.clone();
    let (rays, stds) = py.detach(|| bench::measure_view_seeded(&o, &design, &params, v, distance_m, &cfg, seed)).map_err(to_py)?;
    let pts: Vec<[f64; 3]> = rays.iter().map(|r| [r.point_in_ball.x, r.point_in_ball.y, r.point_in_ball.z]).collect();
    let uv: Vec<[f64; 2]> = rays.iter().map(|r| r.uv_m).collect();
    Ok((to_array2(py, &pts), to_array2(py, &uv), to_array2(py, &stds)))
}

/// Calibrate a unit on the simulated bench (``hiball::sim::bench::calibrate``; ``config_json``
/// a full or partial ``BenchConfig``, defaults from Rust). Returns ``{"model", "rays_per_view",
/// "sensor_std_arcsec", "config_json"}``.
#[pyfunction]
#[pyo3(signature = (optics, config_json=None, sensor=None, ball=None))]
fn bench_calibrate<'py>(
    py: Python<'py>,
    optics: PyRef<'_, PyTrueOptics>,
    config_json: Option<&str>,
    sensor: Option<PyRef<'_, PySensorParams>>,
    ball: Option<PyRef<'_, PyHiBall>>,
) -> PyResult<Bound<'py, PyDict>> {
    let cfg = bench_config(config_json)?;
    let params = sensor.map(|s| s.inner.clone()).unwrap_or_default();
    let design = design_or(ball);
    let o = optics.inner.clone();
    let res = py_result(py.detach(|| bench::calibrate(&o, &design, &params, &cfg)))?;
    let d = PyDict::new(py);
    d.set_item("model", Py::new(py, PyCameraModel { inner: res.model })?)?;
    d.set_item("rays_per_view", res.rays_per_view)?;
    d.set_item("sensor_std_arcsec", res.sensor_std_arcsec)?;
    d.set_item("config_json", serde_json::to_string(&cfg).expect("bench config serialises"))?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(bench_config_default_json, m)?)?;
    m.add_function(wrap_pyfunction!(camera_fit_view_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(camera_fit_table, m)?)?;
    m.add_function(wrap_pyfunction!(camera_model_from_parts, m)?)?;
    m.add_function(wrap_pyfunction!(bench_measure_view, m)?)?;
    m.add_function(wrap_pyfunction!(bench_calibrate, m)?)?;
    m.add_class::<PyHiBall>()?;
    m.add_class::<PyTrueOptics>()?;
    m.add_class::<PyCameraModel>()?;
    m.add("NUM_VIEWS", NUM_VIEWS)?;
    m.add("NUM_LENSES", hiball::ball::NUM_LENSES)?;
    m.add("NUM_LEPDS", hiball::ball::NUM_LEPDS)?;
    Ok(())
}
