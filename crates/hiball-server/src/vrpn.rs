//! A VRPN tracker server over std networking: stock VRPN 07.xx clients (`vrpn_print_devices`,
//! `vrpn_client_ros`, engine plugins) read the tracker as `Tracker0@host[:port]` (UDP
//! connection request, the server connects back, reports by UDP) or
//! `Tracker0@tcp://host[:port]` (TCP only). Section numbers (§n) are those of `protocol.md`.
//!
//! Threads: the server owns a tokio runtime of [`VrpnConfig::worker_threads`] threads (default
//! 1), whatever the number of clients. On it run, as tasks, the TCP accept loop (`tcp://`
//! clients), the UDP connection-request loop (§3.1), one task per call-back connect (at most
//! [`MAX_CALLBACKS_IN_FLIGHT`] at once) and one task per client, whose reader (cookie,
//! descriptions, pings) and writer (cookie, descriptions, pongs, reports) are two futures of
//! that task. [`VrpnServer::publish`] (called from the tracking thread) only encodes one report
//! and appends it to each client's bounded queue, waking its task, so the tracking loop never
//! waits for the network: when a client's queue is full its oldest report is dropped (a newer
//! pose supersedes it) and counted, and a client whose socket takes nothing for
//! [`VrpnConfig::stall_timeout_s`] is dropped. At each wake-up a client's task writes
//! everything queued since the last one in one write (or UDP datagrams of eight reports).
//!
//! What a peer can make the server spend is bounded: at most [`VrpnConfig::max_clients`]
//! connections (one task and one report queue each); of those at most
//! [`VrpnConfig::max_handshakes`] that have not sent their cookie yet — a new connection
//! beyond that closes the oldest of them, so idle connections cannot lock real clients out;
//! a peer gets our descriptions and reports only after its valid cookie. A UDP connection
//! request is answered only by connecting to the datagram's own source address (another
//! address in its text is ignored), at most [`VrpnConfig::callbacks_per_s`] per source
//! address, and UDP reports go only to the TCP peer's own address. Repeated log lines (refused
//! connections, junk datagrams, failed call-backs) are coalesced: at most one line per kind per
//! [`LOG_INTERVAL`], with the count of those held back.

use std::collections::{BTreeSet, VecDeque};
use std::io::ErrorKind;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, TcpListener, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::Notify;

use super::wire::{self, Timestamp};
use hiball_models::{Error, Result};

/// The default VRPN port, TCP and UDP (§1).
pub const DEFAULT_PORT: u16 = hiball_io::site::ServerOptions::DEFAULT_VRPN_PORT;

/// Our sender ID for the device (we announce only one sender).
const SENDER_DEVICE: i32 = 0;
/// Our type IDs, in the order we describe them.
const TYPE_POS_QUAT: i32 = 0;
const TYPE_VELOCITY: i32 = 1;
const TYPE_PONG: i32 = 2;

/// Bytes of one published report on the wire: a Pos_Quat and a Velocity message.
const REPORT_LEN: usize = wire::POS_QUAT_MSG_LEN + wire::VELOCITY_MSG_LEN;
/// Pending control messages (pongs) per client beyond which further pongs are dropped: a stock
/// client has one ping outstanding per remote object (5 for `vrpn_print_devices`, §8).
const MAX_CONTROL_QUEUE: usize = 64;
/// Pause after a failed accept or UDP receive (out of descriptors and the like).
const POLL: Duration = Duration::from_millis(50);
/// A call-back connect not answered within this fails.
const CALLBACK_TIMEOUT: Duration = Duration::from_secs(1);
/// Call-back connects running at once; UDP requests beyond that wait for the client's re-send.
/// Chosen: 8, as a real client is called back within a millisecond on a LAN.
pub const MAX_CALLBACKS_IN_FLIGHT: usize = 8;
/// A repeated log line of one kind is written at most once per this interval. Chosen: 10 s.
pub const LOG_INTERVAL: Duration = Duration::from_secs(10);

/// A log sink: one line per call, no trailing newline.
pub type LogFn = Arc<dyn Fn(&str) + Send + Sync>;

/// Settings of a [`VrpnServer`].
#[derive(Clone)]
pub struct VrpnConfig {
    /// Device (sender) name clients open as `NAME@host` (§1). Default `Tracker0`.
    pub device: String,
    /// Reports kept per client while its socket is busy; older ones are dropped. Default 256:
    /// chosen, because at the 2 kHz estimate rate that is 0.13 s of poses, more than any
    /// useful latency, at 256 × 184 B = 47 kB per client.
    pub queue_capacity: usize,
    /// A TCP write blocked this long drops the client (it stopped reading), seconds. Default
    /// 5 s: chosen, longer than any scheduling hiccup, short enough to free the slot.
    pub stall_timeout_s: f64,
    /// The peer's cookie must arrive within this, seconds. Default 10 s (chosen: generous).
    pub handshake_timeout_s: f64,
    /// Time over which the velocity report's rotation quaternion applies (§10.2), seconds.
    /// Default 0.01 s: chosen, because |ω|·dt stays far below π for any human motion
    /// (≤ 50 rad/s) while the increment is still well resolved in f64.
    pub velocity_quat_dt_s: f64,
    /// Send reports by UDP to clients that announced a UDP port (default mode, §10.4), as the
    /// stock server does. Default true; false sends everything on TCP (also compatible).
    pub use_udp: bool,
    /// Where log lines go. Default: standard error, prefixed `hiball vrpn: `.
    pub log: LogFn,
    /// Measure latency: for reports given to [`VrpnServer::publish_stamped`],
    /// keep the time from their measurement's arrival to the moment their bytes were handed to
    /// each client's socket (see [`VrpnServer::take_latency_samples_s`]). Default false; when
    /// on it costs one clock read per write batch.
    pub measure_latency: bool,
    /// TCP connections served at once (call-backs and `tcp://` clients, handshaking or not);
    /// more are closed at once and counted. Default 128: chosen, far more applications than a
    /// lab runs, while the cost stays bounded (one task and a 47 kB queue each).
    pub max_clients: usize,
    /// Of those, connections that have not sent their cookie yet; a new one beyond this closes
    /// the oldest of them. Default 16: chosen, as a stock client sends its cookie at once, so
    /// only idle or hostile connections wait here.
    pub max_handshakes: usize,
    /// UDP call-backs per second to one source address (burst: twice that). Default 20:
    /// chosen, a stock client re-sends its request once a second until called back, and a lab
    /// host may start a handful of clients at once.
    pub callbacks_per_s: f64,
    /// Threads of the server's runtime, serving every connection. Default 1: chosen by
    /// measurement (`scripts/eval/load_churn.sh`), see docs/decisions.md.
    pub worker_threads: usize,
}

