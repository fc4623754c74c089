//! # hiball_io — the HiBall's links, recordings and site files
//!
//! The input and output layer, above the models ([`hiball_models`]) and tracking
//! ([`hiball_tracking`]), never the simulator: the interface board's board side is generic over
//! any [`Hardware`](hiball_models::device::Hardware). The conventions are stated once, in the
//! `hiball` facade crate (`crates/hiball-core/src/lib.rs`).
//!
//! ## Modules
//! - [`cib`] — the Ceiling-HiBall Interface Board's framed, CRC-checked protocol, a board that
//!   speaks it over a byte stream for any hardware and the host driver that implements
//!   [`Hardware`](hiball_models::device::Hardware) over it (§4.3).
//! - [`record`] — MCAP recordings of measurements, estimates and LED snapshots, bit-exact replay
//!   through the filter, and a recording served again as a device.
//! - [`site`] — what a real installation keeps on disk: `site.toml`, each ball's bench
//!   calibration, the tuning and the LED database's store with its history (§5.4).

pub mod cib;
pub mod record;
pub mod site;
