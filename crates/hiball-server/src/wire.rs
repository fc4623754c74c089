//! The VRPN 07.xx message layer: pure encode/decode functions, no I/O.
//!
//! Everything here follows `protocol.md` (the project's VRPN notes, written from vrpn/vrpn at
//! 893c749, cookie version 07.38) and was checked byte for byte against captures of the stock
//! `vrpn_server` and `vrpn_print_devices` (see `tests/vrpn.rs`). Section numbers below (§4, §5,
//! ...) are those of `protocol.md`.
//!
//! All integers and doubles on the wire are big-endian; doubles are IEEE-754 binary64.
//! Quaternions are written x, y, z, w (w last), the crate's convention too.

use std::net::Ipv4Addr;

use hiball_models::{Error, Result};

/// Length of the magic cookie that opens each direction of a TCP stream (§4).
pub const COOKIE_LEN: usize = 24;
/// The version string at the start of the cookie (§4): we speak 07.38, as the captured server.
pub const COOKIE_VERSION: &[u8; 16] = b"vrpn: ver. 07.38";
/// The part of a received cookie that must match for compatibility (§4: up to the last `.`).
pub const COOKIE_MAJOR_PREFIX: &[u8; 14] = b"vrpn: ver. 07.";
/// Length of a message header (§5).
pub const HEADER_LEN: usize = 24;
/// Largest padded payload a stock receiver accepts on TCP (§5: its body buffer is 64008 bytes).
pub const MAX_PAYLOAD_LEN: usize = 64_000;
/// Largest UDP datagram a stock receiver reads whole (§5: 1500-byte MTU minus IP/UDP headers).
pub const MAX_DATAGRAM_LEN: usize = 1472;
/// Names (sender and type) are limited to 100 bytes including the NUL (§7.1, `vrpn_CNAME`).
pub const MAX_NAME_LEN: usize = 99;

/// System message type: sender description (§7.1).
pub const SENDER_DESCRIPTION: i32 = -1;
/// System message type: type description (§7.2).
pub const TYPE_DESCRIPTION: i32 = -2;
/// System message type: UDP description; the header's sender field carries the port (§7.3).
pub const UDP_DESCRIPTION: i32 = -3;
/// System message type: log description (§7.4); a server ignores it.
pub const LOG_DESCRIPTION: i32 = -4;

/// Type name of a tracker pose report (§10.1), payload [`POS_QUAT_LEN`] bytes.
pub const TYPE_POS_QUAT: &str = "vrpn_Tracker Pos_Quat";
/// Type name of a tracker velocity report (§10.1), payload [`VELOCITY_LEN`] bytes.
pub const TYPE_VELOCITY: &str = "vrpn_Tracker Velocity";
/// Type name of a tracker acceleration report (§10.1), payload [`VELOCITY_LEN`] bytes.
pub const TYPE_ACCELERATION: &str = "vrpn_Tracker Acceleration";
/// Type name of the client's keep-alive (§9), empty payload.
pub const TYPE_PING: &str = "vrpn_Base ping_message";
/// Type name of the server's answer to a ping (§9), empty payload.
pub const TYPE_PONG: &str = "vrpn_Base pong_message";
/// Type name of text messages (§11); a server ignores the client's.
pub const TYPE_TEXT: &str = "vrpn_Base text_message";

/// Payload length of `vrpn_Tracker Pos_Quat` (§10.2); the client drops the connection otherwise.
pub const POS_QUAT_LEN: usize = 64;
/// Payload length of `vrpn_Tracker Velocity` and `Acceleration` (§10.2).
pub const VELOCITY_LEN: usize = 72;
/// A whole Pos_Quat message on the wire: header + payload, no padding needed.
pub const POS_QUAT_MSG_LEN: usize = HEADER_LEN + POS_QUAT_LEN;
/// A whole Velocity message on the wire: header + payload, no padding needed.
pub const VELOCITY_MSG_LEN: usize = HEADER_LEN + VELOCITY_LEN;

