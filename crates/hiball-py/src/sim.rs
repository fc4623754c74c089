//! Python binding of `hiball::sim` and `hiball::tracker`: the simulated lab (`Lab`), the
//! tracker a notebook drives one measurement at a time (`Tracker`), and the batch call that runs
//! a whole closed-loop simulation in Rust (`simulate`). Configurations cross as JSON strings
//! (the Python layer converts dicts), so unknown or mistyped keys are refused with their name.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use hiball::ball::{ViewId, NUM_VIEWS};
use hiball::ceiling::LedId;
use hiball::device::{Hardware, MeasureRequest, Measurement, Outcome};
use hiball::select::view_footprint_on_ceiling;
use hiball::sensor::LedDrive;
use hiball::sim::{self, CameraChoice, Coverage, CoverageOptions, Lab, LabConfig, RunLog, RunOptions};
use hiball::tracker::{StepKind, Tracker, TrackerConfig};

use crate::ball::{PyCameraModel, PyTrueOptics};
use crate::ceiling::PyCeiling;
use crate::errors::{py_result, to_py};
use crate::motion::{PyGeneratedPath, PyTrajectory};
use hiball::motion::BallPath;
use crate::sensor::PySensorParams;

fn invalid(what: &str, msg: impl Into<String>) -> PyErr {
    to_py(hiball::Error::invalid(what, msg))
}

fn from_json<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> PyResult<T> {
    serde_json::from_str(text).map_err(|e| invalid(what, e.to_string()))
}

fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("configurations always serialise")
}

fn pose_from(pos: [f64; 3], quat_xyzw: [f64; 4]) -> PyResult<Isometry3<f64>> {
    let q = Quaternion::new(quat_xyzw[3], quat_xyzw[0], quat_xyzw[1], quat_xyzw[2]);
    let n = q.norm();
    let valid = n.is_finite() && (n - 1.0).abs() < 1e-3 && pos.iter().all(|v| v.is_finite());
    if !valid {
        return Err(invalid("pose", "position must be finite and the quaternion unit (x, y, z, w)"));
    }
    Ok(Isometry3::from_parts(Translation3::new(pos[0], pos[1], pos[2]), UnitQuaternion::from_quaternion(q)))
}

fn camera_choice(name: &str) -> PyResult<CameraChoice> {
    serde_json::from_value(serde_json::Value::String(name.to_owned())).map_err(|_| {
        invalid("camera", format!("{name:?} is not one of 'bench', 'true-optics', 'fitted-pinhole', 'design-pinhole'"))
    })
}

fn outcome_name(o: &Outcome) -> &'static str {
    match o {
        Outcome::Seen { .. } => "seen",
        Outcome::NotSeen => "not_seen",
        Outcome::Saturated => "saturated",
    }
}

/// The outcome as the batch arrays carry it: 0 seen, 1 not seen, 2 saturated.
pub(crate) fn outcome_code(o: &Outcome) -> i8 {
    match o {
        Outcome::Seen { .. } => 0,
        Outcome::NotSeen => 1,
        Outcome::Saturated => 2,
    }
}

/// One measurement as the dict `Lab.measure` (and `CibHost.measure`) return.
pub(crate) fn measurement_dict<'py>(py: Python<'py>, m: &Measurement) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t_s", m.t_s)?;
    d.set_item("duration_s", m.duration_s)?;
    d.set_item("outcome", outcome_name(&m.outcome))?;
    match m.outcome {
        Outcome::Seen { uv_m, var_uv_m2 } => {
            d.set_item("uv_m", uv_m.to_vec())?;
            d.set_item("var_uv_m2", var_uv_m2.to_vec())?;
        }
        _ => {
            d.set_item("uv_m", py.None())?;
            d.set_item("var_uv_m2", py.None())?;
        }
    }
    d.set_item("strength", m.strength)?;
    d.set_item("dark_before", m.raw.dark_before.to_vec())?;
    d.set_item("light", m.raw.light.to_vec())?;
    d.set_item("dark_after", m.raw.dark_after.to_vec())?;
    d.set_item("integrations", m.raw.integrations)?;
    Ok(d)
}

/// The answers of a batch call as arrays: `t_s`, `outcome` (0 seen, 1 not seen, 2 saturated),
/// `uv_m` (N, 2) and `var_uv_m2` (N, 2) with NaN unless seen, `strength`.
pub(crate) fn batch_dict<'py>(py: Python<'py>, got: &[Measurement]) -> PyResult<Bound<'py, PyDict>> {
    let len = got.len();
    let mut t = Array1::<f64>::zeros(len);
    let mut outcome = Array1::<i8>::zeros(len);
    let mut uv = Array2::<f64>::from_elem((len, 2), f64::NAN);
    let mut var = Array2::<f64>::from_elem((len, 2), f64::NAN);
    let mut strength = Array1::<f64>::zeros(len);
    for (k, m) in got.iter().enumerate() {
        t[k] = m.t_s;
        strength[k] = m.strength;
        outcome[k] = outcome_code(&m.outcome);
        if let Outcome::Seen { uv_m, var_uv_m2 } = m.outcome {
            uv[[k, 0]] = uv_m[0];
            uv[[k, 1]] = uv_m[1];
            var[[k, 0]] = var_uv_m2[0];
            var[[k, 1]] = var_uv_m2[1];
        }
    }
    let d = PyDict::new(py);
    d.set_item("t_s", t.into_pyarray(py))?;
    d.set_item("outcome", outcome.into_pyarray(py))?;
    d.set_item("uv_m", uv.into_pyarray(py))?;
    d.set_item("var_uv_m2", var.into_pyarray(py))?;
    d.set_item("strength", strength.into_pyarray(py))?;
    Ok(d)
}

