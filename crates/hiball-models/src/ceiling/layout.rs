//! The ceiling layout file (TOML) and how a [`Ceiling`] is built from it (paper §4.2, §4.3, §7).
//!
//! A layout places *elements* in world coordinates (metres; world x east, y north, z up). Panel
//! LEDs hang in the ceiling plane `z = height_m` and point down (`-z`). A commented example with
//! every key is `crates/hiball-models/data/example_layout.toml`; the built-in UNC lab is
//! `data/unc_lab.toml`.
//!
//! ```toml
//! version = 1              # optional; the format version (only 1 exists)
//! name = "my lab"          # optional; defaults to the file name
//! height_m = 2.95          # required; ceiling plane height above the floor, m (> 0)
//!
//! [[panel_grid]]           # a rectangle of 61 cm panels, one per cell
//! origin_m = [0.0, 0.0]    # world (x, y) of the min corner of cell (column 0, row 0), m
//! columns = 9              # cells along +x (>= 1)
//! rows = 14                # cells along +y (>= 1)
//! cell_m = 0.61            # optional; cell pitch, m (>= 0.61, the panel size; default 0.61)
//! omit = [[0, 13]]         # optional; [column, row] cells left empty
//! omit_blocks = [{ column = 5, row = 6, columns = 4, rows = 8 }]  # optional; empty rectangles
//! port = 0                 # optional; put every panel of this element on this port (0..4)
//! chain = "serpentine_rows"  # optional; daisy-chain order (see below)
//! strips_along = "x"       # optional; world axis each panel's 4 strips run along ("x"/"y")
//!
//! [[checkerboard]]         # panels on alternate cells: all panel_grid keys, plus
//! phase = 0                # optional; panels where (column + row) % 2 == phase (0 or 1)
//!
//! [[panel]]                # one panel
//! centre_m = [1.0, 2.0]    # world (x, y) of its centre, m
//! port = 1                 # optional
//! strips_along = "y"       # optional
//!
//! [[strip]]                # a 3rdTech-style LED strip (§7)
//! start_m = [0.0, 9.0]     # first LED: [x, y] (at z = height_m) or [x, y, z], m
//! direction = [1.0, 0.0]   # along the strip: [dx, dy] or [dx, dy, dz] (normalised; not zero)
//! count = 60               # LEDs on the strip (>= 1)
//! spacing_m = 0.1          # LED period along the strip, m (> 0)
//! normal = [0.0, 0.0, -1.0]  # optional; emission axis (normalised; default straight down)
//! port = 2                 # optional; default: successive controllers round-robin over ports
//! leds_per_controller = 32 # optional; LEDs per strip controller, 1..=32 (default 32)
//! ```
//!
//! **Panels.** Each panel is 4 strips × 8 LEDs with periods 7.6 cm along a strip and 15.2 cm
//! between strips (§4.2), centred in its 61 cm cell: the pattern spans 7 × 7.6 = 53.2 cm by
//! 3 × 15.2 = 45.6 cm, and because 8 × 7.6 = 4 × 15.2 = 60.8 cm the lattice continues across
//! panel joins with a 2 mm step. LED `k = 8·strip + i` of a panel sits at
//! `centre + ((i − 3.5)·7.6 cm, (strip − 1.5)·15.2 cm)` when its strips run along x (swap the
//! two offsets for `strips_along = "y"`).
//!
//! **Strips.** LED `j` of a strip sits at `start + j·spacing·direction`. A strip is driven by
//! controllers of `leds_per_controller` LEDs each; every controller is one stop on a daisy
//! chain, exactly like a panel.
//!
//! **Ports and daisy chains (§4.2, §4.3).** Each panel (or strip controller) is on one of the
//! four ceiling ports. Without `port`, grid panels are interleaved so that neighbouring cells —
//! side by side or diagonal — are on different ports: `port = (column mod 2) + 2·(row mod 2)`.
//! On a checkerboard, whose nearest panels are diagonal, the same rule is applied to the rotated
//! lattice `u = (column + row − phase)/2`, `v = (column − row − phase)/2`, so diagonal neighbours
//! and panels two cells apart all differ. A single `panel` uses the grid rule on the 61 cm
//! world grid anchored at the origin (`column = floor(x / 0.61)`, ...); strip controllers take
//! ports round-robin in file order. Each port's chain is built by appending, element by element
//! in file order, that element's panels in its `chain` order: `"rows"` (row 0 from column 0
//! upwards, then row 1, ...), `"serpentine_rows"` (default; alternate rows run backwards, as a
//! cable would snake), `"columns"`, `"serpentine_columns"`. A panel's position on its port's
//! chain is its panel-select code. LED ids follow the same order (see [`super`]).
//!
//! **Errors.** Any problem is an [`Error::Parse`] naming the file, the 1-based line and what is
//! wrong: TOML syntax, unknown or duplicate keys, wrong types, missing keys, NaN or infinite
//! numbers, non-positive sizes, ports outside `0..4`, omitted cells outside the grid, a daisy
//! chain longer than the 65,536 codes a port can address, or two LEDs closer than 3 mm
//! ([`super::MIN_LED_SEPARATION_M`]; the line is that of the later of the two elements).

