//! Python binding of `hiball::sensor`: parameters, batch simulation and interpretation of
//! dark-light-dark readings, the noise budget, automatic gain control and cycle timing.
//!
//! Module-level functions carry a `sensor_` prefix in `hiball._hiball` (the extension is shared
//! by all modules); `hiball.sensor` re-exports them under their plain names.

use hiball::device::Outcome;
use hiball::sensor::{self as s, LedDrive, RawSample, SensorParams, Spot, CHANNELS};
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{py_result, to_py};

fn invalid(what: &str, msg: impl Into<String>) -> PyErr {
    to_py(hiball::Error::invalid(what, msg))
}

/// All parameters of the measurement chain (LEPD, electronics, timing, AGC), with units and
/// sources documented in the Rust core (`hiball::sensor::SensorParams`).
///
/// ``SensorParams(**overrides)`` starts from the defaults; ``to_dict()`` lists every field.
#[pyclass(name = "SensorParams", module = "hiball._hiball")]
#[derive(Clone)]
pub struct PySensorParams {
    pub inner: SensorParams,
}

#[pymethods]
impl PySensorParams {
    #[new]
    #[pyo3(signature = (**overrides))]
    fn new(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut inner = SensorParams::default();
        if let Some(d) = overrides {
            for (k, v) in d.iter() {
                let name: String = k.extract()?;
                let value: f64 = v
                    .extract()
                    .map_err(|_| invalid(&name, "must be a number"))?;
                py_result(inner.set(&name, value))?;
            }
        }
        Ok(PySensorParams { inner })
    }

    /// Parse TOML text; errors name ``source``, the line and what is wrong.
    #[staticmethod]
    #[pyo3(signature = (text, source = "<string>"))]
    fn from_toml(text: &str, source: &str) -> PyResult<Self> {
        Ok(PySensorParams {
            inner: py_result(SensorParams::from_toml_str(text, source))?,
        })
    }

    /// Read a TOML file.
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(PySensorParams {
            inner: py_result(SensorParams::from_toml_file(path))?,
        })
    }

    /// The parameters as TOML text.
    fn to_toml(&self) -> PyResult<String> {
        py_result(self.inner.to_toml_string())
    }

    /// Every field name, sorted.
    #[staticmethod]
    fn field_names() -> Vec<String> {
        SensorParams::field_names()
    }

    /// ``{name: value}`` for every field (integers for integer fields).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for name in SensorParams::field_names() {
            let v = py_result(self.inner.get(&name))?;
            if SensorParams::is_integer_field(&name) {
                d.set_item(&name, v as u64)?;
            } else {
                d.set_item(&name, v)?;
            }
        }
        Ok(d)
    }

    /// The value of one field.
    fn get(&self, py: Python<'_>, name: &str) -> PyResult<Py<PyAny>> {
        let v = py_result(self.inner.get(name))?;
        Ok(if SensorParams::is_integer_field(name) {
            (v as u64).into_pyobject(py)?.into_any().unbind()
        } else {
            v.into_pyobject(py)?.into_any().unbind()
        })
    }

    /// Set one field (validated; unchanged on error).
    fn set(&mut self, name: &str, value: f64) -> PyResult<()> {
        py_result(self.inner.set(name, value))
    }

    /// A copy with some fields changed.
    #[pyo3(signature = (**overrides))]
    fn replace(&self, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut inner = self.inner.clone();
        if let Some(d) = overrides {
            for (k, v) in d.iter() {
                let name: String = k.extract()?;
                let value: f64 = v
                    .extract()
                    .map_err(|_| invalid(&name, "must be a number"))?;
                py_result(inner.set(&name, value))?;
            }
        }
        Ok(PySensorParams { inner })
    }

    /// Photocurrent (A) for an optical power (W) reaching the LEPD: responsivity × power.
    fn photocurrent_a(&self, optical_power_w: f64) -> f64 {
        self.inner.photocurrent_a(optical_power_w)
    }

    fn __eq__(&self, other: PyRef<'_, PySensorParams>) -> bool {
        self.inner == other.inner
    }

    fn __repr__(&self) -> String {
        format!("{:?}", self.inner)
    }
}

