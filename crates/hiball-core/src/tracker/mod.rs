//! The tracking loop (paper §5.3): for each HiBall in turn, choose a view and an LED from the
//! current estimate, drive the LED by automatic gain control, ask the hardware for one
//! measurement, and fuse it with the SCAAT filter — one estimate after every measurement, stamped
//! with the measurement's time.
//!
//! The tracker sees only what real hardware gives ([`crate::device::Hardware`]): measurements,
//! signal strengths and timing, plus the ceiling's *design* LED positions. It runs unchanged
//! against the simulator, a CIB driver or a replay.

use nalgebra::{Isometry3, Point3, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::acquire::{self, AcquireContext, AcquireParams, AcquireSummary};
use crate::ball::{CameraModel, ViewId, NUM_VIEWS};
use crate::ceiling::{Ceiling, LedId, PulseGuard};
use crate::device::{Hardware, MeasureRequest, Measurement, Outcome};
use crate::filter::{FilterParams, LedDatabase, MultipleModelFilter, MultipleModelParams, Observation, Rejection, ScaatFilter, UpdateOutcome, UpdateStats, STATE_DIM};
use crate::select::{Choice, SelectParams, Selector};
use crate::sensor::{self, Agc, LedDrive, SensorParams};
use crate::{Error, Result};

mod geometry;
pub use geometry::{GeometryWindow, GEOMETRY_PAIRS};

/// When a ball is considered to have lost lock, and when the tracker may regain it by itself
/// (§5.5: "the filter diverges and 'loses lock' as a result of blocked sensor views, for
/// example"). Lock is lost as soon as the estimate can no longer be trusted to a few
/// millimetres — before it is wrong (issue 4: never claim lock with a pose error over 5 mm) —
/// by any of five signs:
/// 1. *covariance growth while coasting*: the position standard deviation has grown by more than
///    [`LockParams::max_coast_std_m`] (in quadrature) since the last accepted update;
/// 2. *absolute covariance*: the position standard deviation exceeds
///    [`LockParams::max_position_std_m`];
/// 3. *innovation statistics*: the mean squared Mahalanobis distance over the last
///    [`LockParams::nis_window`] measurements that reached the gate (a gated one counts as the
///    gate's value) exceeds [`LockParams::max_mean_nis`];
/// 4. *a run of misses*: [`LockParams::max_failures_in_a_row`] cycles in a row without an update;
/// 5. *weak geometry*: the LEDs read in the last [`LockParams::geometry_window_s`] would pin the
///    position only to worse than [`LockParams::max_geometry_position_std_m`] by themselves
///    ([`GeometryWindow`]). Criteria 1-4 are in the filter's own terms, so they inherit its
///    motion model. This one does not.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LockParams {
    /// Lock is lost when the filter's position standard deviation (largest axis) exceeds this, m.
    /// Default 6 mm: a gross-divergence backstop (the covariance growth below and the
    /// geometry criterion, [`LockParams::max_geometry_position_std_m`], are the fine
    /// criteria). With one ball it stays under 1.7 mm with a calibrated ceiling and under
    /// 2.7 mm with the design positions (LEDs off by 3 mm) on the built-in paths; three balls
    /// sharing the cycles on the design positions reach 4.6 mm (measured; that σ is the LED
    /// map's uncertainty, not divergence). Acquisition hands over at under 4 mm
    /// ([`crate::acquire::AcquireParams::accept_position_std_m`]).
    pub max_position_std_m: f64,
    /// Lock is lost when the position standard deviation has grown by more than this, metres,
    /// since the last accepted update: `sqrt(σ² − σ_last²)`, the filter's own bound on how far
    /// the ball may have moved unseen. Default 1.5 mm: one missed cycle adds at most 0.4 mm in
    /// normal tracking (measured on `vigorous`); with the velocity known to ≈ 0.1 m/s and the
    /// process noise of §5.3 this is reached after ≈ 12 ms without an update, when a walking
    /// ball has drifted well under 1 mm.
    pub max_coast_std_m: f64,
    /// Number of recent measurements over which the innovation statistic is averaged. Default 32
    /// (16 ms at 2 kHz).
    pub nis_window: usize,
    /// Lock is lost when the windowed mean of `rᵀS⁻¹r` (gated measurements counting as the gate
    /// value, [`FilterParams::gate_chi2`]) exceeds this. Default 6: consistent tracking gives a
    /// mean of 2 (χ², 2 degrees of freedom) or less (measured 0.2–0.4, the LED prior is
    /// conservative; the largest 32-window mean on the built-in paths 1.2); 1 % wild readings
    /// add 0.16; 6 means about a third of the readings disagree with the estimate.
    pub max_mean_nis: f64,
    /// Lock is lost after this many measurement cycles in a row without a successful update
    /// (not seen, saturated, rejected; a cycle with no candidate LED measures nothing and does
    /// not count). Default 100 (≈ 50 ms at 2 kHz; normal
    /// tracking never misses more than 2 in a row). A backstop: the covariance growth usually
    /// trips first.
    pub max_failures_in_a_row: u32,
    /// Without acquisition ([`Tracker::new`]), a ball that lost lock regains it by itself only
    /// after a probation: at least this many accepted updates since the loss... Default 40, as
    /// acquisition's verification ([`crate::acquire::AcquireParams::min_updates`]).
    pub relock_min_updates: u32,
    /// ... from at least this many different LEPDs among the last `relock_min_updates`
    /// updates... Default 3.
    pub relock_min_lepds: usize,
    /// ... with at most this fraction of failures among the last `relock_min_updates` measured
    /// cycles (no-candidate cycles do not count), and every loss criterion clear. Default 0.3.
    pub relock_max_failure_fraction: f64,
    /// A ball that lost lock only because its pose became *uncertain*
    /// (the coasting or the absolute σ criterion — its innovations still consistent) is
    /// *degraded* ([`LockLoss::Degraded`]): its filter is followed, not replaced by a
    /// reacquisition, while its position σ (largest axis) stays under this, metres, the
    /// innovations stay consistent and the misses do not run on. Estimates say so, with their σ.
    /// Default 0.1 m, chosen: with 3-4 LEDs in view (a probe laid near the ceiling's edge,
    /// §6.1.1) the filter's σ settles at ≈ 2 cm and covers its error (measured, `table-edge`),
    /// while acquisition cannot find a pose from so few LEDs at all. 0: never degraded.
    pub degraded_max_position_std_m: f64,
    /// With acquisition in use, a degraded ball regains lock after the probation above once its
    /// position σ (largest axis) is at most this, metres (without acquisition, after the
    /// probation alone, as any ball). Default 2 mm, chosen: a third of
    /// [`LockParams::max_position_std_m`], so that an estimate marked locked again is well
    /// within the 5 mm issue 4 promises (errors of 2-3 σ are seen as the LEDs leave view).
    pub relock_max_position_std_m: f64,
    /// Lock is lost when the distinct (view, LED) pairs read in the last
    /// [`LockParams::geometry_window_s`] would, by themselves, determine the position only to
    /// worse than this, metres (largest axis of a batch solution, each LED's map error
    /// [`LockParams::geometry_led_sigma_m`]; [`GeometryWindow`]). The filter's covariance also
    /// leans on its motion model, which carries the pose alone when few LEDs are in view.
    /// Default 2.5 mm, chosen from the scenarios:
    /// - session 4 chose 3 mm from seeds 1-5 with the criterion off. While locked, the 99.9th
    ///   percentile of this σ is at most 2.64 mm (cold-start; lean 2.54 mm, crawl 2.25 mm, the
    ///   others under 2.1 mm). On `table-edge`, where estimates marked locked were 7-8 mm off as
    ///   the probe was laid down, it reaches 3.3-9 mm.
    /// - session 5 lowered it to 2.5 mm from seeds 1-20 (with [`LockParams::relock_max_std_rise`]
    ///   and the table-edge spot of `sim::table_edge_spot`). At 3 mm, 179 of 180 runs passed; the
    ///   one that failed was table-edge seed 5, 5.02 mm off while locked on the way down, at a
    ///   geometry σ of 2.85 mm and a filter σ of 2.2 mm. At 2.5 mm all 180 pass; the largest
    ///   locked error is 4.60 mm. The cost is lock time: occlusion is locked 97.1 % of the time
    ///   instead of 97.4 % (mean over the 20 seeds), lean 99.73 % instead of 99.78 %, the others
    ///   unchanged.
    /// - Seeds 21-40 were not used to choose it: 179 of 180 passed. Crawl seed 24 failed at
    ///   5.66 mm, in a 40 ms spike with 10 views and ≈ 50 LEDs in use, at a geometry σ of 1.7 mm
    ///   and a filter σ of 1.9 mm. That is 3 σ of a ball 2.6 m below the LEDs; no criterion on
    ///   the geometry catches it. The third model of the multiple-model filter
    ///   (`MultipleModelParams::noise_scales`, ×0.01, session 5) did: with it, and with
    ///   reacquisition's near scan, all 360 runs of seeds 1-40 pass. Seeds 41-60, used for no
    ///   choice at all, pass too (180 of 180). The largest locked error over seeds 1-60 is
    ///   4.68 mm.
    ///
    /// 0 or infinity: off.
    pub max_geometry_position_std_m: f64,
    /// The window of [`LockParams::max_geometry_position_std_m`], seconds. Default 20 ms,
    /// chosen: short enough that the pairs are the views and LEDs in use now (a ball turning at
    /// 80°/s turns 1.6° in it). It is long enough for each of 3-4 LEDs near the ceiling's edge to be
    /// read about twice, under the pulse-duty limit of §4.2. A batch over 100 ms looked 1.4 mm
    /// good on table-edge seed 3 while the estimate drifted 7 mm off.
    pub geometry_window_s: f64,
    /// The LED map error, per axis, metres, that [`LockParams::max_geometry_position_std_m`]
    /// assumes for every LED, whatever the database's own covariance says: the criterion judges
    /// the *geometry* (how many LEDs, through how many views, how spread), like a dilution of
    /// precision, in units of a calibrated map. (An uncalibrated map's larger uncertainty is the
    /// filter's to carry, criterion 2; the filter averages it over far more LEDs than the window
    /// holds.) Default 0.5 mm, the calibrated map of the scenarios.
    pub geometry_led_sigma_m: f64,
    /// A ball is (re)locked — after a loss, and a fresh filter the first time — only once its
    /// position σ has levelled off: the σ after the last of the probation's
    /// [`LockParams::relock_min_updates`] accepted updates is at most `1 +` this times the σ
    /// after the first. A σ that still rises with every reading says the readings in use do not
    /// hold the pose; the motion model does. Default 0.05, the 5 % of acquisition's own
    /// levelled-off rule ([`crate::acquire::AcquireParams::accept_position_std_m`]). Measured
    /// (`scenario_probe occlusion 14`): without it, with the hands leaving one lens in view, the
    /// ball relocked at σ 1.45 mm after its σ had risen 28 % over the probation, and went on to
    /// 6.19 mm off at σ 2.06 mm while marked locked; with it the largest locked error on that
    /// run is 3.96 mm (4.60 mm with [`LockParams::max_geometry_position_std_m`] at 2.5 mm). 0.2
    /// did not catch it; 0 and 0.05 gave the same results on occlusion seeds 1-20. Seeds 1-20,
    /// every scenario, with the geometry bound at 3 mm and session 4's table-edge
    /// spot: 178 of 180 runs passed without it, 179 with it.
    /// Infinity: off.
    pub relock_max_std_rise: f64,
}

