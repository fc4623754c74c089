//! # hiball — the UNC HiBall wide-area optical tracker, rebuilt
//!
//! This crate is the Rust core: the models of the hardware described in Welch et al.,
//! "High-Performance Wide-Area Optical Tracking: The HiBall Tracking System", *Presence* 10(1),
//! 2001 (cited below as "the paper", with its section numbers), the simulator that stands in for
//! that hardware, the SCAAT filter that tracks with it, and the services around it. There is no Python
//! in this crate; the `hiball-py` crate is a thin binding over it.
//!
//! ## Conventions (stated once, for the whole crate)
//! - **Units** are SI and carried in names: `_m`, `_s`, `_rad`, `_a` (amperes), `_w`, `_hz`.
//!   Time is `f64` seconds everywhere.
//! - **Frames.** `world`: x east along the room, y north, **z up**; the ceiling is the plane
//!   `z = ceiling_height_m`. `ball`: origin at the centre of the HiBall's optical sphere (the
//!   goniometer's centre of rotation, paper §5.1), **z up through the top (central) lens**.
//!   Transforms are named `to_from_from` and compose right to left:
//!   `led_in_ball = ball_from_world * led_in_world`, with `world_from_ball` an
//!   [`nalgebra::Isometry3<f64>`].
//! - **Quaternions** are Hamilton, unit, `nalgebra::UnitQuaternion`; on the wire and in TUM files
//!   they are written `qx qy qz qw` (w last).
//! - **Sensor coordinates** `(u, v)` are metres on the LEPD plane, measured from the centre of the
//!   LEPD's active area, so the active area is `[-a/2, a/2]²` for a side `a`.
//! - **Randomness** comes from one explicitly passed, seeded [`rand_chacha::ChaCha8Rng`]; the same
//!   seed gives bit-identical results. Maps are iterated in sorted order.
//!
//! ## Modules (the paper's parts)
//! - [`ball`] — the HiBall: dodecahedral body, 6 lenses, 6 LEPDs, 26 views (§4.1); the simulator's
//!   true optics and the runtime two-part camera model (§5.1).
//! - [`ceiling`] — the LED Ceiling: panels, strips, daisy-chain addressing, LED pulse limits,
//!   a spatial index (§4.2).
//! - [`sensor`] — the measurement chain: LEPD currents, dark-light-dark, automatic gain control,
//!   shot/Johnson/ADC noise and the predicted variance, cycle timing (§5.2, §6.2.1).
//! - [`motion`] — motion paths: TUM files, 2 Hz zero-phase low-pass, 1 kHz slerp resampling,
//!   capture drop-outs, placing a path in the lab, built-in generated paths (§6.2.2).
//! - [`device`] — the [`device::Hardware`] trait that the simulator and the CIB host driver
//!   implement, and the one [`device::Measurement`] type they all emit.
//! - [`select`] — LED and view selection: a random view, its LEPD's footprint on the ceiling from
//!   the *estimated* pose, the least-recently-used candidate LED (§5.3).
//! - [`filter`] — the SCAAT extended Kalman filter, one measurement at a time, with online LED
//!   autocalibration and the LED database (§5.3, §5.4), and the multiple-model filter over it
//!   (§7's future work).
//! - [`acquire`] — initial acquisition and reacquisition after loss of lock: scan, patch, view
//!   disambiguation, pose fit, verification by selective measurement (§5.5).
//! - [`sim`] — the hardware stand-in: a lab with perturbed LEDs, a ball with true optics and a
//!   motion path (§6.2.2). It sits beside the filter, never under it.
//! - [`tracker`] — the tracking loop: selection → AGC → hardware → filter, one estimate per
//!   measurement, the lock monitor and reacquisition (§5.3, §5.5).
//! - [`session`] — the product loop: a tracker driving any [`device::Hardware`] (the simulator,
//!   an interface board, a recording), acquiring balls that need it, paced or as fast as it
//!   can, every estimate handed to a list of sinks, scored only where a truth exists.
//! - [`cib`] — the Ceiling-HiBall Interface Board's framed, CRC-checked protocol, a simulated
//!   board that speaks it over a byte stream and the host driver that implements
//!   [`device::Hardware`] over it (§4.3).
//! - [`record`] — MCAP recordings of measurements, estimates and LED snapshots, and bit-exact
//!   replay through the filter.
//! - [`server`] — publishing estimates to applications over VRPN, wire-compatible with stock
//!   clients, and to the live viewer over WebSocket (§6.1).

pub mod acquire;
pub mod ball;
pub mod ceiling;
pub mod cib;
pub mod device;
pub mod error;
pub mod filter;
pub mod identity;
pub mod motion;
pub mod record;
pub mod select;
pub mod sensor;
pub mod server;
pub mod session;
pub mod sim;
pub mod site;
pub mod tracker;

pub use error::{Error, Result};
