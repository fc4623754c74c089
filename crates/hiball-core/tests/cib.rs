//! The CIB link (paper §4.3): the tracker runs unchanged against the
//! in-process simulator or a simulated CIB device behind a socket, with bit-identical estimates
//! for the same seed — also when frames are corrupted, truncated, duplicated, reordered or lost
//! on the way. A link that drops and comes back costs some misses, never the run.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::os::unix::net::UnixStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use hiball::ceiling::{Ceiling, LedId};
use hiball::cib::frame::{FrameDecoder, MAX_WIRE};
use hiball::cib::message::{ErrorCode, Hello, MeasureCmd, Message, NakReason, Packet};
use hiball::cib::{CibDevice, CibHost, CibStream, Connector, DeviceConfig, FaultRates, FaultyStream, HostConfig, LogFn, OnceConnector, TcpConnector};
use hiball::device::{Hardware, MeasureRequest, Outcome};
use hiball::motion::{generated_path, Room};
use hiball::sensor::LedDrive;
use hiball::sim::{start_tracker, Lab, LabConfig, RunOptions};
use hiball::tracker::{Estimate, StepKind, Tracker, TrackerConfig};
use hiball::ball::ViewId;

fn room(ceiling: &Ceiling) -> Room {
    Room { centre_xy_m: [2.79, 1.88], floor_min_xy_m: [0.34, 0.38], floor_max_xy_m: [5.24, 3.38], ceiling_height_m: ceiling.height_m() }
}

/// The same lab every time for a seed: a head walking and a hand moving slowly.
fn lab(seed: u64, duration_s: f64) -> Lab {
    let ceiling = Ceiling::unc_default();
    let r = room(&ceiling);
    let paths = vec![generated_path("walk", duration_s, seed, &r).unwrap(), generated_path("slow", duration_s, seed + 1, &r).unwrap()];
    Lab::new(ceiling, paths, LabConfig { seed, ..LabConfig::default() }).unwrap()
}

fn device_for(lab: Lab, config: DeviceConfig) -> CibDevice<Lab> {
    let ceiling = lab.ceiling().clone();
    let designs: Vec<_> = (0..lab.num_balls() as u8).map(|b| lab.design(b).clone()).collect();
    CibDevice::new(lab, ceiling, &designs, config).unwrap()
}

fn quiet() -> LogFn {
    Arc::new(|_: &str| {})
}

fn capture() -> (LogFn, Arc<Mutex<Vec<String>>>) {
    let lines = Arc::new(Mutex::new(Vec::new()));
    let l = lines.clone();
    (Arc::new(move |s: &str| l.lock().unwrap().push(s.to_string())), lines)
}

fn host_config(log: LogFn) -> HostConfig {
    HostConfig { response_timeout_s: 0.005, log, ..HostConfig::default() }
}

fn track(tracker: &mut Tracker, hw: &mut dyn Hardware, end_s: f64) -> Vec<Estimate> {
    let mut out = Vec::new();
    while hw.now_s() < end_s {
        out.push(tracker.step(hw).expect("the tracker never fails on the link"));
    }
    out
}

fn bits(e: &Estimate) -> (u64, [u64; 7], u8, bool, u64) {
    let p = e.world_from_ball.translation.vector;
    let q = e.world_from_ball.rotation;
    (e.t_s.to_bits(), [p.x, p.y, p.z, q.i, q.j, q.k, q.w].map(f64::to_bits), e.kind.code(), e.locked, e.position_std_m.to_bits())
}

fn assert_bit_identical(a: &[Estimate], b: &[Estimate]) {
    assert_eq!(a.len(), b.len(), "same number of estimates");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert_eq!(bits(x), bits(y), "estimate {i} differs: {x:?} vs {y:?}");
    }
}

/// The reference: the closed loop on the in-process lab.
fn in_process(seed: u64, duration_s: f64) -> Vec<Estimate> {
    let mut l = lab(seed, duration_s);
    let mut tracker = start_tracker(&l, TrackerConfig::default(), &RunOptions { duration_s, ..RunOptions::default() }).unwrap();
    track(&mut tracker, &mut l, duration_s)
}

/// The same loop through a host driver; the tracker starts from a twin lab (same seed), which
/// is never measured: only its start pose and camera models are used, as in-process.
fn through<C: Connector>(host: &mut CibHost<C>, seed: u64, duration_s: f64) -> Vec<Estimate> {
    let twin = lab(seed, duration_s);
    let mut tracker = start_tracker(&twin, TrackerConfig::default(), &RunOptions { duration_s, ..RunOptions::default() }).unwrap();
    track(&mut tracker, host, duration_s)
}