use nalgebra::{Point3, Unit, Vector3};
use serde::Deserialize;
use toml::Spanned;

use super::{
    Ceiling, Led, LedAddress, LedId, Panel, PanelChain, PanelKind, LEDS_PER_PANEL, LEDS_PER_STRIP,
    LED_PERIOD_ALONG_STRIP_M, MIN_LED_SEPARATION_M, NUM_PORTS, PANEL_SIZE_M, STRIPS_PER_PANEL,
    STRIP_PERIOD_M,
};
use crate::{Error, Result};

/// A world axis in the ceiling plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Axis {
    /// World x.
    X,
    /// World y.
    Y,
}

/// The order in which a grid element's panels join their ports' daisy chains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ChainOrder {
    /// Row by row (row 0 first), each row from column 0 upwards.
    Rows,
    /// Row by row, alternate rows backwards (a snaking cable). The default.
    SerpentineRows,
    /// Column by column (column 0 first), each from row 0 upwards.
    Columns,
    /// Column by column, alternate columns backwards.
    SerpentineColumns,
}

impl ChainOrder {
    const NAMES: &'static str =
        "\"rows\", \"serpentine_rows\", \"columns\", \"serpentine_columns\"";

    fn parse(s: &str) -> Option<ChainOrder> {
        Some(match s {
            "rows" => ChainOrder::Rows,
            "serpentine_rows" => ChainOrder::SerpentineRows,
            "columns" => ChainOrder::Columns,
            "serpentine_columns" => ChainOrder::SerpentineColumns,
            _ => return None,
        })
    }

    /// The cells `(column, row)` of a `columns × rows` grid in this order.
    fn cells(self, columns: u32, rows: u32) -> impl Iterator<Item = (u32, u32)> {
        let (outer, inner) = match self {
            ChainOrder::Rows | ChainOrder::SerpentineRows => (rows, columns),
            ChainOrder::Columns | ChainOrder::SerpentineColumns => (columns, rows),
        };
        let serpentine = matches!(
            self,
            ChainOrder::SerpentineRows | ChainOrder::SerpentineColumns
        );
        let by_rows = matches!(self, ChainOrder::Rows | ChainOrder::SerpentineRows);
        (0..outer).flat_map(move |o| {
            (0..inner).map(move |i| {
                let i = if serpentine && o % 2 == 1 {
                    inner - 1 - i
                } else {
                    i
                };
                if by_rows {
                    (i, o)
                } else {
                    (o, i)
                }
            })
        })
    }
}

