//! [`WebServer`]: HTTP/1.1 and WebSocket on one port, on tokio with hyper (HTTP) and axum
//! (routing, the WebSocket upgrade, tokio-tungstenite framing). It serves the viewer's
//! compiled-in page ([`asset`]) and, at `/ws`, a WebSocket feed of text messages that the
//! tracking loop hands to [`WebServer::broadcast`] (the JSON of [`super::feed`]). The transport
//! knows nothing of what the messages say.
//!
//! One runtime thread serves every connection as a task. [`WebServer::broadcast`] only appends
//! a shared message to each client's bounded queue and wakes its task, so the tracking loop
//! never waits on the network; a client whose queue is full is not reading and is dropped, with
//! one log line.
//!
//! What a peer can make the server hold is bounded: a connection that has not sent a complete
//! request head is *pending*; at most [`WebConfig::max_pending`] are kept, and a new connection
//! beyond that closes the oldest pending one, so slow or one-byte connections cannot lock
//! viewers out (a browser sends its request at once); a pending connection is closed after
//! [`WebConfig::request_timeout_s`] too. At most [`WebConfig::max_connections`] connections are
//! served at once; a request beyond that gets 503.
//!
//! Every request's `Host` must name this server (an IP address, `localhost`, or a host of an
//! allowed origin) — a page from another site that re-points its name at this machine (DNS
//! rebinding) is refused — and a request with an `Origin` must come from the viewer's own
//! origin (`http://` + its `Host`) or one of [`WebConfig::allowed_origins`]; others get 403 and
//! one log line (coalesced). Clients without an `Origin` (not browsers) are served.

use std::collections::VecDeque;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Extension, FromRequestParts};
use axum::http::{header, HeaderMap, Method, Request, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Router;
use tokio::sync::Notify;

use super::vrpn::{LogFn, RateLog};
use hiball_models::{Error, Result};

/// The default HTTP port of the viewer. Chosen: 8080, the customary unprivileged HTTP port.
pub const DEFAULT_HTTP_PORT: u16 = hiball_io::site::ServerOptions::DEFAULT_HTTP_PORT;
/// The path of the WebSocket feed.
pub const WS_PATH: &str = "/ws";

/// WebSocket close codes we send (RFC 6455 §7.4.1).
pub mod close_code {
    /// Normal closure.
    pub const NORMAL: u16 = 1000;
    /// The server is going away.
    pub const GOING_AWAY: u16 = 1001;
}

/// Bytes buffered per connection for a request head (hyper's read buffer). Chosen: 16 KiB, twice
/// what many servers allow for a head; a browser's upgrade request is under 1 kB.
const MAX_REQUEST_BUF: usize = 16 * 1024;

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
    /// A request head must arrive within this, seconds (else the connection is closed).
    /// Default 5 s: chosen, as browsers send it at once.
    pub request_timeout_s: f64,
    /// Connections served at once (requests being answered and WebSocket clients); a request
    /// beyond gets 503. Default 64: chosen, a handful of viewers and their page loads.
    pub max_connections: usize,
    /// Connections kept that have not sent a complete request head; a new one beyond this
    /// closes the oldest. Default 32: chosen, more than a browser opens speculatively.
    pub max_pending: usize,
    /// Largest message a client may send us, bytes (else the connection is closed). Default
    /// 64 KiB: the viewer sends nothing but pongs and the close frame.
    pub max_client_message: usize,
    /// Origins besides the viewer's own whose pages may use the feed, as a browser sends them
    /// (`http://host:port`, no trailing slash). Default none.
    pub allowed_origins: Vec<String>,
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
            max_pending: 32,
            max_client_message: 64 * 1024,
            allowed_origins: Vec::new(),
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
            .field("max_pending", &self.max_pending)
            .field("max_client_message", &self.max_client_message)
            .field("allowed_origins", &self.allowed_origins)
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
    /// Requests refused for a foreign `Origin` or `Host` (403).
    pub refused_origin: u64,
    /// Connections closed before a complete request head (timed out, or the oldest pending
    /// one closed to make room).
    pub pending_closed: u64,
}

