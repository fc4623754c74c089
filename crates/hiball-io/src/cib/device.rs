//! The device side of the CIB protocol: [`CibDevice`] wraps any [`Hardware`] (the simulated
//! `hiball_sim::Lab`, or a real board's driver) and speaks the protocol over a byte stream,
//! so the simulator can run as a process of its own (`hiball cib-device`).
//!
//! It executes MEASURE and WAIT requests exactly once and in sequence order (go-back-N): a
//! request ahead of the expected sequence number is dropped and NAKed, one already executed is
//! answered again from a cache of the last [`CACHE`] answers (so a retransmission never flashes
//! an LED twice), a corrupt frame is counted and NAKed. Nothing crosses the link but what a real
//! board sends: the counts and the timing, never the simulator's truth.

use std::io::{self, Read, Write};
use std::net::TcpListener;
use std::time::{Duration, Instant};

use super::frame::{Feed, FrameDecoder, FrameError, MAX_FRAME, MAX_WIRE};
use super::message::{ball_of, Caps, DeviceCounters, ErrorCode, Hello, Message, NakReason, Packet, ParseError, Sample, VERSION};
use super::fault::{FaultRates, FaultyStream};
use super::{default_log, LogFn, MAX_WINDOW, NUM_TETHERS, UNITS_PER_TETHER};
use hiball_models::ball::{HiBall, ViewId, NUM_LEPDS};
use hiball_models::ceiling::{Ceiling, NUM_PORTS};
use hiball_models::device::{Hardware, MeasureRequest};
use hiball_models::sensor::LedDrive;
use hiball_models::{Error, Result};

/// Longest `WAIT` the device executes, seconds: an hour (chosen; a host waits a cycle, an LED's
/// off-time or, after a reconnection, the clocks' difference — never this long). A longer, a
/// negative or a non-finite `dt_s` is refused with `ERROR` (invalid), never ACKed.
pub const MAX_WAIT_S: f64 = 3600.0;

/// Answers kept for retransmitted requests (a power of two above [`MAX_WINDOW`]).
pub const CACHE: usize = 128;

/// Settings of a [`CibDevice`].
#[derive(Clone)]
pub struct DeviceConfig {
    /// Requests the device accepts outstanding, advertised in CAPS. Default 16: chosen, enough
    /// to keep a loopback link busy (see the `cib` benchmark) and far below [`CACHE`].
    pub window: u8,
    /// A session with no valid frame for this long is closed (the host sends PING when idle),
    /// seconds. Default 10 s: chosen, ten keep-alive intervals of the host.
    pub idle_timeout_s: f64,
    /// How often a blocked read wakes up to check the stop condition, seconds. Default 20 ms.
    pub poll_s: f64,
    /// Largest integrations per phase accepted. Default 64 (chosen: 8 × the sensor's default
    /// maximum; more would exceed the 200 µs LED limit at any sensible sample time).
    pub max_integrations: u16,
    /// Stop serving once the hardware clock reaches this, seconds (e.g. the end of a simulated
    /// path). Default: never (infinity).
    pub until_s: f64,
    /// Faults to inject into every TCP connection's frames, both directions (testing the host's
    /// recovery against a separate device process). Default: none.
    pub faults: FaultRates,
    /// Seed of the fault injection (each connection adds its number).
    pub fault_seed: u64,
    /// A connected host that has sent no `MEASURE` or `WAIT` for this long may be displaced by
    /// a new connection that sends a valid `HELLO` (`docs/cib-protocol.md` §7), seconds; a host
    /// that only PINGs holds the device no longer than this. Default 5 s: chosen, five
    /// keep-alive intervals, while a tracking host sends thousands of requests a second.
    /// Infinity: never displaced.
    pub takeover_idle_s: f64,
    /// Where log lines go. Default: standard error, prefixed `hiball cib: `.
    pub log: LogFn,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        DeviceConfig {
            window: 16,
            idle_timeout_s: 10.0,
            poll_s: 0.02,
            max_integrations: 64,
            until_s: f64::INFINITY,
            faults: FaultRates::default(),
            fault_seed: 1,
            takeover_idle_s: 5.0,
            log: default_log(),
        }
    }
}

