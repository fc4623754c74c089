//! Python binding of `hiball::cib`: the simulated CIB device serving a lab over TCP
//! (`hiball cib-device`), the host driver (`CibHost`), and the closed loop run through it.

use std::net::TcpListener;
use std::sync::Mutex;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use hiball::ball::ViewId;
use hiball::ceiling::LedId;
use hiball::cib::{CibDevice, CibHost, DeviceConfig, DeviceStats, FaultRates, HostConfig, HostStats, TcpConnector};
use hiball::device::{Hardware, MeasureRequest, Measurement};
use hiball::record::EstimateRecord;
use hiball::sensor::LedDrive;
use hiball::sim::{start_tracker, Lab};

use crate::ceiling::PyCeiling;
use crate::errors::{py_result, to_py};
use crate::sensor::PySensorParams;
use crate::sim::{batch_dict, configs, measurement_dict, requests_from_arrays, PyLab};

fn invalid(what: &str, msg: impl Into<String>) -> PyErr {
    to_py(hiball::Error::invalid(what, msg))
}

fn stats_dict<'py, T: serde::Serialize>(py: Python<'py>, stats: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(stats).map_err(|e| invalid("stats", e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A simulated Ceiling-HiBall Interface Board (paper §4.3) serving a copy of `lab` over TCP.
/// ``CibDevice(lab, host="127.0.0.1", port=0, window=None, fault_rate=0.0, fault_seed=None,
/// until_s=None)`` (``window`` and ``fault_seed`` left out are the device's defaults,
/// ``cib_config_default_json``): port 0 picks a free one (read it back from ``port``); ``fault_rate`` injects
/// each of the five faults (corrupt, truncate, duplicate, reorder, drop) into that fraction of
/// the frames, both directions; ``until_s`` stops serving when the device clock gets there.
#[pyclass(name = "CibDevice", module = "hiball._hiball", frozen)]
pub struct PyCibDevice {
    /// Taken out while `serve` runs (so `port` stays readable from other threads).
    device: Mutex<Option<CibDevice<Lab>>>,
    listener: TcpListener,
    port: u16,
}

impl PyCibDevice {
    fn with<T>(&self, f: impl FnOnce(&CibDevice<Lab>) -> T) -> PyResult<T> {
        let guard = self.device.lock().map_err(|_| invalid("CibDevice", "poisoned"))?;
        guard.as_ref().map(f).ok_or_else(|| invalid("CibDevice", "serving now (ask again when serve() has returned)"))
    }
}

#[pymethods]
impl PyCibDevice {
    #[new]
    #[pyo3(signature = (lab, host="127.0.0.1", port=0, window=None, fault_rate=0.0, fault_seed=None, until_s=None))]
    fn new(lab: &PyLab, host: &str, port: u16, window: Option<u8>, fault_rate: f64, fault_seed: Option<u64>, until_s: Option<f64>) -> PyResult<Self> {
        let l = lab.inner.clone();
        let ceiling = l.ceiling().clone();
        let designs: Vec<_> = (0..l.num_balls() as u8).map(|b| l.design(b).clone()).collect();
        let d = DeviceConfig::default();
        let config = DeviceConfig {
            window: window.unwrap_or(d.window),
            faults: FaultRates::uniform(fault_rate),
            fault_seed: fault_seed.unwrap_or(d.fault_seed),
            until_s: until_s.unwrap_or(d.until_s),
            ..d
        };
        let device = py_result(CibDevice::new(l, ceiling, &designs, config))?;
        let listener = TcpListener::bind((host, port)).map_err(|e| to_py(hiball::Error::io(format!("cib-device listen {host}:{port}"), e)))?;
        let port = listener.local_addr().map_err(|e| to_py(hiball::Error::io("cib-device listener", e)))?.port();
        Ok(PyCibDevice { device: Mutex::new(Some(device)), listener, port })
    }

    /// The TCP port the device listens on.
    #[getter]
    fn port(&self) -> u16 {
        self.port
    }

    /// Serve hosts (one at a time) until the device clock reaches ``until_s``, ``wall_s`` seconds
    /// of wall time have passed with no host connected (a session in progress is not cut), or a
    /// signal whose Python handler raises (Ctrl-C); blocks with the GIL released. Returns the
    /// counters as a dict.
    #[pyo3(signature = (wall_s=None))]
    fn serve<'py>(&self, py: Python<'py>, wall_s: Option<f64>) -> PyResult<Bound<'py, PyAny>> {
        if let Some(w) = wall_s {
            if !(w.is_finite() && w > 0.0) {
                return Err(invalid("wall_s", format!("must be finite and > 0, got {w}")));
            }
        }
        let mut device = self.device.lock().map_err(|_| invalid("CibDevice", "poisoned"))?.take().ok_or_else(|| invalid("CibDevice", "already serving"))?;
        let listener = &self.listener;
        let mut interrupted: Option<PyErr> = None;
        let result: hiball::Result<DeviceStats> = py.detach(|| {
            // Ctrl-C is checked (taking the GIL for a moment) at most every 50 ms.
            let mut last = std::time::Instant::now();
            let mut stop = || {
                // Sticky: once a signal or the wall clock said stop, every later check says so too
                // (the session's loop and the accept loop both ask).
                if interrupted.is_some() {
                    return true;
                }
                if last.elapsed() < std::time::Duration::from_millis(50) {
                    return false;
                }
                last = std::time::Instant::now();
                let r = Python::attach(|py| py.check_signals());
                match r {
                    Ok(()) => false,
                    Err(e) => {
                        interrupted = Some(e);
                        true
                    }
                }
            };
            device.serve_tcp_until(listener, &mut stop, wall_s.unwrap_or(f64::INFINITY))
        });
        if let Ok(mut slot) = self.device.lock() {
            *slot = Some(device);
        }
        if let Some(e) = interrupted {
            return Err(e);
        }
        let stats = py_result(result)?;
        stats_dict(py, &stats)
    }

    /// The counters so far.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let stats = self.with(|d| *d.stats())?;
        stats_dict(py, &stats)
    }

    /// The device's hardware clock, seconds.
    #[getter]
    fn now_s(&self) -> PyResult<f64> {
        self.with(|d| d.hardware().now_s())
    }
}

