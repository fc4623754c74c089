//! Latency of the real-time server: from a measurement's arrival at the host
//! (the moment `Hardware::measure` returns) to its estimate's bytes being written to each VRPN
//! client's socket, on loopback with 1, 4, 16 and 100 real TCP clients reading in threads. The paper
//! (§6.1) reports under 1 ms.
//!
//! The simulated lab computes a measurement instantly, so here it is paced like hardware: its
//! `measure` returns when the wall clock reaches the end of the measurement cycle (the host
//! cannot have the data earlier), and the time stamp is taken then. What follows — the SCAAT
//! update, encoding, queueing, the client's writer thread and the socket write — is what is
//! measured. `host p99` is the tracking thread's own share: arrival to the end of publishing
//! (and of recording, with `--record FILE.mcap`, which records as `hiball serve --record` does).
//!
//! ```sh
//! cargo run --release -p hiball-eval --example bench_latency -- [--clients 1,4,16,100] [--duration 3] [--record FILE.mcap] [--json]
//! ```

use std::io::{Read, Write};
use std::net::{Ipv4Addr, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hiball::ceiling::Ceiling;
use hiball::device::Hardware;
use hiball::motion::{generated_path, Room};
use hiball::record::{Recorder, RecorderOptions, Tap};
use hiball::server::{tracker_report, wire, VrpnConfig, VrpnServer};
use hiball_eval::realtime::{percentile, Paced};
use hiball::sim::{start_tracker, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;

/// The lab, paced to the wall clock: a call returns when its cycle would have ended.
/// A `tcp://` VRPN client that exchanges cookies and then reads everything until the end.
fn client(port: u16, received: Arc<AtomicU64>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let Ok(mut s) = TcpStream::connect((Ipv4Addr::LOCALHOST, port)) else { return };
        let mut cookie = [0u8; wire::COOKIE_LEN];
        if s.read_exact(&mut cookie).is_err() || s.write_all(&cookie).is_err() {
            return;
        }
        let mut buf = vec![0u8; 1 << 16];
        while let Ok(n) = s.read(&mut buf) {
            if n == 0 {
                break;
            }
            received.fetch_add(n as u64, Ordering::Relaxed);
        }
    })
}

struct Row {
    clients: usize,
    estimates: u64,
    rate_hz: f64,
    samples: usize,
    p50_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    bytes_per_client: f64,
    host_p50_ms: f64,
    host_p99_ms: f64,
}