/// The viewer's files, compiled in: `(content type, contents)` for a path.
pub fn asset(path: &str) -> Option<(&'static str, &'static str)> {
    Some(match path {
        "/" | "/index.html" => ("text/html; charset=utf-8", include_str!("viewer/index.html")),
        "/viewer.js" => ("text/javascript; charset=utf-8", include_str!("viewer/viewer.js")),
        "/viewer.css" => ("text/css; charset=utf-8", include_str!("viewer/viewer.css")),
        "/favicon.ico" => ("image/svg+xml", include_str!("viewer/favicon.svg")),
        _ => return None,
    })
}

/// Whether a request with these `Host` and `Origin` values may be served, or why not. `host`
/// must be an IPv4 address, `localhost` or the host of an allowed origin, with `port` (or no
/// port where `port` is 80); `origin`, when given, must be `http://` + `host` or one of
/// `allowed`.
pub fn check_origin(host: Option<&str>, origin: Option<&str>, port: u16, allowed: &[String]) -> std::result::Result<(), String> {
    let host = host.ok_or("no Host header")?.trim();
    let (name, host_port) = match host.rsplit_once(':') {
        Some((n, p)) => (n, p.parse::<u16>().map_err(|_| format!("Host {host:?} has a malformed port"))?),
        None => (host, 80),
    };
    let allowed_host = |n: &str| {
        allowed.iter().any(|o| {
            let rest = o.split_once("://").map_or(o.as_str(), |(_, r)| r);
            let h = rest.rsplit_once(':').map_or(rest, |(h, _)| h);
            h.eq_ignore_ascii_case(n)
        })
    };
    let named_us = name.parse::<Ipv4Addr>().is_ok() || name.eq_ignore_ascii_case("localhost") || allowed_host(name);
    if !named_us || host_port != port {
        return Err(format!("Host {host:?} does not name this server (an IP address or localhost, port {port})"));
    }
    match origin {
        None => Ok(()),
        Some(o) => {
            let o = o.trim();
            let same = o.strip_prefix("http://").is_some_and(|h| h.eq_ignore_ascii_case(host))
                || (port == 80 && o.strip_prefix("http://").is_some_and(|h| h.eq_ignore_ascii_case(name)));
            if same || allowed.iter().any(|a| a.trim_end_matches('/').eq_ignore_ascii_case(o)) {
                Ok(())
            } else {
                Err(format!("Origin {o:?} is not this viewer's (http://{host}); allow it with --allow-origin"))
            }
        }
    }
}

