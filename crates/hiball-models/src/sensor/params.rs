//! Every tunable of the measurement chain, declared once ([`SensorParams`]).
//!
//! One flat struct so that a TOML file, a Python dict and a tuner's parameter vector all name the
//! same fields. Each field states its unit and where its value comes from: a datasheet, physics,
//! the paper, or "chosen, because ...". Derived constants (counts per ampere, noise variances per
//! sample) are computed from these in [`super::noise::Electronics`].

use crate::{Error, Result};

/// Parameters of the LEPD, the HiBall's analog electronics and A/D converters, the
/// dark-light-dark timing and the automatic gain control (paper §4.1, §5.2, §6.2.1).
///
/// Load from TOML with [`SensorParams::from_toml_str`]; missing keys take the defaults below,
/// unknown keys are an error (a misspelt key would otherwise be silently ignored).
///
/// # Example
/// ```
/// use hiball_models::sensor::SensorParams;
/// let p = SensorParams::from_toml_str("sample_time_s = 1.5e-5\n", "inline").unwrap();
/// assert_eq!(p.sample_time_s, 1.5e-5);
/// assert_eq!(p.adc_bits, 16);
/// ```
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorParams {
    // ---------------------------------------------------------------- LEPD (§4.1)
    /// Side of the LEPD's square active area, metres. The UDT Sensors DLS-4 named in §4.1 is the
    /// 4 mm × 4 mm member of UDT's duo-lateral "super linear" family (DLS-2/-4/-10/-20).
    pub active_side_m: f64,
    /// Responsivity at the LEDs' 880 nm (§4.2), A/W. Physics: `R = η λ e / (h c) = η · 0.710 A/W`
    /// at 880 nm; silicon photodiodes reach η ≈ 0.75–0.85 there (their peak, §4.1, is at 950 nm),
    /// so R ≈ 0.53–0.60 A/W, the range silicon-detector catalogues (UDT/OSI, Hamamatsu) show at
    /// 850–900 nm. Chosen 0.55 A/W (η ≈ 0.78).
    pub responsivity_a_per_w: f64,
    /// Inter-electrode resistance of each resistive layer (x on one side of the junction, y on the
    /// other), ohms. Its Johnson noise `4kT/R` circulates between the two electrodes of an axis
    /// (§6.2.1: "Johnson noise in the sheet resistivity"). Duo-lateral datasheets give values of
    /// order 10–100 kΩ; chosen 100 kΩ, the top of that range, because it brings the model closest
    /// to Chi (1995)'s finding that shot noise predominates (at lower resistance the Johnson noise
    /// dominates even more at the HiBall's sub-µA photocurrents).
    pub interelectrode_resistance_ohm: f64,
    /// LEPD dark (leakage) current, total over the device, amperes. Chosen 20 nA: the order of
    /// magnitude duo-lateral PSDs of this size list at a few volts of reverse bias. It spreads
    /// over the electrodes like uniform light, adds shot noise and is removed by dark-light-dark.
    pub dark_current_a: f64,
    /// Temperature of the LEPD and the amplifiers, kelvin, for Johnson noise. Chosen 300 K (a
    /// room-temperature lab; the electronics warm the ball's inside a little).
    pub temperature_k: f64,
    /// A typical background photocurrent (the room's ambient IR through the RG-780 filter lenses,
    /// §4.1), total over the LEPD, amperes. Not used by the chain itself (the simulator passes the
    /// background it computes); a default for callers. Chosen 50 nA: a fluorescent-lit lab radiates
    /// little beyond 830 nm, and each LEPD sees the ceiling through only a few narrow views.
    pub typical_background_a: f64,

    // ---------------------------------------------------------------- electronics (§4.1)
    /// Transimpedance (feedback) resistance of each of the four amplifiers per LEPD, ohms.
    /// Chosen 1 MΩ: with the A/D range below, 1 µA reads 16,000 counts, so the brightest typical
    /// case (an LED at 2 A about 1 m away, ≈ 1.2 µA total, strength ≈ 40,000) still stays ≈ 3×
    /// below the 16-bit limit for a spot at the edge of the active area. Its own Johnson noise
    /// `4kT/R_f` is independent per channel.
    pub feedback_resistance_ohm: f64,
    /// Input voltage noise density of each transimpedance amplifier, V/√Hz. Chosen 10 nV/√Hz, a
    /// low-noise FET-input op-amp of the period. Across the sheet resistance it drives a current
    /// `e_n / R_ie` that, like the sheet's Johnson noise, circulates between an axis's two
    /// electrodes (the amplifiers hold both at virtual ground). The detector capacitance's noise
    /// gain above the sample bandwidth is neglected.
    pub amp_voltage_noise_v_per_rthz: f64,
    /// A/D converter resolution, bits (paper §4.1: "four 16-bit Delta-Sigma A/D converters").
    /// Counts run `0 ..= 2^bits − 1`.
    pub adc_bits: u32,
    /// A/D converter full-scale input, volts (unipolar). Chosen 4.096 V, a common reference of
    /// 16-bit converters (1 count = 62.5 µV).
    pub adc_full_scale_v: f64,
    /// Time one A/D sample integrates, seconds; its noise bandwidth is `1 / (2 T)` (the
    /// integrate-and-dump response). Chosen 20 µs (50 kS/s per converter, within what 16-bit
    /// delta-sigma converters of the late 1990s delivered): eight samples fit in the LED's 200 µs
    /// on-time limit (§4.2) with settling to spare, and a 4-integration dark-light-dark cycle takes
    /// about 0.3 ms, so well over 2,000 measurements per second are possible (§1).
    pub sample_time_s: f64,
    /// DC bias at each A/D input with no light, counts per sample. Chosen 2,000 counts (125 mV):
    /// keeps dark samples clear of zero so that noise and offset drift are not clipped. Removed by
    /// dark-light-dark (§5.2); the host uses it only to estimate the background from the dark
    /// levels for the noise model.
    pub amp_offset_counts: f64,
    /// Standard deviation of the low-frequency ("1/f") part of the offset, counts per sample:
    /// drawn afresh for every reading, constant within it. Chosen 30 counts, large against the
    /// per-sample noise (≈ 1 count), so that the tests show dark-light-dark at work.
    pub offset_lf_sigma_counts: f64,
    /// Standard deviation of the offset's drift rate within one reading, counts per sample per
    /// second (a fresh linear ramp per reading and channel: thermal drift, 120 Hz room-light
    /// flicker). Chosen 2·10⁴ counts/s (20 counts per ms). The mean of the two darks removes a
    /// linear ramp exactly because the dark phases are symmetric about the light phase.
    pub offset_drift_sigma_counts_per_s: f64,
    /// Standard deviation of the amplifiers' low-frequency (flicker, 1/f) noise that dark-light-
    /// dark does *not* remove, counts per sample: the part of the offset that changes between the
    /// three phases of one reading (a fresh value per phase and channel, constant within a phase,
    /// so it does not average down with more integrations). CMOS amplifiers of the period have
    /// 1/f corners in the kHz range, comparable to a reading's ~100 µs phases, so the residual is
    /// real; its size is not published. **Chosen, not derived**: 5 counts, the value at which the
    /// simulated stationary noise of a calibrated system reproduces the paper's measurement
    /// (§6.1.2: ≈ 0.2 mm) — the one sensor parameter calibrated against the paper (see
    /// docs/decisions.md, "The flicker residual that dark-light-dark does not remove is 5 counts").
    pub phase_noise_sigma_counts: f64,

    // ---------------------------------------------------------------- host chain (§5.2)
    /// A reading is [`crate::device::Outcome::Saturated`] when the mean per sample of any channel
    /// in any phase lies within this many counts of either A/D limit, counts. Chosen 500 counts:
    /// per-sample noise is ≈ 1 count, so a sample can only clip when its phase's mean is within
    /// a few counts of the limit, deep inside this margin; the top 0.8 % of the range (where real
    /// amplifiers turn nonlinear) is refused too.
    pub saturation_margin_counts: f64,
    /// Minimum signal-to-noise ratio for a sighting, dimensionless: on both axes the
    /// dark-subtracted channel sum `S` must exceed this many standard deviations of both the sum
    /// and the difference of the axis's two channels (see [`super::chain`]). Chosen 5: with
    /// nothing there, a false sighting needs both axes beyond 5σ (probability < 10⁻¹²,
    /// negligible at thousands of readings per second); the centroid is then resolved to better
    /// than a tenth of the active area, where the ratio's first-order variance is accurate.
    pub seen_snr_threshold: f64,

    // ---------------------------------------------------------------- timing (§4.2, §4.3, §5.2)
    /// Command and communication overhead per cycle, seconds: the CIB's command to the HiBall
    /// and the ceiling (§4.3) and the packet of twelve accumulated values back. Chosen 50 µs
    /// (≈ 40 bytes with framing and error detection at ≈ 8 Mbit/s).
    pub comm_overhead_s: f64,
    /// Settling after the multiplexer selects the LEPD, before the first dark sample, seconds
    /// (amplifier and the delta-sigma's digital filter). Chosen 20 µs (≈ 10 time constants of a
    /// 1 MΩ / 3 pF transimpedance stage, plus filter latency).
    pub mux_settle_s: f64,
    /// Gap between phases, seconds: the LED is switched on this long before the light samples
    /// start (its optical rise, ≈ 1 µs for GaAlAs emitters, and the amplifier's settling) and the
    /// dark-after samples start this long after it is switched off. Chosen 10 µs. The same gap
    /// on both sides keeps the dark phases symmetric about the light phase.
    pub phase_settle_s: f64,
    /// Longest LED flash, seconds (paper §4.2: "pulsed up to 2.0 Amps for a maximum duration of
    /// 200 µs"). [`SensorParams::validate`] refuses timings that could exceed it.
    pub led_max_on_time_s: f64,
    /// Highest LED current, amperes (paper §4.2: 2.0 A).
    pub led_max_current_a: f64,
    /// Lowest LED current AGC will request, amperes. Chosen 2 A / 255 (an 8-bit brightness
    /// setting, §4.2: "The LED brightness (power) is selectable").
    pub led_min_current_a: f64,

    // ---------------------------------------------------------------- AGC (§5.2)
    /// The strength AGC aims at: dark-subtracted counts per integration summed over the four
    /// channels. Chosen 20,000: a centred spot then puts ≈ 5,000 counts on each channel and a
    /// spot at the very edge 10,000 on one, ≈ 6× below the 16-bit limit (headroom for motion and
    /// for LEDs brighter than expected), and an LED 2.5 m away (module docs) needs 4
    /// integrations at 2 A, a 330 µs cycle, so that more than 2,000 measurements per second are
    /// possible (§1). Noise is not A/D-limited, so a fuller range would gain little: the
    /// accumulated signal, not the per-sample level, sets the precision.
    pub agc_target_strength: f64,
    /// Strength factor each LED starts with, counts·m²/A (the strength per ampere of LED current
    /// an LED gives at 1 m). Chosen 40,000, about twice the factor of the energetics in the
    /// module docs, so that first flashes err on the dim side, away from overflow.
    pub agc_initial_factor: f64,
    /// Weight of a reading stronger than expected in the factor's online average (in log
    /// space); a saturated-risk reading must lower the drive at once (§5.2: "decreases rapidly").
    /// Chosen 0.7: a 10× brighter reading lowers the next drive 5×.
    pub agc_alpha_fast: f64,
    /// Weight of a reading weaker than expected (§5.2: "increases slowly"). Chosen 0.1: the drive
    /// recovers by ≈ 10 % of the log-ratio per reading, so noise and a single dim reading (a
    /// partly occluded LED) barely move it.
    pub agc_alpha_slow: f64,
    /// Factor by which a saturated reading multiplies the LED's strength factor (the reading says
    /// only "too bright"), dimensionless. Chosen 8: with the target ≈ 6× below the limit, a
    /// stable LED that suddenly reads up to ≈ 45× brighter saturates at most once in a row.
    pub agc_saturation_step: f64,
    /// Lower bound of a strength factor, counts·m²/A (keeps it positive and finite).
    pub agc_factor_min: f64,
    /// Upper bound of a strength factor, counts·m²/A.
    pub agc_factor_max: f64,
    /// Fewest integrations AGC uses (per phase). Chosen 1: a bright LED needs no more, and the
    /// short cycle raises the measurement rate.
    pub min_integrations: u32,
    /// Most integrations AGC uses (per phase). Chosen 8: `8 × 20 µs + 10 µs = 170 µs`, inside
    /// the LED's 200 µs limit.
    pub max_integrations: u32,
    /// Distances below this are taken as this in AGC, metres (guards `1/d²`; the lenses focus
    /// from about half a metre, §4.1). Chosen 0.1 m.
    pub agc_min_distance_m: f64,
}

