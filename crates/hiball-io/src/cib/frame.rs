//! The link layer of the CIB protocol (`docs/cib-protocol.md` §2): CRC-32C (the `crc` crate),
//! COBS byte stuffing (the `cobs` crate) and the `0x00` frame delimiter. Pure functions and a
//! fixed-size decoder; no I/O, no allocation.
//!
//! A frame on the wire is `COBS(payload ‖ CRC-32C(payload) as u32 LE) ‖ 0x00`. COBS (Cheshire &
//! Baker, "Consistent Overhead Byte Stuffing", IEEE/ACM Trans. Networking 7(2), 1999) removes
//! every zero byte from the encoded frame, so `0x00` appears on the wire only as the delimiter:
//! after any corruption, truncation or garbage the receiver resynchronises at the next `0x00`,
//! losing at most the frame it was in.

/// Largest decoded frame (payload + 4 CRC bytes), bytes. Chosen: the largest message (an ERROR
/// with a 200-byte text) fits, and below 254 COBS adds exactly one byte, so an encoded frame is
/// at most [`MAX_ENCODED`] bytes plus the delimiter.
pub const MAX_FRAME: usize = 250;
/// Largest COBS-encoded frame without its delimiter, bytes (`MAX_FRAME + 1`).
pub const MAX_ENCODED: usize = MAX_FRAME + 1;
/// Largest frame on the wire, delimiter included, bytes.
pub const MAX_WIRE: usize = MAX_ENCODED + 1;

/// The CRC-32C algorithm of the `crc` crate's catalogue (`CRC_32_ISCSI`).
const CASTAGNOLI: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// CRC-32C (Castagnoli; iSCSI, RFC 3720 §B.4; the "CRC-32/ISCSI" of the CRC catalogue): width
/// 32, polynomial `0x1EDC6F41` (reflected `0x82F63B78`), init and final XOR `0xFFFFFFFF`,
/// reflected in and out. Check value: `crc32c(b"123456789") == 0xE3069283`. Computed by the
/// `crc` crate.
///
/// Why CRC-32C: its Hamming distance is 6 for frames up to 5,243 bits (Koopman 2002), far above
/// our 2,000-bit frames, so every error of up to 5 bits in a frame is detected, as is every
/// burst of up to 32 bits; random corruption passes with probability 2⁻³².
pub fn crc32c(data: &[u8]) -> u32 {
    CASTAGNOLI.checksum(data)
}

/// COBS-encode `input` into `out` (no delimiter), with the `cobs` crate. Returns the encoded
/// length, or `None` if `out` is too small (it needs `input.len() + input.len() / 254 + 1`
/// bytes).
pub fn cobs_encode(input: &[u8], out: &mut [u8]) -> Option<usize> {
    if out.len() < input.len() + input.len() / 254 + 1 {
        return None;
    }
    if input.is_empty() {
        // COBS of nothing is one code byte (the crate writes nothing for an empty input).
        out[0] = 1;
        return Some(1);
    }
    cobs::try_encode(input, out).ok()
}

/// Why an encoded frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameError {
    /// The COBS structure is broken (a code byte points past the end, or a zero inside).
    Cobs,
    /// Shorter than the smallest frame (header + CRC).
    TooShort,
    /// More bytes than [`MAX_ENCODED`] before a delimiter; discarded up to the next one.
    TooLong,
    /// The CRC-32C does not match.
    Crc,
}

impl std::fmt::Display for FrameError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FrameError::Cobs => "broken COBS encoding",
            FrameError::TooShort => "frame shorter than header + CRC",
            FrameError::TooLong => "frame longer than the 250-byte maximum (discarded to the next delimiter)",
            FrameError::Crc => "CRC-32C mismatch",
        })
    }
}

/// COBS-decode `input` (one encoded frame, no delimiter) into `out`, with the `cobs` crate.
/// Returns the decoded length. A zero byte inside `input` (the crate would take it for the
/// delimiter and ignore what follows) is refused.
pub fn cobs_decode(input: &[u8], out: &mut [u8]) -> Result<usize, FrameError> {
    if input.is_empty() {
        return Ok(0);
    }
    if input.contains(&0) {
        return Err(FrameError::Cobs);
    }
    cobs::decode(input, out).map_err(|e| match e {
        cobs::DecodeError::TargetBufTooSmall => FrameError::TooLong,
        _ => FrameError::Cobs,
    })
}