fn bad(msg: impl Into<String>) -> Error {
    Error::invalid("VRPN message", msg)
}

/// The cookie this side sends (§4): `vrpn: ver. 07.38`, two spaces, the remote log mode as an
/// ASCII digit, five NUL bytes. A server sends `log_mode = 0`.
pub fn cookie(log_mode: u8) -> Result<[u8; COOKIE_LEN]> {
    if log_mode > 3 {
        return Err(Error::invalid("VRPN log mode", format!("{log_mode} is not in 0..=3")));
    }
    let mut c = [0u8; COOKIE_LEN];
    c[..16].copy_from_slice(COOKIE_VERSION);
    c[16] = b' ';
    c[17] = b' ';
    c[18] = b'0' + log_mode;
    Ok(c)
}

/// A peer's cookie, decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PeerCookie {
    /// The peer's minor version (`07.mm`), for information only (§4: a mismatch is harmless).
    pub minor: u8,
    /// The remote log mode the peer asks of us: bit 0 incoming, bit 1 outgoing (§4).
    pub log_mode: u8,
}

/// Check a received cookie as the stock receiver does (§4): the first 14 bytes must be
/// `vrpn: ver. 07.`, byte 18 a digit `0`..`3`. The minor version is returned, not checked.
pub fn parse_cookie(bytes: &[u8]) -> Result<PeerCookie> {
    if bytes.len() < COOKIE_LEN {
        return Err(bad(format!("cookie is {} bytes, expected {COOKIE_LEN}", bytes.len())));
    }
    if &bytes[..14] != COOKIE_MAJOR_PREFIX {
        return Err(bad(format!(
            "bad cookie {:?}: expected it to start with \"vrpn: ver. 07.\"",
            String::from_utf8_lossy(&bytes[..16])
        )));
    }
    let minor = match (bytes[14], bytes[15]) {
        (a @ b'0'..=b'9', b @ b'0'..=b'9') => (a - b'0') * 10 + (b - b'0'),
        _ => return Err(bad("bad cookie: minor version is not two digits")),
    };
    let log_mode = match bytes[18] {
        d @ b'0'..=b'3' => d - b'0',
        d => return Err(bad(format!("bad cookie: log mode byte 0x{d:02x} is not '0'..'3'"))),
    };
    Ok(PeerCookie { minor, log_mode })
}

/// A message time stamp: `gettimeofday` seconds and microseconds since the Unix epoch (§5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub struct Timestamp {
    /// Whole seconds since 1970-01-01 UTC.
    pub secs: u32,
    /// Microseconds, 0..=999999.
    pub usecs: u32,
}

impl Timestamp {
    /// From seconds since the Unix epoch, rounded to the nearest microsecond. Times before
    /// the epoch or after 2106 (the u32 range) are clamped.
    pub fn from_unix_s(t_s: f64) -> Self {
        if t_s.is_nan() || t_s <= 0.0 {
            return Timestamp::default();
        }
        let total_us = (t_s * 1e6).round();
        if total_us >= (u32::MAX as f64 + 1.0) * 1e6 {
            return Timestamp { secs: u32::MAX, usecs: 999_999 };
        }
        let total_us = total_us as u64;
        Timestamp { secs: (total_us / 1_000_000) as u32, usecs: (total_us % 1_000_000) as u32 }
    }
    /// Seconds since the Unix epoch.
    pub fn to_unix_s(self) -> f64 {
        self.secs as f64 + self.usecs as f64 * 1e-6
    }
    /// The system clock now.
    pub fn now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Timestamp { secs: d.as_secs().min(u32::MAX as u64) as u32, usecs: d.subsec_micros() }
    }
}

/// A decoded message header (§5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Unpadded payload length in bytes (the length word minus 24).
    pub payload_len: usize,
    /// The sender's time stamp.
    pub time: Timestamp,
    /// Sender ID in the sending peer's numbering (the UDP port for [`UDP_DESCRIPTION`], the
    /// described ID for descriptions).
    pub sender: i32,
    /// Message type ID in the sending peer's numbering; negative for system messages.
    pub msg_type: i32,
    /// Per-channel sequence number; receivers ignore it (§5).
    pub seq: u32,
}

