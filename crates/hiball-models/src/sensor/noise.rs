//! The HiBall's analog electronics and A/D converters, and the simulated dark-light-dark reading
//! (paper §4.1, §5.2; noise model after Chi 1995 as summarised in §6.2.1).
//!
//! ## Signal path
//! Each of the four LEPD electrodes feeds a transimpedance amplifier (feedback `R_f`) held at
//! virtual ground; its output, plus a DC bias, is sampled by a 16-bit delta-sigma converter.
//! One sample integrates for `T` seconds; its mean in counts is
//! `μ = offset + G · I`, with `G = R_f · 2^bits / V_fs` counts per ampere. Samples are
//! accumulated `n` times ("integrations") in each of the three phases: dark before, light (LED
//! on), dark after (§5.2).
//!
//! ## Noise per sample (all white over the sample's noise bandwidth `B = 1/(2T)`)
//! - **Shot noise** of every photocurrent and the dark current: `2 e I B`, i.e. a variance of
//!   `e G / T` counts² per count of mean current. Physically each photo-generated pair sends its
//!   hole to one x electrode and its electron to one y electrode (a Poisson process thinned
//!   twice): the four channels' shot noises are modelled exactly so, as a common fluctuation of
//!   the source split by its `(p, 1−p)` fractions plus a partition fluctuation per layer. Hence
//!   x+ and x− are uncorrelated, while x and y channels share the common part.
//! - **Johnson noise of the sheet resistance** `4kT/R_ie · B` per layer. With both electrodes at
//!   virtual ground this current circulates: `+i` into one electrode, `−i` into the other, so it
//!   enters the difference `x+ − x−` fourfold and the sum not at all.
//! - **Amplifier voltage noise** `e_n` drives `e_n / R_ie` through the sheet, circulating the same
//!   way; two amplifiers per layer give `2 e_n² / R_ie² · B`.
//! - **Johnson noise of the feedback resistors** `4kT/R_f · B`, independent per channel.
//! - **Quantisation**: each sample is rounded to an integer count; **saturation**: each sample is
//!   clipped to `0 ..= 2^bits − 1`.
//! - **Offset**: the DC bias plus a low-frequency part drawn per reading (constant within it)
//!   and a linear drift ramp per reading — what dark-light-dark exists to remove — plus the
//!   flicker residual that it does not remove: a fresh offset per phase and channel
//!   ([`SensorParams::phase_noise_sigma_counts`]).
//!
//! ## What is exact in [`simulate_reading`]
//! The noises above are jointly normal, so each phase's sum over `n` samples is drawn as one
//! normal vector with `n` times the per-sample covariance: exact. The shot noise is the normal
//! approximation of Poisson counts (≥ 10⁴ electrons per sample even in the dark phases at the
//! defaults). Quantisation: the sum of `n` rounded samples equals `round(X + e₁ + … + e_{n−1})`
//! exactly, where `X` is the unrounded sum and `eᵢ` are the first `n − 1` rounding errors; when
//! the per-sample noise is at least 0.7 count the `eᵢ` are independent uniform errors
//! independent of the signal to within `exp(−2π²σ²) < 10⁻⁴` (Widrow's quantisation theorem), and
//! their sum is drawn as a normal of the same variance `(n−1)/12`: mean and covariance exact,
//! only the fourth cumulant differs (by less than 10⁻³ relative). When the per-sample noise is
//! below 0.7 count, or when any sample could come within 7σ of either A/D limit, the phase is
//! instead simulated sample by sample, each rounded and clipped: exact (saturation included).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::lepd::{sanitize_current, spot_fractions, Spot};
use super::{LedDrive, RawSample, SensorParams, CHANNELS};

/// Elementary charge, coulombs (exact, SI 2019).
pub const ELECTRON_CHARGE_C: f64 = 1.602_176_634e-19;
/// Boltzmann constant, J/K (exact, SI 2019).
pub const BOLTZMANN_J_PER_K: f64 = 1.380_649e-23;