fn tcp_device(seed: u64, duration_s: f64, config: DeviceConfig) -> (String, Arc<AtomicBool>, JoinHandle<CibDevice<Lab>>) {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let mut device = device_for(lab(seed, duration_s), config);
    let handle = std::thread::spawn(move || {
        device.serve_tcp(&listener, &mut || s.load(Ordering::Relaxed)).unwrap();
        device
    });
    (addr, stop, handle)
}

#[test]
fn closed_loop_over_a_socket_pair_is_bit_identical_to_in_process() {
    let (seed, duration) = (3, 0.5);
    let reference = in_process(seed, duration);
    let (host_end, mut device_end) = UnixStream::pair().unwrap();
    let mut device = device_for(lab(seed, duration), DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let handle = std::thread::spawn(move || {
        device.serve_stream(&mut device_end, &mut || false);
        device
    });
    let ceiling = Ceiling::unc_default();
    let mut host = CibHost::connect(OnceConnector::new(host_end, "socketpair"), &ceiling, LabConfig::default().sensor, host_config(quiet())).unwrap();
    let got = through(&mut host, seed, duration);
    assert_bit_identical(&reference, &got);
    let stats = *host.stats();
    drop(host);
    let device = handle.join().unwrap();
    assert_eq!(stats.measurements, device.stats().measurements);
    // A clean link: nothing corrupt, nothing lost for good (a retransmission after a scheduling
    // stall of the loaded test machine is allowed: it is what the timeout is for).
    assert_eq!((stats.crc_errors, stats.malformed, stats.outage_misses, stats.link_drops), (0, 0, 0, 0));
    assert!(reference.len() > 2000, "{} estimates in {duration} s", reference.len());
}

#[test]
fn closed_loop_over_tcp_loopback_is_bit_identical_to_in_process() {
    let (seed, duration) = (4, 0.5);
    let reference = in_process(seed, duration);
    let (addr, stop, handle) = tcp_device(seed, duration, DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let ceiling = Ceiling::unc_default();
    let mut host = CibHost::connect(TcpConnector::new(addr, 1.0).unwrap(), &ceiling, LabConfig::default().sensor, host_config(quiet())).unwrap();
    let got = through(&mut host, seed, duration);
    assert_bit_identical(&reference, &got);
    assert!(host.ping().unwrap() < 1.0);
    assert_eq!(host.device_counters().rx_crc_errors, 0);
    drop(host);
    stop.store(true, Ordering::Relaxed);
    let device = handle.join().unwrap();
    assert_eq!(device.stats().connections, 1);
}

/// A TCP connector whose streams inject faults; it can cut the first link after some frames
/// and refuse the next few connection attempts.
struct FaultyTcp {
    address: String,
    rates: FaultRates,
    cut_first_after: Option<u64>,
    refuse_after_cut: u32,
    connects: u32,
    refused: u32,
}

impl Connector for FaultyTcp {
    type Stream = FaultyStream<TcpStream>;
    fn connect(&mut self) -> std::io::Result<Self::Stream> {
        if self.connects > 0 && self.refused < self.refuse_after_cut {
            self.refused += 1;
            return Err(std::io::Error::new(std::io::ErrorKind::ConnectionRefused, "device unplugged (test)"));
        }
        let s = TcpStream::connect(&self.address)?;
        s.set_nodelay(true)?;
        let f = FaultyStream::new(s, self.rates, self.rates, 77 + self.connects as u64);
        self.connects += 1;
        Ok(match (self.connects, self.cut_first_after) {
            (1, Some(n)) => f.cut_after(n),
            _ => f,
        })
    }
    fn describe(&self) -> String {
        format!("faulty tcp://{}", self.address)
    }
}

#[test]
fn corrupt_truncated_duplicated_reordered_and_lost_frames_are_recovered_bit_identically() {
    let (seed, duration) = (5, 0.4);
    let reference = in_process(seed, duration);
    let (addr, stop, handle) = tcp_device(seed, duration, DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let ceiling = Ceiling::unc_default();
    // 1% of frames each: corrupted, truncated, duplicated, reordered, dropped — both directions.
    let connector = FaultyTcp { address: addr, rates: FaultRates::uniform(0.01), cut_first_after: None, refuse_after_cut: 0, connects: 0, refused: 0 };
    let (log, lines) = capture();
    let mut host = CibHost::connect(connector, &ceiling, LabConfig::default().sensor, host_config(log)).unwrap();
    let got = through(&mut host, seed, duration);
    assert_bit_identical(&reference, &got);
    let s = *host.stats();
    println!("host stats {s:?}");
    let _ = host.ping();
    let d = *host.device_counters();
    println!("device counters {d:?}");
    let (d_crc, d_malformed) = (d.rx_crc_errors as u64, d.rx_malformed as u64);
    assert!(s.crc_errors + d_crc > 0, "corruption detected");
    assert!(s.malformed + d_malformed + s.crc_errors + d_crc > 5, "truncation detected");
    assert!(s.duplicates > 0 && d.rx_duplicates > 0, "duplicates detected on both sides");
    assert!(s.retransmits > 0 && s.timeouts > 0, "losses recovered by retransmission");
    // One request at a time (the tracker waits for each): a held-back frame arrives after its
    // retransmission and is caught as a duplicate (reordering proper: the pipelined test).
    assert!(s.naks > 0, "the device asked for corrupt requests again");
    assert_eq!((s.link_drops, s.outage_misses), (0, 0));
    // Each kind of fault is logged once, not once per frame.
    let lines = lines.lock().unwrap();
    assert!(lines.len() <= 8, "{lines:#?}");
    assert!(lines.iter().any(|l| l.contains("corrupt frame")), "{lines:#?}");
    drop(host);
    stop.store(true, Ordering::Relaxed);
    handle.join().unwrap();
}

#[test]
fn a_link_that_drops_and_comes_back_costs_misses_not_the_run() {
    let (seed, duration) = (6, 1.0);
    let (addr, stop, handle) = tcp_device(seed, duration, DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let ceiling = Ceiling::unc_default();
    // Cut after 600 frames (≈ 0.1 s of tracking), then refuse two reconnection attempts.
    let connector = FaultyTcp { address: addr, rates: FaultRates::default(), cut_first_after: Some(600), refuse_after_cut: 2, connects: 0, refused: 0 };
    let (log, lines) = capture();
    let config = HostConfig { backoff_initial_s: 0.002, backoff_max_s: 0.004, ..host_config(log) };
    let mut host = CibHost::connect(connector, &ceiling, LabConfig::default().sensor, config).unwrap();
    let twin = lab(seed, duration);
    let mut tracker = start_tracker(&twin, TrackerConfig::default(), &RunOptions { duration_s: duration, ..RunOptions::default() }).unwrap();
    let got = track(&mut tracker, &mut host, duration);
    let s = *host.stats();
    println!("host stats {s:?}");
    assert_eq!((s.link_drops, s.reconnects, s.connect_failures), (1, 1, 2), "{s:?}");
    assert!(s.outage_misses > 0, "the outage's requests came back not seen");
    // Time never ran backwards for either ball across the outage.
    for b in 0..2u8 {
        let t: Vec<f64> = got.iter().filter(|e| e.ball == b).map(|e| e.t_s).collect();
        assert!(t.windows(2).all(|w| w[1] > w[0]), "ball {b}: estimate times not increasing");
    }
    // Tracking continues after: the last 0.3 s are updated and accurate.
    let late: Vec<&Estimate> = got.iter().filter(|e| e.t_s > duration - 0.3).collect();
    let updated = late.iter().filter(|e| e.kind == StepKind::Updated).count();
    assert!(updated as f64 > 0.8 * late.len() as f64, "{updated} of {} updated", late.len());
    let se: f64 = late
        .iter()
        .map(|e| (e.world_from_ball.translation.vector - twin.truth().world_from_ball(e.ball, e.t_s).translation.vector).norm_squared())
        .sum();
    let rmse = (se / late.len() as f64).sqrt();
    println!("position RMSE after the outage {:.2} mm", 1e3 * rmse);
    assert!(rmse < 3e-3, "RMSE {rmse}");
    assert!(late.iter().all(|e| e.locked));
    // The outage is logged once when it starts, once for the failed attempts, once when over.
    let lines = lines.lock().unwrap();
    println!("{lines:#?}");
    assert_eq!(lines.iter().filter(|l| l.contains("link lost")).count(), 1);
    assert_eq!(lines.iter().filter(|l| l.contains("reconnect failed")).count(), 1);
    assert_eq!(lines.iter().filter(|l| l.contains("reconnected after 3 attempt(s)")).count(), 1);
    drop(host);
    stop.store(true, Ordering::Relaxed);
    let device = handle.join().unwrap();
    assert_eq!(device.stats().connections, 2);
}

#[test]
fn a_one_shot_stream_that_drops_reports_not_seen_and_never_fails() {
    let (host_end, mut device_end) = UnixStream::pair().unwrap();
    let mut device = device_for(lab(7, 0.5), DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let handle = std::thread::spawn(move || {
        // Serve a few reads (the HELLO and some MEASUREs), then hang up.
        let mut n = 0;
        device.serve_stream(&mut device_end, &mut || {
            n += 1;
            n > 8
        });
        device
    });
    let ceiling = Ceiling::unc_default();
    let mut host = CibHost::connect(OnceConnector::new(host_end, "socketpair"), &ceiling, LabConfig::default().sensor, host_config(quiet())).unwrap();
    let twin = lab(7, 0.5);
    let mut tracker = start_tracker(&twin, TrackerConfig::default(), &RunOptions::default()).unwrap();
    let got = track(&mut tracker, &mut host, 0.05);
    handle.join().unwrap();
    assert!(!host.is_connected());
    assert!(got.iter().any(|e| e.kind == StepKind::NotSeen));
    assert!(host.stats().outage_misses > 0 && host.stats().link_drops == 1);
}

/// Raw protocol exchanges with a device over a socket pair.
struct Raw {
    s: UnixStream,
    dec: FrameDecoder,
}

impl Raw {
    fn new(device: CibDevice<Lab>) -> (Raw, JoinHandle<CibDevice<Lab>>) {
        let (a, mut b) = UnixStream::pair().unwrap();
        let mut device = device;
        let h = std::thread::spawn(move || {
            device.serve_stream(&mut b, &mut || false);
            device
        });
        a.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        (Raw { s: a, dec: FrameDecoder::new() }, h)
    }
    fn send(&mut self, p: &Packet<'_>) -> Vec<u8> {
        let mut wire = [0u8; MAX_WIRE];
        let n = p.encode(&mut wire);
        self.s.write_all(&wire[..n]).unwrap();
        wire[..n].to_vec()
    }
    /// The next frame's payload.
    fn next(&mut self) -> Vec<u8> {
        let mut b = [0u8; 1];
        loop {
            self.s.read_exact(&mut b).unwrap();
            if let hiball::cib::frame::Feed::Frame(f) = self.dec.push(b[0]) {
                return f.to_vec();
            }
        }
    }
}

fn measure_cmd(lab: &Lab, led: u32, lepd: u8) -> MeasureCmd {
    MeasureCmd { tether: 0, unit: 0, lepd, address: lab.ceiling().address_of(LedId(led)), integrations: 4, current_a: 1.0 }
}

#[test]
fn the_device_executes_each_request_once_in_order() {
    let l = lab(8, 0.5);
    let cmd = measure_cmd(&l, 1000, 0);
    let cmd2 = measure_cmd(&l, 1001, 0);
    let (mut raw, handle) = Raw::new(device_for(l, DeviceConfig { log: quiet(), ..DeviceConfig::default() }));
    // Before HELLO: refused.
    raw.send(&Packet { seq: 0, msg: Message::Measure(cmd) });
    let p = raw.next();
    assert!(matches!(Packet::parse(&p).unwrap().msg, Message::Error { code: ErrorCode::BadMessage, .. }));
    raw.send(&Packet { seq: 1, msg: Message::Hello(Hello { min_version: 1, max_version: 1, window: 8, first_seq: 100 }) });
    let caps = raw.next();
    let Message::Caps(c) = Packet::parse(&caps).unwrap().msg else { panic!("CAPS expected") };
    assert_eq!((c.ports, c.tethers, c.units_per_tether, c.balls, c.num_leds, c.now_s), (4, 2, 2, 2, 3008, 0.0));
    // A gap: 101 before 100 → NAK(100), not executed.
    raw.send(&Packet { seq: 101, msg: Message::Measure(cmd2) });
    let nak = raw.next();
    assert_eq!(Packet::parse(&nak).unwrap(), Packet { seq: 100, msg: Message::Nak { reason: NakReason::Gap } });
    raw.send(&Packet { seq: 100, msg: Message::Measure(cmd) });
    let first = raw.next();
    let Message::Sample(s) = Packet::parse(&first).unwrap().msg else { panic!("SAMPLE expected") };
    assert_eq!(s.address, cmd.address);
    // The same request again (a retransmission): the same answer, byte for byte, not a second
    // flash (the clock did not advance).
    raw.send(&Packet { seq: 100, msg: Message::Measure(cmd) });
    assert_eq!(raw.next(), first);
    raw.send(&Packet { seq: 101, msg: Message::Measure(cmd2) });
    let Message::Sample(s2) = Packet::parse(&raw.next()).unwrap().msg else { panic!("SAMPLE expected") };
    assert!(s2.t_s > s.now_s && s2.t_s < s.now_s + s2.duration_s, "cycles follow each other");
    // The same LED again at once breaks the 1:50 duty cycle: refused, never executed.
    raw.send(&Packet { seq: 102, msg: Message::Measure(cmd) });
    let answer = raw.next();
    let Message::Error { code, text } = Packet::parse(&answer).unwrap().msg else { panic!("ERROR expected") };
    assert_eq!(code, ErrorCode::Limit);
    assert!(!text.is_empty());
    // Bad values: tether 1 unit 1 is ball 3, which this lab lacks; LEPD 6 does not exist.
    raw.send(&Packet { seq: 103, msg: Message::Measure(MeasureCmd { tether: 1, unit: 1, ..cmd2 }) });
    assert!(matches!(Packet::parse(&raw.next()).unwrap().msg, Message::Error { code: ErrorCode::Invalid, .. }));
    raw.send(&Packet { seq: 104, msg: Message::Measure(MeasureCmd { lepd: 6, ..cmd2 }) });
    assert!(matches!(Packet::parse(&raw.next()).unwrap().msg, Message::Error { code: ErrorCode::Invalid, .. }));
    // PING answers with the counters so far.
    raw.send(&Packet { seq: 9, msg: Message::Ping });
    let Message::Pong { counters, .. } = Packet::parse(&raw.next()).unwrap().msg else { panic!("PONG expected") };
    assert_eq!((counters.rx_out_of_order, counters.rx_duplicates), (1, 1));
    drop(raw);
    let device = handle.join().unwrap();
    let st = device.stats();
    assert_eq!(st.measurements, 2);
    assert_eq!(st.resent, 1);
    assert_eq!((st.rx.rx_out_of_order, st.rx.rx_duplicates), (1, 1));
}

#[test]
fn a_refused_flash_reaches_the_caller_as_the_same_error_as_in_process() {
    let mut l = lab(9, 0.5);
    let req = MeasureRequest { ball: 0, view: ViewId(0), led: LedId(1500), drive: LedDrive { current_a: 1.0, integrations: 4 } };
    l.measure(&req).unwrap();
    let in_proc = l.measure(&req).unwrap_err();
    let (host_end, mut device_end) = UnixStream::pair().unwrap();
    let mut device = device_for(lab(9, 0.5), DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    std::thread::spawn(move || device.serve_stream(&mut device_end, &mut || false));
    let mut host = CibHost::connect(OnceConnector::new(host_end, "socketpair"), &Ceiling::unc_default(), LabConfig::default().sensor, host_config(quiet())).unwrap();
    host.measure(&req).unwrap();
    let over_cib = host.measure(&req).unwrap_err();
    assert!(matches!((&in_proc, &over_cib), (hiball::Error::Limit(_), hiball::Error::Limit(_))), "{in_proc} / {over_cib}");
    assert!(over_cib.to_string().contains(&in_proc.to_string()), "{over_cib}");
    // Requests the host cannot even encode are refused before the link.
    let bad = MeasureRequest { led: LedId(99_999), ..req };
    assert!(matches!(host.measure(&bad), Err(hiball::Error::Invalid { .. })));
    assert_eq!(host.stats().device_errors, 1);
}

#[test]
fn pipelined_flashes_interleaved_across_the_four_ports_match_in_process() {
    let mut reference = lab(10, 0.5);
    let ceiling = reference.ceiling().clone();
    // 64 LEDs taken round-robin from the four ceiling ports, read by both balls in turn.
    let mut by_port: Vec<Vec<u32>> = vec![Vec::new(); 4];
    for led in ceiling.leds() {
        by_port[led.address.port as usize].push(led.id.0);
    }
    assert!(by_port.iter().all(|p| p.len() >= 16), "every port carries panels");
    let requests: Vec<MeasureRequest> = (0..64)
        .map(|k| MeasureRequest {
            ball: (k % 2) as u8,
            view: ViewId((k % 26) as u8),
            led: LedId(by_port[k % 4][k / 4 * 7 % by_port[k % 4].len()]),
            drive: LedDrive { current_a: 0.5 + 0.02 * k as f64, integrations: 1 + (k % 8) as u32 },
        })
        .collect();
    let want: Vec<_> = requests.iter().map(|r| reference.measure(r).unwrap()).collect();
    let (addr, stop, handle) = tcp_device(10, 0.5, DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let mut host = CibHost::connect(TcpConnector::new(addr, 1.0).unwrap(), &ceiling, LabConfig::default().sensor, host_config(quiet())).unwrap();
    assert_eq!(host.window(), 16);
    let mut got = Vec::new();
    host.measure_all(&requests, &mut got).unwrap();
    assert_eq!(got, want, "answers in submission order, identical to in-process");
    assert!(host.stats().max_outstanding >= 8, "{:?}", host.stats());
    assert!(matches!(host.receive(), Err(hiball::Error::Invalid { .. })), "nothing left to receive");
    // A refusal in a batch names its row; the rest of the window is drained.
    let again = [requests[63], requests[62]];
    let err = host.measure_all(&again, &mut got).unwrap_err();
    assert!(matches!(&err, hiball::Error::Limit(m) if m.starts_with("row 0")), "{err}");
    assert_eq!(host.pending(), 0);
    drop(host);
    stop.store(true, Ordering::Relaxed);
    let device = handle.join().unwrap();
    assert_eq!(device.stats().per_port, [16; 4]);
}

#[test]
fn pipelined_requests_survive_a_faulty_link_in_order() {
    let mut reference = lab(12, 0.5);
    let ceiling = reference.ceiling().clone();
    let requests: Vec<MeasureRequest> = (0..400u32)
        .map(|k| MeasureRequest { ball: (k % 2) as u8, view: ViewId((k % 26) as u8), led: LedId((k * 37) % 3008), drive: LedDrive { current_a: 1.0, integrations: 2 } })
        .collect();
    let want: Vec<_> = requests.iter().map(|r| reference.measure(r).unwrap()).collect();
    let (addr, stop, handle) = tcp_device(12, 0.5, DeviceConfig { log: quiet(), ..DeviceConfig::default() });
    let connector = FaultyTcp { address: addr, rates: FaultRates::uniform(0.02), cut_first_after: None, refuse_after_cut: 0, connects: 0, refused: 0 };
    let mut host = CibHost::connect(connector, &ceiling, LabConfig::default().sensor, HostConfig { max_retransmits: 10, ..host_config(quiet()) }).unwrap();
    let mut got = Vec::new();
    host.measure_all(&requests, &mut got).unwrap();
    assert_eq!(got, want);
    let s = *host.stats();
    let _ = host.ping();
    let d = *host.device_counters();
    println!("host {s:?}\ndevice {d:?}");
    assert!(d.rx_out_of_order > 0, "requests reordered or lost ahead of others were caught by their sequence numbers");
    assert!(s.reordered + s.duplicates > 0 && s.naks > 0);
    assert_eq!(s.link_drops, 0);
    drop(host);
    stop.store(true, Ordering::Relaxed);
    assert_eq!(handle.join().unwrap().stats().measurements, 400);
}

#[test]
fn a_host_pointed_at_nothing_fails_with_an_error_naming_the_device() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = listener.local_addr().unwrap().to_string();
    drop(listener);
    let err = CibHost::connect(TcpConnector::new(addr.clone(), 0.5).unwrap(), &Ceiling::unc_default(), LabConfig::default().sensor, host_config(quiet())).err().unwrap();
    assert!(err.to_string().contains(&addr), "{err}");
    assert!(matches!(err, hiball::Error::Io { .. }));
}

/// A stream that pushes random junk into what the host reads, between the device's frames.
struct Junk<S> {
    inner: S,
    rng: rand_chacha::ChaCha8Rng,
    p: f64,
}

impl<S: Read> Read for Junk<S> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        use rand::Rng;
        if self.rng.gen::<f64>() < self.p && buf.len() > 64 {
            let n = self.rng.gen_range(1..64);
            self.rng.fill(&mut buf[..n]);
            return Ok(n);
        }
        self.inner.read(buf)
    }
}
impl<S: Write> Write for Junk<S> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.inner.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}
impl<S: CibStream> CibStream for Junk<S> {
    fn set_read_timeout(&mut self, t: Option<Duration>) -> std::io::Result<()> {
        self.inner.set_read_timeout(t)
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 6, ..Default::default() })]
    #[test]
    fn random_bytes_from_the_link_never_crash_the_host(seed in 0u64..1000, p in 0.02f64..0.2) {
        use rand::SeedableRng;
        let mut reference = lab(11, 0.2);
        let (host_end, mut device_end) = UnixStream::pair().unwrap();
        let mut device = device_for(lab(11, 0.2), DeviceConfig { log: quiet(), ..DeviceConfig::default() });
        std::thread::spawn(move || device.serve_stream(&mut device_end, &mut || false));
        let junk = Junk { inner: host_end, rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed), p };
        let mut host = CibHost::connect(OnceConnector::new(junk, "junk"), &Ceiling::unc_default(), LabConfig::default().sensor, HostConfig { max_retransmits: 20, ..host_config(quiet()) });
        // Junk may even break the handshake; that is an error, not a crash.
        if let Ok(host) = &mut host {
            for k in 0..40u32 {
                let req = MeasureRequest { ball: 0, view: ViewId(0), led: LedId(100 + 17 * k), drive: LedDrive { current_a: 1.0, integrations: 2 } };
                let want = reference.measure(&req).unwrap();
                let got = host.measure(&req).unwrap();
                if got.outcome != Outcome::NotSeen || want.outcome == Outcome::NotSeen {
                    proptest::prop_assert_eq!(got, want);
                }
            }
        }
    }
}