/// The requests of a batch call (`measure_many`): equal-length arrays of views, LEDs, currents
/// and integrations for ball `ball`, every row checked before anything is measured; an error
/// names the row.
pub(crate) fn requests_from_arrays(
    views: &PyReadonlyArray1<'_, i64>,
    leds: &PyReadonlyArray1<'_, i64>,
    current_a: &PyReadonlyArray1<'_, f64>,
    integrations: &PyReadonlyArray1<'_, i64>,
    ball: u8,
) -> PyResult<Vec<MeasureRequest>> {
    let (v, l, c, n) = (views.as_array(), leds.as_array(), current_a.as_array(), integrations.as_array());
    let len = v.len();
    if l.len() != len || c.len() != len || n.len() != len {
        return Err(invalid("arrays", format!("views, leds, current_a and integrations must have one length (got {}, {}, {}, {})", len, l.len(), c.len(), n.len())));
    }
    (0..len)
        .map(|k| {
            if !(0..NUM_VIEWS as i64).contains(&v[k]) || l[k] < 0 || l[k] > u32::MAX as i64 || n[k] < 1 || n[k] > u32::MAX as i64 {
                return Err(invalid("request", format!("row {k}: view {}, led {}, integrations {} out of range", v[k], l[k], n[k])));
            }
            Ok(MeasureRequest { ball, view: ViewId(v[k] as u8), led: LedId(l[k] as u32), drive: LedDrive { current_a: c[k], integrations: n[k] as u32 } })
        })
        .collect()
}

/// The default lab configuration as JSON (the Python layer shows it as a dict).
#[pyfunction]
fn lab_config_default_json() -> String {
    to_json(&LabConfig::default())
}

/// The default tracker configuration as JSON.
#[pyfunction]
fn tracker_config_default_json() -> String {
    to_json(&TrackerConfig::default())
}

/// The shipped tuning file (``hiball::filter::SHIPPED_TUNING_JSON``), whose values are the
/// filter's default process noise and measurement-variance floor.
#[pyfunction]
fn shipped_tuning_json() -> &'static str {
    hiball::filter::SHIPPED_TUNING_JSON
}

/// The default run options as JSON.
#[pyfunction]
fn run_options_default_json() -> String {
    to_json(&RunOptions::default())
}

/// The streaming scorer's default options as JSON (`hiball::sim::ScoreOptions`).
#[pyfunction]
fn score_options_default_json() -> String {
    to_json(&sim::ScoreOptions::default())
}

/// A simulated lab (paper §6.2.2): the ceiling with perturbed true LED positions, one to four
/// HiBalls with their true optics and motion paths, and the sensor physics. It stands in for the
/// hardware: `measure` returns only what real hardware would; the truth is reached through the
/// `true_*` methods, for scoring.
///
/// ``Lab(ceiling, paths, config_json=None, sensor=None)``.
#[pyclass(name = "Lab", module = "hiball._hiball")]
pub struct PyLab {
    pub inner: Lab,
}

#[pymethods]
impl PyLab {
    #[new]
    #[pyo3(signature = (ceiling, paths, config_json=None, sensor=None))]
    fn new(ceiling: &PyCeiling, paths: Vec<Bound<'_, PyAny>>, config_json: Option<&str>, sensor: Option<&PySensorParams>) -> PyResult<Self> {
        let mut config: LabConfig = match config_json {
            Some(text) => from_json("lab config", text)?,
            None => LabConfig::default(),
        };
        if let Some(s) = sensor {
            config.sensor = s.inner.clone();
        }
        py_result(config.sensor.validate())?;
        let paths = paths
            .iter()
            .enumerate()
            .map(|(i, p)| {
                if let Ok(t) = p.cast::<PyTrajectory>() {
                    Ok(BallPath::Sampled(t.get().inner.clone()))
                } else if let Ok(g) = p.cast::<PyGeneratedPath>() {
                    Ok(BallPath::Generated(g.get().inner.clone()))
                } else {
                    Err(pyo3::exceptions::PyTypeError::new_err(format!(
                        "paths[{i}]: a Trajectory or a GeneratedPath, got {}",
                        p.get_type().name().map(|n| n.to_string()).unwrap_or_default()
                    )))
                }
            })
            .collect::<PyResult<Vec<BallPath>>>()?;
        Ok(PyLab { inner: py_result(Lab::new((*ceiling.inner).clone(), paths, config))? })
    }

    /// The configuration as JSON.
    fn config_json(&self) -> String {
        to_json(self.inner.config())
    }

    /// Act out faults from now on, given as JSON: `occlusions` (list of `from_s`,
    /// `to_s`, `lenses`, optional `ball`), `dead_leds`, `panel_shifts` (`at_s`, `panel`,
    /// `offset_m`), `wild_fraction`, `seed`. They happen inside the simulated hardware. Bad
    /// values raise `ValueError` naming the field.
    fn set_faults(&mut self, faults_json: &str) -> PyResult<()> {
        let faults: sim::Faults = from_json("faults", faults_json)?;
        py_result(self.inner.set_faults(faults))
    }

    /// The faults this lab acts out, as JSON.
    fn faults_json(&self) -> String {
        to_json(self.inner.faults())
    }

    /// The ceiling as designed (what a tracker is told).
    #[getter]
    fn ceiling(&self) -> PyCeiling {
        PyCeiling { inner: std::sync::Arc::new(self.inner.ceiling().clone()) }
    }

    /// Number of HiBalls.
    #[getter]
    fn num_balls(&self) -> usize {
        self.inner.num_balls()
    }

    /// The hardware clock, seconds.
    #[getter]
    fn now_s(&self) -> f64 {
        self.inner.now_s()
    }

    /// The shortest ball path's duration, seconds.
    #[getter]
    fn duration_s(&self) -> f64 {
        self.inner.duration_s()
    }

