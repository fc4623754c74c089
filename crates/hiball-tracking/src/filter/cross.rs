//! The kept pose–LED cross-covariances of [`crate::filter::FilterParams::correlated_leds`],
//! updated lazily (the compressed filter of EKF-SLAM: Guivant & Nebot 2001).
//!
//! Between two readings of LED `m`, its cross-covariance `C_m = Cov(x, l_m)` (12×3) follows the
//! pose by one linear map for every kept LED alike: each time update `C ← F·C` (§5.3 eq. (2)),
//! each reading of another LED `C ← (I − K_x·H_x)·C` (the pose's gain and Jacobian of that
//! reading). So the store keeps their product since its last *rebase*, `Φ`, with its inverse,
//! and for each LED `G_m` such that `C_m = Φ·G_m`. A reading then changes `Φ`, `Φ⁻¹` and the read
//! LED's `G` — O(1) in the number of LEDs kept — instead of every `C_m` (O(k)).
//!
//! `Φ⁻¹` follows `Φ` in closed form: `F⁻¹ = I − δt·E` (the pose–rate coupling `E`, `E² = 0`),
//! and `(I − K·H)⁻¹ = I + K·(I₂ − H·K)⁻¹·H` (Woodbury, a 2×2 inverse). As `Φ` is a product of
//! contractions (each reading shrinks the pose's error along what it observed), its condition
//! grows, and with it the round-off of `Φ·G`: the store rebases — applies `Φ` to every `G` and
//! starts again from `Φ = I` — once `max|Φ|·max|Φ⁻¹|` passes [`REBASE_CONDITION`], and at the
//! latest after [`REBASE_READINGS`] readings. (Measured on the walk benchmark: about 17 % fewer
//! instructions per closed-loop cycle than updating every kept LED at each reading, with 64
//! kept; a structure-of-arrays eager update vectorised across the LEDs was slower than both.)
//! A reading whose `I₂ − H·K` is singular (a reading that would pin some direction exactly), or
//! nearly so ([`EAGER_ABOVE`]), is applied to every LED at once after a rebase.

use nalgebra::{Matrix2, SMatrix};

use super::scaat::{max_abs, STATE_DIM};

type Cov = SMatrix<f64, STATE_DIM, STATE_DIM>;
/// One LED's cross-covariance with the pose, `Cov(x, l)`, 12×3.
pub(crate) type Cross = SMatrix<f64, STATE_DIM, 3>;

/// Rebase once `max|Φ|·max|Φ⁻¹|` (a bound on `Φ`'s condition, up to the dimension) passes this,
/// checked every [`CHECK_EVERY`] readings. Chosen: the relative round-off of `Φ·(Φ⁻¹·C)` grows
/// with the condition; at 10⁷ the unit test's hard sequence (stronger contractions than
/// tracking's) stays within 2·10⁻⁷ of the eager update, far below what dropping the LED–LED
/// correlations already costs, and in tracking a rebase comes every ≈ 100 readings (10⁶: every
/// ≈ 45; the cost per cycle is measured in docs/decisions.md).
pub(crate) const REBASE_CONDITION: f64 = 1e7;
/// Readings between two checks of the condition (each check reads both 12×12 matrices).
const CHECK_EVERY: u32 = 2;
/// A reading with `max|(I₂ − H·K)⁻¹|` above this is applied to every LED at once instead of
/// through `Φ` (see [`CrossCovariances::correct_others`]). `(I₂ − H·K)⁻¹ = S·R⁻¹` (the
/// innovation covariance over the measurement's), about 1.5–3 in tracking; a reading much more
/// informative than the pose's prediction (a tight measurement-variance floor, or a pose that
/// knows little) would grow `Φ`'s condition by its square in one step, faster than the check
/// every [`CHECK_EVERY`] readings can catch. Chosen: 8, well above tracking's readings.
const EAGER_ABOVE: f64 = 8.0;
/// Rebase at the latest after this many readings. Chosen: well beyond the few dozen readings a
/// well-conditioned `Φ` usually lasts in tracking, so it only bounds the worst case.
pub(crate) const REBASE_READINGS: u32 = 4096;

/// Position and incremental-angle rows (where `H` is non-zero) and their rates.
const POSE_RATE: [(usize, usize); 6] = [(0, 3), (1, 4), (2, 5), (6, 9), (7, 10), (8, 11)];

/// The kept cross-covariances (see the module docs). Fixed capacity: no allocation per reading.
#[derive(Debug, Clone)]
pub(crate) struct CrossCovariances {
    cap: usize,
    ids: Vec<u32>,
    g: Vec<Cross>,
    /// Whether slot `m` holds a correlation (set by a reading) rather than a new slot's zero.
    known: Vec<bool>,
    last_read_s: Vec<f64>,
    phi: Cov,
    phi_inv: Cov,
    /// `Φ = Φ⁻¹ = I` exactly (then `C = G`, and the products are skipped).
    identity: bool,
    readings: u32,
    /// Rebases done (for the benchmarks and tests).
    pub(crate) rebases: u64,
}