// ---------------------------------------------------------------------------------------------
// The file as serde sees it. Every value is `Spanned` so errors can name its line.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLayout {
    version: Option<Spanned<i64>>,
    name: Option<Spanned<String>>,
    height_m: Spanned<f64>,
    #[serde(default)]
    panel_grid: Vec<Spanned<RawGrid>>,
    #[serde(default)]
    checkerboard: Vec<Spanned<RawGrid>>,
    #[serde(default)]
    panel: Vec<Spanned<RawPanel>>,
    #[serde(default)]
    strip: Vec<Spanned<RawStrip>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGrid {
    origin_m: Spanned<Vec<f64>>,
    columns: Spanned<i64>,
    rows: Spanned<i64>,
    cell_m: Option<Spanned<f64>>,
    omit: Option<Vec<Spanned<Vec<i64>>>>,
    omit_blocks: Option<Vec<Spanned<RawBlock>>>,
    port: Option<Spanned<i64>>,
    chain: Option<Spanned<String>>,
    strips_along: Option<Spanned<String>>,
    /// Only for `[[checkerboard]]`.
    phase: Option<Spanned<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBlock {
    column: Spanned<i64>,
    row: Spanned<i64>,
    columns: Spanned<i64>,
    rows: Spanned<i64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPanel {
    centre_m: Spanned<Vec<f64>>,
    port: Option<Spanned<i64>>,
    strips_along: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStrip {
    start_m: Spanned<Vec<f64>>,
    direction: Spanned<Vec<f64>>,
    count: Spanned<i64>,
    spacing_m: Spanned<f64>,
    normal: Option<Spanned<Vec<f64>>>,
    port: Option<Spanned<i64>>,
    leds_per_controller: Option<Spanned<i64>>,
}

// ---------------------------------------------------------------------------------------------
// The validated layout.

#[derive(Debug, Clone)]
struct Grid {
    origin: [f64; 2],
    columns: u32,
    rows: u32,
    cell_m: f64,
    /// `present[row·columns + column]`: a panel sits in that cell.
    present: Vec<bool>,
    port: Option<u8>,
    chain: ChainOrder,
    strips_along: Axis,
    /// `Some(phase)` for a checkerboard (changes the default port interleave).
    checker_phase: Option<u32>,
}

#[derive(Debug, Clone)]
enum Body {
    Grid(Grid),
    Panel {
        centre: [f64; 2],
        port: Option<u8>,
        strips_along: Axis,
    },
    Strip {
        start: [f64; 3],
        direction: Unit<Vector3<f64>>,
        count: u32,
        spacing_m: f64,
        normal: Unit<Vector3<f64>>,
        port: Option<u8>,
        per_controller: u8,
    },
}

#[derive(Debug, Clone)]
struct Element {
    /// `[[panel_grid]]`, `[[checkerboard]]`, ...: how errors name it.
    what: &'static str,
    /// 1-based line of its table header; 0 when built programmatically.
    line: usize,
    body: Body,
}

/// A validated layout, ready to [`Layout::build`] into a [`Ceiling`].
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    name: String,
    source: String,
    height_m: f64,
    elements: Vec<Element>,
}

/// Largest grid (cells) accepted from a file: every cell a panel on the four ports' chains of
/// 65,536 codes each; anything larger cannot be addressed.
const MAX_CELLS: i64 = (NUM_PORTS as i64) * 65_536;
/// Largest strip (LEDs) accepted, for the same reason.
const MAX_STRIP_LEDS: i64 = MAX_CELLS * LEDS_PER_PANEL as i64;

/// Source text + name, to turn byte spans into "file:line: message" errors.
struct Ctx<'a> {
    src: &'a str,
    file: &'a str,
}

impl Ctx<'_> {
    fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.src.len());
        // Byte offsets from toml always fall on char boundaries; count newlines before it.
        self.src.as_bytes()[..end]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1
    }

    fn err(&self, span: std::ops::Range<usize>, msg: impl Into<String>) -> Error {
        Error::parse(self.file, self.line_of(span.start), msg)
    }

    fn finite(&self, what: &str, key: &str, v: &Spanned<f64>) -> Result<f64> {
        let x = *v.get_ref();
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                format!("{what}: `{key}` must be a finite number, got {x}"),
            ))
        }
    }

    fn positive(&self, what: &str, key: &str, v: &Spanned<f64>) -> Result<f64> {
        let x = self.finite(what, key, v)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(v.span(), format!("{what}: `{key}` must be > 0, got {x}")))
        }
    }

    fn int_in(&self, what: &str, key: &str, v: &Spanned<i64>, lo: i64, hi: i64) -> Result<i64> {
        let x = *v.get_ref();
        if (lo..=hi).contains(&x) {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                format!("{what}: `{key}` must be in {lo}..={hi}, got {x}"),
            ))
        }
    }

    fn port(&self, what: &str, v: &Option<Spanned<i64>>) -> Result<Option<u8>> {
        match v {
            None => Ok(None),
            Some(p) => {
                let x = *p.get_ref();
                if (0..NUM_PORTS as i64).contains(&x) {
                    Ok(Some(x as u8))
                } else {
                    Err(self.err(
                        p.span(),
                        format!("{what}: `port` {x} is out of range; the CIB has ceiling ports 0..{NUM_PORTS} (0 to 3)"),
                    ))
                }
            }
        }
    }

    fn vector(
        &self,
        what: &str,
        key: &str,
        v: &Spanned<Vec<f64>>,
        lens: &[usize],
    ) -> Result<Vec<f64>> {
        let xs = v.get_ref();
        if !lens.contains(&xs.len()) {
            let want = lens
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(" or ");
            return Err(self.err(
                v.span(),
                format!("{what}: `{key}` must have {want} numbers, got {}", xs.len()),
            ));
        }
        if let Some(bad) = xs.iter().find(|x| !x.is_finite()) {
            return Err(self.err(
                v.span(),
                format!("{what}: `{key}` must hold finite numbers, got {bad}"),
            ));
        }
        Ok(xs.clone())
    }

    fn axis(&self, what: &str, v: &Option<Spanned<String>>) -> Result<Axis> {
        match v {
            None => Ok(Axis::X),
            Some(s) => match s.get_ref().as_str() {
                "x" => Ok(Axis::X),
                "y" => Ok(Axis::Y),
                other => Err(self.err(
                    s.span(),
                    format!("{what}: `strips_along` must be \"x\" or \"y\", got {other:?}"),
                )),
            },
        }
    }

    fn unit(&self, what: &str, key: &str, v: &Spanned<Vec<f64>>) -> Result<Unit<Vector3<f64>>> {
        let xs = self.vector(what, key, v, &[2, 3])?;
        let vec = Vector3::new(xs[0], xs[1], xs.get(2).copied().unwrap_or(0.0));
        let n = vec.norm();
        if !n.is_finite() || n <= 1e-12 {
            return Err(self.err(
                v.span(),
                format!("{what}: `{key}` must be a non-zero direction"),
            ));
        }
        Ok(Unit::new_unchecked(vec / n))
    }
}

