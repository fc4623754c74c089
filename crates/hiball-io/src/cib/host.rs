//! The host side of the CIB protocol: [`CibHost`] implements [`Hardware`] over a byte stream,
//! so the tracker runs unchanged against the in-process simulator or a CIB device in another
//! process.
//!
//! Requests carry sequence numbers and are kept until answered; a request not answered within
//! [`HostConfig::response_timeout_s`], or NAKed by the device, is sent again together with every
//! later one (go-back-N; the device executes each number once and answers repeats from its
//! cache). Corrupt, truncated, duplicated and reordered frames are detected (CRC-32C, COBS, the
//! sequence numbers), counted in [`HostStats`] and recovered from; the first of each kind is
//! logged once. When the link drops, every outstanding request is answered locally as "not
//! seen" (the tracker treats it as a miss), later requests too while the link is down (each
//! taking its cycle's time), and the host reconnects with exponential backoff; on reconnect it
//! brings the device clock forward to its own, so time never runs backwards.

use std::io::{self, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use super::frame::{Feed, FrameDecoder, FrameError, MAX_FRAME, MAX_WIRE};
use super::message::{tether_of, Caps, DeviceCounters, ErrorCode, Hello, MeasureCmd, Message, NakReason, Packet, Sample, VERSION};
use super::{default_log, LogFn, MAX_WINDOW};
use hiball_models::ball::{HiBall, NUM_VIEWS};
use hiball_models::ceiling::{Ceiling, LedAddress};
use hiball_models::device::{Hardware, MeasureRequest, Measurement, Outcome};
use hiball_models::sensor::{self, RawSample, SensorParams};
use hiball_models::{Error, Result};

/// Largest device clock value the host accepts, seconds: a year (chosen; a session's clock starts
/// near 0). A device clock that is not finite or outside `[0, MAX_CLOCK_S]` is refused.
pub const MAX_CLOCK_S: f64 = 365.25 * 86_400.0;

fn clock_ok(t: f64) -> bool {
    t.is_finite() && (0.0..=MAX_CLOCK_S).contains(&t)
}

/// A byte stream the host can talk over: it must support a read timeout, so that lost frames
/// are noticed.
pub trait CibStream: Read + Write {
    /// Make reads return `WouldBlock`/`TimedOut` after `timeout` without data.
    fn set_read_timeout(&mut self, timeout: Option<Duration>) -> io::Result<()>;
}

impl CibStream for TcpStream {
    fn set_read_timeout(&mut self, timeout: Option<Duration>) -> io::Result<()> {
        TcpStream::set_read_timeout(self, timeout)
    }
}

#[cfg(unix)]
impl CibStream for std::os::unix::net::UnixStream {
    fn set_read_timeout(&mut self, timeout: Option<Duration>) -> io::Result<()> {
        std::os::unix::net::UnixStream::set_read_timeout(self, timeout)
    }
}

/// Opens (and re-opens) the link to a device.
pub trait Connector {
    /// The stream type.
    type Stream: CibStream;
    /// Open a new link.
    fn connect(&mut self) -> io::Result<Self::Stream>;
    /// A name for log lines and errors, e.g. `tcp://127.0.0.1:4000`.
    fn describe(&self) -> String;
    /// How long the first connection may take, handshake included, seconds: the host resends
    /// its HELLO until then (a device busy with another host may take it over, §7). `None`:
    /// only the usual `max_retransmits` tries.
    fn connect_timeout_s(&self) -> Option<f64> {
        None
    }
}

/// TCP to `HOST:PORT`, with Nagle's algorithm off (every frame is sent at once).
#[derive(Debug, Clone)]
pub struct TcpConnector {
    address: String,
    timeout: Duration,
}

impl TcpConnector {
    /// How long a connection attempt waits by default, seconds.
    pub const DEFAULT_TIMEOUT_S: f64 = 2.0;

    /// A connector to `address` (`HOST:PORT`) that gives up a connection attempt after
    /// `timeout_s` seconds.
    pub fn new(address: impl Into<String>, timeout_s: f64) -> Result<TcpConnector> {
        if !(timeout_s.is_finite() && timeout_s > 0.0) {
            return Err(Error::invalid("connect timeout", format!("must be finite and > 0, got {timeout_s}")));
        }
        Ok(TcpConnector { address: address.into(), timeout: Duration::from_secs_f64(timeout_s) })
    }
}

impl Connector for TcpConnector {
    type Stream = TcpStream;
    fn connect(&mut self) -> io::Result<TcpStream> {
        let mut last = io::Error::new(io::ErrorKind::NotFound, format!("{} resolves to no address", self.address));
        for addr in self.address.to_socket_addrs()? {
            match TcpStream::connect_timeout(&addr, self.timeout) {
                Ok(s) => {
                    s.set_nodelay(true)?;
                    return Ok(s);
                }
                Err(e) => last = e,
            }
        }
        Err(last)
    }
    fn describe(&self) -> String {
        format!("tcp://{}", self.address)
    }
    fn connect_timeout_s(&self) -> Option<f64> {
        Some(self.timeout.as_secs_f64())
    }
}

/// One already-open stream (a socket pair, a pipe to a child process): it cannot be re-opened,
/// so after a drop the host stays down and answers every request "not seen".
pub struct OnceConnector<S: CibStream> {
    stream: Option<S>,
    name: String,
}

impl<S: CibStream> OnceConnector<S> {
    /// Wrap `stream`, called `name` in logs.
    pub fn new(stream: S, name: impl Into<String>) -> Self {
        OnceConnector { stream: Some(stream), name: name.into() }
    }
}

impl<S: CibStream> Connector for OnceConnector<S> {
    type Stream = S;
    fn connect(&mut self) -> io::Result<S> {
        self.stream.take().ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "a one-shot stream cannot be re-opened"))
    }
    fn describe(&self) -> String {
        self.name.clone()
    }
}

