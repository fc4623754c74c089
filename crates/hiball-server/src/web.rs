//! [`WebServer`]: HTTP/1.1 and WebSocket on one port, over std networking. It serves the
//! viewer's compiled-in page ([`super::http::asset`]) and, at `/ws`, a WebSocket feed of text
//! messages that the tracking loop hands to [`WebServer::broadcast`] (the JSON of
//! [`super::feed`]). The transport knows nothing of what the messages say.
//!
//! Threads: one accepts; each connection has one (it reads the request and, for a WebSocket,
//! goes on reading the client's frames: pings, close, anything else ignored) and a WebSocket
//! has a writer too. [`WebServer::broadcast`] only appends a shared message to each client's
//! bounded queue, so the tracking loop never waits on the network; a client whose queue is full
//! is not reading and is dropped, with one log line.

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{Ipv4Addr, Shutdown, SocketAddr, SocketAddrV4, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::http::{self, HttpError};
use super::vrpn::LogFn;
use super::ws::{self, close_code, Opcode};
use hiball_models::{Error, Result};

/// The default HTTP port of the viewer. Chosen: 8080, the customary unprivileged HTTP port.
pub const DEFAULT_HTTP_PORT: u16 = hiball_io::site::ServerOptions::DEFAULT_HTTP_PORT;
/// The path of the WebSocket feed.
pub const WS_PATH: &str = "/ws";

/// How often blocked threads look at the stop flag.
const POLL: Duration = Duration::from_millis(50);
/// Pending control frames (pongs) per client beyond which pings go unanswered. Chosen: a
/// browser pings rarely, if ever; 16 bounds a flood.
const MAX_CONTROL_QUEUE: usize = 16;

/// Settings of a [`WebServer`].
#[derive(Clone)]
pub struct WebConfig {
    /// Messages kept per WebSocket client while its socket is busy; a client with this many
    /// waiting is dropped (it is not reading). Default 512: chosen, because at the viewer's
    /// 60 Hz per ball and four balls that is 2 s of poses, far more than a reading browser ever
    /// lags, and at ~600 B a message only 300 kB per client.
    pub queue_capacity: usize,
    /// A socket write blocked this long drops the client, seconds. Default 5 s: chosen, longer
    /// than any scheduling hiccup, short enough to free the slot.
    pub stall_timeout_s: f64,
    /// The request head must arrive within this, seconds (else 408). Default 5 s: chosen, as
    /// browsers send it at once; it stops idle connections holding a thread.
    pub request_timeout_s: f64,
    /// Connections open at once (HTTP and WebSocket); more get 503. Default 64: chosen, a
    /// handful of viewers and their page loads, with a bound on threads.
    pub max_connections: usize,
    /// Largest message a client may send us, bytes (else close 1009). Default 64 KiB: the
    /// viewer sends nothing but pongs and the close frame.
    pub max_client_message: usize,
    /// Where log lines go. Default: standard error, prefixed `hiball web: `.
    pub log: LogFn,
}

impl Default for WebConfig {
    fn default() -> Self {
        WebConfig {
            queue_capacity: 512,
            stall_timeout_s: 5.0,
            request_timeout_s: 5.0,
            max_connections: 64,
            max_client_message: 64 * 1024,
            log: Arc::new(|line: &str| eprintln!("hiball web: {line}")),
        }
    }
}

impl std::fmt::Debug for WebConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WebConfig")
            .field("queue_capacity", &self.queue_capacity)
            .field("stall_timeout_s", &self.stall_timeout_s)
            .field("request_timeout_s", &self.request_timeout_s)
            .field("max_connections", &self.max_connections)
            .field("max_client_message", &self.max_client_message)
            .finish()
    }
}

/// Counters of a [`WebServer`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WebStats {
    /// HTTP requests answered (pages, errors and WebSocket handshakes).
    pub http_requests: u64,
    /// Of those, answered with a 4xx/5xx status.
    pub http_errors: u64,
    /// WebSocket clients connected now.
    pub ws_clients: usize,
    /// WebSocket clients that ever connected.
    pub ws_clients_total: u64,
    /// WebSocket clients dropped: not reading (queue full, stalled write) or breaking the
    /// protocol.
    pub ws_clients_dropped: u64,
    /// Messages passed to [`WebServer::broadcast`].
    pub messages_broadcast: u64,
    /// Messages written to clients, summed over clients.
    pub messages_sent: u64,
}

