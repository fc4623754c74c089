//! The viewer's server on 127.0.0.1: HTTP answers (pages, 404, bad requests), the WebSocket
//! handshake and framing against a scripted client, pings, closes, clients leaving mid-stream,
//! slow clients dropped, and the live feed of a served simulation.

use std::io::{Read, Write};
use std::net::{Ipv4Addr, TcpStream};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hiball::server::ws::{self, Opcode};
use hiball::server::{FeedConfig, ViewerFeed, WebConfig, WebServer};

fn server_with_log(config: WebConfig) -> (WebServer, Arc<Mutex<Vec<String>>>) {
    let log = Arc::new(Mutex::new(Vec::new()));
    let sink = log.clone();
    let config = WebConfig { log: Arc::new(move |l: &str| sink.lock().unwrap().push(l.to_string())), ..config };
    (WebServer::bind_with(Ipv4Addr::LOCALHOST, 0, config).unwrap(), log)
}

/// Send `request` bytes and read the whole response (the server closes after it).
fn http(port: u16, request: &[u8]) -> String {
    let mut s = TcpStream::connect((Ipv4Addr::LOCALHOST, port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(request).unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    String::from_utf8_lossy(&out).into_owned()
}

fn get(port: u16, path: &str) -> String {
    http(port, format!("GET {path} HTTP/1.1\r\nHost: localhost\r\n\r\n").as_bytes())
}

#[test]
fn pages_404s_and_bad_requests() {
    let (web, _) = server_with_log(WebConfig::default());
    let p = web.port();
    let page = get(p, "/");
    assert!(page.starts_with("HTTP/1.1 200 OK\r\n"), "{page}");
    assert!(page.contains("Content-Type: text/html") && page.contains("<canvas id=\"scene\""));
    let js = get(p, "/viewer.js?v=1");
    assert!(js.starts_with("HTTP/1.1 200") && js.contains("window.hiballState"));
    // The body length matches Content-Length.
    let (head, body) = js.split_once("\r\n\r\n").unwrap();
    let len: usize = head.lines().find_map(|l| l.strip_prefix("Content-Length: ")).unwrap().parse().unwrap();
    assert_eq!(body.len(), len);
    assert!(get(p, "/viewer.css").starts_with("HTTP/1.1 200"));
    let missing = get(p, "/secret.txt");
    assert!(missing.starts_with("HTTP/1.1 404 Not Found\r\n") && missing.contains("/secret.txt"), "{missing}");
    assert!(get(p, "/../Cargo.toml").starts_with("HTTP/1.1 404"));
    let head = http(p, b"HEAD / HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 200") && head.ends_with("\r\n\r\n"), "HEAD has no body: {head}");
    assert!(http(p, b"POST / HTTP/1.1\r\nHost: x\r\n\r\n").starts_with("HTTP/1.1 405"));
    assert!(http(p, b"GARBAGE\r\n\r\n").starts_with("HTTP/1.1 400"));
    assert!(http(p, b"GET / HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 400"), "no Host");
    assert!(http(p, b"GET / HTTP/3\r\nHost: x\r\n\r\n").starts_with("HTTP/1.1 505"));
    let big = format!("GET / HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n", "b".repeat(10_000));
    assert!(http(p, big.as_bytes()).starts_with("HTTP/1.1 431"));
    // /ws without the upgrade headers: 426 with the version we speak.
    let plain = get(p, "/ws");
    assert!(plain.starts_with("HTTP/1.1 426") && plain.contains("Sec-WebSocket-Version: 13"), "{plain}");
    // Binary junk, and a connection that says nothing and leaves: the server carries on.
    let _ = http(p, &[0xff, 0x00, 0x13, 0x37, b'\r', b'\n', b'\r', b'\n']);
    drop(TcpStream::connect((Ipv4Addr::LOCALHOST, p)).unwrap());
    assert!(get(p, "/").starts_with("HTTP/1.1 200"));
    let s = web.stats();
    assert!(s.http_requests >= 14 && s.http_errors >= 9, "{s:?}");
}

/// A scripted WebSocket client: the RFC 6455 example key, masked frames.
struct Client {
    stream: TcpStream,
    buf: Vec<u8>,
}

impl Client {
    fn connect(port: u16) -> Client {
        let mut stream = TcpStream::connect((Ipv4Addr::LOCALHOST, port)).unwrap();
        stream.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
        stream
            .write_all(b"GET /ws HTTP/1.1\r\nHost: localhost\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
            .unwrap();
        let mut c = Client { stream, buf: Vec::new() };
        let deadline = Instant::now() + Duration::from_secs(10);
        let end = loop {
            if let Some(p) = c.buf.windows(4).position(|w| w == b"\r\n\r\n") {
                break p + 4;
            }
            assert!(Instant::now() < deadline, "no handshake response");
            c.fill();
        };
        let head = String::from_utf8(c.buf[..end].to_vec()).unwrap();
        assert!(head.starts_with("HTTP/1.1 101 Switching Protocols\r\n"), "{head}");
        // RFC 6455 §1.3: the accept value for this key.
        assert!(head.contains("Sec-WebSocket-Accept: s3pPLMBiTxaQ9kYGzzhZRbK+xOo=\r\n"), "{head}");
        c.buf.drain(..end);
        c
    }
    /// Read what has arrived; false at end of stream.
    fn fill(&mut self) -> bool {
        let mut chunk = [0u8; 65536];
        match self.stream.read(&mut chunk) {
            Ok(0) => false,
            Ok(n) => {
                self.buf.extend_from_slice(&chunk[..n]);
                true
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => true,
            Err(_) => false,
        }
    }
    /// The next frame from the server (unmasked, as servers must send), within 10 s.
    fn frame(&mut self) -> Option<ws::Frame> {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some((f, used)) = ws::decode_frame(&self.buf, false, 1 << 24).unwrap() {
                self.buf.drain(..used);
                return Some(f);
            }
            if !self.fill() || Instant::now() > deadline {
                return None;
            }
        }
    }
    fn text(&mut self) -> String {
        let f = self.frame().expect("a frame");
        assert_eq!(f.opcode, Opcode::Text);
        String::from_utf8(f.payload).unwrap()
    }
    fn send(&mut self, op: Opcode, payload: &[u8]) {
        let mut out = Vec::new();
        ws::encode_frame(&mut out, op, payload, Some([0x37, 0xfa, 0x21, 0x3d]));
        self.stream.write_all(&out).unwrap();
    }
}

fn wait_for(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(10);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn websocket_greeting_broadcast_ping_and_close() {
    let (web, log) = server_with_log(WebConfig::default());
    web.set_greeting(vec!["{\"type\":\"hello\"}".into(), "second".into()]);
    let mut c = Client::connect(web.port());
    assert_eq!(c.text(), "{\"type\":\"hello\"}");
    assert_eq!(c.text(), "second");
    wait_for("the client to register", || web.stats().ws_clients == 1);
    // A long message (16-bit length form) and a short one, in order.
    let long = "x".repeat(1000);
    web.broadcast(long.as_str().into());
    web.broadcast("short".into());
    assert_eq!(c.text(), long);
    assert_eq!(c.text(), "short");
    // Ping: a pong with the same payload.
    c.send(Opcode::Ping, b"Hello");
    let f = c.frame().unwrap();
    assert_eq!((f.opcode, f.payload.as_slice()), (Opcode::Pong, &b"Hello"[..]));
    // A fragmented text message from the client is accepted (and ignored).
    let mut frag = Vec::new();
    frag.extend_from_slice(&[0x01, 0x83, 1, 2, 3, 4]);
    frag.extend(b"Hel".iter().enumerate().map(|(i, b)| b ^ [1, 2, 3, 4][i % 4]));
    frag.extend_from_slice(&[0x80, 0x82, 1, 2, 3, 4]);
    frag.extend(b"lo".iter().enumerate().map(|(i, b)| b ^ [1, 2, 3, 4][i % 4]));
    c.stream.write_all(&frag).unwrap();
    web.broadcast("after".into());
    assert_eq!(c.text(), "after");
    // Close: echoed with the client's code, then the server closes the connection.
    c.send(Opcode::Close, &ws::close_payload(1000, "bye"));
    let f = c.frame().unwrap();
    assert_eq!(f.opcode, Opcode::Close);
    assert_eq!(ws::parse_close(&f.payload).unwrap(), Some(1000));
    assert!(c.frame().is_none(), "connection closed after the close frame");
    wait_for("the client to leave", || web.stats().ws_clients == 0);
    let s = web.stats();
    assert_eq!((s.ws_clients_total, s.ws_clients_dropped), (1, 0), "{s:?}");
    assert!(log.lock().unwrap().is_empty(), "{:?}", log.lock().unwrap());
}

#[test]
fn protocol_violations_are_closed_with_their_code_and_logged_once() {
    let (web, log) = server_with_log(WebConfig::default());
    // An unmasked frame from a client: 1002.
    let mut c = Client::connect(web.port());
    let mut out = Vec::new();
    ws::encode_frame(&mut out, Opcode::Text, b"Hello", None);
    c.stream.write_all(&out).unwrap();
    let f = c.frame().unwrap();
    assert_eq!(f.opcode, Opcode::Close);
    assert_eq!(u16::from_be_bytes([f.payload[0], f.payload[1]]), ws::close_code::PROTOCOL_ERROR);
    assert!(c.frame().is_none());
    // A message over the limit: 1009.
    let mut c = Client::connect(web.port());
    let mut out = Vec::new();
    ws::encode_header(&mut out, Opcode::Binary, 1 << 20, Some([1, 2, 3, 4]));
    c.stream.write_all(&out).unwrap();
    let f = c.frame().unwrap();
    assert_eq!(u16::from_be_bytes([f.payload[0], f.payload[1]]), ws::close_code::TOO_BIG);
    wait_for("both to leave", || web.stats().ws_clients == 0);
    let lines = log.lock().unwrap().clone();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(lines[0].contains("unmasked") && lines[1].contains("1009"), "{lines:?}");
    assert_eq!(web.stats().ws_clients_dropped, 2);
}

#[test]
fn clients_leaving_mid_stream_and_slow_clients() {
    let (web, log) = server_with_log(WebConfig { queue_capacity: 32, stall_timeout_s: 1.0, ..WebConfig::default() });
    let mut steady = Client::connect(web.port());
    // Clients that connect, read a little and vanish without a close frame, while messages
    // stream out.
    let payload: Arc<str> = "p".repeat(200).into();
    for _ in 0..5 {
        let mut leaver = Client::connect(web.port());
        wait_for("the leaver to register", || web.stats().ws_clients == 2);
        web.broadcast(payload.clone());
        assert_eq!(leaver.text().len(), 200);
        web.broadcast(payload.clone());
        drop(leaver);
        for _ in 0..20 {
            web.broadcast(payload.clone());
            std::thread::sleep(Duration::from_millis(1));
        }
        wait_for("the leaver to be gone", || web.stats().ws_clients == 1);
        // The steady client keeps reading everything.
        for _ in 0..22 {
            assert_eq!(steady.text().len(), 200);
        }
    }
    // A client that never reads: its socket buffers fill, then its queue, and it is dropped
    // with one log line, while the steady client (reading on its own thread) is served on.
    let reader = std::thread::spawn(move || {
        let mut n = 0;
        loop {
            let t = steady.text();
            if t == "still here" {
                return n;
            }
            assert_eq!(t.len(), 60_000);
            n += 1;
        }
    });
    let big: Arc<str> = "s".repeat(60_000).into();
    let slow = Client::connect(web.port());
    wait_for("the slow client to register", || web.stats().ws_clients == 2);
    let mut sent = 0;
    while web.stats().ws_clients_dropped == 0 && sent < 2000 {
        web.broadcast(big.clone());
        sent += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    wait_for("the slow client to be dropped", || web.stats().ws_clients_dropped == 1 && web.stats().ws_clients == 1);
    drop(slow);
    web.broadcast("still here".into());
    assert_eq!(reader.join().unwrap(), sent, "the steady client got every message");
    let lines = log.lock().unwrap().clone();
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(lines[0].contains("dropped") && lines[0].contains("not reading"), "{lines:?}");
    let s = web.stats();
    assert_eq!(s.ws_clients_total, 7, "{s:?}");
}

#[test]
fn shutdown_sends_going_away() {
    let (web, _) = server_with_log(WebConfig::default());
    let mut c = Client::connect(web.port());
    wait_for("the client", || web.stats().ws_clients == 1);
    web.shutdown();
    let f = c.frame().unwrap();
    assert_eq!(f.opcode, Opcode::Close);
    assert_eq!(u16::from_be_bytes([f.payload[0], f.payload[1]]), ws::close_code::GOING_AWAY);
}

#[test]
fn served_simulation_feeds_the_viewer() {
    use hiball::ceiling::Ceiling;
    use hiball::motion::{generated_path, Room};
    use hiball::server::{EstimateSink, VrpnServer, VrpnSink};
    use hiball::sim::{session_options, start_for_run, Lab, LabConfig, RunOptions};
    use hiball::tracker::TrackerConfig;

    let (web, _) = server_with_log(WebConfig::default());
    let vrpn = VrpnServer::bind(Ipv4Addr::LOCALHOST, 0).unwrap();
    let ceiling = Ceiling::unc_default();
    let room = Room::centred([2.7, 1.9], [4.4, 3.0], ceiling.height_m());
    let paths = vec![generated_path("stationary", 2.0, 3, &room).unwrap(), generated_path("slow", 2.0, 4, &room).unwrap()];
    let mut lab = Lab::new(ceiling, paths, LabConfig::default()).unwrap();
    let names = vec!["head".to_string(), "hand".to_string()];
    let mut feed = ViewerFeed::new(&web, lab.ceiling(), lab.num_balls(), &names, true, FeedConfig { led_period_s: 0.25, ..FeedConfig::default() }).unwrap();
    let mut c = Client::connect(web.port());
    let hello: serde_json::Value = serde_json::from_str(&c.text()).unwrap();
    assert_eq!(hello["type"], "hello");
    let n_leds = lab.ceiling().len();
    assert_eq!(hello["led_position_m"].as_array().unwrap().len(), 3 * n_leds);
    assert_eq!(hello["led_confidence"].as_array().unwrap().len(), n_leds);
    assert_eq!(hello["balls"][1]["name"], "hand");
    assert!(hello["room"]["max_m"][2].as_f64().unwrap() > 2.0);
    let leds0: serde_json::Value = serde_json::from_str(&c.text()).unwrap();
    assert_eq!((leds0["type"].as_str(), leds0["refined"].as_u64()), (Some("leds"), Some(0)));
    wait_for("the client", || web.stats().ws_clients == 1);

    // From nothing: each ball is acquired (≈ 0.1-0.3 s each, one after the other) before the
    // feed has estimates to show.
    let opts = RunOptions { duration_s: 1.5, ..RunOptions::default() };
    let stop = AtomicBool::new(false);
    let mut messages: Vec<serde_json::Value> = Vec::new();
    let summary = std::thread::scope(|s| {
        let run = s.spawn(|| {
            let mut vrpn_sink = VrpnSink::new(&vrpn);
            let sinks: &mut [&mut dyn EstimateSink] = &mut [&mut vrpn_sink, &mut feed];
            let mut tracker = start_for_run(&lab, TrackerConfig::default(), &opts, None).unwrap();
            let session = session_options(&lab, &opts, true);
            hiball::session::run_scored(&mut lab, &mut tracker, &session, sinks, &stop, &serde_json::Value::Null).unwrap()
        });
        while let Some(f) = c.frame() {
            if f.opcode != Opcode::Text {
                break;
            }
            let m: serde_json::Value = serde_json::from_slice(&f.payload).unwrap();
            let end = m["type"] == "end";
            messages.push(m);
            if end {
                break;
            }
        }
        run.join().unwrap()
    });
    assert_eq!(messages.last().unwrap()["steps"].as_u64(), Some(summary.steps));
    let poses: Vec<&serde_json::Value> = messages.iter().filter(|m| m["type"] == "pose").collect();
    // At most the display rate per ball (60 Hz over 1.5 s, two balls), and not far below it once
    // both are tracked (at most 0.6 s of the run spent acquiring).
    assert!((108..=184).contains(&poses.len()), "{} pose messages", poses.len());
    for b in 0..2u64 {
        let mine: Vec<_> = poses.iter().filter(|m| m["ball"].as_u64() == Some(b)).collect();
        let last = mine.last().unwrap();
        // Counters of all estimates: ~1,000 per ball per second once tracked, far more than were sent.
        assert!(last["estimates"].as_u64().unwrap() > 600, "{last}");
        assert_eq!(last["sent"].as_u64().unwrap() as usize, mine.len());
        assert!(last["locked"].as_bool().unwrap());
        // Near the truth (simulation only, labelled) with small noise figures.
        assert!(last["truth"]["label"].as_str().unwrap().contains("simulation"));
        assert!(last["truth"]["error_mm"].as_f64().unwrap() < 5.0, "{last}");
        assert!(last["noise"]["filter_std_mm"].as_f64().unwrap() < 5.0, "{last}");
        // The noise: the 2 Hz high-passed error (simulation) and, for the still ball, the
        // high-passed estimate itself (§6.1.2): millimetres while the filter converges.
        assert!(last["truth"]["noise_mm"].as_f64().unwrap() < 3.0, "{last}");
        if b == 0 {
            assert!(last["noise"]["jitter_mm"].as_f64().unwrap() < 3.0, "{last}");
        }
        let flash = &last["flash"];
        assert!(flash["id"].as_u64().unwrap() < n_leds as u64 && flash["view"].as_u64().unwrap() < 26, "{last}");
        let q: Vec<f64> = last["quat_xyzw"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-5);
    }
    assert!(poses.last().unwrap()["estimates_all"].as_u64().unwrap() <= summary.steps);
    // LED-confidence updates every 0.25 s, autocalibration under way.
    let leds: Vec<_> = messages.iter().filter(|m| m["type"] == "leds").collect();
    assert!((5..=7).contains(&leds.len()), "{} leds messages", leds.len());
    assert_eq!(vrpn.stats().reports_published, summary.published);
}

#[test]
fn a_client_connected_before_the_greeting_gets_it_first() {
    let (web, _) = server_with_log(WebConfig::default());
    let mut c = Client::connect(web.port());
    wait_for("the client", || web.stats().ws_clients == 1);
    web.broadcast("early".into());
    web.set_greeting(vec!["hello".into(), "leds".into()]);
    web.broadcast("late".into());
    // The greeting goes ahead of anything still queued; "early" may already have been sent.
    let mut got = Vec::new();
    while got.last().map(String::as_str) != Some("late") {
        got.push(c.text());
    }
    let got: Vec<&str> = got.iter().map(String::as_str).collect();
    assert!(got == ["early", "hello", "leds", "late"] || got == ["hello", "leds", "early", "late"], "{got:?}");
    // Set again: not sent again to a greeted client.
    web.set_greeting(vec!["hello2".into()]);
    web.broadcast("last".into());
    assert_eq!(c.text(), "last");
    // A new client gets the new greeting.
    let mut d = Client::connect(web.port());
    assert_eq!(d.text(), "hello2");
}

#[test]
fn slow_requests_time_out_and_connections_are_bounded() {
    let (web, _) = server_with_log(WebConfig { max_connections: 2, request_timeout_s: 0.3, ..WebConfig::default() });
    let p = web.port();
    // Half a request head, then nothing: 408 after the timeout.
    let mut half = TcpStream::connect((Ipv4Addr::LOCALHOST, p)).unwrap();
    half.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n").unwrap();
    // Two connections held open: a third is refused with 503 at once.
    let _a = TcpStream::connect((Ipv4Addr::LOCALHOST, p)).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let third = get(p, "/");
    assert!(third.starts_with("HTTP/1.1 503"), "{third}");
    half.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut out = String::new();
    half.read_to_string(&mut out).unwrap();
    assert!(out.starts_with("HTTP/1.1 408"), "{out}");
    // Once they are gone, pages are served again.
    drop(_a);
    wait_for("a free slot", || get(p, "/").starts_with("HTTP/1.1 200"));
}