#[test]
fn a_wait_that_is_not_a_number_negative_or_endless_is_refused_not_acked() {
    let l = lab(9, 0.5);
    let (mut raw, handle) = Raw::new(device_for(l, DeviceConfig { log: quiet(), ..DeviceConfig::default() }));
    raw.send(&Packet { seq: 1, msg: Message::Hello(Hello { min_version: 1, max_version: 1, window: 8, first_seq: 10 }) });
    let _caps = raw.next();
    let mut seq = 10;
    for bad in [1e300, f64::NAN, -1e-3, f64::INFINITY, 3600.5] {
        raw.send(&Packet { seq, msg: Message::Wait { dt_s: bad } });
        let answer = raw.next();
        let p = Packet::parse(&answer).unwrap();
        assert_eq!(p.seq, seq);
        let Message::Error { code, text } = p.msg else { panic!("WAIT {bad}: ERROR expected, got {:?}", p.msg) };
        assert_eq!(code, ErrorCode::Invalid, "WAIT {bad}");
        assert!(text.contains("dt_s"), "{text}");
        seq += 1;
    }
    // A sensible WAIT is ACKed with the clock moved on by it (the refused ones did not move it).
    raw.send(&Packet { seq, msg: Message::Wait { dt_s: 0.25 } });
    let Message::Ack { now_s } = Packet::parse(&raw.next()).unwrap().msg else { panic!("ACK expected") };
    assert_eq!(now_s, 0.25);
    drop(raw);
    handle.join().unwrap();
}

