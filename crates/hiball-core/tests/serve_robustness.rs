//! Robustness of the real-time server under a served run of a few thousand
//! estimates: clients connecting and leaving at random (both connection modes), clients that
//! stop reading, half cookies, random garbage on TCP and UDP. Tracking must go on exactly as
//! without them (the same estimates), every client queue must stay within its bound, and every
//! client must end in exactly one log line (`disconnected` or `dropped: why`), every bad UDP
//! datagram source in one line overall. (`tests/vrpn.rs` covers each fault alone.)

use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hiball::ceiling::Ceiling;
use hiball::motion::{generated_path, Room};
use hiball::server::{serve, wire, VrpnConfig, VrpnServer};
use hiball::sim::{run_closed_loop, session_options, start_for_run, Lab, LabConfig, RunOptions};
use hiball::tracker::TrackerConfig;

fn lab() -> Lab {
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let path = generated_path("walk", 3.0, 11, &room).unwrap();
    Lab::new(ceiling, vec![path], LabConfig::default()).unwrap()
}

/// What one churn client did, to check the log against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Act {
    /// Exchange cookies, read for a while, close.
    Reader,
    /// Exchange cookies and never read again; closed at the end.
    Stuck,
    /// Half a cookie, then close.
    HalfCookieClose,
    /// Half a cookie, then silence until the handshake timeout drops it.
    HalfCookieSilent,
    /// A good cookie, then random bytes.
    Garbage,
    /// A default-mode client: UDP connection request, the server calls back, cookies, close.
    CallBack,
}

fn read_cookie(s: &mut TcpStream) -> bool {
    let mut c = [0u8; wire::COOKIE_LEN];
    s.read_exact(&mut c).is_ok() && c.starts_with(wire::COOKIE_MAJOR_PREFIX)
}

/// Run one churn action; returns the client's address as the server sees it (its TCP peer).
fn act(port: u16, a: Act, rng: &mut ChaCha8Rng, stuck: &mut Vec<TcpStream>, silent: &mut Vec<TcpStream>) -> Option<SocketAddr> {
    let cookie = wire::cookie(0).unwrap();
    let connect = || {
        let s = TcpStream::connect((Ipv4Addr::LOCALHOST, port)).ok()?;
        s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
        Some(s)
    };
    match a {
        Act::Reader => {
            let mut s = connect()?;
            let peer = s.local_addr().ok();
            if read_cookie(&mut s) && s.write_all(&cookie).is_ok() {
                let until = Instant::now() + Duration::from_millis(rng.gen_range(5..120));
                let mut buf = [0u8; 8192];
                while Instant::now() < until && matches!(s.read(&mut buf), Ok(n) if n > 0) {}
            }
            peer
        }
        Act::Stuck => {
            let mut s = connect()?;
            let peer = s.local_addr().ok();
            s.write_all(&cookie).ok()?;
            stuck.push(s);
            peer
        }
        Act::HalfCookieClose | Act::HalfCookieSilent => {
            let mut s = connect()?;
            let peer = s.local_addr().ok();
            let n = rng.gen_range(1..wire::COOKIE_LEN);
            s.write_all(&cookie[..n]).ok()?;
            if a == Act::HalfCookieSilent {
                silent.push(s);
            }
            peer
        }
        Act::Garbage => {
            let mut s = connect()?;
            let peer = s.local_addr().ok();
            s.write_all(&cookie).ok()?;
            let junk: Vec<u8> = (0..rng.gen_range(1..400)).map(|_| rng.gen()).collect();
            let _ = s.write_all(&junk);
            std::thread::sleep(Duration::from_millis(rng.gen_range(0..30)));
            peer
        }
        Act::CallBack => {
            let listener = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).ok()?;
            listener.set_nonblocking(true).ok()?;
            let udp = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).ok()?;
            let request = format!("127.0.0.1 {}\0", listener.local_addr().ok()?.port());
            let deadline = Instant::now() + Duration::from_secs(5);
            let mut s = loop {
                let _ = udp.send_to(request.as_bytes(), (Ipv4Addr::LOCALHOST, port));
                std::thread::sleep(Duration::from_millis(10));
                if let Ok((s, _)) = listener.accept() {
                    break s;
                }
                if Instant::now() > deadline {
                    return None;
                }
            };
            s.set_nonblocking(false).ok()?;
            s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
            let peer = s.local_addr().ok();
            if read_cookie(&mut s) {
                let _ = s.write_all(&cookie);
                let mut buf = [0u8; 4096];
                let _ = s.read(&mut buf);
            }
            peer
        }
    }
}