impl Default for LockParams {
    fn default() -> Self {
        LockParams {
            max_position_std_m: 6e-3,
            max_coast_std_m: 1.5e-3,
            nis_window: 32,
            max_mean_nis: 6.0,
            max_failures_in_a_row: 100,
            relock_min_updates: 40,
            relock_min_lepds: 3,
            relock_max_failure_fraction: 0.3,
            degraded_max_position_std_m: 0.1,
            relock_max_position_std_m: 2e-3,
            max_geometry_position_std_m: 2.5e-3,
            geometry_led_sigma_m: 0.5e-3,
            geometry_window_s: 0.02,
            relock_max_std_rise: 0.05,
        }
    }
}

impl LockParams {
    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [("max_position_std_m", self.max_position_std_m), ("max_coast_std_m", self.max_coast_std_m), ("max_mean_nis", self.max_mean_nis)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(name, format!("must be finite and > 0, got {v}")));
            }
        }
        if self.nis_window == 0 || self.nis_window > 4096 {
            return Err(Error::invalid("nis_window", format!("must be 1..=4096, got {}", self.nis_window)));
        }
        if self.relock_min_updates == 0 || self.relock_min_updates > 4096 {
            return Err(Error::invalid("relock_min_updates", format!("must be 1..=4096, got {}", self.relock_min_updates)));
        }
        if !(self.degraded_max_position_std_m.is_finite() && self.degraded_max_position_std_m >= 0.0) {
            return Err(Error::invalid("degraded_max_position_std_m", format!("must be finite and >= 0, got {}", self.degraded_max_position_std_m)));
        }
        if !(self.relock_max_position_std_m.is_finite() && self.relock_max_position_std_m > 0.0) {
            return Err(Error::invalid("relock_max_position_std_m", format!("must be finite and > 0, got {}", self.relock_max_position_std_m)));
        }
        if self.max_geometry_position_std_m.is_nan() || self.max_geometry_position_std_m < 0.0 {
            return Err(Error::invalid("max_geometry_position_std_m", format!("must be >= 0 (0 or infinity: off), got {}", self.max_geometry_position_std_m)));
        }
        if !(self.geometry_led_sigma_m.is_finite() && self.geometry_led_sigma_m >= 0.0) {
            return Err(Error::invalid("geometry_led_sigma_m", format!("must be finite and >= 0, got {}", self.geometry_led_sigma_m)));
        }
        if !(self.geometry_window_s.is_finite() && self.geometry_window_s > 0.0) {
            return Err(Error::invalid("geometry_window_s", format!("must be finite and > 0, got {}", self.geometry_window_s)));
        }
        if self.relock_max_std_rise.is_nan() || self.relock_max_std_rise < 0.0 {
            return Err(Error::invalid("relock_max_std_rise", format!("must be >= 0 (infinity: off), got {}", self.relock_max_std_rise)));
        }
        if !(0.0..=1.0).contains(&self.relock_max_failure_fraction) {
            return Err(Error::invalid("relock_max_failure_fraction", format!("must be in [0, 1], got {}", self.relock_max_failure_fraction)));
        }
        Ok(())
    }
}

/// Why a ball is not in lock (or `None` while it is).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LockLoss {
    /// Never acquired.
    NotAcquired,
    /// Position uncertainty grew too much since the last update ([`LockParams::max_coast_std_m`]).
    Coasting,
    /// Position uncertainty too large ([`LockParams::max_position_std_m`]).
    Uncertain,
    /// Innovations inconsistent with the estimate ([`LockParams::max_mean_nis`]).
    Innovations,
    /// The LEDs read of late do not pin the pose by themselves
    /// ([`LockParams::max_geometry_position_std_m`]).
    Geometry,
    /// Too many cycles in a row without an update ([`LockParams::max_failures_in_a_row`]).
    Misses,
    /// Starting or recovering: a fresh filter (the initial pose of [`Tracker::new`], or an
    /// acquisition's hand-over) or one whose loss criteria are clear has not yet passed the
    /// probation (or acquisition has not yet run).
    Recovering,
    /// Tracking on, but too uncertain to claim lock: lock was lost to covariance growth (few LEDs
    /// in view), the innovations stay consistent, and the filter is followed rather than
    /// re-acquired ([`LockParams::degraded_max_position_std_m`]); the estimate's σ says how
    /// well it is known. Lock returns after the probation, at σ ≤
    /// [`LockParams::relock_max_position_std_m`].
    Degraded,
}

