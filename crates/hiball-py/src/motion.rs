//! Python binding of `hiball::motion`: the `Trajectory` class (numpy arrays in and out), TUM
//! files, preprocessing, drop-outs, placement, built-in paths and statistics. Reports come back
//! as plain dicts.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use hiball::motion::{self as m, Trajectory};

use crate::errors::{py_result, to_py};

/// A timed sequence of poses ``world_from_body`` (Hamilton quaternions, w last).
///
/// ``Trajectory(t, pos, quat_xyzw)``: ``t`` (N,) seconds, strictly increasing; ``pos`` (N, 3)
/// metres; ``quat_xyzw`` (N, 4), unit to 1e-3 (renormalised). The arrays are copies.
#[pyclass(name = "Trajectory", module = "hiball._hiball", frozen)]
#[derive(Clone)]
pub struct PyTrajectory {
    /// The core trajectory (other binding modules may take it from here).
    pub inner: Trajectory,
}

impl PyTrajectory {
    pub fn from_core(inner: Trajectory) -> Self {
        PyTrajectory { inner }
    }
}

/// `(pos (M, 3), quat_xyzw (M, 4))`.
type PosesArrays<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

fn invalid(what: &str, msg: impl Into<String>) -> PyErr {
    to_py(hiball::Error::invalid(what, msg))
}

#[pymethods]
impl PyTrajectory {
    #[new]
    fn new(
        t: PyArrayLike1<'_, f64, AllowTypeChange>,
        pos: PyArrayLike2<'_, f64, AllowTypeChange>,
        quat_xyzw: PyArrayLike2<'_, f64, AllowTypeChange>,
    ) -> PyResult<Self> {
        let t = t.as_array();
        let pos = pos.as_array();
        let q = quat_xyzw.as_array();
        let n = t.len();
        if pos.shape() != [n, 3] {
            return Err(invalid("pos", format!("shape {:?}, expected ({n}, 3)", pos.shape())));
        }
        if q.shape() != [n, 4] {
            return Err(invalid("quat_xyzw", format!("shape {:?}, expected ({n}, 4)", q.shape())));
        }
        let mut poses = Vec::with_capacity(n);
        for k in 0..n {
            let quat = Quaternion::new(q[[k, 3]], q[[k, 0]], q[[k, 1]], q[[k, 2]]);
            let norm = quat.norm();
            if norm.is_nan() || (norm - 1.0).abs() > m::tum::QUAT_NORM_TOLERANCE {
                return Err(invalid("quat_xyzw", format!("row {k} has norm {norm}, not 1")));
            }
            poses.push(Isometry3::from_parts(
                Translation3::new(pos[[k, 0]], pos[[k, 1]], pos[[k, 2]]),
                UnitQuaternion::new_normalize(quat),
            ));
        }
        let inner = py_result(Trajectory::new(t.to_vec(), poses))?;
        Ok(PyTrajectory { inner })
    }