/// Constants derived from [`SensorParams`]: gain and per-sample noise variances in A/D counts.
/// Shared by the simulator ([`simulate_reading`]) and the host's noise model
/// ([`super::chain::interpret`]), which both know the electronics' design values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Electronics {
    /// Counts per sample per ampere of channel current, `G = R_f · 2^bits / V_fs`.
    pub counts_per_a: f64,
    /// Largest A/D count, `2^bits − 1`.
    pub full_scale_counts: f64,
    /// Shot-noise variance per sample per count of mean current, `e G / T` (counts² per count).
    pub shot_var_per_count: f64,
    /// Variance per sample of the sheet resistance's circulating Johnson current, counts².
    pub sheet_johnson_var: f64,
    /// Variance per sample of the amplifiers' circulating voltage-noise current, counts².
    pub amp_voltage_var: f64,
    /// Sum of the two circulating variances (`+i` into one electrode, `−i` into the other).
    pub circulating_var: f64,
    /// Variance per sample independent per channel (feedback-resistor Johnson noise), counts².
    pub independent_var: f64,
    /// Quantisation variance per sample, `1/12` count².
    pub quantisation_var: f64,
}

impl Electronics {
    /// Derive the constants from `params` (see the module docs for each formula).
    pub fn new(params: &SensorParams) -> Self {
        let g = params.feedback_resistance_ohm * (1u64 << params.adc_bits.min(62)) as f64
            / params.adc_full_scale_v;
        let t = params.sample_time_s;
        let bandwidth_hz = 0.5 / t;
        let kt4 = 4.0 * BOLTZMANN_J_PER_K * params.temperature_k;
        let g2b = g * g * bandwidth_hz;
        let r = params.interelectrode_resistance_ohm;
        let sheet = kt4 / r * g2b;
        let en = params.amp_voltage_noise_v_per_rthz;
        let amp = 2.0 * en * en / (r * r) * g2b;
        Electronics {
            counts_per_a: g,
            full_scale_counts: params.full_scale_counts(),
            shot_var_per_count: ELECTRON_CHARGE_C * g / t,
            sheet_johnson_var: sheet,
            amp_voltage_var: amp,
            circulating_var: sheet + amp,
            independent_var: kt4 / params.feedback_resistance_ohm * g2b,
            quantisation_var: 1.0 / 12.0,
        }
    }
}

/// Per-sample noise below this (counts) is simulated sample by sample (see module docs).
const MIN_SIGMA_FOR_SUMMED_COUNTS: f64 = 0.7;
/// A phase is simulated sample by sample when any sample's mean lies within this many σ of
/// either A/D limit.
const CLIP_GUARD_SIGMA: f64 = 7.0;

#[inline]
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// Everything one phase's simulation needs besides the RNG.
struct PhaseInputs<'a> {
    ev: &'a Electronics,
    active_side_m: f64,
    spots: &'a [Spot],
    /// Uniform (background + dark) mean counts per sample, total over an axis.
    uniform_counts: f64,
    /// Mean signal counts per sample per channel of the spots (light phase only).
    signal_counts: [f64; CHANNELS],
    sample_time_s: f64,
}

/// Draw the noise of `m` summed samples of one phase (jointly normal, see module docs), with
/// `extra_independent_var` counts² added per channel (the folded rounding errors).
#[inline]
fn phase_noise(
    inp: &PhaseInputs<'_>,
    lit: bool,
    m: f64,
    extra_independent_var: f64,
    rng: &mut ChaCha8Rng,
) -> [f64; CHANNELS] {
    let ev = inp.ev;
    let mut noise = [0.0; CHANNELS];
    let mut partition_var = [0.0f64; 2];
    let mut add_source =
        |noise: &mut [f64; CHANNELS], counts: f64, px: f64, py: f64, rng: &mut ChaCha8Rng| {
            let v = ev.shot_var_per_count * counts * m;
            if v > 0.0 {
                let c = v.sqrt() * normal(rng);
                noise[0] += px * c;
                noise[1] += (1.0 - px) * c;
                noise[2] += py * c;
                noise[3] += (1.0 - py) * c;
                partition_var[0] += px * (1.0 - px) * v;
                partition_var[1] += py * (1.0 - py) * v;
            }
        };
    add_source(&mut noise, inp.uniform_counts, 0.5, 0.5, rng);
    if lit {
        for s in inp.spots {
            if let Some((px, py)) = spot_fractions(inp.active_side_m, s) {
                add_source(&mut noise, ev.counts_per_a * s.current_a, px, py, rng);
            }
        }
    }
    let px = partition_var[0].sqrt() * normal(rng);
    let py = partition_var[1].sqrt() * normal(rng);
    let circ_sd = (ev.circulating_var * m).sqrt();
    let jx = circ_sd * normal(rng);
    let jy = circ_sd * normal(rng);
    noise[0] += px + jx;
    noise[1] += -px - jx;
    noise[2] += py + jy;
    noise[3] += -py - jy;
    let ind_sd = (ev.independent_var * m + extra_independent_var).sqrt();
    for n in noise.iter_mut() {
        *n += ind_sd * normal(rng);
    }
    noise
}