/// A raw peer over TCP that opens a session and then only keeps it alive (PING every 0.2 s), or
/// also measures time (WAIT every 0.1 s), until `stop`; returns how many answers it got.
fn holding_peer(addr: &str, wait_too: bool, stop: Arc<AtomicBool>) -> JoinHandle<u32> {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    std::thread::spawn(move || {
        let mut wire = [0u8; MAX_WIRE];
        let n = Packet { seq: 1, msg: Message::Hello(Hello { min_version: 1, max_version: 1, window: 4, first_seq: 0 }) }.encode(&mut wire);
        s.write_all(&wire[..n]).unwrap();
        let (mut dec, mut answers, mut seq, mut buf) = (FrameDecoder::new(), 0u32, 0u32, [0u8; 512]);
        while !stop.load(Ordering::Relaxed) {
            let msg = if wait_too { Message::Wait { dt_s: 1e-3 } } else { Message::Ping };
            let n = Packet { seq, msg }.encode(&mut wire);
            if wait_too {
                seq += 1;
            }
            if s.write_all(&wire[..n]).is_err() {
                break;
            }
            let until = std::time::Instant::now() + Duration::from_millis(if wait_too { 100 } else { 200 });
            while std::time::Instant::now() < until {
                match s.read(&mut buf) {
                    Ok(0) => return answers,
                    Ok(k) => answers += buf[..k].iter().filter(|&&b| matches!(dec.push(b), hiball::cib::frame::Feed::Frame(_))).count() as u32,
                    Err(_) => {}
                }
            }
        }
        answers
    })
}