/// Number of pad bytes after a payload of `payload_len` bytes: `(8 - len % 8) % 8` (§5).
pub fn pad_len(payload_len: usize) -> usize {
    (8 - payload_len % 8) % 8
}

/// Bytes a message with this payload takes on the wire: header, payload and padding.
pub fn wire_len(payload_len: usize) -> usize {
    HEADER_LEN + payload_len + pad_len(payload_len)
}

fn be_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn be_i32(b: &[u8], at: usize) -> i32 {
    be_u32(b, at) as i32
}
fn be_f64(b: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    f64::from_be_bytes(a)
}

/// Write a header into the first 24 bytes of `out`.
fn put_header(out: &mut [u8], payload_len: usize, time: Timestamp, sender: i32, msg_type: i32, seq: u32) {
    out[0..4].copy_from_slice(&((HEADER_LEN + payload_len) as u32).to_be_bytes());
    out[4..8].copy_from_slice(&time.secs.to_be_bytes());
    out[8..12].copy_from_slice(&time.usecs.to_be_bytes());
    out[12..16].copy_from_slice(&sender.to_be_bytes());
    out[16..20].copy_from_slice(&msg_type.to_be_bytes());
    out[20..24].copy_from_slice(&seq.to_be_bytes());
}

/// Append one framed message to `out`: header (length = 24 + unpadded payload), payload and
/// zeroed padding to a multiple of 8 (§5). Fails if the padded payload exceeds
/// [`MAX_PAYLOAD_LEN`].
pub fn encode_message(
    out: &mut Vec<u8>,
    time: Timestamp,
    sender: i32,
    msg_type: i32,
    seq: u32,
    payload: &[u8],
) -> Result<()> {
    if payload.len() + pad_len(payload.len()) > MAX_PAYLOAD_LEN {
        return Err(bad(format!("payload of {} bytes is over {MAX_PAYLOAD_LEN}", payload.len())));
    }
    let start = out.len();
    out.resize(start + HEADER_LEN, 0);
    put_header(&mut out[start..], payload.len(), time, sender, msg_type, seq);
    out.extend_from_slice(payload);
    out.resize(out.len() + pad_len(payload.len()), 0);
    Ok(())
}

/// Decode a header from the first 24 bytes of `bytes`. Rejects a length word below 24 or a
/// padded payload over [`MAX_PAYLOAD_LEN`] (the stock receiver could not take it either).
pub fn decode_header(bytes: &[u8]) -> Result<Header> {
    if bytes.len() < HEADER_LEN {
        return Err(bad(format!("header needs {HEADER_LEN} bytes, got {}", bytes.len())));
    }
    let len = be_u32(bytes, 0) as usize;
    if len < HEADER_LEN {
        return Err(bad(format!("length word {len} is below the header length {HEADER_LEN}")));
    }
    let payload_len = len - HEADER_LEN;
    if payload_len + pad_len(payload_len) > MAX_PAYLOAD_LEN {
        return Err(bad(format!("length word {len} is over the limit of {}", MAX_PAYLOAD_LEN + HEADER_LEN)));
    }
    let usecs = be_u32(bytes, 8);
    if usecs > 999_999 {
        return Err(bad(format!("time stamp microseconds {usecs} is over 999999")));
    }
    Ok(Header {
        payload_len,
        time: Timestamp { secs: be_u32(bytes, 4), usecs },
        sender: be_i32(bytes, 12),
        msg_type: be_i32(bytes, 16),
        seq: be_u32(bytes, 20),
    })
}

/// One message borrowed from a receive buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Message<'a> {
    /// Its header.
    pub header: Header,
    /// The unpadded payload (pad bytes are skipped, their contents are undefined, §5).
    pub payload: &'a [u8],
}