impl Layout {
    /// Parse and validate TOML text. Errors name `source_name` and the line.
    pub(crate) fn parse(src: &str, source_name: &str) -> Result<Layout> {
        let ctx = Ctx {
            src,
            file: source_name,
        };
        let raw: RawLayout = toml::from_str(src).map_err(|e| {
            let line = e.span().map(|s| ctx.line_of(s.start)).unwrap_or(0);
            Error::parse(source_name, line, e.message().to_string())
        })?;

        if let Some(v) = &raw.version {
            ctx.int_in("layout", "version", v, 1, 1)?;
        }
        let height_m = ctx.positive("layout", "height_m", &raw.height_m)?;
        let name = match &raw.name {
            Some(n) => n.get_ref().clone(),
            None => std::path::Path::new(source_name)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| source_name.to_string()),
        };

        // Elements in file order (their headers' byte offsets), whatever their kind.
        let mut tagged: Vec<(usize, Element)> = Vec::new();
        for g in &raw.panel_grid {
            tagged.push((g.span().start, ctx.grid(g, false)?));
        }
        for g in &raw.checkerboard {
            tagged.push((g.span().start, ctx.grid(g, true)?));
        }
        for p in &raw.panel {
            tagged.push((p.span().start, ctx.panel(p)?));
        }
        for s in &raw.strip {
            tagged.push((s.span().start, ctx.strip(s, height_m)?));
        }
        tagged.sort_by_key(|(offset, _)| *offset);
        let elements: Vec<Element> = tagged.into_iter().map(|(_, e)| e).collect();
        if elements.is_empty() {
            return Err(Error::parse(
                source_name,
                ctx.line_of(raw.height_m.span().start),
                "the layout has no elements: add at least one [[panel_grid]], [[checkerboard]], [[panel]] or [[strip]]",
            ));
        }
        Ok(Layout {
            name,
            source: source_name.to_string(),
            height_m,
            elements,
        })
    }

    /// A plain `columns × rows` rectangle of panels at the origin (see [`Ceiling::rectangle`]).
    pub(crate) fn rectangle(columns: u32, rows: u32, height_m: f64) -> Result<Layout> {
        if !(height_m.is_finite() && height_m > 0.0) {
            return Err(Error::invalid(
                "height_m",
                format!("must be finite and > 0, got {height_m}"),
            ));
        }
        if columns == 0 || rows == 0 || i64::from(columns) * i64::from(rows) > MAX_CELLS {
            return Err(Error::invalid(
                "rectangle",
                format!(
                    "{columns} × {rows} panels: need at least 1 × 1 and at most {MAX_CELLS} panels"
                ),
            ));
        }
        let grid = Grid {
            origin: [0.0, 0.0],
            columns,
            rows,
            cell_m: PANEL_SIZE_M,
            present: vec![true; columns as usize * rows as usize],
            port: None,
            chain: ChainOrder::SerpentineRows,
            strips_along: Axis::X,
            checker_phase: None,
        };
        Ok(Layout {
            name: format!("rectangle {columns}x{rows}"),
            source: "<built-in rectangle>".to_string(),
            height_m,
            elements: vec![Element {
                what: "rectangle",
                line: 0,
                body: Body::Grid(grid),
            }],
        })
    }

    /// Place every LED, assign ports and chain positions, build the index and check that no two
    /// LEDs overlap.
    pub(crate) fn build(self) -> Result<Ceiling> {
        let mut b = Builder {
            source: &self.source,
            height_m: self.height_m,
            leds: Vec::new(),
            panels: Vec::new(),
            chains: std::array::from_fn(|p| PanelChain::new(p as u8)),
            strips_seen: 0,
            next_strip_port: 0,
        };
        for (e, element) in self.elements.iter().enumerate() {
            b.element(e as u32, element)?;
        }
        if b.leds.is_empty() {
            return Err(Error::parse(
                &self.source,
                0,
                "the layout places no LEDs (every cell omitted?)",
            ));
        }
        let ceiling = Ceiling::assemble(
            self.name,
            self.source.clone(),
            self.height_m,
            b.leds,
            b.panels,
            b.chains,
        );
        check_overlaps(&ceiling, &self.elements)?;
        Ok(ceiling)
    }
}

