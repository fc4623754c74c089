//! Python binding of `hiball::server`: a VRPN tracker server, the live viewer's HTTP/WebSocket
//! server, and real-time serving of the simulated closed loop (`hiball serve`).

use std::net::Ipv4Addr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use numpy::ndarray::{Array1, Array2};
use numpy::IntoPyArray;

use hiball::ball::{CameraModel, HiBall};
use hiball::ceiling::Ceiling;
use hiball::cib::{CibHost, HostConfig, TcpConnector};
use hiball::device::Hardware;
use hiball::record::{EstimateRecord, RecordSummary, Recorder, RecorderOptions, Recording, ReplayDevice};
use hiball::sensor::SensorParams;
use hiball::server::{EstimateSink, FeedConfig, RecorderSink, ViewerFeed, VrpnConfig, VrpnServer, VrpnSink, WebConfig, WebServer};
use hiball::session::{self, SessionOptions, SessionSummary, Step};
use hiball::sim;
use hiball::sim::RunOptions;
use hiball::site::ServerOptions;
use hiball::tracker::{Tracker, TrackerConfig};

use crate::errors::{py_result, to_py};
use crate::sim::{configs, PyLab};

/// A VRPN tracker server (TCP and UDP on one port; device ``Tracker0`` by default, one sensor per
/// HiBall). ``VrpnServer(host=None, port=None, device=None)``, each left out taken from the
/// server's defaults (``server_options_default_json``: 127.0.0.1, 3883, ``Tracker0``); port 0
/// picks a free one (read it back from ``port``).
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
    #[pyo3(signature = (host=None, port=None, device=None))]
    fn new(host: Option<&str>, port: Option<u16>, device: Option<&str>) -> PyResult<Self> {
        let d = ServerOptions::default();
        let addr = parse_host(host.unwrap_or(&d.host), "VRPN is IPv4 only")?;
        let port = port.unwrap_or(d.vrpn_port);
        let config = VrpnConfig { device: device.map_or(d.vrpn_device, str::to_string), ..VrpnConfig::default() };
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
        d.set_item("clients_refused", s.clients_refused)?;
        d.set_item("callbacks_refused", s.callbacks_refused)?;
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
/// one port. ``WebServer(host=None, port=None, allow_origin=None)``, each left out taken from the
/// server's defaults (127.0.0.1, 8080); port 0 picks a free one (read it back from ``port``).
/// ``allow_origin``: origins (``http://host:port``) besides the viewer's own whose pages may read
/// the feed; other browsers' origins get 403. Pass it to ``serve_simulation(..., web=...)``.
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
    #[pyo3(signature = (host=None, port=None, allow_origin=None))]
    fn new(host: Option<&str>, port: Option<u16>, allow_origin: Option<Vec<String>>) -> PyResult<Self> {
        let d = ServerOptions::default();
        let addr = parse_host(host.unwrap_or(&d.host), "the viewer binds IPv4")?;
        let port = port.unwrap_or(d.http_port);
        let config = WebConfig { allowed_origins: allow_origin.unwrap_or_default(), ..WebConfig::default() };
        Ok(PyWebServer { inner: Some(py_result(WebServer::bind_with(addr, port, config))?) })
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
        d.set_item("refused_origin", s.refused_origin)?;
        d.set_item("pending_closed", s.pending_closed)?;
        Ok(d)
    }

    /// Send every viewer a close frame and close the sockets.
    fn shutdown(&mut self) {
        self.inner.take();
    }
}

/// The live Foxglove output: the Foxglove SDK's WebSocket server (protocol
/// ``foxglove.sdk.v1``). ``FoxgloveServer(host=None, port=None)``: host as the other
/// servers (127.0.0.1 by default), port 0 picks a free one (read it back from ``port``); the
/// port has no default (the output is off unless asked for). Pass it to
/// ``serve_simulation(..., foxglove=...)`` or ``run_device(..., foxglove=...)``.
#[pyclass(name = "FoxgloveServer", module = "hiball._hiball")]
pub struct PyFoxgloveServer {
    inner: Option<hiball::server::FoxgloveServer>,
}