    /// Let time pass without measuring.
    fn wait(&mut self, dt_s: f64) -> PyResult<()> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(invalid("dt_s", format!("must be finite and >= 0, got {dt_s}")));
        }
        self.inner.wait(dt_s);
        Ok(())
    }

    /// One measurement: flash `led` with `current_a` for `integrations` samples per phase and read
    /// the LEPD of `view` of HiBall `ball`. Returns a dict: `t_s`, `duration_s`, `outcome`
    /// ('seen', 'not_seen', 'saturated'), `uv_m`, `var_uv_m2` (None unless seen), `strength`,
    /// and the raw counts `dark_before`, `light`, `dark_after`. A request that would break an LED
    /// limit raises `LimitError` and is not executed.
    #[pyo3(signature = (view, led, current_a, integrations, ball=0))]
    fn measure<'py>(&mut self, py: Python<'py>, view: u8, led: u32, current_a: f64, integrations: u32, ball: u8) -> PyResult<Bound<'py, PyDict>> {
        let req = MeasureRequest { ball, view: ViewId(view), led: LedId(led), drive: LedDrive { current_a, integrations } };
        let m = py_result(self.inner.measure(&req))?;
        measurement_dict(py, &m)
    }

    /// Many measurements in sequence (one batch call): arrays `views`, `leds`, `current_a`,
    /// `integrations` of equal length. Returns a dict of arrays: `t_s`, `outcome` (0 seen, 1 not
    /// seen, 2 saturated), `uv_m` (N, 2) and `var_uv_m2` (N, 2) with NaN unless seen, `strength`.
    #[pyo3(signature = (views, leds, current_a, integrations, ball=0))]
    fn measure_many<'py>(
        &mut self,
        py: Python<'py>,
        views: PyReadonlyArray1<'_, i64>,
        leds: PyReadonlyArray1<'_, i64>,
        current_a: PyReadonlyArray1<'_, f64>,
        integrations: PyReadonlyArray1<'_, i64>,
        ball: u8,
    ) -> PyResult<Bound<'py, PyDict>> {
        let reqs = requests_from_arrays(&views, &leds, &current_a, &integrations, ball)?;
        let mut got = Vec::with_capacity(reqs.len());
        for (k, req) in reqs.iter().enumerate() {
            got.push(py_result(self.inner.measure(req)).map_err(|e| invalid("request", format!("row {k}: {e}")))?);
        }
        batch_dict(py, &got)
    }

    /// Truth (for scoring): `(position (3,), quat_xyzw (4,))` of ball `ball` at lab time `t_s`.
    #[pyo3(signature = (t_s, ball=0))]
    fn true_pose(&self, t_s: f64, ball: u8) -> PyResult<([f64; 3], [f64; 4])> {
        if ball as usize >= self.inner.num_balls() {
            return Err(invalid("ball", format!("{ball} out of range (the lab has {})", self.inner.num_balls())));
        }
        let p = self.inner.truth().world_from_ball(ball, t_s);
        let v = p.translation.vector;
        let q = p.rotation;
        Ok(([v.x, v.y, v.z], [q.i, q.j, q.k, q.w]))
    }

    /// Truth (for scoring): the true LED positions, (N, 3) metres.
    fn true_led_positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let p = self.inner.truth().led_positions_m().to_vec();
        Array2::from_shape_fn((p.len(), 3), |(i, a)| p[i][a]).into_pyarray(py)
    }

    /// Truth (for scoring): the true optics of ball `ball`.
    #[pyo3(signature = (ball=0))]
    fn true_optics(&self, ball: u8) -> PyResult<PyTrueOptics> {
        if ball as usize >= self.inner.num_balls() {
            return Err(invalid("ball", format!("{ball} out of range")));
        }
        Ok(PyTrueOptics { inner: self.inner.truth().optics(ball).clone() })
    }

    /// The runtime camera model a tracker would use for ball `ball`: 'bench' (the unit's bench
    /// calibration on the simulated goniometer, cached), 'true-optics' (3×4 + 25×25 tables fitted
    /// to the unit's true optics, a study option), 'fitted-pinhole' (those 3×4 matrices, no
    /// tables) or 'design-pinhole'.
    #[pyo3(signature = (kind="bench", ball=0))]
    fn camera_model(&self, kind: &str, ball: u8) -> PyResult<PyCameraModel> {
        if ball as usize >= self.inner.num_balls() {
            return Err(invalid("ball", format!("{ball} out of range")));
        }
        Ok(PyCameraModel { inner: py_result(sim::camera_for(&self.inner, ball, camera_choice(kind)?))? })
    }

    /// LEDs each of the 26 views sees from a pose, by the true optics and true LED positions of
    /// ball `ball`: an (26,) int array. ``margin_m`` enlarges each view's footprint in the
    /// candidate search (default: the coverage map's, ``CoverageOptions``).
    #[pyo3(signature = (position, quat_xyzw, ball=0, margin_m=None))]
    fn views_seeing<'py>(&self, py: Python<'py>, position: [f64; 3], quat_xyzw: [f64; 4], ball: u8, margin_m: Option<f64>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        let margin_m = margin_m.unwrap_or(CoverageOptions::default().margin_m);
        if ball as usize >= self.inner.num_balls() {
            return Err(invalid("ball", format!("{ball} out of range")));
        }
        let pose = pose_from(position, quat_xyzw)?;
        let camera = hiball::ball::CameraModel::pinhole(self.inner.design(ball));
        let mut counts = [0u32; NUM_VIEWS];
        let mut scratch = Vec::new();
        sim::views_seeing_leds(self.inner.ceiling(), self.inner.truth().led_positions_m(), &camera, self.inner.truth().optics(ball), &pose, margin_m, &mut counts, &mut scratch);
        Ok(PyArray1::from_vec(py, counts.to_vec()))
    }

    /// Coverage over a grid of poses (top lens up, random yaw), by the true optics of ball 0 and
    /// the true LED positions. Options as JSON (`heights_m`, `grid_step_m`, `inset_m`, `seed`,
    /// `margin_m`). Returns `(positions (P, 3), yaw_rad (P,), leds_per_view (P, 26))`.
    #[pyo3(signature = (options_json=None))]
    fn coverage<'py>(&self, py: Python<'py>, options_json: Option<&str>) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<u32>>)> {
        let opts: CoverageOptions = match options_json {
            Some(t) => from_json("coverage options", t)?,
            None => CoverageOptions::default(),
        };
        let c: Coverage = py.detach(|| Coverage::compute(self.inner.ceiling(), self.inner.truth().led_positions_m(), self.inner.design(0), self.inner.truth().optics(0), &opts));
        let n = c.positions_m.len();
        let pos = Array2::from_shape_fn((n, 3), |(i, a)| c.positions_m[i][a]);
        let counts = Array2::from_shape_fn((n, NUM_VIEWS), |(i, v)| c.leds_per_view[i][v]);
        Ok((pos.into_pyarray(py), Array1::from(c.yaw_rad).into_pyarray(py), counts.into_pyarray(py)))
    }
}

/// Footprints of the 26 views on the ceiling plane `height_m` for a pose, through `camera`
/// (§5.3): a (26, 4, 2) array of world (x, y) corners, NaN for views that do not reach it.
#[pyfunction]
fn view_footprints<'py>(py: Python<'py>, camera: &PyCameraModel, position: [f64; 3], quat_xyzw: [f64; 4], height_m: f64) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let pose = pose_from(position, quat_xyzw)?;
    let mut out = Array3::<f64>::from_elem((NUM_VIEWS, 4, 2), f64::NAN);
    for v in 0..NUM_VIEWS {
        if let Some(c) = view_footprint_on_ceiling(&camera.inner, ViewId(v as u8), &pose, height_m) {
            for k in 0..4 {
                out[[v, k, 0]] = c[k][0];
                out[[v, k, 1]] = c[k][1];
            }
        }
    }
    Ok(out.into_pyarray(py))
}

