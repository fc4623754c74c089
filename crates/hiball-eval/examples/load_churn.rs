//! Load and churn on the real-time server: the tracker runs on the simulated lab paced to the
//! wall clock (as in `bench_latency`), publishing on a VRPN server read by one steady client,
//! first unloaded, then for the same time while a separate load process (this program again,
//! so that its threads and memory are not counted as the server's) makes 100 VRPN clients
//! connect and leave at random, holds 100 idle TCP connections (re-opening those the server
//! closes), and sends garbage on TCP and junk and call-back-flood datagrams on UDP. Every
//! wall-clock window it prints the estimate rate, the tracking loop's lag behind the wall clock (p99),
//! the latency from a measurement's arrival to its bytes on the clients' sockets (p99), the
//! server process's threads and resident memory. Loopback only; every loop ends by itself.
//!
//! ```sh
//! cargo run --release -p hiball-eval --example load_churn -- [--duration 600] [--window 10] [--workers N]
//! ```

use std::io::{Read, Write};
use std::net::{Ipv4Addr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hiball::ceiling::Ceiling;
use hiball::device::Hardware;
use hiball::motion::{generated_path, Room};
use hiball::record::Tap;
use hiball::server::{tracker_report, wire, VrpnConfig, VrpnServer};
use hiball_eval::realtime::{percentile, Paced};
use hiball::sim::{start_tracker, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;
use rand::{Rng, SeedableRng};

/// Threads and resident memory (MiB) of this process.
fn proc_status() -> (u64, f64) {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| s.lines().find_map(|l| l.strip_prefix(name)).and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok()).unwrap_or(0);
    (field("Threads:"), field("VmRSS:") as f64 / 1024.0)
}

/// A `tcp://` client: cookies, then read until `stop` or the end of the stream.
fn reader(port: u16, stop: Arc<AtomicBool>, until: Instant) {
    let Ok(mut s) = TcpStream::connect((Ipv4Addr::LOCALHOST, port)) else { return };
    let _ = s.set_read_timeout(Some(Duration::from_millis(100)));
    let mut cookie = [0u8; wire::COOKIE_LEN];
    if s.read_exact(&mut cookie).is_err() || s.write_all(&cookie).is_err() {
        return;
    }
    let mut buf = vec![0u8; 1 << 16];
    while !stop.load(Ordering::Relaxed) && Instant::now() < until {
        match s.read(&mut buf) {
            Ok(0) => return,
            Ok(_) => {}
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => return,
        }
    }
}

/// Percentiles of a whole run's samples in fixed memory (so that the run's resident memory is
/// the server's, not this program's samples): log-spaced bins 1 % wide from 1 µs to 1000 s; a
/// percentile is its bin's upper edge, so within 1 % above the exact one.
struct Hist {
    bins: Vec<u64>,
    n: u64,
}

impl Hist {
    const LO_S: f64 = 1e-6;
    const RATIO: f64 = 1.01;
    fn new() -> Self {
        let n_bins = ((1e3 / Self::LO_S).ln() / Self::RATIO.ln()).ceil() as usize + 2;
        Hist { bins: vec![0; n_bins], n: 0 }
    }
    fn add(&mut self, x_s: f64) {
        let i = if x_s <= Self::LO_S { 0 } else { ((x_s / Self::LO_S).ln() / Self::RATIO.ln()).floor() as usize + 1 };
        let last = self.bins.len() - 1;
        self.bins[i.min(last)] += 1;
        self.n += 1;
    }
    fn extend(&mut self, xs: &[f64]) {
        for &x in xs {
            self.add(x);
        }
    }
    fn percentile(&self, p: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let rank = ((p / 100.0) * self.n as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for (i, &b) in self.bins.iter().enumerate() {
            seen += b;
            if seen >= rank {
                return Self::LO_S * Self::RATIO.powi(i as i32);
            }
        }
        f64::INFINITY
    }
}

#[derive(Default)]
struct Window {
    estimates: u64,
    lag_s: Vec<f64>,
}

/// Serve for `duration_s`, printing a line per window; returns the whole run's figures.
fn serve(duration_s: f64, window_s: f64, workers: Option<usize>, load: bool, label: &str) -> hiball::Result<(f64, f64, f64, u64, f64, f64)> {
    let d = VrpnConfig::default();
    let config = VrpnConfig { measure_latency: true, log: Arc::new(|_| {}), worker_threads: workers.unwrap_or(d.worker_threads), ..d };
    let server = VrpnServer::bind_with(Ipv4Addr::LOCALHOST, 0, config)?;
    let stop = Arc::new(AtomicBool::new(false));
    let end = Instant::now() + Duration::from_secs_f64(duration_s + 30.0);
    let steady = {
        let (p, s) = (server.port(), stop.clone());
        std::thread::spawn(move || reader(p, s, end))
    };
    let mut child = if load {
        let exe = std::env::current_exe().map_err(|e| hiball::Error::io("load_churn", e))?;
        Some(
            std::process::Command::new(exe)
                .args(["--load", &server.port().to_string(), "--duration", &duration_s.to_string()])
                .spawn()
                .map_err(|e| hiball::Error::io("load process", e))?,
        )
    } else {
        None
    };
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("walk", duration_s + 1.0, 7, &room)?;
    let mut lab = Lab::new(ceiling, vec![path], LabConfig::default())?;
    let opts = RunOptions { duration_s, ..RunOptions::default() };
    let mut tracker = start_tracker(&lab, TrackerConfig::default(), &opts)?;
    let t0_s = lab.now_s();
    let wall0 = Instant::now();
    let mut w = Window::default();
    let mut all_lag = Hist::new();
    let mut all_latency = Hist::new();
    let mut total = 0u64;
    let mut next_window = window_s;
    let (mut max_threads, mut rss) = (0u64, Vec::new());
    println!("{label}: {:>6} {:>10} {:>12} {:>14} {:>8} {:>9}", "t/s", "est/s", "lag p99/ms", "socket p99/ms", "threads", "RSS/MiB");
    while lab.now_s() < t0_s + duration_s {
        let mut paced = Paced { lab: &mut lab, wall0, t0_s };
        let mut tap = Tap::new(&mut paced);
        let e = tracker.step(&mut tap)?;
        let Some(&(_, arrived, _)) = tap.last() else { continue };
        let due = wall0 + Duration::from_secs_f64((lab.now_s() - t0_s).max(0.0));
        w.lag_s.push(Instant::now().saturating_duration_since(due).as_secs_f64());
        let _ = arrived;
        if let (true, Some(report)) = (e.locked, tracker_report(&e, &tracker, 1.8e9 + e.t_s)) {
            server.publish_stamped(&report, arrived)?;
            w.estimates += 1;
        }
        // Windows of wall-clock time: the rate is estimates per wall second (a loop that falls
        // behind makes fewer), the lag how far the loop is behind the wall clock.
        let t = wall0.elapsed().as_secs_f64();
        if t >= next_window {
            let mut lat = server.take_latency_samples_s();
            lat.sort_by(f64::total_cmp);
            w.lag_s.sort_by(f64::total_cmp);
            let (threads, mem) = proc_status();
            max_threads = max_threads.max(threads);
            rss.push(mem);
            println!(
                "{label}: {:>6.0} {:>10.0} {:>12.3} {:>14.3} {:>8} {:>9.1}",
                t,
                w.estimates as f64 / (t - (next_window - window_s)),
                1e3 * percentile(&w.lag_s, 99.0),
                1e3 * percentile(&lat, 99.0),
                threads,
                mem
            );
            total += w.estimates;
            all_lag.extend(&w.lag_s);
            all_latency.extend(&lat);
            w = Window::default();
            next_window += window_s;
        }
    }
    total += w.estimates;
    all_lag.extend(&w.lag_s);
    let wall_s = wall0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    if let Some(c) = child.as_mut() {
        let _ = c.wait();
    }
    let stats = server.stats();
    server.shutdown();
    let _ = steady.join();
    eprintln!("{label}: server counters {stats:?}");
    let rss_first = rss.first().copied().unwrap_or(f64::NAN);
    let rss_last = rss.last().copied().unwrap_or(f64::NAN);
    Ok((total as f64 / wall_s, 1e3 * all_lag.percentile(99.0), 1e3 * all_latency.percentile(99.0), max_threads, rss_first, rss_last))
}

/// The load process: churning clients, idle connections, garbage; stops after `duration_s`.
fn load(port: u16, duration_s: f64) {
    let until = Instant::now() + Duration::from_secs_f64(duration_s);
    let stop = Arc::new(AtomicBool::new(false));
    let mut handles = Vec::new();
    let sessions = Arc::new(AtomicU64::new(0));
    // 100 clients that connect, read for a random while, leave, and come back.
    for i in 0..100u64 {
        let (stop, sessions) = (stop.clone(), sessions.clone());
        handles.push(std::thread::spawn(move || {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(i);
            while Instant::now() < until {
                let stay = Instant::now() + Duration::from_secs_f64(rng.gen_range(0.2..3.0));
                reader(port, stop.clone(), stay.min(until));
                sessions.fetch_add(1, Ordering::Relaxed);
                std::thread::sleep(Duration::from_secs_f64(rng.gen_range(0.0..1.0)));
            }
        }));
    }
    // 100 idle connections, re-opened when the server closes them.
    handles.push(std::thread::spawn(move || {
        let mut idle: Vec<Option<TcpStream>> = (0..100).map(|_| None).collect();
        let mut scratch = [0u8; 4096];
        while Instant::now() < until {
            for slot in idle.iter_mut() {
                let alive = match slot {
                    Some(s) => match s.read(&mut scratch) {
                        Ok(0) => false,
                        Ok(_) => true,
                        Err(e) => e.kind() == std::io::ErrorKind::WouldBlock,
                    },
                    None => false,
                };
                if !alive {
                    *slot = TcpStream::connect((Ipv4Addr::LOCALHOST, port)).ok();
                    if let Some(s) = slot {
                        let _ = s.set_nonblocking(true);
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }));
    // Garbage on TCP (20 a second), junk and call-back floods on UDP (200 a second).
    handles.push(std::thread::spawn(move || {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
        let udp = UdpSocket::bind("127.0.0.1:0").unwrap();
        let closed = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let mut k = 0u64;
        while Instant::now() < until {
            k += 1;
            let junk: Vec<u8> = (0..rng.gen_range(1..200)).map(|_| rng.gen()).collect();
            let _ = udp.send_to(&junk, ("127.0.0.1", port));
            let _ = udp.send_to(&wire::encode_connection_request(Ipv4Addr::new(127, 0, 0, 2), closed), ("127.0.0.1", port));
            if k % 10 == 0 {
                if let Ok(mut s) = TcpStream::connect((Ipv4Addr::LOCALHOST, port)) {
                    let _ = s.write_all(&junk);
                }
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }));
    for h in handles {
        let _ = h.join();
    }
    eprintln!("load: {} client sessions", sessions.load(Ordering::Relaxed));
}

fn main() {
    let mut duration_s = 600.0;
    let mut window_s = 10.0;
    let mut load_port: Option<u16> = None;
    let mut workers: Option<usize> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().and_then(|v| v.parse::<f64>().ok()).filter(|v| *v > 0.0);
        match a.as_str() {
            "--duration" => duration_s = value().unwrap_or(duration_s),
            "--window" => window_s = value().unwrap_or(window_s),
            "--load" => load_port = value().map(|p| p as u16),
            // The VRPN server's runtime threads (default: the server's own default).
            "--workers" => workers = value().map(|n| n as usize),
            other => {
                eprintln!("load_churn: unknown argument {other:?} (use --duration SECONDS --window SECONDS --workers N)");
                std::process::exit(2);
            }
        }
    }
    if let Some(port) = load_port {
        load(port, duration_s);
        return;
    }
    let mut rows = Vec::new();
    for (load, label) in [(false, "unloaded"), (true, "loaded")] {
        match serve(duration_s, window_s, workers, load, label) {
            Ok(r) => rows.push((label, r)),
            Err(e) => {
                eprintln!("load_churn: {e}");
                std::process::exit(1);
            }
        }
    }
    println!("\n{:>9} {:>10} {:>12} {:>14} {:>12} {:>16}", "run", "est/s", "lag p99/ms", "socket p99/ms", "max threads", "RSS first→last");
    for (label, (rate, lag, lat, threads, r0, r1)) in &rows {
        println!("{label:>9} {rate:>10.0} {lag:>12.3} {lat:>14.3} {threads:>12} {r0:>8.1}→{r1:.1} MiB");
    }
    let (u, l) = (rows[0].1 .0, rows[1].1 .0);
    println!("loaded rate / unloaded rate = {:.3}", l / u);
}