/// The lock monitor of one ball: the recent history the loss criteria look at. Fixed-size
/// rings, no allocation per step.
#[derive(Debug, Clone)]
struct LockMonitor {
    /// Position σ right after the last accepted update, m.
    std_at_update_m: f64,
    /// The last `nis_window` innovation statistics (ring).
    nis: Vec<f64>,
    nis_next: usize,
    nis_sum: f64,
    /// The last `relock_min_updates` cycles: `Some(lepd)` for an accepted update, `None` for a
    /// failure (ring).
    recent: Vec<Option<u8>>,
    recent_next: usize,
    /// Accepted updates since lock was lost.
    updates_since_loss: u32,
    failures_in_a_row: u32,
    /// The position σ after each of the last `relock_min_updates` accepted updates (ring), m.
    std_at_updates_m: Vec<f64>,
    std_next: usize,
}

impl LockMonitor {
    fn new(p: &LockParams, std_m: f64) -> LockMonitor {
        LockMonitor {
            std_at_update_m: std_m,
            nis: Vec::with_capacity(p.nis_window),
            nis_next: 0,
            nis_sum: 0.0,
            recent: Vec::with_capacity(p.relock_min_updates as usize),
            recent_next: 0,
            updates_since_loss: 0,
            failures_in_a_row: 0,
            std_at_updates_m: Vec::with_capacity(p.relock_min_updates as usize),
            std_next: 0,
        }
    }

    fn push_ring<T: Copy>(ring: &mut Vec<T>, next: &mut usize, cap: usize, v: T) -> Option<T> {
        if ring.len() < cap {
            ring.push(v);
            None
        } else {
            let old = std::mem::replace(&mut ring[*next], v);
            *next = (*next + 1) % cap;
            Some(old)
        }
    }

    /// Record one cycle: whether a measurement was `attempted` at all, `lepd` of an accepted
    /// update, the innovation statistic of a measurement that reached the gate, the position σ
    /// the coasting criterion watches after the step and the estimate's own. A cycle with no candidate (every visible LED held back by the pulse-duty
    /// guard of §4.2, as with 3-4 LEDs in view) is no evidence about the estimate: it counts
    /// neither as a failure nor as an update; the covariance growth while coasting
    /// ([`LockParams::max_coast_std_m`]) still bounds how long the filter may go without one.
    #[allow(clippy::too_many_arguments)]
    fn record(&mut self, p: &LockParams, gate_chi2: f64, attempted: bool, updated_lepd: Option<u8>, nis: Option<f64>, std_m: f64, estimate_std_m: f64) {
        if !attempted {
            return;
        }
        if let Some(d2) = nis {
            let d2 = d2.min(gate_chi2);
            if let Some(old) = Self::push_ring(&mut self.nis, &mut self.nis_next, p.nis_window, d2) {
                self.nis_sum -= old;
            }
            self.nis_sum += d2;
            // Re-sum now and then so round-off cannot accumulate.
            if self.nis_next == 0 {
                self.nis_sum = self.nis.iter().sum();
            }
        }
        Self::push_ring(&mut self.recent, &mut self.recent_next, p.relock_min_updates as usize, updated_lepd);
        if updated_lepd.is_some() {
            Self::push_ring(&mut self.std_at_updates_m, &mut self.std_next, p.relock_min_updates as usize, estimate_std_m);
            self.std_at_update_m = std_m;
            self.failures_in_a_row = 0;
            self.updates_since_loss = self.updates_since_loss.saturating_add(1);
        } else {
            self.failures_in_a_row = self.failures_in_a_row.saturating_add(1);
        }
    }

    /// The first loss criterion that holds, if any: `std_m` is the estimate's position σ,
    /// `coast_std_m` the one the coasting criterion watches (what [`LockMonitor::record`] was given),
    /// `geometry_std_m` the recent readings' own ([`GeometryWindow::position_std_m`]).
    fn loss(&self, p: &LockParams, std_m: f64, coast_std_m: f64, geometry_std_m: f64) -> Option<LockLoss> {
        let growth2 = coast_std_m * coast_std_m - self.std_at_update_m * self.std_at_update_m;
        if growth2 > p.max_coast_std_m * p.max_coast_std_m {
            Some(LockLoss::Coasting)
        } else if std_m > p.max_position_std_m || !std_m.is_finite() {
            Some(LockLoss::Uncertain)
        } else if p.max_geometry_position_std_m > 0.0 && (geometry_std_m.is_nan() || geometry_std_m > p.max_geometry_position_std_m) {
            Some(LockLoss::Geometry)
        } else if self.nis.len() >= p.nis_window && self.nis_sum > p.max_mean_nis * p.nis_window as f64 {
            Some(LockLoss::Innovations)
        } else if self.failures_in_a_row >= p.max_failures_in_a_row {
            Some(LockLoss::Misses)
        } else {
            None
        }
    }

    /// Whether the estimate is lost for real, whatever its covariance says: the windowed
    /// innovations are inconsistent or the misses have run on (criteria 3 and 4).
    fn lost_for_real(&self, p: &LockParams) -> bool {
        (self.nis.len() >= p.nis_window && self.nis_sum > p.max_mean_nis * p.nis_window as f64) || self.failures_in_a_row >= p.max_failures_in_a_row
    }

    /// Whether the probation after a loss is passed (the loss criteria being clear).
    fn probation_passed(&self, p: &LockParams) -> bool {
        if self.updates_since_loss < p.relock_min_updates || self.recent.len() < p.relock_min_updates as usize {
            return false;
        }
        let failures = self.recent.iter().filter(|r| r.is_none()).count();
        let mut lepds = [false; 6];
        for l in self.recent.iter().flatten() {
            if let Some(s) = lepds.get_mut(*l as usize) {
                *s = true;
            }
        }
        failures as f64 <= p.relock_max_failure_fraction * self.recent.len() as f64 && lepds.iter().filter(|&&s| s).count() >= p.relock_min_lepds
    }

    /// Whether the estimate's position σ has levelled off over the probation's updates
    /// ([`LockParams::relock_max_std_rise`]).
    fn std_levelled(&self, p: &LockParams) -> bool {
        let ring = &self.std_at_updates_m;
        let n = ring.len();
        if n == 0 {
            return false;
        }
        let cap = p.relock_min_updates as usize;
        let (first, last) = if n < cap { (ring[0], ring[n - 1]) } else { (ring[self.std_next], ring[(self.std_next + n - 1) % n]) };
        last <= first * (1.0 + p.relock_max_std_rise)
    }

    /// Start a probation (after a loss or a fresh filter): forget the updates so far.
    fn reset_probation(&mut self) {
        self.std_at_updates_m.clear();
        self.std_next = 0;
        self.updates_since_loss = 0;
        self.recent.clear();
        self.recent_next = 0;
    }

    /// A fresh filter (from acquisition) with position σ `std_m`: forget the history.
    fn restart(&mut self, std_m: f64) {
        self.std_at_update_m = std_m;
        self.nis.clear();
        self.nis_next = 0;
        self.nis_sum = 0.0;
        self.reset_probation();
        self.failures_in_a_row = 0;
    }
}