/// The tracker configuration and run options from their JSON (defaults when absent).
pub(crate) fn configs(tracker_config_json: Option<&str>, run_options_json: Option<&str>) -> PyResult<(TrackerConfig, RunOptions)> {
    let config = match tracker_config_json {
        Some(t) => from_json("tracker config", t)?,
        None => TrackerConfig::default(),
    };
    let opts = match run_options_json {
        Some(t) => from_json("run options", t)?,
        None => RunOptions::default(),
    };
    Ok((config, opts))
}

fn kind_name(k: &StepKind) -> String {
    match k {
        StepKind::Updated => "updated".into(),
        StepKind::Rejected(r) => format!("rejected:{r:?}"),
        StepKind::NotSeen => "not_seen".into(),
        StepKind::Saturated => "saturated".into(),
        StepKind::NoCandidate => "no_candidate".into(),
    }
}

fn stats_dict<'py>(py: Python<'py>, tracker: &Tracker) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let s = tracker.stats();
    d.set_item("measurements", s.measurements)?;
    d.set_item("not_seen", s.not_seen)?;
    d.set_item("saturated", s.saturated)?;
    d.set_item("no_candidate", s.no_candidate)?;
    d.set_item("lost_lock", s.lost_lock)?;
    let why = PyDict::new(py);
    why.set_item("coasting", s.lost_lock_coasting)?;
    why.set_item("uncertain", s.lost_lock_uncertain)?;
    why.set_item("geometry", s.lost_lock_geometry)?;
    why.set_item("innovations", s.lost_lock_innovations)?;
    why.set_item("misses", s.lost_lock_misses)?;
    why.set_item("no_led_in_view", s.lost_lock_no_led)?;
    d.set_item("lost_lock_by_reason", why)?;
    d.set_item("acquisitions", s.acquisitions)?;
    d.set_item("acquisitions_locked", s.acquisitions_locked)?;
    d.set_item("relocked_by_probation", s.relocked_by_probation)?;
    d.set_item("tracker_time_unlocked_s", s.time_unlocked_s)?;
    let (mut up, mut inv, mut oor, mut beh, mut gate, mut num) = (0, 0, 0, 0, 0, 0);
    for b in 0..tracker.num_balls() {
        if let Some(f) = tracker.filter_stats(b) {
            up += f.updates;
            inv += f.rejected_invalid;
            oor += f.rejected_out_of_range;
            beh += f.rejected_behind;
            gate += f.rejected_gate;
            num += f.rejected_numerical;
        }
    }
    d.set_item("updates", up)?;
    let r = PyDict::new(py);
    r.set_item("invalid", inv)?;
    r.set_item("out_of_range", oor)?;
    r.set_item("behind_view", beh)?;
    r.set_item("gate", gate)?;
    r.set_item("numerical", num)?;
    d.set_item("rejected_by_reason", r)?;
    d.set_item("rejected", inv + oor + beh + gate + num)?;
    Ok(d)
}

fn led_db_arrays<'py>(py: Python<'py>, tracker: &Tracker) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<u32>>) {
    let leds = tracker.led_database().leds();
    let pos = Array2::from_shape_fn((leds.len(), 3), |(i, a)| leds[i].position_m[a]);
    let upd = Array1::from_iter(leds.iter().map(|l| l.updates));
    (pos.into_pyarray(py), upd.into_pyarray(py))
}

fn log_dict<'py>(py: Python<'py>, log: RunLog) -> PyResult<Bound<'py, PyDict>> {
    let n = log.len();
    let d = PyDict::new(py);
    let a3 = |v: &Vec<[f64; 3]>| Array2::from_shape_fn((n, 3), |(i, a)| v[i][a]);
    let a4 = |v: &Vec<[f64; 4]>| Array2::from_shape_fn((n, 4), |(i, a)| v[i][a]);
    d.set_item("position_m", a3(&log.position_m).into_pyarray(py))?;
    d.set_item("quat_xyzw", a4(&log.quat_xyzw).into_pyarray(py))?;
    d.set_item("true_position_m", a3(&log.true_position_m).into_pyarray(py))?;
    d.set_item("true_quat_xyzw", a4(&log.true_quat_xyzw).into_pyarray(py))?;
    d.set_item("t_s", Array1::from(log.t_s).into_pyarray(py))?;
    d.set_item("ball", Array1::from(log.ball).into_pyarray(py))?;
    d.set_item("kind", Array1::from(log.kind).into_pyarray(py))?;
    d.set_item("locked", Array1::from(log.locked).into_pyarray(py))?;
    d.set_item("state", Array1::from(log.state).into_pyarray(py))?;
    d.set_item("position_std_m", Array1::from(log.position_std_m).into_pyarray(py))?;
    d.set_item("geometry_std_m", Array1::from(log.geometry_std_m).into_pyarray(py))?;
    d.set_item("view", Array1::from(log.view).into_pyarray(py))?;
    d.set_item("led", Array1::from(log.led).into_pyarray(py))?;
    d.set_item("innovation_mahalanobis2", Array1::from(log.innovation_mahalanobis2).into_pyarray(py))?;
    Ok(d)
}

/// Run a whole closed-loop simulation in Rust (paper §6.2.2): the tracker drives `lab` for
/// `run_options.duration_s` simulated seconds. Returns a dict: the log arrays (`t_s`, `ball`,
/// `position_m`, `quat_xyzw`, `true_position_m`, `true_quat_xyzw`, `kind`, `locked`,
/// `state` (0 fresh, 1 locked, 2 degraded, 3 lost, 4 not tracked), `position_std_m`, `geometry_std_m`, `view`, `led`, `innovation_mahalanobis2`), `stats`, the final LED database (`led_positions_m`,
/// `led_updates`, `led_database_json`), `wall_seconds` and `simulator_seconds` (the part of
/// it the lab spent simulating measurements; the rest is the tracker's).
///
/// `led_database_json`, when given, is an LED database saved by an earlier run (what a restarted
/// tracker keeps, §5.4); it is validated whole before the run starts. `camera`, when given, is
/// the runtime camera model every ball's tracker uses (a bench calibration, §5.1) instead of the
/// run options' `camera` choice.
#[pyfunction]
#[pyo3(signature = (lab, tracker_config_json=None, run_options_json=None, led_database_json=None, camera=None, led_database_source=None))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    led_database_json: Option<&str>,
    camera: Option<PyRef<'_, PyCameraModel>>,
    led_database_source: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    let lab_identity = hiball::identity::FileIdentity::for_ceiling(lab.inner.ceiling(), Some(lab.inner.config().seed));
    let mut led_warnings: Vec<String> = Vec::new();
    let leds = match led_database_json {
        Some(text) => {
            let (db, w) = py_result(hiball::filter::LedDatabase::from_json_for(text, led_database_source.unwrap_or("LED database"), &lab_identity, Some(lab.inner.ceiling().len())))?;
            led_warnings = w;
            Some(db)
        }
        None => None,
    };
    let stream = sim::StreamOptions { keep_log: true, ..sim::StreamOptions::default() };
    run_to_dict(py, lab, config, opts, leds, camera, lab_identity, led_warnings, &stream, None)
}

