//! The viewer's server on 127.0.0.1: HTTP answers (pages, 404, bad requests), the WebSocket
//! feed against a stock client (tungstenite), pings, closes, clients leaving mid-stream,
//! slow clients dropped, `Host`/`Origin` checks, bounded connections, and the live feed of a
//! served simulation.

use std::io::{Read, Write};
use std::net::{Ipv4Addr, TcpStream};
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hiball::server::{FeedConfig, ViewerFeed, WebConfig, WebServer};
use tungstenite::client::IntoClientRequest;
use tungstenite::protocol::frame::coding::CloseCode;
use tungstenite::Message;

fn server_with_log(config: WebConfig) -> (WebServer, Arc<Mutex<Vec<String>>>) {
    let log = Arc::new(Mutex::new(Vec::new()));
    let sink = log.clone();
    let config = WebConfig { log: Arc::new(move |l: &str| sink.lock().unwrap().push(l.to_string())), ..config };
    (WebServer::bind_with(Ipv4Addr::LOCALHOST, 0, config).unwrap(), log)
}

/// Send `request` bytes and read the whole response (until the server closes).
fn http(port: u16, request: &[u8]) -> String {
    let mut s = TcpStream::connect((Ipv4Addr::LOCALHOST, port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(request).unwrap();
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    String::from_utf8_lossy(&out).into_owned()
}

fn get(port: u16, path: &str) -> String {
    http(port, format!("GET {path} HTTP/1.1\r\nHost: localhost:{port}\r\nConnection: close\r\n\r\n").as_bytes())
}

fn header<'a>(response: &'a str, name: &str) -> Option<&'a str> {
    let head = response.split("\r\n\r\n").next()?;
    head.lines().find_map(|l| l.split_once(':').filter(|(n, _)| n.eq_ignore_ascii_case(name)).map(|(_, v)| v.trim()))
}

#[test]
fn pages_404s_and_bad_requests() {
    let (web, _) = server_with_log(WebConfig::default());
    let p = web.port();
    let page = get(p, "/");
    assert!(page.starts_with("HTTP/1.1 200 OK\r\n"), "{page}");
    assert!(header(&page, "content-type").unwrap().starts_with("text/html") && page.contains("<canvas id=\"scene\""));
    let js = get(p, "/viewer.js?v=1");
    assert!(js.starts_with("HTTP/1.1 200") && js.contains("window.hiballState"));
    // The body length matches Content-Length.
    let (_, body) = js.split_once("\r\n\r\n").unwrap();
    let len: usize = header(&js, "content-length").unwrap().parse().unwrap();
    assert_eq!(body.len(), len);
    assert!(get(p, "/viewer.css").starts_with("HTTP/1.1 200"));
    let missing = get(p, "/secret.txt");
    assert!(missing.starts_with("HTTP/1.1 404 Not Found\r\n") && missing.contains("/secret.txt"), "{missing}");
    assert!(get(p, "/../Cargo.toml").starts_with("HTTP/1.1 404"));
    let host = format!("Host: 127.0.0.1:{p}\r\nConnection: close");
    let head = http(p, format!("HEAD / HTTP/1.1\r\n{host}\r\n\r\n").as_bytes());
    assert!(head.starts_with("HTTP/1.1 200") && head.ends_with("\r\n\r\n"), "HEAD has no body: {head}");
    assert!(http(p, format!("POST / HTTP/1.1\r\n{host}\r\n\r\n").as_bytes()).starts_with("HTTP/1.1 405"));
    assert!(http(p, b"GARBAGE\r\n\r\n").starts_with("HTTP/1.1 400"));
    assert!(http(p, b"GET / HTTP/1.1\r\nConnection: close\r\n\r\n").starts_with("HTTP/1.1 403"), "no Host");
    let big = format!("GET / HTTP/1.1\r\n{host}\r\nX-Big: {}\r\n\r\n", "b".repeat(40_000));
    assert!(!http(p, big.as_bytes()).starts_with("HTTP/1.1 200"), "a huge head is refused");
    // /ws without the upgrade headers: refused (a 4xx).
    let plain = get(p, "/ws");
    assert!(plain.starts_with("HTTP/1.1 4"), "{plain}");
    // Binary junk, and a connection that says nothing and leaves: the server carries on.
    let _ = http(p, &[0xff, 0x00, 0x13, 0x37, b'\r', b'\n', b'\r', b'\n']);
    drop(TcpStream::connect((Ipv4Addr::LOCALHOST, p)).unwrap());
    assert!(get(p, "/").starts_with("HTTP/1.1 200"));
    let s = web.stats();
    assert!(s.http_requests >= 10 && s.http_errors >= 5, "{s:?}");
}