impl Ctx<'_> {
    fn grid(&self, g: &Spanned<RawGrid>, checker: bool) -> Result<Element> {
        let what: &'static str = if checker {
            "[[checkerboard]]"
        } else {
            "[[panel_grid]]"
        };
        let line = self.line_of(g.span().start);
        let r = g.get_ref();
        let origin = self.vector(what, "origin_m", &r.origin_m, &[2])?;
        let columns = self.int_in(what, "columns", &r.columns, 1, MAX_CELLS)?;
        let rows = self.int_in(what, "rows", &r.rows, 1, MAX_CELLS)?;
        if columns * rows > MAX_CELLS {
            return Err(self.err(
                r.rows.span(),
                format!("{what}: {columns} × {rows} cells is more than the {MAX_CELLS} panels four ports can address"),
            ));
        }
        let cell_m = match &r.cell_m {
            None => PANEL_SIZE_M,
            Some(c) => {
                let v = self.finite(what, "cell_m", c)?;
                if v < PANEL_SIZE_M {
                    return Err(self.err(
                        c.span(),
                        format!("{what}: `cell_m` {v} m is smaller than a panel ({PANEL_SIZE_M} m); panels would collide"),
                    ));
                }
                v
            }
        };
        let (columns, rows) = (columns as u32, rows as u32);
        let mut present = vec![true; columns as usize * rows as usize];
        let mut checker_phase = None;
        match (&r.phase, checker) {
            (Some(p), false) => {
                return Err(self.err(
                    p.span(),
                    "[[panel_grid]]: unknown key `phase` (only [[checkerboard]] has it)",
                ));
            }
            (phase, true) => {
                let phase = match phase {
                    Some(p) => self.int_in(what, "phase", p, 0, 1)? as u32,
                    None => 0,
                };
                checker_phase = Some(phase);
                for row in 0..rows {
                    for col in 0..columns {
                        present[(row * columns + col) as usize] = (col + row) % 2 == phase;
                    }
                }
            }
            (None, false) => {}
        }
        for cell in r.omit.iter().flatten() {
            let c = cell.get_ref();
            if c.len() != 2 {
                return Err(self.err(
                    cell.span(),
                    format!(
                        "{what}: each `omit` entry is [column, row], got {} numbers",
                        c.len()
                    ),
                ));
            }
            let (col, row) = (c[0], c[1]);
            if !(0..i64::from(columns)).contains(&col) || !(0..i64::from(rows)).contains(&row) {
                return Err(self.err(
                    cell.span(),
                    format!("{what}: `omit` cell [{col}, {row}] is outside the {columns} × {rows} grid (columns 0..{columns}, rows 0..{rows})"),
                ));
            }
            present[(row as u32 * columns + col as u32) as usize] = false;
        }
        for block in r.omit_blocks.iter().flatten() {
            let k = block.get_ref();
            let c0 = self.int_in(
                what,
                "omit_blocks.column",
                &k.column,
                0,
                i64::from(columns) - 1,
            )?;
            let r0 = self.int_in(what, "omit_blocks.row", &k.row, 0, i64::from(rows) - 1)?;
            let nc = self.int_in(
                what,
                "omit_blocks.columns",
                &k.columns,
                1,
                i64::from(columns) - c0,
            )?;
            let nr = self.int_in(what, "omit_blocks.rows", &k.rows, 1, i64::from(rows) - r0)?;
            for row in r0..r0 + nr {
                for col in c0..c0 + nc {
                    present[(row as u32 * columns + col as u32) as usize] = false;
                }
            }
        }
        let chain = match &r.chain {
            None => ChainOrder::SerpentineRows,
            Some(s) => ChainOrder::parse(s.get_ref()).ok_or_else(|| {
                self.err(
                    s.span(),
                    format!(
                        "{what}: unknown `chain` order {:?}; expected one of {}",
                        s.get_ref(),
                        ChainOrder::NAMES
                    ),
                )
            })?,
        };
        Ok(Element {
            what,
            line,
            body: Body::Grid(Grid {
                origin: [origin[0], origin[1]],
                columns,
                rows,
                cell_m,
                present,
                port: self.port(what, &r.port)?,
                chain,
                strips_along: self.axis(what, &r.strips_along)?,
                checker_phase,
            }),
        })
    }

    fn panel(&self, p: &Spanned<RawPanel>) -> Result<Element> {
        let what = "[[panel]]";
        let r = p.get_ref();
        let c = self.vector(what, "centre_m", &r.centre_m, &[2])?;
        Ok(Element {
            what,
            line: self.line_of(p.span().start),
            body: Body::Panel {
                centre: [c[0], c[1]],
                port: self.port(what, &r.port)?,
                strips_along: self.axis(what, &r.strips_along)?,
            },
        })
    }

    fn strip(&self, s: &Spanned<RawStrip>, height_m: f64) -> Result<Element> {
        let what = "[[strip]]";
        let r = s.get_ref();
        let st = self.vector(what, "start_m", &r.start_m, &[2, 3])?;
        let start = [st[0], st[1], st.get(2).copied().unwrap_or(height_m)];
        let direction = self.unit(what, "direction", &r.direction)?;
        let count = self.int_in(what, "count", &r.count, 1, MAX_STRIP_LEDS)? as u32;
        let spacing_m = self.positive(what, "spacing_m", &r.spacing_m)?;
        let normal = match &r.normal {
            None => -Vector3::z_axis(),
            Some(n) => self.unit(what, "normal", n)?,
        };
        let per_controller = match &r.leds_per_controller {
            None => LEDS_PER_PANEL as u8,
            Some(v) => self.int_in(what, "leds_per_controller", v, 1, LEDS_PER_PANEL as i64)? as u8,
        };
        let end =
            Vector3::from(start) + direction.into_inner() * (spacing_m * f64::from(count - 1));
        if !end.iter().all(|x| x.is_finite()) {
            return Err(self.err(
                r.spacing_m.span(),
                format!("{what}: the strip's far end is not a finite position"),
            ));
        }
        Ok(Element {
            what,
            line: self.line_of(s.span().start),
            body: Body::Strip {
                start,
                direction,
                count,
                spacing_m,
                normal,
                port: self.port(what, &r.port)?,
                per_controller,
            },
        })
    }
}