/// Settings of a [`CibHost`].
#[derive(Clone)]
pub struct HostConfig {
    /// Requests to keep outstanding (the device may grant fewer; at most 64). Default 16.
    pub window: u8,
    /// A request unanswered this long is sent again, seconds. Default 50 ms: chosen, ~100 times
    /// a 330 µs measurement cycle plus a loopback round trip, so only a lost frame triggers it.
    pub response_timeout_s: f64,
    /// A request whose answer times out this many times means the link is down (resends after
    /// a NAK or a corrupt frame do not count). Default 5: with the 50 ms timeout, a link silent
    /// for a quarter of a second.
    pub max_retransmits: u32,
    /// First wait before reconnecting after a drop, seconds; doubled after every failed attempt.
    /// Default 10 ms (chosen: a restarted device is usually back within milliseconds).
    pub backoff_initial_s: f64,
    /// Longest wait between reconnection attempts, seconds. Default 1 s.
    pub backoff_max_s: f64,
    /// With no traffic for this long, a PING checks the link before the next request, seconds.
    /// Default 1 s (the device closes a session idle for 10 s).
    pub keepalive_interval_s: f64,
    /// Where log lines go. Default: standard error, prefixed `hiball cib: `.
    pub log: LogFn,
}

impl Default for HostConfig {
    fn default() -> Self {
        HostConfig {
            window: 16,
            response_timeout_s: 0.05,
            max_retransmits: 5,
            backoff_initial_s: 0.01,
            backoff_max_s: 1.0,
            keepalive_interval_s: 1.0,
            log: default_log(),
        }
    }
}

impl std::fmt::Debug for HostConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HostConfig")
            .field("window", &self.window)
            .field("response_timeout_s", &self.response_timeout_s)
            .field("max_retransmits", &self.max_retransmits)
            .field("backoff_initial_s", &self.backoff_initial_s)
            .field("backoff_max_s", &self.backoff_max_s)
            .field("keepalive_interval_s", &self.keepalive_interval_s)
            .finish()
    }
}

/// What the host has seen on the link. Every fault is counted here; none stops the host.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct HostStats {
    /// Requests submitted (MEASURE and WAIT).
    pub requests: u64,
    /// MEASUREs answered by the device.
    pub measurements: u64,
    /// Frames sent (first transmissions, retransmissions, control).
    pub frames_sent: u64,
    /// Valid frames received.
    pub frames_received: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// Bytes received.
    pub bytes_received: u64,
    /// Frames refused for a CRC mismatch.
    pub crc_errors: u64,
    /// Frames refused as malformed: broken COBS, too short (truncated), too long, bad version,
    /// unknown type, wrong length.
    pub malformed: u64,
    /// Answers for a request already answered or never sent (duplicates, stale).
    pub duplicates: u64,
    /// Answers whose echoed fields do not match the request (ignored; the request is resent).
    pub mismatched: u64,
    /// Answers that arrived after a later request's answer (reordered on the link).
    pub reordered: u64,
    /// Requests sent again (after a timeout, a NAK or a corrupt frame).
    pub retransmits: u64,
    /// Response timeouts.
    pub timeouts: u64,
    /// NAKs received.
    pub naks: u64,
    /// ERRORs received (refused requests, returned to the caller as errors).
    pub device_errors: u64,
    /// Times the link was lost.
    pub link_drops: u64,
    /// Times it was re-established.
    pub reconnects: u64,
    /// Failed connection attempts.
    pub connect_failures: u64,
    /// Measurements answered locally as "not seen" because the link was down.
    pub outage_misses: u64,
    /// Most requests outstanding at once.
    pub max_outstanding: u64,
}

#[derive(Clone, Copy)]
enum Request {
    Measure(MeasureRequest, MeasureCmd),
    Wait(f64),
    /// A WAIT sent after a reconnect to bring the device clock up to the host's; answered
    /// locally it changes nothing (the host clock already includes the time).
    Sync(f64),
}

#[derive(Clone)]
enum Done {
    Measured(Measurement),
    Waited,
    Refused(ErrorCode, String),
}

#[derive(Clone)]
struct Slot {
    seq: u32,
    request: Request,
    frame: [u8; MAX_WIRE],
    len: usize,
    sent_at: Instant,
    /// Times this request's answer timed out (NAK and fast resends do not count).
    timeouts: u32,
    fast_resent: bool,
    done: Option<Done>,
}

struct Outage {
    since: Instant,
    next_attempt: Instant,
    backoff: Duration,
    attempts: u32,
    misses: u64,
    logged_failure: bool,
}

/// Bits of [`CibHost::logged`]: each kind of fault is logged once.
mod once {
    pub const CRC: u32 = 1;
    pub const MALFORMED: u32 = 2;
    pub const DUPLICATE: u32 = 4;
    pub const MISMATCH: u32 = 8;
    pub const TIMEOUT: u32 = 16;
    pub const NAK: u32 = 32;
    pub const REORDER: u32 = 64;
}

