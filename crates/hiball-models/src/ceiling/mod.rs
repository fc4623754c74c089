//! The LED Ceiling (paper §4.2).
//!
//! CONTRACT (fixed; other modules use these names): [`LedId`]. Everything else in this module is
//! owned by the `ceiling` work.
//!
//! A [`Ceiling`] is the set of infrared LEDs the HiBall sights, as the paper's lab builds it:
//! 61 cm square panels that fit a standard false-ceiling grid, each carrying four transverse
//! strips of eight LEDs (periods 7.6 cm along a strip and 15.2 cm between strips), daisy-chained
//! on the four ceiling ports of the CIB (§4.2, §4.3). 3rdTech's simpler LED strips (§7) are a
//! second kind of element. The ceiling is described by a layout file ([`layout`] documents the
//! TOML format); the UNC lab is built in ([`Ceiling::unc_default`]).
//!
//! What lives here:
//! - [`Led`]: one LED's design position, emission normal (down, `-z`), address and panel.
//! - [`LedAddress`] and the daisy-chain rule ([`chain`]): a command enters the first panel of a
//!   port; a panel executes it when its panel-select code is zero, otherwise decrements the code
//!   and passes it on (§4.2).
//! - [`PulseGuard`] ([`guard`]): the software protection of the LED pulse limits — at most 2 A,
//!   at most 200 µs on, at least 1:50 on:off, one LED at a time per port (§4.2, §4.3).
//! - The spatial index ([`Ceiling::leds_in_box`]): the candidate LEDs in an axis-aligned box on
//!   the ceiling plane (§5.3), in time independent of the ceiling's size.
//! - The emitter model of the Siemens SFH 487 P ([`emitter`]).
//!
//! ## LED numbering (the order of [`LedId`])
//! LED ids are dense, `0..ceiling.len()`. They are assigned panel by panel, in the order the
//! panels are built: layout elements in file order, and within an element in its daisy-chain
//! order (see [`layout::ChainOrder`]). Within a panel, LED `k` of the panel has id
//! `panel.first_led + k`, where `k = 8·strip + position` (strip `0..4` across the panel,
//! position `0..8` along the strip, both counted in the +x/+y direction). For a strip element,
//! `k` counts LEDs along the strip within its controller segment. So for a layout of panels only,
//! `id = 32·panel_index + k`.
//!
//! # Example
//! ```
//! use hiball_models::ceiling::{Ceiling, LedId};
//! let ceiling = Ceiling::unc_default();
//! assert_eq!(ceiling.len(), 3008);
//! let led = ceiling.led(LedId(100));
//! assert_eq!(ceiling.led_at(led.address).unwrap(), LedId(100));
//! let mut candidates = Vec::new();
//! ceiling.leds_in_box([1.0, 1.0], [1.3, 1.3], &mut candidates);
//! assert!(!candidates.is_empty());
//! ```

use nalgebra::{Point3, Unit, Vector3};

pub mod chain;
pub mod emitter;
pub mod guard;
mod index;
pub mod layout;
#[cfg(test)]
mod tests;

pub use chain::{ChainStep, LedAddress, PanelChain, NUM_PORTS};
pub use emitter::{radiant_intensity_w_per_sr, EmitterModel};
pub use guard::{PulseGuard, PulseLimits};
pub use layout::{Axis, ChainOrder};

use crate::{Error, Result};
use index::GridIndex;

/// Index of an LED in a [`Ceiling`]'s LED list (dense, `0..ceiling.len()`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
pub struct LedId(pub u32);

/// Side of one ceiling panel, metres: "61 cm square panels to fit a standard false-ceiling grid"
/// (§4.2). Also the default cell of a `panel_grid`.
pub const PANEL_SIZE_M: f64 = 0.61;
/// Strips per panel: "four identical transverse-mounted strips" (§4.2).
pub const STRIPS_PER_PANEL: usize = 4;
/// LEDs per strip: "Each strip is populated with eight LEDs" (§4.2).
pub const LEDS_PER_STRIP: usize = 8;
/// LEDs per panel, 4 × 8 = 32 (§4.2). Also the width of a controller's LED-select field, so
/// [`LedAddress::led`] is `0..32` for strip controllers too.
pub const LEDS_PER_PANEL: usize = STRIPS_PER_PANEL * LEDS_PER_STRIP;
/// LED period along a strip, metres: 7.6 cm (§4.2). 8 × 7.6 cm = 60.8 cm, so the pattern
/// repeats across panel joins with a 2 mm step (the 61 cm cell holds 60.8 cm of pattern).
pub const LED_PERIOD_ALONG_STRIP_M: f64 = 0.076;
/// Period between strips, metres: 15.2 cm (§4.2). 4 × 15.2 cm = 60.8 cm, as above.
pub const STRIP_PERIOD_M: f64 = 0.152;
/// Two LEDs closer than this (centre to centre, metres) overlap: the SFH 487 P's T1 package is
/// 2.9–3.1 mm in diameter (datasheet dimension drawing), so two real LEDs cannot be closer.
pub const MIN_LED_SEPARATION_M: f64 = 0.003;

