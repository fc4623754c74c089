//! The Ceiling-HiBall Interface Board link (paper §4.3): a framed binary protocol between the
//! host and the CIB, a simulated CIB device that speaks it for any [`hiball_models::device::Hardware`],
//! and a host driver that implements `Hardware` over it — so the tracker runs unchanged against
//! the in-process simulator or a device in another process. The protocol is specified byte by
//! byte in `docs/cib-protocol.md`.
//!
//! "The CIB has four ceiling ports allowing interleaving of ceiling panels for up to four
//! simultaneous LED flashes [...] two tether interfaces that can communicate with up to four
//! daisychained HiBall units. [...] The protocol supports full-duplex flow control. The data are
//! arranged into packets that incorporate error detection." (§4.3)
//!
//! - [`frame`] — the link layer: CRC-32C, COBS stuffing, the `0x00` delimiter, a streaming
//!   decoder that resynchronises after any garbage.
//! - [`message`] — the messages (HELLO/CAPS, MEASURE/SAMPLE, WAIT/ACK, PING/PONG, NAK, ERROR)
//!   with their fixed little-endian layouts.
//! - [`device`] — [`CibDevice`]: executes each request once, in order, answers repeats from a
//!   cache, NAKs gaps and corrupt frames; serves a TCP listener or any byte stream.
//! - [`host`] — [`CibHost`]: `Hardware` over the link with sequence numbers, a window of
//!   outstanding requests, go-back-N retransmission, keep-alive, and reconnection with backoff
//!   (a measurement asked for while the link is down comes back "not seen").
//! - [`fault`] — [`FaultyStream`]: corrupts, truncates, duplicates, reorders and drops frames,
//!   and cuts links, for the tests.
//!
//! What crosses the link is what a real board carries: LED addresses, LEPD numbers, drives,
//! raw counts and the board's clock. The simulator's truth never does.

pub mod device;
pub mod fault;
pub mod frame;
pub mod host;
pub mod message;

#[cfg(test)]
mod tests;

use std::sync::Arc;

pub use device::{CibDevice, DeviceConfig, DeviceStats, SessionEnd};
pub use fault::{FaultCounts, FaultRates, FaultyStream};
pub use frame::{crc32c, FrameDecoder};
pub use host::{CibHost, CibStream, Connector, HostConfig, HostStats, OnceConnector, TcpConnector};
pub use message::{ball_of, tether_of, Caps, DeviceCounters, Packet, VERSION};

/// Tether interfaces on the CIB (§4.3).
pub const NUM_TETHERS: usize = 2;
/// HiBalls one tether's daisy chain carries ("up to four daisychained HiBall units" on two
/// tethers, §4.3).
pub const UNITS_PER_TETHER: usize = 2;
/// Largest window of outstanding requests either side accepts.
pub const MAX_WINDOW: usize = 64;

/// A log sink: one line per call, no trailing newline.
pub type LogFn = Arc<dyn Fn(&str) + Send + Sync>;

/// The default log: standard error, prefixed `hiball cib: `.
pub fn default_log() -> LogFn {
    Arc::new(|line: &str| eprintln!("hiball cib: {line}"))
}