/// Run the closed loop as `stream` asks and return the `simulate` dict: the log arrays when kept,
/// `run_metrics_json` (from the streaming scorer when it ran, else from the log), `score_json`
/// (the streaming scorer's figures), `tum_files` (the TUM files written), `stats`, the final LED
/// database and `wall_seconds`.
#[allow(clippy::too_many_arguments)]
fn run_to_dict<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    config: TrackerConfig,
    opts: RunOptions,
    leds: Option<hiball::filter::LedDatabase>,
    camera: Option<PyRef<'_, PyCameraModel>>,
    lab_identity: hiball::identity::FileIdentity,
    led_warnings: Vec<String>,
    stream: &sim::StreamOptions,
    record: Option<(&mut Option<crate::record::PendingRecording>, &serde_json::Value)>,
) -> PyResult<Bound<'py, PyDict>> {
    let lab_inner = &mut lab.inner;
    let started = std::time::Instant::now();
    let simulated_before = lab_inner.simulator_compute_s();
    let cameras = camera.map(|c| vec![c.inner.clone(); lab_inner.num_balls()]);
    let result = py.detach(|| match record {
        None => sim::run_closed_loop_streamed(lab_inner, config, &opts, leds, cameras, stream),
        Some((pending, notes)) => {
            let recorder = pending.as_mut().expect("a pending recording").recorder();
            let mut sink = hiball::server::RecorderSink::new(recorder, "simulate");
            sim::run_closed_loop_streamed_with_sinks(lab_inner, config, &opts, leds, cameras, stream, &mut [&mut sink], notes)
        }
    });
    let wall = started.elapsed().as_secs_f64();
    let simulated = lab_inner.simulator_compute_s() - simulated_before;
    let (tracker, out) = py_result(result)?;
    let metrics_json = match (&out.score, &out.log) {
        (Some(s), _) => Some(to_json(&s.lock)),
        (None, Some(log)) => Some(to_json(&log.metrics())),
        (None, None) => None,
    };
    let d = match out.log {
        Some(log) => log_dict(py, log)?,
        None => PyDict::new(py),
    };
    if let Some(m) = metrics_json {
        d.set_item("run_metrics_json", m)?;
    }
    if let Some(s) = &out.score {
        d.set_item("score_json", to_json(s))?;
    }
    if let Some(p) = &out.prediction {
        d.set_item("prediction_json", to_json(p))?;
    }
    if let Some((e, t)) = &out.tum {
        d.set_item("tum_files", (e.to_string_lossy().into_owned(), t.to_string_lossy().into_owned()))?;
    }
    d.set_item("stats", stats_dict(py, &tracker)?)?;
    let (pos, upd) = led_db_arrays(py, &tracker);
    d.set_item("led_positions_m", pos)?;
    d.set_item("led_updates", upd)?;
    let mut db = tracker.led_database().clone();
    db.set_identity(Some(lab_identity));
    d.set_item("led_database_json", db.to_json())?;
    d.set_item("led_database_warnings", led_warnings)?;
    d.set_item("wall_seconds", wall)?;
    d.set_item("simulator_seconds", simulated)?;
    Ok(d)
}