impl Default for VrpnConfig {
    fn default() -> Self {
        VrpnConfig {
            device: hiball_io::site::ServerOptions::DEFAULT_VRPN_DEVICE.into(),
            queue_capacity: 256,
            stall_timeout_s: 5.0,
            handshake_timeout_s: 10.0,
            velocity_quat_dt_s: 0.01,
            use_udp: true,
            log: Arc::new(|line: &str| eprintln!("hiball vrpn: {line}")),
            measure_latency: false,
            max_clients: 128,
            max_handshakes: 16,
            callbacks_per_s: 20.0,
            worker_threads: 1,
        }
    }
}

impl std::fmt::Debug for VrpnConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VrpnConfig")
            .field("device", &self.device)
            .field("queue_capacity", &self.queue_capacity)
            .field("stall_timeout_s", &self.stall_timeout_s)
            .field("handshake_timeout_s", &self.handshake_timeout_s)
            .field("velocity_quat_dt_s", &self.velocity_quat_dt_s)
            .field("use_udp", &self.use_udp)
            .field("measure_latency", &self.measure_latency)
            .field("max_clients", &self.max_clients)
            .field("max_handshakes", &self.max_handshakes)
            .field("callbacks_per_s", &self.callbacks_per_s)
            .field("worker_threads", &self.worker_threads)
            .finish()
    }
}

/// One estimate of one sensor (HiBall), as published.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerReport {
    /// Sensor number: one per HiBall, 0-based, small and dense (§10.3).
    pub sensor: u16,
    /// Time of the estimate, seconds since the Unix epoch (clients such as `vrpn_client_ros`
    /// use it, §5).
    pub t_unix_s: f64,
    /// Position in the world frame, metres.
    pub position_m: [f64; 3],
    /// Orientation `world_from_ball`, unit quaternion x, y, z, w.
    pub quat_xyzw: [f64; 4],
    /// Linear velocity in the world frame, m/s.
    pub velocity_m_per_s: [f64; 3],
    /// Angular velocity in the world frame, rad/s; sent as the rotation over
    /// [`VrpnConfig::velocity_quat_dt_s`].
    pub angular_velocity_rad_per_s: [f64; 3],
}

/// How a client reached us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClientMode {
    /// It sent a UDP connection request and we connected back (§3.1).
    UdpRequest,
    /// It connected to our TCP port (`tcp://` names, §3.2).
    TcpOnly,
}

/// Counters of the whole server.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Clients connected now.
    pub clients: usize,
    /// Clients that ever connected.
    pub clients_total: u64,
    /// Clients dropped for malformed bytes, a bad cookie or a stalled socket.
    pub clients_dropped: u64,
    /// Reports passed to [`VrpnServer::publish`].
    pub reports_published: u64,
    /// Reports (one sensor's Pos_Quat + Velocity) dropped from full client queues.
    pub reports_dropped: u64,
    /// UDP datagrams that were not a valid connection request (ignored).
    pub bad_requests: u64,
    /// TCP connections closed at once because [`VrpnConfig::max_clients`] were open, or
    /// closed unhandshaken to make room ([`VrpnConfig::max_handshakes`]).
    pub clients_refused: u64,
    /// Valid UDP connection requests not called back: over [`VrpnConfig::callbacks_per_s`]
    /// from their source address, or with
    /// [`MAX_CALLBACKS_IN_FLIGHT`] connects running.
    pub callbacks_refused: u64,
}

/// Counters of one connected client.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClientStats {
    /// The client's TCP address.
    pub peer: SocketAddr,
    /// How it connected.
    pub mode: ClientMode,
    /// Reports waiting in its queue now (≤ [`VrpnConfig::queue_capacity`]).
    pub queued: usize,
    /// Reports written to it (TCP or UDP).
    pub reports_sent: u64,
    /// Reports dropped because its queue was full.
    pub reports_dropped: u64,
    /// Where its reports go by UDP, if it announced a port (§7.3).
    pub udp_target: Option<SocketAddrV4>,
    /// Its valid cookie arrived: it is sent reports (none before).
    pub handshaken: bool,
}

/// One encoded report and, when latency is measured, its measurement's arrival.
type Queued = ([u8; REPORT_LEN], Option<Instant>);

/// Latency samples kept at most (then further ones are counted, not kept): 2^20, chosen, about
/// 8 minutes of one client at 2 kHz, 8 MB.
const MAX_LATENCY_SAMPLES: usize = 1 << 20;

struct Queue {
    reports: VecDeque<Queued>,
    control: VecDeque<Vec<u8>>,
}

