//! The product loop over any device: the same seed gives the same estimates, bit for bit, with
//! the simulated lab in-process, with the simulated board over TCP (`cib::CibDevice` behind a
//! socket, `cib::CibHost` in front), and with the in-process run's recording served again as a
//! device (`record::ReplayDevice`) — all from a cold start (acquisition, §5.5), two HiBalls.

use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use hiball::ceiling::Ceiling;
use hiball::cib::{CibDevice, CibHost, DeviceConfig, HostConfig, LogFn, TcpConnector};
use hiball::motion::{generated_path, Room};
use hiball::record::{replay, EstimateRecord, Recorder, RecorderOptions, Recording, ReplayDevice};
use hiball::server::RecorderSink;
use hiball::session::{self, EstimateSink, SessionOptions, Step};
use hiball::sim::{session_options, start_for_run, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;

fn lab(seed: u64, duration_s: f64) -> Lab {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let paths = vec![generated_path("walk", duration_s + 0.5, seed, &room).unwrap(), generated_path("slow", duration_s + 0.5, seed + 1, &room).unwrap()];
    Lab::new(ceiling, paths, LabConfig { seed, ..LabConfig::default() }).unwrap()
}

fn cold(seed: u64, duration_s: f64) -> RunOptions {
    RunOptions { duration_s, seed, ..RunOptions::default() }
}

fn quiet() -> LogFn {
    Arc::new(|_: &str| {})
}

/// Every estimate, as recorded (bit-for-bit comparable), and whether each step had a truth.
#[derive(Default)]
struct Keep {
    estimates: Vec<EstimateRecord>,
    with_truth: usize,
    measurements: Vec<hiball::device::Measurement>,
}

impl EstimateSink for Keep {
    fn publish(&mut self, step: &Step<'_>) -> hiball::Result<()> {
        self.estimates.push(EstimateRecord::of(step.estimate, step.tracker));
        self.with_truth += step.truth.is_some() as usize;
        self.measurements.extend(step.acquisition.iter().map(|m| m.2));
        self.measurements.extend(step.measurement.iter().map(|m| m.2));
        Ok(())
    }
}

fn assert_bits_eq(what: &str, a: &[EstimateRecord], b: &[EstimateRecord]) {
    assert_eq!(a.len(), b.len(), "{what}: {} estimates against {}", b.len(), a.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(x.bits_eq(y), "{what}: estimate {i} differs: {x:?} against {y:?}");
    }
}

#[test]
fn in_process_tcp_and_replay_give_the_same_estimates_from_a_cold_start() {
    let (seed, duration) = (5, 1.0);
    let config = TrackerConfig { seed, ..TrackerConfig::default() };
    let opts = cold(seed, duration);
    let stop = AtomicBool::new(false);

    // 1. In-process, recorded.
    let mut sim = lab(seed, duration);
    let mut tracker = start_for_run(&sim, config.clone(), &opts, None).unwrap();
    let session = session_options(&sim, &opts, false);
    let mut recorder = Recorder::new(Vec::new(), "memory.mcap", RecorderOptions::default()).unwrap();
    let mut reference = Keep::default();
    let summary = {
        let mut rec_sink = RecorderSink::new(&mut recorder, "test");
        session::run_scored(&mut sim, &mut tracker, &session, &mut [&mut reference, &mut rec_sink], &stop, &serde_json::Value::Null).unwrap()
    };
    recorder.finish(Some(&tracker)).unwrap();
    assert_eq!(reference.with_truth, reference.estimates.len(), "the simulator scores every step");
    assert!(summary.acquisitions >= 2, "a cold start acquires both balls: {summary:?}");
    assert!(summary.first_locked_s.is_some(), "{summary:?}");
    assert!(reference.estimates.iter().filter(|e| e.locked).count() > reference.estimates.len() / 2, "mostly locked");

    // 2. Over TCP: the board is its own copy of the same lab; the host's tracker knows no pose.
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let device_stop = Arc::new(AtomicBool::new(false));
    let ds = device_stop.clone();
    let board_lab = lab(seed, duration);
    let ceiling = board_lab.ceiling().clone();
    let designs: Vec<_> = (0..board_lab.num_balls() as u8).map(|b| board_lab.design(b).clone()).collect();
    let mut board = CibDevice::new(board_lab, ceiling.clone(), &designs, DeviceConfig { log: quiet(), ..DeviceConfig::default() }).unwrap();
    let handle = std::thread::spawn(move || {
        board.serve_tcp(&listener, &mut || ds.load(Ordering::Relaxed)).unwrap();
    });
    let mut host = CibHost::connect(TcpConnector::new(addr, 1.0).unwrap(), &ceiling, LabConfig::default().sensor, HostConfig { log: quiet(), ..HostConfig::default() }).unwrap();
    assert_eq!(host.caps().balls, 2, "CAPS carries the number of balls");
    let twin = lab(seed, duration); // only for the camera models, as a bench calibration would give them
    let mut tracker = start_for_run(&twin, config.clone(), &opts, None).unwrap();
    let mut over_tcp = Keep::default();
    session::run(&mut host, &mut tracker, &session, &mut [&mut over_tcp], &stop, &serde_json::Value::Null).unwrap();
    device_stop.store(true, Ordering::Relaxed);
    drop(host);
    handle.join().unwrap();
    assert_eq!(over_tcp.with_truth, 0, "no truth over a link");
    assert_bits_eq("over TCP", &reference.estimates, &over_tcp.estimates);

    // 3. The recording served again as a device, its tracker rebuilt from the metadata alone.
    let rec = Recording::from_bytes(recorder.into_inner(), "memory.mcap", false).unwrap();
    assert!(rec.metadata.cold_start && rec.metadata.acquire.is_some());
    let recorded: Vec<_> = rec.events.iter().filter_map(|e| match e { hiball::record::Event::Measurement(m) => Some(m.measurement), _ => None }).collect();
    assert_eq!(recorded.len(), reference.measurements.len());
    for (i, (a, b)) in recorded.iter().zip(&reference.measurements).enumerate() {
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "measurement {i}");
    }
    let mut device = ReplayDevice::new(&rec);
    assert_eq!(rec.metadata.tracker, config);
    assert_eq!(rec.metadata.acquire.as_ref(), Some(&opts.acquire));
    let mut tracker = rec.start_tracker(None, None).unwrap();
    assert_eq!(tracker.sensor(), &twin.config().sensor);
    let live = start_for_run(&twin, config.clone(), &opts, None).unwrap();
    for b in 0..2 {
        assert!(tracker.camera(b).unwrap() == live.camera(b).unwrap(), "camera {b}: the recorded model, bit for bit");
    }
    let replay_opts = SessionOptions { duration_s: f64::INFINITY, real_time: false, use_acquisition: true, acquire: rec.metadata.acquire.clone().unwrap() };
    let mut replayed = Keep::default();
    let s = session::run(&mut device, &mut tracker, &replay_opts, &mut [&mut replayed], &stop, &serde_json::Value::Null).unwrap();
    assert_bits_eq("replayed", &reference.estimates, &replayed.estimates);
    assert!(s.exhausted, "the replay ends with the recording: {s:?}");
    assert_eq!(device.mismatched(), 0, "the tracker asked for exactly what was recorded");
    assert_eq!(device.served(), device.len());

    // ... and `record::replay` (hiball replay) says so.
    let (report, _) = replay(&rec, None, None).unwrap();
    assert_eq!(report.identical, report.estimates, "{report:?}");
    assert_eq!(report.estimates as usize, reference.estimates.len());
}