impl CrossCovariances {
    pub(crate) fn new(cap: usize) -> Self {
        CrossCovariances {
            cap,
            ids: Vec::with_capacity(cap),
            g: Vec::with_capacity(cap),
            known: Vec::with_capacity(cap),
            last_read_s: Vec::with_capacity(cap),
            phi: Cov::identity(),
            phi_inv: Cov::identity(),
            identity: true,
            readings: 0,
            rebases: 0,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.ids.len()
    }

    pub(crate) fn clear(&mut self) {
        self.ids.clear();
        self.g.clear();
        self.known.clear();
        self.last_read_s.clear();
        self.reset_phi();
    }

    fn reset_phi(&mut self) {
        if !self.identity {
            self.phi = Cov::identity();
            self.phi_inv = Cov::identity();
            self.identity = true;
        }
        self.readings = 0;
    }

    /// Forget LED `id`'s cross-covariance.
    pub(crate) fn forget(&mut self, id: u32) {
        if let Some(k) = self.ids.iter().position(|&i| i == id) {
            self.ids.swap_remove(k);
            self.g.swap_remove(k);
            self.known.swap_remove(k);
            self.last_read_s.swap_remove(k);
        }
        if self.ids.is_empty() {
            self.reset_phi();
        }
    }

    /// The slot of LED `id`, made (zero: no correlation known) when missing, forgetting the least
    /// recently read when full; its read time set to `t_s`. `None` when none are kept.
    pub(crate) fn slot(&mut self, id: u32, t_s: f64) -> Option<usize> {
        if self.cap == 0 {
            return None;
        }
        if let Some(k) = self.ids.iter().position(|&i| i == id) {
            self.last_read_s[k] = t_s;
            return Some(k);
        }
        if self.ids.len() < self.cap {
            self.ids.push(id);
            self.g.push(Cross::zeros());
            self.known.push(false);
            self.last_read_s.push(t_s);
            return Some(self.ids.len() - 1);
        }
        let k = (0..self.ids.len()).min_by(|&a, &b| self.last_read_s[a].total_cmp(&self.last_read_s[b]))?;
        self.ids[k] = id;
        self.g[k] = Cross::zeros();
        self.known[k] = false;
        self.last_read_s[k] = t_s;
        Some(k)
    }

    /// Whether slot `k` holds a correlation (not the zero of a new slot).
    pub(crate) fn is_known(&self, k: usize) -> bool {
        self.known[k]
    }

    /// Forget what slot `k` holds (it becomes a new slot's zero).
    pub(crate) fn zero(&mut self, k: usize) {
        self.g[k] = Cross::zeros();
        self.known[k] = false;
    }

    /// `C_k`.
    pub(crate) fn get(&self, k: usize) -> Cross {
        if self.identity {
            self.g[k]
        } else {
            self.phi * self.g[k]
        }
    }

    /// Set `C_k`.
    pub(crate) fn set(&mut self, k: usize, c: &Cross) {
        self.g[k] = if self.identity { *c } else { self.phi_inv * c };
        self.known[k] = true;
    }

    /// The time update `C ← F·C` of every kept LED (`F` of §5.3 eq. (2) over `dt_s`).
    pub(crate) fn predict(&mut self, dt_s: f64) {
        if self.ids.is_empty() {
            return;
        }
        self.identity = false;
        // Φ ← F·Φ: row(pose) += δt·row(rate). Φ⁻¹ ← Φ⁻¹·F⁻¹: col(rate) −= δt·col(pose).
        for (pose, rate) in POSE_RATE {
            for c in 0..STATE_DIM {
                let add = dt_s * self.phi[(rate, c)];
                self.phi[(pose, c)] += add;
            }
            for r in 0..STATE_DIM {
                let sub = dt_s * self.phi_inv[(r, pose)];
                self.phi_inv[(r, rate)] -= sub;
            }
        }
    }

    /// A reading of the LED in slot `k` corrected the pose with gain `k_x` (12×2) through the
    /// pose Jacobian `(j_p, j_phi)`: every other kept LED's `C_m ← (I − K_x·H_x)·C_m` (the caller
    /// then sets `C_k` itself, [`CrossCovariances::set`]).
    pub(crate) fn correct_others(&mut self, k: usize, k_x: &SMatrix<f64, STATE_DIM, 2>, j_p: &SMatrix<f64, 2, 3>, j_phi: &SMatrix<f64, 2, 3>) {
        if self.ids.len() <= 1 {
            return; // only the read LED, which the caller sets
        }
        // H_x·K_x (2×2): H_x is j_p on the position columns and j_phi on the angle columns.
        let hk = j_p * k_x.fixed_rows::<3>(0) + j_phi * k_x.fixed_rows::<3>(6);
        let m = (Matrix2::identity() - hk).try_inverse().filter(|m| max_abs(m.as_slice()) <= EAGER_ABOVE);
        let Some(m) = m else {
            // A reading that pins what it sees far more than the pose knew it (I − H·K near
            // singular: (I − K·H)⁻¹ would grow Φ⁻¹ by that much at once): apply it to every
            // other LED directly.
            self.rebase();
            for (j, c) in self.g.iter_mut().enumerate() {
                if j != k {
                    let hc = j_p * c.fixed_rows::<3>(0) + j_phi * c.fixed_rows::<3>(6);
                    *c -= k_x * hc;
                }
            }
            return;
        };
        self.identity = false;
        // Φ ← Φ − K_x·(H_x·Φ)
        let h_phi = j_p * self.phi.fixed_rows::<3>(0) + j_phi * self.phi.fixed_rows::<3>(6);
        self.phi -= k_x * h_phi;
        // Φ⁻¹ ← Φ⁻¹ + (Φ⁻¹·K_x)·M·H_x, on H_x's six non-zero columns
        let w = (self.phi_inv * k_x) * m;
        let wj_p = w * j_p;
        let wj_phi = w * j_phi;
        for c in 0..3 {
            for r in 0..STATE_DIM {
                self.phi_inv[(r, c)] += wj_p[(r, c)];
                self.phi_inv[(r, 6 + c)] += wj_phi[(r, c)];
            }
        }
        self.readings += 1;
        if self.readings % CHECK_EVERY == 0 || self.readings >= REBASE_READINGS {
            let growth = max_abs(self.phi.as_slice()) * max_abs(self.phi_inv.as_slice());
            if !(growth <= REBASE_CONDITION) || self.readings >= REBASE_READINGS {
                self.rebase();
            }
        }
    }

    /// Apply `Φ` to every `G` and start again from `Φ = I`.
    fn rebase(&mut self) {
        if !self.identity {
            for g in &mut self.g {
                *g = self.phi * *g;
            }
            self.rebases += 1;
        }
        self.reset_phi();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The lazy store gives the same cross-covariances as applying every step to every LED at
    /// once, over a long random sequence of predictions and readings with realistic gains (a
    /// converged pose filter's), through many rebases.
    #[test]
    fn lazy_cross_covariances_equal_the_eager_update() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 16;
        let mut lazy = CrossCovariances::new(n);
        let mut eager: Vec<Cross> = Vec::new();
        for id in 0..n as u32 {
            let k = lazy.slot(id, 0.0).unwrap();
            let c = Cross::from_fn(|_, _| rng.gen_range(-1e-6..1e-6));
            lazy.set(k, &c);
            eager.push(c);
        }
        let mut worst = 0.0f64;
        for step in 0..20_000 {
            let dt = rng.gen_range(1e-4..5e-4);
            lazy.predict(dt);
            for c in &mut eager {
                for (pose, rate) in POSE_RATE {
                    for j in 0..3 {
                        let add = dt * c[(rate, j)];
                        c[(pose, j)] += add;
                    }
                }
            }
            let k_read = rng.gen_range(0..n);
            let slot = lazy.slot(k_read as u32, step as f64).unwrap();
            // A gain that shrinks what it observes by 30-70 %, as in tracking (S ≈ 1.5-3 R).
            let j_p = SMatrix::<f64, 2, 3>::from_fn(|_, _| rng.gen_range(-1.0..1.0) * 3e-3);
            let j_phi = SMatrix::<f64, 2, 3>::from_fn(|_, _| rng.gen_range(-1.0..1.0) * 3e-3);
            let mut k_x = SMatrix::<f64, STATE_DIM, 2>::from_fn(|_, _| rng.gen_range(-1.0..1.0) * 30.0);
            let hk = j_p * k_x.fixed_rows::<3>(0) + j_phi * k_x.fixed_rows::<3>(6);
            // scale so that H·K has eigenvalues well inside (0, 1)
            let scale = rng.gen_range(0.3..0.7) / hk.norm().max(1e-12);
            k_x *= scale;
            let c_read = lazy.get(slot);
            let rel = (c_read - eager[k_read]).amax() / eager[k_read].amax().max(1e-300);
            worst = worst.max(rel);
            lazy.correct_others(slot, &k_x, &j_p, &j_phi);
            for (m, c) in eager.iter_mut().enumerate() {
                if m != k_read {
                    let hc = j_p * c.fixed_rows::<3>(0) + j_phi * c.fixed_rows::<3>(6);
                    *c -= k_x * hc;
                }
            }
            // the read LED gets a fresh value, as after its own update
            let fresh = Cross::from_fn(|_, _| rng.gen_range(-1e-6..1e-6));
            lazy.set(slot, &fresh);
            eager[k_read] = fresh;
        }
        assert!(lazy.rebases > 10, "the sequence should exercise rebasing: {} rebases", lazy.rebases);
        eprintln!("worst relative difference {worst:e}, {} rebases", lazy.rebases);
        assert!(worst < 1e-6, "lazy and eager cross-covariances differ by {worst:e} (relative)");
    }
}
