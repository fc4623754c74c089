//! The one interface every source of measurements speaks: the simulator today, a real
//! Ceiling-HiBall Interface Board (CIB, paper §4.3) driver or a replayed recording later.
//!
//! A tracker asks for one thing at a time (§5.3): "flash LED `led` with this drive, and read the
//! LEPD of view `view` of HiBall `ball` with dark-light-dark" ([`MeasureRequest`]). It gets back a
//! [`Measurement`]: the raw accumulated A/D counts the HiBall sent, what the host's measurement
//! chain made of them (sensor coordinates and their predicted variance, or "not seen"), the signal
//! strength and the cycle's timing. Nothing else crosses this trait: in particular never the
//! simulator's true pose or true LED positions, which the simulator keeps aside for scoring.

use crate::ball::ViewId;
use crate::ceiling::LedId;
use crate::sensor::{LedDrive, RawSample};

/// Which HiBall on the tethers (the CIB serves up to four, §4.3), `0..4`.
pub type BallIndex = u8;

/// One request to the hardware: flash one LED and read one LEPD (§5.2, §5.3).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeasureRequest {
    /// The HiBall to read.
    pub ball: BallIndex,
    /// The view the tracker intends; the hardware reads that view's LEPD. (The LEPD cannot tell
    /// which lens the light came through, so a reading may in truth be from another view of the
    /// same LEPD; the tracker must cope, as the paper's acquisition does, §5.5.)
    pub view: ViewId,
    /// The LED to flash.
    pub led: LedId,
    /// LED current and integration count, from automatic gain control (§5.2).
    pub drive: LedDrive,
}

/// What the host's measurement chain concluded from one dark-light-dark reading.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Outcome {
    /// The LED was seen: the centroid in sensor coordinates (metres on the LEPD plane, before the
    /// deviation table is applied) and its predicted variance per axis (m², §6.2.1).
    Seen {
        /// Measured centroid `(u, v)`, metres.
        uv_m: [f64; 2],
        /// Predicted variance of `u` and `v`, m².
        var_uv_m2: [f64; 2],
    },
    /// Too little signal above the dark level to call it a sighting.
    NotSeen,
    /// At least one channel reached the A/D converter's limit; the reading is unusable and AGC
    /// must lower the drive.
    Saturated,
}

/// One measurement, as every source emits it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Measurement {
    /// Time of the middle of the LED flash on the hardware clock, seconds.
    pub t_s: f64,
    /// Wall time the whole dark-light-dark cycle occupied, seconds.
    pub duration_s: f64,
    /// The request this answers.
    pub request: MeasureRequest,
    /// The accumulated counts, exactly as the HiBall sent them.
    pub raw: RawSample,
    /// Net light signal: dark-subtracted sum of the four channels per integration, A/D counts.
    pub strength: f64,
    /// What the measurement chain made of it.
    pub outcome: Outcome,
}

/// Errors a device can report (a link failure, a refused request). Bad requests that would break
/// LED pulse limits are refused here, never executed.
pub type DeviceError = crate::Error;

/// A source of measurements: the simulator, a CIB driver, a replay.
pub trait Hardware {
    /// Flash `request.led` and read `request.view`'s LEPD, starting at the device's current time;
    /// the device clock advances by the cycle's duration.
    fn measure(&mut self, request: &MeasureRequest) -> Result<Measurement, DeviceError>;

    /// The device clock now, seconds.
    fn now_s(&self) -> f64;

    /// Let `dt_s` seconds pass without measuring (the LED pulse limits may require it).
    fn wait(&mut self, dt_s: f64);

    /// Whether a finite source (a recording served again) has nothing more to give: the
    /// tracking loop ends there. Default `false` (live hardware and the simulator never run dry).
    fn exhausted(&self) -> bool {
        false
    }
}