    /// Sample times, seconds, shape (N,).
    #[getter]
    fn t<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.inner.t_s)
    }

    /// Positions, metres, shape (N, 3).
    #[getter]
    fn pos<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v: Vec<f64> = self.inner.poses.iter().flat_map(|p| p.translation.vector.iter().copied().collect::<Vec<_>>()).collect();
        PyArray1::from_vec(py, v).reshape([self.inner.len(), 3])
    }

    /// Orientations as unit quaternions ``x y z w``, shape (N, 4).
    #[getter]
    fn quat_xyzw<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v: Vec<f64> = self
            .inner
            .poses
            .iter()
            .flat_map(|p| {
                let q = p.rotation;
                [q.i, q.j, q.k, q.w]
            })
            .collect();
        PyArray1::from_vec(py, v).reshape([self.inner.len(), 4])
    }

    /// Last minus first time, seconds.
    #[getter]
    fn duration_s(&self) -> f64 {
        self.inner.duration_s()
    }

    /// Median sample interval, seconds.
    #[getter]
    fn median_dt_s(&self) -> f64 {
        self.inner.median_dt_s()
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Trajectory({} samples, {:.3} s from t = {} s)",
            self.inner.len(),
            self.inner.duration_s(),
            self.inner.t_s.first().copied().unwrap_or(0.0)
        )
    }

    /// Poses at the times ``t`` (seconds; a number or a 1-D array-like): linear position,
    /// slerp orientation, clamped outside the path. Returns ``(pos (M, 3), quat_xyzw (M, 4))``
    /// (M = 1 for a number).
    fn pose_at<'py>(
        &self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
    ) -> PyResult<PosesArrays<'py>> {
        let t: Vec<f64> = match t.extract::<f64>() {
            Ok(x) => vec![x],
            Err(_) => t.extract::<PyArrayLike1<'py, f64, AllowTypeChange>>()?.as_array().to_vec(),
        };
        let mut p = Vec::with_capacity(3 * t.len());
        let mut q = Vec::with_capacity(4 * t.len());
        for &tk in t.iter() {
            if tk.is_nan() {
                return Err(invalid("t", "contains NaN"));
            }
            let pose = self.inner.pose_at(tk);
            p.extend(pose.translation.vector.iter());
            let r = pose.rotation;
            q.extend([r.i, r.j, r.k, r.w]);
        }
        Ok((PyArray1::from_vec(py, p).reshape([t.len(), 3])?, PyArray1::from_vec(py, q).reshape([t.len(), 4])?))
    }

    /// Write this trajectory as a TUM file (atomically; shortest round-trip digits).
    fn write_tum(&self, path: std::path::PathBuf) -> PyResult<()> {
        py_result(m::write_tum(path, &self.inner))
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }
}

/// Read a TUM trajectory file (``t tx ty tz qx qy qz qw``). Raises ParseError (a ValueError)
/// naming the file, the line and what is wrong.
#[pyfunction]
fn read_tum(path: std::path::PathBuf) -> PyResult<PyTrajectory> {
    py_result(m::read_tum(path)).map(PyTrajectory::from_core)
}

/// Parse TUM text; ``source_name`` appears in error messages.
#[pyfunction]
#[pyo3(signature = (text, source_name = "<string>"))]
fn parse_tum(text: &str, source_name: &str) -> PyResult<PyTrajectory> {
    py_result(m::parse_tum(text, source_name)).map(PyTrajectory::from_core)
}

/// Write a trajectory as a TUM file, atomically.
#[pyfunction]
fn write_tum(path: std::path::PathBuf, traj: &PyTrajectory) -> PyResult<()> {
    py_result(m::write_tum(path, &traj.inner))
}

/// Format a trajectory as TUM text.
#[pyfunction]
fn format_tum(traj: &PyTrajectory) -> String {
    m::format_tum(&traj.inner)
}

/// Gap options: what the caller gave over `m::GapOptions::default()` (the one place the
/// defaults live).
fn gap_options(gap_factor: Option<f64>, min_gap_s: Option<f64>, max_bridge_s: Option<f64>, keep: &str) -> PyResult<m::GapOptions> {
    let split_policy = match keep {
        "longest" => m::SplitPolicy::KeepLongest,
        "all" => m::SplitPolicy::AllSegments,
        other => return Err(invalid("keep", format!("{other:?}; expected \"longest\" or \"all\""))),
    };
    let d = m::GapOptions::default();
    Ok(m::GapOptions {
        gap_factor: gap_factor.unwrap_or(d.gap_factor),
        min_gap_s: min_gap_s.unwrap_or(d.min_gap_s),
        max_bridge_s: max_bridge_s.unwrap_or(d.max_bridge_s),
        split_policy,
    })
}

fn report_dict<'py>(py: Python<'py>, r: &m::GapReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("median_dt_s", r.median_dt_s)?;
    d.set_item("threshold_s", r.threshold_s)?;
    let gaps = PyList::empty(py);
    for g in &r.gaps {
        let gd = PyDict::new(py);
        gd.set_item("start_s", g.start_s)?;
        gd.set_item("end_s", g.end_s)?;
        gd.set_item("duration_s", g.duration_s())?;
        gd.set_item("action", g.action.as_str())?;
        gaps.append(gd)?;
    }
    d.set_item("gaps", gaps)?;
    d.set_item("segments", r.segments.clone())?;
    d.set_item("kept_segment", r.kept_segment)?;
    d.set_item("samples_inserted", r.samples_inserted)?;
    d.set_item("bridged", r.bridged())?;
    d.set_item("split", r.split())?;
    d.set_item("longest_gap_s", r.longest_gap_s())?;
    d.set_item("summary", r.summary())?;
    Ok(d)
}

