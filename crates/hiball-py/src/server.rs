//! Python binding of `hiball::server`: a VRPN tracker server, the live viewer's HTTP/WebSocket
//! server, and real-time serving of the simulated closed loop (`hiball serve`).

use std::net::Ipv4Addr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use hiball::record::{Recorder, RecorderOptions};
use hiball::server::{self, EstimateSink, RecorderSink, FeedConfig, ViewerFeed, VrpnConfig, VrpnServer, VrpnSink, WebServer};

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
        let addr = parse_host(host, "VRPN is IPv4 only")?;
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

fn parse_host(host: &str, what: &str) -> PyResult<Ipv4Addr> {
    host.parse().map_err(|_| to_py(hiball::Error::invalid("host", format!("{host:?} is not an IPv4 address ({what})"))))
}

/// The live viewer's server: HTTP (the page, compiled in) and its WebSocket feed at ``/ws`` on
/// one port. ``WebServer(host="127.0.0.1", port=8080)``; port 0 picks a free one (read it back
/// from ``port``). Pass it to ``serve_simulation(..., web=...)``.
#[pyclass(name = "WebServer", module = "hiball._hiball")]
pub struct PyWebServer {
    inner: Option<WebServer>,
}

impl PyWebServer {
    fn server(&self) -> PyResult<&WebServer> {
        self.inner.as_ref().ok_or_else(|| to_py(hiball::Error::invalid("web server", "already shut down")))
    }
}

#[pymethods]
impl PyWebServer {
    #[new]
    #[pyo3(signature = (host="127.0.0.1", port=8080))]
    fn new(host: &str, port: u16) -> PyResult<Self> {
        let addr = parse_host(host, "the viewer binds IPv4")?;
        Ok(PyWebServer { inner: Some(py_result(WebServer::bind(addr, port))?) })
    }

    /// The port the server listens on.
    #[getter]
    fn port(&self) -> PyResult<u16> {
        Ok(self.server()?.port())
    }

    /// The viewer's address, ``http://HOST:PORT/``.
    #[getter]
    fn url(&self) -> PyResult<String> {
        let a = self.server()?.local_addr();
        Ok(format!("http://{}:{}/", a.ip(), a.port()))
    }

    /// Counters: HTTP requests / errors, WebSocket clients now / in all / dropped, messages
    /// broadcast / sent.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.server()?.stats();
        let d = PyDict::new(py);
        d.set_item("http_requests", s.http_requests)?;
        d.set_item("http_errors", s.http_errors)?;
        d.set_item("ws_clients", s.ws_clients)?;
        d.set_item("ws_clients_total", s.ws_clients_total)?;
        d.set_item("ws_clients_dropped", s.ws_clients_dropped)?;
        d.set_item("messages_broadcast", s.messages_broadcast)?;
        d.set_item("messages_sent", s.messages_sent)?;
        Ok(d)
    }

    /// Send every viewer a close frame and close the sockets.
    fn shutdown(&mut self) {
        self.inner.take();
    }
}