/// The host driver: the hardware interface over the CIB protocol to a device at
/// ``address`` (``HOST:PORT``). ``CibHost(address, ceiling, sensor=None, window=None,
/// response_timeout_s=None, connect_timeout_s=None)`` (each left out is the driver's default,
/// ``cib_config_default_json``); ``ceiling`` is the host's layout and
/// ``sensor`` its knowledge of the HiBall electronics (default: the lab defaults). Raises
/// ``HiballIOError`` if the device cannot be reached.
#[pyclass(name = "CibHost", module = "hiball._hiball")]
pub struct PyCibHost {
    inner: CibHost<TcpConnector>,
}

#[pymethods]
impl PyCibHost {
    #[new]
    #[pyo3(signature = (address, ceiling, sensor=None, window=None, response_timeout_s=None, connect_timeout_s=None))]
    fn new(py: Python<'_>, address: &str, ceiling: &PyCeiling, sensor: Option<&PySensorParams>, window: Option<u8>, response_timeout_s: Option<f64>, connect_timeout_s: Option<f64>) -> PyResult<Self> {
        let params = sensor.map(|s| s.inner.clone()).unwrap_or_default();
        let connector = py_result(TcpConnector::new(address, connect_timeout_s.unwrap_or(TcpConnector::DEFAULT_TIMEOUT_S)))?;
        let d = HostConfig::default();
        let config = HostConfig { window: window.unwrap_or(d.window), response_timeout_s: response_timeout_s.unwrap_or(d.response_timeout_s), ..d };
        let ceiling = ceiling.inner.clone();
        let inner = py_result(py.detach(|| CibHost::connect(connector, &ceiling, params, config)))?;
        Ok(PyCibHost { inner })
    }

