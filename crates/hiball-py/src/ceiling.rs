//! Python binding of `hiball::ceiling`: the `Ceiling` and `PulseGuard` classes and the LED
//! emitter model. numpy arrays out for per-LED data; one call per batch.

use std::sync::Arc;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;

use hiball::ceiling::{self as core, LedAddress, LedId};

use crate::errors::py_result;

fn led_id(id: i64, n: usize) -> PyResult<LedId> {
    if id >= 0 && (id as u64) < n as u64 {
        Ok(LedId(id as u32))
    } else {
        py_result(Err(hiball::Error::invalid(
            "LED id",
            format!("{id} is not an LED of this ceiling (it has {n})"),
        )))
    }
}

/// The LED Ceiling (paper §4.2): LEDs, panels, daisy-chain addressing and a spatial index.
///
/// Build with `Ceiling.unc_default()`, `Ceiling.from_file(path)`, `Ceiling.from_toml(text, name)`,
/// `Ceiling.rectangle(columns, rows, height_m)` or `Ceiling.synthetic_grid(n_leds, height_m)`.
/// LED ids are the row indices of `positions()`.
#[pyclass(name = "Ceiling", module = "hiball._hiball", frozen)]
#[derive(Clone)]
pub struct PyCeiling {
    pub inner: Arc<core::Ceiling>,
}

impl PyCeiling {
    fn wrap(c: core::Ceiling) -> Self {
        PyCeiling { inner: Arc::new(c) }
    }
}

#[pymethods]
impl PyCeiling {
    /// The built-in UNC lab: L-shaped, 94 panels, 3,008 LEDs, ceiling at 2.95 m.
    #[staticmethod]
    fn unc_default() -> Self {
        Self::wrap(core::Ceiling::unc_default())
    }

    /// Read a TOML layout file. Raises ParseError (a ValueError) naming the file and line, or
    /// HiballIOError (an OSError).
    #[staticmethod]
    fn from_file(path: std::path::PathBuf) -> PyResult<Self> {
        py_result(core::Ceiling::from_file(path)).map(Self::wrap)
    }

    /// Parse a TOML layout from a string; `name` names it in error messages.
    #[staticmethod]
    #[pyo3(signature = (src, name = "<string>"))]
    fn from_toml(src: &str, name: &str) -> PyResult<Self> {
        py_result(core::Ceiling::from_toml_str(src, name)).map(Self::wrap)
    }

    /// A plain rectangle of `columns × rows` 61 cm panels with its corner at the origin.
    #[staticmethod]
    fn rectangle(columns: u32, rows: u32, height_m: f64) -> PyResult<Self> {
        py_result(core::Ceiling::rectangle(columns, rows, height_m)).map(Self::wrap)
    }

    /// A square-ish rectangle of panels with at least `n_leds` LEDs.
    #[staticmethod]
    fn synthetic_grid(n_leds: usize, height_m: f64) -> PyResult<Self> {
        py_result(core::Ceiling::synthetic_grid(n_leds, height_m)).map(Self::wrap)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        let (lo, hi) = self.inner.bounds_xy();
        format!(
            "Ceiling(name={:?}, leds={}, panels={}, height_m={}, x=[{:.3}, {:.3}], y=[{:.3}, {:.3}])",
            self.inner.name(),
            self.inner.len(),
            self.inner.panels().len(),
            self.inner.height_m(),
            lo[0],
            hi[0],
            lo[1],
            hi[1]
        )
    }

