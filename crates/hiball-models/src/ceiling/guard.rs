//! Software protection of the LED pulse limits (paper §4.2, §4.3).
//!
//! The SFH 487 P LEDs "can be pulsed up to 2.0 Amps for a maximum duration of 200 μs with a 1:50
//! (on:off) duty cycle. ... no single LED can be flashed too long or too frequently. We include
//! both hardware and software protection to prevent this" (§4.2). The CIB's ceiling ports each
//! drive one LED at a time ("the current ceiling architecture allows flashing of only one LED at
//! a time"; the four ports allow "up to four simultaneous LED flashes", §4.3).
//!
//! Every flash must pass a [`PulseGuard`]. The rules it enforces, for flashes given as
//! `(led, current_a, on_time_s, start_s)`, occupying the half-open interval
//! `[start_s, start_s + on_time_s)`:
//!
//! 1. **Current**: `0 < current_a ≤ max_current_a` (2.0 A).
//! 2. **Pulse length**: `min_on_time_s ≤ on_time_s ≤ max_on_time_s` (200 µs). The lower bound
//!    (1 µs, chosen: the LED's switching time is of order 0.5 µs, so a shorter "flash" is not a
//!    defined pulse) also keeps every interval resolvable on the guard's clock (rule 5).
//! 3. **Duty cycle (the invariant)**: for two consecutive flashes `a`, `b` of the same LED,
//!    `b.start ≥ (a.start + a.on) + off_to_on_ratio · max(a.on, b.on)` (ratio 50), evaluated in
//!    exactly this f64 form. That is, the dark gap between two pulses is at least 50 times the
//!    longer of the two.
//!    Why this form: the datasheet's "1:50 (on:off)" is a per-pulse rating — each pulse of
//!    length T needs 50·T to cool — and requiring it on *both* sides of a gap stops a long
//!    pulse from following a short one too closely. It is a local rule a panel controller can
//!    enforce with one timer per LED, and it implies the windowed duty cycle: over any window
//!    from the start of a flash `i` to the end of a later flash `j` of the same LED,
//!    `on-time ≤ (window + 25·(Tᵢ + Tⱼ)) / 51`, i.e. the long-run fraction on is ≤ 1/51.
//!    (Proof: each gap is ≥ 25·(T before + T after); summing the gaps gives
//!    `Σ gaps ≥ 50·Σ T − 25·(Tᵢ + Tⱼ)`.)
//! 4. **One LED at a time per port**: flashes on the same ceiling port do not overlap in time:
//!    sorted by start, each starts at or after the previous one's end. Different ports may
//!    overlap.
//! 5. **Clock**: `0 ≤ start_s ≤ max_start_s` (10⁷ s ≈ 116 days, chosen: there an f64's
//!    resolution is 2 ns, far below the 1 µs shortest pulse, so no interval collapses by rounding).
//!
//! The guard accepts flashes in non-decreasing time order per port: a flash that would start
//! before the end of the last accepted flash on its port is refused (rule 4), which also makes
//! every LED's accepted flashes time-ordered, so rule 3 only ever needs the LED's last flash.
//! State is one `(end, on-time)` pair per LED and one end time per port: O(1), allocation-free.

use super::{Ceiling, LedId, NUM_PORTS};
use crate::{Error, Result};

/// The pulse limits (§4.2). The defaults are the paper's figures.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PulseLimits {
    /// Largest LED current, amperes. Default 2.0 A (§4.2).
    pub max_current_a: f64,
    /// Longest pulse, seconds. Default 200 µs (§4.2).
    pub max_on_time_s: f64,
    /// Shortest pulse, seconds. Default 1 µs (chosen; see the module doc, rule 2).
    pub min_on_time_s: f64,
    /// Required dark time per unit of on-time between consecutive flashes of one LED.
    /// Default 50 (the "1:50 (on:off) duty cycle", §4.2).
    pub off_to_on_ratio: f64,
    /// Latest allowed flash start on the guard's clock, seconds. Default 10⁷ s (chosen; rule 5).
    pub max_start_s: f64,
}