struct Client {
    peer: SocketAddr,
    mode: ClientMode,
    /// The call-back target (UDP-request mode), removed from the in-progress set at the end.
    request_key: Option<SocketAddrV4>,
    queue: Mutex<Queue>,
    /// Work for the writer: a report or a pong queued, or the peer's cookie arrived.
    wake: Notify,
    /// End the client's task ([`Client::close`]).
    cancel: Notify,
    /// Closed, or closing: no more reports are queued and no more log lines written for it.
    closed: AtomicBool,
    /// The peer's valid cookie arrived: only then does it get descriptions and reports.
    ready: AtomicBool,
    udp_target: Mutex<Option<SocketAddrV4>>,
    reports_sent: AtomicU64,
    reports_dropped: AtomicU64,
}

struct Shared {
    config: VrpnConfig,
    local_ip: Ipv4Addr,
    stop: AtomicBool,
    clients: Mutex<Vec<Arc<Client>>>,
    /// Call-back targets connected or being connected to (§3.1: ignore duplicate requests).
    requests: Mutex<BTreeSet<SocketAddrV4>>,
    clients_total: AtomicU64,
    clients_dropped: AtomicU64,
    reports_published: AtomicU64,
    reports_dropped: AtomicU64,
    bad_requests: AtomicU64,
    clients_refused: AtomicU64,
    callbacks_refused: AtomicU64,
    callbacks_in_flight: std::sync::atomic::AtomicUsize,
    /// Arrival-to-socket latencies, nanoseconds (when `config.measure_latency`).
    latency_ns: Mutex<Vec<u64>>,
    /// Coalesced log lines by kind.
    log_limit: RateLog,
}

/// Log lines of a kind at most once per [`LOG_INTERVAL`]; those held back are counted and the
/// count is told with the next line of that kind.
#[derive(Default)]
pub(crate) struct RateLog {
    kinds: Mutex<std::collections::HashMap<&'static str, (Instant, u64)>>,
}