fn params_or_default(params: Option<PyRef<'_, PySensorParams>>) -> SensorParams {
    params.map(|p| p.inner.clone()).unwrap_or_default()
}

/// Simulate one dark-light-dark reading per row: spot ``uv[i]`` (metres, shape (N, 2)) with
/// photocurrent ``current_a[i]`` (A, shape (N,)), a constant background photocurrent, the LED
/// drive (``led_current_a``, ``integrations``) and one seeded RNG for the whole batch.
/// Returns ``{"dark_before", "light", "dark_after"}`` as (N, 4) int64 arrays of accumulated
/// counts (channels x+, x−, y+, y−) and ``"integrations"`` as (N,) uint32.
#[pyfunction]
#[pyo3(name = "sensor_simulate_readings", signature = (params, uv, current_a, background_a, led_current_a, integrations, seed))]
#[allow(clippy::too_many_arguments)]
fn simulate_readings<'py>(
    py: Python<'py>,
    params: Option<PyRef<'_, PySensorParams>>,
    uv: PyReadonlyArray2<'py, f64>,
    current_a: PyReadonlyArray1<'py, f64>,
    background_a: f64,
    led_current_a: f64,
    integrations: u32,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let p = params_or_default(params);
    let uv = uv.as_array();
    let cur = current_a.as_array();
    let n = uv.shape()[0];
    if uv.shape()[1] != 2 {
        return Err(invalid(
            "uv",
            format!("must have shape (N, 2), got {:?}", uv.shape()),
        ));
    }
    if cur.len() != n {
        return Err(invalid(
            "current_a",
            format!("must have shape ({n},), got ({},)", cur.len()),
        ));
    }
    if integrations > p.max_integrations {
        return Err(invalid(
            "integrations",
            format!(
                "{integrations} exceeds max_integrations {}",
                p.max_integrations
            ),
        ));
    }
    let drive = LedDrive {
        current_a: led_current_a,
        integrations,
    };
    let uv_rows: Vec<[f64; 2]> = (0..n).map(|i| [uv[[i, 0]], uv[[i, 1]]]).collect();
    let cur_rows: Vec<f64> = cur.iter().copied().collect();
    let raws = py_result(
        py.detach(|| s::simulate_batch(&p, &uv_rows, &cur_rows, background_a, &drive, seed)),
    )?;
    let mut db = Array2::<i64>::zeros((n, CHANNELS));
    let mut li = Array2::<i64>::zeros((n, CHANNELS));
    let mut da = Array2::<i64>::zeros((n, CHANNELS));
    let ints = Array1::<u32>::from_elem(n, integrations);
    for (i, raw) in raws.iter().enumerate() {
        for c in 0..CHANNELS {
            db[[i, c]] = raw.dark_before[c];
            li[[i, c]] = raw.light[c];
            da[[i, c]] = raw.dark_after[c];
        }
    }
    let d = PyDict::new(py);
    d.set_item("dark_before", db.into_pyarray(py))?;
    d.set_item("light", li.into_pyarray(py))?;
    d.set_item("dark_after", da.into_pyarray(py))?;
    d.set_item("integrations", ints.into_pyarray(py))?;
    Ok(d)
}

fn check_counts(name: &str, a: &numpy::ndarray::ArrayView2<'_, i64>, n: usize) -> PyResult<()> {
    if a.shape() != [n, CHANNELS] {
        return Err(invalid(
            name,
            format!("must have shape ({n}, 4), got {:?}", a.shape()),
        ));
    }
    Ok(())
}