struct WsQueue {
    messages: VecDeque<Arc<str>>,
    /// Send this close frame, then stop.
    close: Option<(u16, &'static str)>,
}

struct WsClient {
    peer: SocketAddr,
    queue: Mutex<WsQueue>,
    wake: Notify,
    /// No more messages are queued (closing or dropped).
    closed: AtomicBool,
    /// Cut at once, without a close frame (not reading).
    killed: AtomicBool,
    /// It has been given the greeting (a client that connected before there was one gets it
    /// when it is first set).
    greeted: AtomicBool,
    /// It was dropped (logged and counted once).
    dropped: AtomicBool,
    messages_sent: AtomicU64,
}

impl WsClient {
    /// Queue a close frame and stop accepting messages. Returns false if already closing.
    fn begin_close(&self, code: u16, reason: &'static str) -> bool {
        if self.closed.swap(true, Ordering::SeqCst) {
            return false;
        }
        let mut q = lock(&self.queue);
        q.messages.clear();
        q.close = Some((code, reason));
        drop(q);
        self.wake.notify_one();
        true
    }
    fn kill(&self) {
        self.closed.store(true, Ordering::SeqCst);
        self.killed.store(true, Ordering::SeqCst);
        self.wake.notify_one();
    }
}

/// One accepted connection's state, for the pending list.
struct Conn {
    /// A complete request head arrived.
    active: AtomicBool,
    /// Close it (to make room, or shutting down).
    cancel: Notify,
}

struct Shared {
    config: WebConfig,
    port: u16,
    stop: AtomicBool,
    clients: Mutex<Vec<Arc<WsClient>>>,
    greeting: Mutex<Vec<Arc<str>>>,
    /// Connections without a complete request head yet, oldest first.
    pending: Mutex<VecDeque<Arc<Conn>>>,
    /// Requests being answered and WebSocket sessions.
    serving: AtomicUsize,
    http_requests: AtomicU64,
    http_errors: AtomicU64,
    ws_clients_total: AtomicU64,
    ws_clients_dropped: AtomicU64,
    messages_broadcast: AtomicU64,
    messages_sent_gone: AtomicU64,
    refused_origin: AtomicU64,
    pending_closed: AtomicU64,
    log_limit: RateLog,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking task cannot leave these structures half-updated in a harmful way.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    fn log(&self, line: &str) {
        (self.config.log)(line);
    }
    fn log_limited(&self, kind: &'static str, line: &str) {
        if let Some(l) = self.log_limit.admit(kind, line) {
            self.log(&l);
        }
    }
    fn drop_client(&self, c: &WsClient, why: &str) {
        if self.stop.load(Ordering::SeqCst) || c.dropped.swap(true, Ordering::SeqCst) {
            return;
        }
        self.ws_clients_dropped.fetch_add(1, Ordering::Relaxed);
        self.log(&format!("WebSocket client {} dropped: {why}", c.peer));
    }
}

/// Counts one request or session in [`Shared::serving`] while alive.
struct Serving(Arc<Shared>);

impl Serving {
    fn enter(shared: &Arc<Shared>) -> Option<Serving> {
        let n = shared.serving.fetch_add(1, Ordering::SeqCst);
        if n >= shared.config.max_connections {
            shared.serving.fetch_sub(1, Ordering::SeqCst);
            return None;
        }
        Some(Serving(shared.clone()))
    }
}

impl Drop for Serving {
    fn drop(&mut self) {
        self.0.serving.fetch_sub(1, Ordering::SeqCst);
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
    runtime: Option<tokio::runtime::Runtime>,
    accept: Option<tokio::task::JoinHandle<()>>,
}

impl WebServer {
    /// Bind `addr:port` (0: any free port, see [`WebServer::port`]) with the default
    /// [`WebConfig`] and start serving.
    pub fn bind(addr: Ipv4Addr, port: u16) -> Result<Self> {
        Self::bind_with(addr, port, WebConfig::default())
    }

    /// As [`WebServer::bind`], with a configuration.
    pub fn bind_with(addr: Ipv4Addr, port: u16, config: WebConfig) -> Result<Self> {
        if config.queue_capacity == 0 || config.max_connections == 0 || config.max_pending == 0 {
            return Err(Error::invalid("web config", "queue_capacity, max_connections and max_pending must be at least 1"));
        }
        for (what, v) in [("stall_timeout_s", config.stall_timeout_s), ("request_timeout_s", config.request_timeout_s)] {
            if !(v > 0.0 && v.is_finite() && v < 1e6) {
                return Err(Error::invalid(what, format!("{v} is not a positive number of seconds")));
            }
        }
        for o in &config.allowed_origins {
            let ok = (o.starts_with("http://") || o.starts_with("https://")) && o.split_once("://").is_some_and(|(_, r)| !r.is_empty() && !r.contains('/'));
            if !ok {
                return Err(Error::invalid("allowed origin", format!("{o:?} is not an origin such as http://host:port")));
            }
        }
        let io = |e| Error::io(format!("HTTP {addr}:{port}"), e);
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("web")
            .enable_all()
            .build()
            .map_err(io)?;
        let listener = runtime.block_on(tokio::net::TcpListener::bind(SocketAddrV4::new(addr, port))).map_err(io)?;
        let local = match listener.local_addr().map_err(io)? {
            SocketAddr::V4(a) => a,
            SocketAddr::V6(_) => return Err(Error::invalid("HTTP address", "IPv4 only")),
        };
        let shared = Arc::new(Shared {
            config,
            port: local.port(),
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            greeting: Mutex::new(Vec::new()),
            pending: Mutex::new(VecDeque::new()),
            serving: AtomicUsize::new(0),
            http_requests: AtomicU64::new(0),
            http_errors: AtomicU64::new(0),
            ws_clients_total: AtomicU64::new(0),
            ws_clients_dropped: AtomicU64::new(0),
            messages_broadcast: AtomicU64::new(0),
            messages_sent_gone: AtomicU64::new(0),
            refused_origin: AtomicU64::new(0),
            pending_closed: AtomicU64::new(0),
            log_limit: RateLog::default(),
        });
        let accept = runtime.spawn(accept_loop(shared.clone(), listener));
        Ok(WebServer { shared, local, runtime: Some(runtime), accept: Some(accept) })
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
            refused_origin: s.refused_origin.load(Ordering::Relaxed),
            pending_closed: s.pending_closed.load(Ordering::Relaxed),
        }
    }

