//! The host's measurement chain: from a [`RawSample`] to a centroid, its predicted variance and
//! the signal strength (paper §5.2, §6.2.1).
//!
//! 1. **Saturation.** If the mean per sample of any channel in any phase lies within
//!    [`SensorParams::saturation_margin_counts`] of either A/D limit, the reading is
//!    [`Outcome::Saturated`] (a clipped sample cannot be undone).
//! 2. **Dark-light-dark** (§5.2): per channel, net counts per integration
//!    `s_c = (L_c − (D_before,c + D_after,c)/2) / n`. The two darks bracket the light phase
//!    symmetrically, so a DC bias, a low-frequency offset and background light cancel exactly,
//!    and so does an offset drifting linearly over the cycle.
//! 3. **Strength** = `Σ_c s_c` (counts per integration, four channels), for AGC (§5.2).
//! 4. **Centroid** of the ideal duo-lateral LEPD (see [`super::lepd`]):
//!    `u = a/2 · (s_x+ − s_x−)/(s_x+ + s_x−)`, `v` likewise.
//! 5. **Predicted variance** (§5.2: "we use the measured signal strength to estimate the noise
//!    on the signal using (Chi, 1995)"), from what the host knows: the electronics' design
//!    values ([`Electronics`]) and the reading itself. Per channel and sample the variance is
//!    `e G/T · (signal_c + background_c) + σ²_circ + σ²_ind + 1/12` in the light phase and the
//!    same without the signal in the darks; the signal is the measured net `s_c` and the
//!    background (+ dark current) is estimated from the mean dark level above the nominal bias.
//!    Hence `Var(s_c) = (σ²_light,c + σ²_dark,c / 2) / n` and, for the circulating sheet and
//!    amplifier currents, `Cov(s_x+, s_x−) = −1.5 σ²_circ / n`. The ratio is propagated to first
//!    order with `D = s_+ − s_−`, `S = s_+ + s_−`:
//!    `Var(u) = (a/2)² [Var D / S² − 2 D Cov(D,S) / S³ + D² Var S / S⁴]`.
//!    This is the "simplified version" of the model: first-order, from measured (noisy) levels.
//! 6. **Seen / not seen.** A sighting needs, on both axes, `S / √max(Var S, Var D) ≥ k` with
//!    `k` = [`SensorParams::seen_snr_threshold`]; otherwise [`Outcome::NotSeen`]. Against
//!    `Var S` it says light is there (with nothing there both axes would have to exceed kσ);
//!    against `Var D` it says the centroid is resolved to better than `(a/2)/k` and the ratio's
//!    first-order variance is accurate. (`Var D` is usually the larger: the circulating sheet
//!    noise enters the difference, not the sum.)

use super::noise::Electronics;
use super::{RawSample, SensorParams, CHANNELS};
use crate::measurement::Outcome;

/// Per-channel variances and the two axes' covariances of the net counts per integration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetCovariance {
    /// `Var(s_c)` for x+, x−, y+, y−, counts².
    pub var: [f64; CHANNELS],
    /// `Cov(s_x+, s_x−)` and `Cov(s_y+, s_y−)`, counts².
    pub cov_pair: [f64; 2],
}

/// Net (dark-subtracted) counts per integration per channel, `(L − (D₁ + D₂)/2) / n`.
/// `n = 0` gives zeros.
pub fn net_counts(raw: &RawSample) -> [f64; CHANNELS] {
    let mut net = [0.0; CHANNELS];
    if raw.integrations == 0 {
        return net;
    }
    let n = raw.integrations as f64;
    for (c, out) in net.iter_mut().enumerate() {
        let dark = 0.5 * (raw.dark_before[c] as f64 + raw.dark_after[c] as f64);
        *out = (raw.light[c] as f64 - dark) / n;
    }
    net
}

/// Whether the mean per sample of any channel in any phase is within the saturation margin of
/// either A/D limit (see module docs).
pub fn is_saturated(params: &SensorParams, raw: &RawSample) -> bool {
    if raw.integrations == 0 {
        return false;
    }
    let n = raw.integrations as f64;
    let hi = params.full_scale_counts() - params.saturation_margin_counts;
    let lo = params.saturation_margin_counts;
    [&raw.dark_before, &raw.light, &raw.dark_after]
        .iter()
        .flat_map(|phase| phase.iter())
        .any(|&acc| {
            let mean = acc as f64 / n;
            !(mean > lo && mean < hi)
        })
}