impl RateLog {
    /// The line to write now for `kind` (with the count held back since the last one), or
    /// `None` if one of that kind was written within [`LOG_INTERVAL`].
    pub(crate) fn admit(&self, kind: &'static str, line: &str) -> Option<String> {
        let now = Instant::now();
        let mut kinds = lock(&self.kinds);
        match kinds.get_mut(kind) {
            Some((last, held)) if now.duration_since(*last) < LOG_INTERVAL => {
                *held += 1;
                None
            }
            Some((last, held)) => {
                let n = std::mem::take(held);
                *last = now;
                Some(if n > 0 { format!("{line} ({n} more like this in the last {} s, not logged)", LOG_INTERVAL.as_secs()) } else { line.to_string() })
            }
            None => {
                kinds.insert(kind, (now, 0));
                Some(line.to_string())
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking thread cannot leave these structures half-updated in a harmful way.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    fn log(&self, line: &str) {
        (self.config.log)(line);
    }
    /// Log `line`, coalesced with others of `kind` (see [`RateLog`]).
    fn log_limited(&self, kind: &'static str, line: &str) {
        if let Some(l) = self.log_limit.admit(kind, line) {
            self.log(&l);
        }
    }
}

/// A running VRPN tracker server (TCP and UDP on one port, §2). Dropping it shuts it down.
///
/// # Example
/// ```
/// use std::net::Ipv4Addr;
/// use hiball_server::{TrackerReport, VrpnServer};
///
/// let server = VrpnServer::bind(Ipv4Addr::LOCALHOST, 0)?; // any free port
/// println!("VRPN on Tracker0@localhost:{}", server.port());
/// server.publish(&TrackerReport {
///     sensor: 0,
///     t_unix_s: 1.8e9,
///     position_m: [1.0, 2.0, 1.6],
///     quat_xyzw: [0.0, 0.0, 0.0, 1.0],
///     velocity_m_per_s: [0.0; 3],
///     angular_velocity_rad_per_s: [0.0; 3],
/// })?;
/// assert_eq!(server.stats().reports_published, 1);
/// server.shutdown();
/// # Ok::<(), hiball_models::Error>(())
/// ```
pub struct VrpnServer {
    shared: Arc<Shared>,
    local: SocketAddrV4,
    velocity_dt_s: f64,
    runtime: Option<tokio::runtime::Runtime>,
}

impl VrpnServer {
    /// Bind TCP and UDP on `addr:port` (port 0: any free port, the same for both; see
    /// [`VrpnServer::port`]) with the default [`VrpnConfig`], and start serving.
    pub fn bind(addr: Ipv4Addr, port: u16) -> Result<Self> {
        Self::bind_with(addr, port, VrpnConfig::default())
    }

    /// As [`VrpnServer::bind`], with a configuration.
    pub fn bind_with(addr: Ipv4Addr, port: u16, config: VrpnConfig) -> Result<Self> {
        wire::name_payload(&config.device)?;
        if config.queue_capacity == 0 {
            return Err(Error::invalid("queue_capacity", "must be at least 1"));
        }
        if config.max_clients == 0 || config.max_handshakes == 0 {
            return Err(Error::invalid("max_clients", "max_clients and max_handshakes must be at least 1"));
        }
        if !(1..=64).contains(&config.worker_threads) {
            return Err(Error::invalid("worker_threads", format!("{} is not between 1 and 64", config.worker_threads)));
        }
        if !(config.callbacks_per_s > 0.0 && config.callbacks_per_s.is_finite()) {
            return Err(Error::invalid("callbacks_per_s", format!("{} is not a positive rate", config.callbacks_per_s)));
        }
        for (what, v) in [
            ("stall_timeout_s", config.stall_timeout_s),
            ("handshake_timeout_s", config.handshake_timeout_s),
            ("velocity_quat_dt_s", config.velocity_quat_dt_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::invalid(what, format!("{v} is not a positive number of seconds")));
            }
        }
        let io = |e| Error::io(format!("VRPN {addr}:{port}"), e);
        // Both sockets on the same port number; with port 0 the UDP bind can collide with
        // another socket, so retry with a new TCP port a few times.
        let mut attempt = 0;
        let (listener, udp) = loop {
            let listener = TcpListener::bind(SocketAddrV4::new(addr, port)).map_err(io)?;
            let bound = listener.local_addr().map_err(io)?.port();
            match UdpSocket::bind(SocketAddrV4::new(addr, bound)) {
                Ok(udp) => break (listener, udp),
                Err(_) if port == 0 && attempt < 10 => attempt += 1,
                Err(e) => return Err(io(e)),
            }
        };
        let local = match listener.local_addr().map_err(io)? {
            SocketAddr::V4(a) => a,
            SocketAddr::V6(_) => return Err(Error::invalid("VRPN address", "IPv4 only (§0)")),
        };
        listener.set_nonblocking(true).map_err(io)?;
        udp.set_nonblocking(true).map_err(io)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(config.worker_threads)
            .thread_name("vrpn")
            .enable_all()
            .build()
            .map_err(io)?;
        let (listener, udp) = {
            let _in_runtime = runtime.enter();
            (tokio::net::TcpListener::from_std(listener).map_err(io)?, tokio::net::UdpSocket::from_std(udp).map_err(io)?)
        };
        let velocity_dt_s = config.velocity_quat_dt_s;
        let shared = Arc::new(Shared {
            config,
            local_ip: addr,
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            requests: Mutex::new(BTreeSet::new()),
            clients_total: AtomicU64::new(0),
            clients_dropped: AtomicU64::new(0),
            reports_published: AtomicU64::new(0),
            reports_dropped: AtomicU64::new(0),
            bad_requests: AtomicU64::new(0),
            clients_refused: AtomicU64::new(0),
            callbacks_refused: AtomicU64::new(0),
            callbacks_in_flight: std::sync::atomic::AtomicUsize::new(0),
            latency_ns: Mutex::new(Vec::new()),
            log_limit: RateLog::default(),
        });
        runtime.spawn(accept_loop(shared.clone(), listener));
        runtime.spawn(request_loop(shared.clone(), udp));
        Ok(VrpnServer { shared, local, velocity_dt_s, runtime: Some(runtime) })
    }

    /// The port both sockets are bound to.
    pub fn port(&self) -> u16 {
        self.local.port()
    }

    /// The TCP listening address.
    pub fn local_addr(&self) -> SocketAddrV4 {
        self.local
    }

    /// Queue one sensor's report for every connected client: a `Pos_Quat` and a `Velocity`
    /// message with the report's time stamp (§10). Never waits on the network (a short lock of
    /// each client's queue, and a wake-up of its task); allocation-free.
    /// Errors only on a non-finite value.
    pub fn publish(&self, r: &TrackerReport) -> Result<()> {
        self.publish_at(r, None)
    }

    /// [`VrpnServer::publish`] for a report whose measurement arrived at the host at `arrived`
    /// (after `Hardware::measure` returned): with [`VrpnConfig::measure_latency`] on, the time
    /// from then until its bytes are written to each client's socket is kept.
    pub fn publish_stamped(&self, r: &TrackerReport, arrived: Instant) -> Result<()> {
        self.publish_at(r, Some(arrived))
    }

    /// The latencies measured since the last call (one per report and client), seconds, in
    /// the order they were taken; at most 2^20 are kept between calls.
    pub fn take_latency_samples_s(&self) -> Vec<f64> {
        std::mem::take(&mut *lock(&self.shared.latency_ns)).into_iter().map(|ns| ns as f64 * 1e-9).collect()
    }

    fn publish_at(&self, r: &TrackerReport, arrived: Option<Instant>) -> Result<()> {
        let all = r
            .position_m
            .iter()
            .chain(&r.quat_xyzw)
            .chain(&r.velocity_m_per_s)
            .chain(&r.angular_velocity_rad_per_s);
        if all.clone().any(|x| !x.is_finite()) || !r.t_unix_s.is_finite() {
            return Err(Error::invalid("VRPN report", format!("non-finite value in {r:?}")));
        }
        let bytes = encode_report(r, self.velocity_dt_s)?;
        self.shared.reports_published.fetch_add(1, Ordering::Relaxed);
        let clients = lock(&self.shared.clients);
        for c in clients.iter() {
            if !c.ready.load(Ordering::Acquire) || c.is_closed() {
                continue; // no reports before the peer's cookie, nor to a client closing
            }
            let mut q = lock(&c.queue);
            if q.reports.len() >= self.shared.config.queue_capacity {
                q.reports.pop_front();
                c.reports_dropped.fetch_add(1, Ordering::Relaxed);
                self.shared.reports_dropped.fetch_add(1, Ordering::Relaxed);
            }
            q.reports.push_back((bytes, arrived));
            drop(q);
            c.wake.notify_one();
        }
        Ok(())
    }

    /// Server-wide counters.
    pub fn stats(&self) -> ServerStats {
        let s = &self.shared;
        ServerStats {
            clients: lock(&s.clients).len(),
            clients_total: s.clients_total.load(Ordering::Relaxed),
            clients_dropped: s.clients_dropped.load(Ordering::Relaxed),
            reports_published: s.reports_published.load(Ordering::Relaxed),
            reports_dropped: s.reports_dropped.load(Ordering::Relaxed),
            bad_requests: s.bad_requests.load(Ordering::Relaxed),
            clients_refused: s.clients_refused.load(Ordering::Relaxed),
            callbacks_refused: s.callbacks_refused.load(Ordering::Relaxed),
        }
    }

    /// Per-client counters, in connection order.
    pub fn clients(&self) -> Vec<ClientStats> {
        lock(&self.shared.clients)
            .iter()
            .map(|c| ClientStats {
                peer: c.peer,
                mode: c.mode,
                queued: lock(&c.queue).reports.len(),
                reports_sent: c.reports_sent.load(Ordering::Relaxed),
                reports_dropped: c.reports_dropped.load(Ordering::Relaxed),
                udp_target: *lock(&c.udp_target),
                handshaken: c.ready.load(Ordering::Acquire),
            })
            .collect()
    }

    /// Stop: close every client connection and both sockets, and stop the runtime's threads.
    pub fn shutdown(self) {
        // Drop does the work.
    }

    fn stop(&mut self) {
        let s = &self.shared;
        s.stop.store(true, Ordering::SeqCst);
        for c in lock(&s.clients).iter() {
            c.close();
        }
        // Dropping the tasks drops their sockets: every connection, the listener and the UDP
        // socket are closed when this returns (no task blocks, so none is waited for long).
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(Duration::from_secs(1));
        }
        lock(&s.clients).clear();
        lock(&s.requests).clear();
    }
}

impl Drop for VrpnServer {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The rotation over `dt_s` at angular velocity `w` (rad/s), as a unit quaternion x, y, z, w.
fn rotation_over(w: [f64; 3], dt_s: f64) -> [f64; 4] {
    let angle = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt() * dt_s;
    if angle < 1e-300 {
        return [0.0, 0.0, 0.0, 1.0];
    }
    let s = (0.5 * angle).sin() * dt_s / angle;
    [w[0] * s, w[1] * s, w[2] * s, (0.5 * angle).cos()]
}

fn encode_report(r: &TrackerReport, dt_s: f64) -> Result<[u8; REPORT_LEN]> {
    let time = Timestamp::from_unix_s(r.t_unix_s);
    let sensor = r.sensor as i32;
    let mut out = [0u8; REPORT_LEN];
    let mut pq = [0u8; wire::POS_QUAT_MSG_LEN];
    wire::write_pos_quat_message(
        &mut pq,
        time,
        SENDER_DEVICE,
        TYPE_POS_QUAT,
        0,
        &wire::PosQuat { sensor, position_m: r.position_m, quat_xyzw: r.quat_xyzw },
    )?;
    let mut vq = [0u8; wire::VELOCITY_MSG_LEN];
    wire::write_vel_quat_message(
        &mut vq,
        time,
        SENDER_DEVICE,
        TYPE_VELOCITY,
        0,
        &wire::VelQuat {
            sensor,
            linear: r.velocity_m_per_s,
            quat_xyzw: rotation_over(r.angular_velocity_rad_per_s, dt_s),
            dt_s,
        },
    )?;
    out[..wire::POS_QUAT_MSG_LEN].copy_from_slice(&pq);
    out[wire::POS_QUAT_MSG_LEN..].copy_from_slice(&vq);
    Ok(out)
}

async fn accept_loop(shared: Arc<Shared>, listener: tokio::net::TcpListener) {
    loop {
        match listener.accept().await {
            Ok((stream, peer)) => {
                start_client(&shared, stream, peer, ClientMode::TcpOnly, None);
                // Let the new client's task send our cookie before the next accept: a burst of
                // connections would otherwise all be accepted before any could answer, and the
                // handshake cap would close real clients among them.
                tokio::task::yield_now().await;
            }
            Err(e) => {
                // Out of descriptors and the like: wait a little rather than spin.
                shared.log_limited("accept", &format!("TCP accept failed: {e}"));
                tokio::time::sleep(POLL).await;
            }
        }
    }
}

async fn request_loop(shared: Arc<Shared>, udp: tokio::net::UdpSocket) {
    let mut buf = [0u8; 1500];
    // Call-back allowance per source address: (tokens, last refill).
    let mut buckets: std::collections::HashMap<Ipv4Addr, (f64, Instant)> = std::collections::HashMap::new();
    let rate = shared.config.callbacks_per_s;
    loop {
        let (n, from) = match udp.recv_from(&mut buf).await {
            Ok(x) => x,
            // ICMP port-unreachable from an earlier send and the like: not ours to act on.
            Err(e) if matches!(e.kind(), ErrorKind::ConnectionReset | ErrorKind::ConnectionRefused | ErrorKind::Interrupted) => continue,
            Err(e) => {
                shared.log_limited("udp-receive", &format!("UDP receive failed: {e}"));
                tokio::time::sleep(POLL).await;
                continue;
            }
        };
        let (host, port) = match wire::parse_connection_request(&buf[..n]) {
            Ok(x) => x,
            Err(e) => {
                shared.bad_requests.fetch_add(1, Ordering::Relaxed);
                let text = String::from_utf8_lossy(&buf[..n.min(64)]);
                shared.log_limited("bad-datagram", &format!("ignoring UDP datagram {text:?} from {from}: {e}"));
                continue;
            }
        };
        let from_ip = match from {
            SocketAddr::V4(a) => *a.ip(),
            SocketAddr::V6(_) => continue,
        };
        // The stock server connects to the host in the text (§3.1). We connect only to the
        // datagram's own source address, so that nobody can point us at a third host: an
        // address in the text that differs is ignored (and logged); a stock client's listener
        // takes any address, so it is reached at its source address all the same.
        let named = match host.parse::<Ipv4Addr>() {
            Ok(ip) => Some(ip),
            Err(_) if host.eq_ignore_ascii_case("localhost") => Some(Ipv4Addr::LOCALHOST),
            Err(_) => None,
        };
        if named.is_some_and(|ip| ip != from_ip) {
            shared.log_limited("foreign-callback", &format!("UDP connection request from {from} names another host, {host}:{port}: calling back {from_ip}:{port}, the requester, instead"));
        }
        let target = SocketAddrV4::new(from_ip, port);
        if lock(&shared.requests).contains(&target) {
            continue; // already connected or connecting: the client re-sends until called back
        }
        // Rate: a token bucket per source address (burst of two seconds' worth).
        let now = Instant::now();
        if buckets.len() > 4096 {
            buckets.retain(|_, (_, t)| now.duration_since(*t).as_secs_f64() * rate < 2.0 * rate);
        }
        let (tokens, last) = buckets.entry(from_ip).or_insert((2.0 * rate, now));
        *tokens = (*tokens + now.duration_since(*last).as_secs_f64() * rate).min(2.0 * rate);
        *last = now;
        let in_flight = shared.callbacks_in_flight.load(Ordering::SeqCst);
        if *tokens < 1.0 || in_flight >= MAX_CALLBACKS_IN_FLIGHT {
            shared.callbacks_refused.fetch_add(1, Ordering::Relaxed);
            shared.log_limited("callback-rate", &format!("not calling back {target} (UDP request from {from}): over {rate} call-backs a second from that address or {MAX_CALLBACKS_IN_FLIGHT} under way"));
            continue;
        }
        *tokens -= 1.0;
        if !lock(&shared.requests).insert(target) {
            continue;
        }
        shared.callbacks_in_flight.fetch_add(1, Ordering::SeqCst);
        let s = shared.clone();
        tokio::spawn(async move {
            let result = match tokio::time::timeout(CALLBACK_TIMEOUT, tokio::net::TcpStream::connect(target)).await {
                Ok(r) => r,
                Err(_) => Err(std::io::Error::new(ErrorKind::TimedOut, format!("no answer within {} s", CALLBACK_TIMEOUT.as_secs_f64()))),
            };
            s.callbacks_in_flight.fetch_sub(1, Ordering::SeqCst);
            match result {
                Ok(stream) => {
                    let peer = stream.peer_addr().unwrap_or(target.into());
                    start_client(&s, stream, peer, ClientMode::UdpRequest, Some(target));
                }
                Err(e) => {
                    lock(&s.requests).remove(&target);
                    s.log_limited("callback-failed", &format!("could not connect back to {target} (UDP request from {from}): {e}"));
                }
            }
        });
    }
}

impl Client {
    /// End the client's task (it closes the socket); idempotent.
    fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
        self.cancel.notify_one();
    }
    fn is_closed(&self) -> bool {
        self.closed.load(Ordering::SeqCst)
    }
}

/// Admit a connection (within [`VrpnConfig::max_clients`] and [`VrpnConfig::max_handshakes`])
/// and start its task. Runs on the runtime.
fn start_client(shared: &Arc<Shared>, stream: tokio::net::TcpStream, peer: SocketAddr, mode: ClientMode, request_key: Option<SocketAddrV4>) {
    let forget_request = || {
        if let Some(k) = request_key {
            lock(&shared.requests).remove(&k);
        }
    };
    if let Err(e) = stream.set_nodelay(true) {
        shared.log_limited("socket-setup", &format!("client {peer}: socket setup failed: {e}"));
        forget_request();
        return;
    }
    let client = Arc::new(Client {
        peer,
        mode,
        request_key,
        queue: Mutex::new(Queue {
            reports: VecDeque::with_capacity(shared.config.queue_capacity),
            control: VecDeque::new(),
        }),
        wake: Notify::new(),
        cancel: Notify::new(),
        closed: AtomicBool::new(false),
        ready: AtomicBool::new(false),
        udp_target: Mutex::new(None),
        reports_sent: AtomicU64::new(0),
        reports_dropped: AtomicU64::new(0),
    });
    {
        let mut clients = lock(&shared.clients);
        if shared.stop.load(Ordering::SeqCst) {
            drop(clients);
            forget_request();
            return;
        }
        let refuse = |why: String| {
            shared.clients_refused.fetch_add(1, Ordering::Relaxed);
            shared.log_limited("refused", &why);
        };
        if clients.len() >= shared.config.max_clients {
            drop(clients);
            refuse(format!("refusing connection from {peer}: {} clients connected, the most allowed", shared.config.max_clients));
            forget_request();
            return; // dropping the stream closes it
        }
        // Make room among the connections that have not sent their cookie: close the oldest.
        let waiting: Vec<&Arc<Client>> = clients.iter().filter(|c| !c.ready.load(Ordering::Acquire) && !c.is_closed()).collect();
        if waiting.len() >= shared.config.max_handshakes {
            let oldest = waiting[0];
            refuse(format!("closing {} (no VRPN cookie yet) to make room: {} connections waiting for their cookie, the most allowed", oldest.peer, shared.config.max_handshakes));
            oldest.close();
        }
        clients.push(client.clone());
    }
    shared.clients_total.fetch_add(1, Ordering::Relaxed);
    tokio::spawn(serve_client(shared.clone(), client, stream));
}

/// One client's task: its reader and writer run as two futures of this one task; whichever
/// ends first (end of stream, bad bytes, a stalled write, [`Client::close`]) ends the other.
async fn serve_client(shared: Arc<Shared>, c: Arc<Client>, stream: tokio::net::TcpStream) {
    let (reader, writer) = stream.into_split();
    let outcome = tokio::select! {
        biased;
        _ = c.cancel.notified() => None,
        r = read_loop(&shared, &c, reader) => Some(r.map_err(WriteEnd::Drop)),
        w = write_loop(&shared, &c, writer) => Some(w),
    };
    // The socket halves are dropped here: the connection closes.
    match outcome {
        // Closed by us (making room, shutting down): told where it was decided.
        None => {}
        Some(Err(WriteEnd::Drop(why))) => drop_client(&shared, &c, &why),
        // The peer closed its end (end of stream, reset, broken pipe): a normal disconnect (§13).
        Some(Ok(())) | Some(Err(WriteEnd::Gone)) => {
            if !c.closed.swap(true, Ordering::SeqCst) && !shared.stop.load(Ordering::SeqCst) {
                shared.log(&format!("client {} disconnected", c.peer));
            }
        }
    }
    c.closed.store(true, Ordering::SeqCst);
    forget_client(&shared, &c);
}

/// Drop a client for a reason (bad bytes, stalled socket): one log line, counted.
fn drop_client(shared: &Shared, c: &Client, why: &str) {
    if c.closed.swap(true, Ordering::SeqCst) || shared.stop.load(Ordering::SeqCst) {
        return; // already closed (by us, to make room or shutting down)
    }
    shared.clients_dropped.fetch_add(1, Ordering::Relaxed);
    shared.log(&format!("client {} dropped: {why}", c.peer));
}

fn forget_client(shared: &Shared, c: &Arc<Client>) {
    lock(&shared.clients).retain(|x| !Arc::ptr_eq(x, c));
    if let Some(k) = c.request_key {
        lock(&shared.requests).remove(&k);
    }
}

/// The messages a client gets right after our cookie (§8 steps 4-5): our sender and types.
fn descriptions(device: &str) -> Result<Vec<u8>> {
    let t = Timestamp::now();
    let mut out = Vec::new();
    wire::encode_sender_description(&mut out, t, SENDER_DEVICE, device, 0)?;
    wire::encode_type_description(&mut out, t, TYPE_POS_QUAT, wire::TYPE_POS_QUAT, 0)?;
    wire::encode_type_description(&mut out, t, TYPE_VELOCITY, wire::TYPE_VELOCITY, 0)?;
    wire::encode_type_description(&mut out, t, TYPE_PONG, wire::TYPE_PONG, 0)?;
    Ok(out)
}

/// Why a writer stopped early.
enum WriteEnd {
    /// The peer went away (reset, broken pipe): a disconnect.
    Gone,
    /// The client is dropped for this reason.
    Drop(String),
}

/// Write all of `bytes`, or tell why not: a write that does not finish within the stall
/// timeout drops the client (it stopped reading).
async fn write_tcp(shared: &Shared, stream: &mut tokio::net::tcp::OwnedWriteHalf, bytes: &[u8]) -> std::result::Result<(), WriteEnd> {
    let stall = Duration::from_secs_f64(shared.config.stall_timeout_s.min(1e6));
    match tokio::time::timeout(stall, stream.write_all(bytes)).await {
        Ok(Ok(())) => Ok(()),
        Err(_) => Err(WriteEnd::Drop(format!("TCP write stalled for {} s (client not reading)", shared.config.stall_timeout_s))),
        // The client closed its end: a normal disconnect, not a fault (§13).
        Ok(Err(e)) if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted) => Err(WriteEnd::Gone),
        Ok(Err(e)) => Err(WriteEnd::Drop(format!("TCP write failed: {e}"))),
    }
}

