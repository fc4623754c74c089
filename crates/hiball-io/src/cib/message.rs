//! The messages of the CIB protocol (`docs/cib-protocol.md` §3–§4): one [`Packet`] per frame,
//! encoded into and parsed from a frame's payload, little-endian, fixed layouts. Parsing checks
//! structure (version, type, exact length); the device checks values (ranges, pulse limits).

use super::frame::{seal, MAX_FRAME, MAX_WIRE};
use hiball_models::ceiling::LedAddress;

/// Protocol version this implementation speaks (the header's first byte).
pub const VERSION: u8 = 1;

/// Message type codes (the header's second byte). Host → device below `0x80`, device → host
/// from `0x80`.
pub mod kind {
    /// Host → device: open a session, ask for the capabilities.
    pub const HELLO: u8 = 0x01;
    /// Host → device: flash one LED and read one LEPD with dark-light-dark.
    pub const MEASURE: u8 = 0x02;
    /// Host → device: let time pass without measuring.
    pub const WAIT: u8 = 0x03;
    /// Host → device: keep-alive; asks for the device clock and counters.
    pub const PING: u8 = 0x04;
    /// Device → host: the answer to HELLO.
    pub const CAPS: u8 = 0x81;
    /// Device → host: the samples of one MEASURE.
    pub const SAMPLE: u8 = 0x82;
    /// Device → host: a WAIT done.
    pub const ACK: u8 = 0x83;
    /// Device → host: the answer to PING.
    pub const PONG: u8 = 0x84;
    /// Device → host: a frame was lost or out of order; resend from this sequence number.
    pub const NAK: u8 = 0x85;
    /// Device → host: a request was refused.
    pub const ERROR: u8 = 0x86;
}

/// Bytes before the body: version (1), type (1), sequence number (4).
pub const HEADER_LEN: usize = 6;
/// Longest ERROR text, bytes of UTF-8 (longer texts are cut at a character boundary).
pub const MAX_ERROR_TEXT: usize = 200;

/// HELLO: the host opens (or re-opens) a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Hello {
    /// Oldest protocol version the host speaks.
    pub min_version: u8,
    /// Newest protocol version the host speaks.
    pub max_version: u8,
    /// Requests the host wants to keep outstanding (the device may grant fewer).
    pub window: u8,
    /// The sequence number of the session's first MEASURE or WAIT.
    pub first_seq: u32,
}

/// MEASURE: flash one LED and read one LEPD (§4.3, §5.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasureCmd {
    /// Tether interface, `0..2` (§4.3: "two tether interfaces").
    pub tether: u8,
    /// Position of the HiBall on its tether's daisy chain, `0..2` (0 nearest the CIB).
    pub unit: u8,
    /// LEPD to read, `0..6` (§4.1).
    pub lepd: u8,
    /// The LED's hardware address: ceiling port, panel-select code, LED on the panel (§4.2).
    pub address: LedAddress,
    /// A/D samples accumulated per phase (sets the LED on-time, `sensor::timing`).
    pub integrations: u16,
    /// LED current, amperes (IEEE-754 binary64; see the document, §4.2, on why not a DAC code).
    pub current_a: f64,
}

/// CAPS: what the device is and offers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Caps {
    /// Protocol version chosen for the session.
    pub version: u8,
    /// Ceiling ports (4).
    pub ports: u8,
    /// Tether interfaces (2).
    pub tethers: u8,
    /// HiBalls a tether's daisy chain can carry (2).
    pub units_per_tether: u8,
    /// HiBalls attached now (1 to 4), numbered as in [`ball_of`].
    pub balls: u8,
    /// Requests the device accepts outstanding (the session's window).
    pub window: u8,
    /// Largest integrations per phase the device accepts.
    pub max_integrations: u16,
    /// LEDs on the ceiling the device drives (a sanity check against the host's layout).
    pub num_leds: u32,
    /// Device clock now, seconds.
    pub now_s: f64,
}

/// SAMPLE: the answer to one MEASURE.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Echo of the request's tether.
    pub tether: u8,
    /// Echo of the request's unit.
    pub unit: u8,
    /// Echo of the request's LEPD.
    pub lepd: u8,
    /// Echo of the request's LED address.
    pub address: LedAddress,
    /// Samples accumulated per phase.
    pub integrations: u16,
    /// Middle of the LED flash on the device clock, seconds.
    pub t_s: f64,
    /// Wall time of the whole dark-light-dark cycle, seconds.
    pub duration_s: f64,
    /// Device clock after the cycle, seconds.
    pub now_s: f64,
    /// Accumulated counts: dark before, light, dark after; each x+, x−, y+, y−.
    pub counts: [[i32; 4]; 3],
}