impl std::fmt::Debug for DeviceConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DeviceConfig")
            .field("window", &self.window)
            .field("idle_timeout_s", &self.idle_timeout_s)
            .field("poll_s", &self.poll_s)
            .field("max_integrations", &self.max_integrations)
            .field("until_s", &self.until_s)
            .field("faults", &self.faults)
            .field("fault_seed", &self.fault_seed)
            .field("takeover_idle_s", &self.takeover_idle_s)
            .finish()
    }
}

/// What the device has done and seen.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct DeviceStats {
    /// Connections served (TCP).
    pub connections: u64,
    /// Sessions opened by HELLO.
    pub sessions: u64,
    /// Idle hosts displaced by a new one (`DeviceConfig::takeover_idle_s`).
    pub takeovers: u64,
    /// Receive counters (also sent to the host in PONG).
    pub rx: DeviceCounters,
    /// Frames sent.
    pub frames_sent: u64,
    /// Bytes received and sent.
    pub bytes_received: u64,
    /// Bytes sent.
    pub bytes_sent: u64,
    /// MEASURE requests executed (answered with a SAMPLE; refusals count in `errors_sent`).
    pub measurements: u64,
    /// Executed MEASUREs per ceiling port (the interleaving across ports, §4.3).
    pub per_port: [u64; NUM_PORTS],
    /// WAIT requests executed.
    pub waits: u64,
    /// Answers sent again from the cache for a retransmitted request.
    pub resent: u64,
    /// NAKs sent.
    pub naks_sent: u64,
    /// ERRORs sent (refused requests).
    pub errors_sent: u64,
}

/// Why [`CibDevice::serve_stream`] returned.
#[derive(Debug)]
pub enum SessionEnd {
    /// The host closed the stream.
    Closed,
    /// The stop condition became true, or the hardware clock reached
    /// [`DeviceConfig::until_s`].
    Stopped,
    /// No valid frame for [`DeviceConfig::idle_timeout_s`].
    Idle,
    /// The stream failed.
    Failed(io::Error),
    /// A new host sent a valid HELLO while this one had sent no MEASURE or WAIT for
    /// [`DeviceConfig::takeover_idle_s`]: the device serves the new host.
    Displaced(std::net::SocketAddr),
}

impl std::fmt::Display for SessionEnd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SessionEnd::Closed => f.write_str("closed by the host"),
            SessionEnd::Stopped => f.write_str("stopped"),
            SessionEnd::Idle => f.write_str("idle too long (no keep-alive)"),
            SessionEnd::Failed(e) => write!(f, "link failed: {e}"),
            SessionEnd::Displaced(peer) => write!(f, "displaced by host {peer} (no measurement for the takeover time)"),
        }
    }
}

#[derive(Clone, Copy)]
struct Cached {
    seq: u32,
    valid: bool,
    len: usize,
    bytes: [u8; MAX_WIRE],
}

struct Session {
    expected: u32,
    nak_sent_for: Option<u32>,
}

/// A CIB speaking the protocol for a [`Hardware`].
pub struct CibDevice<H: Hardware> {
    hw: H,
    ceiling: Ceiling,
    view_of_lepd: Vec<[ViewId; NUM_LEPDS]>,
    config: DeviceConfig,
    stats: DeviceStats,
    session: Option<Session>,
    cache: Box<[Cached]>,
    decoder: FrameDecoder,
    out: Vec<u8>,
    logged: u32,
    last_request: Instant,
}

/// A connection waiting for the device while another host holds it.
struct Newcomer {
    stream: std::net::TcpStream,
    peer: std::net::SocketAddr,
    decoder: FrameDecoder,
    /// When it last sent a valid HELLO (or connected); dropped after [`NEWCOMER_WAIT_S`] without.
    last_hello: Instant,
}

/// A waiting connection that sends no valid HELLO for this long is closed, seconds (chosen: a
/// host resends its HELLO every 50 ms).
const NEWCOMER_WAIT_S: f64 = 2.0;