    /// Stop: send every WebSocket client a close frame (1001, going away), close every
    /// connection and the listener, and stop the runtime.
    pub fn shutdown(self) {
        drop(self);
    }

    fn stop(&mut self) {
        let s = &self.shared;
        if s.stop.swap(true, Ordering::SeqCst) {
            return;
        }
        if let Some(a) = self.accept.take() {
            a.abort();
        }
        for c in lock(&s.pending).drain(..) {
            c.cancel.notify_one();
        }
        for c in lock(&s.clients).iter() {
            c.begin_close(close_code::GOING_AWAY, "server shutting down");
        }
        // The clients are owed their 1001: wait (a little) for the sessions to send it.
        let deadline = std::time::Instant::now() + Duration::from_secs(1);
        while std::time::Instant::now() < deadline && !lock(&s.clients).is_empty() {
            std::thread::sleep(Duration::from_millis(5));
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_millis(200));
        }
        lock(&s.clients).clear();
    }
}

impl Drop for WebServer {
    fn drop(&mut self) {
        self.stop();
    }
}

async fn accept_loop(shared: Arc<Shared>, listener: tokio::net::TcpListener) {
    let app = Router::new().fallback(route).with_state(shared.clone());
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(x) => x,
            Err(e) => {
                shared.log_limited("accept", &format!("TCP accept failed: {e}"));
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let _ = stream.set_nodelay(true);
        let conn = Arc::new(Conn { active: AtomicBool::new(false), cancel: Notify::new() });
        {
            let mut pending = lock(&shared.pending);
            pending.retain(|c| !c.active.load(Ordering::SeqCst));
            if pending.len() >= shared.config.max_pending {
                if let Some(oldest) = pending.pop_front() {
                    shared.pending_closed.fetch_add(1, Ordering::Relaxed);
                    shared.log_limited(
                        "pending",
                        &format!("closing the oldest connection without a request head: {} open without one, the most kept", shared.config.max_pending),
                    );
                    oldest.cancel.notify_one();
                }
            }
            pending.push_back(conn.clone());
        }
        tokio::spawn(serve_connection(shared.clone(), app.clone(), stream, peer, conn));
    }
}

async fn serve_connection(shared: Arc<Shared>, app: Router, stream: tokio::net::TcpStream, peer: SocketAddr, conn: Arc<Conn>) {
    let timeout = Duration::from_secs_f64(shared.config.request_timeout_s);
    let c = conn.clone();
    let service = hyper::service::service_fn(move |mut req: Request<hyper::body::Incoming>| {
        c.active.store(true, Ordering::SeqCst);
        req.extensions_mut().insert(peer);
        let app = app.clone();
        async move { tower::ServiceExt::oneshot(app, req).await }
    });
    let http = hyper::server::conn::http1::Builder::new()
        .timer(hyper_util::rt::TokioTimer::new())
        .header_read_timeout(timeout)
        .max_buf_size(MAX_REQUEST_BUF)
        // One request per connection (as browsers cope with): an answered connection cannot
        // idle on, uncounted, in keep-alive.
        .keep_alive(false)
        .serve_connection(hyper_util::rt::TokioIo::new(stream), service)
        .with_upgrades();
    tokio::pin!(http);
    let closed_early = tokio::select! {
        _ = &mut http => false,
        _ = conn.cancel.notified() => !conn.active.load(Ordering::SeqCst),
    };
    if !conn.active.load(Ordering::SeqCst) && !closed_early && !shared.stop.load(Ordering::SeqCst) {
        // hyper closed it: the head never came within the timeout (or the peer left).
        shared.pending_closed.fetch_add(1, Ordering::Relaxed);
    }
    let mut pending = lock(&shared.pending);
    pending.retain(|c| !Arc::ptr_eq(c, &conn));
}