struct WsQueue {
    messages: VecDeque<Arc<str>>,
    control: VecDeque<(Opcode, Vec<u8>)>,
    /// Send this close frame after the queued control frames, then stop writing.
    close: Option<Vec<u8>>,
}

struct WsClient {
    peer: SocketAddr,
    stream: TcpStream,
    queue: Mutex<WsQueue>,
    wake: Condvar,
    /// No more messages are queued (closing or dropped).
    closed: AtomicBool,
    /// It has been given the greeting (a client that connected before there was one gets it
    /// when it is first set).
    greeted: AtomicBool,
    messages_sent: AtomicU64,
}

impl WsClient {
    /// Queue a close frame and stop accepting messages. Returns false if already closing.
    fn begin_close(&self, code: u16, reason: &str) -> bool {
        if self.closed.swap(true, Ordering::SeqCst) {
            return false;
        }
        let mut q = lock(&self.queue);
        q.messages.clear();
        q.close = Some(ws::close_payload(code, reason));
        drop(q);
        self.wake.notify_all();
        true
    }
    /// Cut the connection at once (a client that is not reading gets no close frame).
    fn kill(&self) {
        self.closed.store(true, Ordering::SeqCst);
        let _ = self.stream.shutdown(Shutdown::Both);
        self.wake.notify_all();
    }
}

struct Shared {
    config: WebConfig,
    stop: AtomicBool,
    clients: Mutex<Vec<Arc<WsClient>>>,
    greeting: Mutex<Vec<Arc<str>>>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    connections: AtomicUsize,
    http_requests: AtomicU64,
    http_errors: AtomicU64,
    ws_clients_total: AtomicU64,
    ws_clients_dropped: AtomicU64,
    messages_broadcast: AtomicU64,
    messages_sent_gone: AtomicU64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking thread cannot leave these structures half-updated in a harmful way.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    fn log(&self, line: &str) {
        (self.config.log)(line);
    }
    fn spawn(self: &Arc<Self>, name: &str, f: impl FnOnce() + Send + 'static) -> bool {
        let mut threads = lock(&self.threads);
        // Reap finished threads so the list stays bounded under connection churn.
        let mut i = 0;
        while i < threads.len() {
            if threads[i].is_finished() {
                let _ = threads.swap_remove(i).join();
            } else {
                i += 1;
            }
        }
        match std::thread::Builder::new().name(name.into()).spawn(f) {
            Ok(h) => {
                threads.push(h);
                true
            }
            Err(e) => {
                self.log(&format!("could not start thread {name}: {e}"));
                false
            }
        }
    }
    fn drop_client(&self, c: &WsClient, why: &str) {
        if c.closed.load(Ordering::SeqCst) && self.stop.load(Ordering::SeqCst) {
            return;
        }
        self.ws_clients_dropped.fetch_add(1, Ordering::Relaxed);
        self.log(&format!("WebSocket client {} dropped: {why}", c.peer));
    }
}

/// A running HTTP + WebSocket server. Dropping it shuts it down.
///
/// # Example
/// ```
/// use std::net::Ipv4Addr;
/// use hiball_server::WebServer;
///
/// let web = WebServer::bind(Ipv4Addr::LOCALHOST, 0)?; // any free port
/// println!("viewer on http://127.0.0.1:{}/", web.port());
/// web.set_greeting(vec![r#"{"type":"hello"}"#.into()]); // first message to every client
/// web.broadcast(r#"{"type":"pose"}"#.into()); // to every client connected now
/// assert_eq!(web.stats().messages_broadcast, 1);
/// web.shutdown();
/// # Ok::<(), hiball_models::Error>(())
/// ```
pub struct WebServer {
    shared: Arc<Shared>,
    local: SocketAddrV4,
}

impl WebServer {
    /// Bind `addr:port` (0: any free port, see [`WebServer::port`]) with the default
    /// [`WebConfig`] and start serving.
    pub fn bind(addr: Ipv4Addr, port: u16) -> Result<Self> {
        Self::bind_with(addr, port, WebConfig::default())
    }