/// Detect capture drop-outs and say what ``handle_gaps`` would do (a dict: ``gaps`` with
/// ``start_s``, ``end_s``, ``duration_s``, ``action`` = "bridged" | "split", ``segments``, ...).
#[pyfunction]
#[pyo3(signature = (traj, gap_factor = None, min_gap_s = None, max_bridge_s = None, keep = "longest"))]
fn detect_gaps<'py>(
    py: Python<'py>,
    traj: &PyTrajectory,
    gap_factor: Option<f64>,
    min_gap_s: Option<f64>,
    max_bridge_s: Option<f64>,
    keep: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let opts = gap_options(gap_factor, min_gap_s, max_bridge_s, keep)?;
    let r = py_result(m::detect_gaps(&traj.inner, &opts))?;
    report_dict(py, &r)
}

/// Bridge drop-outs up to ``max_bridge_s`` (linear + slerp) and split at longer ones.
/// ``keep`` = "longest" (one segment) or "all". Returns ``(list of Trajectory, report dict)``.
#[pyfunction]
#[pyo3(signature = (traj, max_bridge_s = None, keep = "longest", gap_factor = None, min_gap_s = None))]
fn handle_gaps<'py>(
    py: Python<'py>,
    traj: &PyTrajectory,
    max_bridge_s: Option<f64>,
    keep: &str,
    gap_factor: Option<f64>,
    min_gap_s: Option<f64>,
) -> PyResult<(Vec<PyTrajectory>, Bound<'py, PyDict>)> {
    let opts = gap_options(gap_factor, min_gap_s, max_bridge_s, keep)?;
    let (segs, r) = py_result(m::handle_gaps(&traj.inner, &opts))?;
    Ok((segs.into_iter().map(PyTrajectory::from_core).collect(), report_dict(py, &r)?))
}

#[allow(clippy::too_many_arguments)]
fn preprocess_opts(
    cutoff_hz: Option<f64>,
    rate_hz: Option<f64>,
    order: Option<usize>,
    rebase_time: Option<bool>,
    gap_factor: Option<f64>,
    min_gap_s: Option<f64>,
    max_bridge_s: Option<f64>,
) -> PyResult<m::PreprocessOptions> {
    let d = m::PreprocessOptions::default();
    Ok(m::PreprocessOptions {
        cutoff_hz: cutoff_hz.unwrap_or(d.cutoff_hz),
        rate_hz: rate_hz.unwrap_or(d.rate_hz),
        order: order.unwrap_or(d.order),
        gaps: gap_options(gap_factor, min_gap_s, max_bridge_s, "longest")?,
        rebase_time: rebase_time.unwrap_or(d.rebase_time),
    })
}

/// The paper's preprocessing (§6.2.2): handle drop-outs (keep the longest segment), resample
/// at ``rate_hz`` (linear + slerp), zero-phase Butterworth low-pass at ``cutoff_hz``.
#[pyfunction]
#[pyo3(signature = (traj, cutoff_hz = None, rate_hz = None, order = None, rebase_time = None, gap_factor = None, min_gap_s = None, max_bridge_s = None))]
#[allow(clippy::too_many_arguments)]
fn preprocess(
    traj: &PyTrajectory,
    cutoff_hz: Option<f64>,
    rate_hz: Option<f64>,
    order: Option<usize>,
    rebase_time: Option<bool>,
    gap_factor: Option<f64>,
    min_gap_s: Option<f64>,
    max_bridge_s: Option<f64>,
) -> PyResult<PyTrajectory> {
    let opts = preprocess_opts(cutoff_hz, rate_hz, order, rebase_time, gap_factor, min_gap_s, max_bridge_s)?;
    py_result(m::preprocess(&traj.inner, &opts)).map(PyTrajectory::from_core)
}