fn status(shared: &Shared, code: StatusCode, reason: String) -> Response {
    shared.http_errors.fetch_add(1, Ordering::Relaxed);
    let body = format!("{} {}: {}\n", code.as_u16(), code.canonical_reason().unwrap_or(""), reason);
    (code, [(header::CONTENT_TYPE, "text/plain; charset=utf-8")], body).into_response()
}

async fn route(axum::extract::State(shared): axum::extract::State<Arc<Shared>>, Extension(peer): Extension<SocketAddr>, req: Request<axum::body::Body>) -> Response {
    shared.http_requests.fetch_add(1, Ordering::Relaxed);
    let headers: &HeaderMap = req.headers();
    let text = |name: header::HeaderName| headers.get(name).and_then(|v| v.to_str().ok());
    if let Err(why) = check_origin(text(header::HOST), text(header::ORIGIN), shared.port, &shared.config.allowed_origins) {
        shared.refused_origin.fetch_add(1, Ordering::Relaxed);
        shared.log_limited("origin", &format!("refusing {} {} from {peer} (403): {why}", req.method(), req.uri().path()));
        return status(&shared, StatusCode::FORBIDDEN, why);
    }
    let Some(serving) = Serving::enter(&shared) else {
        shared.log_limited("busy", &format!("refusing {peer} (503): {} connections served, the most allowed", shared.config.max_connections));
        return status(&shared, StatusCode::SERVICE_UNAVAILABLE, format!("{} connections open, the most allowed", shared.config.max_connections));
    };
    let path = req.uri().path().to_string();
    if path == WS_PATH {
        let (mut parts, _) = req.into_parts();
        return match WebSocketUpgrade::from_request_parts(&mut parts, &()).await {
            Ok(upgrade) => {
                let s = shared.clone();
                upgrade
                    .max_message_size(shared.config.max_client_message)
                    .max_frame_size(shared.config.max_client_message)
                    .on_upgrade(move |socket| ws_session(s, socket, peer, serving))
            }
            Err(e) => {
                let code = e.status();
                status(&shared, code, format!("this is the WebSocket endpoint: {}", e.body_text()))
            }
        };
    }
    let head_only = req.method() == Method::HEAD;
    if req.method() != Method::GET && !head_only {
        return status(&shared, StatusCode::METHOD_NOT_ALLOWED, format!("{} is not served here", req.method()));
    }
    match asset(&path) {
        Some((ty, body)) => ([(header::CONTENT_TYPE, ty), (header::CACHE_CONTROL, "no-cache")], body).into_response(),
        None => status(&shared, StatusCode::NOT_FOUND, format!("no page {path:?} (the viewer is at /, its feed at {WS_PATH})")),
    }
}

/// Whether a read error is just the client going away (reset, closed) rather than a fault.
fn is_departure(e: axum::Error) -> bool {
    use tungstenite::error::{Error as E, ProtocolError};
    match e.into_inner().downcast::<E>() {
        Ok(e) => matches!(*e, E::ConnectionClosed | E::AlreadyClosed | E::Io(_) | E::Protocol(ProtocolError::ResetWithoutClosingHandshake)),
        Err(_) => false,
    }
}