/// `simulate` that scores as it goes (`hiball::sim::StreamScorer`, memory flat in the run's
/// length) and keeps the log only when `keep_log`. `score_options_json` are the scorer's options
/// (`ball`, `stationary`, `point_distance_m`, `settle_s`, `edge_s`, `cutoff_hz`, `filter_order`,
/// `block_s`, `margin_s`, `bins`, `bin_span_s`; defaults when absent); the figures come back as
/// `score_json`. With `tum_dir`, `estimate.tum` and `truth.tum` of ball `tum_ball` are written
/// there as the run goes (default: the scored ball; beginning with the comment lines `tum_header`), under exclusive
/// temporary names renamed into place when the run has succeeded; their paths come back as
/// `tum_files`. With `predict_ms` (look-aheads in ms, each > 0 and at most 100), the scored
/// ball's predictions that far ahead are scored against the truth after every estimate in lock
/// (`hiball::sim::predict`): the figures come back as `prediction_json`, a list with one entry
/// per look-ahead (the tracker's `pose_at`; `baseline`, the constant-velocity extrapolation;
/// `hold`, no prediction). Other arguments and the rest of the dict as `simulate`.
#[pyfunction]
#[pyo3(signature = (lab, tracker_config_json=None, run_options_json=None, led_database_json=None, camera=None, led_database_source=None, score_options_json=None, keep_log=false, tum_dir=None, tum_ball=None, tum_header=None, predict_ms=None, record=None, record_notes_json=None))]
#[allow(clippy::too_many_arguments)]
fn simulate_streamed<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    led_database_json: Option<&str>,
    camera: Option<PyRef<'_, PyCameraModel>>,
    led_database_source: Option<&str>,
    score_options_json: Option<&str>,
    keep_log: bool,
    tum_dir: Option<std::path::PathBuf>,
    tum_ball: Option<u8>,
    tum_header: Option<&str>,
    predict_ms: Option<Vec<f64>>,
    record: Option<std::path::PathBuf>,
    record_notes_json: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    if let Some(ms) = &predict_ms {
        py_result(sim::predict::validate_lookaheads_ms("predict_ms", ms))?;
    }
    let record = match record {
        Some(path) => {
            let notes: serde_json::Value = match record_notes_json {
                Some(t) => from_json("record notes", t)?,
                None => serde_json::Value::Null,
            };
            Some((path, notes))
        }
        None => None,
    };
    let score: sim::ScoreOptions = match score_options_json {
        Some(t) => from_json("score options", t)?,
        None => sim::ScoreOptions::default(),
    };
    py_result(score.validate())?;
    let tum_ball = tum_ball.unwrap_or(score.ball);
    if score.ball as usize >= lab.inner.num_balls() || tum_ball as usize >= lab.inner.num_balls() {
        return Err(invalid("ball", format!("ball {} / {} out of range (the lab has {})", score.ball, tum_ball, lab.inner.num_balls())));
    }
    if let Some(dir) = &tum_dir {
        if !dir.is_dir() {
            return Err(invalid("tum_dir", format!("{} is not a folder", dir.display())));
        }
    }
    let lab_identity = hiball::identity::FileIdentity::for_ceiling(lab.inner.ceiling(), Some(lab.inner.config().seed));
    let mut led_warnings: Vec<String> = Vec::new();
    let leds = match led_database_json {
        Some(text) => {
            let (db, w) = py_result(hiball::filter::LedDatabase::from_json_for(text, led_database_source.unwrap_or("LED database"), &lab_identity, Some(lab.inner.ceiling().len())))?;
            led_warnings = w;
            Some(db)
        }
        None => None,
    };
    let predict = predict_ms.map(|ms| (score.ball, ms));
    let stream = sim::StreamOptions { keep_log, score: Some(score), tum: tum_dir.map(|d| (d, tum_ball, tum_header.unwrap_or("").to_string())), predict };
    match record {
        None => run_to_dict(py, lab, config, opts, leds, camera, lab_identity, led_warnings, &stream, None),
        Some((path, notes)) => {
            let pending = py_result(crate::record::PendingRecording::create(&path, crate::server::lab_identity(&lab.inner)))?;
            let mut pending = Some(pending);
            let d = run_to_dict(py, lab, config, opts, leds, camera, lab_identity, led_warnings, &stream, Some((&mut pending, &notes)));
            let d = match d {
                Ok(d) => d,
                Err(e) => {
                    // The partial file is removed: it must not pass for a whole recording.
                    if let Some(p) = pending.take() {
                        p.abandon();
                    }
                    return Err(e);
                }
            };
            let written = py_result(pending.take().expect("the recording is still pending").commit())?;
            let r = PyDict::new(py);
            r.set_item("path", path.to_string_lossy().into_owned())?;
            r.set_item("measurements", written.measurements)?;
            r.set_item("estimates", written.estimates)?;
            r.set_item("led_snapshots", written.led_snapshots)?;
            r.set_item("bytes", written.bytes)?;
            d.set_item("record", r)?;
            Ok(d)
        }
    }
}

/// How far `Tracker.pose_at` reaches: `(max_prediction_s, history_s)`, the look-ahead it
/// predicts at most and how far back it keeps estimates, seconds.
#[pyfunction]
fn pose_at_limits() -> (f64, f64) {
    (hiball::tracker::MAX_PREDICTION_S, hiball::tracker::POSE_HISTORY_S)
}

/// The fault scenarios: a list of `(name, summary, criterion)`, in order.
#[pyfunction]
fn scenario_list() -> Vec<(String, String, String)> {
    sim::SCENARIOS.iter().map(|s| (s.name.to_string(), s.summary.to_string(), s.criterion.to_string())).collect()
}

/// Run fault scenario `name` with `seed` (`hiball::sim::Scenario`): the lab acts out
/// the scenario's faults, the tracker runs with acquisition on, and the run is scored against
/// the scenario's pass criterion. Returns a dict: `report_json` (the report: metrics, relock
/// times, every check and `passed`), the log arrays as `simulate` gives them, `stats`, the true
/// and estimated LED positions at the end, and `wall_seconds`. An unknown name raises
/// `ValueError` listing the names.
#[pyfunction]
#[pyo3(signature = (name, seed=1))]
fn run_scenario<'py>(py: Python<'py>, name: &str, seed: u64) -> PyResult<Bound<'py, PyDict>> {
    let started = std::time::Instant::now();
    let name = name.to_string();
    let run = py_result(py.detach(move || sim::run_scenario(&name, seed)))?;
    let wall = started.elapsed().as_secs_f64();
    let sim::ScenarioRun { report, log, tracker, lab } = run;
    let d = log_dict(py, log)?;
    d.set_item("report_json", to_json(&report))?;
    d.set_item("stats", stats_dict(py, &tracker)?)?;
    let (pos, upd) = led_db_arrays(py, &tracker);
    d.set_item("led_positions_m", pos)?;
    d.set_item("led_updates", upd)?;
    let truth = lab.truth().led_positions_m().to_vec();
    d.set_item("true_led_positions_m", Array2::from_shape_fn((truth.len(), 3), |(i, a)| truth[i][a]).into_pyarray(py))?;
    d.set_item("wall_seconds", wall)?;
    Ok(d)
}

/// The Python name of why a ball is not in lock.
fn lock_loss_name(l: hiball::tracker::LockLoss) -> &'static str {
    use hiball::tracker::LockLoss;
    match l {
        LockLoss::NotAcquired => "not_acquired",
        LockLoss::Coasting => "coasting",
        LockLoss::Uncertain => "uncertain",
        LockLoss::Innovations => "innovations",
        LockLoss::Misses => "misses",
        LockLoss::Recovering => "recovering",
        LockLoss::Degraded => "degraded",
        LockLoss::Geometry => "geometry",
        LockLoss::NoLedInView => "no_led_in_view",
    }
}

/// The tracker, driven one measurement at a time (for notebooks): ``Tracker(lab,
/// tracker_config_json=None, run_options_json=None)`` starts as the run options say — from
/// nothing by default (each ball is acquired, §5.5, before it is tracked), or from the true
/// poses plus error with `start_from_truth`; `step(lab)` first (re)acquires any ball that needs
/// it, as `simulate` does, then runs one measurement cycle and returns the estimate as a dict.
///
/// With `device` (``tcp://HOST:PORT`` or ``replay:FILE.mcap``) instead of `lab`, the tracker
/// drives that device (no Lab: built as ``run_device`` builds it, from a cold start, `camera_file`
/// the bench calibration over TCP) and `step()` takes no lab; every ball that needs it is
/// acquired before a step.
#[pyclass(name = "Tracker", module = "hiball._hiball")]
pub struct PyTracker {
    inner: Tracker,
    acquire: hiball::acquire::AcquireParams,
    device: Option<(crate::server::Device, hiball::session::SessionOptions)>,
}