/// Take the first message from `buf`: `Ok(Some((message, bytes_used)))`, `Ok(None)` if `buf`
/// does not yet hold a whole message (read more), or an error if the header is invalid.
pub fn next_message(buf: &[u8]) -> Result<Option<(Message<'_>, usize)>> {
    if buf.len() < HEADER_LEN {
        return Ok(None);
    }
    let header = decode_header(buf)?;
    let total = wire_len(header.payload_len);
    if buf.len() < total {
        return Ok(None);
    }
    let payload = &buf[HEADER_LEN..HEADER_LEN + header.payload_len];
    Ok(Some((Message { header, payload }, total)))
}

/// Split a UDP datagram into its messages (§5: a datagram holds only whole messages).
pub fn split_datagram(datagram: &[u8]) -> Result<Vec<Message<'_>>> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < datagram.len() {
        match next_message(&datagram[at..])? {
            Some((m, used)) => {
                out.push(m);
                at += used;
            }
            None => return Err(bad(format!("datagram ends inside a message at byte {at}"))),
        }
    }
    Ok(out)
}

/// Overwrite the sequence word of every message in `buf` (whole messages back to back) with
/// consecutive numbers from `*next_seq` (§5: counted per channel; receivers ignore it).
pub fn stamp_sequence(buf: &mut [u8], next_seq: &mut u32) -> Result<()> {
    let mut at = 0;
    while at < buf.len() {
        let h = decode_header(&buf[at..])?;
        buf[at + 20..at + 24].copy_from_slice(&next_seq.to_be_bytes());
        *next_seq = next_seq.wrapping_add(1);
        at += wire_len(h.payload_len);
    }
    if at != buf.len() {
        return Err(bad("buffer ends inside a message"));
    }
    Ok(())
}

/// Payload of a sender or type description (§7.1, §7.2): u32 strlen+1, the name, one NUL.
pub fn name_payload(name: &str) -> Result<Vec<u8>> {
    if name.is_empty() || name.len() > MAX_NAME_LEN || name.as_bytes().contains(&0) {
        return Err(Error::invalid(
            "VRPN name",
            format!("{name:?} must be 1..={MAX_NAME_LEN} bytes without NUL"),
        ));
    }
    let mut p = Vec::with_capacity(4 + name.len() + 1);
    p.extend_from_slice(&((name.len() + 1) as u32).to_be_bytes());
    p.extend_from_slice(name.as_bytes());
    p.push(0);
    Ok(p)
}

/// Append a sender description (§7.1): the header's sender field is the ID described.
pub fn encode_sender_description(out: &mut Vec<u8>, time: Timestamp, id: i32, name: &str, seq: u32) -> Result<()> {
    encode_message(out, time, id, SENDER_DESCRIPTION, seq, &name_payload(name)?)
}

/// Append a type description (§7.2): the header's sender field is the type ID described.
pub fn encode_type_description(out: &mut Vec<u8>, time: Timestamp, id: i32, name: &str, seq: u32) -> Result<()> {
    encode_message(out, time, id, TYPE_DESCRIPTION, seq, &name_payload(name)?)
}

/// Append a UDP description (§7.3): "send your low-latency messages to `host`:`port`"; the
/// port travels in the header's sender field, the payload is the dotted quad and a NUL.
pub fn encode_udp_description(out: &mut Vec<u8>, time: Timestamp, host: Ipv4Addr, port: u16, seq: u32) -> Result<()> {
    let mut p = host.to_string().into_bytes();
    p.push(0);
    encode_message(out, time, port as i32, UDP_DESCRIPTION, seq, &p)
}