/// The host driver: [`Hardware`] over the CIB protocol.
pub struct CibHost<C: Connector> {
    connector: C,
    name: String,
    link: Option<C::Stream>,
    config: HostConfig,
    sensor: SensorParams,
    addresses: Vec<LedAddress>,
    lepd_of_view: [u8; NUM_VIEWS],
    caps: Caps,
    window: usize,
    next_seq: u32,
    head_seq: u32,
    slots: Box<[Option<Slot>]>,
    clock_s: f64,
    clock_seq: u32,
    newest_answered: Option<u32>,
    decoder: FrameDecoder,
    token: u32,
    control: Option<(u32, Message<'static>)>,
    device_counters: DeviceCounters,
    stats: HostStats,
    outage: Option<Outage>,
    last_io: Instant,
    logged: u32,
    poll: Duration,
}

/// Owned copy of a control answer (CAPS, PONG) or an ERROR to HELLO.
fn owned_control(m: &Message<'_>) -> Option<Message<'static>> {
    match *m {
        Message::Caps(c) => Some(Message::Caps(c)),
        Message::Pong { now_s, counters } => Some(Message::Pong { now_s, counters }),
        Message::Error { code, .. } => Some(Message::Error { code, text: "" }),
        _ => None,
    }
}

impl<C: Connector> CibHost<C> {
    /// Connect to the device through `connector` and open a session. `ceiling` is the host's
    /// layout (LED ids → hardware addresses, §4.2); `sensor` is the host's knowledge of the
    /// HiBall electronics, used to interpret the raw counts (`sensor::interpret`) and to time a
    /// cycle while the link is down. Errors: [`Error::Io`] naming the device if it cannot be
    /// reached; [`Error::Invalid`] if the device's ceiling differs in size from `ceiling`.
    pub fn connect(mut connector: C, ceiling: &Ceiling, sensor: SensorParams, config: HostConfig) -> Result<CibHost<C>> {
        let t = |x: f64| x.is_finite() && x > 0.0;
        if !(t(config.response_timeout_s) && t(config.backoff_initial_s) && t(config.backoff_max_s) && t(config.keepalive_interval_s)) {
            return Err(Error::invalid("host config", "timeouts, backoff and keep-alive interval must be finite and > 0"));
        }
        if config.window == 0 || config.window as usize > MAX_WINDOW || config.max_retransmits == 0 {
            return Err(Error::invalid("host config", format!("window must be 1..={MAX_WINDOW} and max_retransmits >= 1")));
        }
        let design = HiBall::design();
        let lepd_of_view = std::array::from_fn(|v| design.view(hiball_models::ball::ViewId(v as u8)).lepd as u8);
        let name = connector.describe();
        let started = Instant::now();
        let patience = connector.connect_timeout_s().map(Duration::from_secs_f64);
        let stream = connector.connect().map_err(|e| Error::io(&name, e))?;
        let poll = Duration::from_secs_f64((config.response_timeout_s / 4.0).max(1e-4));
        let mut host = CibHost {
            connector,
            name,
            link: None,
            window: config.window as usize,
            config,
            sensor,
            addresses: ceiling.leds().iter().map(|l| l.address).collect(),
            lepd_of_view,
            caps: Caps { version: 0, ports: 0, tethers: 0, units_per_tether: 0, balls: 0, window: 0, max_integrations: 0, num_leds: 0, now_s: 0.0 },
            next_seq: 0,
            head_seq: 0,
            slots: vec![None; MAX_WINDOW].into_boxed_slice(),
            clock_s: 0.0,
            clock_seq: 0,
            newest_answered: None,
            decoder: FrameDecoder::new(),
            token: 0,
            control: None,
            device_counters: DeviceCounters::default(),
            stats: HostStats::default(),
            outage: None,
            last_io: Instant::now(),
            logged: 0,
            poll,
        };
        let name = host.name.clone();
        host.open(stream, patience.map(|p| started + p)).map_err(|e| Error::io(name, e))?;
        if host.caps.num_leds as usize != host.addresses.len() {
            return Err(Error::invalid("CIB device", format!("drives {} LEDs but the host's ceiling has {}", host.caps.num_leds, host.addresses.len())));
        }
        if !clock_ok(host.caps.now_s) {
            return Err(Error::invalid("CIB device", format!("reports its clock at {} s (must be finite and in [0, {MAX_CLOCK_S}])", host.caps.now_s)));
        }
        host.clock_s = host.caps.now_s;
        Ok(host)
    }

    /// The device's capabilities (from the last CAPS).
    pub fn caps(&self) -> &Caps {
        &self.caps
    }
    /// The session's window: requests kept outstanding at most.
    pub fn window(&self) -> usize {
        self.window
    }
    /// Counters of the link.
    pub fn stats(&self) -> &HostStats {
        &self.stats
    }
    /// The device's receive counters from the last PONG.
    pub fn device_counters(&self) -> &DeviceCounters {
        &self.device_counters
    }
    /// Whether the link is up now.
    pub fn is_connected(&self) -> bool {
        self.link.is_some()
    }
    /// The device's name, e.g. `tcp://127.0.0.1:4000`.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Requests submitted but not yet received.
    pub fn pending(&self) -> usize {
        self.next_seq.wrapping_sub(self.head_seq) as usize
    }

    fn log(&self, line: &str) {
        (self.config.log)(line);
    }

    fn log_once(&mut self, bit: u32, line: &str) {
        if self.logged & bit == 0 {
            self.logged |= bit;
            self.log(&format!("{} {line} (logged once; further ones are only counted)", self.name));
        }
    }

    /// Open a session on a fresh stream: flush byte, HELLO, wait for CAPS.
    fn open(&mut self, mut stream: C::Stream, deadline: Option<Instant>) -> io::Result<()> {
        stream.set_read_timeout(Some(self.poll))?;
        stream.write_all(&[0])?;
        self.decoder.reset();
        self.link = Some(stream);
        let hello = Message::Hello(Hello { min_version: VERSION, max_version: VERSION, window: self.config.window, first_seq: self.next_seq });
        match self.control_round_trip(hello, deadline) {
            Ok(Message::Caps(c)) => {
                if c.version != VERSION {
                    self.link = None;
                    return Err(io::Error::new(io::ErrorKind::InvalidData, format!("device chose protocol version {}", c.version)));
                }
                if !clock_ok(c.now_s) {
                    self.link = None;
                    return Err(io::Error::new(io::ErrorKind::InvalidData, format!("device reports its clock at {} s (must be finite and in [0, {MAX_CLOCK_S}])", c.now_s)));
                }
                self.caps = c;
                self.window = (self.config.window as usize).min(c.window.max(1) as usize).min(MAX_WINDOW);
                Ok(())
            }
            Ok(_) => {
                self.link = None;
                Err(io::Error::new(io::ErrorKind::InvalidData, "device refused HELLO (no protocol version in common)"))
            }
            Err(e) => {
                self.link = None;
                Err(e)
            }
        }
    }

    /// Send a control message (HELLO, PING) and wait for its answer, resending on timeout
    /// `max_retransmits` times, and on until `deadline` if one is given.
    fn control_round_trip(&mut self, msg: Message<'static>, deadline: Option<Instant>) -> io::Result<Message<'static>> {
        self.token = self.token.wrapping_add(1);
        let token = self.token;
        let mut wire = [0u8; MAX_WIRE];
        let n = Packet { seq: token, msg }.encode(&mut wire);
        self.control = None;
        let timeout = Duration::from_secs_f64(self.config.response_timeout_s);
        let mut tries = 0;
        while tries < self.config.max_retransmits || deadline.is_some_and(|d| Instant::now() < d) {
            tries += 1;
            self.write_raw(&wire[..n])?;
            let sent = Instant::now();
            while sent.elapsed() < timeout {
                self.read_some()?;
                if let Some((t, m)) = self.control.take() {
                    if t == token {
                        return Ok(m);
                    }
                }
            }
            self.stats.timeouts += 1;
        }
        let busy = if deadline.is_some() { " (the device may be serving another host)" } else { "" };
        Err(io::Error::new(io::ErrorKind::TimedOut, format!("no answer after {tries} tries{busy}")))
    }

    fn write_raw(&mut self, bytes: &[u8]) -> io::Result<()> {
        let link = self.link.as_mut().ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "link down"))?;
        link.write_all(bytes)?;
        link.flush()?;
        self.stats.frames_sent += 1;
        self.stats.bytes_sent += bytes.len() as u64;
        self.last_io = Instant::now();
        Ok(())
    }

    /// One read (up to the poll timeout) and the handling of every frame in it.
    fn read_some(&mut self) -> io::Result<()> {
        let mut buf = [0u8; 4096];
        let link = self.link.as_mut().ok_or_else(|| io::Error::new(io::ErrorKind::NotConnected, "link down"))?;
        let n = match link.read(&mut buf) {
            Ok(0) => return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "the device closed the link")),
            Ok(n) => n,
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted) => return Ok(()),
            Err(e) => return Err(e),
        };
        self.stats.bytes_received += n as u64;
        self.last_io = Instant::now();
        let mut payload = [0u8; MAX_FRAME];
        for &b in &buf[..n] {
            let len = match self.decoder.push(b) {
                Feed::Pending => continue,
                Feed::Frame(p) => {
                    payload[..p.len()].copy_from_slice(p);
                    p.len()
                }
                Feed::Bad(e) => {
                    self.bad_frame(e)?;
                    continue;
                }
            };
            match Packet::parse(&payload[..len]) {
                Ok(p) => {
                    self.stats.frames_received += 1;
                    self.handle(&p)?;
                }
                Err(e) => {
                    self.stats.malformed += 1;
                    self.log_once(once::MALFORMED, &format!("sent a malformed message: {e}"));
                }
            }
        }
        Ok(())
    }

    fn bad_frame(&mut self, e: FrameError) -> io::Result<()> {
        if e == FrameError::Crc {
            self.stats.crc_errors += 1;
            self.log_once(once::CRC, &format!("sent a corrupt frame: {e}; recovered by retransmission"));
        } else {
            self.stats.malformed += 1;
            self.log_once(once::MALFORMED, &format!("sent a malformed frame: {e}; recovered by retransmission"));
        }
        // Fast retransmit: the lost frame was probably the oldest request's answer.
        let head = self.head_seq;
        for k in 0..self.pending() as u32 {
            let seq = head.wrapping_add(k);
            let idx = seq as usize % MAX_WINDOW;
            if let Some(s) = &mut self.slots[idx] {
                if s.done.is_none() {
                    if !s.fast_resent {
                        s.fast_resent = true;
                        return self.resend(idx);
                    }
                    return Ok(());
                }
            }
        }
        Ok(())
    }

    fn resend(&mut self, idx: usize) -> io::Result<()> {
        let Some(s) = &mut self.slots[idx] else { return Ok(()) };
        let (frame, len) = (s.frame, s.len);
        s.sent_at = Instant::now();
        self.stats.retransmits += 1;
        self.write_raw(&frame[..len])
    }

    fn slot_for(&mut self, seq: u32) -> Option<&mut Slot> {
        let k = seq.wrapping_sub(self.head_seq);
        if k as usize >= self.pending() {
            return None;
        }
        self.slots[seq as usize % MAX_WINDOW].as_mut().filter(|s| s.seq == seq)
    }

    fn handle(&mut self, p: &Packet<'_>) -> io::Result<()> {
        match p.msg {
            Message::Caps(_) | Message::Pong { .. } => {
                if let Message::Pong { counters, .. } = p.msg {
                    self.device_counters = counters;
                }
                self.control = owned_control(&p.msg).map(|m| (p.seq, m));
            }
            Message::Sample(s) => self.answered(p.seq, Some(s), None, None),
            Message::Ack { now_s } => self.answered(p.seq, None, Some(now_s), None),
            Message::Error { code, text } => {
                if p.seq == self.token && self.control.is_none() && code == ErrorCode::Version {
                    self.control = owned_control(&p.msg).map(|m| (p.seq, m));
                } else {
                    self.answered(p.seq, None, None, Some((code, text)));
                }
            }
            Message::Nak { reason } => {
                self.stats.naks += 1;
                let why = match reason {
                    NakReason::Crc => "a corrupt frame",
                    NakReason::Malformed => "a malformed frame",
                    NakReason::Gap => "a gap in the sequence numbers",
                };
                self.log_once(once::NAK, &format!("reported {why} (NAK); resending from request {}", p.seq));
                // Go back N: resend every unanswered request from the one the device expects.
                let from = p.seq.wrapping_sub(self.head_seq);
                for k in from..self.pending() as u32 {
                    let seq = self.head_seq.wrapping_add(k);
                    let idx = seq as usize % MAX_WINDOW;
                    if self.slots[idx].as_ref().is_some_and(|s| s.seq == seq && s.done.is_none()) {
                        self.resend(idx)?;
                    }
                }
            }
            _ => {
                self.stats.malformed += 1;
                self.log_once(once::MALFORMED, &format!("sent message type 0x{:02x}, which only a host sends", p.kind()));
            }
        }
        Ok(())
    }

    fn answered(&mut self, seq: u32, sample: Option<Sample>, ack_now_s: Option<f64>, refused: Option<(ErrorCode, &str)>) {
        let idx = seq as usize % MAX_WINDOW;
        let outstanding = (seq.wrapping_sub(self.head_seq) as usize) < self.pending();
        let request = match &self.slots[idx] {
            Some(s) if outstanding && s.seq == seq && s.done.is_none() => s.request,
            _ => {
                self.stats.duplicates += 1;
                self.log_once(once::DUPLICATE, &format!("sent an answer to request {seq}, which is not outstanding (a duplicate)"));
                return;
            }
        };
        let now_s;
        let done = match (request, sample, ack_now_s, refused) {
            (Request::Measure(req, cmd), Some(s), _, _) => {
                let echo_ok = s.tether == cmd.tether && s.unit == cmd.unit && s.lepd == cmd.lepd && s.address == cmd.address && s.integrations == cmd.integrations;
                // The device's clock values must be usable: finite, a cycle of non-negative
                // length, and the clock after it no earlier than its flash.
                let timing_ok = clock_ok(s.t_s) && clock_ok(s.now_s) && s.duration_s.is_finite() && (0.0..=MAX_CLOCK_S).contains(&s.duration_s) && s.now_s >= s.t_s;
                if !timing_ok {
                    self.stats.mismatched += 1;
                    self.log_once(once::MISMATCH, &format!("answered request {seq} with timing that is not finite or out of order (t_s {}, duration_s {}, now_s {}; ignored, resent)", s.t_s, s.duration_s, s.now_s));
                    return;
                }
                if !echo_ok {
                    self.stats.mismatched += 1;
                    self.log_once(once::MISMATCH, &format!("answered request {seq} with fields that do not match it (ignored, resent)"));
                    return;
                }
                let widen = |c: &[i32; 4]| [c[0] as i64, c[1] as i64, c[2] as i64, c[3] as i64];
                let raw = RawSample { dark_before: widen(&s.counts[0]), light: widen(&s.counts[1]), dark_after: widen(&s.counts[2]), integrations: s.integrations as u32 };
                let (strength, outcome) = sensor::interpret(&self.sensor, &raw);
                now_s = Some(s.now_s);
                self.stats.measurements += 1;
                Done::Measured(Measurement { t_s: s.t_s, duration_s: s.duration_s, request: req, raw, strength, outcome })
            }
            (Request::Wait(_) | Request::Sync(_), None, Some(t), _) if clock_ok(t) => {
                now_s = Some(t);
                Done::Waited
            }
            (_, _, _, Some((code, text))) => {
                now_s = None;
                self.stats.device_errors += 1;
                Done::Refused(code, text.to_string())
            }
            _ => {
                self.stats.mismatched += 1;
                self.log_once(once::MISMATCH, &format!("answered request {seq} with the wrong message type (ignored, resent)"));
                return;
            }
        };
        if let Some(slot) = &mut self.slots[idx] {
            slot.done = Some(done);
        }
        if let Some(t) = now_s {
            // The device executes in order: the newest answer carries the newest clock.
            if self.newest_answered.is_none() || seq.wrapping_sub(self.clock_seq) as i32 >= 0 {
                self.clock_s = t;
                self.clock_seq = seq;
            }
        }
        match self.newest_answered {
            Some(n) if (seq.wrapping_sub(n) as i32) < 0 => {
                self.stats.reordered += 1;
                self.log_once(once::REORDER, &format!("answer to request {seq} arrived after the answer to {n} (reordered)"));
            }
            _ => self.newest_answered = Some(seq),
        }
    }

    /// Check timeouts of the outstanding requests; resend (go-back-N) or declare the link down.
    fn check_timeouts(&mut self) -> io::Result<()> {
        let timeout = Duration::from_secs_f64(self.config.response_timeout_s);
        let head = self.head_seq;
        let mut oldest = None;
        for k in 0..self.pending() as u32 {
            let idx = head.wrapping_add(k) as usize % MAX_WINDOW;
            if let Some(s) = &self.slots[idx] {
                if s.done.is_none() {
                    oldest = Some((idx, s.sent_at));
                    break;
                }
            }
        }
        let Some((first, sent_at)) = oldest else { return Ok(()) };
        if sent_at.elapsed() < timeout {
            return Ok(());
        }
        self.stats.timeouts += 1;
        let timeouts = match &mut self.slots[first] {
            Some(s) => {
                s.timeouts += 1;
                s.timeouts
            }
            None => 0,
        };
        if timeouts >= self.config.max_retransmits {
            return Err(io::Error::new(io::ErrorKind::TimedOut, format!("no answer to a request after {timeouts} timeouts")));
        }
        self.log_once(once::TIMEOUT, "did not answer a request in time; resending it and every later one");
        let n = self.pending();
        for k in 0..n {
            let idx = head.wrapping_add(k as u32) as usize % MAX_WINDOW;
            let unanswered = self.slots[idx].as_ref().is_some_and(|s| s.done.is_none());
            if unanswered {
                if let Some(s) = &mut self.slots[idx] {
                    s.fast_resent = false;
                }
                self.resend(idx)?;
            }
        }
        Ok(())
    }

    /// The link failed: log it once, answer every outstanding request locally, start the
    /// reconnection backoff.
    fn lose_link(&mut self, why: &io::Error) {
        self.link = None;
        self.stats.link_drops += 1;
        let outstanding = (0..self.pending() as u32)
            .filter(|k| self.slots[self.head_seq.wrapping_add(*k) as usize % MAX_WINDOW].as_ref().is_some_and(|s| s.done.is_none()))
            .count();
        self.log(&format!(
            "{}: link lost ({why}); {outstanding} outstanding request(s) reported as not seen, reconnecting (backoff {:.0} ms to {:.0} ms)",
            self.name,
            1e3 * self.config.backoff_initial_s,
            1e3 * self.config.backoff_max_s
        ));
        let backoff = Duration::from_secs_f64(self.config.backoff_initial_s);
        let now = Instant::now();
        self.outage = Some(Outage { since: now, next_attempt: now + backoff, backoff, attempts: 0, misses: 0, logged_failure: false });
        self.fail_unanswered();
    }

    /// Answer every outstanding request locally (the link is down).
    fn fail_unanswered(&mut self) {
        for k in 0..self.pending() as u32 {
            let idx = self.head_seq.wrapping_add(k) as usize % MAX_WINDOW;
            if let Some(r) = self.slots[idx].as_ref().filter(|s| s.done.is_none()).map(|s| s.request) {
                let done = self.miss(&r);
                if let Some(slot) = &mut self.slots[idx] {
                    slot.done = Some(done);
                }
            }
        }
    }

    /// Answer a request locally while the link is down: a measurement "not seen" taking its
    /// cycle's time, a wait passing its time.
    fn miss(&mut self, r: &Request) -> Done {
        match r {
            Request::Measure(req, _) => {
                let t_s = self.clock_s + sensor::flash_middle_offset_s(&self.sensor, &req.drive);
                let duration_s = sensor::cycle_duration_s(&self.sensor, &req.drive);
                self.clock_s += duration_s;
                self.stats.outage_misses += 1;
                if let Some(o) = &mut self.outage {
                    o.misses += 1;
                }
                let raw = RawSample { integrations: req.drive.integrations, ..RawSample::default() };
                Done::Measured(Measurement { t_s, duration_s, request: *req, raw, strength: 0.0, outcome: Outcome::NotSeen })
            }
            Request::Wait(dt) => {
                self.clock_s += dt;
                Done::Waited
            }
            Request::Sync(_) => Done::Waited,
        }
    }

    /// While down: try to reconnect if the backoff has passed. On success, bring the device
    /// clock up to the host's.
    fn try_reconnect(&mut self) {
        let Some(o) = &mut self.outage else { return };
        if Instant::now() < o.next_attempt {
            return;
        }
        o.attempts += 1;
        let result = self.connector.connect().and_then(|s| self.open(s, None));
        let result = result.and_then(|_| self.sync_clock());
        let Some(o) = &mut self.outage else { return };
        match result {
            Ok(()) => {
                self.stats.reconnects += 1;
                let (attempts, misses, secs) = (o.attempts, o.misses, o.since.elapsed().as_secs_f64());
                self.outage = None;
                self.log(&format!(
                    "{}: reconnected after {attempts} attempt(s), {:.1} ms down; {misses} measurement(s) reported as not seen",
                    self.name,
                    1e3 * secs
                ));
            }
            Err(e) => {
                self.stats.connect_failures += 1;
                self.link = None;
                self.fail_unanswered();
                let Some(o) = &mut self.outage else { return };
                o.backoff = (o.backoff * 2).min(Duration::from_secs_f64(self.config.backoff_max_s));
                o.next_attempt = Instant::now() + o.backoff;
                if !o.logged_failure {
                    o.logged_failure = true;
                    let line = format!("{}: reconnect failed ({e}); retrying with backoff (further failures are only counted)", self.name);
                    self.log(&line);
                }
            }
        }
    }

    /// After a reconnect: the device clock must not be behind the host's (time passed during
    /// the outage); a WAIT brings it forward.
    fn sync_clock(&mut self) -> io::Result<()> {
        let device_s = self.caps.now_s;
        if device_s >= self.clock_s {
            self.clock_s = device_s;
            return Ok(());
        }
        let dt = self.clock_s - device_s;
        // Left in the ring, answered; receive() skips it.
        let seq = self.enqueue(Request::Sync(dt))?;
        while self.slot_for(seq).is_some_and(|s| s.done.is_none()) {
            self.read_some()?;
            self.check_timeouts()?;
        }
        Ok(())
    }

    fn encode_request(&self, seq: u32, r: &Request, wire: &mut [u8; MAX_WIRE]) -> usize {
        let msg = match r {
            Request::Measure(_, cmd) => Message::Measure(*cmd),
            Request::Wait(dt_s) | Request::Sync(dt_s) => Message::Wait { dt_s: *dt_s },
        };
        Packet { seq, msg }.encode(wire)
    }

    /// Put a request in the ring and send it (the link must be up).
    fn enqueue(&mut self, r: Request) -> io::Result<u32> {
        let seq = self.next_seq;
        let mut frame = [0u8; MAX_WIRE];
        let len = self.encode_request(seq, &r, &mut frame);
        self.slots[seq as usize % MAX_WINDOW] = Some(Slot { seq, request: r, frame, len, sent_at: Instant::now(), timeouts: 0, fast_resent: false, done: None });
        self.next_seq = seq.wrapping_add(1);
        self.stats.requests += 1;
        self.stats.max_outstanding = self.stats.max_outstanding.max(self.in_flight() as u64);
        self.write_raw(&frame[..len])?;
        Ok(seq)
    }

    fn in_flight(&self) -> usize {
        (0..self.pending() as u32).filter(|k| self.slots[self.head_seq.wrapping_add(*k) as usize % MAX_WINDOW].as_ref().is_some_and(|s| s.done.is_none())).count()
    }

    /// Read and handle frames, check timeouts; a failure takes the link down.
    fn pump(&mut self) {
        if self.link.is_none() {
            return;
        }
        let r = self.read_some().and_then(|_| self.check_timeouts());
        if let Err(e) = r {
            self.lose_link(&e);
        }
    }

    fn command_for(&self, req: &MeasureRequest) -> Result<MeasureCmd> {
        if req.ball >= 4 {
            return Err(Error::invalid("ball", format!("{} out of range (a CIB serves HiBalls 0..4)", req.ball)));
        }
        let lepd = *self.lepd_of_view.get(req.view.0 as usize).ok_or_else(|| Error::invalid("view", format!("{} out of range 0..{NUM_VIEWS}", req.view.0)))?;
        let address = *self.addresses.get(req.led.0 as usize).ok_or_else(|| Error::invalid("led", format!("{} out of range (the ceiling has {} LEDs)", req.led.0, self.addresses.len())))?;
        let integrations = u16::try_from(req.drive.integrations).map_err(|_| Error::invalid("drive.integrations", format!("{} does not fit the 16-bit field", req.drive.integrations)))?;
        let (tether, unit) = tether_of(req.ball);
        Ok(MeasureCmd { tether, unit, lepd, address, integrations, current_a: req.drive.current_a })
    }

    /// Send a PING if the link has been idle for the keep-alive interval (a dead link is then
    /// found before the next request, not by it).
    pub fn keep_alive(&mut self) {
        if self.link.is_some() && self.pending() == 0 && self.last_io.elapsed().as_secs_f64() > self.config.keepalive_interval_s {
            let _ = self.ping();
        }
    }

    /// Round trip of a PING, seconds; also fetches the device's counters. Errors:
    /// [`Error::Io`] if the link is down (it then starts reconnecting).
    pub fn ping(&mut self) -> Result<f64> {
        if self.link.is_none() {
            self.try_reconnect();
        }
        if self.link.is_none() {
            return Err(Error::io(&self.name, io::Error::new(io::ErrorKind::NotConnected, "link down, reconnecting")));
        }
        let t0 = Instant::now();
        match self.control_round_trip(Message::Ping, None) {
            Ok(_) => Ok(t0.elapsed().as_secs_f64()),
            Err(e) => {
                let msg = e.to_string();
                self.lose_link(&e);
                Err(Error::io(&self.name, io::Error::new(io::ErrorKind::TimedOut, msg)))
            }
        }
    }

    /// Submit a measurement without waiting for it (pipelining, up to the window). Returns its
    /// sequence number; [`CibHost::receive`] returns the answers in submission order. Blocks
    /// while the window is full. Errors: [`Error::Invalid`] for a request that cannot be
    /// encoded, or when 64 answers wait to be received.
    pub fn submit(&mut self, request: &MeasureRequest) -> Result<u32> {
        let cmd = self.command_for(request)?;
        self.submit_request(Request::Measure(*request, cmd))
    }

    fn submit_request(&mut self, r: Request) -> Result<u32> {
        if self.pending() >= MAX_WINDOW {
            return Err(Error::invalid("CIB host", format!("{MAX_WINDOW} answers are waiting: receive() them first")));
        }
        self.keep_alive();
        if self.link.is_none() {
            self.try_reconnect();
        }
        while self.link.is_some() && self.in_flight() >= self.window {
            self.pump();
        }
        if self.link.is_some() {
            match self.enqueue(r) {
                Ok(seq) => return Ok(seq),
                Err(e) => {
                    self.lose_link(&e);
                    return Ok(self.next_seq.wrapping_sub(1));
                }
            }
        }
        // Down: the request is answered at once as a miss, taking its cycle's time (as the
        // hardware would), so a tracker loop does not spin through misses.
        let seq = self.next_seq;
        let done = self.miss(&r);
        if let (Request::Measure(_, _), Done::Measured(m)) = (&r, &done) {
            std::thread::sleep(Duration::from_secs_f64(m.duration_s.clamp(0.0, 0.01)));
        }
        self.slots[seq as usize % MAX_WINDOW] =
            Some(Slot { seq, request: r, frame: [0; MAX_WIRE], len: 0, sent_at: Instant::now(), timeouts: 0, fast_resent: false, done: Some(done) });
        self.next_seq = seq.wrapping_add(1);
        self.stats.requests += 1;
        Ok(seq)
    }

    /// Measure every request of `requests`, pipelined: up to the window outstanding, answers
    /// appended to `out` in order. On the first refusal no further requests are sent, the
    /// outstanding ones are drained, and the error names the row. Errors as [`CibHost::submit`]
    /// and [`CibHost::receive`]; [`Error::Invalid`] if requests are already outstanding.
    pub fn measure_all(&mut self, requests: &[MeasureRequest], out: &mut Vec<Measurement>) -> Result<()> {
        if self.pending() != 0 {
            return Err(Error::invalid("CIB host", "measure_all() with pipelined requests outstanding: receive() them first"));
        }
        let (mut next, mut received) = (0, 0);
        let mut first_error = None;
        while received < next || (next < requests.len() && first_error.is_none()) {
            while first_error.is_none() && next < requests.len() && self.pending() < self.window {
                if let Err(e) = self.submit(&requests[next]) {
                    first_error = Some(Error::invalid("request", format!("row {next}: {e}")));
                    break;
                }
                next += 1;
            }
            if received == next {
                break;
            }
            match self.receive() {
                Ok(m) => out.push(m),
                Err(e) => {
                    if first_error.is_none() {
                        first_error = Some(match e {
                            Error::Limit(msg) => Error::Limit(format!("row {received}: {msg}")),
                            e => Error::invalid("request", format!("row {received}: {e}")),
                        });
                    }
                }
            }
            received += 1;
        }
        first_error.map_or(Ok(()), Err)
    }

    fn pop(&mut self) -> Option<Done> {
        if self.pending() == 0 {
            return None;
        }
        let idx = self.head_seq as usize % MAX_WINDOW;
        let done = self.slots[idx].take().and_then(|s| s.done);
        self.head_seq = self.head_seq.wrapping_add(1);
        done
    }

    /// The answer to the oldest submitted request (blocking until it arrives, or until the link
    /// is declared down, when it is "not seen"). Errors: what the device refused
    /// ([`Error::Limit`] for a pulse limit, [`Error::Invalid`] otherwise), or
    /// [`Error::Invalid`] when nothing is outstanding.
    pub fn receive(&mut self) -> Result<Measurement> {
        loop {
            if self.pending() == 0 {
                return Err(Error::invalid("CIB host", "nothing submitted to receive"));
            }
            let head = self.head_seq;
            let ready = self.slots[head as usize % MAX_WINDOW].as_ref().is_some_and(|s| s.done.is_some());
            if !ready {
                self.pump();
                continue;
            }
            match self.pop() {
                Some(Done::Measured(m)) => return Ok(m),
                Some(Done::Refused(code, text)) => {
                    return Err(match code {
                        ErrorCode::Limit => Error::Limit(format!("refused by the CIB: {text}")),
                        _ => Error::invalid("CIB request", text),
                    })
                }
                // A WAIT in the ring (from wait()): skip it.
                Some(Done::Waited) | None => continue,
            }
        }
    }
}

impl<C: Connector> Hardware for CibHost<C> {
    fn measure(&mut self, request: &MeasureRequest) -> Result<Measurement> {
        if self.pending() != 0 {
            return Err(Error::invalid("CIB host", "measure() with pipelined requests outstanding: receive() them first"));
        }
        self.submit(request)?;
        self.receive()
    }

    fn now_s(&self) -> f64 {
        self.clock_s
    }

    fn wait(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let Ok(seq) = self.submit_request(Request::Wait(dt_s)) else {
            self.clock_s += dt_s;
            return;
        };
        while self.slot_for(seq).is_some_and(|s| s.done.is_none()) {
            self.pump();
        }
        // Drop answers up to and including the WAIT's (wait() is used without pipelining).
        while self.pending() != 0 && self.head_seq != seq.wrapping_add(1) {
            self.pop();
        }
    }
}