/// ``preprocess`` also returning the drop-out report: ``(Trajectory, report dict)``.
#[pyfunction]
#[pyo3(signature = (traj, cutoff_hz = None, rate_hz = None, order = None, rebase_time = None, gap_factor = None, min_gap_s = None, max_bridge_s = None))]
#[allow(clippy::too_many_arguments)]
fn preprocess_with_report<'py>(
    py: Python<'py>,
    traj: &PyTrajectory,
    cutoff_hz: Option<f64>,
    rate_hz: Option<f64>,
    order: Option<usize>,
    rebase_time: Option<bool>,
    gap_factor: Option<f64>,
    min_gap_s: Option<f64>,
    max_bridge_s: Option<f64>,
) -> PyResult<(PyTrajectory, Bound<'py, PyDict>)> {
    let opts = preprocess_opts(cutoff_hz, rate_hz, order, rebase_time, gap_factor, min_gap_s, max_bridge_s)?;
    let (t, r) = py_result(m::preprocess_with_report(&traj.inner, &opts))?;
    Ok((PyTrajectory::from_core(t), report_dict(py, &r)?))
}

/// Zero-phase Butterworth low-pass of a uniformly sampled signal ``x`` (1-D), point-reflected
/// at the ends: the filter ``preprocess`` uses.
#[pyfunction]
#[pyo3(signature = (x, cutoff_hz, rate_hz, order = None))]
fn filtfilt<'py>(
    py: Python<'py>,
    x: PyArrayLike1<'py, f64, AllowTypeChange>,
    cutoff_hz: f64,
    rate_hz: f64,
    order: Option<usize>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let f = py_result(m::butterworth_low_pass(order.unwrap_or(m::filter::DEFAULT_ORDER), cutoff_hz, rate_hz))?;
    let x = x.as_array().to_vec();
    Ok(m::filtfilt(&f, &x).into_pyarray(py))
}

fn quat_list(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// Place a recorded path in the lab: rotate the world so ``up_axis`` ("+z", "+y", ...) becomes
/// +z, move its horizontal ``centring`` ("mean" | "bbox") to ``centre_xy``, mount the ball
/// (``mounting`` = "top_lens_up" | "identity" | a body_from_ball quaternion x y z w), optionally
/// set the mean height and keep ``ceiling_margin_m`` below the ceiling. Returns
/// ``(Trajectory, placement dict)``.
#[pyfunction]
#[pyo3(signature = (traj, centre_xy = (0.0, 0.0), up_axis = "+z", centring = "mean", head_height_m = None, mounting = None, ceiling_height_m = None, ceiling_margin_m = m::place::DEFAULT_CEILING_MARGIN_M))]
#[allow(clippy::too_many_arguments)]
fn place_in_lab<'py>(
    py: Python<'py>,
    traj: &PyTrajectory,
    centre_xy: (f64, f64),
    up_axis: &str,
    centring: &str,
    head_height_m: Option<f64>,
    mounting: Option<&Bound<'py, PyAny>>,
    ceiling_height_m: Option<f64>,
    ceiling_margin_m: f64,
) -> PyResult<(PyTrajectory, Bound<'py, PyDict>)> {
    let up_axis: m::UpAxis = py_result(up_axis.parse())?;
    let centring = match centring {
        "mean" => m::Centring::Mean,
        "bbox" | "bounding_box" => m::Centring::BoundingBox,
        other => return Err(invalid("centring", format!("{other:?}; expected \"mean\" or \"bbox\""))),
    };
    let mounting = match mounting {
        None => m::Mounting::TopLensUp,
        Some(obj) => {
            if let Ok(s) = obj.extract::<String>() {
                match s.as_str() {
                    "top_lens_up" => m::Mounting::TopLensUp,
                    "identity" => m::Mounting::Identity,
                    other => {
                        return Err(invalid(
                            "mounting",
                            format!("{other:?}; expected \"top_lens_up\", \"identity\" or a quaternion x y z w"),
                        ))
                    }
                }
            } else {
                let v: Vec<f64> = obj
                    .extract()
                    .map_err(|_| invalid("mounting", "expected \"top_lens_up\", \"identity\" or a quaternion x y z w"))?;
                if v.len() != 4 {
                    return Err(invalid("mounting", format!("a quaternion has 4 components x y z w, got {}", v.len())));
                }
                let q = Quaternion::new(v[3], v[0], v[1], v[2]);
                let q = UnitQuaternion::try_new(q, 1e-12).ok_or_else(|| invalid("mounting", "zero quaternion"))?;
                m::Mounting::Given(q)
            }
        }
    };
    let opts = m::PlaceOptions {
        up_axis,
        centring,
        centre_xy_m: [centre_xy.0, centre_xy.1],
        head_height_m,
        mounting,
        ceiling_height_m,
        ceiling_margin_m,
    };
    let (out, pl) = py_result(m::place_in_lab(&traj.inner, &opts))?;
    let d = PyDict::new(py);
    d.set_item("up_axis", up_axis.as_str())?;
    d.set_item("world_rotation_xyzw", quat_list(&pl.world_rotation))?;
    d.set_item("translation_m", [pl.translation_m.x, pl.translation_m.y, pl.translation_m.z])?;
    d.set_item("body_from_ball_xyzw", quat_list(&pl.body_from_ball))?;
    d.set_item("body_from_ball_angle_deg", pl.body_from_ball.angle().to_degrees())?;
    d.set_item("source_centre_xy_m", pl.source_centre_xy_m)?;
    d.set_item("ceiling_shift_m", pl.ceiling_shift_m)?;
    d.set_item("mean_tilt_deg", pl.mean_tilt_deg)?;
    d.set_item("max_tilt_deg", pl.max_tilt_deg)?;
    d.set_item("height_range_m", pl.height_range_m)?;
    Ok((PyTrajectory::from_core(out), d))
}