impl<H: Hardware> CibDevice<H> {
    /// A device driving `hw`, whose LEDs are addressed through `ceiling` (the daisy-chain rule,
    /// §4.2) and whose HiBalls have the designs `balls` (1 to 4; a MEASURE names a LEPD, which
    /// the device reads through that LEPD's first view).
    pub fn new(hw: H, ceiling: Ceiling, balls: &[HiBall], config: DeviceConfig) -> Result<Self> {
        if balls.is_empty() || balls.len() > NUM_TETHERS * UNITS_PER_TETHER {
            return Err(Error::invalid("balls", format!("a CIB serves 1 to 4 HiBalls (§4.3), got {}", balls.len())));
        }
        if config.window == 0 || config.window as usize > MAX_WINDOW {
            return Err(Error::invalid("window", format!("must be 1..={MAX_WINDOW}, got {}", config.window)));
        }
        if !(config.poll_s.is_finite() && config.poll_s > 0.0 && config.idle_timeout_s.is_finite() && config.idle_timeout_s > 0.0) {
            return Err(Error::invalid("device config", "poll_s and idle_timeout_s must be finite and > 0"));
        }
        if config.takeover_idle_s.is_nan() || config.takeover_idle_s <= 0.0 {
            return Err(Error::invalid("takeover_idle_s", format!("must be > 0 (infinity: never), got {}", config.takeover_idle_s)));
        }
        if config.until_s.is_nan() {
            return Err(Error::invalid("until_s", "must be a number (infinity: never stop)"));
        }
        config.faults.validate()?;
        let view_of_lepd = balls.iter().map(|b| std::array::from_fn(|lepd| b.views_of_lepd(lepd)[0])).collect();
        let empty = Cached { seq: 0, valid: false, len: 0, bytes: [0; MAX_WIRE] };
        Ok(CibDevice {
            hw,
            ceiling,
            view_of_lepd,
            config,
            stats: DeviceStats::default(),
            session: None,
            cache: vec![empty; CACHE].into_boxed_slice(),
            decoder: FrameDecoder::new(),
            out: Vec::with_capacity(64 * 1024),
            logged: 0,
            last_request: Instant::now(),
        })
    }

    /// The hardware behind the device.
    pub fn hardware(&self) -> &H {
        &self.hw
    }
    /// The hardware, mutably (e.g. to read a simulator's truth after a run).
    pub fn hardware_mut(&mut self) -> &mut H {
        &mut self.hw
    }
    /// Give the hardware back.
    pub fn into_hardware(self) -> H {
        self.hw
    }
    /// Counters.
    pub fn stats(&self) -> &DeviceStats {
        &self.stats
    }

    fn log_once(&mut self, bit: u32, line: &str) {
        if self.logged & bit == 0 {
            self.logged |= bit;
            (self.config.log)(&format!("{line} (logged once; further ones are only counted)"));
        }
    }

    /// Feed bytes received from the host; the answers are written to `out` in one write.
    pub fn receive(&mut self, bytes: &[u8], out: &mut dyn Write) -> io::Result<()> {
        self.stats.bytes_received += bytes.len() as u64;
        self.out.clear();
        let mut payload = [0u8; MAX_FRAME];
        for &b in bytes {
            let n = match self.decoder.push(b) {
                Feed::Pending => continue,
                Feed::Frame(p) => {
                    payload[..p.len()].copy_from_slice(p);
                    p.len()
                }
                Feed::Bad(e) => {
                    self.bad_frame(e);
                    continue;
                }
            };
            match Packet::parse(&payload[..n]) {
                Ok(p) => {
                    self.stats.rx.rx_frames = self.stats.rx.rx_frames.wrapping_add(1);
                    self.handle(&p);
                }
                Err(e) => self.bad_packet(&payload[..n], e),
            }
        }
        if !self.out.is_empty() {
            out.write_all(&self.out)?;
            out.flush()?;
            self.stats.bytes_sent += self.out.len() as u64;
        }
        Ok(())
    }

    fn bad_frame(&mut self, e: FrameError) {
        if e == FrameError::Crc {
            self.stats.rx.rx_crc_errors = self.stats.rx.rx_crc_errors.wrapping_add(1);
            self.log_once(1, &format!("corrupt frame from the host: {e}"));
            self.nak(NakReason::Crc);
        } else {
            self.stats.rx.rx_malformed = self.stats.rx.rx_malformed.wrapping_add(1);
            self.log_once(2, &format!("malformed frame from the host: {e}"));
            self.nak(NakReason::Malformed);
        }
    }

