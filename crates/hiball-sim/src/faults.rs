//! Faults of the simulated hardware: what goes wrong in a real lab, acted out inside
//! the [`super::Lab`] so that the tracker meets it only through what the hardware reports —
//! never by being told.
//!
//! - **Occlusion** ([`Occlusion`]): something opaque in front of some of the ball's lenses (a
//!   hand waved over the head, the user's own arm) from one time to another. Light through a
//!   blocked lens reaches none of the LEPDs behind it, so every view through that lens goes
//!   dark (a group of views, as a hand covers them). All six lenses blocked is a **blackout**.
//! - **Dead LEDs** ([`Faults::dead_leds`]): LEDs that are driven but emit nothing (a failed
//!   LED or a broken trace on its panel, §4.2); the tracker's readings of them are "not seen".
//! - **Panel shift** ([`PanelShift`]): at a moment during tracking a whole ceiling panel moves
//!   by a fixed offset (someone bumps a tile); the *true* LED positions change, the tracker's
//!   LED map does not, and autocalibration (§5.4) must absorb it.
//! - **Wild measurements** ([`Faults::wild_fraction`]): a fraction of the readings whose light
//!   arrives from the wrong direction (a reflection off a shiny surface, a glint): the spot
//!   lands anywhere on the LEPD, with the signal it would have had.
//!
//! Faults draw their randomness from their own generator ([`Faults::seed`]) so that adding a
//! fault does not reshuffle the measurement noise of the lab.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hiball_models::ball::NUM_LENSES;
use hiball_models::{Error, Result};

/// Lenses blocked from `from_s` to `to_s` (lab clock, seconds; `to_s` excluded).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    /// Start of the occlusion, lab seconds.
    pub from_s: f64,
    /// End of the occlusion (the lenses are clear again), lab seconds.
    pub to_s: f64,
    /// Blocked lenses, indices `0..6` (lens 0 is the top lens, §4.1).
    pub lenses: Vec<u8>,
    /// Which HiBall (`None`: every ball in the lab).
    #[serde(default)]
    pub ball: Option<u8>,
}

impl Occlusion {
    /// Every lens of every ball blocked: a blackout.
    pub fn blackout(from_s: f64, to_s: f64) -> Occlusion {
        Occlusion { from_s, to_s, lenses: (0..NUM_LENSES as u8).collect(), ball: None }
    }
    /// Bit `i` set when lens `i` is blocked.
    fn mask(&self) -> u8 {
        self.lenses.iter().fold(0u8, |m, &l| m | (1 << l))
    }
}

/// A ceiling panel displaced by `offset_m` (world frame, metres) from lab time `at_s` on.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PanelShift {
    /// When the panel moves, lab seconds.
    pub at_s: f64,
    /// Panel index ([`hiball_models::ceiling::Panel::index`]).
    pub panel: u32,
    /// Displacement of every LED of the panel, world metres.
    pub offset_m: [f64; 3],
}

/// Every fault the lab acts out. The default is a healthy lab.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Faults {
    /// Blocked lenses over time (hands waved, blackouts).
    pub occlusions: Vec<Occlusion>,
    /// LEDs that emit nothing, by [`hiball_models::ceiling::LedId`] index.
    pub dead_leds: Vec<u32>,
    /// Panels that move during the run, in time order.
    pub panel_shifts: Vec<PanelShift>,
    /// Fraction of the readings with light (at least one spot on the LEPD) whose spot is moved
    /// to a uniformly random place on the active area, `0..=1`.
    pub wild_fraction: f64,
    /// Seed of the faults' own generator (wild measurements).
    pub seed: u64,
}