/// One LED of the ceiling.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Led {
    /// Its id (its index in [`Ceiling::leds`]).
    pub id: LedId,
    /// Design position in the world frame, metres (the "initial estimates of the LED positions",
    /// §4.2; the true positions differ by installation error, which the simulator adds).
    pub position_m: Point3<f64>,
    /// Unit emission axis in the world frame; `-z` (pointing down) for ceiling panels.
    pub normal: Unit<Vector3<f64>>,
    /// Its hardware address: ceiling port, panel-select code, LED on the panel (§4.2).
    pub address: LedAddress,
    /// Index of its panel (or strip controller) in [`Ceiling::panels`].
    pub panel: u32,
}

impl Led {
    /// Angle between this LED's emission axis and the direction from the LED to `point_m`,
    /// radians in `[0, π]` (the emission angle used by [`EmitterModel`]). `NaN` when `point_m`
    /// is the LED's own position.
    pub fn emission_angle_rad(&self, point_m: &Point3<f64>) -> f64 {
        let d = point_m - self.position_m;
        let n = d.norm();
        (self.normal.dot(&d) / n).clamp(-1.0, 1.0).acos()
    }
}

/// What a daisy-chained controller is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PanelKind {
    /// A 61 cm panel of 4 strips × 8 LEDs (§4.2); its strips run along `strips_along`.
    Panel {
        /// World axis the panel's strips run along.
        strips_along: Axis,
    },
    /// One controller's share (up to 32 LEDs) of a 3rdTech-style LED strip (§7).
    StripSegment {
        /// Index of the strip among the layout's strip elements (file order).
        strip: u32,
        /// Which segment of that strip, from its start.
        segment: u32,
    },
}

/// One controller on a daisy chain: a ceiling panel, or a segment of an LED strip.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Panel {
    /// Its index in [`Ceiling::panels`].
    pub index: u32,
    /// Panel or strip segment.
    pub kind: PanelKind,
    /// Ceiling port (`0..4`) whose chain it is on (§4.3).
    pub port: u8,
    /// Its position on that chain, counted from the CIB: the panel-select code that reaches it.
    pub code: u16,
    /// Centre of its LEDs (the panel's centre), world frame, metres.
    pub centre_m: Point3<f64>,
    /// Id of its LED 0; its LEDs are `first_led .. first_led + led_count`.
    pub first_led: LedId,
    /// Number of LEDs it drives (32 for a panel, `1..=32` for a strip segment).
    pub led_count: u8,
    /// Index of the layout element that placed it (elements in file order).
    pub element: u32,
    /// 1-based line of that element in the layout file; 0 for programmatically built ceilings.
    pub line: usize,
}

impl Panel {
    /// What this controller does with a command carrying `panel_code` (§4.2): execute it when the
    /// code is zero, else decrement it and pass it on.
    pub fn receive(&self, panel_code: u16) -> ChainStep {
        if panel_code == 0 {
            ChainStep::Execute
        } else {
            ChainStep::PassOn(panel_code - 1)
        }
    }

    /// Decode the LED-select field of an executed command: the LED it energises, or an error if
    /// this controller has no LED `led`.
    pub fn decode(&self, led: u8) -> Result<LedId> {
        if led < self.led_count {
            Ok(LedId(self.first_led.0 + u32::from(led)))
        } else {
            Err(Error::invalid(
                "LED address",
                format!(
                    "port {} panel-select code {} reaches a controller with {} LEDs; it has no LED {}",
                    self.port, self.code, self.led_count, led
                ),
            ))
        }
    }
}