impl PyFoxgloveServer {
    fn server(&self) -> PyResult<&hiball::server::FoxgloveServer> {
        self.inner.as_ref().ok_or_else(|| to_py(hiball::Error::invalid("Foxglove server", "already shut down")))
    }
}

#[pymethods]
impl PyFoxgloveServer {
    #[new]
    #[pyo3(signature = (host=None, port=0))]
    fn new(py: Python<'_>, host: Option<&str>, port: u16) -> PyResult<Self> {
        let d = ServerOptions::default();
        let host = parse_host(host.unwrap_or(&d.host), "the Foxglove server binds IPv4")?.to_string();
        let server = py.detach(|| hiball::server::FoxgloveServer::start(&host, port));
        Ok(PyFoxgloveServer { inner: Some(py_result(server)?) })
    }

    /// The port the server listens on.
    #[getter]
    fn port(&self) -> PyResult<u16> {
        Ok(self.server()?.port())
    }

    /// Clients connected now.
    #[getter]
    fn clients(&self) -> PyResult<usize> {
        Ok(self.server()?.client_count())
    }

    /// Stop the server and close its connections.
    fn shutdown(&mut self, py: Python<'_>) {
        if let Some(s) = self.inner.take() {
            py.detach(move || drop(s));
        }
    }
}

/// Everything the loop publishes to, built from the Python arguments.
struct Outputs<'a> {
    foxglove: Option<&'a hiball::server::FoxgloveServer>,
    vrpn: Option<&'a VrpnServer>,
    web: Option<&'a WebServer>,
    names: Vec<String>,
    display_rate_hz: f64,
    record: Option<&'a str>,
    keep_estimates: bool,
    /// What a recording belongs to: the simulated lab's seed and each ball's unit.
    identity: RecordIdentity,
    /// Also publish each ball's pose predicted this far ahead on VRPN, seconds.
    predict_s: Option<f64>,
}

/// `predict_ms` in seconds, checked as the VRPN sink checks it (the error names it).
fn predict_seconds(predict_ms: Option<f64>, server: Option<&VrpnServer>) -> PyResult<Option<f64>> {
    match (predict_ms, server) {
        (Some(ms), Some(s)) => {
            py_result(VrpnSink::with_prediction(s, ms * 1e-3))?;
            Ok(Some(ms * 1e-3))
        }
        (Some(_), None) => Err(to_py(hiball::Error::invalid("predict_ms", "predicted poses are published on VRPN: give a server"))),
        (None, _) => Ok(None),
    }
}

/// The simulated lab's seed (`None`: real hardware) and each ball's unit, for a recording.
pub(crate) type RecordIdentity = (Option<u64>, Vec<Option<String>>);

/// Every estimate kept (for `keep_estimates`).
#[derive(Default)]
struct KeepSink(Vec<EstimateRecord>);

impl EstimateSink for KeepSink {
    fn publish(&mut self, step: &Step<'_>) -> hiball::Result<()> {
        self.0.push(EstimateRecord::of(step.estimate, step.tracker));
        Ok(())
    }
}

type Ran = (SessionSummary, Option<RecordSummary>, Vec<EstimateRecord>, Option<hiball::server::LedStoreReport>);