/// The host's predicted covariance of the net counts (module docs, step 5).
pub fn predict_net_covariance(
    params: &SensorParams,
    ev: &Electronics,
    raw: &RawSample,
) -> NetCovariance {
    let n = (raw.integrations.max(1)) as f64;
    let net = net_counts(raw);
    let electronic = ev.circulating_var + ev.independent_var + ev.quantisation_var;
    let mut var = [0.0; CHANNELS];
    for c in 0..CHANNELS {
        let dark_mean = 0.5 * (raw.dark_before[c] as f64 + raw.dark_after[c] as f64) / n;
        let background = (dark_mean - params.amp_offset_counts).max(0.0);
        let signal = net[c].max(0.0);
        let var_light = ev.shot_var_per_count * (signal + background) + electronic;
        let var_dark = ev.shot_var_per_count * background + electronic;
        // The flicker residual is constant within a phase: it does not average down with n;
        // light − (before + after)/2 carries it with weight 1 + ¼ + ¼.
        var[c] = (var_light + 0.5 * var_dark) / n + 1.5 * params.phase_noise_sigma_counts.powi(2);
    }
    let cov = -1.5 * ev.circulating_var / n;
    NetCovariance {
        var,
        cov_pair: [cov, cov],
    }
}

/// One axis's ratio and its first-order variance: returns `(D/S, Var(D/S))` for `D = p − m`,
/// `S = p + m`, given `Var p`, `Var m` and `Cov(p, m)`. Multiply by `a/2` (and `(a/2)²`).
#[inline]
pub fn ratio_and_variance(p: f64, m: f64, var_p: f64, var_m: f64, cov_pm: f64) -> (f64, f64) {
    let s = p + m;
    let d = p - m;
    let var_s = var_p + var_m + 2.0 * cov_pm;
    let var_d = var_p + var_m - 2.0 * cov_pm;
    let cov_ds = var_p - var_m;
    let r = d / s;
    let var_r = (var_d - 2.0 * r * cov_ds + r * r * var_s) / (s * s);
    (r, var_r)
}

/// Interpret one raw reading: `(strength, outcome)`, where strength is the dark-subtracted
/// counts per integration summed over the four channels (also reported for a saturated reading,
/// where it is only a lower bound, and for "not seen") and the outcome is the centroid with its
/// predicted variance, [`Outcome::NotSeen`] or [`Outcome::Saturated`] (module docs).
/// Allocation-free.
pub fn interpret(params: &SensorParams, raw: &RawSample) -> (f64, Outcome) {
    if raw.integrations == 0 {
        return (0.0, Outcome::NotSeen);
    }
    let net = net_counts(raw);
    let strength: f64 = net.iter().sum();
    if is_saturated(params, raw) {
        return (strength, Outcome::Saturated);
    }
    let ev = Electronics::new(params);
    let cov = predict_net_covariance(params, &ev, raw);
    let half = 0.5 * params.active_side_m;
    let mut uv = [0.0; 2];
    let mut var_uv = [0.0; 2];
    for axis in 0..2 {
        let (p, m) = (net[2 * axis], net[2 * axis + 1]);
        let (vp, vm, c) = (cov.var[2 * axis], cov.var[2 * axis + 1], cov.cov_pair[axis]);
        let s = p + m;
        let var_s = vp + vm + 2.0 * c;
        let var_d = vp + vm - 2.0 * c;
        let noise = var_s.max(var_d);
        // Written so that NaN fails the test.
        let seen = noise > 0.0 && s >= params.seen_snr_threshold * noise.sqrt();
        if !seen {
            return (strength, Outcome::NotSeen);
        }
        let (r, var_r) = ratio_and_variance(p, m, vp, vm, c);
        uv[axis] = half * r;
        var_uv[axis] = half * half * var_r;
    }
    (
        strength,
        Outcome::Seen {
            uv_m: uv,
            var_uv_m2: var_uv,
        },
    )
}