fn room(centre_xy: (f64, f64), floor_min_xy: (f64, f64), floor_max_xy: (f64, f64), ceiling_height_m: f64) -> m::Room {
    m::Room {
        centre_xy_m: [centre_xy.0, centre_xy.1],
        floor_min_xy_m: [floor_min_xy.0, floor_min_xy.1],
        floor_max_xy_m: [floor_max_xy.0, floor_max_xy.1],
        ceiling_height_m,
    }
}

/// A built-in path ("stationary", "slow", "walk", "vigorous") of ``duration_s`` seconds at
/// 1 kHz for ``seed``, placed in the room: the standing paths at ``centre_xy``, the walking ones
/// inside the floor rectangle ``floor_min_xy``–``floor_max_xy``, all below the ceiling. Held in
/// memory (up to an hour); :class:`GeneratedPath` streams the same poses for longer runs.
#[pyfunction]
#[pyo3(signature = (name, duration_s, seed, *, centre_xy, floor_min_xy, floor_max_xy, ceiling_height_m))]
fn generated_path(
    name: &str,
    duration_s: f64,
    seed: u64,
    centre_xy: (f64, f64),
    floor_min_xy: (f64, f64),
    floor_max_xy: (f64, f64),
    ceiling_height_m: f64,
) -> PyResult<PyTrajectory> {
    let room = room(centre_xy, floor_min_xy, floor_max_xy, ceiling_height_m);
    py_result(m::generated_path(name, duration_s, seed, &room)).map(PyTrajectory::from_core)
}

/// A built-in path made as it is read: the poses of :func:`generated_path`, bit for bit, in
/// constant memory for any duration up to a week (a lab given one streams it). Making one checks
/// the whole path against the room.
///
/// ``GeneratedPath(name, duration_s, seed, *, centre_xy, floor_min_xy, floor_max_xy,
/// ceiling_height_m)``, as :func:`generated_path`.
#[pyclass(name = "GeneratedPath", module = "hiball._hiball", frozen)]
pub struct PyGeneratedPath {
    /// The core path (the lab binding takes it from here).
    pub inner: m::GeneratedPath,
}

#[pymethods]
impl PyGeneratedPath {
    #[new]
    #[pyo3(signature = (name, duration_s, seed, *, centre_xy, floor_min_xy, floor_max_xy, ceiling_height_m))]
    fn new(
        py: Python<'_>,
        name: &str,
        duration_s: f64,
        seed: u64,
        centre_xy: (f64, f64),
        floor_min_xy: (f64, f64),
        floor_max_xy: (f64, f64),
        ceiling_height_m: f64,
    ) -> PyResult<Self> {
        let room = room(centre_xy, floor_min_xy, floor_max_xy, ceiling_height_m);
        let inner = py.detach(|| m::GeneratedPath::new(name, duration_s, seed, &room));
        Ok(PyGeneratedPath { inner: py_result(inner)? })
    }