#[test]
fn random_churn_during_a_served_run_changes_nothing_and_stays_bounded() {
    let duration_s = 1.5;
    let capacity = 32;
    let log: Arc<Mutex<Vec<String>>> = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    let config = VrpnConfig {
        queue_capacity: capacity,
        stall_timeout_s: 0.5,
        handshake_timeout_s: 0.3,
        log: Arc::new(move |s: &str| l.lock().unwrap().push(s.to_string())),
        ..VrpnConfig::default()
    };
    let server = VrpnServer::bind_with(Ipv4Addr::LOCALHOST, 0, config).unwrap();
    let port = server.port();
    // (The served loop starts from the true pose; the reference must too.)
    let opts = RunOptions { duration_s, start_from_truth: true, ..RunOptions::default() };

    // The same run without a server: what the served run must reproduce.
    let (_, reference) = run_closed_loop(&mut lab(), TrackerConfig::default(), &opts).unwrap();

    let running = AtomicBool::new(true);
    let stop = AtomicBool::new(false);
    let mut clients: Vec<(SocketAddr, Act)> = Vec::new();
    let mut udp_junk = 0u64;
    let mut max_queued = 0usize;
    let summary = std::thread::scope(|scope| {
        let run = scope.spawn(|| {
            let mut lab = lab();
            let mut tracker = start_for_run(&lab, TrackerConfig::default(), &opts, None).unwrap();
            let session = session_options(&lab, &opts, true);
            let s = serve(&mut lab, &mut tracker, &session, &server, &stop);
            running.store(false, Ordering::SeqCst);
            s
        });
        // Watch the queues while the churn goes on.
        let watch = scope.spawn(|| {
            let mut max = 0;
            while running.load(Ordering::SeqCst) {
                for c in server.clients() {
                    assert!(c.queued <= capacity, "queue over its bound: {c:?}");
                    max = max.max(c.queued);
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            max
        });
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let mut stuck = Vec::new();
        // Held until the handshake timeout has surely passed for each.
        let mut silent = Vec::new();
        let acts = [Act::Reader, Act::Reader, Act::Stuck, Act::HalfCookieClose, Act::HalfCookieSilent, Act::Garbage, Act::CallBack];
        let junk_udp = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
        while running.load(Ordering::SeqCst) {
            let a = acts[rng.gen_range(0..acts.len())];
            if let Some(peer) = act(port, a, &mut rng, &mut stuck, &mut silent) {
                clients.push((peer, a));
            }
            if rng.gen_bool(0.3) {
                let junk: Vec<u8> = (0..rng.gen_range(1..200)).map(|_| rng.gen_range(b'!'..b'~')).collect();
                junk_udp.send_to(&junk, (Ipv4Addr::LOCALHOST, port)).unwrap();
                udp_junk += 1;
            }
            // Now and then let a stuck client go.
            if !stuck.is_empty() && rng.gen_bool(0.2) {
                let i = rng.gen_range(0..stuck.len());
                stuck.swap_remove(i);
            }
        }
        drop(stuck);
        std::thread::sleep(Duration::from_secs_f64(0.3 + 0.2));
        drop(silent);
        max_queued = watch.join().unwrap();
        run.join().unwrap().unwrap()
    });

    // Tracking went on exactly as without clients.
    assert_eq!(summary.steps as usize, reference.len(), "{summary:?}");
    assert_eq!(summary.published as usize, reference.locked.iter().filter(|l| **l).count());
    assert!(summary.steps > 2500, "a few thousand estimates: {summary:?}");
    assert!(clients.len() > 20, "churn too small: {} clients", clients.len());
    assert!(max_queued <= capacity);

    // Every client leaves; none lingers in the server's tables.
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.stats().clients > 0 {
        assert!(Instant::now() < deadline, "clients left behind: {:?}", server.clients());
        std::thread::sleep(Duration::from_millis(10));
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    while server.stats().bad_requests < udp_junk {
        assert!(Instant::now() < deadline, "bad datagrams not all counted: {:?} of {udp_junk}", server.stats());
        std::thread::sleep(Duration::from_millis(10));
    }
    let stats = server.stats();
    assert_eq!(stats.clients_total as usize, clients.len(), "{stats:?}");
    let lines = log.lock().unwrap().clone();
    eprintln!("{} clients, {} bad datagrams, {:?}, max queued {max_queued}, {} log lines, e.g. {:?}", clients.len(), udp_junk, stats, lines.len(), lines.iter().filter(|l| l.contains("dropped")).take(4).collect::<Vec<_>>());

    // Exactly one line per client, naming it (an address the OS reused for a later client
    // names both: one line each).
    let mut per_peer: BTreeMap<SocketAddr, Vec<&String>> = BTreeMap::new();
    for l in &lines {
        if let Some((peer, _)) = clients.iter().find(|(p, _)| l.contains(&format!("client {p} "))) {
            per_peer.entry(*peer).or_default().push(l);
        }
    }
    let mut uses: BTreeMap<SocketAddr, usize> = BTreeMap::new();
    for (peer, _) in &clients {
        *uses.entry(*peer).or_default() += 1;
    }
    let mut dropped = 0;
    for (peer, a) in &clients {
        let got = per_peer.get(peer).cloned().unwrap_or_default();
        assert_eq!(got.len(), uses[peer], "client {peer} ({a:?}) has {} log lines: {got:?}", got.len());
        if uses[peer] > 1 {
            continue;
        }
        let line = got[0];
        dropped += line.contains("dropped") as u64;
        match a {
            Act::HalfCookieSilent => assert!(line.contains("dropped: no VRPN cookie"), "{a:?}: {line}"),
            Act::Reader | Act::HalfCookieClose | Act::CallBack | Act::Stuck => {
                // A stuck client is let go before its socket fills, or dropped for stalling.
                assert!(line.ends_with("disconnected") || (*a == Act::Stuck && line.contains("stalled")), "{a:?}: {line}")
            }
            Act::Garbage => assert!(line.ends_with("disconnected") || line.contains("dropped: "), "{a:?}: {line}"),
        }
    }
    let reused: usize = uses.values().filter(|n| **n > 1).copied().sum();
    if reused == 0 {
        assert_eq!(stats.clients_dropped, dropped, "{stats:?}");
    }
    // Bad datagrams: one line, however many.
    if udp_junk > 0 {
        assert_eq!(lines.iter().filter(|l| l.contains("ignoring UDP datagram")).count(), 1, "{lines:?}");
    }
    // Nothing else went wrong.
    let other: Vec<_> = lines.iter().filter(|l| !l.contains("client ") && !l.contains("ignoring UDP datagram")).collect();
    assert!(other.is_empty(), "{other:?}");
}

#[test]
fn latency_is_stamped_per_report_and_client_only_when_asked() {
    use hiball::server::TrackerReport;
    let report = |k: u32| TrackerReport {
        sensor: 0,
        t_unix_s: 1.8e9 + k as f64,
        position_m: [1.0, 2.0, 1.5],
        quat_xyzw: [0.0, 0.0, 0.0, 1.0],
        velocity_m_per_s: [0.0; 3],
        angular_velocity_rad_per_s: [0.0; 3],
    };
    for measure_latency in [false, true] {
        let config = VrpnConfig { measure_latency, log: Arc::new(|_| {}), ..VrpnConfig::default() };
        let server = VrpnServer::bind_with(Ipv4Addr::LOCALHOST, 0, config).unwrap();
        let mut readers = Vec::new();
        for _ in 0..2 {
            let mut s = TcpStream::connect((Ipv4Addr::LOCALHOST, server.port())).unwrap();
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            assert!(read_cookie(&mut s));
            s.write_all(&wire::cookie(0).unwrap()).unwrap();
            readers.push(s);
        }
        let deadline = Instant::now() + Duration::from_secs(10);
        while server.clients().iter().filter(|c| c.handshaken).count() < 2 {
            assert!(Instant::now() < deadline);
            std::thread::sleep(Duration::from_millis(5));
        }
        // Arrived 3 ms ago: every sample is at least that.
        let arrived = Instant::now() - Duration::from_millis(3);
        for k in 0..10 {
            server.publish_stamped(&report(k), arrived).unwrap();
        }
        server.publish(&report(99)).unwrap(); // not stamped: no sample
        let deadline = Instant::now() + Duration::from_secs(10);
        while server.clients().iter().any(|c| c.reports_sent < 11) {
            assert!(Instant::now() < deadline, "{:?}", server.clients());
            std::thread::sleep(Duration::from_millis(5));
        }
        let samples = server.take_latency_samples_s();
        if measure_latency {
            assert_eq!(samples.len(), 20, "one per stamped report and client");
            assert!(samples.iter().all(|s| *s >= 0.003 && *s < 10.0), "{samples:?}");
            assert!(server.take_latency_samples_s().is_empty(), "taken once");
        } else {
            assert!(samples.is_empty());
        }
    }
}