    /// The layout's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name().to_string()
    }

    /// Height of the ceiling plane above the floor, metres.
    #[getter]
    fn height_m(&self) -> f64 {
        self.inner.height_m()
    }

    /// Number of panels (and strip controllers).
    #[getter]
    fn panels(&self) -> usize {
        self.inner.panels().len()
    }

    /// Extent of the LEDs: `((min_x, min_y), (max_x, max_y))`, metres.
    fn bounds_xy(&self) -> ((f64, f64), (f64, f64)) {
        let (lo, hi) = self.inner.bounds_xy();
        ((lo[0], lo[1]), (hi[0], hi[1]))
    }

    /// Design positions of all LEDs, world frame, metres: an (N, 3) float64 array.
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let leds = self.inner.leds();
        Array2::from_shape_fn((leds.len(), 3), |(i, a)| leds[i].position_m[a]).into_pyarray(py)
    }

    /// Unit emission axes of all LEDs (down, (0, 0, -1), for panels): an (N, 3) float64 array.
    fn normals<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let leds = self.inner.leds();
        Array2::from_shape_fn((leds.len(), 3), |(i, a)| leds[i].normal[a]).into_pyarray(py)
    }

    /// Hardware addresses of all LEDs: an (N, 3) int64 array of (port, panel code, LED).
    fn addresses<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let leds = self.inner.leds();
        Array2::from_shape_fn((leds.len(), 3), |(i, a)| {
            let ad = leds[i].address;
            [
                i64::from(ad.port),
                i64::from(ad.panel_code),
                i64::from(ad.led),
            ][a]
        })
        .into_pyarray(py)
    }

    /// Panel index of every LED: an (N,) int64 array.
    fn panel_of<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let v: Vec<i64> = self
            .inner
            .leds()
            .iter()
            .map(|l| i64::from(l.panel))
            .collect();
        PyArray1::from_vec(py, v)
    }

    /// Ids of the LEDs whose (x, y) lie in the closed box [min_xy, max_xy] on the ceiling
    /// plane (metres): an int64 array, in the index's order.
    fn leds_in_box<'py>(
        &self,
        py: Python<'py>,
        min_xy: [f64; 2],
        max_xy: [f64; 2],
    ) -> Bound<'py, PyArray1<i64>> {
        let mut v = Vec::new();
        self.inner
            .for_each_led_in_box(min_xy, max_xy, |id| v.push(i64::from(id.0)));
        PyArray1::from_vec(py, v)
    }

    /// The LED a command (port, panel-select code, LED) energises, found by passing it down the
    /// port's daisy chain (§4.2). Raises InvalidInputError if no LED has that address.
    fn led_at(&self, port: i64, code: i64, led: i64) -> PyResult<u32> {
        let (Ok(port), Ok(panel_code), Ok(led)) =
            (u8::try_from(port), u16::try_from(code), u8::try_from(led))
        else {
            return py_result(Err(hiball::Error::invalid(
                "LED address",
                format!(
                    "({port}, {code}, {led}) is out of range: port 0..4, code 0..65536, LED 0..32"
                ),
            )));
        };
        py_result(self.inner.led_at(LedAddress {
            port,
            panel_code,
            led,
        }))
        .map(|id| id.0)
    }

    /// The address (port, panel code, LED) of LED `id`.
    fn address_of(&self, id: i64) -> PyResult<(u8, u16, u8)> {
        let a = self.inner.address_of(led_id(id, self.inner.len())?);
        Ok((a.port, a.panel_code, a.led))
    }

    /// Number of panels on ceiling port `port`'s daisy chain.
    fn chain_length(&self, port: u8) -> PyResult<usize> {
        if usize::from(port) >= core::NUM_PORTS {
            return py_result(Err(hiball::Error::invalid(
                "port",
                format!("{port} does not exist (ports are 0..4)"),
            )));
        }
        Ok(self.inner.chain(port).len())
    }
}

/// The software LED pulse guard (§4.2): at most `max_current_a`, at most `max_on_time_s` on, the
/// dark gap between two flashes of one LED at least `off_to_on_ratio` × the longer pulse, and one
/// LED at a time per ceiling port. `check` raises LimitError (a ValueError) for a flash that
/// would break a limit and InvalidInputError for NaN/negative arguments; `record` checks, then
/// records the flash as executed.
#[pyclass(name = "PulseGuard", module = "hiball._hiball")]
pub struct PyPulseGuard {
    inner: core::PulseGuard,
}