impl Faults {
    /// Check every fault against a lab with `num_leds` LEDs, `num_panels` panels and
    /// `num_balls` HiBalls.
    pub fn validate(&self, num_leds: usize, num_panels: usize, num_balls: usize) -> Result<()> {
        for (i, o) in self.occlusions.iter().enumerate() {
            if !(o.from_s.is_finite() && o.to_s.is_finite() && o.from_s < o.to_s) {
                return Err(Error::invalid("faults.occlusions", format!("occlusion {i}: need finite from_s < to_s, got {} .. {}", o.from_s, o.to_s)));
            }
            if let Some(&l) = o.lenses.iter().find(|&&l| l as usize >= NUM_LENSES) {
                return Err(Error::invalid("faults.occlusions", format!("occlusion {i}: lens {l} out of range 0..{NUM_LENSES}")));
            }
            if let Some(b) = o.ball.filter(|&b| b as usize >= num_balls) {
                return Err(Error::invalid("faults.occlusions", format!("occlusion {i}: ball {b} out of range (the lab has {num_balls})")));
            }
        }
        if let Some(&l) = self.dead_leds.iter().find(|&&l| l as usize >= num_leds) {
            return Err(Error::invalid("faults.dead_leds", format!("LED {l} out of range (the ceiling has {num_leds})")));
        }
        for (i, s) in self.panel_shifts.iter().enumerate() {
            if !(s.at_s.is_finite() && s.offset_m.iter().all(|v| v.is_finite())) {
                return Err(Error::invalid("faults.panel_shifts", format!("shift {i}: time and offset must be finite")));
            }
            if s.panel as usize >= num_panels {
                return Err(Error::invalid("faults.panel_shifts", format!("shift {i}: panel {} out of range (the ceiling has {num_panels})", s.panel)));
            }
            if i > 0 && s.at_s < self.panel_shifts[i - 1].at_s {
                return Err(Error::invalid("faults.panel_shifts", format!("shift {i}: not in time order ({} after {})", s.at_s, self.panel_shifts[i - 1].at_s)));
            }
        }
        if !(0.0..=1.0).contains(&self.wild_fraction) {
            return Err(Error::invalid("faults.wild_fraction", format!("must be in [0, 1], got {}", self.wild_fraction)));
        }
        Ok(())
    }
}

/// The lab's running state of its faults: lookup tables built once, the next panel shift, the
/// faults' generator.
#[derive(Debug, Clone)]
pub(super) struct FaultState {
    pub(super) faults: Faults,
    dead: Vec<bool>,
    masks: Vec<u8>,
    pub(super) next_shift: usize,
    pub(super) rng: ChaCha8Rng,
}

impl FaultState {
    pub(super) fn new(faults: Faults, num_leds: usize) -> FaultState {
        let mut dead = vec![false; if faults.dead_leds.is_empty() { 0 } else { num_leds }];
        for &l in &faults.dead_leds {
            dead[l as usize] = true;
        }
        let masks = faults.occlusions.iter().map(Occlusion::mask).collect();
        let rng = ChaCha8Rng::seed_from_u64(faults.seed);
        FaultState { faults, dead, masks, next_shift: 0, rng }
    }

    /// Whether LED `led` is dead.
    #[inline]
    pub(super) fn is_dead(&self, led: u32) -> bool {
        self.dead.get(led as usize).copied().unwrap_or(false)
    }

    /// The lenses of `ball` blocked at lab time `t_s`, as a bit mask.
    #[inline]
    pub(super) fn blocked_lenses(&self, ball: u8, t_s: f64) -> u8 {
        let mut m = 0;
        for (o, &mask) in self.faults.occlusions.iter().zip(&self.masks) {
            if o.from_s <= t_s && t_s < o.to_s && o.ball.is_none_or(|b| b == ball) {
                m |= mask;
            }
        }
        m
    }

    /// Whether this reading is wild (drawn only for readings with light).
    #[inline]
    pub(super) fn draw_wild(&mut self) -> Option<[f64; 2]> {
        if self.faults.wild_fraction > 0.0 && self.rng.gen::<f64>() < self.faults.wild_fraction {
            Some([self.rng.gen_range(-0.5..0.5), self.rng.gen_range(-0.5..0.5)])
        } else {
            None
        }
    }
}
