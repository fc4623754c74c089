//! The LED emitter model: Siemens SFH 487 P, a GaAlAs infrared emitter, 880 nm (paper §4.2:
//! "Siemens SFH-487P GaAs LEDs, which provide both a wide-angle radiation pattern and high peak
//! power, emitting at a center wavelength of 880 nm").
//!
//! Model: radiant intensity `I(i, θ) = k · i · cos^m θ` for `0 ≤ θ < 90°`, zero behind the LED,
//! with `i` the drive current and `θ` the angle from the LED's emission axis.
//!
//! - **Angular pattern.** A generalised Lambertian `cos^m θ` fit to the half-intensity angle
//!   `θ½`: `cos^m θ½ = ½`, so `m = ln ½ / ln cos θ½`. The SFH 487 P has a flat ("plane") window
//!   over the chip (datasheet: "3 mm LED package (T 1), plane"), unlike the domed SFH 487 whose
//!   half angle is ±20° (its datasheet). We take `θ½ = 65°` — our recollection of the SFH 487 P
//!   datasheet's "Abstrahlwinkel / half angle ±65°", not confirmed against the datasheet text
//!   we could find (the excerpts stop just before that row); it is consistent with a flat
//!   window over a planar chip, which radiates nearly Lambertian (`θ½ = 60°`, `m = 1`). With
//!   65°, `m ≈ 0.80`.
//! - **Current.** Proportional to current up to the 2 A pulse limit (§4.2). Real emitters
//!   droop slightly at high current; the HiBall's automatic gain control measures each LED's
//!   strength (§5.2), so a common scale error is absorbed there. Scale
//!   `k = 0.06 W/sr per ampere` (6 mW/sr at 100 mA) is an assumption, typical of 3 mm 880 nm
//!   GaAlAs emitters with a wide pattern (total flux ≈ 20 mW at 100 mA:
//!   `Φ = 2π·I₀/(m + 1) ≈ 3.5 sr × 6 mW/sr`); the datasheet's intensity table was not in the
//!   material we could search.

/// The emitter model's parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EmitterModel {
    /// On-axis radiant intensity per ampere of drive current, W/sr/A (assumed; module doc).
    pub intensity_per_amp_w_per_sr: f64,
    /// Angle from the axis at which intensity falls to half, radians (65°, module doc).
    pub half_intensity_angle_rad: f64,
    /// Peak wavelength, metres (880 nm, §4.2 and the datasheet).
    pub wavelength_m: f64,
}

impl EmitterModel {
    /// The Siemens SFH 487 P as the HiBall ceiling uses it (values and sources in the module
    /// doc).
    pub const SFH_487P: EmitterModel = EmitterModel {
        intensity_per_amp_w_per_sr: 0.06,
        half_intensity_angle_rad: 65.0 * std::f64::consts::PI / 180.0,
        wavelength_m: 880e-9,
    };

    /// The exponent `m` of the `cos^m θ` pattern: `m = ln ½ / ln cos θ½`.
    pub fn lambert_order(&self) -> f64 {
        0.5f64.ln() / self.half_intensity_angle_rad.cos().ln()
    }

    /// Radiant intensity, W/sr, at drive current `current_a` (A) in the direction
    /// `emission_angle_rad` from the LED's axis: `k · i · cos^m θ`, zero for `θ ≥ 90°` or
    /// `i ≤ 0`. The angle's sign does not matter. NaN in, NaN out.
    pub fn radiant_intensity_w_per_sr(&self, current_a: f64, emission_angle_rad: f64) -> f64 {
        if current_a.is_nan() || emission_angle_rad.is_nan() {
            return f64::NAN;
        }
        let c = emission_angle_rad.cos();
        if current_a <= 0.0 || c <= 0.0 {
            return 0.0;
        }
        self.intensity_per_amp_w_per_sr * current_a * c.powf(self.lambert_order())
    }

    /// Total radiant flux into the forward hemisphere, W: `∫ I dΩ = 2π·k·i/(m + 1)`.
    pub fn radiant_flux_w(&self, current_a: f64) -> f64 {
        if current_a <= 0.0 {
            return 0.0;
        }
        2.0 * std::f64::consts::PI * self.intensity_per_amp_w_per_sr * current_a
            / (self.lambert_order() + 1.0)
    }
}

impl Default for EmitterModel {
    fn default() -> Self {
        Self::SFH_487P
    }
}

/// Radiant intensity of one ceiling LED (SFH 487 P, [`EmitterModel::SFH_487P`]), W/sr, at drive
/// current `current_a` amperes and angle `emission_angle_rad` from its axis.
pub fn radiant_intensity_w_per_sr(current_a: f64, emission_angle_rad: f64) -> f64 {
    EmitterModel::SFH_487P.radiant_intensity_w_per_sr(current_a, emission_angle_rad)
}