/// Our cookie; after the peer's, our descriptions; then, at every wake-up, everything queued
/// since the last one in one write (pongs and reports by TCP, or reports by UDP in datagrams of
/// eight). Returns `Ok` only when the peer closed its end first.
async fn write_loop(shared: &Shared, c: &Client, mut stream: tokio::net::tcp::OwnedWriteHalf) -> std::result::Result<(), WriteEnd> {
    let bug = |e: Error| WriteEnd::Drop(e.to_string());
    let cookie = wire::cookie(0).map_err(bug)?;
    write_tcp(shared, &mut stream, &cookie).await?;
    // Nothing more until the peer's valid cookie (§8): a peer that never sends one costs us
    // the 24 bytes of ours.
    while !c.ready.load(Ordering::Acquire) {
        c.wake.notified().await;
    }
    let mut tcp = descriptions(&shared.config.device).map_err(bug)?;
    let mut tcp_seq = 0u32;
    let mut udp_seq = 0u32;
    let mut udp: Option<(UdpSocket, SocketAddrV4)> = None;
    let mut udp_batch: Vec<u8> = Vec::with_capacity(wire::MAX_DATAGRAM_LEN);
    let mut reports: Vec<Queued> = Vec::with_capacity(shared.config.queue_capacity);
    let note_latency = |sent: &[Queued]| {
        if shared.config.measure_latency {
            let now = Instant::now();
            let mut l = lock(&shared.latency_ns);
            for (_, arrived) in sent {
                if let Some(a) = arrived {
                    if l.len() < MAX_LATENCY_SAMPLES {
                        l.push(now.saturating_duration_since(*a).as_nanos() as u64);
                    }
                }
            }
        }
    };
    loop {
        let target = if shared.config.use_udp && !reports.is_empty() { *lock(&c.udp_target) } else { None };
        if target.is_none() {
            // By TCP: pongs and reports in one write.
            for (r, _) in &reports {
                tcp.extend_from_slice(r);
            }
        }
        if !tcp.is_empty() {
            wire::stamp_sequence(&mut tcp, &mut tcp_seq).map_err(bug)?;
            write_tcp(shared, &mut stream, &tcp).await?;
            tcp.clear();
            if target.is_none() && !reports.is_empty() {
                c.reports_sent.fetch_add(reports.len() as u64, Ordering::Relaxed);
                note_latency(&reports);
            }
        }
        if let Some(t) = target {
            if udp.as_ref().map(|(_, a)| *a) != Some(t) {
                udp = open_udp(shared.local_ip, t).map_err(|e| WriteEnd::Drop(format!("UDP socket to {t}: {e}"))).map(Some)?;
            }
            if let Some((sock, _)) = &udp {
                // 8 reports of 184 bytes fill one 1472-byte datagram exactly (§5).
                for chunk in reports.chunks(wire::MAX_DATAGRAM_LEN / REPORT_LEN) {
                    udp_batch.clear();
                    for (r, _) in chunk {
                        udp_batch.extend_from_slice(r);
                    }
                    wire::stamp_sequence(&mut udp_batch, &mut udp_seq).map_err(bug)?;
                    // A lost datagram (or a full send buffer) is a lost report, as in VRPN.
                    if sock.send(&udp_batch).is_ok() {
                        c.reports_sent.fetch_add(chunk.len() as u64, Ordering::Relaxed);
                        note_latency(chunk);
                    }
                }
            }
        }
        reports.clear();
        // Wait for work: everything queued by then goes in the next round.
        loop {
            {
                let mut q = lock(&c.queue);
                if !q.reports.is_empty() || !q.control.is_empty() {
                    while let Some(m) = q.control.pop_front() {
                        tcp.extend_from_slice(&m);
                    }
                    reports.extend(q.reports.drain(..));
                    break;
                }
            }
            c.wake.notified().await;
        }
    }
}