/// A WebSocket client (tungstenite) on the feed.
struct Client {
    ws: tungstenite::WebSocket<TcpStream>,
}

fn ws_connect(port: u16, host: Option<&str>, origin: Option<&str>) -> Result<Client, tungstenite::Error> {
    let mut req = format!("ws://127.0.0.1:{port}/ws").into_client_request()?;
    if let Some(h) = host {
        req.headers_mut().insert("Host", h.parse().unwrap());
    }
    if let Some(o) = origin {
        req.headers_mut().insert("Origin", o.parse().unwrap());
    }
    let stream = TcpStream::connect((Ipv4Addr::LOCALHOST, port)).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    match tungstenite::client(req, stream) {
        Ok((ws, _)) => Ok(Client { ws }),
        Err(tungstenite::HandshakeError::Failure(e)) => Err(e),
        Err(tungstenite::HandshakeError::Interrupted(_)) => panic!("blocking handshake interrupted"),
    }
}

impl Client {
    fn connect(port: u16) -> Client {
        ws_connect(port, None, None).unwrap()
    }
    /// The next message from the server, `None` once closed.
    fn message(&mut self) -> Option<Message> {
        self.ws.read().ok()
    }
    fn text(&mut self) -> String {
        match self.message() {
            Some(Message::Text(t)) => t.to_string(),
            other => panic!("expected a text message, got {other:?}"),
        }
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
    // A long message and a short one, in order.
    let long = "x".repeat(100_000);
    web.broadcast(long.as_str().into());
    web.broadcast("short".into());
    assert_eq!(c.text(), long);
    assert_eq!(c.text(), "short");
    // Ping: a pong with the same payload.
    c.ws.send(Message::Ping(b"Hello".to_vec().into())).unwrap();
    match c.message() {
        Some(Message::Pong(p)) => assert_eq!(&p[..], b"Hello"),
        other => panic!("expected a pong, got {other:?}"),
    }
    // A text message from the client is accepted (and ignored).
    c.ws.send(Message::Text("Hello".into())).unwrap();
    web.broadcast("after".into());
    assert_eq!(c.text(), "after");
    // Close: echoed, then the server closes the connection.
    c.ws.close(Some(tungstenite::protocol::CloseFrame { code: CloseCode::Normal, reason: "bye".into() })).unwrap();
    let mut echoed = false;
    loop {
        match c.ws.read() {
            Ok(Message::Close(f)) => echoed = f.is_some_and(|f| f.code == CloseCode::Normal),
            Ok(_) => {}
            Err(_) => break,
        }
    }
    assert!(echoed, "the close is echoed with the client's code");
    wait_for("the client to leave", || web.stats().ws_clients == 0);
    let s = web.stats();
    assert_eq!((s.ws_clients_total, s.ws_clients_dropped), (1, 0), "{s:?}");
    assert!(log.lock().unwrap().is_empty(), "{:?}", log.lock().unwrap());
}

#[test]
fn protocol_violations_drop_the_client_and_are_logged_once() {
    let (web, log) = server_with_log(WebConfig::default());
    // An unmasked frame from a client (raw bytes after the handshake).
    let c = Client::connect(web.port());
    let mut raw = c.ws.into_inner();
    raw.write_all(&[0x81, 0x05, b'H', b'e', b'l', b'l', b'o']).unwrap();
    let mut rest = Vec::new();
    let _ = raw.read_to_end(&mut rest);
    // A message over the limit.
    let mut c = Client::connect(web.port());
    let _ = c.ws.send(Message::Binary(vec![7u8; 1 << 20].into()));
    while c.message().is_some() {}
    wait_for("both to leave", || web.stats().ws_clients == 0);
    wait_for("both drops", || web.stats().ws_clients_dropped == 2);
    let lines = log.lock().unwrap().clone();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(lines.iter().all(|l| l.contains("dropped") && l.contains("protocol error")), "{lines:?}");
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
    match c.message() {
        Some(Message::Close(Some(f))) => assert_eq!(f.code, CloseCode::Away),
        other => panic!("expected a close frame, got {other:?}"),
    }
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
        while let Some(Message::Text(t)) = c.message() {
            let m: serde_json::Value = serde_json::from_str(&t).unwrap();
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
fn slow_requests_time_out_and_requests_are_bounded() {
    let (web, _) = server_with_log(WebConfig { max_connections: 1, request_timeout_s: 0.3, ..WebConfig::default() });
    let p = web.port();
    // Half a request head, then nothing: closed after the timeout.
    let mut half = TcpStream::connect((Ipv4Addr::LOCALHOST, p)).unwrap();
    half.write_all(format!("GET / HTTP/1.1\r\nHost: localhost:{p}\r\n").as_bytes()).unwrap();
    half.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let t = Instant::now();
    let mut out = String::new();
    let _ = half.read_to_string(&mut out);
    assert!(t.elapsed() < Duration::from_secs(5) && !out.contains(" 200 "), "{out}");
    // One WebSocket session held: a page request beyond max_connections gets 503.
    let _c = Client::connect(p);
    wait_for("the client", || web.stats().ws_clients == 1);
    let busy = get(p, "/");
    assert!(busy.starts_with("HTTP/1.1 503"), "{busy}");
    drop(_c);
    wait_for("a free slot", || get(p, "/").starts_with("HTTP/1.1 200"));
}

/// Cross-site WebSocket hijacking and DNS rebinding: a page of another site must not read the
/// feed. Same-origin pages and clients without an Origin (not browsers) are served.
#[test]
fn the_viewer_refuses_a_foreign_origin_or_host() {
    let (web, log) = server_with_log(WebConfig { allowed_origins: vec!["http://dash.lab:3000".into()], ..WebConfig::default() });
    let p = web.port();
    let refused = |r: Result<Client, tungstenite::Error>| match r {
        Err(tungstenite::Error::Http(resp)) => resp.status().as_u16() == 403,
        _ => false,
    };
    assert!(refused(ws_connect(p, None, Some("http://evil.example"))), "foreign Origin");
    assert!(refused(ws_connect(p, Some(&format!("evil.example:{p}")), Some(&format!("http://evil.example:{p}")))), "rebound Host");
    assert!(refused(ws_connect(p, Some(&format!("evil.example:{p}")), None)), "rebound Host, no Origin");
    assert!(ws_connect(p, None, None).is_ok(), "no Origin: not a browser");
    assert!(ws_connect(p, None, Some(&format!("http://127.0.0.1:{p}"))).is_ok(), "same origin");
    assert!(ws_connect(p, Some(&format!("localhost:{p}")), Some(&format!("http://localhost:{p}"))).is_ok(), "same origin by name");
    assert!(ws_connect(p, None, Some("http://dash.lab:3000")).is_ok(), "an allowed origin");
    let page = http(p, format!("GET / HTTP/1.1\r\nHost: evil.example:{p}\r\nConnection: close\r\n\r\n").as_bytes());
    assert!(page.starts_with("HTTP/1.1 403"), "{page}");
    assert!(web.stats().refused_origin >= 4);
    let lines = log.lock().unwrap().clone();
    assert!(lines.iter().any(|l| l.contains("403") && l.contains("evil.example")), "{lines:?}");
    assert!(lines.len() <= 2, "coalesced: {lines:?}");
}

/// Connections that send one byte and stall must not fill the server and lock viewers out.
#[test]
fn one_byte_connections_cannot_lock_out_viewers() {
    let (web, _) = server_with_log(WebConfig::default());
    let p = web.port();
    let mut stalled = Vec::new();
    for _ in 0..200 {
        let mut s = TcpStream::connect((Ipv4Addr::LOCALHOST, p)).unwrap();
        s.write_all(b"G").unwrap();
        stalled.push(s);
    }
    std::thread::sleep(Duration::from_millis(100));
    let t = Instant::now();
    let page = get(p, "/");
    assert!(page.starts_with("HTTP/1.1 200"), "{page}");
    let mut c = Client::connect(p);
    wait_for("the client", || web.stats().ws_clients == 1);
    web.broadcast("served".into());
    assert_eq!(c.text(), "served");
    assert!(t.elapsed() < Duration::from_secs(2), "served in {:?}", t.elapsed());
    assert!(web.stats().pending_closed >= 150, "{:?}", web.stats());
}