impl Default for SensorParams {
    fn default() -> Self {
        SensorParams {
            active_side_m: 4e-3,
            responsivity_a_per_w: 0.55,
            interelectrode_resistance_ohm: 100e3,
            dark_current_a: 20e-9,
            temperature_k: 300.0,
            typical_background_a: 50e-9,
            feedback_resistance_ohm: 1e6,
            amp_voltage_noise_v_per_rthz: 10e-9,
            adc_bits: 16,
            adc_full_scale_v: 4.096,
            sample_time_s: 20e-6,
            amp_offset_counts: 2000.0,
            offset_lf_sigma_counts: 30.0,
            offset_drift_sigma_counts_per_s: 2e4,
            phase_noise_sigma_counts: 5.0,
            saturation_margin_counts: 500.0,
            seen_snr_threshold: 5.0,
            comm_overhead_s: 50e-6,
            mux_settle_s: 20e-6,
            phase_settle_s: 10e-6,
            led_max_on_time_s: 200e-6,
            led_max_current_a: 2.0,
            led_min_current_a: 2.0 / 255.0,
            agc_target_strength: 20_000.0,
            agc_initial_factor: 40_000.0,
            agc_alpha_fast: 0.7,
            agc_alpha_slow: 0.1,
            agc_saturation_step: 8.0,
            agc_factor_min: 1.0,
            agc_factor_max: 1e9,
            min_integrations: 1,
            max_integrations: 8,
            agc_min_distance_m: 0.1,
        }
    }
}