/// Seal `payload` into a frame on the wire: append its CRC-32C (u32 LE), COBS-encode, append the
/// `0x00` delimiter. Returns the wire length. `payload` must be at most `MAX_FRAME - 4` bytes
/// (the message encoder guarantees it); a longer one returns `None`.
pub fn seal(payload: &[u8], out: &mut [u8; MAX_WIRE]) -> Option<usize> {
    if payload.len() + 4 > MAX_FRAME {
        return None;
    }
    let mut plain = [0u8; MAX_FRAME];
    plain[..payload.len()].copy_from_slice(payload);
    plain[payload.len()..payload.len() + 4].copy_from_slice(&crc32c(payload).to_le_bytes());
    let n = cobs_encode(&plain[..payload.len() + 4], &mut out[..MAX_ENCODED])?;
    out[n] = 0;
    Some(n + 1)
}

/// Smallest decoded frame: version, type, sequence number (6 bytes) and the CRC (4).
pub const MIN_FRAME: usize = 10;

/// A streaming frame splitter: feed it bytes as they arrive; at each delimiter it decodes the
/// frame, checks the CRC and hands back the payload (without the CRC). Fixed-size buffers, no
/// allocation; overlong garbage is discarded up to the next delimiter.
#[derive(Debug, Clone)]
pub struct FrameDecoder {
    encoded: [u8; MAX_ENCODED],
    len: usize,
    overflow: bool,
    decoded: [u8; MAX_FRAME],
}

impl Default for FrameDecoder {
    fn default() -> Self {
        FrameDecoder::new()
    }
}

/// What one byte fed to a [`FrameDecoder`] completed.
#[derive(Debug, PartialEq, Eq)]
pub enum Feed<'a> {
    /// No frame ended at this byte.
    Pending,
    /// A frame ended: its payload (CRC checked and removed).
    Frame(&'a [u8]),
    /// A frame ended but was refused.
    Bad(FrameError),
}

impl FrameDecoder {
    /// An empty decoder.
    pub fn new() -> Self {
        FrameDecoder { encoded: [0; MAX_ENCODED], len: 0, overflow: false, decoded: [0; MAX_FRAME] }
    }

    /// Discard any partial frame (after the link was re-established).
    pub fn reset(&mut self) {
        self.len = 0;
        self.overflow = false;
    }

    /// Feed one byte. An empty frame (two delimiters in a row, or the leading delimiter a sender
    /// writes to flush the receiver) is ignored: [`Feed::Pending`].
    pub fn push(&mut self, byte: u8) -> Feed<'_> {
        if byte != 0 {
            if self.len < MAX_ENCODED {
                self.encoded[self.len] = byte;
                self.len += 1;
            } else {
                self.overflow = true;
            }
            return Feed::Pending;
        }
        let (len, overflow) = (self.len, self.overflow);
        self.reset();
        if overflow {
            return Feed::Bad(FrameError::TooLong);
        }
        if len == 0 {
            return Feed::Pending;
        }
        match unseal(&self.encoded[..len], &mut self.decoded) {
            Ok(n) => Feed::Frame(&self.decoded[..n]),
            Err(e) => Feed::Bad(e),
        }
    }
}

/// Decode one encoded frame (no delimiter) into `out` and check its CRC; returns the payload
/// length (without the CRC).
pub fn unseal(encoded: &[u8], out: &mut [u8; MAX_FRAME]) -> Result<usize, FrameError> {
    let n = cobs_decode(encoded, out)?;
    if n < MIN_FRAME {
        return Err(FrameError::TooShort);
    }
    let body = n - 4;
    let crc = u32::from_le_bytes([out[body], out[body + 1], out[body + 2], out[body + 3]]);
    if crc32c(&out[..body]) != crc {
        return Err(FrameError::Crc);
    }
    Ok(body)
}