/// Decode the name of a sender or type description (§7.1, §7.2). The length field counts
/// the NUL; the name must be UTF-8 and at most [`MAX_NAME_LEN`] bytes.
pub fn parse_name_payload(payload: &[u8]) -> Result<&str> {
    if payload.len() < 5 {
        return Err(bad(format!("description payload of {} bytes is too short", payload.len())));
    }
    let n = be_u32(payload, 0) as usize;
    if !(2..=MAX_NAME_LEN + 1).contains(&n) || 4 + n > payload.len() {
        return Err(bad(format!("description name length {n} does not fit its payload of {} bytes", payload.len())));
    }
    let bytes = &payload[4..4 + n - 1];
    if bytes.contains(&0) {
        return Err(bad("description name contains a NUL"));
    }
    std::str::from_utf8(bytes).map_err(|_| bad("description name is not UTF-8"))
}

/// Decode a UDP description (§7.3): the address from the payload (dotted quad, NUL-terminated)
/// and the port from the header's sender field.
pub fn parse_udp_description(header: &Header, payload: &[u8]) -> Result<(Ipv4Addr, u16)> {
    let port = u16::try_from(header.sender)
        .ok()
        .filter(|p| *p != 0)
        .ok_or_else(|| bad(format!("UDP description port {} is not 1..=65535", header.sender)))?;
    let text = payload.split(|b| *b == 0).next().unwrap_or(&[]);
    let host = std::str::from_utf8(text)
        .ok()
        .and_then(|s| s.parse::<Ipv4Addr>().ok())
        .ok_or_else(|| bad(format!("UDP description host {:?} is not an IPv4 address", String::from_utf8_lossy(text))))?;
    Ok((host, port))
}

/// The UDP connection request a default-mode client sends to the server's port (§3.1):
/// `"<IPv4> <TCP listen port>"` and one NUL, no framing.
pub fn encode_connection_request(host: Ipv4Addr, tcp_port: u16) -> Vec<u8> {
    let mut d = format!("{host} {tcp_port}").into_bytes();
    d.push(0);
    d
}

/// Decode a UDP connection request (§3.1) with the stock server's checks: two fields
/// separated by one space, the host made only of letters, digits and dots, port >= 1024,
/// optionally NUL-terminated. Returns the host text (often a dotted quad) and the port.
pub fn parse_connection_request(datagram: &[u8]) -> Result<(&str, u16)> {
    let what = "VRPN connection request";
    let text = match datagram.iter().position(|b| *b == 0) {
        Some(i) => &datagram[..i],
        None => datagram,
    };
    let text = std::str::from_utf8(text).map_err(|_| Error::invalid(what, "not ASCII"))?;
    let mut fields = text.split(' ');
    let (host, port) = match (fields.next(), fields.next(), fields.next()) {
        (Some(h), Some(p), None) => (h, p),
        _ => return Err(Error::invalid(what, format!("{text:?} is not \"<host> <port>\""))),
    };
    if host.is_empty() || host.len() > MAX_NAME_LEN || !host.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'.') {
        return Err(Error::invalid(what, format!("host {host:?} is not letters, digits and dots")));
    }
    let port: u16 = port
        .parse()
        .ok()
        .filter(|p| *p >= 1024)
        .ok_or_else(|| Error::invalid(what, format!("port {port:?} is not a number in 1024..=65535")))?;
    Ok((host, port))
}

/// One sensor's pose, as in `vrpn_Tracker Pos_Quat` (§10.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosQuat {
    /// Sensor number, >= 0 (a negative one makes the client drop the connection).
    pub sensor: i32,
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Orientation, unit quaternion x, y, z, w.
    pub quat_xyzw: [f64; 4],
}

/// One sensor's velocity (or acceleration), as in `vrpn_Tracker Velocity` (§10.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelQuat {
    /// Sensor number, >= 0.
    pub sensor: i32,
    /// Linear velocity, m/s (acceleration: m/s²).
    pub linear: [f64; 3],
    /// The rotation over `dt_s`, unit quaternion x, y, z, w.
    pub quat_xyzw: [f64; 4],
    /// Seconds over which `quat_xyzw` applies.
    pub dt_s: f64,
}