#[test]
fn a_peer_that_only_pings_cannot_hold_the_device_from_a_new_host() {
    // Defect: any peer that PINGed once a second kept the CIB device, and a new host gave up
    // after 0.3 s whatever its connect timeout. Now a host with no MEASURE/WAIT for
    // takeover_idle_s is displaced by a new one sending a valid HELLO, and the new host resends
    // its HELLO for its whole connect timeout.
    let config = DeviceConfig { log: quiet(), takeover_idle_s: 1.0, ..DeviceConfig::default() };
    let (addr, stop, handle) = tcp_device(21, 1.0, config);
    let peer_stop = Arc::new(AtomicBool::new(false));
    let peer = holding_peer(&addr, false, peer_stop.clone());
    std::thread::sleep(Duration::from_millis(300));
    let t0 = std::time::Instant::now();
    let mut host = CibHost::connect(TcpConnector::new(&addr, 10.0).unwrap(), &Ceiling::unc_default(), LabConfig::default().sensor, host_config(quiet()))
        .expect("the new host takes over from the idle one");
    let waited = t0.elapsed().as_secs_f64();
    assert!((0.4..5.0).contains(&waited), "took over after {waited} s");
    let req = MeasureRequest { ball: 0, view: ViewId(0), led: LedId(100), drive: LedDrive { current_a: 1.0, integrations: 2 } };
    assert!(host.measure(&req).is_ok());
    assert!(host.is_connected());
    drop(host);
    peer_stop.store(true, Ordering::Relaxed);
    peer.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    let device = handle.join().unwrap();
    assert_eq!(device.stats().takeovers, 1);
}

