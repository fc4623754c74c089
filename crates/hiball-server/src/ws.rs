//! The WebSocket protocol, server side (RFC 6455): the opening handshake's accept key (§4.2.2,
//! SHA-1 of RFC 3174 and base64 of RFC 4648, written here so the product needs no crate for
//! them), and frame encoding and decoding (§5.2) with the rules a server must enforce: frames
//! from a client are masked (§5.1), control frames are short and unfragmented (§5.5), close
//! codes are well formed (§7.4). Pure functions, no I/O; [`super::web`] does the sockets.

/// The GUID every server appends to the client's key (RFC 6455 §1.3).
pub const GUID: &str = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11";

/// Close status codes we send (RFC 6455 §7.4.1).
pub mod close_code {
    /// The purpose of the connection is fulfilled.
    pub const NORMAL: u16 = 1000;
    /// The server is going away (shutting down).
    pub const GOING_AWAY: u16 = 1001;
    /// The peer broke the protocol (an unmasked frame, a bad opcode...).
    pub const PROTOCOL_ERROR: u16 = 1002;
    /// A text message that is not UTF-8.
    pub const INVALID_PAYLOAD: u16 = 1007;
    /// A message larger than we accept.
    pub const TOO_BIG: u16 = 1009;
}

/// SHA-1 of `data` (RFC 3174). Only the handshake uses it, where it is required by RFC 6455
/// (not for security).
pub fn sha1(data: &[u8]) -> [u8; 20] {
    let mut h: [u32; 5] = [0x6745_2301, 0xEFCD_AB89, 0x98BA_DCFE, 0x1032_5476, 0xC3D2_E1F0];
    let bit_len = (data.len() as u64).wrapping_mul(8);
    // Message, 0x80, zeros to 56 mod 64, then the length in bits, big-endian.
    let padded_len = (data.len() + 9).div_ceil(64) * 64;
    let byte_at = |i: usize| -> u8 {
        if i < data.len() {
            data[i]
        } else if i == data.len() {
            0x80
        } else if i >= padded_len - 8 {
            (bit_len >> (8 * (padded_len - 1 - i))) as u8
        } else {
            0
        }
    };
    let mut w = [0u32; 80];
    for block in 0..padded_len / 64 {
        for (t, word) in w.iter_mut().take(16).enumerate() {
            let i = block * 64 + 4 * t;
            *word = u32::from_be_bytes([byte_at(i), byte_at(i + 1), byte_at(i + 2), byte_at(i + 3)]);
        }
        for t in 16..80 {
            w[t] = (w[t - 3] ^ w[t - 8] ^ w[t - 14] ^ w[t - 16]).rotate_left(1);
        }
        let [mut a, mut b, mut c, mut d, mut e] = h;
        for (t, &wt) in w.iter().enumerate() {
            let (f, k) = match t {
                0..=19 => ((b & c) | (!b & d), 0x5A82_7999),
                20..=39 => (b ^ c ^ d, 0x6ED9_EBA1),
                40..=59 => ((b & c) | (b & d) | (c & d), 0x8F1B_BCDC),
                _ => (b ^ c ^ d, 0xCA62_C1D6),
            };
            let temp = a.rotate_left(5).wrapping_add(f).wrapping_add(e).wrapping_add(k).wrapping_add(wt);
            e = d;
            d = c;
            c = b.rotate_left(30);
            b = a;
            a = temp;
        }
        for (hi, v) in h.iter_mut().zip([a, b, c, d, e]) {
            *hi = hi.wrapping_add(v);
        }
    }
    let mut out = [0u8; 20];
    for (chunk, v) in out.chunks_mut(4).zip(h) {
        chunk.copy_from_slice(&v.to_be_bytes());
    }
    out
}

/// Standard base64 with padding (RFC 4648 §4).
pub fn base64(data: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for chunk in data.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// The `Sec-WebSocket-Accept` value for a client's `Sec-WebSocket-Key` (RFC 6455 §4.2.2 item
/// 5.4): base64(SHA-1(key + GUID)), the key taken as given (surrounding whitespace trimmed).
pub fn accept_key(client_key: &str) -> String {
    let mut text = String::with_capacity(client_key.len() + GUID.len());
    text.push_str(client_key.trim());
    text.push_str(GUID);
    base64(&sha1(text.as_bytes()))
}

/// Whether a `Sec-WebSocket-Key` is well formed: base64 of 16 bytes (RFC 6455 §4.1 item 7).
pub fn key_is_valid(client_key: &str) -> bool {
    let k = client_key.trim().as_bytes();
    k.len() == 24
        && k[22..] == *b"=="
        && k[..22].iter().all(|c| c.is_ascii_alphanumeric() || *c == b'+' || *c == b'/')
}

/// Frame opcodes (RFC 6455 §5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Opcode {
    /// A continuation of a fragmented message.
    Continuation,
    /// A UTF-8 text message (or its first fragment).
    Text,
    /// A binary message (or its first fragment).
    Binary,
    /// The closing handshake.
    Close,
    /// A ping, to be answered by a pong with the same payload.
    Ping,
    /// A pong.
    Pong,
}