/// Interpret raw readings (arrays as from ``sensor_simulate_readings``). Returns
/// ``(strength (N,), uv (N, 2) m, var_uv (N, 2) m², outcome (N,) int8)`` with outcome 0 = seen,
/// 1 = not seen, 2 = saturated; uv and var_uv are NaN unless seen.
#[pyfunction]
#[pyo3(name = "sensor_interpret", signature = (params, dark_before, light, dark_after, integrations))]
#[allow(clippy::type_complexity)]
fn interpret<'py>(
    py: Python<'py>,
    params: Option<PyRef<'_, PySensorParams>>,
    dark_before: PyReadonlyArray2<'py, i64>,
    light: PyReadonlyArray2<'py, i64>,
    dark_after: PyReadonlyArray2<'py, i64>,
    integrations: PyReadonlyArray1<'py, u32>,
) -> PyResult<(
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray2<f64>>,
    Bound<'py, numpy::PyArray1<i8>>,
)> {
    let p = params_or_default(params);
    let ints = integrations.as_array();
    let n = ints.len();
    let (db, li, da) = (
        dark_before.as_array(),
        light.as_array(),
        dark_after.as_array(),
    );
    check_counts("dark_before", &db, n)?;
    check_counts("light", &li, n)?;
    check_counts("dark_after", &da, n)?;
    let mut strength = Array1::<f64>::zeros(n);
    let mut uv = Array2::<f64>::from_elem((n, 2), f64::NAN);
    let mut var = Array2::<f64>::from_elem((n, 2), f64::NAN);
    let mut code = Array1::<i8>::zeros(n);
    py.detach(|| {
        for i in 0..n {
            let mut raw = RawSample {
                integrations: ints[i],
                ..RawSample::default()
            };
            for c in 0..CHANNELS {
                raw.dark_before[c] = db[[i, c]];
                raw.light[c] = li[[i, c]];
                raw.dark_after[c] = da[[i, c]];
            }
            let (st, outcome) = s::interpret(&p, &raw);
            strength[i] = st;
            code[i] = match outcome {
                Outcome::Seen { uv_m, var_uv_m2 } => {
                    for k in 0..2 {
                        uv[[i, k]] = uv_m[k];
                        var[[i, k]] = var_uv_m2[k];
                    }
                    0
                }
                Outcome::NotSeen => 1,
                Outcome::Saturated => 2,
            };
        }
    });
    Ok((
        strength.into_pyarray(py),
        uv.into_pyarray(py),
        var.into_pyarray(py),
        code.into_pyarray(py),
    ))
}

fn parts_dict<'py>(py: Python<'py>, v: &s::VarianceParts) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("shot_signal_m2", v.shot_signal_m2)?;
    d.set_item("shot_background_m2", v.shot_background_m2)?;
    d.set_item("sheet_johnson_m2", v.sheet_johnson_m2)?;
    d.set_item("amp_voltage_m2", v.amp_voltage_m2)?;
    d.set_item("feedback_johnson_m2", v.feedback_johnson_m2)?;
    d.set_item("quantisation_m2", v.quantisation_m2)?;
    d.set_item("flicker_residual_m2", v.flicker_residual_m2)?;
    d.set_item("total_m2", v.total_m2)?;
    Ok(d)
}

/// The noise budget of one spot at ``uv`` (m) with photocurrent ``current_a`` (A):
/// ``{"u": {part: m²}, "v": {...}, "strength": counts, "snr": [snr_u, snr_v]}``.
#[pyfunction]
#[pyo3(name = "sensor_noise_budget", signature = (params, uv, current_a, background_a, integrations))]
fn noise_budget<'py>(
    py: Python<'py>,
    params: Option<PyRef<'_, PySensorParams>>,
    uv: [f64; 2],
    current_a: f64,
    background_a: f64,
    integrations: u32,
) -> PyResult<Bound<'py, PyDict>> {
    let p = params_or_default(params);
    let b = s::noise_budget(
        &p,
        &[Spot {
            uv_m: uv,
            current_a,
        }],
        background_a,
        integrations,
    );
    let d = PyDict::new(py);
    d.set_item("u", parts_dict(py, &b.u)?)?;
    d.set_item("v", parts_dict(py, &b.v)?)?;
    d.set_item("strength", b.strength)?;
    d.set_item("snr", b.snr.to_vec())?;
    Ok(d)
}

/// Wall time of one dark-light-dark cycle (s) for a drive.
#[pyfunction]
#[pyo3(name = "sensor_cycle_duration_s", signature = (params, integrations, current_a = None))]
fn cycle_duration_s(
    params: Option<PyRef<'_, PySensorParams>>,
    integrations: u32,
    current_a: Option<f64>,
) -> f64 {
    let params = params_or_default(params);
    // Full drive unless told: the LED's most current (`SensorParams::led_max_current_a`).
    let current_a = current_a.unwrap_or(params.led_max_current_a);
    s::cycle_duration_s(
        &params,
        &LedDrive {
            current_a,
            integrations,
        },
    )
}