/// Run `run` (the product loop with the sinks it is given) on its own thread, so that this one
/// can watch for Ctrl-C and other signals whose Python handlers raise (they stop it cleanly
/// after the current step); the recording is closed even when the loop fails.
fn drive<'py>(
    py: Python<'py>,
    (ceiling, num_balls, led_sigma_m): (&Ceiling, usize, f64),
    has_truth: bool,
    out: &Outputs<'_>,
    mut site_sinks: Option<(hiball::server::LedStoreSink, hiball::server::SiteCamerasSink)>,
    run: impl FnOnce(&mut [&mut dyn EstimateSink], &AtomicBool) -> hiball::Result<SessionSummary> + Send,
) -> PyResult<Ran> {
    let mut feed = match out.web {
        Some(w) => {
            let feed_config = FeedConfig { display_rate_hz: out.display_rate_hz, led_prior_sigma_m: led_sigma_m, ..FeedConfig::default() };
            Some(py_result(ViewerFeed::new(w, ceiling, num_balls, &out.names, has_truth, feed_config))?)
        }
        None => None,
    };
    let mut recorder = match out.record {
        Some(path) => {
            let mut r = py_result(Recorder::create(path, RecorderOptions::default()))?;
            r.set_identity(out.identity.0, out.identity.1.clone());
            Some(r)
        }
        None => None,
    };
    let stop = AtomicBool::new(false);
    let keep = out.keep_estimates;
    let vrpn = out.vrpn;
    let predict_s = out.predict_s;
    let foxglove = out.foxglove;
    let result = std::thread::scope(|scope| {
        let handle = scope.spawn(|| {
            let mut vrpn_sink = vrpn.map(|v| match predict_s.map(|s| VrpnSink::with_prediction(v, s)) {
                Some(Ok(sink)) => sink,
                // (checked before the run: predict_seconds)
                _ => VrpnSink::new(v),
            });
            let mut foxglove_sink = foxglove.map(hiball::server::FoxgloveSink::new);
            let mut kept = KeepSink::default();
            let mut sinks: Vec<&mut dyn EstimateSink> = Vec::new();
            if let Some(v) = vrpn_sink.as_mut() {
                sinks.push(v);
            }
            if let Some(f) = feed.as_mut() {
                sinks.push(f);
            }
            if let Some(f) = foxglove_sink.as_mut() {
                sinks.push(f);
            }
            let mut record_sink = recorder.as_mut().map(|r| RecorderSink::new(r, "serve"));
            if let Some(r) = record_sink.as_mut() {
                sinks.push(r);
            }
            if keep {
                sinks.push(&mut kept);
            }
            if let Some((leds, cameras)) = site_sinks.as_mut() {
                sinks.push(leds);
                sinks.push(cameras);
            }
            let served = run(&mut sinks, &stop);
            drop(sinks);
            drop(record_sink);
            // Close the recording even when serving failed: what it holds is valid.
            let written = recorder.as_mut().map(|r| r.finish(None)).transpose();
            let leds = site_sinks.map(|(l, _)| l.report().clone());
            Ok::<_, hiball::Error>((served?, written?, kept.0, leds))
        });
        while !handle.is_finished() {
            py.detach(|| std::thread::sleep(Duration::from_millis(20)));
            if py.check_signals().is_err() {
                stop.store(true, Ordering::SeqCst);
            }
        }
        handle.join()
    });
    match result {
        Ok(r) => py_result(r),
        Err(_) => Err(to_py(hiball::Error::invalid("serve", "the tracking loop panicked"))),
    }
}

fn summary_dict<'py>(py: Python<'py>, ran: &Ran, has_truth: bool) -> PyResult<Bound<'py, PyDict>> {
    let (s, written, kept, leds) = ran;
    let text = serde_json::to_string(s).map_err(|e| to_py(hiball::Error::invalid("summary", e.to_string())))?;
    let d: Bound<'py, PyDict> = py.import("json")?.call_method1("loads", (text,))?.cast_into()?;
    if let Some(w) = written {
        let r = PyDict::new(py);
        r.set_item("measurements", w.measurements)?;
        r.set_item("estimates", w.estimates)?;
        r.set_item("led_snapshots", w.led_snapshots)?;
        r.set_item("bytes", w.bytes)?;
        d.set_item("record", r)?;
    }
    d.set_item("truth", has_truth)?;
    if let Some(l) = leds {
        d.set_item("leds", serde_json::to_string(l).map_err(|e| to_py(hiball::Error::invalid("leds", e.to_string())))?)?;
    }
    if !kept.is_empty() {
        d.set_item("estimates", estimate_arrays(py, kept)?)?;
    }
    Ok(d)
}