fn run(n_clients: usize, duration_s: f64, record: Option<&str>) -> hiball::Result<Row> {
    let config = VrpnConfig { measure_latency: true, log: Arc::new(|_| {}), ..VrpnConfig::default() };
    let server = VrpnServer::bind_with(Ipv4Addr::LOCALHOST, 0, config)?;
    let received = Arc::new(AtomicU64::new(0));
    let handles: Vec<_> = (0..n_clients).map(|_| client(server.port(), received.clone())).collect();
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.clients().iter().filter(|c| c.handshaken).count() < n_clients {
        if Instant::now() > deadline {
            return Err(hiball::Error::invalid("clients", "did not all connect"));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("walk", duration_s + 1.0, 7, &room)?;
    let mut lab = Lab::new(ceiling, vec![path], LabConfig::default())?;
    let opts = RunOptions { duration_s, ..RunOptions::default() };
    let mut tracker = start_tracker(&lab, TrackerConfig::default(), &opts)?;
    let mut recorder = match record {
        Some(path) => {
            let mut r = Recorder::create(path, RecorderOptions::default())?;
            r.begin(&tracker, 0.0, None, serde_json::json!({"command": "bench_latency"}))?;
            Some(r)
        }
        None => None,
    };
    // Host time per measurement: from its arrival to the end of publishing (and recording).
    let mut host_s = Vec::new();
    let t0_s = lab.now_s();
    let wall0 = Instant::now();
    let mut published = 0u64;
    while lab.now_s() < t0_s + duration_s {
        let mut paced = Paced { lab: &mut lab, wall0, t0_s };
        let mut tap = Tap::new(&mut paced);
        let e = tracker.step(&mut tap)?;
        let Some(&(_, arrived, _)) = tap.last() else { continue };
        if let (true, Some(report)) = (e.locked, tracker_report(&e, &tracker, 1.8e9 + e.t_s)) {
            server.publish_stamped(&report, arrived)?;
            published += 1;
        }
        if let Some(r) = recorder.as_mut() {
            r.record_step(&tap, &e, &tracker)?;
        }
        host_s.push(arrived.elapsed().as_secs_f64());
    }
    if let Some(r) = recorder.as_mut() {
        r.finish(Some(&tracker))?;
    }
    host_s.sort_by(f64::total_cmp);
    let wall_s = wall0.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(200)); // let the writers drain
    let mut samples = server.take_latency_samples_s();
    server.shutdown();
    for h in handles {
        let _ = h.join();
    }
    samples.sort_by(f64::total_cmp);
    Ok(Row {
        clients: n_clients,
        estimates: published,
        rate_hz: published as f64 / wall_s,
        samples: samples.len(),
        p50_ms: 1e3 * percentile(&samples, 50.0),
        p99_ms: 1e3 * percentile(&samples, 99.0),
        max_ms: 1e3 * samples.last().copied().unwrap_or(f64::NAN),
        bytes_per_client: received.load(Ordering::Relaxed) as f64 / n_clients.max(1) as f64,
        host_p50_ms: 1e3 * percentile(&host_s, 50.0),
        host_p99_ms: 1e3 * percentile(&host_s, 99.0),
    })
}

fn main() {
    let mut clients = vec![1usize, 4, 16, 100];
    let mut duration_s = 3.0;
    let mut json = false;
    let mut record: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--clients" => clients = args.next().unwrap_or_default().split(',').filter_map(|s| s.trim().parse().ok()).collect(),
            "--duration" => duration_s = args.next().and_then(|s| s.parse().ok()).unwrap_or(duration_s),
            "--json" => json = true,
            "--record" => record = args.next(),
            other => {
                eprintln!("bench_latency: unknown argument {other:?} (use --clients 1,4,16 --duration SECONDS --record FILE.mcap --json)");
                std::process::exit(2);
            }
        }
    }
    if !json {
        println!("measurement arrival -> estimate bytes written to the VRPN socket (loopback, tcp:// clients), {duration_s} s per row");
        println!("{:>7} {:>9} {:>9} {:>9} {:>8} {:>8} {:>8} {:>10}", "clients", "estimates", "rate/Hz", "samples", "p50/ms", "p99/ms", "max/ms", "host p99");
    }
    let mut rows = Vec::new();
    for n in clients {
        match run(n, duration_s, record.as_deref()) {
            Ok(r) => {
                if !json {
                    println!("{:>7} {:>9} {:>9.0} {:>9} {:>8.3} {:>8.3} {:>8.3} {:>10.3}", r.clients, r.estimates, r.rate_hz, r.samples, r.p50_ms, r.p99_ms, r.max_ms, r.host_p99_ms);
                }
                rows.push(r);
            }
            Err(e) => {
                eprintln!("bench_latency: {n} clients: {e}");
                std::process::exit(1);
            }
        }
    }
    if json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| {
                serde_json::json!({"clients": r.clients, "estimates": r.estimates, "rate_hz": r.rate_hz, "samples": r.samples,
                    "p50_ms": r.p50_ms, "p99_ms": r.p99_ms, "max_ms": r.max_ms, "bytes_per_client": r.bytes_per_client,
                    "host_p50_ms": r.host_p50_ms, "host_p99_ms": r.host_p99_ms})
            })
            .collect();
        println!("{}", serde_json::Value::Array(v));
    }
}
