//! Python binding of `hiball::server`: a VRPN tracker server and real-time serving of the
//! simulated closed loop (`hiball serve`).

use std::net::Ipv4Addr;
use std::sync::atomic::AtomicBool;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use hiball::record::{Recorder, RecorderOptions};
use hiball::server::{self, VrpnConfig, VrpnServer};

use crate::errors::{py_result, to_py};
use crate::sim::{configs, PyLab};

/// A VRPN tracker server (TCP and UDP on one port; device ``Tracker0`` by default, one sensor per
/// HiBall). ``VrpnServer(host="127.0.0.1", port=3883, device="Tracker0")``; port 0 picks a free
/// one (read it back from ``port``).
#[pyclass(name = "VrpnServer", module = "hiball._hiball")]
pub struct PyVrpnServer {
    inner: Option<VrpnServer>,
}

impl PyVrpnServer {
    fn server(&self) -> PyResult<&VrpnServer> {
        self.inner.as_ref().ok_or_else(|| to_py(hiball::Error::invalid("server", "already shut down")))
    }
}

#[pymethods]
impl PyVrpnServer {
    #[new]
    #[pyo3(signature = (host="127.0.0.1", port=3883, device="Tracker0"))]
    fn new(host: &str, port: u16, device: &str) -> PyResult<Self> {
        let addr: Ipv4Addr = host.parse().map_err(|_| to_py(hiball::Error::invalid("host", format!("{host:?} is not an IPv4 address (VRPN is IPv4 only)"))))?;
        let config = VrpnConfig { device: device.to_string(), ..VrpnConfig::default() };
        Ok(PyVrpnServer { inner: Some(py_result(VrpnServer::bind_with(addr, port, config))?) })
    }

    /// The port the server listens on (TCP and UDP).
    #[getter]
    fn port(&self) -> PyResult<u16> {
        Ok(self.server()?.port())
    }

    /// Counters: clients now / in all / dropped, reports published / dropped, bad requests.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.server()?.stats();
        let d = PyDict::new(py);
        d.set_item("clients", s.clients)?;
        d.set_item("clients_total", s.clients_total)?;
        d.set_item("clients_dropped", s.clients_dropped)?;
        d.set_item("reports_published", s.reports_published)?;
        d.set_item("reports_dropped", s.reports_dropped)?;
        d.set_item("bad_requests", s.bad_requests)?;
        Ok(d)
    }

    /// Close every connection and the sockets.
    fn shutdown(&mut self) {
        self.inner.take();
    }
}

/// Run the closed loop on `lab` in real time (paced by the simulated hardware clock) for the run
/// options' `duration_s`, publishing every locked estimate on `server`, and recording every
/// measurement and estimate to the MCAP file `record` when given. Returns a summary dict:
/// `steps`, `published`, `unlocked`, `sim_duration_s`, `max_lag_s` (and `record`: counts and
/// bytes, when recording).
#[pyfunction]
#[pyo3(signature = (lab, server, tracker_config_json=None, run_options_json=None, record=None))]
fn serve_simulation<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    server: &PyVrpnServer,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    record: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    let srv = server.server()?;
    let stop = AtomicBool::new(false);
    let lab_inner = &mut lab.inner;
    let mut recorder = match record {
        Some(path) => Some(py_result(Recorder::create(path, RecorderOptions::default()))?),
        None => None,
    };
    let (s, written) = py_result(py.detach(|| {
        let served = server::serve_simulation_recorded(lab_inner, config, &opts, srv, &stop, recorder.as_mut());
        // Close the recording even when serving failed: what it holds is valid.
        let written = recorder.as_mut().map(|r| r.finish(None)).transpose();
        Ok::<_, hiball::Error>((served?, written?))
    }))?;
    let d = PyDict::new(py);
    if let Some(w) = written {
        let r = PyDict::new(py);
        r.set_item("measurements", w.measurements)?;
        r.set_item("estimates", w.estimates)?;
        r.set_item("led_snapshots", w.led_snapshots)?;
        r.set_item("bytes", w.bytes)?;
        d.set_item("record", r)?;
    }
    d.set_item("steps", s.steps)?;
    d.set_item("published", s.published)?;
    d.set_item("unlocked", s.unlocked)?;
    d.set_item("sim_duration_s", s.sim_duration_s)?;
    d.set_item("max_lag_s", s.max_lag_s)?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVrpnServer>()?;
    m.add_function(wrap_pyfunction!(serve_simulation, m)?)?;
    Ok(())
}