/// The device's receive counters, sent in every PONG.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct DeviceCounters {
    /// Valid frames received.
    pub rx_frames: u32,
    /// Frames refused for a CRC mismatch.
    pub rx_crc_errors: u32,
    /// Frames refused as malformed (COBS, length, version, type).
    pub rx_malformed: u32,
    /// Requests ahead of the expected sequence number (a gap: dropped, NAKed).
    pub rx_out_of_order: u32,
    /// Requests already executed (answered again from the cache).
    pub rx_duplicates: u32,
}

/// Why a NAK was sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NakReason {
    /// A frame failed its CRC.
    Crc = 1,
    /// A frame was malformed.
    Malformed = 2,
    /// A request arrived ahead of the expected sequence number.
    Gap = 3,
}

/// What an ERROR reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorCode {
    /// A value out of range (ball, LEPD, LED address, drive); the text says which.
    Invalid = 1,
    /// The flash would break an LED pulse limit (§4.2); refused, never executed.
    Limit = 2,
    /// No protocol version in common.
    Version = 3,
    /// A request that is not valid here (unknown type, a MEASURE before HELLO).
    BadMessage = 4,
}

/// One message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message<'a> {
    /// See [`Hello`].
    Hello(Hello),
    /// See [`MeasureCmd`].
    Measure(MeasureCmd),
    /// Let `dt_s` seconds pass without measuring.
    Wait {
        /// Seconds to wait.
        dt_s: f64,
    },
    /// Keep-alive.
    Ping,
    /// See [`Caps`].
    Caps(Caps),
    /// See [`Sample`].
    Sample(Sample),
    /// A WAIT done: the device clock now.
    Ack {
        /// Device clock, seconds.
        now_s: f64,
    },
    /// The answer to PING.
    Pong {
        /// Device clock, seconds.
        now_s: f64,
        /// The device's receive counters.
        counters: DeviceCounters,
    },
    /// Resend from the packet's sequence number.
    Nak {
        /// Why.
        reason: NakReason,
    },
    /// A request refused.
    Error {
        /// What kind of refusal.
        code: ErrorCode,
        /// Human-readable reason (UTF-8, at most [`MAX_ERROR_TEXT`] bytes).
        text: &'a str,
    },
}

/// One frame's content: the sequence number and the message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Packet<'a> {
    /// MEASURE and WAIT: the request's sequence number; their answers (SAMPLE, ACK, ERROR) echo
    /// it; NAK carries the number to resend from; HELLO/CAPS and PING/PONG carry a token the
    /// answer echoes.
    pub seq: u32,
    /// The message.
    pub msg: Message<'a>,
}

/// Why a payload was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParseError {
    /// Not version 1.
    Version(u8),
    /// An unknown type code.
    UnknownType(u8),
    /// The body is not the type's exact length.
    Length {
        /// The type code.
        kind: u8,
        /// The body length received.
        len: usize,
    },
    /// A field that cannot be decoded (an unknown NAK reason or error code, bad UTF-8).
    Field(&'static str),
}

impl std::fmt::Display for ParseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParseError::Version(v) => write!(f, "protocol version {v} (this side speaks {VERSION})"),
            ParseError::UnknownType(k) => write!(f, "unknown message type 0x{k:02x}"),
            ParseError::Length { kind, len } => write!(f, "message type 0x{kind:02x} with a {len}-byte body (wrong length)"),
            ParseError::Field(what) => write!(f, "undecodable field: {what}"),
        }
    }
}

/// The HiBall index (`0..4`, [`hiball_models::device::BallIndex`]) of the unit at position `unit` on
/// tether `tether`: `ball = tether + 2·unit`. Balls 0 and 1 are the first units on the two
/// tethers, so one or two HiBalls never share a tether (chosen: each tether's link then carries
/// one ball's traffic).
pub fn ball_of(tether: u8, unit: u8) -> u8 {
    tether + 2 * unit
}

/// The inverse of [`ball_of`]: `(tether, unit) = (ball % 2, ball / 2)`.
pub fn tether_of(ball: u8) -> (u8, u8) {
    (ball % 2, ball / 2)
}

struct Writer {
    buf: [u8; MAX_FRAME - 4],
    n: usize,
}