fn put_sensor(p: &mut [u8], sensor: i32) -> Result<()> {
    if sensor < 0 {
        return Err(Error::invalid("VRPN sensor", format!("{sensor} is negative")));
    }
    // The filler word repeats the sensor number, as the stock server and vrpn-rs do (§10.2).
    p[0..4].copy_from_slice(&sensor.to_be_bytes());
    p[4..8].copy_from_slice(&sensor.to_be_bytes());
    Ok(())
}

fn put_f64s(p: &mut [u8], at: usize, v: &[f64]) {
    for (i, x) in v.iter().enumerate() {
        p[at + 8 * i..at + 8 * i + 8].copy_from_slice(&x.to_be_bytes());
    }
}

/// Encode a `Pos_Quat` payload (64 bytes, §10.2).
pub fn encode_pos_quat(r: &PosQuat) -> Result<[u8; POS_QUAT_LEN]> {
    let mut p = [0u8; POS_QUAT_LEN];
    put_sensor(&mut p, r.sensor)?;
    put_f64s(&mut p, 8, &r.position_m);
    put_f64s(&mut p, 32, &r.quat_xyzw);
    Ok(p)
}

/// Encode a `Velocity`/`Acceleration` payload (72 bytes, §10.2).
pub fn encode_vel_quat(r: &VelQuat) -> Result<[u8; VELOCITY_LEN]> {
    let mut p = [0u8; VELOCITY_LEN];
    put_sensor(&mut p, r.sensor)?;
    put_f64s(&mut p, 8, &r.linear);
    put_f64s(&mut p, 32, &r.quat_xyzw);
    put_f64s(&mut p, 64, &[r.dt_s]);
    Ok(p)
}

fn get_sensor(p: &[u8]) -> Result<i32> {
    let s = be_i32(p, 0);
    if s < 0 {
        return Err(bad(format!("sensor number {s} is negative")));
    }
    Ok(s)
}

/// Decode a `Pos_Quat` payload; it must be exactly 64 bytes, as the stock client requires.
pub fn decode_pos_quat(p: &[u8]) -> Result<PosQuat> {
    if p.len() != POS_QUAT_LEN {
        return Err(bad(format!("Pos_Quat payload is {} bytes, expected {POS_QUAT_LEN}", p.len())));
    }
    Ok(PosQuat {
        sensor: get_sensor(p)?,
        position_m: [be_f64(p, 8), be_f64(p, 16), be_f64(p, 24)],
        quat_xyzw: [be_f64(p, 32), be_f64(p, 40), be_f64(p, 48), be_f64(p, 56)],
    })
}

/// Decode a `Velocity`/`Acceleration` payload; it must be exactly 72 bytes.
pub fn decode_vel_quat(p: &[u8]) -> Result<VelQuat> {
    if p.len() != VELOCITY_LEN {
        return Err(bad(format!("Velocity payload is {} bytes, expected {VELOCITY_LEN}", p.len())));
    }
    Ok(VelQuat {
        sensor: get_sensor(p)?,
        linear: [be_f64(p, 8), be_f64(p, 16), be_f64(p, 24)],
        quat_xyzw: [be_f64(p, 32), be_f64(p, 40), be_f64(p, 48), be_f64(p, 56)],
        dt_s: be_f64(p, 64),
    })
}

/// Write a whole `Pos_Quat` message (header + 64-byte payload, no padding) into `out`,
/// allocation-free, for the hot path.
pub fn write_pos_quat_message(
    out: &mut [u8; POS_QUAT_MSG_LEN],
    time: Timestamp,
    sender: i32,
    msg_type: i32,
    seq: u32,
    r: &PosQuat,
) -> Result<()> {
    let p = encode_pos_quat(r)?;
    put_header(&mut out[..], POS_QUAT_LEN, time, sender, msg_type, seq);
    out[HEADER_LEN..].copy_from_slice(&p);
    Ok(())
}