    fn bad_packet(&mut self, payload: &[u8], e: ParseError) {
        self.stats.rx.rx_malformed = self.stats.rx.rx_malformed.wrapping_add(1);
        self.log_once(2, &format!("malformed message from the host: {e}"));
        let seq = if payload.len() >= 6 { u32::from_le_bytes([payload[2], payload[3], payload[4], payload[5]]) } else { 0 };
        match e {
            ParseError::Version(_) => self.send_error(seq, ErrorCode::Version, &e.to_string()),
            _ => self.nak(NakReason::Malformed),
        }
    }

    /// Ask the host to resend from the expected sequence number, at most once per number.
    fn nak(&mut self, reason: NakReason) {
        let Some(s) = &mut self.session else { return };
        if s.nak_sent_for == Some(s.expected) {
            return;
        }
        s.nak_sent_for = Some(s.expected);
        let seq = s.expected;
        self.stats.naks_sent += 1;
        self.send(&Packet { seq, msg: Message::Nak { reason } });
    }

    fn send(&mut self, p: &Packet<'_>) -> usize {
        let mut wire = [0u8; MAX_WIRE];
        let n = p.encode(&mut wire);
        self.out.extend_from_slice(&wire[..n]);
        self.stats.frames_sent += 1;
        n
    }

    fn send_error(&mut self, seq: u32, code: ErrorCode, text: &str) {
        self.stats.errors_sent += 1;
        self.send(&Packet { seq, msg: Message::Error { code, text } });
    }

    fn handle(&mut self, p: &Packet<'_>) {
        match p.msg {
            Message::Hello(h) => self.hello(p.seq, &h),
            Message::Ping => {
                let now_s = self.hw.now_s();
                let counters = self.stats.rx;
                self.send(&Packet { seq: p.seq, msg: Message::Pong { now_s, counters } });
            }
            Message::Measure(_) | Message::Wait { .. } => {
                self.last_request = Instant::now();
                self.sequenced(p)
            }
            _ => {
                // A device → host message sent to the device: not valid here.
                self.stats.rx.rx_malformed = self.stats.rx.rx_malformed.wrapping_add(1);
                self.log_once(2, &format!("message type 0x{:02x} is not a request", p.kind()));
                self.send_error(p.seq, ErrorCode::BadMessage, "not a request (device → host type)");
            }
        }
    }

    fn hello(&mut self, token: u32, h: &Hello) {
        if !(h.min_version <= VERSION && VERSION <= h.max_version) {
            let text = format!("host speaks versions {}..={}, this device speaks {VERSION}", h.min_version, h.max_version);
            self.send_error(token, ErrorCode::Version, &text);
            return;
        }
        // A HELLO repeated because CAPS was lost re-opens the same session harmlessly.
        let same = self.session.as_ref().is_some_and(|s| s.expected == h.first_seq);
        if !same {
            self.stats.sessions += 1;
            for c in self.cache.iter_mut() {
                c.valid = false;
            }
        }
        self.session = Some(Session { expected: h.first_seq, nak_sent_for: None });
        let caps = Caps {
            version: VERSION,
            ports: NUM_PORTS as u8,
            tethers: NUM_TETHERS as u8,
            units_per_tether: UNITS_PER_TETHER as u8,
            balls: self.view_of_lepd.len() as u8,
            window: self.config.window,
            max_integrations: self.config.max_integrations,
            num_leds: self.ceiling.len() as u32,
            now_s: self.hw.now_s(),
        };
        self.send(&Packet { seq: token, msg: Message::Caps(caps) });
    }