impl Opcode {
    /// The 4-bit code.
    pub fn code(self) -> u8 {
        match self {
            Opcode::Continuation => 0x0,
            Opcode::Text => 0x1,
            Opcode::Binary => 0x2,
            Opcode::Close => 0x8,
            Opcode::Ping => 0x9,
            Opcode::Pong => 0xA,
        }
    }
    fn from_code(c: u8) -> Option<Opcode> {
        Some(match c {
            0x0 => Opcode::Continuation,
            0x1 => Opcode::Text,
            0x2 => Opcode::Binary,
            0x8 => Opcode::Close,
            0x9 => Opcode::Ping,
            0xA => Opcode::Pong,
            _ => return None,
        })
    }
    /// Close, ping and pong (§5.5).
    pub fn is_control(self) -> bool {
        matches!(self, Opcode::Close | Opcode::Ping | Opcode::Pong)
    }
}

/// One decoded frame, its payload unmasked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// The final fragment of its message.
    pub fin: bool,
    /// What it is.
    pub opcode: Opcode,
    /// The (unmasked) application data.
    pub payload: Vec<u8>,
}

/// Why a frame from a client is refused: the close code to answer with and a reason for the log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameError {
    /// The close status code (§7.4.1).
    pub code: u16,
    /// What was wrong.
    pub reason: String,
}

fn refuse(code: u16, reason: impl Into<String>) -> FrameError {
    FrameError { code, reason: reason.into() }
}

/// Decode one frame from the front of `buf`. `Ok(None)`: not all of it has arrived yet. With
/// `require_mask` (a server reading a client) an unmasked frame is a protocol error (§5.1);
/// payloads over `max_payload` bytes are refused with 1009 before they are buffered.
/// Returns the frame and the bytes it used.
pub fn decode_frame(buf: &[u8], require_mask: bool, max_payload: usize) -> Result<Option<(Frame, usize)>, FrameError> {
    if buf.len() < 2 {
        return Ok(None);
    }
    let fin = buf[0] & 0x80 != 0;
    if buf[0] & 0x70 != 0 {
        return Err(refuse(close_code::PROTOCOL_ERROR, "reserved bits set without a negotiated extension"));
    }
    let opcode = Opcode::from_code(buf[0] & 0x0F).ok_or_else(|| refuse(close_code::PROTOCOL_ERROR, format!("unknown opcode {:#x}", buf[0] & 0x0F)))?;
    let masked = buf[1] & 0x80 != 0;
    if require_mask && !masked {
        return Err(refuse(close_code::PROTOCOL_ERROR, "unmasked frame from a client"));
    }
    let (len, mut at) = match buf[1] & 0x7F {
        126 => {
            if buf.len() < 4 {
                return Ok(None);
            }
            (u64::from(u16::from_be_bytes([buf[2], buf[3]])), 4)
        }
        127 => {
            if buf.len() < 10 {
                return Ok(None);
            }
            let mut b = [0u8; 8];
            b.copy_from_slice(&buf[2..10]);
            let n = u64::from_be_bytes(b);
            if n >> 63 != 0 {
                return Err(refuse(close_code::PROTOCOL_ERROR, "64-bit length with its top bit set"));
            }
            (n, 10)
        }
        n => (u64::from(n), 2),
    };
    if opcode.is_control() && (len > 125 || !fin) {
        return Err(refuse(close_code::PROTOCOL_ERROR, "control frame fragmented or longer than 125 bytes"));
    }
    if len > max_payload as u64 {
        return Err(refuse(close_code::TOO_BIG, format!("frame of {len} bytes, more than the {max_payload} accepted")));
    }
    let len = len as usize;
    let mask = if masked {
        if buf.len() < at + 4 {
            return Ok(None);
        }
        let m = [buf[at], buf[at + 1], buf[at + 2], buf[at + 3]];
        at += 4;
        Some(m)
    } else {
        None
    };
    if buf.len() < at + len {
        return Ok(None);
    }
    let mut payload = buf[at..at + len].to_vec();
    if let Some(m) = mask {
        for (i, b) in payload.iter_mut().enumerate() {
            *b ^= m[i % 4];
        }
    }
    Ok(Some((Frame { fin, opcode, payload }, at + len)))
}