/// Simulate one phase: `n` samples centred at `t_mid_s` (relative to the middle of the light
/// phase), each with mean `offset + ramp·t + signal`, rounded and clipped; returns the sums.
#[allow(clippy::too_many_arguments)]
fn simulate_phase(
    inp: &PhaseInputs<'_>,
    lit: bool,
    offset: &[f64; CHANNELS],
    ramp_per_s: &[f64; CHANNELS],
    t_mid_s: f64,
    n: u32,
    force_per_sample: bool,
    rng: &mut ChaCha8Rng,
) -> [i64; CHANNELS] {
    let ev = inp.ev;
    let nf = n as f64;
    let fs = ev.full_scale_counts;
    // Per-sample mean and σ per channel; decide whether the summed draw is valid.
    let mut mean = [0.0; CHANNELS];
    let mut summed_ok = !force_per_sample;
    let half_span_s = 0.5 * (nf - 1.0) * inp.sample_time_s;
    for c in 0..CHANNELS {
        let light = 0.5 * inp.uniform_counts + if lit { inp.signal_counts[c] } else { 0.0 };
        mean[c] = offset[c] + ramp_per_s[c] * t_mid_s + light;
        let var = ev.shot_var_per_count * light + ev.circulating_var + ev.independent_var;
        let sd = var.sqrt();
        let spread = ramp_per_s[c].abs() * half_span_s;
        let lo = mean[c] - spread - CLIP_GUARD_SIGMA * sd;
        let hi = mean[c] + spread + CLIP_GUARD_SIGMA * sd;
        // Written so that NaN fails the test.
        let valid = sd >= MIN_SIGMA_FOR_SUMMED_COUNTS && lo > 0.0 && hi < fs;
        if !valid {
            summed_ok = false;
        }
    }
    let mut out = [0i64; CHANNELS];
    if summed_ok {
        // Sum of n samples: exact normal sum, rounding errors of the first n−1 folded in.
        let noise = phase_noise(inp, lit, nf, (nf - 1.0) * ev.quantisation_var, rng);
        for c in 0..CHANNELS {
            out[c] = (mean[c] * nf + noise[c]).round() as i64;
        }
    } else {
        for i in 0..n {
            let dt = (i as f64 - 0.5 * (nf - 1.0)) * inp.sample_time_s;
            let noise = phase_noise(inp, lit, 1.0, 0.0, rng);
            for c in 0..CHANNELS {
                let x = (mean[c] + ramp_per_s[c] * dt + noise[c]).round();
                // NaN (from non-finite inputs) reads as 0; infinities clip.
                let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, fs) };
                out[c] += x as i64;
            }
        }
    }
    out
}

/// Simulate the HiBall's raw answer to one dark-light-dark measurement (§5.2).
///
/// `spots`: the light of the flashed LED on this LEPD (photocurrents at the drive's LED current;
/// spots outside the active area contribute nothing). `background_a`: the constant background
/// photocurrent over the whole LEPD (ambient IR). `drive`: its `integrations` is the number of
/// samples per phase (0 gives an empty reading with all counts 0); its `current_a` is not used
/// here (the caller has applied it to the spots). The three phases are, in time order: dark
/// before, light, dark after, separated by [`SensorParams::phase_settle_s`]; the offset ramp is
/// centred on the middle of the light phase.
///
/// Deterministic for a given RNG state; allocation-free. See the module docs for the noise
/// model and what is exact.
pub fn simulate_reading(
    params: &SensorParams,
    spots: &[Spot],
    background_a: f64,
    drive: &LedDrive,
    rng: &mut ChaCha8Rng,
) -> RawSample {
    simulate_reading_with(params, spots, background_a, drive, false, rng)
}