impl SensorParams {
    /// The A/D converter's largest count, `2^bits − 1`.
    pub fn full_scale_counts(&self) -> f64 {
        ((1u64 << self.adc_bits.min(62)) - 1) as f64
    }

    /// Check every field's domain and the cross-field limits (the longest LED flash AGC can ask
    /// for must fit in [`SensorParams::led_max_on_time_s`]). Errors name the field.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("active_side_m", self.active_side_m),
            ("responsivity_a_per_w", self.responsivity_a_per_w),
            (
                "interelectrode_resistance_ohm",
                self.interelectrode_resistance_ohm,
            ),
            ("temperature_k", self.temperature_k),
            ("feedback_resistance_ohm", self.feedback_resistance_ohm),
            ("adc_full_scale_v", self.adc_full_scale_v),
            ("sample_time_s", self.sample_time_s),
            ("seen_snr_threshold", self.seen_snr_threshold),
            ("led_max_on_time_s", self.led_max_on_time_s),
            ("led_max_current_a", self.led_max_current_a),
            ("led_min_current_a", self.led_min_current_a),
            ("agc_target_strength", self.agc_target_strength),
            ("agc_initial_factor", self.agc_initial_factor),
            ("agc_factor_min", self.agc_factor_min),
            ("agc_factor_max", self.agc_factor_max),
            ("agc_min_distance_m", self.agc_min_distance_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        let non_negative = [
            ("dark_current_a", self.dark_current_a),
            ("typical_background_a", self.typical_background_a),
            (
                "amp_voltage_noise_v_per_rthz",
                self.amp_voltage_noise_v_per_rthz,
            ),
            ("amp_offset_counts", self.amp_offset_counts),
            ("offset_lf_sigma_counts", self.offset_lf_sigma_counts),
            ("phase_noise_sigma_counts", self.phase_noise_sigma_counts),
            (
                "offset_drift_sigma_counts_per_s",
                self.offset_drift_sigma_counts_per_s,
            ),
            ("saturation_margin_counts", self.saturation_margin_counts),
            ("comm_overhead_s", self.comm_overhead_s),
            ("mux_settle_s", self.mux_settle_s),
            ("phase_settle_s", self.phase_settle_s),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        if !(8..=24).contains(&self.adc_bits) {
            return Err(Error::invalid(
                "adc_bits",
                format!("must be in 8..=24, got {}", self.adc_bits),
            ));
        }
        let fs = self.full_scale_counts();
        if 2.0 * self.saturation_margin_counts >= fs {
            return Err(Error::invalid(
                "saturation_margin_counts",
                format!(
                    "{} leaves no usable A/D range below {fs}",
                    self.saturation_margin_counts
                ),
            ));
        }
        if self.amp_offset_counts <= self.saturation_margin_counts
            || self.amp_offset_counts >= fs - self.saturation_margin_counts
        {
            return Err(Error::invalid(
                "amp_offset_counts",
                format!(
                    "{} must lie inside the usable A/D range ({}, {})",
                    self.amp_offset_counts,
                    self.saturation_margin_counts,
                    fs - self.saturation_margin_counts
                ),
            ));
        }
        if self.led_min_current_a > self.led_max_current_a {
            return Err(Error::invalid(
                "led_min_current_a",
                format!(
                    "{} exceeds led_max_current_a {}",
                    self.led_min_current_a, self.led_max_current_a
                ),
            ));
        }
        if self.agc_factor_min > self.agc_factor_max {
            return Err(Error::invalid(
                "agc_factor_min",
                format!(
                    "{} exceeds agc_factor_max {}",
                    self.agc_factor_min, self.agc_factor_max
                ),
            ));
        }
        for (name, v) in [
            ("agc_alpha_fast", self.agc_alpha_fast),
            ("agc_alpha_slow", self.agc_alpha_slow),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(Error::invalid(name, format!("must be in (0, 1], got {v}")));
            }
        }
        if !(self.agc_saturation_step.is_finite() && self.agc_saturation_step > 1.0) {
            return Err(Error::invalid(
                "agc_saturation_step",
                format!("must be finite and > 1, got {}", self.agc_saturation_step),
            ));
        }
        if self.min_integrations == 0 {
            return Err(Error::invalid("min_integrations", "must be at least 1"));
        }
        if self.max_integrations < self.min_integrations {
            return Err(Error::invalid(
                "max_integrations",
                format!(
                    "{} is below min_integrations {}",
                    self.max_integrations, self.min_integrations
                ),
            ));
        }
        let longest_on = self.phase_settle_s + self.max_integrations as f64 * self.sample_time_s;
        if longest_on > self.led_max_on_time_s * (1.0 + 1e-12) {
            return Err(Error::invalid(
                "max_integrations",
                format!(
                    "LED on-time phase_settle_s + max_integrations × sample_time_s = {:.1} µs exceeds \
                     led_max_on_time_s = {:.1} µs (paper §4.2)",
                    longest_on * 1e6,
                    self.led_max_on_time_s * 1e6
                ),
            ));
        }
        Ok(())
    }