/// Accumulates LEDs, panels and chains while elements are placed.
struct Builder<'a> {
    source: &'a str,
    height_m: f64,
    leds: Vec<Led>,
    panels: Vec<Panel>,
    chains: [PanelChain; NUM_PORTS],
    strips_seen: u32,
    next_strip_port: u8,
}

/// Default port of a grid cell: neighbours (including diagonal) differ.
fn interleaved_port(column: i64, row: i64) -> u8 {
    (column.rem_euclid(2) + 2 * row.rem_euclid(2)) as u8
}

impl Builder<'_> {
    fn element(&mut self, e: u32, element: &Element) -> Result<()> {
        match &element.body {
            Body::Grid(g) => {
                for (col, row) in g.chain.cells(g.columns, g.rows) {
                    if !g.present[(row * g.columns + col) as usize] {
                        continue;
                    }
                    let centre = [
                        g.origin[0] + (f64::from(col) + 0.5) * g.cell_m,
                        g.origin[1] + (f64::from(row) + 0.5) * g.cell_m,
                    ];
                    let (col, row) = (i64::from(col), i64::from(row));
                    let port = g.port.unwrap_or_else(|| match g.checker_phase {
                        None => interleaved_port(col, row),
                        // On a checkerboard the nearest panels are diagonal: colour the rotated
                        // lattice u = (c + r − p)/2, v = (c − r − p)/2 instead.
                        Some(p) => {
                            let p = i64::from(p);
                            interleaved_port(
                                (col + row - p).div_euclid(2),
                                (col - row - p).div_euclid(2),
                            )
                        }
                    });
                    self.panel(e, element, centre, port, g.strips_along)?;
                }
            }
            Body::Panel {
                centre,
                port,
                strips_along,
            } => {
                let port = port.unwrap_or_else(|| {
                    interleaved_port(
                        (centre[0] / PANEL_SIZE_M).floor() as i64,
                        (centre[1] / PANEL_SIZE_M).floor() as i64,
                    )
                });
                self.panel(e, element, *centre, port, *strips_along)?;
            }
            Body::Strip {
                start,
                direction,
                count,
                spacing_m,
                normal,
                port,
                per_controller,
            } => {
                let strip = self.strips_seen;
                self.strips_seen += 1;
                let per = u32::from(*per_controller);
                let segments = count.div_ceil(per);
                for segment in 0..segments {
                    let first = segment * per;
                    let n = per.min(count - first);
                    let positions: Vec<Point3<f64>> = (first..first + n)
                        .map(|j| {
                            Point3::from(
                                Vector3::from(*start)
                                    + direction.into_inner() * (spacing_m * f64::from(j)),
                            )
                        })
                        .collect();
                    let port = port.unwrap_or_else(|| {
                        let p = self.next_strip_port;
                        self.next_strip_port = (p + 1) % NUM_PORTS as u8;
                        p
                    });
                    self.controller(
                        e,
                        element,
                        PanelKind::StripSegment { strip, segment },
                        port,
                        &positions,
                        *normal,
                    )?;
                }
            }
        }
        Ok(())
    }

    fn panel(
        &mut self,
        e: u32,
        element: &Element,
        centre: [f64; 2],
        port: u8,
        strips_along: Axis,
    ) -> Result<()> {
        let mut positions = Vec::with_capacity(LEDS_PER_PANEL);
        for strip in 0..STRIPS_PER_PANEL {
            for i in 0..LEDS_PER_STRIP {
                let along = (i as f64 - 3.5) * LED_PERIOD_ALONG_STRIP_M;
                let across = (strip as f64 - 1.5) * STRIP_PERIOD_M;
                let (dx, dy) = match strips_along {
                    Axis::X => (along, across),
                    Axis::Y => (across, along),
                };
                positions.push(Point3::new(centre[0] + dx, centre[1] + dy, self.height_m));
            }
        }
        self.controller(
            e,
            element,
            PanelKind::Panel { strips_along },
            port,
            &positions,
            -Vector3::z_axis(),
        )
    }

    fn controller(
        &mut self,
        e: u32,
        element: &Element,
        kind: PanelKind,
        port: u8,
        positions: &[Point3<f64>],
        normal: Unit<Vector3<f64>>,
    ) -> Result<()> {
        let index = self.panels.len() as u32;
        let code = self.chains[port as usize].push(index);
        let code = u16::try_from(code).map_err(|_| {
            Error::parse(
                self.source,
                element.line,
                format!("{}: port {port}'s daisy chain is longer than the 65,536 panels its panel-select code can address", element.what),
            )
        })?;
        let first_led = u32::try_from(self.leds.len())
            .ok()
            .filter(|n| n.checked_add(positions.len() as u32).is_some())
            .ok_or_else(|| {
                Error::parse(
                    self.source,
                    element.line,
                    "too many LEDs for 32-bit LED ids",
                )
            })?;
        for (k, p) in positions.iter().enumerate() {
            self.leds.push(Led {
                id: LedId(first_led + k as u32),
                position_m: *p,
                normal,
                address: LedAddress {
                    port,
                    panel_code: code,
                    led: k as u8,
                },
                panel: index,
            });
        }
        let centre = positions
            .iter()
            .fold(Vector3::zeros(), |acc, p| acc + p.coords)
            / positions.len() as f64;
        self.panels.push(Panel {
            index,
            kind,
            port,
            code,
            centre_m: Point3::from(centre),
            first_led: LedId(first_led),
            led_count: positions.len() as u8,
            element: e,
            line: element.line,
        });
        Ok(())
    }
}