    /// As [`WebServer::bind`], with a configuration.
    pub fn bind_with(addr: Ipv4Addr, port: u16, config: WebConfig) -> Result<Self> {
        if config.queue_capacity == 0 || config.max_connections == 0 {
            return Err(Error::invalid("web config", "queue_capacity and max_connections must be at least 1"));
        }
        for (what, v) in [("stall_timeout_s", config.stall_timeout_s), ("request_timeout_s", config.request_timeout_s)] {
            if !(v > 0.0 && v.is_finite() && v < 1e6) {
                return Err(Error::invalid(what, format!("{v} is not a positive number of seconds")));
            }
        }
        let io = |e| Error::io(format!("HTTP {addr}:{port}"), e);
        let listener = TcpListener::bind(SocketAddrV4::new(addr, port)).map_err(io)?;
        let local = match listener.local_addr().map_err(io)? {
            SocketAddr::V4(a) => a,
            SocketAddr::V6(_) => return Err(Error::invalid("HTTP address", "IPv4 only")),
        };
        listener.set_nonblocking(true).map_err(io)?;
        let shared = Arc::new(Shared {
            config,
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            greeting: Mutex::new(Vec::new()),
            threads: Mutex::new(Vec::new()),
            connections: AtomicUsize::new(0),
            http_requests: AtomicU64::new(0),
            http_errors: AtomicU64::new(0),
            ws_clients_total: AtomicU64::new(0),
            ws_clients_dropped: AtomicU64::new(0),
            messages_broadcast: AtomicU64::new(0),
            messages_sent_gone: AtomicU64::new(0),
        });
        let s = shared.clone();
        shared.spawn("web-accept", move || accept_loop(&s, listener));
        Ok(WebServer { shared, local })
    }

    /// The port the server listens on.
    pub fn port(&self) -> u16 {
        self.local.port()
    }

    /// The listening address.
    pub fn local_addr(&self) -> SocketAddrV4 {
        self.local
    }

    /// The messages every WebSocket client gets first, in order, when it connects (the scene;
    /// the latest state). Replaces the previous greeting; clients already greeted are not sent
    /// it again, clients that connected before any greeting get it now, ahead of anything else.
    pub fn set_greeting(&self, messages: Vec<Arc<str>>) {
        // Lock order: greeting, then clients (as in registering a client).
        let mut greeting = lock(&self.shared.greeting);
        *greeting = messages;
        if greeting.is_empty() {
            return;
        }
        for c in lock(&self.shared.clients).iter() {
            if !c.greeted.swap(true, Ordering::SeqCst) {
                let mut q = lock(&c.queue);
                for m in greeting.iter().rev() {
                    q.messages.push_front(m.clone());
                }
                drop(q);
                c.wake.notify_one();
            }
        }
    }

    /// Queue `message` (a text message) for every WebSocket client connected now. Never waits on
    /// the network. A client whose queue is full is dropped (logged once).
    pub fn broadcast(&self, message: Arc<str>) {
        let s = &self.shared;
        s.messages_broadcast.fetch_add(1, Ordering::Relaxed);
        let clients = lock(&s.clients);
        for c in clients.iter() {
            if c.closed.load(Ordering::SeqCst) {
                continue;
            }
            let mut q = lock(&c.queue);
            if q.messages.len() >= s.config.queue_capacity {
                drop(q);
                s.drop_client(c, &format!("{} messages waiting (not reading)", s.config.queue_capacity));
                c.kill();
                continue;
            }
            q.messages.push_back(message.clone());
            drop(q);
            c.wake.notify_one();
        }
    }

    /// Counters.
    pub fn stats(&self) -> WebStats {
        let s = &self.shared;
        let clients = lock(&s.clients);
        let live: u64 = clients.iter().map(|c| c.messages_sent.load(Ordering::Relaxed)).sum();
        WebStats {
            http_requests: s.http_requests.load(Ordering::Relaxed),
            http_errors: s.http_errors.load(Ordering::Relaxed),
            ws_clients: clients.len(),
            ws_clients_total: s.ws_clients_total.load(Ordering::Relaxed),
            ws_clients_dropped: s.ws_clients_dropped.load(Ordering::Relaxed),
            messages_broadcast: s.messages_broadcast.load(Ordering::Relaxed),
            messages_sent: live + s.messages_sent_gone.load(Ordering::Relaxed),
        }
    }

    /// Stop: send every WebSocket client a close frame (1001, going away), close every
    /// connection and the listener, and join all threads.
    pub fn shutdown(self) {
        drop(self);
    }