    /// Parse parameters from TOML text (`source` names the file in errors), fill missing keys
    /// with defaults and [`validate`](Self::validate). A syntax error, an unknown key or a value
    /// of the wrong type gives [`Error::Parse`] with the 1-based line; an out-of-domain value
    /// gives [`Error::Parse`] at the line of its key.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self> {
        let params: SensorParams = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| line_of_offset(text, s.start)).unwrap_or(0);
            Error::parse(source, line, e.message().to_string())
        })?;
        params.validate().map_err(|e| match e {
            Error::Invalid { what, msg } => {
                Error::parse(source, line_of_key(text, &what), format!("{what}: {msg}"))
            }
            other => other,
        })?;
        Ok(params)
    }

    /// Read and parse a TOML file (see [`from_toml_str`](Self::from_toml_str)).
    pub fn from_toml_file(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = crate::files::read_checked_text(path, "sensor parameter file", crate::files::MAX_CONFIG_BYTES)?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The parameters as TOML text (every field).
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::invalid("sensor parameters", e.to_string()))
    }

    /// The field names, sorted by name (what a tuner's parameter vector indexes).
    pub fn field_names() -> Vec<String> {
        match serde_json::to_value(SensorParams::default()) {
            Ok(serde_json::Value::Object(map)) => map.keys().cloned().collect(),
            _ => Vec::new(),
        }
    }

    /// Whether the field `name` holds an integer (`adc_bits`, `min_integrations`, ...).
    pub fn is_integer_field(name: &str) -> bool {
        serde_json::to_value(SensorParams::default())
            .ok()
            .and_then(|v| v.get(name).map(serde_json::Value::is_u64))
            .unwrap_or(false)
    }

    /// The value of the field `name` as `f64` (integer fields converted).
    pub fn get(&self, name: &str) -> Result<f64> {
        let value = serde_json::to_value(self)
            .map_err(|e| Error::invalid("sensor parameters", e.to_string()))?;
        value
            .get(name)
            .and_then(serde_json::Value::as_f64)
            .ok_or_else(|| Error::invalid(name, "no such sensor parameter"))
    }

    /// Set the field `name` from an `f64` (integer fields need an integral value) and
    /// re-validate; on error `self` is unchanged.
    pub fn set(&mut self, name: &str, value: f64) -> Result<()> {
        let mut json = serde_json::to_value(&*self)
            .map_err(|e| Error::invalid("sensor parameters", e.to_string()))?;
        let slot = json
            .get_mut(name)
            .ok_or_else(|| Error::invalid(name, "no such sensor parameter"))?;
        let new = if slot.is_u64() {
            if !(value.is_finite()
                && value >= 0.0
                && value.fract() == 0.0
                && value <= u32::MAX as f64)
            {
                return Err(Error::invalid(
                    name,
                    format!("must be a non-negative integer, got {value}"),
                ));
            }
            serde_json::Value::from(value as u64)
        } else {
            serde_json::Number::from_f64(value)
                .map(serde_json::Value::Number)
                .ok_or_else(|| Error::invalid(name, format!("must be finite, got {value}")))?
        };
        *slot = new;
        let candidate: SensorParams =
            serde_json::from_value(json).map_err(|e| Error::invalid(name, e.to_string()))?;
        candidate.validate()?;
        *self = candidate;
        Ok(())
    }
}

/// 1-based line of byte `offset` in `text`.
fn line_of_offset(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// 1-based line where `key` is assigned in `text`, or 0 when it is not (a default was used).
fn line_of_key(text: &str, key: &str) -> usize {
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix(key) {
            if rest.trim_start().starts_with('=') {
                return i + 1;
            }
        }
    }
    0
}
