//! The spatial index behind [`super::Ceiling::leds_in_box`]: a uniform 2-D grid of buckets over
//! the LEDs' (x, y), stored compactly (CSR: one offset per cell, the entries sorted by cell).
//!
//! Why a uniform grid: the ceiling is a near-uniform 2-D pattern, so equal cells hold similar
//! numbers of LEDs, and a query touches only the cells the box overlaps — O(cells in box + LEDs
//! in them), independent of how many LEDs the ceiling has. (A k-d tree would add an O(log N)
//! descent for no gain on uniform data.) Each row of cells the box covers is one contiguous run
//! of entries, so a query is a few linear scans with no allocation.

use super::{Led, LedId};

/// One indexed LED: its (x, y) (copied here so a query reads one contiguous array) and id.
#[derive(Debug, Clone, Copy)]
struct Entry {
    x: f64,
    y: f64,
    id: u32,
}

/// Target mean number of LEDs per cell: chosen so a 0.3 m view footprint covers a handful of
/// cells (about 0.25 m cells on a panel ceiling, ≈ 3 × 7.6 cm by 1.6 × 15.2 cm).
const LEDS_PER_CELL: f64 = 4.0;
/// Smallest cell side, metres: chosen well below the LED period so dense strips still spread.
const MIN_CELL_M: f64 = 1e-3;

#[derive(Debug, Clone)]
pub(crate) struct GridIndex {
    origin: [f64; 2],
    cell_m: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// `starts[c]..starts[c + 1]` are the entries of cell `c = iy·nx + ix`; `nx·ny + 1` values.
    starts: Vec<u32>,
    entries: Vec<Entry>,
}

impl GridIndex {
    /// Build the index over `leds` (their x, y; z is ignored).
    pub(crate) fn build(leds: &[Led]) -> GridIndex {
        let n = leds.len();
        if n == 0 {
            return GridIndex {
                origin: [0.0; 2],
                cell_m: 1.0,
                inv_cell: 1.0,
                nx: 1,
                ny: 1,
                starts: vec![0, 0],
                entries: Vec::new(),
            };
        }
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for led in leds {
            for a in 0..2 {
                lo[a] = lo[a].min(led.position_m[a]);
                hi[a] = hi[a].max(led.position_m[a]);
            }
        }
        let w = (hi[0] - lo[0]).max(MIN_CELL_M);
        let h = (hi[1] - lo[1]).max(MIN_CELL_M);
        // Area per cell = LEDS_PER_CELL × area per LED. For a line-like layout (strips) the
        // second bound keeps the number of cells O(n): with cell ≥ max(w, h)/n, each axis has
        // at most n + 1 cells, and nx·ny ≤ n/LEDS_PER_CELL + 2n + 1 in general.
        let cell_m = (w * h * LEDS_PER_CELL / n as f64)
            .sqrt()
            .max(w.max(h) / n as f64)
            .max(MIN_CELL_M);
        let inv_cell = 1.0 / cell_m;
        let nx = (w * inv_cell).floor() as usize + 1;
        let ny = (h * inv_cell).floor() as usize + 1;
        let cell_of = |x: f64, y: f64| -> usize {
            let ix = (((x - lo[0]) * inv_cell).floor() as usize).min(nx - 1);
            let iy = (((y - lo[1]) * inv_cell).floor() as usize).min(ny - 1);
            iy * nx + ix
        };
        // Counting sort by cell; within a cell, LEDs stay in id order (deterministic output).
        let mut starts = vec![0u32; nx * ny + 1];
        let cells: Vec<usize> = leds
            .iter()
            .map(|l| cell_of(l.position_m.x, l.position_m.y))
            .collect();
        for &c in &cells {
            starts[c + 1] += 1;
        }
        for c in 0..nx * ny {
            starts[c + 1] += starts[c];
        }
        let mut fill = starts.clone();
        let mut entries = vec![
            Entry {
                x: 0.0,
                y: 0.0,
                id: 0
            };
            n
        ];
        for (led, &c) in leds.iter().zip(&cells) {
            let slot = fill[c] as usize;
            entries[slot] = Entry {
                x: led.position_m.x,
                y: led.position_m.y,
                id: led.id.0,
            };
            fill[c] += 1;
        }
        GridIndex {
            origin: lo,
            cell_m,
            inv_cell,
            nx,
            ny,
            starts,
            entries,
        }
    }

    pub(crate) fn cell_m(&self) -> f64 {
        self.cell_m
    }

    /// Clamp a coordinate range to a cell range on one axis; `None` if it misses the grid.
    #[inline]
    fn cell_range(&self, lo: f64, hi: f64, origin: f64, n: usize) -> Option<(usize, usize)> {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return None;
        }
        let a = (lo - origin) * self.inv_cell;
        let b = (hi - origin) * self.inv_cell;
        // Not NaN: lo, hi are not NaN and the origin and scale are finite.
        if b < 0.0 || a >= n as f64 {
            return None;
        }
        let i0 = if a <= 0.0 { 0 } else { a.floor() as usize };
        let i1 = if b >= (n - 1) as f64 {
            n - 1
        } else {
            b.floor() as usize
        };
        Some((i0.min(n - 1), i1))
    }

    /// Call `f` for every LED with `min_xy ≤ (x, y) ≤ max_xy` (closed box).
    #[inline]
    pub(crate) fn for_each_in_box(
        &self,
        min_xy: [f64; 2],
        max_xy: [f64; 2],
        mut f: impl FnMut(LedId),
    ) {
        let Some((ix0, ix1)) = self.cell_range(min_xy[0], max_xy[0], self.origin[0], self.nx)
        else {
            return;
        };
        let Some((iy0, iy1)) = self.cell_range(min_xy[1], max_xy[1], self.origin[1], self.ny)
        else {
            return;
        };
        for iy in iy0..=iy1 {
            let row = iy * self.nx;
            let begin = self.starts[row + ix0] as usize;
            let end = self.starts[row + ix1 + 1] as usize;
            for e in &self.entries[begin..end] {
                if e.x >= min_xy[0] && e.x <= max_xy[0] && e.y >= min_xy[1] && e.y <= max_xy[1] {
                    f(LedId(e.id));
                }
            }
        }
    }
}