/// The LED Ceiling: its LEDs, panels, daisy chains and spatial index (§4.2).
///
/// Immutable once built; cheap to share (`&Ceiling` is `Send + Sync`).
#[derive(Debug, Clone)]
pub struct Ceiling {
    name: String,
    source: String,
    height_m: f64,
    leds: Vec<Led>,
    panels: Vec<Panel>,
    chains: [PanelChain; NUM_PORTS],
    bounds_xy: ([f64; 2], [f64; 2]),
    index: GridIndex,
}

/// The built-in UNC lab layout (compiled in, so the product needs no file at run time).
const UNC_LAB_TOML: &str = include_str!("../../data/unc_lab.toml");

impl Ceiling {
    /// Parse a layout from TOML text (format: [`layout`]). `source_name` names the text in
    /// errors (a file name, or something like `"<string>"`).
    ///
    /// Errors: [`Error::Parse`] naming `source_name`, the 1-based line and what is wrong
    /// (unknown key, wrong type, negative size, port out of range, NaN, overlapping LEDs, ...).
    pub fn from_toml_str(src: &str, source_name: &str) -> Result<Ceiling> {
        let layout = layout::Layout::parse(src, source_name)?;
        layout.build()
    }

    /// Read and parse a layout file (format: [`layout`]).
    pub fn from_file(path: impl AsRef<std::path::Path>) -> Result<Ceiling> {
        let path = path.as_ref();
        let src = crate::files::read_checked_text(path, "layout", crate::files::MAX_CONFIG_BYTES)?;
        Self::from_toml_str(&src, &path.display().to_string())
    }

    /// The UNC lab (§4.2): an L-shaped ceiling of 94 panels (3,008 LEDs) covering
    /// 5.49 m × 8.54 m minus a 2.44 m × 4.88 m storage-room corner, at a height of 2.95 m.
    /// See `crates/hiball-models/data/unc_lab.toml` for the reasoning behind each figure.
    pub fn unc_default() -> Ceiling {
        // The embedded file is checked by the test suite; failing here is a build defect, not
        // an input error.
        Self::from_toml_str(UNC_LAB_TOML, "unc_lab.toml (built in)")
            .expect("the built-in UNC lab layout is valid")
    }

    /// A plain rectangle of `columns × rows` panels with its min corner at the world origin,
    /// ports interleaved, serpentine row chains.
    pub fn rectangle(columns: u32, rows: u32, height_m: f64) -> Result<Ceiling> {
        layout::Layout::rectangle(columns, rows, height_m)?.build()
    }

    /// A square-ish rectangle of panels holding at least `n_leds_approx` LEDs (rounded up to
    /// whole panels and a whole grid), for benchmarks and scale tests.
    pub fn synthetic_grid(n_leds_approx: usize, height_m: f64) -> Result<Ceiling> {
        let panels = n_leds_approx.div_ceil(LEDS_PER_PANEL).max(1);
        let columns = (panels as f64).sqrt().ceil() as usize;
        let rows = panels.div_ceil(columns);
        let to_u32 = |v: usize| {
            u32::try_from(v).map_err(|_| {
                Error::invalid("n_leds_approx", format!("{n_leds_approx} LEDs is too many"))
            })
        };
        Self::rectangle(to_u32(columns)?, to_u32(rows)?, height_m)
    }

    /// Assemble a ceiling from built parts (used by [`layout`]); builds the spatial index.
    pub(crate) fn assemble(
        name: String,
        source: String,
        height_m: f64,
        leds: Vec<Led>,
        panels: Vec<Panel>,
        chains: [PanelChain; NUM_PORTS],
    ) -> Ceiling {
        let index = GridIndex::build(&leds);
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for led in &leds {
            for a in 0..2 {
                lo[a] = lo[a].min(led.position_m[a]);
                hi[a] = hi[a].max(led.position_m[a]);
            }
        }
        if leds.is_empty() {
            lo = [0.0; 2];
            hi = [0.0; 2];
        }
        Ceiling {
            name,
            source,
            height_m,
            leds,
            panels,
            chains,
            bounds_xy: (lo, hi),
            index,
        }
    }

    /// The layout's name (its `name` key, or the source name).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Where the layout came from (file name, or a description of the built-in source).
    pub fn source(&self) -> &str {
        &self.source
    }

    /// All LEDs, indexed by [`LedId`].
    pub fn leds(&self) -> &[Led] {
        &self.leds
    }

    /// Number of LEDs.
    pub fn len(&self) -> usize {
        self.leds.len()
    }