impl Default for PulseLimits {
    fn default() -> Self {
        PulseLimits {
            max_current_a: 2.0,
            max_on_time_s: 200e-6,
            min_on_time_s: 1e-6,
            off_to_on_ratio: 50.0,
            max_start_s: 1e7,
        }
    }
}

impl PulseLimits {
    /// Check that the limits themselves make sense (finite, positive, ordered).
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    name,
                    format!("must be finite and > 0, got {v}"),
                ))
            }
        };
        pos("max_current_a", self.max_current_a)?;
        pos("max_on_time_s", self.max_on_time_s)?;
        pos("min_on_time_s", self.min_on_time_s)?;
        pos("off_to_on_ratio", self.off_to_on_ratio)?;
        pos("max_start_s", self.max_start_s)?;
        if self.min_on_time_s > self.max_on_time_s {
            return Err(Error::invalid(
                "min_on_time_s",
                format!(
                    "{} s exceeds max_on_time_s {} s",
                    self.min_on_time_s, self.max_on_time_s
                ),
            ));
        }
        Ok(())
    }
}

/// The last accepted flash of one LED.
#[derive(Debug, Clone, Copy)]
struct LastFlash {
    end_s: f64,
    on_time_s: f64,
}

/// The software pulse guard: every flash must pass [`PulseGuard::record`] (rules in the
/// [module documentation](self)).
///
/// # Example
/// ```
/// use hiball_models::ceiling::{Ceiling, LedId, PulseGuard};
/// let ceiling = Ceiling::rectangle(2, 2, 3.0).unwrap();
/// let mut guard = PulseGuard::new(&ceiling);
/// guard.record(LedId(0), 1.0, 100e-6, 0.0).unwrap();
/// // The same LED must now stay dark for 50 × 100 µs = 5 ms after the flash ends.
/// assert!(guard.check(LedId(0), 1.0, 100e-6, 1e-3).is_err());
/// assert_eq!(guard.earliest_start_s(LedId(0), 100e-6), 100e-6 + 5e-3);
/// ```
#[derive(Debug, Clone)]
pub struct PulseGuard {
    limits: PulseLimits,
    port_of: Vec<u8>,
    last: Vec<LastFlash>,
    port_busy_until_s: [f64; NUM_PORTS],
}

impl PulseGuard {
    /// A guard for `ceiling`'s LEDs with the paper's limits.
    pub fn new(ceiling: &Ceiling) -> PulseGuard {
        Self::from_parts(
            ceiling.leds().iter().map(|l| l.address.port).collect(),
            PulseLimits::default(),
        )
    }

    /// A guard with custom `limits` (validated).
    pub fn with_limits(ceiling: &Ceiling, limits: PulseLimits) -> Result<PulseGuard> {
        limits.validate()?;
        Ok(Self::from_parts(
            ceiling.leds().iter().map(|l| l.address.port).collect(),
            limits,
        ))
    }

    fn from_parts(port_of: Vec<u8>, limits: PulseLimits) -> PulseGuard {
        let n = port_of.len();
        PulseGuard {
            limits,
            port_of,
            last: vec![
                LastFlash {
                    end_s: f64::NEG_INFINITY,
                    on_time_s: 0.0
                };
                n
            ],
            port_busy_until_s: [f64::NEG_INFINITY; NUM_PORTS],
        }
    }

    /// The limits this guard enforces.
    pub fn limits(&self) -> &PulseLimits {
        &self.limits
    }

    fn led_index(&self, led: LedId) -> Result<usize> {
        let i = led.0 as usize;
        if i < self.port_of.len() {
            Ok(i)
        } else {
            Err(Error::invalid(
                "LED id",
                format!(
                    "{} is not an LED of this ceiling (it has {})",
                    led.0,
                    self.port_of.len()
                ),
            ))
        }
    }

