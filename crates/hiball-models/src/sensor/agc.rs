//! Automatic gain control (paper §5.2).
//!
//! "For each LED, we store a target signal strength factor. We compute the LED current and
//! number of integrations ... by dividing this strength factor by the square of the distance to
//! the LED ... If it is larger than expected, we reduce the gain; if it is less than expected,
//! we increase the gain. The increase and decrease are implemented as online averages with
//! scaling such that the gain factor decreases rapidly (to avoid overflow) and increases slowly."
//!
//! ## The factor
//! Each LED's **strength factor** `F` (counts·m²/A) is the strength (dark-subtracted counts per
//! integration, four channels summed) the LED gives per ampere of LED current at 1 m, so the
//! expected strength at distance `d` and current `I` is `F · I / d²` — the factor divided by the
//! square of the distance, per ampere. It absorbs the LED's efficiency, its emission angle, the
//! view's optics and the LEPD's responsivity.
//!
//! ## Policy ([`Agc::drive_for`])
//! The target is a strength `s*` ([`SensorParams::agc_target_strength`], ≈ 6× below overflow for
//! a spot at the edge of the LEPD) accumulated over the fewest integrations
//! `n_min`: the wanted current is `I = s* d² / F`.
//! - If `I ≤ I_max` (2 A): use it (not below `I_min`) with `n_min` integrations.
//! - Otherwise prefer the brightest flash: `I_max`, and make up the shortfall in integrations,
//!   `n = ⌈n_min · I / I_max⌉`, at most `n_max`. The accumulated signal `n · F I_max / d²` then
//!   matches the target's `n_min · s*` while no single sample exceeds the target.
//!
//! ## Update ([`Agc::update`])
//! From a reading at current `I` and distance `d` with strength `s`, the observed factor is
//! `F_obs = s d² / I`. The factor follows it as an online average in log space,
//! `ln F ← ln F + α (ln F_obs − ln F)`, with `α = α_fast` when the reading is stronger than
//! expected (`F_obs > F`: the drive must fall quickly) and `α = α_slow` when weaker (the drive
//! rises slowly). A saturated reading carries no strength, only "too bright": the factor is
//! multiplied by [`SensorParams::agc_saturation_step`]. A reading with no positive strength
//! (nothing seen) counts as `s = s* / 1000`, so an occluded LED's drive rises by at most
//! `1000^α_slow` (2× at the defaults) per reading. The factor is kept within
//! `[agc_factor_min, agc_factor_max]`, and the drive within the LED's and the timing's limits.

use super::{LedDrive, SensorParams};

/// Per-LED automatic gain control state (§5.2).
#[derive(Debug, Clone, PartialEq)]
pub struct Agc {
    factors: Vec<f64>,
    params: SensorParams,
}

impl Agc {
    /// AGC for `n_leds` LEDs, each starting at [`SensorParams::agc_initial_factor`]. The
    /// parameters are copied (validate them first with [`SensorParams::validate`]).
    pub fn new(n_leds: usize, params: &SensorParams) -> Self {
        let f0 = params
            .agc_initial_factor
            .clamp(params.agc_factor_min, params.agc_factor_max);
        Agc {
            factors: vec![f0; n_leds],
            params: params.clone(),
        }
    }

    /// Number of LEDs.
    pub fn len(&self) -> usize {
        self.factors.len()
    }

    /// Whether there are no LEDs.
    pub fn is_empty(&self) -> bool {
        self.factors.is_empty()
    }

    /// The parameters this AGC uses.
    pub fn params(&self) -> &SensorParams {
        &self.params
    }

    /// The strength factor of `led`, counts·m²/A, or `None` for an LED out of range.
    pub fn factor(&self, led: usize) -> Option<f64> {
        self.factors.get(led).copied()
    }

    /// Set the strength factor of `led` (clamped to the limits); false for an LED out of range.
    pub fn set_factor(&mut self, led: usize, factor: f64) -> bool {
        let p = &self.params;
        match self.factors.get_mut(led) {
            Some(f) if factor.is_finite() => {
                *f = factor.clamp(p.agc_factor_min, p.agc_factor_max);
                true
            }
            _ => false,
        }
    }

    /// The drive for flashing `led` at an estimated distance `distance_m` (policy in the module
    /// docs). An LED out of range is driven as a new one (the initial factor); a distance below
    /// [`SensorParams::agc_min_distance_m`] or not finite is taken as that minimum.
    pub fn drive_for(&self, led: usize, distance_m: f64) -> LedDrive {
        let p = &self.params;
        let f = self.factor(led).unwrap_or(p.agc_initial_factor);
        drive_for_factor(p, f, distance_m)
    }

    /// Update `led`'s factor from a reading taken with `drive` at `distance_m` that gave
    /// `strength` (see [`super::chain::interpret`]); `saturated` when the reading was
    /// [`crate::device::Outcome::Saturated`]. Out-of-range LEDs and non-finite inputs are ignored.
    pub fn update(
        &mut self,
        led: usize,
        distance_m: f64,
        drive: &LedDrive,
        strength: f64,
        saturated: bool,
    ) {
        let p = &self.params;
        let Some(f) = self.factors.get(led).copied() else {
            return;
        };
        let new = if saturated {
            f * p.agc_saturation_step
        } else {
            let usable = !strength.is_nan() && drive.current_a > 0.0;
            if !usable {
                return;
            }
            let d = effective_distance(p, distance_m);
            let s = strength.max(1e-3 * p.agc_target_strength);
            let observed = s * d * d / drive.current_a;
            if !observed.is_finite() {
                return;
            }
            let log_ratio = (observed / f).ln();
            let alpha = if log_ratio > 0.0 {
                p.agc_alpha_fast
            } else {
                p.agc_alpha_slow
            };
            f * (alpha * log_ratio).exp()
        };
        self.factors[led] = new.clamp(p.agc_factor_min, p.agc_factor_max);
    }
}

/// Distance used by AGC: at least [`SensorParams::agc_min_distance_m`]; non-finite → minimum.
fn effective_distance(p: &SensorParams, distance_m: f64) -> f64 {
    if distance_m.is_finite() {
        distance_m.max(p.agc_min_distance_m)
    } else {
        p.agc_min_distance_m
    }
}

/// The drive AGC's policy gives for strength factor `factor` at `distance_m` (module docs).
pub fn drive_for_factor(p: &SensorParams, factor: f64, distance_m: f64) -> LedDrive {
    let d = effective_distance(p, distance_m);
    let f = if factor.is_finite() {
        factor.clamp(p.agc_factor_min, p.agc_factor_max)
    } else {
        p.agc_initial_factor
    };
    let wanted_a = p.agc_target_strength * d * d / f;
    let n_min = p.min_integrations.max(1);
    let n_max = p.max_integrations.max(n_min);
    if wanted_a <= p.led_max_current_a {
        LedDrive {
            current_a: wanted_a.max(p.led_min_current_a),
            integrations: n_min,
        }
    } else {
        let n = (n_min as f64 * wanted_a / p.led_max_current_a).ceil();
        let n = if n.is_finite() {
            n.min(n_max as f64) as u32
        } else {
            n_max
        };
        LedDrive {
            current_a: p.led_max_current_a,
            integrations: n.clamp(n_min, n_max),
        }
    }
}
