//! What crosses the device interface, in both directions: the request a tracker makes of the
//! hardware ([`MeasureRequest`], with the [`LedDrive`] automatic gain control chose) and the
//! [`Measurement`] it gets back (the HiBall's [`RawSample`] and the measurement chain's
//! [`Outcome`]), paper §5.2, §5.3. The measurement chain ([`crate::sensor`]) and the device
//! interface ([`crate::device`]) both use these types; neither depends on the other.

use crate::ball::ViewId;
use crate::ceiling::LedId;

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

/// The four LEPD output channels, in this order: x+, x−, y+, y− (§4.1: "the x-position of the
/// centroid determines the ratio of two output currents, and the y-position ... two other").
pub const CHANNELS: usize = 4;

/// How one LED flash is driven, as chosen by automatic gain control (§5.2).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LedDrive {
    /// LED current during the flash, amperes (at most 2 A, §4.2).
    pub current_a: f64,
    /// Number of successive A/D samples accumulated in each of the three phases.
    pub integrations: u32,
}

/// What the HiBall sends back for one dark-light-dark measurement (§5.2): the accumulated A/D
/// counts of the four channels in each phase. This is all a real HiBall gives the host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct RawSample {
    /// Accumulated counts before the flash, per channel (x+, x−, y+, y−).
    pub dark_before: [i64; CHANNELS],
    /// Accumulated counts during the flash.
    pub light: [i64; CHANNELS],
    /// Accumulated counts after the flash.
    pub dark_after: [i64; CHANNELS],
    /// Samples accumulated per phase.
    pub integrations: u32,
}