/// Estimates as numpy arrays: ``t_s``, ``ball``, ``position_m`` (N, 3), ``quat_xyzw`` (N, 4),
/// ``kind`` (the step kind's code), ``locked`` and ``position_std_m``.
pub(crate) fn estimate_arrays<'py>(py: Python<'py>, kept: &[EstimateRecord]) -> PyResult<Bound<'py, PyDict>> {
    let n = kept.len();
    let (mut t, mut ball, mut kind, mut locked) = (Array1::<f64>::zeros(n), Array1::<u8>::zeros(n), Array1::<u8>::zeros(n), Array1::<bool>::from_elem(n, false));
    let (mut pos, mut quat, mut std) = (Array2::<f64>::zeros((n, 3)), Array2::<f64>::zeros((n, 4)), Array1::<f64>::zeros(n));
    for (i, e) in kept.iter().enumerate() {
        t[i] = e.t_s;
        ball[i] = e.ball;
        kind[i] = e.kind;
        locked[i] = e.locked;
        std[i] = e.position_std_m;
        for k in 0..3 {
            pos[[i, k]] = e.position_m[k];
        }
        for k in 0..4 {
            quat[[i, k]] = e.quat_xyzw[k];
        }
    }
    let est = PyDict::new(py);
    est.set_item("t_s", t.into_pyarray(py))?;
    est.set_item("ball", ball.into_pyarray(py))?;
    est.set_item("position_m", pos.into_pyarray(py))?;
    est.set_item("quat_xyzw", quat.into_pyarray(py))?;
    est.set_item("kind", kind.into_pyarray(py))?;
    est.set_item("locked", locked.into_pyarray(py))?;
    est.set_item("position_std_m", std.into_pyarray(py))?;
    Ok(est)
}

/// Run the closed loop on `lab` in real time (paced by the simulated hardware clock) for the run
/// options' `duration_s`, publishing every locked estimate on `server` (VRPN sensor = ball
/// index) and, with `web`, feeding the live viewer (`ball_names`: one per ball; pose messages at
/// `display_rate_hz` per ball), recording every measurement and estimate to the MCAP file
/// `record` when given. With `predict_ms` (> 0, at most 100) each locked estimate is followed
/// on VRPN by the ball's pose predicted that far ahead (`Tracker.pose_at`), on sensor ball +
/// `predicted_sensor_offset()` (4), stamped with the time it is predicted for. Ctrl-C (SIGINT),
/// and any signal whose Python handler raises, stops it cleanly after the current step. Returns
/// a summary dict: `steps`, `published`, `unlocked`, `sim_duration_s`, `max_lag_s`, `stopped`,
/// `first_locked_s`, ... (and `record`: counts and bytes, when recording).
#[pyfunction]
#[pyo3(signature = (lab, server, tracker_config_json=None, run_options_json=None, web=None, ball_names=None, display_rate_hz=None, record=None, site=None, foxglove=None, predict_ms=None))]
#[allow(clippy::too_many_arguments)]
fn serve_simulation<'py>(
    py: Python<'py>,
    lab: &mut PyLab,
    server: &PyVrpnServer,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    web: Option<&PyWebServer>,
    ball_names: Option<Vec<String>>,
    display_rate_hz: Option<f64>,
    record: Option<&str>,
    site: Option<std::path::PathBuf>,
    foxglove: Option<&PyFoxgloveServer>,
    predict_ms: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    let predict_s = predict_seconds(predict_ms, Some(server.server()?))?;
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(to_py(hiball::Error::invalid("duration_s", format!("must be finite and > 0, got {}", opts.duration_s))));
    }
    // With a site: its LED database store loads the map at start and saves it while serving, and
    // each ball gets the site's bench calibration.
    let site_sinks = match site {
        Some(dir) => {
            let site = py_result(hiball::site::Site::load(&dir))?;
            if site.balls.len() != lab.inner.num_balls() {
                return Err(to_py(hiball::Error::invalid("site", format!("{} has {} balls but the lab {}", dir.display(), site.balls.len(), lab.inner.num_balls()))));
            }
            let cameras = site.balls.iter().map(|b| b.camera_model.clone()).collect();
            Some((hiball::server::LedStoreSink::new(py_result(site.led_store())?), hiball::server::SiteCamerasSink::new(cameras)))
        }
        None => None,
    };
    let out = Outputs { foxglove: foxglove.map(|f| f.server()).transpose()?, vrpn: Some(server.server()?), web: web.map(|w| w.server()).transpose()?, names: ball_names.unwrap_or_default(), display_rate_hz: display_rate_hz.unwrap_or(FeedConfig::default().display_rate_hz), record, keep_estimates: false, identity: lab_identity(&lab.inner), predict_s };
    let lab = &mut lab.inner;
    let mut tracker = py_result(sim::start_for_run(lab, config, &opts, None))?;
    let session = sim::session_options(lab, &opts, true);
    let ceiling = tracker.ceiling().clone();
    let info = (&ceiling, tracker.num_balls(), tracker.config().led_sigma_m);
    let t = &mut tracker;
    let ran = drive(py, info, true, &out, site_sinks, |sinks, stop| session::run_scored(lab, t, &session, sinks, stop, &serde_json::json!({ "run_options": opts })))?;
    summary_dict(py, &ran, true)
}