    fn sequenced(&mut self, p: &Packet<'_>) {
        let Some(s) = &mut self.session else {
            self.send_error(p.seq, ErrorCode::BadMessage, "no session: send HELLO first");
            return;
        };
        let d = p.seq.wrapping_sub(s.expected) as i32;
        if d > 0 {
            self.stats.rx.rx_out_of_order = self.stats.rx.rx_out_of_order.wrapping_add(1);
            self.nak(NakReason::Gap);
            return;
        }
        if d < 0 {
            self.stats.rx.rx_duplicates = self.stats.rx.rx_duplicates.wrapping_add(1);
            let c = &self.cache[p.seq as usize % CACHE];
            if c.valid && c.seq == p.seq && (-(d as i64)) as usize <= CACHE {
                let (len, bytes) = (c.len, c.bytes);
                self.out.extend_from_slice(&bytes[..len]);
                self.stats.frames_sent += 1;
                self.stats.resent += 1;
            }
            return;
        }
        s.expected = s.expected.wrapping_add(1);
        s.nak_sent_for = None;
        let mut wire = [0u8; MAX_WIRE];
        let n = match p.msg {
            Message::Measure(m) => match self.execute(&m) {
                Ok(sample) => {
                    self.stats.measurements += 1;
                    Packet { seq: p.seq, msg: Message::Sample(sample) }.encode(&mut wire)
                }
                Err((code, text)) => {
                    self.stats.errors_sent += 1;
                    Packet { seq: p.seq, msg: Message::Error { code, text: &text } }.encode(&mut wire)
                }
            },
            Message::Wait { dt_s } if !(dt_s.is_finite() && (0.0..=MAX_WAIT_S).contains(&dt_s)) => {
                self.stats.errors_sent += 1;
                let text = format!("WAIT dt_s {dt_s} must be finite and in [0, {MAX_WAIT_S}] s");
                Packet { seq: p.seq, msg: Message::Error { code: ErrorCode::Invalid, text: &text } }.encode(&mut wire)
            }
            Message::Wait { dt_s } => {
                self.hw.wait(dt_s);
                self.stats.waits += 1;
                Packet { seq: p.seq, msg: Message::Ack { now_s: self.hw.now_s() } }.encode(&mut wire)
            }
            _ => return,
        };
        let slot = &mut self.cache[p.seq as usize % CACHE];
        *slot = Cached { seq: p.seq, valid: true, len: n, bytes: wire };
        self.out.extend_from_slice(&wire[..n]);
        self.stats.frames_sent += 1;
    }

    fn execute(&mut self, m: &super::message::MeasureCmd) -> std::result::Result<Sample, (ErrorCode, String)> {
        let invalid = |text: String| (ErrorCode::Invalid, text);
        if m.tether as usize >= NUM_TETHERS || m.unit as usize >= UNITS_PER_TETHER {
            return Err(invalid(format!("tether {} unit {} does not exist (2 tethers × 2 units)", m.tether, m.unit)));
        }
        let ball = ball_of(m.tether, m.unit);
        let views = self.view_of_lepd.get(ball as usize).ok_or_else(|| invalid(format!("no HiBall on tether {} unit {} (ball {ball})", m.tether, m.unit)))?;
        let view = *views.get(m.lepd as usize).ok_or_else(|| invalid(format!("LEPD {} out of range 0..{NUM_LEPDS}", m.lepd)))?;
        if m.integrations == 0 || m.integrations > self.config.max_integrations {
            return Err(invalid(format!("integrations {} out of range 1..={}", m.integrations, self.config.max_integrations)));
        }
        let led = self.ceiling.led_at(m.address).map_err(|e| invalid(e.to_string()))?;
        let request = MeasureRequest { ball, view, led, drive: LedDrive { current_a: m.current_a, integrations: m.integrations as u32 } };
        let r = self.hw.measure(&request).map_err(|e| match e {
            Error::Limit(_) => (ErrorCode::Limit, e.to_string()),
            _ => (ErrorCode::Invalid, e.to_string()),
        })?;
        let fit = |v: &[i64; 4]| -> Option<[i32; 4]> {
            Some([i32::try_from(v[0]).ok()?, i32::try_from(v[1]).ok()?, i32::try_from(v[2]).ok()?, i32::try_from(v[3]).ok()?])
        };
        let counts = match (fit(&r.raw.dark_before), fit(&r.raw.light), fit(&r.raw.dark_after)) {
            (Some(a), Some(b), Some(c)) => [a, b, c],
            _ => return Err(invalid("accumulated counts exceed the 32-bit field".into())),
        };
        if let Some(n) = self.stats.per_port.get_mut(m.address.port as usize) {
            *n += 1;
        }
        Ok(Sample {
            tether: m.tether,
            unit: m.unit,
            lepd: m.lepd,
            address: m.address,
            integrations: r.raw.integrations.min(u16::MAX as u32) as u16,
            t_s: r.t_s,
            duration_s: r.duration_s,
            now_s: self.hw.now_s(),
            counts,
        })
    }