fn open_udp(local_ip: Ipv4Addr, target: SocketAddrV4) -> std::io::Result<(UdpSocket, SocketAddrV4)> {
    // From the server's own address (any, if it listens on all), an ephemeral port (§7.3).
    // Non-blocking: a send never waits (a full buffer loses the datagram, as UDP may).
    let sock = UdpSocket::bind(SocketAddrV4::new(local_ip, 0))?;
    sock.connect(target)?;
    sock.set_nonblocking(true)?;
    Ok((sock, target))
}

/// Read the peer's cookie, then its messages: descriptions (kept), its UDP description (our
/// report target), pings (answered), everything else ignored (§8 step 6). Returns `Ok` at the
/// end of the stream.
async fn read_loop(shared: &Shared, c: &Client, mut stream: tokio::net::tcp::OwnedReadHalf) -> std::result::Result<(), String> {
    let mut buf: Vec<u8> = Vec::with_capacity(4096);
    let mut chunk = [0u8; 4096];
    let handshake_deadline = tokio::time::Instant::now() + Duration::from_secs_f64(shared.config.handshake_timeout_s.min(1e6));
    let mut have_cookie = false;
    // The peer's type names by ID; only the ping type matters to us (§9).
    let mut ping_type: Option<i32> = None;
    loop {
        let read = if have_cookie {
            stream.read(&mut chunk).await
        } else {
            match tokio::time::timeout_at(handshake_deadline, stream.read(&mut chunk)).await {
                Ok(r) => r,
                Err(_) => return Err(format!("no VRPN cookie within {} s", shared.config.handshake_timeout_s)),
            }
        };
        let n = match read {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(e) if matches!(e.kind(), ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted) => return Ok(()),
            Err(e) => return Err(format!("TCP read failed: {e}")),
        };
        buf.extend_from_slice(&chunk[..n]);
        let mut at = 0;
        if !have_cookie {
            if buf.len() < wire::COOKIE_LEN {
                continue;
            }
            wire::parse_cookie(&buf[..wire::COOKIE_LEN]).map_err(|e| e.to_string())?;
            have_cookie = true;
            c.ready.store(true, Ordering::Release);
            c.wake.notify_one();
            at = wire::COOKIE_LEN;
        }
        while let Some((m, used)) = wire::next_message(&buf[at..]).map_err(|e| e.to_string())? {
            handle_message(c, &m, &mut ping_type).map_err(|e| e.to_string())?;
            at += used;
        }
        buf.drain(..at);
    }
}