/// A device named by a `--device` specification other than the simulated lab.
pub(crate) enum Device {
    Tcp(Box<CibHost<TcpConnector>>),
    Replay(Box<ReplayDevice>),
}

impl Device {
    pub(crate) fn hardware(&mut self) -> &mut dyn Hardware {
        match self {
            Device::Tcp(h) => h.as_mut(),
            Device::Replay(r) => r.as_mut(),
        }
    }
}

/// Open the device of `spec` (`tcp://HOST:PORT` or `replay:FILE.mcap`) and build its tracker and
/// session options (see `run_device`).
#[allow(clippy::too_many_arguments)]
pub(crate) fn open_device(
    py: Python<'_>,
    spec: &str,
    config: Option<TrackerConfig>,
    opts: &RunOptions,
    camera_file: Option<&str>,
    real_time: bool,
    connect_timeout_s: f64,
    site: Option<&hiball::site::Site>,
) -> PyResult<(Device, Tracker, SessionOptions, RecordIdentity)> {
    let (kind, target) = py_result(parse_device(spec))?;
    Ok(match kind {
        "tcp" => {
            if site.is_none() && camera_file.is_none() {
                return Err(to_py(hiball::Error::invalid(
                    "--device",
                    format!("{spec}: a board's HiBalls need their bench calibrations (§5.1): give --site DIR (hiball site init) or --camera-file FILE (hiball calibrate)"),
                )));
            }
            let ceiling = site.map(|s| s.ceiling.clone()).unwrap_or_else(Ceiling::unc_default);
            let sensor = SensorParams::default();
            let connector = py_result(TcpConnector::new(target, connect_timeout_s))?;
            let host = py_result(py.detach(|| CibHost::connect(connector, &ceiling, sensor.clone(), HostConfig::default())))?;
            let balls = host.caps().balls as usize;
            if balls == 0 {
                return Err(to_py(hiball::Error::invalid("--device", format!("{spec}: the board announces no HiBall"))));
            }
            let cameras = match (site, camera_file) {
                (Some(site), _) => {
                    if site.balls.len() != balls {
                        return Err(to_py(hiball::Error::invalid(
                            "--site",
                            format!("{} lists {} HiBall(s) but the board at {spec} announces {balls}", site.file.display(), site.balls.len()),
                        )));
                    }
                    site.balls.iter().map(|b| b.camera_model.clone()).collect()
                }
                (None, Some(path)) => vec![py_result(CameraModel::read_json(path))?; balls],
                (None, None) => vec![CameraModel::pinhole(&HiBall::design()); balls],
            };
            let config = match site {
                Some(site) => site.tracker.clone(),
                None => config.unwrap_or_default(),
            };
            let acquire = site.map(|s| s.acquire.clone()).unwrap_or_else(|| opts.acquire.clone());
            let tracker = py_result(Tracker::new_unlocked(ceiling, sensor, cameras, host.now_s(), config))?;
            let session = SessionOptions { duration_s: opts.duration_s, real_time, use_acquisition: true, acquire };
            // A site names its units (and its seed, when it stands for the simulated lab); a
            // camera file names its unit itself (taken from the camera model when recording).
            let identity = match site {
                Some(s) => (s.identity.sim_seed, s.balls.iter().map(|b| Some(b.unit.clone())).collect()),
                None => (None, Vec::new()),
            };
            (Device::Tcp(Box::new(host)), tracker, session, identity)
        }
        _ => {
            if camera_file.is_some() {
                return Err(to_py(hiball::Error::invalid("--camera-file", "a replay uses the recorded camera models")));
            }
            if site.is_some() {
                return Err(to_py(hiball::Error::invalid("--site", "a replay uses the recorded site: its ceiling, camera models and tuning")));
            }
            let rec = py_result(py.detach(|| Recording::read(target, true)))?;
            let tracker = py_result(rec.start_tracker(config, None))?;
            let session = SessionOptions { duration_s: opts.duration_s, real_time, use_acquisition: rec.metadata.acquire.is_some(), acquire: rec.metadata.acquire.clone().unwrap_or_default() };
            // A recording of a replay belongs to what the recording belonged to.
            let identity = (rec.metadata.identity.as_ref().and_then(|i| i.sim_seed), rec.metadata.balls.iter().map(|b| b.unit.clone()).collect());
            (Device::Replay(Box::new(ReplayDevice::new(&rec))), tracker, session, identity)
        }
    })
}