/// Everything the tracker is configured with.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// The SCAAT filter's tunables.
    pub filter: FilterParams,
    /// The multiple-model filter (§7's future work, [`MultipleModelFilter`]): the process-noise
    /// scales of its models. Default three, ×1, ×0.1 and ×0.01 (see `MultipleModelParams::noise_scales`);
    /// `MultipleModelParams::single()` is the paper's single filter.
    pub multiple_model: MultipleModelParams,
    /// Selection tunables.
    pub select: SelectParams,
    /// Lock-loss detection.
    pub lock: LockParams,
    /// Prior standard deviation of each LED's design position per axis, metres: the expected
    /// installation error (§6.2.2). Default 5 mm.
    pub led_sigma_m: f64,
    /// Seed of the tracker's own randomness (the view order).
    pub seed: u64,
    /// Autocalibration refines an LED only once the ball has seen it from positions at least
    /// this far apart, metres (its *parallax baseline*). From one viewpoint an LED's distance
    /// along the ray is unobservable, and the per-LED filter of §5.4 — which drops the pose–LED
    /// cross-covariance after each cycle — would let it drift along the ray. Default 0.1 m (≈ 4°
    /// of parallax at 1.5 m). Until then the LED's estimate is used but not changed.
    pub autocal_min_baseline_m: f64,
    /// ... and only while the ball's position standard deviation (largest axis) is below this,
    /// metres, so that a pose still converging (or diverging) is not written into the LED map.
    /// Default 5 mm.
    pub autocal_max_position_std_m: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            filter: FilterParams::default(),
            multiple_model: MultipleModelParams::default(),
            select: SelectParams::default(),
            lock: LockParams::default(),
            led_sigma_m: 5e-3,
            seed: 1,
            autocal_min_baseline_m: 0.1,
            autocal_max_position_std_m: 5e-3,
        }
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum StepKind {
    /// The measurement corrected the state.
    Updated,
    /// The measurement was rejected by the filter, for this reason.
    Rejected(Rejection),
    /// The LED was not seen.
    NotSeen,
    /// The reading saturated (AGC lowers the drive).
    Saturated,
    /// No view had a usable candidate LED; time passed without a measurement.
    NoCandidate,
}

impl StepKind {
    /// A small code for logs and arrays: 0 updated, 1 rejected, 2 not seen, 3 saturated, 4 no
    /// candidate.
    pub fn code(&self) -> u8 {
        match self {
            StepKind::Updated => 0,
            StepKind::Rejected(_) => 1,
            StepKind::NotSeen => 2,
            StepKind::Saturated => 3,
            StepKind::NoCandidate => 4,
        }
    }
}

/// One estimate, after one measurement cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time the estimate is for: the measurement's time (the middle of the LED flash), seconds.
    pub t_s: f64,
    /// Which HiBall.
    pub ball: u8,
    /// The estimated pose.
    pub world_from_ball: Isometry3<f64>,
    /// What the step did.
    pub kind: StepKind,
    /// The view and LED measured (none for [`StepKind::NoCandidate`]).
    pub choice: Option<Choice>,
    /// Whether the ball is in lock after this step.
    pub locked: bool,
    /// Largest per-axis position standard deviation of the filter, metres.
    pub position_std_m: f64,
    /// Why the ball is not in lock (`None` exactly when `locked`).
    pub lock_loss: Option<LockLoss>,
    /// Largest per-axis position standard deviation, metres, that the distinct (view, LED) pairs
    /// read in the last [`LockParams::geometry_window_s`] give by themselves ([`GeometryWindow`];
    /// infinite when they do not determine the pose, 0 when the criterion is off).
    pub geometry_position_std_m: f64,
    /// For an accepted update, the squared Mahalanobis distance of its innovation `rᵀS⁻¹r`
    /// (χ² with 2 degrees of freedom when the filter is consistent); `None` otherwise.
    pub mahalanobis2: Option<f64>,
}

/// Per-ball tracking state.
#[derive(Debug, Clone)]
struct BallTracker {
    filter: MultipleModelFilter,
    camera: CameraModel,
    selector: Selector,
    monitor: LockMonitor,
    /// The recent readings' own geometry ([`LockParams::max_geometry_position_std_m`]).
    geometry: GeometryWindow,
    /// ... its position σ after the last step, m.
    geometry_std_m: f64,
    /// ... judged only from this device time on, s: one window after the filter started (a
    /// fresh filter has read nothing yet).
    geometry_from_s: f64,
    locked: bool,
    /// Why not locked (`None` while locked).
    loss: Option<LockLoss>,
    lost_lock: u32,
    /// Device time of this ball's last estimate or acquisition, seconds (for `time_unlocked_s`).
    last_event_s: f64,
    // --- acquisition (issue 4, §5.5) ---
    /// Lock is regained only through acquisition ([`Tracker::acquire`]), never by the filter
    /// alone, so a diverged pose is never reported as tracked. Set by [`Tracker::new_unlocked`]
    /// and by every successful acquisition.
    relock_by_acquisition: bool,
    /// Not locked, but the filter is followed instead of re-acquired ([`LockLoss::Degraded`]).
    degraded: bool,
    /// A fresh filter (from [`Tracker::new`]'s initial pose or acquisition's hand-over), not yet
    /// locked: it is followed, and locked once it has passed the probation with every loss
    /// criterion clear and its geometry judged over a whole window ([`LockLoss::Recovering`]
    /// until then).
    fresh: bool,
    /// The pose of the last successful update while in lock: where the local search starts.
    last_good: Option<Isometry3<f64>>,
    /// ... its device time, s, and the filter's velocity then, m/s (the search extrapolates).
    last_good_t_s: f64,
    last_good_velocity_m_per_s: Vector3<f64>,
    // --- blocked views (issue 4: hands waved in front of the sensors) ---
    /// Readings in a row per view that saw nothing of an LED predicted well inside the LEPD.
    view_misses: [u8; NUM_VIEWS],
    /// Device time until which each view is passed over as blocked, seconds.
    view_blocked_until_s: [f64; NUM_VIEWS],
}

/// A view whose last this many readings saw nothing, although selection predicted the LED well
/// inside its LEPD, is taken as blocked (a hand over its lens). Chosen: with a calibrated map one
/// miss in a row is rare (the selected LED lies within 90 % of the half side), three almost never
/// happen by chance; three cost 1.5 ms.
const BLOCKED_AFTER_MISSES: u8 = 3;

/// ... and is passed over for this long, seconds, then tried again. Chosen: hands block lenses
/// for 0.1-1 s (the `occlusion` scenario); one probe per blocked view every 50 ms costs under 1 %
/// of the cycles and finds a view free again within 50 ms.
const BLOCKED_VIEW_HOLD_S: f64 = 0.05;

/// Counters over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TrackerStats {
    /// Measurement cycles spent (requests sent to the hardware).
    pub measurements: u64,
    /// Cycles whose LED was not seen.
    pub not_seen: u64,
    /// Cycles that saturated.
    pub saturated: u64,
    /// Steps in which no view had a candidate.
    pub no_candidate: u64,
    /// Times a ball went from locked to not locked.
    pub lost_lock: u64,
    /// ... of which by covariance growth while coasting, by absolute covariance, by innovation
    /// statistics, by a run of misses (issue 4; see [`LockParams`]).
    pub lost_lock_coasting: u64,
    /// See `lost_lock_coasting`.
    pub lost_lock_uncertain: u64,
    /// ... by the geometry of the LEDs read of late ([`LockParams::max_geometry_position_std_m`]).
    pub lost_lock_geometry: u64,
    /// See `lost_lock_coasting`.
    pub lost_lock_innovations: u64,
    /// See `lost_lock_coasting`.
    pub lost_lock_misses: u64,
    /// Acquisition runs ([`Tracker::acquire`]), successful or not.
    pub acquisitions: u64,
    /// ... of which ended in lock.
    pub acquisitions_locked: u64,
    /// Times a ball regained lock by itself, after the probation of [`LockParams`]: trackers
    /// made with [`Tracker::new`], and degraded balls ([`LockLoss::Degraded`]).
    pub relocked_by_probation: u64,
    /// Device time the balls spent not in lock, summed over balls, seconds: from the start (or
    /// the loss of lock) to the next lock, acquisitions included.
    pub time_unlocked_s: f64,
}