    fn stop(&self) {
        let s = &self.shared;
        if s.stop.swap(true, Ordering::SeqCst) {
            return;
        }
        for c in lock(&s.clients).iter() {
            c.begin_close(close_code::GOING_AWAY, "server shutting down");
        }
        // Join everything; threads notice the stop flag within POLL. Threads started while we
        // join (an accept racing the flag) are joined on the next round.
        loop {
            let threads: Vec<JoinHandle<()>> = lock(&s.threads).drain(..).collect();
            if threads.is_empty() {
                break;
            }
            for t in threads {
                let _ = t.join();
            }
        }
        for c in lock(&s.clients).drain(..) {
            c.kill();
        }
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.stop();
    }
}

fn accept_loop(shared: &Arc<Shared>, listener: TcpListener) {
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, peer)) => {
                let n = shared.connections.fetch_add(1, Ordering::SeqCst);
                if n >= shared.config.max_connections {
                    shared.connections.fetch_sub(1, Ordering::SeqCst);
                    let e = HttpError { status: 503, reason: format!("{} connections open, the most allowed", shared.config.max_connections) };
                    shared.http_requests.fetch_add(1, Ordering::Relaxed);
                    shared.http_errors.fetch_add(1, Ordering::Relaxed);
                    let mut stream = stream;
                    let _ = stream.set_nonblocking(false);
                    let _ = stream.set_write_timeout(Some(POLL));
                    let _ = stream.write_all(&http::error_response(&e));
                    linger_close(&mut stream, Duration::from_millis(20));
                    continue;
                }
                let s = shared.clone();
                let started = shared.spawn("web-conn", move || {
                    connection(&s, stream, peer);
                    s.connections.fetch_sub(1, Ordering::SeqCst);
                });
                if !started {
                    shared.connections.fetch_sub(1, Ordering::SeqCst);
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => {
                shared.log(&format!("TCP accept failed: {e}"));
                std::thread::sleep(POLL);
            }
        }
    }
}

/// One connection: read the request head, answer it; a WebSocket upgrade goes on as a session.
fn connection(shared: &Arc<Shared>, mut stream: TcpStream, peer: SocketAddr) {
    let setup = (|| {
        stream.set_nonblocking(false)?;
        stream.set_nodelay(true)?;
        stream.set_read_timeout(Some(POLL))?;
        stream.set_write_timeout(Some(Duration::from_secs_f64(shared.config.stall_timeout_s)))
    })();
    if let Err(e) = setup {
        shared.log(&format!("connection {peer}: socket setup failed: {e}"));
        return;
    }
    let started = Instant::now();
    let mut buf: Vec<u8> = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    let parsed = loop {
        match http::parse_request(&buf) {
            Ok(Some((req, used))) => break Ok((req, used)),
            Ok(None) => {}
            Err(e) => break Err(e),
        }
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        if started.elapsed().as_secs_f64() > shared.config.request_timeout_s {
            if buf.is_empty() {
                return; // an idle connection (a browser's speculative one): just close it
            }
            break Err(HttpError { status: 408, reason: format!("no complete request within {} s", shared.config.request_timeout_s) });
        }
        match stream.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
            Err(_) => return,
        }
    };
    shared.http_requests.fetch_add(1, Ordering::Relaxed);
    let answer = |stream: &mut TcpStream, bytes: &[u8]| {
        let _ = stream.write_all(bytes);
        linger_close(stream, Duration::from_millis(200));
    };
    let (req, used) = match parsed {
        Ok(x) => x,
        Err(e) => {
            shared.http_errors.fetch_add(1, Ordering::Relaxed);
            answer(&mut stream, &http::error_response(&e));
            return;
        }
    };
    let head_only = req.method == "HEAD";
    if req.path() == WS_PATH {
        match http::websocket_accept(&req) {
            Ok(resp) => {
                if stream.write_all(&resp).is_ok() {
                    ws_session(shared, stream, peer, buf.split_off(used));
                }
            }
            Err(e) => {
                shared.http_errors.fetch_add(1, Ordering::Relaxed);
                answer(&mut stream, &http::error_response(&e));
            }
        }
        return;
    }
    if req.method != "GET" && !head_only {
        shared.http_errors.fetch_add(1, Ordering::Relaxed);
        answer(&mut stream, &http::error_response(&HttpError { status: 405, reason: format!("{} is not served here", req.method) }));
        return;
    }
    match http::asset(req.path()) {
        Some((ty, body)) => answer(&mut stream, &http::response(200, ty, body.as_bytes(), &[], head_only)),
        None => {
            shared.http_errors.fetch_add(1, Ordering::Relaxed);
            let e = HttpError { status: 404, reason: format!("no page {:?} (the viewer is at /, its feed at {WS_PATH})", req.path()) };
            let mut bytes = http::error_response(&e);
            if head_only {
                // Keep the status line and headers only.
                if let Some(p) = bytes.windows(4).position(|w| w == b"\r\n\r\n") {
                    bytes.truncate(p + 4);
                }
            }
            answer(&mut stream, &bytes);
        }
    }
}