/// [`simulate_reading`], optionally forcing the exact sample-by-sample path everywhere (to
/// test the summed path against it).
pub(crate) fn simulate_reading_with(
    params: &SensorParams,
    spots: &[Spot],
    background_a: f64,
    drive: &LedDrive,
    force_per_sample: bool,
    rng: &mut ChaCha8Rng,
) -> RawSample {
    let n = drive.integrations;
    if n == 0 {
        return RawSample::default();
    }
    let ev = Electronics::new(params);
    let mut signal_counts = [0.0; CHANNELS];
    for s in spots {
        if let Some((px, py)) = spot_fractions(params.active_side_m, s) {
            let c = ev.counts_per_a * s.current_a;
            signal_counts[0] += px * c;
            signal_counts[1] += (1.0 - px) * c;
            signal_counts[2] += py * c;
            signal_counts[3] += (1.0 - py) * c;
        }
    }
    let uniform_a = sanitize_current(background_a) + sanitize_current(params.dark_current_a);
    let inp = PhaseInputs {
        ev: &ev,
        active_side_m: params.active_side_m,
        spots,
        uniform_counts: ev.counts_per_a * uniform_a,
        signal_counts,
        sample_time_s: params.sample_time_s,
    };
    let mut offset = [0.0; CHANNELS];
    let mut ramp = [0.0; CHANNELS];
    for c in 0..CHANNELS {
        offset[c] = params.amp_offset_counts + params.offset_lf_sigma_counts * normal(rng);
        ramp[c] = params.offset_drift_sigma_counts_per_s * normal(rng);
    }
    // Phase centres relative to the light phase's centre: one phase length plus one gap.
    let step_s = n as f64 * params.sample_time_s + params.phase_settle_s;
    let before_offset = phase_offset(params, &offset, rng);
    let dark_before = simulate_phase(
        &inp,
        false,
        &before_offset,
        &ramp,
        -step_s,
        n,
        force_per_sample,
        rng,
    );
    let light_offset = phase_offset(params, &offset, rng);
    let light = simulate_phase(&inp, true, &light_offset, &ramp, 0.0, n, force_per_sample, rng);
    let after_offset = phase_offset(params, &offset, rng);
    let dark_after = simulate_phase(
        &inp,
        false,
        &after_offset,
        &ramp,
        step_s,
        n,
        force_per_sample,
        rng,
    );
    RawSample {
        dark_before,
        light,
        dark_after,
        integrations: n,
    }
}

/// The offset of one phase: the reading's offset plus the flicker residual (module docs).
fn phase_offset(params: &SensorParams, offset: &[f64; CHANNELS], rng: &mut ChaCha8Rng) -> [f64; CHANNELS] {
    let mut out = *offset;
    if params.phase_noise_sigma_counts > 0.0 {
        for o in out.iter_mut() {
            *o += params.phase_noise_sigma_counts * normal(rng);
        }
    }
    out
}

/// Simulate a batch of independent readings, one spot per reading (`uv_m[i]`, `current_a[i]`),
/// with one RNG seeded from `seed` (ChaCha8, readings drawn in order): the batch entry point for
/// bindings and studies. Errors if the slices differ in length.
pub fn simulate_batch(
    params: &SensorParams,
    uv_m: &[[f64; 2]],
    current_a: &[f64],
    background_a: f64,
    drive: &LedDrive,
    seed: u64,
) -> crate::Result<Vec<RawSample>> {
    use rand::SeedableRng;
    if uv_m.len() != current_a.len() {
        return Err(crate::Error::invalid(
            "current_a",
            format!("has {} entries but uv has {}", current_a.len(), uv_m.len()),
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    Ok(uv_m
        .iter()
        .zip(current_a)
        .map(|(&uv, &i)| {
            simulate_reading(
                params,
                &[Spot {
                    uv_m: uv,
                    current_a: i,
                }],
                background_a,
                drive,
                &mut rng,
            )
        })
        .collect())
}