/// The tracker: one filter per HiBall, one LED database and AGC for the ceiling they share.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    ceiling: Ceiling,
    sensor: SensorParams,
    leds: LedDatabase,
    agc: Agc,
    guard: PulseGuard,
    balls: Vec<BallTracker>,
    /// Per LED, the (estimated) ball position from which it was first seen: the anchor of its
    /// parallax baseline. `None` until first seen.
    led_anchor_m: Vec<Option<nalgebra::Vector3<f64>>>,
    turn: usize,
    stats: TrackerStats,
    /// Every acquisition run (issue 4).
    acquisitions: Vec<AcquireSummary>,
}

impl Tracker {
    /// A tracker for `ceiling` (design positions), whose HiBalls have runtime camera models
    /// `cameras` and start at `initial` poses with covariances, at time `t0_s`. `sensor` is the
    /// host's knowledge of its sensor electronics (for AGC and timing). A ball is not reported in
    /// lock from its initial pose alone: it is tracked from it at once, and locked once its
    /// readings have confirmed it (the probation of [`LockParams`] with every loss criterion
    /// clear, its geometry judged over a whole window; ≈ 20-30 ms).
    pub fn new(
        ceiling: Ceiling,
        sensor: SensorParams,
        cameras: Vec<CameraModel>,
        initial: Vec<(Isometry3<f64>, SMatrix<f64, STATE_DIM, STATE_DIM>)>,
        t0_s: f64,
        config: TrackerConfig,
    ) -> Result<Tracker> {
        if cameras.len() != initial.len() || cameras.is_empty() {
            return Err(Error::invalid("cameras", format!("need one camera model per ball and at least one ({} cameras, {} initial poses)", cameras.len(), initial.len())));
        }
        let design: Vec<Point3<f64>> = ceiling.leds().iter().map(|l| l.position_m).collect();
        let leds = LedDatabase::from_design(&design, config.led_sigma_m)?;
        let agc = Agc::new(ceiling.len(), &sensor);
        let guard = PulseGuard::new(&ceiling);
        config.lock.validate()?;
        let mut balls = Vec::new();
        for (i, (camera, (pose, p0))) in cameras.into_iter().zip(initial).enumerate() {
            let filter = MultipleModelFilter::new(ScaatFilter::new(&pose, t0_s, p0, config.filter.clone())?, &config.multiple_model)?;
            let selector = Selector::new(ceiling.len(), config.seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1)), config.select.clone());
            let monitor = LockMonitor::new(&config.lock, Self::coasting_std(&filter));
            balls.push(BallTracker { filter, camera, selector, monitor, geometry: GeometryWindow::default(), geometry_std_m: 0.0, geometry_from_s: t0_s + config.lock.geometry_window_s, locked: false, loss: Some(LockLoss::Recovering), lost_lock: 0, last_event_s: t0_s, relock_by_acquisition: false, degraded: false, fresh: true, last_good: None, last_good_t_s: t0_s, last_good_velocity_m_per_s: Vector3::zeros(), view_misses: [0; NUM_VIEWS], view_blocked_until_s: [f64::NEG_INFINITY; NUM_VIEWS] });
        }
        let led_anchor_m = vec![None; ceiling.len()];
        Ok(Tracker { config, ceiling, sensor, leds, agc, guard, balls, led_anchor_m, turn: 0, stats: TrackerStats::default(), acquisitions: Vec::new() })
    }

    // --- acquisition (issue 4, §5.5) -----------------------------------------------------------

    /// A tracker whose balls have no pose yet: every ball starts unlocked (its estimates say
    /// `locked = false`) until [`Tracker::acquire`] finds it, and after a loss of lock it stays
    /// unlocked until acquisition succeeds again.
    pub fn new_unlocked(ceiling: Ceiling, sensor: SensorParams, cameras: Vec<CameraModel>, t0_s: f64, config: TrackerConfig) -> Result<Tracker> {
        let height = ceiling.height_m();
        let (lo, hi) = ceiling.bounds_xy();
        // A placeholder under the ceiling's centre with a covariance that says "unknown"; it is
        // never reported as tracked.
        let placeholder = Isometry3::translation(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), height - 1.5);
        let p0 = ScaatFilter::diagonal_covariance(10.0, 1.0, 3.0, 1.0);
        let initial = vec![(placeholder, p0); cameras.len()];
        let mut t = Tracker::new(ceiling, sensor, cameras, initial, t0_s, config)?;
        for b in &mut t.balls {
            b.locked = false;
            b.fresh = false;
            b.loss = Some(LockLoss::NotAcquired);
            b.relock_by_acquisition = true;
        }
        Ok(t)
    }

    /// Whether ball `ball` is in lock (`false` for an unknown ball).
    pub fn is_locked(&self, ball: usize) -> bool {
        self.balls.get(ball).is_some_and(|b| b.locked)
    }

    /// Declare that the caller (re)acquires every ball that [`Tracker::needs_acquisition`] (as
    /// `sim::run_closed_loop` does with `use_acquisition`): from then on lock, once lost, comes
    /// back only through acquisition or, for a degraded ball, after the probation at σ ≤
    /// [`LockParams::relock_max_position_std_m`] — never by the probation alone. (Trackers made
    /// with [`Tracker::new_unlocked`] start so.)
    pub fn set_relock_by_acquisition(&mut self) {
        for b in &mut self.balls {
            b.relock_by_acquisition = true;
        }
    }

    /// Whether ball `ball` needs (re)acquisition: not locked and not [`LockLoss::Degraded`] (a
    /// degraded ball's filter is still followed). `false` for an unknown ball.
    pub fn needs_acquisition(&self, ball: usize) -> bool {
        self.balls.get(ball).is_some_and(|b| !b.locked && !b.degraded && !b.fresh)
    }

    /// Every acquisition run so far, in order.
    pub fn acquisitions(&self) -> &[AcquireSummary] {
        &self.acquisitions
    }

    /// Acquire ball `ball` (§5.5): near its last good pose first if it had one (the local
    /// search), else (or if that fails) by the full scan. On success the ball's filter is replaced
    /// by the acquisition's converged filter and the ball is in lock; on failure it stays
    /// unlocked. Runs many measurement cycles on `hw`; the pulse-guard mirror and AGC are shared
    /// with tracking.
    pub fn acquire(&mut self, hw: &mut dyn Hardware, ball: usize, params: &AcquireParams) -> Result<AcquireSummary> {
        let Tracker { ceiling, sensor, leds, agc, guard, balls, config, acquisitions, stats, .. } = self;
        let n_balls = balls.len();
        let b = balls.get_mut(ball).ok_or_else(|| Error::invalid("ball", format!("{ball} out of range ({n_balls} balls)")))?;
        let mut ctx = AcquireContext { ceiling, leds, sensor, agc, guard, camera: &b.camera, filter: &config.filter, ball: ball as u8 };
        let report = match b.last_good {
            Some(pose) => acquire::reacquire_moving(&mut ctx, hw, &pose, b.last_good_t_s, b.last_good_velocity_m_per_s, params)?,
            None => acquire::acquire(&mut ctx, hw, params)?,
        };
        let summary = report.summary;
        stats.acquisitions += 1;
        if !b.locked {
            stats.time_unlocked_s += (summary.ended_s - b.last_event_s).max(0.0);
        }
        b.last_event_s = summary.ended_s;
        if let Some(filter) = report.filter {
            b.filter = MultipleModelFilter::new(filter, &config.multiple_model)?;
            // Locked once the fresh filter has passed the probation (see `BallTracker::fresh`).
            b.locked = false;
            b.fresh = true;
            b.loss = Some(LockLoss::Recovering);
            b.monitor.restart(Self::coasting_std(&b.filter));
            b.geometry.clear();
            b.geometry_from_s = summary.ended_s + config.lock.geometry_window_s;
            b.relock_by_acquisition = true;
            b.degraded = false;
            b.last_good = Some(b.filter.world_from_ball());
            b.last_good_t_s = summary.ended_s;
            b.last_good_velocity_m_per_s = b.filter.velocity_m_per_s();
            stats.acquisitions_locked += 1;
        }
        acquisitions.push(summary);
        Ok(summary)
    }

    /// Replace the LED database (e.g. one loaded from a previous session). Its length must match
    /// the ceiling's.
    pub fn set_led_database(&mut self, leds: LedDatabase) -> Result<()> {
        if leds.len() != self.ceiling.len() {
            return Err(Error::invalid("LED database", format!("holds {} LEDs but the ceiling has {}", leds.len(), self.ceiling.len())));
        }
        self.leds = leds;
        for b in &mut self.balls {
            b.filter.forget_led_correlations();
        }
        Ok(())
    }
    /// The LED database (autocalibration's estimates).
    pub fn led_database(&self) -> &LedDatabase {
        &self.leds
    }
    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }
    /// Counters.
    pub fn stats(&self) -> &TrackerStats {
        &self.stats
    }
    /// The filter's counters of ball `ball`.
    pub fn filter_stats(&self, ball: usize) -> Option<&UpdateStats> {
        self.balls.get(ball).map(|b| b.filter.stats())
    }
    /// The filter of ball `ball`.
    pub fn filter(&self, ball: usize) -> Option<&MultipleModelFilter> {
        self.balls.get(ball).map(|b| &b.filter)
    }
    /// Number of balls tracked.
    pub fn num_balls(&self) -> usize {
        self.balls.len()
    }

    /// The runtime camera model of ball `ball`.
    pub fn camera(&self, ball: usize) -> Option<&CameraModel> {
        self.balls.get(ball).map(|b| &b.camera)
    }
    /// Replace ball `ball`'s runtime camera model (e.g. with a site's bench calibration, §5.1,
    /// before the first step).
    pub fn set_camera(&mut self, ball: usize, camera: CameraModel) -> Result<()> {
        let n = self.balls.len();
        let b = self.balls.get_mut(ball).ok_or_else(|| Error::invalid("ball", format!("{ball} is not one of the tracker's {n} balls")))?;
        b.camera = camera;
        Ok(())
    }
    /// The ceiling (design positions) the tracker was built for.
    pub fn ceiling(&self) -> &Ceiling {
        &self.ceiling
    }
    /// The host's knowledge of the sensor electronics (AGC, timing).
    pub fn sensor(&self) -> &SensorParams {
        &self.sensor
    }

    /// One measurement cycle for the next ball in turn (round-robin, so each ball gets an equal
    /// share of the cycles, §4.3). Returns the estimate after it.
    ///
    /// It is [`Tracker::choose_request`], then the hardware, then [`Tracker::apply_measurement`]
    /// (or, with no candidate, one nominal cycle of waiting and [`Tracker::apply_no_candidate`]):
    /// a recording can drive the same filter path without hardware (issue 6, replay).
    pub fn step(&mut self, hw: &mut dyn Hardware) -> Result<Estimate> {
        let ball = self.turn;
        self.turn = (self.turn + 1) % self.balls.len();
        let now_s = hw.now_s();
        match self.choose_request(ball, now_s)? {
            Some(request) => {
                let m = hw.measure(&request)?;
                self.apply_measurement(now_s, &m)
            }
            None => {
                // Nothing to measure: let one nominal cycle pass so that time moves on.
                let nominal = sensor::cycle_duration_s(&self.sensor, &LedDrive { current_a: 1.0, integrations: 1 });
                hw.wait(nominal);
                self.apply_no_candidate(ball, hw.now_s())
            }
        }
    }

    /// The pose of ball `b` extrapolated to `now_s` (constant velocity, §5.3 eq. (2)).
    fn pose_at(b: &BallTracker, now_s: f64) -> Isometry3<f64> {
        let dt = (now_s - b.filter.time_s()).max(0.0);
        let est = b.filter.world_from_ball();
        let v = b.filter.velocity_m_per_s();
        let w = b.filter.angular_velocity_rad_per_s();
        Isometry3::from_parts(Translation3::from(est.translation.vector + v * dt), est.rotation * UnitQuaternion::from_scaled_axis(w * dt))
    }

    /// Selection for ball `ball` at hardware time `now_s` (§5.3): a view and the
    /// least-recently-used LED its footprint allows, driven by AGC (§5.2), recorded in the
    /// pulse-guard mirror. `None` when no view has a usable candidate.
    pub fn choose_request(&mut self, ball: usize, now_s: f64) -> Result<Option<MeasureRequest>> {
        let n_balls = self.balls.len();
        let Tracker { ceiling, sensor, leds, agc, guard, balls, .. } = self;
        let b = balls.get_mut(ball).ok_or_else(|| Error::invalid("ball", format!("{ball} out of range ({n_balls} balls)")))?;
        let pose_now = Self::pose_at(b, now_s);
        let ball_pos = pose_now.translation.vector;
        let mask = b.view_blocked_until_s.iter().enumerate().fold(0u32, |m, (i, &t)| if t > now_s { m | (1 << i) } else { m });
        b.selector.set_skip_views(mask);
        let half_side = 0.5 * b.camera.active_side_m(ViewId(0));
        let led_pos = |id: LedId| Point3::from(leds.get(id.0 as usize).map(|l| l.position_m).unwrap_or_default());
        let drive_for = |id: LedId| -> LedDrive { agc.drive_for(id.0 as usize, (led_pos(id).coords - ball_pos).norm()) };
        let flash_start = |drive: &LedDrive| now_s + sensor::led_on_offset_s(sensor, drive);
        let choice = b.selector.choose(&b.camera, &pose_now, ceiling, half_side, led_pos, |id| {
            let drive = drive_for(id);
            guard.earliest_start_s(id, sensor::led_on_time_s(sensor, &drive)) <= flash_start(&drive)
        });
        let Some(choice) = choice else { return Ok(None) };
        let drive = drive_for(choice.led);
        let on_time_s = sensor::led_on_time_s(sensor, &drive);
        let start_s = flash_start(&drive);
        guard.record(choice.led, drive.current_a, on_time_s, start_s)?;
        Ok(Some(MeasureRequest { ball: ball as u8, view: choice.view, led: choice.led, drive }))
    }

    /// Fuse one measurement `m`, the answer to `m.request` asked at hardware time `now_s`:
    /// AGC and LED-use bookkeeping, then the SCAAT update (§5.3, §5.4) or, for a reading not
    /// seen or saturated, a prediction to its time. Returns the estimate after it. This is all
    /// a measurement does to the tracker, so replaying a recording's measurements through it
    /// gives the recorded estimates bit for bit.
    pub fn apply_measurement(&mut self, now_s: f64, m: &Measurement) -> Result<Estimate> {
        let n_balls = self.balls.len();
        let n_leds = self.ceiling.len();
        let Tracker { leds, agc, balls, stats, config, led_anchor_m, .. } = self;
        let ball = m.request.ball as usize;
        let b = balls.get_mut(ball).ok_or_else(|| Error::invalid("measurement ball", format!("{ball} out of range ({n_balls} balls)")))?;
        let led_index = m.request.led.0 as usize;
        if led_index >= n_leds {
            return Err(Error::invalid("measurement LED", format!("{led_index} out of range ({n_leds} LEDs)")));
        }
        let choice = Choice { view: m.request.view, led: m.request.led };
        let ball_pos = Self::pose_at(b, now_s).translation.vector;
        let half_side = 0.5 * b.camera.active_side_m(ViewId(0));
        stats.measurements += 1;
        b.selector.mark_used(choice.led, m.t_s);
        let led_position = leds.get(led_index).map(|l| l.position_m).unwrap_or_default();
        let distance_m = (led_position - ball_pos).norm();
        agc.update(led_index, distance_m, &m.request.drive, m.strength, matches!(m.outcome, Outcome::Saturated));

        let mut d2 = None;
        let mut d2_gated = false;
        let kind = match m.outcome {
            Outcome::Seen { uv_m, var_uv_m2 } => {
                b.view_misses[choice.view.index()] = 0;
                let led = leds.get_mut(led_index).ok_or_else(|| Error::invalid("led", "out of range"))?;
                b.filter.age_led(led, m.t_s - led.last_used_s);
                led.last_used_s = m.t_s;
                let obs = Observation { t_s: m.t_s, view: choice.view, uv_measured_m: uv_m, var_uv_m2 };
                let anchor = led_anchor_m[led_index].get_or_insert(ball_pos);
                // Only a ball in lock refines the LED map: a pose that is not trusted must not be
                // written into it.
                let refine = b.locked
                    && (ball_pos - *anchor).norm() >= config.autocal_min_baseline_m
                    && Self::position_std(&b.filter) <= config.autocal_max_position_std_m;
                match b.filter.update_led(&obs, &b.camera, led_index as u32, led, half_side, refine) {
                    UpdateOutcome::Updated { mahalanobis2 } => {
                        d2 = Some(mahalanobis2);
                        if config.lock.max_geometry_position_std_m > 0.0 && config.lock.max_geometry_position_std_m.is_finite() {
                            let pose = b.filter.world_from_ball();
                            let floor = config.filter.measurement_variance_floor_m2;
                            let r_m2 = nalgebra::Matrix2::new(var_uv_m2[0] + floor, 0.0, 0.0, var_uv_m2[1] + floor);
                            let led_cov_m2 = nalgebra::Matrix3::identity() * config.lock.geometry_led_sigma_m.powi(2);
                            b.geometry.record(m.t_s, choice.view.0, led_index as u32, &b.camera.view_matrix(choice.view), &pose.rotation, &pose.translation.vector, &led.position_m, &led_cov_m2, &r_m2);
                        }
                        StepKind::Updated
                    }
                    UpdateOutcome::Rejected(r) => {
                        if r == Rejection::Gate {
                            d2_gated = true;
                        }
                        StepKind::Rejected(r)
                    }
                }
            }
            Outcome::NotSeen => {
                stats.not_seen += 1;
                b.geometry.forget_view(choice.view.0);
                let v = choice.view.index();
                b.view_misses[v] = b.view_misses[v].saturating_add(1);
                if b.view_misses[v] >= BLOCKED_AFTER_MISSES {
                    b.view_misses[v] = 0;
                    b.view_blocked_until_s[v] = m.t_s + BLOCKED_VIEW_HOLD_S;
                }
                b.filter.predict(m.t_s);
                StepKind::NotSeen
            }
            Outcome::Saturated => {
                stats.saturated += 1;
                b.filter.predict(m.t_s);
                StepKind::Saturated
            }
        };
        let lepd = (kind == StepKind::Updated).then(|| crate::ball::geometry::VIEW_TOPOLOGY[choice.view.index()].1 as u8);
        let nis = if d2_gated { Some(config.filter.gate_chi2) } else { d2 };
        Self::track_lock(b, config, stats, true, lepd, nis, m.t_s);
        if b.locked && kind == StepKind::Updated {
            b.last_good = Some(b.filter.world_from_ball());
            b.last_good_t_s = m.t_s;
            b.last_good_velocity_m_per_s = b.filter.velocity_m_per_s();
        }
        Ok(Self::estimate(b, ball, m.t_s, kind, Some(choice), d2))
    }

    /// A cycle in which ball `ball` had no candidate LED and time moved on to `t_s`: predict to
    /// it and count the failure (§5.3).
    pub fn apply_no_candidate(&mut self, ball: usize, t_s: f64) -> Result<Estimate> {
        let n_balls = self.balls.len();
        let Tracker { balls, stats, config, .. } = self;
        let b = balls.get_mut(ball).ok_or_else(|| Error::invalid("ball", format!("{ball} out of range ({n_balls} balls)")))?;
        stats.no_candidate += 1;
        b.filter.predict(t_s);
        Self::track_lock(b, config, stats, false, None, None, t_s);
        Ok(Self::estimate(b, ball, t_s, StepKind::NoCandidate, None, None))
    }

    /// The lock monitor after one cycle (see [`LockParams`]): whether a measurement was
    /// `attempted`, `lepd` of an accepted update, the innovation statistic of a measurement that
    /// reached the gate, the estimate's time.
    #[allow(clippy::too_many_arguments)]
    fn track_lock(b: &mut BallTracker, config: &TrackerConfig, stats: &mut TrackerStats, attempted: bool, lepd: Option<u8>, nis: Option<f64>, t_s: f64) {
        let std = Self::position_std(&b.filter);
        let lock = &config.lock;
        let coast = Self::coasting_std(&b.filter);
        b.monitor.record(lock, config.filter.gate_chi2, attempted, lepd, nis, coast, std);
        let geometry = if lock.max_geometry_position_std_m > 0.0 && lock.max_geometry_position_std_m.is_finite() {
            b.geometry.expire_before(t_s - lock.geometry_window_s);
            b.geometry.position_std_m()
        } else {
            0.0
        };
        b.geometry_std_m = geometry;
        // A fresh filter has read nothing yet: the criterion starts one window after it.
        let judged = if t_s >= b.geometry_from_s { geometry } else { 0.0 };
        let loss = b.monitor.loss(lock, std, coast, judged);
        // Every way back into lock also needs the σ levelled off (LockParams::relock_max_std_rise).
        let levelled = b.monitor.std_levelled(lock);
        if !b.locked {
            stats.time_unlocked_s += (t_s - b.last_event_s).max(0.0);
        }
        b.last_event_s = t_s;
        match (b.locked, loss) {
            (true, Some(l)) => {
                b.locked = false;
                b.loss = Some(l);
                b.lost_lock += 1;
                stats.lost_lock += 1;
                match l {
                    LockLoss::Coasting => stats.lost_lock_coasting += 1,
                    LockLoss::Uncertain => stats.lost_lock_uncertain += 1,
                    LockLoss::Geometry => stats.lost_lock_geometry += 1,
                    LockLoss::Innovations => stats.lost_lock_innovations += 1,
                    _ => stats.lost_lock_misses += 1,
                }
                b.monitor.reset_probation();
                // Lost to uncertainty alone: follow the filter (degraded) instead of re-acquiring.
                if matches!(l, LockLoss::Coasting | LockLoss::Uncertain | LockLoss::Geometry) && std <= lock.degraded_max_position_std_m {
                    b.degraded = true;
                    b.loss = Some(LockLoss::Degraded);
                }
            }
            (true, None) => {}
            (false, loss) if b.fresh => {
                // A fresh filter: given up when it is lost for real (to acquisition, or to the
                // probation below without it); locked once it has passed the probation with
                // every criterion clear, the geometry judged over a whole window.
                if b.monitor.lost_for_real(lock) || !std.is_finite() {
                    b.fresh = false;
                    b.loss = loss.or(Some(LockLoss::Uncertain));
                    b.monitor.reset_probation();
                } else if loss.is_none() && t_s >= b.geometry_from_s && levelled && b.monitor.probation_passed(lock) {
                    b.fresh = false;
                    b.locked = true;
                    b.loss = None;
                } else {
                    if loss.is_some() {
                        b.monitor.reset_probation();
                    }
                    b.loss = Some(LockLoss::Recovering);
                }
            }
            (false, loss) if b.degraded => {
                // Degraded: given up (to acquisition) when the filter is lost for real; locked
                // again after the probation once it is certain enough.
                let diverged = b.monitor.lost_for_real(lock) || std > lock.degraded_max_position_std_m || !std.is_finite();
                if diverged {
                    b.degraded = false;
                    b.loss = loss.or(Some(LockLoss::Uncertain));
                    b.monitor.reset_probation();
                } else if loss.is_none() && levelled && (!b.relock_by_acquisition || std <= lock.relock_max_position_std_m) && b.monitor.probation_passed(lock) {
                    b.degraded = false;
                    b.locked = true;
                    b.loss = None;
                    stats.relocked_by_probation += 1;
                } else {
                    if loss.is_some() {
                        b.monitor.reset_probation();
                    }
                    b.loss = Some(LockLoss::Degraded);
                }
            }
            (false, Some(l)) => {
                if b.loss != Some(LockLoss::NotAcquired) {
                    b.loss = Some(l);
                }
                b.monitor.reset_probation();
            }
            (false, None) => {
                // With acquisition in use, lock once lost comes back only through acquisition
                // (or, degraded, after the probation above); without it, only after the probation.
                if !b.relock_by_acquisition && levelled && b.monitor.probation_passed(lock) {
                    b.locked = true;
                    b.loss = None;
                    stats.relocked_by_probation += 1;
                } else if b.loss != Some(LockLoss::NotAcquired) {
                    b.loss = Some(LockLoss::Recovering);
                }
            }
        }
    }

    fn position_std(filter: &MultipleModelFilter) -> f64 {
        let p = filter.covariance();
        (0..3).map(|i| p[(i, i)]).fold(0.0f64, f64::max).sqrt()
    }

    /// The position σ the coasting criterion watches: the largest over the multiple-model
    /// filter's models. While no reading arrives nothing tells the models apart, and a ball that
    /// was still may have started to move: the honest bound on how far it went unobserved is
    /// the most dynamic model's, not the mixture's (which keeps the weight the still models had).
    fn coasting_std(filter: &MultipleModelFilter) -> f64 {
        filter.models().iter().map(|m| (0..3).map(|i| m.covariance()[(i, i)]).fold(0.0f64, f64::max)).fold(0.0f64, f64::max).sqrt()
    }

    fn estimate(b: &BallTracker, ball: usize, t_s: f64, kind: StepKind, choice: Option<Choice>, mahalanobis2: Option<f64>) -> Estimate {
        Estimate { t_s, ball: ball as u8, world_from_ball: b.filter.world_from_ball(), kind, choice, locked: b.locked, position_std_m: Self::position_std(&b.filter), lock_loss: b.loss, geometry_position_std_m: b.geometry_std_m, mahalanobis2 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ball::HiBall;

    /// A cycle with no candidate LED measures nothing: a long run of them is not a run of misses
    /// (the coasting σ growth still bounds it); the same number of measured failures is.
    #[test]
    fn no_candidate_cycles_are_not_misses() {
        let p = LockParams::default();
        let gate = FilterParams::default().gate_chi2;
        let mut m = LockMonitor::new(&p, 1e-3);
        for _ in 0..(3 * p.max_failures_in_a_row) {
            m.record(&p, gate, false, None, None, 1e-3, 1e-3);
        }
        assert_eq!(m.loss(&p, 1e-3, 1e-3, 0.0), None);
        for _ in 0..p.max_failures_in_a_row {
            m.record(&p, gate, true, None, None, 1e-3, 1e-3);
        }
        assert_eq!(m.loss(&p, 1e-3, 1e-3, 0.0), Some(LockLoss::Misses));
        // Weak geometry trips on its own, and an infinite (undetermined) one too; off at 0.
        let m = LockMonitor::new(&p, 1e-3);
        assert_eq!(m.loss(&p, 1e-3, 1e-3, 0.5 * p.max_geometry_position_std_m), None);
        assert_eq!(m.loss(&p, 1e-3, 1e-3, 2.0 * p.max_geometry_position_std_m), Some(LockLoss::Geometry));
        assert_eq!(m.loss(&p, 1e-3, 1e-3, f64::INFINITY), Some(LockLoss::Geometry));
        let off = LockParams { max_geometry_position_std_m: 0.0, ..p.clone() };
        assert_eq!(m.loss(&off, 1e-3, 1e-3, f64::INFINITY), None);
        // Coasting still trips without any measured cycle.
        let mut m = LockMonitor::new(&p, 1e-3);
        m.record(&p, gate, false, None, None, 3e-3, 3e-3);
        assert_eq!(m.loss(&p, 3e-3, 3e-3, 0.0), Some(LockLoss::Coasting));
    }

    /// The levelled-off rule of [`LockParams::relock_max_std_rise`]: a probation over which σ rose
    /// more than the tolerance is not levelled, a flat or falling one is, judged from the first
    /// to the last of the last `relock_min_updates` updates (the ring wraps), and a reset
    /// forgets them.
    #[test]
    fn a_rising_sigma_is_not_levelled_off() {
        let p = LockParams::default();
        let gate = FilterParams::default().gate_chi2;
        let n = p.relock_min_updates as usize;
        let run = |stds: &[f64]| {
            let mut m = LockMonitor::new(&p, stds[0]);
            for &s in stds {
                m.record(&p, gate, true, Some(0), Some(1.0), s, s);
            }
            m
        };
        let rising: Vec<f64> = (0..n).map(|k| 1e-3 * (1.0 + 0.3 * k as f64 / n as f64)).collect();
        let falling: Vec<f64> = rising.iter().rev().copied().collect();
        assert!(!run(&rising).std_levelled(&p));
        assert!(run(&falling).std_levelled(&p));
        assert!(run(&vec![1e-3; n]).std_levelled(&p));
        // Within the tolerance: levelled.
        let slight: Vec<f64> = (0..n).map(|k| 1e-3 * (1.0 + 0.5 * p.relock_max_std_rise * k as f64 / n as f64)).collect();
        assert!(run(&slight).std_levelled(&p));
        // Wrapped: a rise long ago, then 2 n flat updates.
        let mut m = run(&rising);
        for _ in 0..2 * n {
            m.record(&p, gate, true, Some(0), Some(1.0), 1.3e-3, 1.3e-3);
        }
        assert!(m.std_levelled(&p));
        // ... and a rise within the last n after a wrap.
        for k in 0..n {
            let s = 1.3e-3 * (1.0 + 0.3 * k as f64 / n as f64);
            m.record(&p, gate, true, Some(0), Some(1.0), s, s);
        }
        assert!(!m.std_levelled(&p));
        m.reset_probation();
        assert!(!m.std_levelled(&p), "nothing to judge after a reset");
        let off = LockParams { relock_max_std_rise: f64::INFINITY, ..p.clone() };
        let mut m = LockMonitor::new(&off, 1e-3);
        for &s in &rising {
            m.record(&off, gate, true, Some(0), Some(1.0), s, s);
        }
        assert!(m.std_levelled(&off));
    }

    /// Views in the skip mask are never chosen; with every view masked there is no choice.
    #[test]
    fn skipped_views_are_passed_over() {
        let ceiling = Ceiling::unc_default();
        let camera = CameraModel::pinhole(&HiBall::design());
        let (lo, hi) = ceiling.bounds_xy();
        let pose = Isometry3::translation(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 1.7);
        let half = 0.5 * camera.active_side_m(ViewId(0));
        let pos = |id: LedId| ceiling.led(id).position_m;
        let mut sel = Selector::new(ceiling.len(), 7, SelectParams::default());
        let mut seen = [false; NUM_VIEWS];
        for _ in 0..500 {
            if let Some(c) = sel.choose(&camera, &pose, &ceiling, half, pos, |_| true) {
                seen[c.view.index()] = true;
            }
        }
        let free: Vec<usize> = (0..NUM_VIEWS).filter(|&v| seen[v]).collect();
        assert!(free.len() >= 3, "{free:?}");
        let keep = free[1];
        sel.set_skip_views(!(1u32 << keep));
        for _ in 0..200 {
            let c = sel.choose(&camera, &pose, &ceiling, half, pos, |_| true).expect("the unmasked view has candidates");
            assert_eq!(c.view.index(), keep);
        }
        sel.set_skip_views(u32::MAX);
        assert!(sel.choose(&camera, &pose, &ceiling, half, pos, |_| true).is_none());
    }
}