/// A simulated lab's identity: its seed, and `sim-seed<S>-ball<I>` for each of its balls.
pub(crate) fn lab_identity(lab: &sim::Lab) -> RecordIdentity {
    let seed = lab.config().seed;
    (Some(seed), (0..lab.num_balls()).map(|b| Some(hiball::identity::simulated_unit(seed, b))).collect())
}

/// Parse a device specification: `tcp://HOST:PORT` or `replay:FILE.mcap`.
fn parse_device(spec: &str) -> hiball::Result<(&'static str, &str)> {
    if let Some(addr) = spec.strip_prefix("tcp://") {
        let (host, port) = addr.rsplit_once(':').ok_or_else(|| hiball::Error::invalid("--device", format!("{spec:?}: write tcp://HOST:PORT")))?;
        if host.is_empty() || port.parse::<u16>().map_or(true, |p| p == 0) {
            return Err(hiball::Error::invalid("--device", format!("{spec:?}: write tcp://HOST:PORT with a port 1-65535")));
        }
        Ok(("tcp", addr))
    } else if let Some(path) = spec.strip_prefix("replay:") {
        if path.is_empty() {
            return Err(hiball::Error::invalid("--device", format!("{spec:?}: write replay:FILE.mcap")));
        }
        Ok(("replay", path))
    } else {
        Err(hiball::Error::invalid("--device", format!("{spec:?} is not sim, tcp://HOST:PORT or replay:FILE.mcap")))
    }
}