/// Close after a response: end our side, then read and discard what the client still sends
/// (for at most `linger`), so that unread request bytes do not turn the close into a reset that
/// would destroy the response before the client reads it (RFC 9112 §9.6).
fn linger_close(stream: &mut TcpStream, linger: Duration) {
    let _ = stream.shutdown(Shutdown::Write);
    let _ = stream.set_read_timeout(Some(linger.max(Duration::from_millis(1))));
    let deadline = Instant::now() + linger;
    let mut scratch = [0u8; 4096];
    while Instant::now() < deadline {
        match stream.read(&mut scratch) {
            Ok(0) | Err(_) => break,
            Ok(_) => {}
        }
    }
}

/// A WebSocket session after the 101: register the client, start its writer, read its frames.
fn ws_session(shared: &Arc<Shared>, stream: TcpStream, peer: SocketAddr, leftover: Vec<u8>) {
    let Ok(writer) = stream.try_clone() else {
        shared.log(&format!("WebSocket client {peer}: socket setup failed"));
        return;
    };
    let client = {
        // Lock order: greeting, then clients (as in set_greeting), so a client gets the
        // greeting exactly once.
        let greeting = lock(&shared.greeting);
        let client = Arc::new(WsClient {
            peer,
            stream,
            queue: Mutex::new(WsQueue { messages: greeting.iter().cloned().collect(), control: VecDeque::new(), close: None }),
            wake: Condvar::new(),
            closed: AtomicBool::new(false),
            greeted: AtomicBool::new(!greeting.is_empty()),
            messages_sent: AtomicU64::new(0),
        });
        let mut clients = lock(&shared.clients);
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        clients.push(client.clone());
        client
    };
    ws_session_run(shared, client, writer, leftover);
}

