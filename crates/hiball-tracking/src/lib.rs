//! # hiball_tracking — tracking with the HiBall
//!
//! The tracking layer, above the models ([`hiball_models`]) and depending on nothing else: no
//! simulator, no input or output. Everything here sees only what real hardware gives (requests
//! and measurements through [`hiball_models::device::Hardware`]); the simulator's truth is an
//! optional scorer ([`session::Truth`]) that only the simulator implements. The conventions are
//! stated once, in the `hiball` facade crate (`crates/hiball-core/src/lib.rs`).
//!
//! ## Modules (the paper's parts)
//! - [`select`] — LED and view selection: a random view, its LEPD's footprint on the ceiling from
//!   the *estimated* pose, the least-recently-used candidate LED (§5.3).
//! - [`filter`] — the SCAAT extended Kalman filter, one measurement at a time, with online LED
//!   autocalibration and the LED database (§5.3, §5.4), and the multiple-model filter over it
//!   (§7's future work).
//! - [`collinearity`] — the earlier UNC system's multiple-constraint method (§2): a batch of
//!   readings solved as one simultaneous 6-DoF pose, the method SCAAT is measured against.
//! - [`bound`] — the information (Cramér–Rao) bound of a still pose from the views' geometry and
//!   the readings' noise (§5.2, §5.3).
//! - [`acquire`] — initial acquisition and reacquisition after loss of lock: scan, patch, view
//!   disambiguation, pose fit, verification by selective measurement (§5.5).
//! - [`lock`] — the lock state a ball is in (fresh, locked, degraded, lost, not tracked) and
//!   why, the monitor that decides it (§5.5's loss of lock), and the reasons acquisition's
//!   verification gives a hypothesis it turns down.
//! - [`tracker`] — the tracking loop: selection → AGC → hardware → filter, one estimate per
//!   measurement, the lock monitor and reacquisition (§5.3, §5.5).
//! - [`session`] — the product loop: a tracker driving any
//!   [`Hardware`](hiball_models::device::Hardware) (the simulator, an interface board, a
//!   recording), acquiring balls that need it, paced or as fast as it can, every estimate handed
//!   to a list of sinks, scored only where a truth exists.

pub mod acquire;
pub mod batch;
pub mod bound;
pub mod collinearity;
pub mod filter;
pub mod lock;
pub mod select;
pub mod session;
pub mod tracker;