/// Run the closed loop on `lab` in real time (paced by the simulated hardware clock) for the run
/// options' `duration_s`, publishing every locked estimate on `server` (VRPN sensor = ball
/// index) and, with `web`, feeding the live viewer (`ball_names`: one per ball; pose messages at
/// `display_rate_hz` per ball), recording every measurement and estimate to the MCAP file
/// `record` when given. Ctrl-C (SIGINT) stops it cleanly after the current step. Returns a
/// summary dict: `steps`, `published`, `unlocked`, `sim_duration_s`, `max_lag_s`, `stopped` (and
/// `record`: counts and bytes, when recording).
#[pyfunction]
#[pyo3(signature = (lab, server, tracker_config_json=None, run_options_json=None, web=None, ball_names=None, display_rate_hz=60.0, record=None, site=None))]
#[allow(clippy::too_many_arguments)]
fn serve_simulation<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    server: &PyVrpnServer,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    web: Option<&PyWebServer>,
    ball_names: Option<Vec<String>>,
    display_rate_hz: f64,
    record: Option<&str>,
    site: Option<std::path::PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    // With a site: its LED database store loads the map at start and saves it while serving.
    let (mut led_sink, mut camera_sink) = match site {
        Some(dir) => {
            let site = py_result(hiball::site::Site::load(&dir))?;
            if site.balls.len() != lab.inner.num_balls() {
                return Err(to_py(hiball::Error::invalid("site", format!("{} has {} balls but the lab {}", dir.display(), site.balls.len(), lab.inner.num_balls()))));
            }
            let cameras = site.balls.iter().map(|b| b.camera_model.clone()).collect();
            (Some(hiball::server::LedStoreSink::new(py_result(site.led_store())?)), Some(hiball::server::SiteCamerasSink::new(cameras)))
        }
        None => (None, None),
    };
    let srv = server.server()?;
    let names = ball_names.unwrap_or_default();
    let mut feed = match web {
        Some(w) => {
            let feed_config = FeedConfig { display_rate_hz, led_prior_sigma_m: config.led_sigma_m, ..FeedConfig::default() };
            Some(py_result(ViewerFeed::new(w.server()?, &lab.inner, &names, feed_config))?)
        }
        None => None,
    };
    let mut recorder = match record {
        Some(path) => Some(py_result(Recorder::create(path, RecorderOptions::default()))?),
        None => None,
    };
    let stop = AtomicBool::new(false);
    let lab_inner = &mut lab.inner;
    // The loop runs on its own thread so that this one can watch for Ctrl-C.
    let result = std::thread::scope(|scope| {
        let run = scope.spawn(|| {
            let mut vrpn_sink = VrpnSink::new(srv);
            let mut sinks: Vec<&mut dyn EstimateSink> = vec![&mut vrpn_sink];
            if let Some(f) = feed.as_mut() {
                sinks.push(f);
            }
            let mut record_sink = recorder.as_mut().map(|r| RecorderSink::new(r, "serve"));
            if let Some(r) = record_sink.as_mut() {
                sinks.push(r);
            }
            if let Some(l) = led_sink.as_mut() {
                sinks.push(l);
            }
            if let Some(c) = camera_sink.as_mut() {
                sinks.push(c);
            }
            let served = server::serve_simulation_to(lab_inner, config, &opts, &mut sinks, &stop);
            drop(sinks);
            drop(record_sink);
            // Close the recording even when serving failed: what it holds is valid.
            let written = recorder.as_mut().map(|r| r.finish(None)).transpose();
            Ok::<_, hiball::Error>((served?, written?))
        });
        while !run.is_finished() {
            py.detach(|| std::thread::sleep(Duration::from_millis(20)));
            if py.check_signals().is_err() {
                stop.store(true, Ordering::SeqCst);
            }
        }
        run.join()
    });
    let (s, written) = match result {
        Ok(r) => py_result(r)?,
        Err(_) => return Err(to_py(hiball::Error::invalid("serve", "the tracking loop panicked"))),
    };
    let d = PyDict::new(py);
    if let Some(w) = written {
        let r = PyDict::new(py);
        r.set_item("measurements", w.measurements)?;
        r.set_item("estimates", w.estimates)?;
        r.set_item("led_snapshots", w.led_snapshots)?;
        r.set_item("bytes", w.bytes)?;
        d.set_item("record", r)?;
    }
    if let Some(l) = &led_sink {
        d.set_item("leds", serde_json::to_string(l.report()).expect("report serialises"))?;
    }
    d.set_item("steps", s.steps)?;
    d.set_item("published", s.published)?;
    d.set_item("unlocked", s.unlocked)?;
    d.set_item("sim_duration_s", s.sim_duration_s)?;
    d.set_item("max_lag_s", s.max_lag_s)?;
    d.set_item("stopped", s.stopped)?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVrpnServer>()?;
    m.add_class::<PyWebServer>()?;
    m.add_function(wrap_pyfunction!(serve_simulation, m)?)?;
    Ok(())
}