    /// One measurement: flash LED ``led`` at ``current_a`` and read view ``view``'s LEPD of
    /// HiBall ``ball`` with ``integrations`` per phase. The same dict as ``Lab.measure``.
    #[pyo3(signature = (view, led, current_a, integrations, ball=0))]
    fn measure<'py>(&mut self, py: Python<'py>, view: u8, led: u32, current_a: f64, integrations: u32, ball: u8) -> PyResult<Bound<'py, PyDict>> {
        let req = MeasureRequest { ball, view: ViewId(view), led: LedId(led), drive: LedDrive { current_a, integrations } };
        let inner = &mut self.inner;
        let m = py_result(py.detach(|| inner.measure(&req)))?;
        measurement_dict(py, &m)
    }

    /// Many measurements, pipelined up to the window (one call): arrays ``views``, ``leds``,
    /// ``current_a``, ``integrations`` of equal length. Returns a dict of arrays: ``t_s``,
    /// ``outcome`` (0 seen, 1 not seen, 2 saturated), ``uv_m`` and ``var_uv_m2`` (N, 2) with NaN
    /// unless seen, ``strength``, ``wall_seconds`` (the whole batch's wall time).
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
        let len = reqs.len();
        let host = &mut self.inner;
        let t0 = std::time::Instant::now();
        let got: hiball::Result<Vec<Measurement>> = py.detach(|| {
            let mut out = Vec::with_capacity(len);
            host.measure_all(&reqs, &mut out)?;
            Ok(out)
        });
        let wall = t0.elapsed().as_secs_f64();
        let d = batch_dict(py, &py_result(got)?)?;
        d.set_item("wall_seconds", wall)?;
        Ok(d)
    }

    /// Round trip of a keep-alive PING, seconds.
    fn ping(&mut self, py: Python<'_>) -> PyResult<f64> {
        let inner = &mut self.inner;
        py_result(py.detach(|| inner.ping()))
    }

    /// Link counters (corrupt, malformed, duplicate, reordered frames, retransmits, timeouts,
    /// NAKs, drops, reconnects, misses during outages, ...).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        stats_dict::<HostStats>(py, self.inner.stats())
    }

    /// The device's receive counters from the last PING.
    fn device_counters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        stats_dict(py, self.inner.device_counters())
    }

    /// The device's capabilities: ports, tethers, balls, window, LEDs, ...
    #[getter]
    fn caps<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.caps();
        let d = PyDict::new(py);
        d.set_item("version", c.version)?;
        d.set_item("ports", c.ports)?;
        d.set_item("tethers", c.tethers)?;
        d.set_item("units_per_tether", c.units_per_tether)?;
        d.set_item("balls", c.balls)?;
        d.set_item("window", self.inner.window())?;
        d.set_item("max_integrations", c.max_integrations)?;
        d.set_item("num_leds", c.num_leds)?;
        Ok(d)
    }

    /// The device clock as the host knows it, seconds.
    #[getter]
    fn now_s(&self) -> f64 {
        self.inner.now_s()
    }

    /// Whether the link is up.
    #[getter]
    fn connected(&self) -> bool {
        self.inner.is_connected()
    }
}

/// Run the closed loop through the CIB: the tracker (built as ``simulate`` builds it, from
/// ``lab``: its start pose and camera models) drives ``host`` for the run options'
/// ``duration_s``; ``lab`` itself is never measured — its truth only scores the estimates (the
/// device runs its own copy of the same lab). Returns arrays ``t_s``, ``ball``, ``position_m``,
/// ``quat_xyzw``, ``true_position_m``, ``kind`` (0 updated, 1 rejected, 2 not seen, 3
/// saturated, 4 no candidate), ``locked``, ``position_std_m``, and the host's ``link`` counters.
#[pyfunction]
#[pyo3(signature = (lab, host, tracker_config_json=None, run_options_json=None))]
fn cib_track<'py>(py: Python<'py>, lab: &PyLab, host: &mut PyCibHost, tracker_config_json: Option<&str>, run_options_json: Option<&str>) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(invalid("duration_s", format!("must be finite and > 0, got {}", opts.duration_s)));
    }
    let twin = &lab.inner;
    let mut tracker = py_result(start_tracker(twin, config, &opts))?;
    let end = twin.now_s_internal() + opts.duration_s.min(twin.duration_s());
    let hw = &mut host.inner;
    let estimates = py_result(py.detach(|| {
        let mut out = Vec::new();
        while hw.now_s() < end {
            let e = tracker.step(hw)?;
            out.push(EstimateRecord::of(&e, &tracker));
        }
        Ok::<_, hiball::Error>(out)
    }))?;
    let mut truth = Array2::<f64>::zeros((estimates.len(), 3));
    for (i, e) in estimates.iter().enumerate() {
        let tp = twin.truth().world_from_ball(e.ball, e.t_s).translation.vector;
        for k in 0..3 {
            truth[[i, k]] = tp[k];
        }
    }
    let d = crate::server::estimate_arrays(py, &estimates)?;
    d.set_item("true_position_m", truth.into_pyarray(py))?;
    d.set_item("link", stats_dict::<HostStats>(py, host.inner.stats())?)?;
    Ok(d)
}

/// The interface board's and its host driver's defaults as JSON:
/// ``{"max_window", "device": {"window", "fault_seed", "idle_timeout_s", "max_integrations"},
/// "host": {"window", "response_timeout_s", "connect_timeout_s"}}``.
#[pyfunction]
fn cib_config_default_json() -> String {
    let d = DeviceConfig::default();
    let h = HostConfig::default();
    serde_json::json!({
        "max_window": hiball::cib::MAX_WINDOW,
        "device": {"window": d.window, "fault_seed": d.fault_seed, "idle_timeout_s": d.idle_timeout_s, "max_integrations": d.max_integrations},
        "host": {"window": h.window, "response_timeout_s": h.response_timeout_s, "connect_timeout_s": TcpConnector::DEFAULT_TIMEOUT_S},
    })
    .to_string()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(cib_config_default_json, m)?)?;
    m.add_class::<PyCibDevice>()?;
    m.add_class::<PyCibHost>()?;
    m.add_function(wrap_pyfunction!(cib_track, m)?)?;
    Ok(())
}