#[pymethods]
impl PyPulseGuard {
    #[new]
    #[pyo3(signature = (ceiling, max_current_a = None, max_on_time_s = None, min_on_time_s = None, off_to_on_ratio = None, max_start_s = None))]
    fn new(
        ceiling: &PyCeiling,
        max_current_a: Option<f64>,
        max_on_time_s: Option<f64>,
        min_on_time_s: Option<f64>,
        off_to_on_ratio: Option<f64>,
        max_start_s: Option<f64>,
    ) -> PyResult<Self> {
        // A limit not given is the core's default (`PulseLimits::default`, the one place it lives).
        let d = core::PulseLimits::default();
        let limits = core::PulseLimits {
            max_current_a: max_current_a.unwrap_or(d.max_current_a),
            max_on_time_s: max_on_time_s.unwrap_or(d.max_on_time_s),
            min_on_time_s: min_on_time_s.unwrap_or(d.min_on_time_s),
            off_to_on_ratio: off_to_on_ratio.unwrap_or(d.off_to_on_ratio),
            max_start_s: max_start_s.unwrap_or(d.max_start_s),
        };
        py_result(core::PulseGuard::with_limits(&ceiling.inner, limits))
            .map(|inner| PyPulseGuard { inner })
    }

    /// Raise if flashing `led` at `current_a` for `on_time_s` from `start_s` would break a limit.
    fn check(&self, led: i64, current_a: f64, on_time_s: f64, start_s: f64) -> PyResult<()> {
        let id = to_guard_id(led)?;
        py_result(self.inner.check(id, current_a, on_time_s, start_s))
    }

    /// Check the flash and record it as executed.
    fn record(&mut self, led: i64, current_a: f64, on_time_s: f64, start_s: f64) -> PyResult<()> {
        let id = to_guard_id(led)?;
        py_result(self.inner.record(id, current_a, on_time_s, start_s))
    }

    /// Earliest start (s) at which a flash of `led` lasting `on_time_s` meets the timing rules.
    fn earliest_start_s(&self, led: i64, on_time_s: f64) -> PyResult<f64> {
        let id = to_guard_id(led)?;
        Ok(self.inner.earliest_start_s(id, on_time_s))
    }

    /// The limits, as a dict.
    #[getter]
    fn limits(&self) -> std::collections::BTreeMap<&'static str, f64> {
        let l = self.inner.limits();
        [
            ("max_current_a", l.max_current_a),
            ("max_on_time_s", l.max_on_time_s),
            ("min_on_time_s", l.min_on_time_s),
            ("off_to_on_ratio", l.off_to_on_ratio),
            ("max_start_s", l.max_start_s),
        ]
        .into_iter()
        .collect()
    }
}

/// Negative or oversized ids become a clear InvalidInputError (the guard itself checks the
/// upper bound against its ceiling).
fn to_guard_id(led: i64) -> PyResult<LedId> {
    match u32::try_from(led) {
        Ok(v) => Ok(LedId(v)),
        Err(_) => py_result(Err(hiball::Error::invalid(
            "LED id",
            format!("{led} is not an LED id"),
        ))),
    }
}

/// Radiant intensity (W/sr) of a ceiling LED (Siemens SFH 487 P model) at drive current
/// `current_a` and angle `emission_angle_rad` from its axis.
#[pyfunction]
fn led_radiant_intensity_w_per_sr(current_a: f64, emission_angle_rad: f64) -> f64 {
    core::radiant_intensity_w_per_sr(current_a, emission_angle_rad)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyCeiling>()?;
    m.add_class::<PyPulseGuard>()?;
    m.add_function(wrap_pyfunction!(led_radiant_intensity_w_per_sr, m)?)?;
    Ok(())
}