#[test]
fn a_measuring_host_is_not_displaced_and_the_newcomer_fails_after_its_connect_timeout() {
    let config = DeviceConfig { log: quiet(), takeover_idle_s: 1.0, ..DeviceConfig::default() };
    let (addr, stop, handle) = tcp_device(22, 1000.0, config);
    let peer_stop = Arc::new(AtomicBool::new(false));
    let peer = holding_peer(&addr, true, peer_stop.clone());
    std::thread::sleep(Duration::from_millis(300));
    let t0 = std::time::Instant::now();
    let err = CibHost::connect(TcpConnector::new(&addr, 2.0).unwrap(), &Ceiling::unc_default(), LabConfig::default().sensor, host_config(quiet()))
        .err()
        .expect("a busy device is not taken over");
    let waited = t0.elapsed().as_secs_f64();
    assert!((1.9..4.0).contains(&waited), "gave up after {waited} s, not its 2 s connect timeout");
    assert!(err.to_string().contains("another host"), "{err}");
    peer_stop.store(true, Ordering::Relaxed);
    let answers = peer.join().unwrap();
    assert!(answers >= 15, "the measuring host kept being served: {answers} answers");
    stop.store(true, Ordering::Relaxed);
    assert_eq!(handle.join().unwrap().stats().takeovers, 0);
}

