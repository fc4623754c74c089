//! The measurement chain (paper §5.2, §6.2.1).
//!
//! CONTRACT (fixed; other modules use these names): [`LedDrive`], [`RawSample`], [`CHANNELS`].
//! Everything else in this module is owned by the `sensor` work.
//!
//! A measurement's journey through this module:
//! 1. [`lepd`] — the optics hands over light spots on the LEPD (`Spot`: position and
//!    photocurrent) and a background current; the duo-lateral LEPD divides each photocurrent
//!    between its four electrodes (§4.1).
//! 2. [`noise`] — four transimpedance amplifiers and 16-bit A/D converters sample and accumulate
//!    the currents in three phases, dark-light-dark, with shot, Johnson and amplifier noise,
//!    offset drift, quantisation and clipping: [`simulate_reading`] → [`RawSample`] (§5.2,
//!    §6.2.1). This is the simulator's side; a real HiBall sends the same `RawSample`.
//! 3. [`chain`] — the host subtracts the darks, forms the centroid and predicts its variance from
//!    the measured signal (Chi 1995's simplified model), or says "not seen" / "saturated":
//!    [`interpret`] → `(strength, Outcome)`.
//! 4. [`agc`] — the strength feeds back into the next flash's LED current and integration count
//!    (§5.2); [`timing`] says how long each cycle takes and how long the LED is on.
//!
//! All parameters live in [`SensorParams`]; [`budget`] splits the predicted noise by source.
//!
//! ## Energetics at a typical operating point (for orientation; the optics is not ours)
//! Assume an LED of about 50 mW/sr on axis at 2 A (Siemens SFH-487P class, §4.2), a lens with
//! an 8 mm clear aperture (50 mm², on a ball slightly larger than a golf ball), 2.5 m away and
//! 90 % filter-lens transmission: 50 mW/sr × 50 mm² / (2.5 m)² ≈ 0.4 µW, ≈ 0.2 µA of photocurrent.
//! That gives strength ≈ 6,400 counts per integration, so AGC (target 20,000) drives 2 A with 4
//! integrations. An LED at 1 m gives ≈ 1.2 µA, strength ≈ 40,000 at 2 A: the factor
//! `F = s d² / I ≈ 20,000 counts·m²/A`.

pub use crate::measurement::{LedDrive, RawSample, CHANNELS};

pub mod agc;
pub mod budget;
pub mod chain;
pub mod lepd;
pub mod noise;
mod params;
pub mod timing;

#[cfg(test)]
mod tests;

pub use agc::Agc;
pub use budget::{noise_budget, NoiseBudget, VarianceParts};
pub use chain::interpret;
pub use lepd::Spot;
pub use noise::{simulate_batch, simulate_reading, Electronics};
pub use params::SensorParams;
pub use timing::{cycle_duration_s, flash_middle_offset_s, led_on_offset_s, led_on_time_s};