    /// The built-in path's name.
    #[getter]
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    /// Duration, seconds.
    #[getter]
    fn duration_s(&self) -> f64 {
        self.inner.duration_s()
    }

    /// Number of samples.
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// Samples ``start`` to ``stop`` (exclusive, clamped to the path) as a
    /// :class:`Trajectory`, at most an hour of them.
    fn slice(&self, py: Python<'_>, start: usize, stop: usize) -> PyResult<PyTrajectory> {
        let max = (m::generated::MAX_GENERATED_DURATION_S * m::generated::GENERATED_RATE_HZ) as usize + 1;
        if stop.saturating_sub(start) > max {
            return Err(invalid("slice", format!("{} samples asked, at most {max} are made at once", stop - start)));
        }
        Ok(PyTrajectory::from_core(py.detach(|| self.inner.slice(start..stop))))
    }

    /// The whole path as a :class:`Trajectory` (at most an hour: longer paths are streamed).
    fn trajectory(&self, py: Python<'_>) -> PyResult<PyTrajectory> {
        let max_s = m::generated::MAX_GENERATED_DURATION_S;
        if self.inner.duration_s() > max_s {
            return Err(invalid(
                "duration_s",
                format!("{} s is longer than the {max_s} s a path held in memory may be; a lab streams it", self.inner.duration_s()),
            ));
        }
        Ok(PyTrajectory::from_core(py.detach(|| self.inner.trajectory())))
    }

    fn __repr__(&self) -> String {
        format!("GeneratedPath({:?}, {} s)", self.inner.name(), self.inner.duration_s())
    }
}

/// Speed and turn-rate statistics (after a 5 Hz zero-phase low-pass, cut at drop-outs), as a
/// dict: ``duration_s, rate_hz, speed_rms_m_s, speed_max_m_s, turn_rate_rms_deg_s,
/// turn_rate_max_deg_s, height_min_m, height_max_m, drop_outs``.
#[pyfunction]
fn motion_stats<'py>(py: Python<'py>, traj: &PyTrajectory) -> PyResult<Bound<'py, PyDict>> {
    let s = py_result(m::motion_stats(&traj.inner))?;
    let d = PyDict::new(py);
    d.set_item("duration_s", s.duration_s)?;
    d.set_item("rate_hz", s.rate_hz)?;
    d.set_item("speed_rms_m_s", s.speed_rms_m_s)?;
    d.set_item("speed_max_m_s", s.speed_max_m_s)?;
    d.set_item("turn_rate_rms_deg_s", s.turn_rate_rms_deg_s)?;
    d.set_item("turn_rate_max_deg_s", s.turn_rate_max_deg_s)?;
    d.set_item("height_min_m", s.height_min_m)?;
    d.set_item("height_max_m", s.height_max_m)?;
    d.set_item("drop_outs", s.drop_outs)?;
    Ok(d)
}

pub fn register(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_class::<PyTrajectory>()?;
    module.add_function(wrap_pyfunction!(read_tum, module)?)?;
    module.add_function(wrap_pyfunction!(parse_tum, module)?)?;
    module.add_function(wrap_pyfunction!(write_tum, module)?)?;
    module.add_function(wrap_pyfunction!(format_tum, module)?)?;
    module.add_function(wrap_pyfunction!(detect_gaps, module)?)?;
    module.add_function(wrap_pyfunction!(handle_gaps, module)?)?;
    module.add_function(wrap_pyfunction!(preprocess, module)?)?;
    module.add_function(wrap_pyfunction!(preprocess_with_report, module)?)?;
    module.add_function(wrap_pyfunction!(filtfilt, module)?)?;
    module.add_function(wrap_pyfunction!(place_in_lab, module)?)?;
    module.add_function(wrap_pyfunction!(generated_path, module)?)?;
    module.add_class::<PyGeneratedPath>()?;
    module.add_function(wrap_pyfunction!(motion_stats, module)?)?;
    module.add("GENERATED_PATH_NAMES", m::GENERATED_PATH_NAMES.to_vec())?;
    module.add("STANDING_HEAD_HEIGHT_M", m::generated::STANDING_HEAD_HEIGHT_M)?;
    Ok(())
}