#[pymethods]
impl PyTracker {
    #[new]
    #[pyo3(signature = (lab=None, tracker_config_json=None, run_options_json=None, device=None, camera_file=None))]
    fn new(py: Python<'_>, lab: Option<&PyLab>, tracker_config_json: Option<&str>, run_options_json: Option<&str>, device: Option<&str>, camera_file: Option<&str>) -> PyResult<Self> {
        let (config, opts) = configs(tracker_config_json, run_options_json)?;
        match (lab, device) {
            (Some(lab), None) => Ok(PyTracker { inner: py_result(sim::start_for_run(&lab.inner, config, &opts, None))?, acquire: opts.acquire, device: None }),
            (None, Some(spec)) => {
                let config = if spec.starts_with("replay:") { tracker_config_json.map(|_| config) } else { Some(config) };
                let (dev, mut tracker, session, _) = crate::server::open_device(py, spec, config, &opts, camera_file, false, hiball::cib::TcpConnector::DEFAULT_TIMEOUT_S, None)?;
                if session.use_acquisition {
                    tracker.set_relock_by_acquisition();
                }
                Ok(PyTracker { inner: tracker, acquire: opts.acquire, device: Some((dev, session)) })
            }
            _ => Err(invalid("Tracker", "give either a lab or a device")),
        }
    }