fn handle_message(c: &Client, m: &wire::Message<'_>, ping_type: &mut Option<i32>) -> Result<()> {
    let h = &m.header;
    match h.msg_type {
        wire::SENDER_DESCRIPTION => {
            wire::parse_name_payload(m.payload)?;
        }
        wire::TYPE_DESCRIPTION => {
            let name = wire::parse_name_payload(m.payload)?;
            if name == wire::TYPE_PING {
                *ping_type = Some(h.sender);
            } else if *ping_type == Some(h.sender) {
                *ping_type = None; // the peer re-described that ID as something else
            }
        }
        wire::UDP_DESCRIPTION => {
            let target = wire::parse_udp_description(h, m.payload)?;
            // Only default-mode connections send one (§7.3); honour it only there.
            // Reports go by UDP only to the connection's own peer address, whatever address
            // the description names, so that no one can aim our reports at a third host.
            if c.mode == ClientMode::UdpRequest {
                let ip = match c.peer {
                    SocketAddr::V4(a) => *a.ip(),
                    SocketAddr::V6(_) => return Ok(()),
                };
                *lock(&c.udp_target) = Some(SocketAddrV4::new(ip, target.1));
            }
        }
        t if Some(t) == *ping_type => {
            // One pong from our device sender answers every remote object (§9).
            let mut pong = Vec::with_capacity(wire::HEADER_LEN);
            wire::encode_message(&mut pong, Timestamp::now(), SENDER_DEVICE, TYPE_PONG, 0, &[])?;
            let mut q = lock(&c.queue);
            if q.control.len() < MAX_CONTROL_QUEUE {
                q.control.push_back(pong);
            }
            drop(q);
            c.wake.notify_one();
        }
        _ => {} // log descriptions, text, tracker requests, unknown types: ignored (§8, §12)
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotation_over_dt() {
        let q = rotation_over([0.0, 0.0, 10.0], 0.01);
        let half = 0.05f64;
        assert!((q[2] - half.sin()).abs() < 1e-15 && (q[3] - half.cos()).abs() < 1e-15);
        assert_eq!(rotation_over([0.0; 3], 0.01), [0.0, 0.0, 0.0, 1.0]);
    }
}