/// Append one frame's header to `out`: FIN set, `opcode`, the payload length in its shortest
/// form (§5.2), and the masking key if given (clients mask, servers never do, §5.1).
pub fn encode_header(out: &mut Vec<u8>, opcode: Opcode, payload_len: usize, mask: Option<[u8; 4]>) {
    out.push(0x80 | opcode.code());
    let m = if mask.is_some() { 0x80 } else { 0 };
    match payload_len {
        0..=125 => out.push(m | payload_len as u8),
        126..=0xFFFF => {
            out.push(m | 126);
            out.extend_from_slice(&(payload_len as u16).to_be_bytes());
        }
        _ => {
            out.push(m | 127);
            out.extend_from_slice(&(payload_len as u64).to_be_bytes());
        }
    }
    if let Some(k) = mask {
        out.extend_from_slice(&k);
    }
}

/// Append one whole unfragmented frame to `out` (masked with `mask` if given).
pub fn encode_frame(out: &mut Vec<u8>, opcode: Opcode, payload: &[u8], mask: Option<[u8; 4]>) {
    encode_header(out, opcode, payload.len(), mask);
    match mask {
        Some(k) => out.extend(payload.iter().enumerate().map(|(i, b)| b ^ k[i % 4])),
        None => out.extend_from_slice(payload),
    }
}

/// The payload of a close frame: the status code, then a UTF-8 reason cut to fit the 125-byte
/// limit of control frames (§5.5.1).
pub fn close_payload(code: u16, reason: &str) -> Vec<u8> {
    let mut out = code.to_be_bytes().to_vec();
    let mut end = reason.len().min(123);
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    out.extend_from_slice(&reason.as_bytes()[..end]);
    out
}