/// Write a whole `Velocity` (or `Acceleration`) message into `out`, allocation-free.
pub fn write_vel_quat_message(
    out: &mut [u8; VELOCITY_MSG_LEN],
    time: Timestamp,
    sender: i32,
    msg_type: i32,
    seq: u32,
    r: &VelQuat,
) -> Result<()> {
    let p = encode_vel_quat(r)?;
    put_header(&mut out[..], VELOCITY_LEN, time, sender, msg_type, seq);
    out[HEADER_LEN..].copy_from_slice(&p);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pad_rule() {
        assert_eq!(pad_len(0), 0);
        assert_eq!(pad_len(10), 6);
        assert_eq!(pad_len(13), 3);
        assert_eq!(pad_len(64), 0);
        assert_eq!(wire_len(17), 48);
    }

    #[test]
    #[allow(clippy::excessive_precision)] // the capture's time stamp, as printed
    fn timestamp_round_trip_and_carry() {
        let t = Timestamp::from_unix_s(1797056932.787950);
        assert_eq!(t, Timestamp { secs: 1797056932, usecs: 787950 });
        assert_eq!(Timestamp::from_unix_s(9.9999999), Timestamp { secs: 10, usecs: 0 });
        assert_eq!(Timestamp::from_unix_s(-1.0), Timestamp::default());
        assert_eq!(Timestamp::from_unix_s(f64::NAN), Timestamp::default());
    }

    #[test]
    fn header_rejects_short_length_and_huge_length() {
        let mut h = [0u8; 24];
        h[3] = 23;
        assert!(decode_header(&h).is_err());
        h[0..4].copy_from_slice(&(24u32 + 64_001).to_be_bytes());
        assert!(decode_header(&h).is_err());
        h[0..4].copy_from_slice(&24u32.to_be_bytes());
        assert!(decode_header(&h).is_ok());
    }

    #[test]
    fn next_message_waits_for_padding() {
        let mut buf = Vec::new();
        encode_message(&mut buf, Timestamp::default(), 0, 5, 0, b"abc").unwrap();
        assert_eq!(buf.len(), 32);
        assert_eq!(next_message(&buf[..27]).unwrap(), None);
        assert_eq!(next_message(&buf[..31]).unwrap(), None);
        let (m, used) = next_message(&buf).unwrap().unwrap();
        assert_eq!((m.payload, used), (&b"abc"[..], 32));
    }

    #[test]
    fn connection_request_checks() {
        assert_eq!(parse_connection_request(b"127.0.0.1 37509\0").unwrap(), ("127.0.0.1", 37509));
        assert!(parse_connection_request(b"127.0.0.1 80\0").is_err());
        assert!(parse_connection_request(b"127.0.0.1\0").is_err());
        assert!(parse_connection_request(b"127.0.0.1 4000 x\0").is_err());
        assert!(parse_connection_request(b"evil;host 4000\0").is_err());
        assert!(parse_connection_request(b"\xff\xfe 4000").is_err());
    }

    #[test]
    fn cookie_checks() {
        let c = cookie(0).unwrap();
        assert_eq!(parse_cookie(&c).unwrap(), PeerCookie { minor: 38, log_mode: 0 });
        let mut old = c;
        old[14..16].copy_from_slice(b"35");
        assert_eq!(parse_cookie(&old).unwrap().minor, 35);
        let mut v6 = c;
        v6[12] = b'6';
        assert!(parse_cookie(&v6).is_err());
        let mut lm = c;
        lm[18] = b'4';
        assert!(parse_cookie(&lm).is_err());
        assert!(cookie(4).is_err());
    }

    #[test]
    fn negative_sensor_refused() {
        let r = PosQuat { sensor: -1, position_m: [0.0; 3], quat_xyzw: [0.0, 0.0, 0.0, 1.0] };
        assert!(encode_pos_quat(&r).is_err());
        let mut p = encode_pos_quat(&PosQuat { sensor: 0, ..r }).unwrap();
        p[0] = 0xff;
        assert!(decode_pos_quat(&p).is_err());
        assert!(decode_pos_quat(&p[..63]).is_err());
    }
}