/// A WebSocket session after the 101: register the client, then write its queue and read its
/// frames (pings are answered by the framing layer; messages from the viewer carry nothing we
/// act on) until either side closes.
async fn ws_session(shared: Arc<Shared>, mut socket: WebSocket, peer: SocketAddr, _serving: Serving) {
    let client = {
        // Lock order: greeting, then clients (as in set_greeting), so a client gets the
        // greeting exactly once.
        let greeting = lock(&shared.greeting);
        let client = Arc::new(WsClient {
            peer,
            queue: Mutex::new(WsQueue { messages: greeting.iter().cloned().collect(), close: None }),
            wake: Notify::new(),
            closed: AtomicBool::new(false),
            killed: AtomicBool::new(false),
            greeted: AtomicBool::new(!greeting.is_empty()),
            dropped: AtomicBool::new(false),
            messages_sent: AtomicU64::new(0),
        });
        let mut clients = lock(&shared.clients);
        if shared.stop.load(Ordering::SeqCst) {
            return;
        }
        clients.push(client.clone());
        client
    };
    shared.ws_clients_total.fetch_add(1, Ordering::Relaxed);
    let stall = Duration::from_secs_f64(shared.config.stall_timeout_s);
    let mut batch: Vec<Arc<str>> = Vec::new();
    'session: loop {
        let close = {
            let mut q = lock(&client.queue);
            batch.extend(q.messages.drain(..));
            q.close.take()
        };
        if client.killed.load(Ordering::SeqCst) {
            break;
        }
        for m in batch.drain(..) {
            match tokio::time::timeout(stall, socket.send(Message::Text(m.as_ref().into()))).await {
                Ok(Ok(())) => {
                    client.messages_sent.fetch_add(1, Ordering::Relaxed);
                }
                Ok(Err(_)) => break 'session, // the client went away: a normal end
                Err(_) => {
                    shared.drop_client(&client, &format!("write stalled for {} s (not reading)", shared.config.stall_timeout_s));
                    break 'session;
                }
            }
        }
        if let Some((code, reason)) = close {
            let frame = CloseFrame { code, reason: reason.into() };
            let _ = tokio::time::timeout(Duration::from_secs(1), socket.send(Message::Close(Some(frame)))).await;
            break;
        }
        tokio::select! {
            _ = client.wake.notified() => {}
            m = socket.recv() => match m {
                Some(Ok(Message::Close(_))) | None => {
                    client.closed.store(true, Ordering::SeqCst);
                    // Sends the echo of the client's close frame that the framing layer queued.
                    let _ = tokio::time::timeout(Duration::from_secs(1), futures_util::SinkExt::flush(&mut socket)).await;
                    break;
                }
                Some(Ok(_)) => {} // pings are answered by the framing layer; the rest is ignored
                Some(Err(e)) => {
                    let why = e.to_string();
                    if !client.closed.swap(true, Ordering::SeqCst) && !is_departure(e) {
                        shared.drop_client(&client, &format!("protocol error: {why}"));
                    }
                    break;
                }
            },
        }
    }
    client.closed.store(true, Ordering::SeqCst);
    let mut clients = lock(&shared.clients);
    clients.retain(|x| !Arc::ptr_eq(x, &client));
    shared.messages_sent_gone.fetch_add(client.messages_sent.load(Ordering::Relaxed), Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_and_host_checks() {
        let none: Vec<String> = Vec::new();
        assert!(check_origin(Some("127.0.0.1:8080"), None, 8080, &none).is_ok());
        assert!(check_origin(Some("localhost:8080"), Some("http://localhost:8080"), 8080, &none).is_ok());
        assert!(check_origin(Some("10.1.2.3:8080"), Some("http://10.1.2.3:8080"), 8080, &none).is_ok());
        // Foreign origin, DNS rebinding, wrong port, no Host.
        assert!(check_origin(Some("127.0.0.1:8080"), Some("http://evil.example"), 8080, &none).unwrap_err().contains("evil.example"));
        assert!(check_origin(Some("evil.example:8080"), None, 8080, &none).is_err());
        assert!(check_origin(Some("127.0.0.1:9"), None, 8080, &none).is_err());
        assert!(check_origin(None, None, 8080, &none).is_err());
        assert!(check_origin(Some("127.0.0.1:8080"), Some("http://localhost:8080"), 8080, &none).is_err());
        // Allowed origins, and their host names.
        let allowed = vec!["http://dash.lab:3000".to_string()];
        assert!(check_origin(Some("127.0.0.1:8080"), Some("http://dash.lab:3000"), 8080, &allowed).is_ok());
        assert!(check_origin(Some("dash.lab:8080"), Some("http://dash.lab:8080"), 8080, &allowed).is_ok());
        assert!(check_origin(Some("127.0.0.1:8080"), Some("http://dash.lab:3001"), 8080, &allowed).is_err());
        assert!(check_origin(Some("127.0.0.1"), Some("http://127.0.0.1"), 80, &none).is_ok());
    }

    #[test]
    fn assets_are_compiled_in() {
        let (ty, html) = asset("/").unwrap();
        assert!(ty.starts_with("text/html") && html.contains("viewer.js"));
        assert!(asset("/viewer.js").unwrap().1.contains("hiballState"));
        assert!(asset("/etc/passwd").is_none() && asset("/../Cargo.toml").is_none());
    }
}