/// Time the LED is on during a cycle (s) for a drive.
#[pyfunction]
#[pyo3(name = "sensor_led_on_time_s", signature = (params, integrations, current_a = None))]
fn led_on_time_s(
    params: Option<PyRef<'_, PySensorParams>>,
    integrations: u32,
    current_a: Option<f64>,
) -> f64 {
    let params = params_or_default(params);
    // Full drive unless told: the LED's most current (`SensorParams::led_max_current_a`).
    let current_a = current_a.unwrap_or(params.led_max_current_a);
    s::led_on_time_s(
        &params,
        &LedDrive {
            current_a,
            integrations,
        },
    )
}

/// Automatic gain control (paper §5.2): one strength factor per LED.
///
/// ``drive_for(led, distance_m) -> (current_a, integrations)``;
/// ``update(led, distance_m, current_a, integrations, strength, saturated)``.
#[pyclass(name = "Agc", module = "hiball._hiball")]
pub struct PyAgc {
    inner: s::Agc,
}

impl PyAgc {
    fn check(&self, led: usize) -> PyResult<()> {
        if led < self.inner.len() {
            Ok(())
        } else {
            Err(invalid(
                "led",
                format!("{led} out of range 0..{}", self.inner.len()),
            ))
        }
    }
}

#[pymethods]
impl PyAgc {
    #[new]
    #[pyo3(signature = (n_leds, params = None))]
    fn new(n_leds: usize, params: Option<PyRef<'_, PySensorParams>>) -> PyResult<Self> {
        let p = params_or_default(params);
        py_result(p.validate())?;
        Ok(PyAgc {
            inner: s::Agc::new(n_leds, &p),
        })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    /// LED current (A) and integrations for flashing ``led`` at ``distance_m``.
    fn drive_for(&self, led: usize, distance_m: f64) -> PyResult<(f64, u32)> {
        self.check(led)?;
        let d = self.inner.drive_for(led, distance_m);
        Ok((d.current_a, d.integrations))
    }

    /// Feed back a reading's strength (and whether it saturated).
    fn update(
        &mut self,
        led: usize,
        distance_m: f64,
        current_a: f64,
        integrations: u32,
        strength: f64,
        saturated: bool,
    ) -> PyResult<()> {
        self.check(led)?;
        self.inner.update(
            led,
            distance_m,
            &LedDrive {
                current_a,
                integrations,
            },
            strength,
            saturated,
        );
        Ok(())
    }

    /// The strength factor of ``led`` (counts·m²/A).
    fn factor(&self, led: usize) -> PyResult<f64> {
        self.check(led)?;
        Ok(self.inner.factor(led).unwrap_or(f64::NAN))
    }

    /// Set the strength factor of ``led`` (clamped to the limits).
    fn set_factor(&mut self, led: usize, factor: f64) -> PyResult<()> {
        self.check(led)?;
        if !self.inner.set_factor(led, factor) {
            return Err(invalid("factor", format!("must be finite, got {factor}")));
        }
        Ok(())
    }

    /// All factors as a numpy array.
    fn factors<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        let v: Vec<f64> = (0..self.inner.len())
            .map(|i| self.inner.factor(i).unwrap_or(f64::NAN))
            .collect();
        numpy::PyArray1::from_vec(py, v)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySensorParams>()?;
    m.add_class::<PyAgc>()?;
    m.add_function(wrap_pyfunction!(simulate_readings, m)?)?;
    m.add_function(wrap_pyfunction!(interpret, m)?)?;
    m.add_function(wrap_pyfunction!(noise_budget, m)?)?;
    m.add_function(wrap_pyfunction!(cycle_duration_s, m)?)?;
    m.add_function(wrap_pyfunction!(led_on_time_s, m)?)?;
    m.add("SENSOR_OUTCOME_SEEN", 0i8)?;
    m.add("SENSOR_OUTCOME_NOT_SEEN", 1i8)?;
    m.add("SENSOR_OUTCOME_SATURATED", 2i8)?;
    m.add("SENSOR_CHANNELS", CHANNELS)?;
    Ok(())
}