/// Refuse layouts with two LEDs closer than [`MIN_LED_SEPARATION_M`] (3-D distance). Uses the
/// ceiling's spatial index: O(N).
fn check_overlaps(ceiling: &Ceiling, elements: &[Element]) -> Result<()> {
    let d = MIN_LED_SEPARATION_M;
    let mut near = Vec::new();
    for led in ceiling.leds() {
        let p = led.position_m;
        ceiling.leds_in_box([p.x - d, p.y - d], [p.x + d, p.y + d], &mut near);
        for &other in &near {
            // Report each pair once, from its later LED (the later element in file order).
            if other >= led.id {
                continue;
            }
            let q = ceiling.led(other).position_m;
            let dist = (p - q).norm();
            if dist < d {
                let pe = ceiling.panels()[led.panel as usize];
                let qe = ceiling.panels()[ceiling.led(other).panel as usize];
                let (a, b) = (
                    &elements[qe.element as usize],
                    &elements[pe.element as usize],
                );
                let place = |e: &Element| {
                    if e.line > 0 {
                        format!("{} at line {}", e.what, e.line)
                    } else {
                        e.what.to_string()
                    }
                };
                return Err(Error::parse(
                    ceiling.source(),
                    b.line,
                    format!(
                        "overlapping LEDs: {} and {} both put an LED near ({:.4}, {:.4}, {:.4}) m, {:.1} mm apart (LEDs must be at least {:.0} mm apart)",
                        place(a),
                        place(b),
                        p.x,
                        p.y,
                        p.z,
                        dist * 1e3,
                        d * 1e3
                    ),
                ));
            }
        }
    }
    Ok(())
}