fn ws_session_run(shared: &Arc<Shared>, client: Arc<WsClient>, writer: TcpStream, leftover: Vec<u8>) {
    shared.ws_clients_total.fetch_add(1, Ordering::Relaxed);
    let (s, c) = (shared.clone(), client.clone());
    let writer_started = shared.spawn("web-ws-write", move || {
        match ws_write_loop(&s, &c, writer) {
            Ok(()) => {}
            // The client went away: a normal end, not a fault.
            Err(None) => c.kill(),
            Err(Some(why)) => {
                if !c.closed.load(Ordering::SeqCst) {
                    s.drop_client(&c, &why);
                }
                c.kill();
            }
        }
    });
    if writer_started {
        if let Err(e) = ws_read_loop(shared, &client, leftover) {
            if client.begin_close(e.code, &e.reason) {
                shared.drop_client(&client, &format!("{} (closed with {})", e.reason, e.code));
            }
        }
        // Give the writer a moment to send a pending close frame (also on shutdown: the
        // clients are owed their 1001), then cut the connection.
        let deadline = Instant::now() + Duration::from_secs(1);
        while Instant::now() < deadline && lock(&client.queue).close.is_some() {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    client.kill();
    let mut clients = lock(&shared.clients);
    clients.retain(|x| !Arc::ptr_eq(x, &client));
    shared.messages_sent_gone.fetch_add(client.messages_sent.load(Ordering::Relaxed), Ordering::Relaxed);
}

/// Write queued frames until closed. `Err(None)`: the client went away (reset, broken pipe);
/// `Err(Some(why))`: it is dropped for that reason.
fn ws_write_loop(shared: &Shared, c: &WsClient, mut stream: TcpStream) -> std::result::Result<(), Option<String>> {
    let io = |e: std::io::Error| match e.kind() {
        ErrorKind::WouldBlock | ErrorKind::TimedOut => Some(format!("write stalled for {} s (not reading)", shared.config.stall_timeout_s)),
        ErrorKind::BrokenPipe | ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted => None,
        _ => Some(format!("write failed: {e}")),
    };
    let mut out: Vec<u8> = Vec::with_capacity(64 * 1024);
    let mut batch: Vec<Arc<str>> = Vec::new();
    let mut control: Vec<(Opcode, Vec<u8>)> = Vec::new();
    loop {
        let close = {
            let mut q = lock(&c.queue);
            while q.messages.is_empty() && q.control.is_empty() && q.close.is_none() && !c.closed.load(Ordering::SeqCst) {
                q = c.wake.wait_timeout(q, POLL).map(|(g, _)| g).unwrap_or_else(|e| e.into_inner().0);
            }
            control.extend(q.control.drain(..));
            batch.extend(q.messages.drain(..));
            // Left in the queue until written, so that the session can wait for it to go out.
            q.close.clone()
        };
        out.clear();
        for (op, payload) in control.drain(..) {
            ws::encode_frame(&mut out, op, &payload, None);
        }
        let n = batch.len() as u64;
        for m in batch.drain(..) {
            ws::encode_frame(&mut out, Opcode::Text, m.as_bytes(), None);
        }
        if let Some(payload) = &close {
            ws::encode_frame(&mut out, Opcode::Close, payload, None);
        }
        if !out.is_empty() {
            let written = stream.write_all(&out);
            if close.is_some() {
                lock(&c.queue).close = None;
            }
            written.map_err(io)?;
            c.messages_sent.fetch_add(n, Ordering::Relaxed);
        }
        if close.is_some() {
            let _ = stream.shutdown(Shutdown::Write);
            return Ok(());
        }
        if c.closed.load(Ordering::SeqCst) && lock(&c.queue).close.is_none() {
            return Ok(());
        }
    }
}

/// Read the client's frames: answer pings, honour close, check the framing rules, ignore
/// messages. Returns when the client closes or goes away; an error is a protocol violation.
fn ws_read_loop(shared: &Shared, c: &WsClient, mut buf: Vec<u8>) -> std::result::Result<(), ws::FrameError> {
    let mut stream = match c.stream.try_clone() {
        Ok(s) => s,
        Err(_) => return Ok(()),
    };
    let max = shared.config.max_client_message;
    let mut chunk = [0u8; 4096];
    // The message being reassembled from fragments: its opcode and bytes so far.
    let mut message: Option<(Opcode, Vec<u8>)> = None;
    loop {
        while let Some((frame, used)) = ws::decode_frame(&buf, true, max)? {
            buf.drain(..used);
            match frame.opcode {
                Opcode::Ping => {
                    let mut q = lock(&c.queue);
                    if q.control.len() < MAX_CONTROL_QUEUE {
                        q.control.push_back((Opcode::Pong, frame.payload));
                    }
                    drop(q);
                    c.wake.notify_one();
                }
                Opcode::Pong => {}
                Opcode::Close => {
                    let code = ws::parse_close(&frame.payload)?;
                    // Echo the code (§5.5.1), then the writer closes.
                    c.begin_close(code.unwrap_or(close_code::NORMAL), "");
                    return Ok(());
                }
                Opcode::Text | Opcode::Binary => {
                    if message.is_some() {
                        return Err(ws::FrameError { code: close_code::PROTOCOL_ERROR, reason: "new message inside a fragmented one".into() });
                    }
                    message = Some((frame.opcode, frame.payload));
                }
                Opcode::Continuation => match &mut message {
                    None => return Err(ws::FrameError { code: close_code::PROTOCOL_ERROR, reason: "continuation frame without a message".into() }),
                    Some((_, bytes)) => {
                        if bytes.len() + frame.payload.len() > max {
                            return Err(ws::FrameError { code: close_code::TOO_BIG, reason: format!("message over {max} bytes") });
                        }
                        bytes.extend_from_slice(&frame.payload);
                    }
                },
            }
            if frame.fin && !frame.opcode.is_control() {
                if let Some((op, bytes)) = message.take() {
                    if op == Opcode::Text && std::str::from_utf8(&bytes).is_err() {
                        return Err(ws::FrameError { code: close_code::INVALID_PAYLOAD, reason: "text message is not UTF-8".into() });
                    }
                    // Messages from the viewer carry nothing we act on.
                }
            }
        }
        if shared.stop.load(Ordering::SeqCst) || c.closed.load(Ordering::SeqCst) {
            return Ok(());
        }
        match stream.read(&mut chunk) {
            Ok(0) => return Ok(()),
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted) => {}
            Err(_) => return Ok(()),
        }
    }
}