    /// Serve one host over `stream` until it closes, fails, goes idle or `stop()` returns true.
    /// A stream with a read timeout (a TCP socket) lets `stop` and the idle timeout be checked
    /// between frames; a stream without one is only checked when bytes arrive.
    pub fn serve_stream<S: Read + Write>(&mut self, stream: &mut S, stop: &mut dyn FnMut() -> bool) -> SessionEnd {
        self.serve_session(stream, stop, None, &[]).0
    }

    /// [`CibDevice::serve_stream`] after feeding `first` (frames already read from the host);
    /// with a `listener`, a new connection sending a valid HELLO displaces a host idle for
    /// [`DeviceConfig::takeover_idle_s`] and is handed back with its HELLO's bytes.
    fn serve_session<S: Read + Write>(
        &mut self,
        stream: &mut S,
        stop: &mut dyn FnMut() -> bool,
        listener: Option<&TcpListener>,
        first: &[u8],
    ) -> (SessionEnd, Option<(std::net::TcpStream, Vec<u8>)>) {
        self.decoder.reset();
        self.session = None;
        self.last_request = Instant::now();
        let idle = Duration::from_secs_f64(self.config.idle_timeout_s);
        let mut last_rx = Instant::now();
        let mut buf = [0u8; 8192];
        let mut newcomer: Option<Newcomer> = None;
        if !first.is_empty() {
            if let Err(e) = self.receive(first, stream) {
                return (SessionEnd::Failed(e), None);
            }
        }
        let end = loop {
            if let Some(l) = listener {
                if let Some((s, peer, hello)) = self.poll_newcomer(l, &mut newcomer) {
                    self.stats.takeovers += 1;
                    return (SessionEnd::Displaced(peer), Some((s, hello)));
                }
            }
            if stop() || self.done() {
                break SessionEnd::Stopped;
            }
            match stream.read(&mut buf) {
                Ok(0) => break SessionEnd::Closed,
                Ok(n) => {
                    let frames = self.stats.rx.rx_frames;
                    if let Err(e) = self.receive(&buf[..n], stream) {
                        break SessionEnd::Failed(e);
                    }
                    if self.stats.rx.rx_frames != frames {
                        last_rx = Instant::now();
                    }
                }
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut | io::ErrorKind::Interrupted) => {}
                Err(e) => break SessionEnd::Failed(e),
            }
            if last_rx.elapsed() > idle {
                break SessionEnd::Idle;
            }
        };
        // A host that was waiting with a valid HELLO is served next, without a new connection.
        let next = newcomer.filter(|n| n.last_hello.elapsed().as_secs_f64() < NEWCOMER_WAIT_S).map(|n| (n.stream, Vec::new()));
        (end, next)
    }

    /// Accept at most one waiting connection and read what it sent. Returns it (with its HELLO
    /// re-encoded) when it sent a valid HELLO and the current host has been idle for the
    /// takeover time; drops it when it sends something else, closes, or sends no HELLO for
    /// [`NEWCOMER_WAIT_S`].
    fn poll_newcomer(&mut self, listener: &TcpListener, slot: &mut Option<Newcomer>) -> Option<(std::net::TcpStream, std::net::SocketAddr, Vec<u8>)> {
        if slot.is_none() {
            if let Ok((stream, peer)) = listener.accept() {
                if stream.set_nonblocking(true).is_ok() {
                    *slot = Some(Newcomer { stream, peer, decoder: FrameDecoder::new(), last_hello: Instant::now() });
                }
            }
        }
        let n = slot.as_mut()?;
        let mut buf = [0u8; 1024];
        let mut hello: Option<Vec<u8>> = None;
        let mut drop_it = n.last_hello.elapsed().as_secs_f64() >= NEWCOMER_WAIT_S;
        match n.stream.read(&mut buf) {
            Ok(0) => drop_it = true,
            Ok(k) => {
                for &b in &buf[..k] {
                    if let Feed::Frame(f) = n.decoder.push(b) {
                        match Packet::parse(f) {
                            Ok(p @ Packet { msg: Message::Hello(h), .. }) if h.min_version <= VERSION && VERSION <= h.max_version => {
                                n.last_hello = Instant::now();
                                let mut wire = [0u8; MAX_WIRE];
                                let len = p.encode(&mut wire);
                                hello = Some(wire[..len].to_vec());
                            }
                            _ => drop_it = true,
                        }
                    }
                }
            }
            Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted) => {}
            Err(_) => drop_it = true,
        }
        if drop_it {
            let n = slot.take()?;
            (self.config.log)(&format!("host {} waited without a valid HELLO while another host holds the device; closed", n.peer));
            return None;
        }
        let stale = self.last_request.elapsed().as_secs_f64() >= self.config.takeover_idle_s;
        match hello {
            Some(h) if stale => {
                let n = slot.take()?;
                Some((n.stream, n.peer, h))
            }
            _ => None,
        }
    }

    /// Whether the hardware clock has reached [`DeviceConfig::until_s`].
    pub fn done(&self) -> bool {
        self.hw.now_s() >= self.config.until_s
    }

    /// Serve hosts that connect to `listener`, one at a time (a CIB has one host), until
    /// `stop()` returns true or the clock reaches [`DeviceConfig::until_s`]. Each connection is
    /// logged when it opens and when it ends. With [`DeviceConfig::faults`] set, every
    /// connection's frames pass through a [`FaultyStream`].
    pub fn serve_tcp(&mut self, listener: &TcpListener, stop: &mut dyn FnMut() -> bool) -> Result<DeviceStats> {
        self.serve_tcp_until(listener, stop, f64::INFINITY)
    }

    /// [`CibDevice::serve_tcp`], also stopping once `idle_wall_s` seconds of wall time have
    /// passed since it began while no host is connected: a device alone, whose clock moves only
    /// with requests, still ends (a session in progress is never cut by it).
    pub fn serve_tcp_until(&mut self, listener: &TcpListener, stop: &mut dyn FnMut() -> bool, idle_wall_s: f64) -> Result<DeviceStats> {
        if idle_wall_s.is_nan() || idle_wall_s <= 0.0 {
            return Err(Error::invalid("idle_wall_s", format!("must be > 0 (infinity: never), got {idle_wall_s}")));
        }
        let started = Instant::now();
        let name = listener.local_addr().map(|a| a.to_string()).unwrap_or_else(|_| "?".into());
        listener.set_nonblocking(true).map_err(|e| Error::io(format!("cib listener {name}"), e))?;
        let poll = Duration::from_secs_f64(self.config.poll_s);
        while !stop() && !self.done() && started.elapsed().as_secs_f64() < idle_wall_s {
            match listener.accept() {
                Ok((s, _)) => {
                    // One host after another; a waiting host that displaced an idle one, or
                    // was waiting when the session ended, is served next.
                    let mut next = Some((s, Vec::new()));
                    while let Some((mut s, first)) = next.take() {
                        let peer = s.peer_addr().map(|a| a.to_string()).unwrap_or_else(|_| "?".into());
                        let setup = s.set_nonblocking(false).and_then(|_| s.set_nodelay(true)).and_then(|_| s.set_read_timeout(Some(poll)));
                        if let Err(e) = setup {
                            (self.config.log)(&format!("host {peer}: socket setup failed: {e}"));
                            break;
                        }
                        self.stats.connections += 1;
                        (self.config.log)(&format!("host {peer} connected"));
                        let faults = self.config.faults;
                        let (end, after) = if faults == FaultRates::default() {
                            self.serve_session(&mut s, stop, Some(listener), &first)
                        } else {
                            let seed = self.config.fault_seed.wrapping_add(self.stats.connections);
                            self.serve_session(&mut FaultyStream::new(s, faults, faults, seed), stop, Some(listener), &first)
                        };
                        (self.config.log)(&format!("host {peer}: session ended ({end})"));
                        if matches!(end, SessionEnd::Stopped) {
                            break;
                        }
                        next = after;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => std::thread::sleep(poll.min(Duration::from_millis(5))),
                Err(e) => {
                    (self.config.log)(&format!("accept on {name} failed: {e}"));
                    std::thread::sleep(poll);
                }
            }
        }
        Ok(self.stats)
    }
}
