//! The noise budget at an operating point: how much each noise source contributes to the
//! variance of `u` and `v` (paper §6.2.1: "The predominant noise source is shot noise, with
//! Johnson noise in the sheet resistivity of the LEPD surfaces being the next most significant").
//!
//! Evaluates the host's first-order model ([`super::chain`]) at the noise-free (expected) counts
//! instead of a noisy reading, one source at a time; the delta method is linear in the
//! covariance entries, so the parts add up to the total.

use super::chain::ratio_and_variance;
use super::lepd::{channel_currents_a, sanitize_current, Spot};
use super::noise::Electronics;
use super::SensorParams;

/// Variance of one sensor coordinate, split by source, m².
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct VarianceParts {
    /// Shot noise of the LED's photocurrent (light phase only).
    pub shot_signal_m2: f64,
    /// Shot noise of background light and dark current (all three phases).
    pub shot_background_m2: f64,
    /// Johnson noise of the LEPD's sheet (inter-electrode) resistance.
    pub sheet_johnson_m2: f64,
    /// Amplifier input voltage noise across the sheet resistance.
    pub amp_voltage_m2: f64,
    /// Johnson noise of the feedback resistors.
    pub feedback_johnson_m2: f64,
    /// A/D quantisation.
    pub quantisation_m2: f64,
    /// The amplifiers' flicker residual that dark-light-dark does not remove
    /// ([`SensorParams::phase_noise_sigma_counts`]).
    pub flicker_residual_m2: f64,
    /// Sum of the parts.
    pub total_m2: f64,
}

/// The noise budget of one measurement.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NoiseBudget {
    /// Parts of `Var(u)`.
    pub u: VarianceParts,
    /// Parts of `Var(v)`.
    pub v: VarianceParts,
    /// Expected strength: net counts per integration over the four channels.
    pub strength: f64,
    /// Expected signal-to-noise ratio of each axis, `S / √max(Var S, Var D)` (what the seen test
    /// of [`super::chain`] uses).
    pub snr: [f64; 2],
}

/// The budget for `spots` with a uniform `background_a` and `integrations` samples per phase
/// (at least 1), at the expected counts.
pub fn noise_budget(
    params: &SensorParams,
    spots: &[Spot],
    background_a: f64,
    integrations: u32,
) -> NoiseBudget {
    let ev = Electronics::new(params);
    let n = integrations.max(1) as f64;
    let g = ev.counts_per_a;
    let signal = channel_currents_a(params, spots, 0.0).map(|i| i * g);
    let background_ch =
        0.5 * g * (sanitize_current(background_a) + sanitize_current(params.dark_current_a));
    let half = 0.5 * params.active_side_m;
    // (per-channel variance of the net per integration, pair covariance) for one source.
    let part = |axis: usize, var_p: f64, var_m: f64, cov: f64| -> f64 {
        let (p, m) = (signal[2 * axis], signal[2 * axis + 1]);
        // Variance of the ratio from these entries alone (the formula is linear in them).
        let (_, v) = ratio_and_variance(p, m, var_p, var_m, cov);
        half * half * v
    };
    let mut out = [VarianceParts::default(); 2];
    let mut snr = [0.0; 2];
    for axis in 0..2 {
        let (sp, sm) = (signal[2 * axis], signal[2 * axis + 1]);
        let k = ev.shot_var_per_count;
        let dld = 1.5 / n; // light + half of each dark, per integration
        let o = &mut out[axis];
        o.shot_signal_m2 = part(axis, k * sp / n, k * sm / n, 0.0);
        o.shot_background_m2 = part(axis, k * background_ch * dld, k * background_ch * dld, 0.0);
        o.sheet_johnson_m2 = part(
            axis,
            ev.sheet_johnson_var * dld,
            ev.sheet_johnson_var * dld,
            -ev.sheet_johnson_var * dld,
        );
        o.amp_voltage_m2 = part(
            axis,
            ev.amp_voltage_var * dld,
            ev.amp_voltage_var * dld,
            -ev.amp_voltage_var * dld,
        );
        o.feedback_johnson_m2 = part(
            axis,
            ev.independent_var * dld,
            ev.independent_var * dld,
            0.0,
        );
        o.quantisation_m2 = part(
            axis,
            ev.quantisation_var * dld,
            ev.quantisation_var * dld,
            0.0,
        );
        let flicker = 1.5 * params.phase_noise_sigma_counts.powi(2);
        o.flicker_residual_m2 = part(axis, flicker, flicker, 0.0);
        o.total_m2 = o.flicker_residual_m2
            + o.shot_signal_m2
            + o.shot_background_m2
            + o.sheet_johnson_m2
            + o.amp_voltage_m2
            + o.feedback_johnson_m2
            + o.quantisation_m2;
        let var_s = k * (sp + sm) / n
            + 2.0 * (k * background_ch + ev.independent_var + ev.quantisation_var) * dld
            + 2.0 * flicker;
        let var_d = var_s + 4.0 * ev.circulating_var * dld;
        snr[axis] = (sp + sm) / var_s.max(var_d).sqrt();
    }
    NoiseBudget {
        u: out[0],
        v: out[1],
        strength: signal.iter().sum(),
        snr,
    }
}
