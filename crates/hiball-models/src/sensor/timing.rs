//! How long one dark-light-dark cycle takes, and how long the LED is on (paper §4.2, §4.3, §5.2).
//!
//! One cycle, in order (`n` = integrations, `T` = [`SensorParams::sample_time_s`],
//! `g` = [`SensorParams::phase_settle_s`]):
//!
//! | step | duration |
//! | --- | --- |
//! | command from the CIB, result packet back (§4.3) | `comm_overhead_s` |
//! | multiplexer selects the LEPD, amplifiers and A/D filter settle | `mux_settle_s` |
//! | dark-before samples | `n T` |
//! | LED switched on: optical rise and amplifier settling | `g` |
//! | light samples (LED on) | `n T` |
//! | LED switched off: fall and settling | `g` |
//! | dark-after samples | `n T` |
//!
//! so `cycle = comm + mux + 3 n T + 2 g`, and the LED is on for `g + n T` (it is switched on `g`
//! before the light samples and off when they end). At the defaults (50 + 20 µs overhead,
//! `T` = 20 µs, `g` = 10 µs) a 4-integration cycle takes 330 µs (≈ 3,000 cycles/s), a
//! 1-integration cycle 150 µs and the longest, 8 integrations, 570 µs with the LED on 170 µs.
//! The communication is not overlapped with the next cycle's sampling (a conservative choice).

use super::{LedDrive, SensorParams};

/// Wall time of one dark-light-dark cycle with `drive`, seconds (table in the module docs).
/// The LED current does not change the timing.
pub fn cycle_duration_s(params: &SensorParams, drive: &LedDrive) -> f64 {
    let n = drive.integrations as f64;
    params.comm_overhead_s
        + params.mux_settle_s
        + 3.0 * n * params.sample_time_s
        + 2.0 * params.phase_settle_s
}

/// Time the LED is on during a cycle with `drive`, seconds: `phase_settle_s + n · sample_time_s`.
/// For every drive AGC produces (`n ≤ max_integrations`) this is at most
/// [`SensorParams::led_max_on_time_s`] (200 µs, §4.2), which [`SensorParams::validate`] checks.
pub fn led_on_time_s(params: &SensorParams, drive: &LedDrive) -> f64 {
    params.phase_settle_s + drive.integrations as f64 * params.sample_time_s
}

/// Offset of the middle of the LED flash from the start of the cycle, seconds (what
/// [`crate::device::Measurement::t_s`] refers to): `comm + mux + n T + g + n T / 2`. The
/// command overhead is counted before the sampling.
pub fn flash_middle_offset_s(params: &SensorParams, drive: &LedDrive) -> f64 {
    let nt = drive.integrations as f64 * params.sample_time_s;
    params.comm_overhead_s + params.mux_settle_s + nt + params.phase_settle_s + 0.5 * nt
}

/// Offset of the moment the LED is switched on from the start of the cycle, seconds:
/// `comm + mux + n T` (it comes on `g` before the light samples). What the LED pulse limits
/// (§4.2) are checked against.
pub fn led_on_offset_s(params: &SensorParams, drive: &LedDrive) -> f64 {
    params.comm_overhead_s + params.mux_settle_s + drive.integrations as f64 * params.sample_time_s
}