    /// One measurement cycle on the tracker's device (made with `device=`): acquisition first
    /// for every ball that needs it. The same dict as `step(lab)`.
    fn step_device<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let Some((dev, session)) = self.device.as_mut() else { return Err(invalid("Tracker", "made with a lab: call step(lab)")) };
        let hw = dev.hardware();
        if session.use_acquisition {
            for b in 0..self.inner.num_balls() {
                if self.inner.needs_acquisition(b) {
                    py_result(self.inner.acquire(hw, b, &session.acquire))?;
                }
            }
        }
        let e = py_result(self.inner.step(hw))?;
        estimate_dict(py, &e)
    }

    /// One measurement cycle against `lab`. Returns a dict: `t_s`, `ball`, `position_m`,
    /// `quat_xyzw`, `kind` ('updated', 'rejected:<reason>', 'not_seen', 'saturated',
    /// 'no_candidate'), `view`, `led` (None when no candidate), `locked`, `lock_loss` (why not
    /// in lock: 'not_acquired', 'coasting', 'uncertain', 'geometry', 'innovations', 'misses',
    /// 'recovering', 'degraded' — still tracking, too uncertain to claim lock — or
    /// 'no_led_in_view'; None while locked), `state` ('fresh', 'locked', 'degraded', 'lost',
    /// 'not-tracked'), `position_std_m`, `geometry_position_std_m` (what the LEDs read in the last
    /// 20 ms pin by themselves; infinite when they do not), `innovation_mahalanobis2` (NaN
    /// unless updated).
    fn step<'py>(&mut self, py: Python<'py>, lab: &mut PyLab) -> PyResult<Bound<'py, PyDict>> {
        if self.device.is_some() {
            return Err(invalid("Tracker", "made with a device: call step_device()"));
        }
        for b in 0..self.inner.num_balls() {
            if self.inner.needs_acquisition(b) {
                py_result(self.inner.acquire(&mut lab.inner, b, &self.acquire))?;
            }
        }
        let e = py_result(self.inner.step(&mut lab.inner))?;
        estimate_dict(py, &e)
    }

    /// Counters so far (measurements, updates, rejections by reason, lock losses).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        stats_dict(py, &self.inner)
    }

    /// The LED database as its JSON file format.
    fn led_database_json(&self) -> String {
        self.inner.led_database().to_json()
    }

    /// Load an LED database saved earlier (refused whole if damaged or for another ceiling).
    fn load_led_database(&mut self, path: std::path::PathBuf) -> PyResult<()> {
        let n = self.inner.led_database().len();
        let db = py_result(hiball::filter::LedDatabase::load(&path, Some(n)))?;
        py_result(self.inner.set_led_database(db))
    }

    /// Save the LED database atomically.
    fn save_led_database(&self, path: std::path::PathBuf) -> PyResult<()> {
        py_result(self.inner.led_database().save(&path))
    }

    /// Estimated LED positions (N, 3) and their update counts (N,).
    fn led_estimates<'py>(&self, py: Python<'py>) -> (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<u32>>) {
        led_db_arrays(py, &self.inner)
    }

    /// The current pose estimate of ball `ball`: `(position (3,), quat_xyzw (4,))`.
    #[pyo3(signature = (ball=0))]
    fn pose(&self, ball: usize) -> PyResult<([f64; 3], [f64; 4])> {
        let f = self.inner.filter(ball).ok_or_else(|| invalid("ball", format!("{ball} out of range")))?;
        let p = f.world_from_ball();
        let v = p.translation.vector;
        let q = p.rotation;
        Ok(([v.x, v.y, v.z], [q.i, q.j, q.k, q.w]))
    }

    /// The pose of ball `ball` and its covariance at device time `t_s` (OpenXR's
    /// `xrLocateSpace` at a predicted display time): in the past (down to one second before
    /// the last estimate) interpolated between the kept estimates, at the last estimate's time
    /// that estimate, up to 100 ms after it predicted by the filter's process model without
    /// changing the filter. A dict: `t_s`, `ball`, `position_m`, `quat_xyzw`,
    /// `velocity_m_per_s` (world), `angular_velocity_rad_per_s` (ball frame), `covariance`
    /// (6×6: position in m, then orientation as a ball-frame rotation vector in rad; in the
    /// past its diagonal only), `time` ('past', 'now', 'predicted'), `state` (the lock state of
    /// the estimate it comes from) and `locked`. A `t_s` out of range is a ValueError naming it.
    #[pyo3(signature = (t_s, ball=0))]
    fn pose_at<'py>(&self, py: Python<'py>, t_s: f64, ball: usize) -> PyResult<Bound<'py, PyDict>> {
        let p = py_result(self.inner.pose_at(ball, t_s))?;
        let d = PyDict::new(py);
        let v = p.world_from_ball.translation.vector;
        let q = p.world_from_ball.rotation;
        d.set_item("t_s", p.t_s)?;
        d.set_item("ball", p.ball)?;
        d.set_item("position_m", [v.x, v.y, v.z])?;
        d.set_item("quat_xyzw", [q.i, q.j, q.k, q.w])?;
        let vel = p.velocity_m_per_s;
        let w = p.angular_velocity_rad_per_s;
        d.set_item("velocity_m_per_s", [vel.x, vel.y, vel.z])?;
        d.set_item("angular_velocity_rad_per_s", [w.x, w.y, w.z])?;
        let rows: Vec<[f64; 6]> = (0..6).map(|r| std::array::from_fn(|c| p.covariance[(r, c)])).collect();
        d.set_item("covariance", PyArray2::from_vec2(py, &rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).map_err(|e| invalid("covariance", e.to_string()))?)?;
        d.set_item("time", p.time.name())?;
        d.set_item("state", p.state.name())?;
        d.set_item("locked", p.locked())?;
        Ok(d)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyLab>()?;
    m.add_class::<PyTracker>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_streamed, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_list, m)?)?;
    m.add_function(wrap_pyfunction!(pose_at_limits, m)?)?;
    m.add_function(wrap_pyfunction!(run_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(view_footprints, m)?)?;
    m.add_function(wrap_pyfunction!(lab_config_default_json, m)?)?;
    m.add_function(wrap_pyfunction!(tracker_config_default_json, m)?)?;
    m.add_function(wrap_pyfunction!(shipped_tuning_json, m)?)?;
    m.add_function(wrap_pyfunction!(run_options_default_json, m)?)?;
    m.add_function(wrap_pyfunction!(score_options_default_json, m)?)?;
    register_acquisition(m)?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// acquisition (paper §5.5) — kept in this one block

/// Acquire ball `ball` of `lab` from nothing (paper §5.5: scan every 13th LED with the central
/// LEPD, sample a patch around the hit, disambiguate the views, verify by selective measurement),
/// on the lab's clock from its current time. `run_options_json` gives the camera choice and the
/// acquisition tunables (`acquire`); `led_database_json` an LED map saved by an earlier run
/// (default: the design positions). Returns a dict: the summary (`ball`, `started_s`, `ended_s`,
/// `duration_s`, `measurements`, `hits`, `hypotheses_verified`, `patch_measurements`,
/// `verify_measurements`, `local`, `locked`, and `rejected`: the hypotheses verification turned
/// down, by the lock monitor's reason — `no_led_in_view`, `misses`, `innovations`, `uncertain`,
/// `unconverged`), and when locked the acquired `position_m`,
/// `quat_xyzw`, `position_std_m`, with the lab's truth at the same time (`true_position_m`,
/// `true_quat_xyzw`, `position_error_m`) for scoring.
#[pyfunction]
#[pyo3(signature = (lab, tracker_config_json=None, run_options_json=None, led_database_json=None, ball=0))]
fn acquire<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    led_database_json: Option<&str>,
    ball: u8,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    if ball as usize >= lab.inner.num_balls() {
        return Err(invalid("ball", format!("{ball} out of range (the lab has {} balls)", lab.inner.num_balls())));
    }
    let mut tracker = py_result(sim::start_unlocked(&lab.inner, config, &opts))?;
    if let Some(text) = led_database_json {
        let db = py_result(hiball::filter::LedDatabase::from_json(text, "LED database", Some(lab.inner.ceiling().len())))?;
        py_result(tracker.set_led_database(db))?;
    }
    let lab_inner = &mut lab.inner;
    let summary = py_result(py.detach(|| tracker.acquire(lab_inner, ball as usize, &opts.acquire)))?;
    let d = PyDict::new(py);
    d.set_item("ball", summary.ball)?;
    d.set_item("started_s", summary.started_s)?;
    d.set_item("ended_s", summary.ended_s)?;
    d.set_item("duration_s", summary.duration_s())?;
    d.set_item("measurements", summary.measurements)?;
    d.set_item("hits", summary.hits)?;
    d.set_item("hypotheses_verified", summary.hypotheses_verified)?;
    d.set_item("patch_measurements", summary.patch_measurements)?;
    d.set_item("verify_measurements", summary.verify_measurements)?;
    d.set_item("local", summary.local)?;
    d.set_item("locked", summary.locked)?;
    let r = summary.rejected;
    let rejected = PyDict::new(py);
    for (k, v) in [("no_led_in_view", r.no_led_in_view), ("misses", r.misses), ("innovations", r.innovations), ("uncertain", r.uncertain), ("unconverged", r.unconverged)] {
        rejected.set_item(k, v)?;
    }
    d.set_item("rejected", rejected)?;
    if summary.locked {
        let f = tracker.filter(ball as usize).ok_or_else(|| invalid("ball", "out of range"))?;
        let est = f.world_from_ball();
        let truth = lab.inner.truth().world_from_ball(ball, f.time_s());
        let (p, q) = (est.translation.vector, est.rotation);
        let (tp, tq) = (truth.translation.vector, truth.rotation);
        d.set_item("position_m", vec![p.x, p.y, p.z])?;
        d.set_item("quat_xyzw", vec![q.i, q.j, q.k, q.w])?;
        let v = f.variances();
        d.set_item("position_std_m", (0..3).map(|i| v[i]).fold(0.0f64, f64::max).sqrt())?;
        d.set_item("true_position_m", vec![tp.x, tp.y, tp.z])?;
        d.set_item("true_quat_xyzw", vec![tq.i, tq.j, tq.k, tq.w])?;
        d.set_item("position_error_m", (p - tp).norm())?;
    }
    Ok(d)
}

fn register_acquisition(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(acquire, m)?)?;
    Ok(())
}

fn estimate_dict<'py>(py: Python<'py>, e: &hiball::tracker::Estimate) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t_s", e.t_s)?;
    d.set_item("ball", e.ball)?;
    let p = e.world_from_ball.translation.vector;
    d.set_item("position_m", vec![p.x, p.y, p.z])?;
    let q = e.world_from_ball.rotation;
    d.set_item("quat_xyzw", vec![q.i, q.j, q.k, q.w])?;
    d.set_item("kind", kind_name(&e.kind))?;
    d.set_item("kind_code", e.kind.code())?;
    d.set_item("view", e.choice.map(|c| c.view.0))?;
    d.set_item("led", e.choice.map(|c| c.led.0))?;
    d.set_item("locked", e.locked)?;
    d.set_item("lock_loss", e.lock_loss.map(lock_loss_name))?;
    d.set_item("state", e.state.name())?;
    d.set_item("position_std_m", e.position_std_m)?;
    d.set_item("geometry_position_std_m", e.geometry_position_std_m)?;
    d.set_item("innovation_mahalanobis2", e.mahalanobis2.unwrap_or(f64::NAN))?;
    Ok(d)
}

