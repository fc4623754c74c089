//! Publishing the tracker's estimates to applications (paper §6.1: the HiBall was read through
//! VRPN in daily use).
//!
//! - [`wire`] — the VRPN 07.xx message layer: cookie, framing, descriptions, the UDP connection
//!   request, ping/pong, `vrpn_Tracker` reports. Pure functions, no I/O.
//! - [`vrpn`] — [`VrpnServer`]: TCP and UDP on one port, both connection modes, bounded
//!   per-client queues, `publish` from the tracking loop.
//! - [`serve`] — [`serve_simulation`]: the simulator's closed loop in real time, every estimate
//!   published.
//!
//! The server sits at the end of the pipeline: it may use tracker and device types, nothing
//! depends on it.

pub mod serve;
pub mod vrpn;
pub mod wire;

pub use serve::{serve_simulation, serve_simulation_recorded, ServeSummary};
pub use vrpn::{ClientMode, ClientStats, ServerStats, TrackerReport, VrpnConfig, VrpnServer, DEFAULT_PORT};