impl Writer {
    fn u8(&mut self, v: u8) {
        self.bytes(&[v]);
    }
    fn u16(&mut self, v: u16) {
        self.bytes(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.bytes(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.bytes(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_le_bytes());
    }
    fn address(&mut self, a: &LedAddress) {
        self.u8(a.port);
        self.u16(a.panel_code);
        self.u8(a.led);
    }
    fn bytes(&mut self, b: &[u8]) {
        // Every message's body is bounded by construction (ERROR text is cut to 200 bytes).
        let end = (self.n + b.len()).min(self.buf.len());
        let take = end - self.n;
        self.buf[self.n..end].copy_from_slice(&b[..take]);
        self.n = end;
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        // Lengths are checked before any field is read.
        let mut out = [0u8; N];
        out.copy_from_slice(&self.buf[self.pos..self.pos + N]);
        self.pos += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn address(&mut self) -> LedAddress {
        LedAddress { port: self.u8(), panel_code: self.u16(), led: self.u8() }
    }
    fn rest(&mut self) -> &'a [u8] {
        let r = &self.buf[self.pos..];
        self.pos = self.buf.len();
        r
    }
}

/// Body length of each fixed-length type (ERROR is variable: 2 + text).
fn body_len(kind: u8) -> Option<usize> {
    Some(match kind {
        kind::HELLO => 7,
        kind::MEASURE => 17,
        kind::WAIT => 8,
        kind::PING => 0,
        kind::CAPS => 20,
        kind::SAMPLE => 81,
        kind::ACK => 8,
        kind::PONG => 28,
        kind::NAK => 1,
        _ => return None,
    })
}

/// Cut `text` to at most `max` bytes at a character boundary.
fn cut(text: &str, max: usize) -> &str {
    if text.len() <= max {
        return text;
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    &text[..end]
}

impl<'a> Packet<'a> {
    /// The type code of this packet's message.
    pub fn kind(&self) -> u8 {
        match self.msg {
            Message::Hello(_) => kind::HELLO,
            Message::Measure(_) => kind::MEASURE,
            Message::Wait { .. } => kind::WAIT,
            Message::Ping => kind::PING,
            Message::Caps(_) => kind::CAPS,
            Message::Sample(_) => kind::SAMPLE,
            Message::Ack { .. } => kind::ACK,
            Message::Pong { .. } => kind::PONG,
            Message::Nak { .. } => kind::NAK,
            Message::Error { .. } => kind::ERROR,
        }
    }

    /// The payload (header + body, no CRC) into `out`; returns its length.
    pub fn encode_payload(&self, out: &mut [u8; MAX_FRAME - 4]) -> usize {
        let mut w = Writer { buf: [0; MAX_FRAME - 4], n: 0 };
        w.u8(VERSION);
        w.u8(self.kind());
        w.u32(self.seq);
        match &self.msg {
            Message::Hello(h) => {
                w.u8(h.min_version);
                w.u8(h.max_version);
                w.u8(h.window);
                w.u32(h.first_seq);
            }
            Message::Measure(m) => {
                w.u8(m.tether);
                w.u8(m.unit);
                w.u8(m.lepd);
                w.address(&m.address);
                w.u16(m.integrations);
                w.f64(m.current_a);
            }
            Message::Wait { dt_s } => w.f64(*dt_s),
            Message::Ping => {}
            Message::Caps(c) => {
                w.u8(c.version);
                w.u8(c.ports);
                w.u8(c.tethers);
                w.u8(c.units_per_tether);
                w.u8(c.balls);
                w.u8(c.window);
                w.u16(c.max_integrations);
                w.u32(c.num_leds);
                w.f64(c.now_s);
            }
            Message::Sample(s) => {
                w.u8(s.tether);
                w.u8(s.unit);
                w.u8(s.lepd);
                w.address(&s.address);
                w.u16(s.integrations);
                w.f64(s.t_s);
                w.f64(s.duration_s);
                w.f64(s.now_s);
                for phase in &s.counts {
                    for &c in phase {
                        w.i32(c);
                    }
                }
            }
            Message::Ack { now_s } => w.f64(*now_s),
            Message::Pong { now_s, counters } => {
                w.f64(*now_s);
                w.u32(counters.rx_frames);
                w.u32(counters.rx_crc_errors);
                w.u32(counters.rx_malformed);
                w.u32(counters.rx_out_of_order);
                w.u32(counters.rx_duplicates);
            }
            Message::Nak { reason } => w.u8(*reason as u8),
            Message::Error { code, text } => {
                let t = cut(text, MAX_ERROR_TEXT);
                w.u8(*code as u8);
                w.u8(t.len() as u8);
                w.bytes(t.as_bytes());
            }
        }
        out[..w.n].copy_from_slice(&w.buf[..w.n]);
        w.n
    }

    /// The whole frame on the wire (payload, CRC, COBS, delimiter) into `out`; returns its
    /// length.
    pub fn encode(&self, out: &mut [u8; MAX_WIRE]) -> usize {
        let mut payload = [0u8; MAX_FRAME - 4];
        let n = self.encode_payload(&mut payload);
        // The longest payload (an ERROR: 6 + 2 + 200 bytes) is below MAX_FRAME - 4.
        seal(&payload[..n], out).unwrap_or(0)
    }

    /// Parse a frame's payload (CRC already checked and removed).
    pub fn parse(payload: &'a [u8]) -> Result<Packet<'a>, ParseError> {
        if payload.len() < HEADER_LEN {
            return Err(ParseError::Length { kind: payload.get(1).copied().unwrap_or(0), len: payload.len() });
        }
        let version = payload[0];
        if version != VERSION {
            return Err(ParseError::Version(version));
        }
        let k = payload[1];
        let seq = u32::from_le_bytes([payload[2], payload[3], payload[4], payload[5]]);
        let body = &payload[HEADER_LEN..];
        match (k, body_len(k)) {
            (kind::ERROR, _) => {
                if body.len() < 2 || body.len() != 2 + body[1] as usize || body[1] as usize > MAX_ERROR_TEXT {
                    return Err(ParseError::Length { kind: k, len: body.len() });
                }
            }
            (_, Some(n)) if n == body.len() => {}
            (_, Some(_)) => return Err(ParseError::Length { kind: k, len: body.len() }),
            (_, None) => return Err(ParseError::UnknownType(k)),
        }
        let mut r = Reader { buf: body, pos: 0 };
        let msg = match k {
            kind::HELLO => Message::Hello(Hello { min_version: r.u8(), max_version: r.u8(), window: r.u8(), first_seq: r.u32() }),
            kind::MEASURE => Message::Measure(MeasureCmd {
                tether: r.u8(),
                unit: r.u8(),
                lepd: r.u8(),
                address: r.address(),
                integrations: r.u16(),
                current_a: r.f64(),
            }),
            kind::WAIT => Message::Wait { dt_s: r.f64() },
            kind::PING => Message::Ping,
            kind::CAPS => Message::Caps(Caps {
                version: r.u8(),
                ports: r.u8(),
                tethers: r.u8(),
                units_per_tether: r.u8(),
                balls: r.u8(),
                window: r.u8(),
                max_integrations: r.u16(),
                num_leds: r.u32(),
                now_s: r.f64(),
            }),
            kind::SAMPLE => {
                let (tether, unit, lepd, address, integrations) = (r.u8(), r.u8(), r.u8(), r.address(), r.u16());
                let (t_s, duration_s, now_s) = (r.f64(), r.f64(), r.f64());
                let mut counts = [[0i32; 4]; 3];
                for phase in &mut counts {
                    for c in phase.iter_mut() {
                        *c = r.i32();
                    }
                }
                Message::Sample(Sample { tether, unit, lepd, address, integrations, t_s, duration_s, now_s, counts })
            }
            kind::ACK => Message::Ack { now_s: r.f64() },
            kind::PONG => Message::Pong {
                now_s: r.f64(),
                counters: DeviceCounters {
                    rx_frames: r.u32(),
                    rx_crc_errors: r.u32(),
                    rx_malformed: r.u32(),
                    rx_out_of_order: r.u32(),
                    rx_duplicates: r.u32(),
                },
            },
            kind::NAK => Message::Nak {
                reason: match r.u8() {
                    1 => NakReason::Crc,
                    2 => NakReason::Malformed,
                    3 => NakReason::Gap,
                    _ => return Err(ParseError::Field("NAK reason")),
                },
            },
            _ => {
                let code = match r.u8() {
                    1 => ErrorCode::Invalid,
                    2 => ErrorCode::Limit,
                    3 => ErrorCode::Version,
                    4 => ErrorCode::BadMessage,
                    _ => return Err(ParseError::Field("error code")),
                };
                let _len = r.u8();
                let text = std::str::from_utf8(r.rest()).map_err(|_| ParseError::Field("error text is not UTF-8"))?;
                Message::Error { code, text }
            }
        };
        Ok(Packet { seq, msg })
    }
}