#[test]
fn another_tuning_is_refused_on_a_session_acquired_from_nothing() {
    let (seed, duration) = (6, 0.6);
    let config = TrackerConfig { seed, ..TrackerConfig::default() };
    let opts = cold(seed, duration);
    let stop = AtomicBool::new(false);
    let mut sim = lab(seed, duration);
    let mut tracker = start_for_run(&sim, config.clone(), &opts, None).unwrap();
    let session = session_options(&sim, &opts, false);
    let mut recorder = Recorder::new(Vec::new(), "memory.mcap", RecorderOptions::default()).unwrap();
    session::run_scored(&mut sim, &mut tracker, &session, &mut [&mut RecorderSink::new(&mut recorder, "test")], &stop, &serde_json::Value::Null).unwrap();
    recorder.finish(Some(&tracker)).unwrap();
    let rec = Recording::from_bytes(recorder.into_inner(), "memory.mcap", false).unwrap();
    let mut other = rec.metadata.tracker.clone();
    other.filter.measurement_variance_floor_m2 *= 4.0; // another tuning of the filter
    // Acquisition chose its measurements with the recorded filter: under another tuning the
    // recorded answers would stop matching the requests, so the comparison is refused, saying why.
    let err = replay(&rec, Some(other.clone()), None).unwrap_err().to_string();
    assert!(err.contains("memory.mcap") && err.contains("acquired from nothing") && err.contains("--start-from-truth"), "{err}");
    // The same session from the privileged start replays another tuning measurement by measurement.
    let mut sim = lab(seed, duration);
    let opts = RunOptions { start_from_truth: true, ..opts };
    let mut tracker = start_for_run(&sim, config, &opts, None).unwrap();
    let mut recorder = Recorder::new(Vec::new(), "memory.mcap", RecorderOptions::default()).unwrap();
    session::run_scored(&mut sim, &mut tracker, &session, &mut [&mut RecorderSink::new(&mut recorder, "test")], &stop, &serde_json::Value::Null).unwrap();
    recorder.finish(Some(&tracker)).unwrap();
    let rec = Recording::from_bytes(recorder.into_inner(), "memory.mcap", false).unwrap();
    let (report, _) = replay(&rec, Some(other), None).unwrap();
    assert!(report.config_changed);
    assert!(report.identical < report.estimates, "{report:?}");
}

#[test]
fn a_stop_flag_ends_the_session_at_once() {
    let mut sim = lab(7, 1.0);
    let opts = cold(7, 1.0);
    let mut tracker = start_for_run(&sim, TrackerConfig::default(), &opts, None).unwrap();
    let stop = AtomicBool::new(true);
    let session = session_options(&sim, &opts, false);
    let s = session::run_scored(&mut sim, &mut tracker, &session, &mut [], &stop, &serde_json::Value::Null).unwrap();
    assert!(s.stopped);
    assert_eq!(s.steps, 0);
}