    /// Whether the ceiling has no LEDs (a layout must have at least one, so never for a parsed
    /// layout).
    pub fn is_empty(&self) -> bool {
        self.leds.is_empty()
    }

    /// The LED with id `id`.
    ///
    /// # Panics
    /// If `id` is not `< self.len()`; use [`Ceiling::get`] for ids from outside.
    pub fn led(&self, id: LedId) -> &Led {
        &self.leds[id.0 as usize]
    }

    /// The LED with id `id`, or `None` when out of range.
    pub fn get(&self, id: LedId) -> Option<&Led> {
        self.leds.get(id.0 as usize)
    }

    /// Check that `id` names an LED of this ceiling.
    pub fn check_id(&self, id: LedId) -> Result<&Led> {
        self.get(id).ok_or_else(|| {
            Error::invalid(
                "LED id",
                format!(
                    "{} is not an LED of this ceiling (it has {})",
                    id.0,
                    self.len()
                ),
            )
        })
    }

    /// The ceiling plane's height above the floor, metres: the LEDs of panels hang in the plane
    /// `z = height_m`, pointing down.
    pub fn height_m(&self) -> f64 {
        self.height_m
    }

    /// All panels and strip controllers, by index.
    pub fn panels(&self) -> &[Panel] {
        &self.panels
    }

    /// The daisy chain of ceiling port `port` (`0..4`).
    ///
    /// # Panics
    /// If `port >= 4`.
    pub fn chain(&self, port: u8) -> &PanelChain {
        &self.chains[port as usize]
    }

    /// Extent of the LED positions in x and y: `([min_x, min_y], [max_x, max_y])`, metres.
    pub fn bounds_xy(&self) -> ([f64; 2], [f64; 2]) {
        self.bounds_xy
    }

    /// The ceiling port LED `id` is on.
    ///
    /// # Panics
    /// If `id` is out of range.
    pub fn port_of(&self, id: LedId) -> u8 {
        self.led(id).address.port
    }

    /// The hardware address of LED `id` (§4.2).
    ///
    /// # Panics
    /// If `id` is out of range.
    pub fn address_of(&self, id: LedId) -> LedAddress {
        self.led(id).address
    }

    /// The LED a command with address `address` energises, found the way the hardware finds it:
    /// the command enters the first panel on `address.port` and is passed down that port's
    /// daisy chain until its panel-select code reaches zero (§4.2; [`PanelChain::execute`]).
    ///
    /// Errors: [`Error::Invalid`] if the port is not `0..4`, the code runs past the end of the
    /// chain, or the reached controller has no such LED.
    pub fn led_at(&self, address: LedAddress) -> Result<LedId> {
        let chain = self.chains.get(address.port as usize).ok_or_else(|| {
            Error::invalid(
                "LED address",
                format!(
                    "port {} does not exist (ports are 0..{NUM_PORTS})",
                    address.port
                ),
            )
        })?;
        chain.execute(&self.panels, address.panel_code, address.led)
    }

    /// The LEDs whose (x, y) lie in the closed axis-aligned box `[min_xy, max_xy]` on the ceiling
    /// plane, metres (the candidate LEDs of a view's footprint, §5.3). The index is 2-D: an LED's
    /// z does not matter. `out` is cleared, then filled in the index's (deterministic) order.
    ///
    /// Cost: proportional to the grid cells the box covers plus the LEDs in them — independent
    /// of the ceiling's size — and allocation-free once `out` has capacity. A box with a NaN
    /// bound or `min > max` on an axis is empty.
    pub fn leds_in_box(&self, min_xy: [f64; 2], max_xy: [f64; 2], out: &mut Vec<LedId>) {
        out.clear();
        self.index
            .for_each_in_box(min_xy, max_xy, |id| out.push(id));
    }

    /// Like [`Ceiling::leds_in_box`], but calls `f` for each LED in the box instead of filling a
    /// `Vec`.
    pub fn for_each_led_in_box(&self, min_xy: [f64; 2], max_xy: [f64; 2], f: impl FnMut(LedId)) {
        self.index.for_each_in_box(min_xy, max_xy, f);
    }

    /// The index's grid cell side, metres (chosen at build time so a cell holds about four
    /// LEDs on average; reported for diagnostics).
    pub fn index_cell_m(&self) -> f64 {
        self.index.cell_m()
    }
}