#[test]
fn a_device_reporting_a_clock_that_is_not_finite_is_refused_by_the_host() {
    // The host bounds what the device sends as the device bounds what the host sends: a CAPS
    // with a clock of NaN (or 1e300) would become the tracker's time.
    for bad in [f64::NAN, 1e300, -1.0] {
        let (host_end, mut dev) = UnixStream::pair().unwrap();
        let fake = std::thread::spawn(move || {
            let mut dec = FrameDecoder::new();
            let mut b = [0u8; 1];
            loop {
                if dev.read_exact(&mut b).is_err() {
                    return;
                }
                if let hiball::cib::frame::Feed::Frame(f) = dec.push(b[0]) {
                    let p = Packet::parse(f).unwrap();
                    let caps = hiball::cib::Caps { version: 1, ports: 4, tethers: 2, units_per_tether: 2, balls: 1, window: 16, max_integrations: 64, num_leds: 3008, now_s: bad };
                    let mut wire = [0u8; MAX_WIRE];
                    let n = Packet { seq: p.seq, msg: Message::Caps(caps) }.encode(&mut wire);
                    let _ = dev.write_all(&wire[..n]);
                    return;
                }
            }
        });
        let err = CibHost::connect(OnceConnector::new(host_end, "fake"), &Ceiling::unc_default(), LabConfig::default().sensor, host_config(quiet())).err().expect("refused");
        assert!(err.to_string().contains("clock"), "{err}");
        fake.join().unwrap();
    }
}