/// Read a client's close payload: its code (if any) and whether it is well formed (§5.5.1,
/// §7.4: empty, or a code in a usable range followed by UTF-8).
pub fn parse_close(payload: &[u8]) -> Result<Option<u16>, FrameError> {
    match payload.len() {
        0 => Ok(None),
        1 => Err(refuse(close_code::PROTOCOL_ERROR, "close payload of one byte")),
        _ => {
            let code = u16::from_be_bytes([payload[0], payload[1]]);
            let usable = matches!(code, 1000..=1003 | 1007..=1011 | 3000..=4999);
            if !usable {
                return Err(refuse(close_code::PROTOCOL_ERROR, format!("close code {code} may not be sent")));
            }
            if std::str::from_utf8(&payload[2..]).is_err() {
                return Err(refuse(close_code::INVALID_PAYLOAD, "close reason is not UTF-8"));
            }
            Ok(Some(code))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(b: &[u8]) -> String {
        b.iter().map(|x| format!("{x:02x}")).collect()
    }

    #[test]
    fn sha1_matches_rfc_3174_vectors() {
        assert_eq!(hex(&sha1(b"abc")), "a9993e364706816aba3e25717850c26c9cd0d89d");
        assert_eq!(hex(&sha1(b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq")), "84983e441c3bd26ebaae4aa1f95129e5e54670f1");
        assert_eq!(hex(&sha1(b"")), "da39a3ee5e6b4b0d3255bfef95601890afd80709");
        // Lengths around the 55/56/64-byte padding boundaries, and a million 'a's.
        assert_eq!(hex(&sha1(&[b'a'; 1_000_000])), "34aa973cd4c4daa4f61eeb2bdbad27316534016f");
        assert_eq!(hex(&sha1(&[b'a'; 55])), "c1c8bbdc22796e28c0e15163d20899b65621d65a");
        assert_eq!(hex(&sha1(&[b'a'; 56])), "c2db330f6083854c99d4b5bfb6e8f29f201be699");
        assert_eq!(hex(&sha1(&[b'a'; 64])), "0098ba824b5c16427bd7a1122a5a442a25ec644d");
    }

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (i, o) in [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE="), ("foobar", "Zm9vYmFy")] {
            assert_eq!(base64(i.as_bytes()), o);
        }
    }

    #[test]
    fn accept_key_of_the_rfc_6455_example() {
        // RFC 6455 §1.3.
        assert_eq!(accept_key("dGhlIHNhbXBsZSBub25jZQ=="), "s3pPLMBiTxaQ9kYGzzhZRbK+xOo=");
        assert!(key_is_valid("dGhlIHNhbXBsZSBub25jZQ=="));
        assert!(!key_is_valid("dGhlIHNhbXBsZSBub25jZQ="));
        assert!(!key_is_valid("not a key"));
    }

    #[test]
    fn frames_of_rfc_6455_section_5_7() {
        // A single-frame unmasked text message "Hello".
        let mut out = Vec::new();
        encode_frame(&mut out, Opcode::Text, b"Hello", None);
        assert_eq!(out, [0x81, 0x05, 0x48, 0x65, 0x6c, 0x6c, 0x6f]);
        // A single-frame masked text message "Hello".
        let masked = [0x81, 0x85, 0x37, 0xfa, 0x21, 0x3d, 0x7f, 0x9f, 0x4d, 0x51, 0x58];
        let mut out = Vec::new();
        encode_frame(&mut out, Opcode::Text, b"Hello", Some([0x37, 0xfa, 0x21, 0x3d]));
        assert_eq!(out, masked);
        let (f, used) = decode_frame(&masked, true, 1024).unwrap().unwrap();
        assert_eq!((f.fin, f.opcode, f.payload.as_slice(), used), (true, Opcode::Text, &b"Hello"[..], 11));
        // The server refuses the unmasked form from a client.
        let e = decode_frame(&[0x81, 0x05, 0x48, 0x65, 0x6c, 0x6c, 0x6f], true, 1024).unwrap_err();
        assert_eq!(e.code, close_code::PROTOCOL_ERROR);
        // A fragmented unmasked text message: "Hel" then "lo".
        let (f1, n1) = decode_frame(&[0x01, 0x03, 0x48, 0x65, 0x6c], false, 1024).unwrap().unwrap();
        let (f2, n2) = decode_frame(&[0x80, 0x02, 0x6c, 0x6f], false, 1024).unwrap().unwrap();
        assert!(!f1.fin && f1.opcode == Opcode::Text && f1.payload == b"Hel" && n1 == 5);
        assert!(f2.fin && f2.opcode == Opcode::Continuation && f2.payload == b"lo" && n2 == 4);
        // Unmasked ping "Hello" and masked pong "Hello".
        let mut out = Vec::new();
        encode_frame(&mut out, Opcode::Ping, b"Hello", None);
        assert_eq!(out, [0x89, 0x05, 0x48, 0x65, 0x6c, 0x6c, 0x6f]);
        let pong = [0x8a, 0x85, 0x37, 0xfa, 0x21, 0x3d, 0x7f, 0x9f, 0x4d, 0x51, 0x58];
        let (f, _) = decode_frame(&pong, true, 1024).unwrap().unwrap();
        assert_eq!((f.opcode, f.payload.as_slice()), (Opcode::Pong, &b"Hello"[..]));
        // 256 bytes and 64 KiB binary messages in a single unmasked frame: the length forms.
        let mut out = Vec::new();
        encode_header(&mut out, Opcode::Binary, 256, None);
        assert_eq!(out, [0x82, 0x7E, 0x01, 0x00]);
        let mut out = Vec::new();
        encode_header(&mut out, Opcode::Binary, 65536, None);
        assert_eq!(out, [0x82, 0x7F, 0, 0, 0, 0, 0, 0x01, 0x00, 0x00]);
    }

    #[test]
    fn partial_frames_wait_for_more_bytes() {
        let mut frame = Vec::new();
        let payload = vec![7u8; 300];
        encode_frame(&mut frame, Opcode::Binary, &payload, Some([1, 2, 3, 4]));
        for cut in 0..frame.len() {
            assert_eq!(decode_frame(&frame[..cut], true, 1 << 20), Ok(None), "cut at {cut}");
        }
        let (f, used) = decode_frame(&frame, true, 1 << 20).unwrap().unwrap();
        assert_eq!((f.payload, used), (payload, frame.len()));
    }

    #[test]
    fn bad_frames_are_refused_with_their_close_code() {
        // Reserved bit, unknown opcode, long or fragmented control frames, oversize payloads.
        let cases: [(&[u8], u16); 5] = [
            (&[0xC1, 0x80, 0, 0, 0, 0], close_code::PROTOCOL_ERROR),
            (&[0x83, 0x80, 0, 0, 0, 0], close_code::PROTOCOL_ERROR),
            (&[0x89, 0xFE, 0x00, 0x80], close_code::PROTOCOL_ERROR),
            (&[0x09, 0x80, 0, 0, 0, 0], close_code::PROTOCOL_ERROR),
            (&[0x82, 0xFF, 0, 0, 0, 0, 0, 0x10, 0, 0], close_code::TOO_BIG),
        ];
        for (bytes, code) in cases {
            assert_eq!(decode_frame(bytes, true, 65536).unwrap_err().code, code, "{bytes:x?}");
        }
    }

    #[test]
    fn close_payloads() {
        assert_eq!(parse_close(&[]), Ok(None));
        assert_eq!(parse_close(&close_payload(1000, "bye")), Ok(Some(1000)));
        assert!(parse_close(&[0x03]).is_err());
        assert!(parse_close(&1005u16.to_be_bytes()).is_err());
        assert!(parse_close(&[0x03, 0xE8, 0xFF]).is_err());
        // The reason is cut at a character boundary to fit 125 bytes.
        let p = close_payload(1001, &"é".repeat(100));
        assert!(p.len() <= 125 && std::str::from_utf8(&p[2..]).is_ok());
    }
}