/// Run the product loop on a device that is not the simulated lab: `device` is
/// `tcp://HOST:PORT` (an interface board speaking the CIB protocol, e.g. `hiball cib-device`)
/// or `replay:FILE.mcap` (a recording served again in its recorded timing). Over TCP the
/// tracker knows the built-in lab's ceiling and sensor electronics, one HiBall per ball the
/// board announces (CAPS), each with its bench calibration: the site's (`site`, a site
/// directory, which also gives the ceiling, the tracker's options and the LED database store)
/// or `camera_file`'s (one or the other is needed), and starts from nothing (acquisition, §5.5); a replay rebuilds the tracker from
/// the recording's metadata (its tuning unless `tracker_config_json` is given) and starts as
/// it did. There is no truth: no error is scored. Outputs (and `predict_ms`) as for `serve_simulation`;
/// `real_time=False` runs as fast as the device answers; `keep_estimates` returns every
/// estimate's arrays under `estimates`. The summary also holds `balls`, `device`, and `link`
/// (TCP counters) or `replay` (measurements served, requests that differed).
#[pyfunction]
#[pyo3(signature = (device, tracker_config_json=None, run_options_json=None, server=None, web=None, ball_names=None, display_rate_hz=None, record=None, camera_file=None, real_time=true, keep_estimates=false, connect_timeout_s=None, site=None, foxglove=None, predict_ms=None))]
#[allow(clippy::too_many_arguments)]
fn run_device<'py>(
    py: Python<'py>,
    device: &str,
    tracker_config_json: Option<&str>,
    run_options_json: Option<&str>,
    server: Option<&PyVrpnServer>,
    web: Option<&PyWebServer>,
    ball_names: Option<Vec<String>>,
    display_rate_hz: Option<f64>,
    record: Option<&str>,
    camera_file: Option<&str>,
    real_time: bool,
    keep_estimates: bool,
    connect_timeout_s: Option<f64>,
    site: Option<std::path::PathBuf>,
    foxglove: Option<&PyFoxgloveServer>,
    predict_ms: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (config, opts) = configs(tracker_config_json, run_options_json)?;
    let predict_s = predict_seconds(predict_ms, server.map(|s| s.server()).transpose()?)?;
    if opts.duration_s.is_nan() || opts.duration_s <= 0.0 {
        return Err(to_py(hiball::Error::invalid("duration_s", format!("must be > 0, got {}", opts.duration_s))));
    }
    let config = if device.starts_with("replay:") { tracker_config_json.map(|_| config) } else { Some(config) };
    // With a site: its ceiling, calibrations and options; its LED database store loads the map
    // at start and saves it while tracking, from balls in lock.
    let site = site.map(|dir| py_result(hiball::site::Site::load(&dir))).transpose()?;
    let (mut dev, mut tracker, session, identity) = open_device(py, device, config, &opts, camera_file, real_time, connect_timeout_s.unwrap_or(TcpConnector::DEFAULT_TIMEOUT_S), site.as_ref())?;
    let site_sinks = match &site {
        Some(s) => Some((hiball::server::LedStoreSink::new(py_result(s.led_store())?), hiball::server::SiteCamerasSink::new(s.balls.iter().map(|b| b.camera_model.clone()).collect()))),
        None => None,
    };
    let out = Outputs { foxglove: foxglove.map(|f| f.server()).transpose()?, vrpn: server.map(|s| s.server()).transpose()?, web: web.map(|w| w.server()).transpose()?, names: ball_names.unwrap_or_default(), display_rate_hz: display_rate_hz.unwrap_or(FeedConfig::default().display_rate_hz), record, keep_estimates, identity, predict_s };
    let notes = serde_json::json!({ "device": device, "run_options": opts });
    let ceiling = tracker.ceiling().clone();
    let info = (&ceiling, tracker.num_balls(), tracker.config().led_sigma_m);
    let t = &mut tracker;
    let d = &mut dev;
    let ran = drive(py, info, false, &out, site_sinks, |sinks, stop| {
        session::run(d.hardware(), t, &session, sinks, stop, &notes)
    })?;
    let dict = summary_dict(py, &ran, false)?;
    dict.set_item("device", device)?;
    dict.set_item("balls", tracker.num_balls())?;
    match &dev {
        Device::Tcp(h) => {
            let text = serde_json::to_string(h.stats()).map_err(|e| to_py(hiball::Error::invalid("link", e.to_string())))?;
            dict.set_item("link", py.import("json")?.call_method1("loads", (text,))?)?;
        }
        Device::Replay(r) => {
            let rd = PyDict::new(py);
            rd.set_item("measurements", r.len())?;
            rd.set_item("served", r.served())?;
            rd.set_item("mismatched", r.mismatched())?;
            dict.set_item("replay", rd)?;
        }
    }
    Ok(dict)
}

/// The VRPN sensor of ball `b`'s predicted pose (`hiball serve --predict-ms`) is `b` + this.
#[pyfunction]
fn predicted_sensor_offset() -> u16 {
    hiball::server::PREDICTED_SENSOR_OFFSET
}

/// The server's default options as JSON (``host``, ``vrpn_port``, ``vrpn_device``,
/// ``http_port``, ``viewer``, ``display_rate_hz``): the values a site's ``[server]`` section and
/// every command line option of ``hiball serve`` start from.
#[pyfunction]
fn server_options_default_json() -> String {
    serde_json::to_string(&ServerOptions::default()).unwrap_or_default()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(server_options_default_json, m)?)?;
    m.add_function(wrap_pyfunction!(predicted_sensor_offset, m)?)?;
    m.add_class::<PyVrpnServer>()?;
    m.add_class::<PyWebServer>()?;
    m.add_class::<PyFoxgloveServer>()?;
    m.add_function(wrap_pyfunction!(serve_simulation, m)?)?;
    m.add_function(wrap_pyfunction!(run_device, m)?)?;
    Ok(())
}