    /// Would a flash of `led` at `current_a` amperes for `on_time_s` seconds starting at
    /// `start_s` respect every limit, given the flashes recorded so far? Does not record it.
    ///
    /// Errors: [`Error::Invalid`] for an unknown LED or a NaN/infinite/negative argument;
    /// [`Error::Limit`] naming the broken limit otherwise.
    pub fn check(&self, led: LedId, current_a: f64, on_time_s: f64, start_s: f64) -> Result<()> {
        let i = self.led_index(led)?;
        let l = &self.limits;
        for (name, v) in [
            ("current_a", current_a),
            ("on_time_s", on_time_s),
            ("start_s", start_s),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(Error::invalid(
                    name,
                    format!("must be a finite number >= 0, got {v}"),
                ));
            }
        }
        if !(current_a > 0.0 && current_a <= l.max_current_a) {
            return Err(Error::Limit(format!(
                "LED {}: current {current_a} A is outside (0, {}] A",
                led.0, l.max_current_a
            )));
        }
        if on_time_s > l.max_on_time_s {
            return Err(Error::Limit(format!(
                "LED {}: on-time {:.3} µs exceeds the {:.3} µs maximum pulse",
                led.0,
                on_time_s * 1e6,
                l.max_on_time_s * 1e6
            )));
        }
        if on_time_s < l.min_on_time_s {
            return Err(Error::Limit(format!(
                "LED {}: on-time {:.4} µs is shorter than the {:.3} µs minimum pulse",
                led.0,
                on_time_s * 1e6,
                l.min_on_time_s * 1e6
            )));
        }
        if start_s > l.max_start_s {
            return Err(Error::Limit(format!(
                "LED {}: start {start_s} s is beyond the guard's clock range ({} s)",
                led.0, l.max_start_s
            )));
        }
        let port = self.port_of[i] as usize;
        let busy = self.port_busy_until_s[port];
        if start_s < busy {
            return Err(Error::Limit(format!(
                "LED {}: port {port} is busy until {busy} s (one LED at a time per port); flash requested at {start_s} s",
                led.0
            )));
        }
        let last = self.last[i];
        let required_off_s = l.off_to_on_ratio * last.on_time_s.max(on_time_s);
        // Compared as `start ≥ end + required` (not `start − end ≥ required`): the same f64
        // expression as `earliest_start_s`, so the time it returns always passes.
        if start_s < last.end_s + required_off_s {
            let off_s = start_s - last.end_s;
            return Err(Error::Limit(format!(
                "LED {}: only {:.3} µs dark since its last flash ended at {} s; the 1:{} duty cycle needs {:.3} µs",
                led.0,
                off_s * 1e6,
                last.end_s,
                l.off_to_on_ratio,
                required_off_s * 1e6
            )));
        }
        Ok(())
    }

    /// [`PulseGuard::check`] the flash and, if it passes, record it as executed.
    pub fn record(
        &mut self,
        led: LedId,
        current_a: f64,
        on_time_s: f64,
        start_s: f64,
    ) -> Result<()> {
        self.check(led, current_a, on_time_s, start_s)?;
        let i = led.0 as usize;
        let end_s = start_s + on_time_s;
        self.last[i] = LastFlash { end_s, on_time_s };
        self.port_busy_until_s[self.port_of[i] as usize] = end_s;
        Ok(())
    }

    /// The earliest start time at which a flash of `led` lasting `on_time_s` would pass the
    /// timing rules (duty cycle, port free, clock ≥ 0), seconds. Current and pulse-length limits
    /// are not considered. `NaN` for an unknown LED or a NaN/negative `on_time_s`.
    ///
    /// Note: the returned time is computed as `last_end + ratio·max(T_last, T)`; it passes
    /// [`PulseGuard::check`] (the same expression is compared there).
    pub fn earliest_start_s(&self, led: LedId, on_time_s: f64) -> f64 {
        let Ok(i) = self.led_index(led) else {
            return f64::NAN;
        };
        if on_time_s.is_nan() || on_time_s < 0.0 {
            return f64::NAN;
        }
        let last = self.last[i];
        let duty = last.end_s + self.limits.off_to_on_ratio * last.on_time_s.max(on_time_s);
        duty.max(self.port_busy_until_s[self.port_of[i] as usize])
            .max(0.0)
    }

    /// The end of the last accepted flash on `port` (`-inf` if none), seconds.
    pub fn port_busy_until_s(&self, port: u8) -> f64 {
        self.port_busy_until_s
            .get(port as usize)
            .copied()
            .unwrap_or(f64::NAN)
    }
}
