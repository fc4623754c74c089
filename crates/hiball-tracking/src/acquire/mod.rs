//! Initial acquisition and reacquisition (paper §5.5): finding the pose from nothing.
//!
//! "We begin with an exhaustive LED scan of sufficiently fine granularity to ensure that the
//! central primary field of view is not missed. For the present ceiling, we flash every
//! thirteenth LED in sequence, and look for it with the central LEPD until we get a hit. Then, a
//! sufficiently large patch of LEDs, centered on the hit, is sampled to ensure that several of the
//! views of the central LEPD will be hit. The fields of view are disambiguated by using the
//! initial hits to estimate the yaw of the HiBall (rotation about vertical); finally,
//! more-selective measurements are used to refine the acquisition estimate sufficiently to switch
//! into tracking mode." (§5.5)
//!
//! The steps, each against the [`Hardware`] trait only (so they would drive a real CIB):
//! 1. **Scan** ([`AcquireParams::scan_stride`]): flash every 13th LED, reading the central LEPD
//!    (LEPD 0, under the top lens; its views are the top primary view 0 and the five secondary
//!    views through the side lenses, [`hiball_models::ball::geometry::VIEW_TOPOLOGY`]). A pass that finds nothing
//!    moves the offset by one, so after `stride` passes every LED has been tried.
//! 2. **Patch**: every LED within [`AcquireParams::patch_radius_m`] of the hit is flashed, nearest
//!    first, read by the same LEPD. Hits are grouped into clusters on the ceiling (one cluster per
//!    view: the views of LEPD 0 look 34° apart, a metre or more apart on the ceiling).
//!    Steps 3 and 4 run *during* the patch, as soon as its sightings can fix a pose
//!    ([`AcquireParams::min_sightings_to_fit`]) and again as more arrive: a moving ball is found
//!    before its sightings smear over its motion.
//! 3. **Disambiguate**: every injective assignment of clusters to the six views of LEPD 0 is a
//!    hypothesis. For each, orientation seeds (yaw every 30°; upright, tilted 15° six ways and 30°
//!    eight ways)
//!    give the position in closed form (least squares of the distances of the LEDs to the rays);
//!    the best seeds are refined by Levenberg–Marquardt over the 6-DoF pose on the angular
//!    residuals `unit(L − c) − d` (LED direction from the view's centre minus the ray of the
//!    measured coordinates, both world frame). The smallest residual wins; ties are broken by the
//!    next step.
//! 4. **Refine and verify**: a SCAAT filter starts from the hypothesis with a moderate covariance
//!    and takes *selective* measurements of all 26 views, chosen from the hypothesised pose exactly
//!    as in tracking (§5.3). A wrong hypothesis predicts LEDs that are not there (not seen) or not
//!    where they are (gated); a right one converges. The hypothesis is accepted once enough
//!    updates from enough LEPDs agree and the position standard deviation is small; then the
//!    tracker switches to tracking with that filter.
//!
//! Reacquisition after loss of lock ([`reacquire_near`]) first runs step 4 from the last good
//! pose with a wide covariance, then the full scan, repeating the local search until
//! [`AcquireParams::local_search_for_s`] after the last good pose. Until then the scan also
//! flashes, every [`AcquireParams::near_scan_every_s`], every LED within
//! [`AcquireParams::near_scan_radius_m`] across the ceiling of the last good position: where the
//! central LEPD's top view looks if the ball is still near there, whatever way it turned.
//!
//! Automatic gain control learns only from readings that saw their LED: a search's many
//! not-seen flashes say nothing about an LED's strength.
//!
//! The LED pulse limits (§4.2) are respected through a mirror of the ceiling's
//! [`PulseGuard`]: a flash that is not yet allowed waits.

use nalgebra::{Isometry3, Matrix3, Point3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};

use hiball_models::ball::geometry::VIEW_TOPOLOGY;
use hiball_models::ball::{CameraModel, ViewId, NUM_VIEWS};
use hiball_models::ceiling::{Ceiling, LedId, PulseGuard};
use hiball_models::device::{Hardware, MeasureRequest, Measurement, Outcome};
use crate::filter::{FilterParams, LedDatabase, Observation, ScaatFilter, UpdateOutcome};
use crate::select::{SelectParams, Selector};
use crate::lock::LockLoss;
#[cfg(doc)]
use crate::lock::LockState;
use hiball_models::sensor::{self, Agc, SensorParams};
use hiball_models::{Error, Result};

/// The LEPD the scan reads: LEPD 0, under the top (central) lens (§5.5 "the central LEPD").
pub const CENTRAL_LEPD: usize = 0;

/// The views that land on the central LEPD, in id order: the top primary view 0 and the five
/// secondary views through the side lenses.
pub fn central_views() -> Vec<ViewId> {
    (0..NUM_VIEWS).filter(|&v| VIEW_TOPOLOGY[v].1 == CENTRAL_LEPD).map(|v| ViewId(v as u8)).collect()
}

/// Acquisition tunables. Every field has a unit and a default with its reasoning.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcquireParams {
    /// Flash every `scan_stride`-th LED in the scan. Default 13, the paper's value for its
    /// ceiling (§5.5).
    pub scan_stride: usize,
    /// Distance assumed for automatic gain control while no pose is known, metres. Default 1.6 m:
    /// between a standing (≈1.3 m) and a crouching (≈2 m) ball under a 2.95 m ceiling.
    pub scan_distance_m: f64,
    /// Radius of the patch sampled around a hit, metres. Default 1.5 m: the secondary views of the
    /// central LEPD look 34° off the top axis, 0.9–1.3 m across the ceiling from the top view at
    /// standing to crouching height; the margin covers tilt.
    pub patch_radius_m: f64,
    /// Hits closer than this on the ceiling belong to one cluster (one view), metres. Default
    /// 0.3 m: a view's footprint is 0.13–0.3 m wide; two views of one LEPD are ≥ 0.7 m apart.
    pub cluster_gap_m: f64,
    /// At most this many clusters (the largest) enter the hypotheses. Default 4 (360
    /// assignments to the six views).
    pub max_clusters: usize,
    /// Number of seeds (at most 4 per view assignment, the best by their closed-form residual)
    /// refined by Levenberg–Marquardt. Default 64.
    pub lm_candidates: usize,
    /// Number of hypotheses verified by selective measurement before the scan resumes. Default 8
    /// (a wrong one usually fails within 20 cycles, 5 ms).
    pub verify_candidates: usize,
    /// A fitted hypothesis is kept only if its RMS angular residual is below this, radians.
    /// Default 20 mrad: LED installation errors of a few millimetres at 1.3–2 m give 1–3 mrad,
    /// and a ball turning at 30°/s turns ≈ 2° (35 mrad) during a 0.1 s patch, which smears the
    /// sightings; verification, not this threshold, rejects wrong hypotheses.
    pub max_fit_rms_rad: f64,
    /// Initial position standard deviation of the verifying filter, metres. Default 5 cm: a fit
    /// from a moving ball's smeared sightings is off by centimetres.
    pub verify_position_sigma_m: f64,
    /// ... and of its orientation, radians. Default 3°, for the same reason.
    pub verify_orientation_sigma_rad: f64,
    /// Position standard deviation of the local search after loss of lock, metres. Default 5 cm.
    pub local_position_sigma_m: f64,
    /// ... and orientation, radians. Default 3°.
    pub local_orientation_sigma_rad: f64,
    /// Velocity standard deviation of the verifying filter, m/s. Default 0.5 (someone walking).
    pub velocity_sigma_m_per_s: f64,
    /// Angular velocity standard deviation, rad/s. Default 1.0.
    pub angular_velocity_sigma_rad_per_s: f64,
    /// Accept after at least this many successful updates... Default 40.
    pub min_updates: u32,
    /// ... from at least this many different LEPDs... Default 3 (a pose from one LEPD's views
    /// alone is weakly determined).
    pub min_lepds: usize,
    /// ... once the position standard deviation (largest axis) has levelled off (fallen by under
    /// 5 % over the last 20 updates) below this, metres. Default
    /// 4 mm: the filter verifies against the LED database without refining it, so with LEDs
    /// known to 5 mm (the tracker's default prior) its position standard deviation levels off
    /// near 2.7 mm; a wrong hypothesis never gets there (its predicted LEDs are not seen).
    pub accept_position_std_m: f64,
    /// ... and the last `min_updates` measurement cycles had at most this fraction of misses and
    /// rejections. Default 0.3.
    pub max_failure_fraction: f64,
    /// ... and the mean squared Mahalanobis distance `rᵀS⁻¹r` of the last 20 measurements that
    /// reached the gate (a gated one counting as the gate's value) is at most this. Default 3
    /// (χ² with 2 degrees of freedom has mean 2; tracking measures 0.2–1.2): a filter that still
    /// lags a moving ball has a small covariance but large innovations (see docs/decisions.md,
    /// "Acquisition hands over only when the recent innovations are consistent").
    pub accept_max_mean_nis: f64,
    /// The scan and the patches skip an LED flashed less than this long ago, seconds. Default
    /// 0.1 s: about a patch's duration, so a patch seldom re-reads the scan's LEDs, and short
    /// enough that LEDs flashed while the views were blocked are tried again soon after they
    /// clear (see docs/decisions.md, "The scan retries an LED after 0.1 s and forgets sightings
    /// after 0.1 s").
    pub retry_after_s: f64,
    /// The views are disambiguated and hypotheses verified as soon as the patch has this many
    /// sightings (in at least two clusters)... Default 4: 8 constraints for the 6 degrees of
    /// freedom of the pose.
    pub min_sightings_to_fit: usize,
    /// ... and again after every this many new sightings, and at the end of the patch. Default
    /// 3. (Earlier fits cost verification cycles when wrong, ≈ 20 each; later ones let a moving
    /// ball's sightings smear.)
    pub refit_every: usize,
    /// Sightings older than this are dropped before the views are disambiguated, seconds.
    /// Default 0.1 s: one patch's sightings are fitted within ≈ 30 ms of the hit; older ones
    /// describe where a walking ball was (0.1 m away after 0.1 s at 1 m/s) and, in the largest
    /// clusters, outvote the fresh ones; a still ball loses nothing, its patch alone fixes the
    /// pose.
    pub max_sighting_age_s: f64,
    /// During reacquisition, repeat the local search every this many scan flashes. Default 100
    /// (≈ 15 ms of scanning; a local search that sees nothing costs 20 cycles).
    pub local_every: u32,
    /// The local search starts from the last good pose moved on at its velocity for at most
    /// this many seconds (a longer extrapolation at constant velocity is not trusted; the pose
    /// then stays where it got to). Default 1 s.
    pub local_for_s: f64,
    /// ... and goes on for this long after the last good pose's time, seconds: a ball that was
    /// blocked — hands over the lenses, a blackout (up to 2 s) — is most likely still
    /// near it when the LEDs come back, and its local search finds it in a few ms where the
    /// full scan needs up to ≈ 0.5 s. Costs ≈ 1/6 of the scan's cycles while it lasts (20 cycles
    /// per `local_every` flashes when nothing is seen). Default 5 s, chosen: longer than any
    /// blackout the scenarios promise to recover from within 0.5 s (see docs/decisions.md, "The
    /// local search goes on for 5 s after the last good pose, with a near scan of 0.4 m").
    pub local_search_for_s: f64,
    /// While the local search lasts, the scan also flashes every LED within this distance across
    /// the ceiling of the last good position (moved on as for the local search), nearest first,
    /// metres... Default 0.4 m: a stride-13 sweep flashes an LED the central LEPD sees only
    /// about half the time, and a ball blocked for a while is most likely still within this
    /// disc, whose ≈ 40 LEDs take ≈ 8 ms (see docs/decisions.md, "The local search goes on for
    /// 5 s after the last good pose, with a near scan of 0.4 m").
    pub near_scan_radius_m: f64,
    /// ... every this many seconds. Default 0.03 s, chosen: ≈ a quarter of the scan's time
    /// while nothing is found.
    pub near_scan_every_s: f64,
    /// Give a hypothesis up after this many verification cycles. Default 400 (≈ 0.1 s).
    pub max_verify_measurements: u32,
    /// Give the whole acquisition up after this many measurement cycles. Default 20,000 (a few
    /// seconds); the caller may start again.
    pub max_measurements: u32,
    /// ... or after this many seconds of device time, whichever comes first. The caller (the
    /// tracking loop) then reports the ball as not tracked, with the reason, and starts again
    /// where the scan stood ([`AcquireSummary::scan_next`]), so a ball out of the LEDs' reach
    /// is looked for without pause while each failed attempt costs at most this long. Default
    /// 0.5 s, chosen: longer than a cold start takes (0.08-0.3 s on the scenarios), short
    /// enough that the loop says twice a second that a ball is not tracked and why.
    pub max_duration_s: f64,
}

impl Default for AcquireParams {
    fn default() -> Self {
        AcquireParams {
            scan_stride: 13,
            scan_distance_m: 1.6,
            patch_radius_m: 1.5,
            cluster_gap_m: 0.3,
            max_clusters: 4,
            lm_candidates: 64,
            verify_candidates: 8,
            max_fit_rms_rad: 0.02,
            verify_position_sigma_m: 0.05,
            verify_orientation_sigma_rad: 3f64.to_radians(),
            local_position_sigma_m: 0.05,
            local_orientation_sigma_rad: 3f64.to_radians(),
            velocity_sigma_m_per_s: 0.5,
            angular_velocity_sigma_rad_per_s: 1.0,
            min_updates: 40,
            min_lepds: 3,
            accept_position_std_m: 4e-3,
            max_failure_fraction: 0.3,
            accept_max_mean_nis: 3.0,
            retry_after_s: 0.1,
            max_sighting_age_s: 0.1,
            min_sightings_to_fit: 4,
            refit_every: 3,
            local_every: 100,
            local_for_s: 1.0,
            local_search_for_s: 5.0,
            near_scan_radius_m: 0.4,
            near_scan_every_s: 0.03,
            max_verify_measurements: 400,
            max_measurements: 20_000,
            max_duration_s: 0.5,
        }
    }
}

impl AcquireParams {
    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        if self.scan_stride == 0 {
            return Err(Error::invalid("scan_stride", "must be at least 1"));
        }
        for (name, v) in [
            ("scan_distance_m", self.scan_distance_m),
            ("patch_radius_m", self.patch_radius_m),
            ("cluster_gap_m", self.cluster_gap_m),
            ("max_fit_rms_rad", self.max_fit_rms_rad),
            ("verify_position_sigma_m", self.verify_position_sigma_m),
            ("verify_orientation_sigma_rad", self.verify_orientation_sigma_rad),
            ("local_position_sigma_m", self.local_position_sigma_m),
            ("local_orientation_sigma_rad", self.local_orientation_sigma_rad),
            ("velocity_sigma_m_per_s", self.velocity_sigma_m_per_s),
            ("angular_velocity_sigma_rad_per_s", self.angular_velocity_sigma_rad_per_s),
            ("accept_position_std_m", self.accept_position_std_m),
            ("accept_max_mean_nis", self.accept_max_mean_nis),
            ("retry_after_s", self.retry_after_s),
            ("max_sighting_age_s", self.max_sighting_age_s),
            ("local_for_s", self.local_for_s),
            ("local_search_for_s", self.local_search_for_s),
            ("near_scan_every_s", self.near_scan_every_s),
            ("max_duration_s", self.max_duration_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(name, format!("must be finite and > 0, got {v}")));
            }
        }
        if !(0.0..=1.0).contains(&self.max_failure_fraction) {
            return Err(Error::invalid("max_failure_fraction", format!("must be in [0, 1], got {}", self.max_failure_fraction)));
        }
        if self.min_sightings_to_fit < 3 || self.refit_every == 0 {
            return Err(Error::invalid("min_sightings_to_fit", format!("must be at least 3 (and refit_every at least 1), got {} and {}", self.min_sightings_to_fit, self.refit_every)));
        }
        if !(self.near_scan_radius_m.is_finite() && self.near_scan_radius_m >= 0.0) {
            return Err(Error::invalid("near_scan_radius_m", format!("must be finite and >= 0 (0: off), got {}", self.near_scan_radius_m)));
        }
        if self.max_clusters == 0 || self.max_clusters > 6 {
            return Err(Error::invalid("max_clusters", format!("must be 1..=6 (LEPD 0 has six views), got {}", self.max_clusters)));
        }
        Ok(())
    }
}

/// What the acquisition needs of the tracker's state: the ceiling's design, the LED estimates,
/// the host's sensor knowledge, AGC and the mirror of the LED pulse limits, the ball's runtime
/// camera model and the filter's tunables.
pub struct AcquireContext<'a> {
    /// The ceiling (design positions and addresses).
    pub ceiling: &'a Ceiling,
    /// LED position estimates (autocalibration's, or the design).
    pub leds: &'a LedDatabase,
    /// The host's sensor parameters (timing, AGC).
    pub sensor: &'a SensorParams,
    /// Automatic gain control, shared with tracking.
    pub agc: &'a mut Agc,
    /// The mirror of the ceiling's pulse guard, shared with tracking.
    pub guard: &'a mut PulseGuard,
    /// The ball's runtime camera model.
    pub camera: &'a CameraModel,
    /// The tunables of the filter that will track.
    pub filter: &'a FilterParams,
    /// Which HiBall.
    pub ball: u8,
}

/// How an acquisition ended.
#[derive(Debug, Clone)]
pub struct AcquireReport {
    /// What happened: times, measurements, hits, hypotheses (its `locked` says whether a pose
    /// was acquired).
    pub summary: AcquireSummary,
    /// The filter to track with, converged on the acquired pose; `None` if acquisition failed.
    pub filter: Option<ScaatFilter>,
}

impl AcquireReport {
    /// Whether a pose was acquired.
    pub fn locked(&self) -> bool {
        self.filter.is_some()
    }
    /// Time from start to lock (or to giving up), seconds.
    pub fn duration_s(&self) -> f64 {
        self.summary.duration_s()
    }
}

/// A compact record of one acquisition, for logs and reports.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AcquireSummary {
    /// Which HiBall.
    pub ball: u8,
    /// Device time it started, seconds.
    pub started_s: f64,
    /// Device time it ended, seconds.
    pub ended_s: f64,
    /// Measurement cycles spent.
    pub measurements: u32,
    /// Scan hits.
    pub hits: u32,
    /// Hypotheses verified.
    pub hypotheses_verified: u32,
    /// Measurement cycles spent sampling patches around hits (part of `measurements`).
    pub patch_measurements: u32,
    /// Measurement cycles spent verifying hypotheses and local searches (part of
    /// `measurements`).
    pub verify_measurements: u32,
    /// The local search succeeded.
    pub local: bool,
    /// A pose was acquired.
    pub locked: bool,
    /// Where the scan sequence stood when it ended (flashes into the sequence of every
    /// `scan_stride`-th LED, offset by offset): the next acquisition of the ball may go on from
    /// there ([`acquire_resuming`]) instead of flashing the same LEDs again.
    pub scan_next: u32,
    /// The hypotheses verification rejected, by the lock monitor's reason.
    pub rejected: Rejections,
}

/// Hypotheses rejected by verification, counted by the reason ([`LockLoss`]) the lock monitor
/// gives a tracked ball in the same state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Rejections {
    /// The pose predicts no LED in any view ([`LockLoss::NoLedInView`]).
    pub no_led_in_view: u32,
    /// Too many of the recent cycles failed ([`LockLoss::Misses`]).
    pub misses: u32,
    /// The innovations disagree with the pose ([`LockLoss::Innovations`]).
    pub innovations: u32,
    /// The position σ never came under the acceptance bound ([`LockLoss::Uncertain`]).
    pub uncertain: u32,
    /// The budget ran out before the probation was passed ([`LockLoss::Recovering`]).
    pub unconverged: u32,
}

impl Rejections {
    /// Count one rejection for `why`.
    pub fn count(&mut self, why: LockLoss) {
        match why {
            LockLoss::NoLedInView => self.no_led_in_view += 1,
            LockLoss::Misses => self.misses += 1,
            LockLoss::Innovations => self.innovations += 1,
            LockLoss::Uncertain | LockLoss::Coasting | LockLoss::Degraded | LockLoss::Geometry => self.uncertain += 1,
            LockLoss::Recovering | LockLoss::NotAcquired => self.unconverged += 1,
        }
    }

    /// The filter of a passed verification; a rejection is counted.
    pub fn keep(&mut self, v: Verification) -> Option<ScaatFilter> {
        match v {
            Verification::Fresh(f) => Some(*f),
            Verification::Rejected(why) => {
                self.count(why);
                None
            }
        }
    }

    /// All rejections.
    pub fn total(&self) -> u32 {
        self.no_led_in_view + self.misses + self.innovations + self.uncertain + self.unconverged
    }
}

/// How a verification (§5.5's last step) ended, in the lock monitor's terms
/// ([`crate::tracker::LockState`]): a hypothesis that passes is handed over as a filter the
/// tracker starts in [`LockState::Fresh`]; one that fails is rejected with the reason the monitor
/// would give a tracked ball in its state.
#[derive(Debug, Clone)]
pub enum Verification {
    /// Passed: the converged filter, to be tracked as [`LockState::Fresh`].
    Fresh(Box<ScaatFilter>),
    /// Failed, and why.
    Rejected(LockLoss),
}

impl AcquireSummary {
    /// Time from start to lock (or to giving up), seconds.
    pub fn duration_s(&self) -> f64 {
        self.ended_s - self.started_s
    }
}

/// One central-LEPD sighting: the LED and the measured sensor coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// The LED flashed.
    pub led: LedId,
    /// Measured centroid on the central LEPD, metres (before the deviation table).
    pub uv_measured_m: [f64; 2],
}

/// A pose hypothesis from central-LEPD sightings.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    /// The fitted pose.
    pub world_from_ball: Isometry3<f64>,
    /// The view assigned to each cluster.
    pub views: Vec<ViewId>,
    /// RMS angular residual, radians.
    pub rms_rad: f64,
}

/// Flash `led` and read `view`'s LEPD with AGC's drive for `distance_m`, waiting first if the
/// pulse limits require it; the guard mirror records the flash and AGC learns from the result.
fn flash(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, view: ViewId, led: LedId, distance_m: f64, count: &mut u32) -> Result<Measurement> {
    let drive = ctx.agc.drive_for(led.0 as usize, distance_m);
    let on_s = sensor::led_on_time_s(ctx.sensor, &drive);
    let offset_s = sensor::led_on_offset_s(ctx.sensor, &drive);
    let earliest = ctx.guard.earliest_start_s(led, on_s);
    if !earliest.is_finite() {
        return Err(Error::invalid("led", format!("{} is not on the ceiling", led.0)));
    }
    let start = hw.now_s() + offset_s;
    if earliest > start {
        // 1 ns of slack: `now + offset` after the wait must not round below `earliest`.
        hw.wait(earliest - start + 1e-9);
    }
    let start = hw.now_s() + offset_s;
    ctx.guard.record(led, drive.current_a, on_s, start)?;
    let m = hw.measure(&MeasureRequest { ball: ctx.ball, view, led, drive })?;
    *count += 1;
    // AGC learns only from readings that saw the LED: during a search most flashes are not seen
    // because the LED is outside every view (or the views are blocked), which says nothing of its
    // strength — learning from them would drive every LED to full power and long integrations
    // (slower cycles, saturated sightings) by the time the ball is found.
    if !matches!(m.outcome, Outcome::NotSeen) {
        ctx.agc.update(led.0 as usize, distance_m, &drive, m.strength, matches!(m.outcome, Outcome::Saturated));
    }
    Ok(m)
}

fn led_position(leds: &LedDatabase, ceiling: &Ceiling, id: LedId) -> Point3<f64> {
    leds.get(id.0 as usize).map(|l| Point3::from(l.position_m)).unwrap_or_else(|| ceiling.led(id).position_m)
}

/// Group sightings into clusters of LEDs closer than `gap_m` on the ceiling (single linkage),
/// largest first; ties keep the order of the first sighting.
pub fn cluster_sightings(sightings: &[Sighting], positions_m: &[Point3<f64>], gap_m: f64) -> Vec<Vec<usize>> {
    let n = sightings.len();
    let mut label: Vec<usize> = (0..n).collect();
    fn root(l: &mut [usize], mut i: usize) -> usize {
        while l[i] != i {
            l[i] = l[l[i]];
            i = l[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            let d = positions_m[i].coords.xy() - positions_m[j].coords.xy();
            if d.norm() < gap_m {
                let (a, b) = (root(&mut label, i), root(&mut label, j));
                if a != b {
                    label[a.max(b)] = a.min(b);
                }
            }
        }
    }
    let mut clusters: Vec<(usize, Vec<usize>)> = Vec::new();
    for i in 0..n {
        let r = root(&mut label, i);
        match clusters.iter_mut().find(|(k, _)| *k == r) {
            Some((_, c)) => c.push(i),
            None => clusters.push((r, vec![i])),
        }
    }
    clusters.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.0.cmp(&b.0)));
    clusters.into_iter().map(|(_, c)| c).collect()
}

/// One ray: origin and direction in the ball frame, and the LED it points at (world).
#[derive(Clone, Copy)]
struct Ray {
    origin_in_ball: Vector3<f64>,
    dir_in_ball: Vector3<f64>,
    led_m: Vector3<f64>,
}

/// Angular residuals `unit(L − c) − d` (world frame) of `rays` for the pose `(R, p)`, written
/// into `out` (3 per ray). For small errors each is the angle, in radians, between the LED's
/// direction and the measured ray; an LED behind the view gives a residual near 2.
fn residuals(rays: &[Ray], r: &UnitQuaternion<f64>, p: &Vector3<f64>, out: &mut Vec<f64>) {
    out.clear();
    for ray in rays {
        let c = p + r * ray.origin_in_ball;
        let to_led = ray.led_m - c;
        let n = to_led.norm();
        let u = if n > 0.0 { to_led / n } else { Vector3::zeros() };
        let e = u - r * ray.dir_in_ball;
        out.extend_from_slice(&[e.x, e.y, e.z]);
    }
}

fn rms(rays: &[Ray], r: &UnitQuaternion<f64>, p: &Vector3<f64>, buf: &mut Vec<f64>) -> f64 {
    residuals(rays, r, p, buf);
    (buf.iter().map(|e| e * e).sum::<f64>() / rays.len().max(1) as f64).sqrt()
}

/// The position that puts every ray closest to its LED for a given orientation (closed form):
/// minimise `Σ |(I − d dᵀ)(L − R·o − p)|²`, `d = R·dir`. `None` if degenerate.
fn position_for(rays: &[Ray], r: &UnitQuaternion<f64>) -> Option<Vector3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for ray in rays {
        let d = r * ray.dir_in_ball;
        let pm = Matrix3::identity() - d * d.transpose();
        a += pm;
        b += pm * (ray.led_m - r * ray.origin_in_ball);
    }
    a.try_inverse().map(|inv| inv * b)
}

/// Levenberg–Marquardt over the 6-DoF pose (position, body-side rotation increment
/// `R ← R·exp(δφ)`) on [`residuals`], with a forward-difference Jacobian (a handful of rays, run
/// once per hypothesis; not a hot path). Returns the refined pose and its RMS residual.
fn levenberg_marquardt(rays: &[Ray], mut r: UnitQuaternion<f64>, mut p: Vector3<f64>) -> (UnitQuaternion<f64>, Vector3<f64>, f64) {
    let mut buf = Vec::new();
    let mut buf2 = Vec::new();
    let mut cost = { residuals(rays, &r, &p, &mut buf); buf.iter().map(|e| e * e).sum::<f64>() };
    let mut lambda = 1e-3;
    let apply = |r: &UnitQuaternion<f64>, p: &Vector3<f64>, d: &SVector<f64, 6>| (r * UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5])), p + Vector3::new(d[0], d[1], d[2]));
    for _ in 0..50 {
        residuals(rays, &r, &p, &mut buf);
        let m = buf.len();
        let mut jtj = SMatrix::<f64, 6, 6>::zeros();
        let mut jtr = SVector::<f64, 6>::zeros();
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(6);
        for k in 0..6 {
            let h = if k < 3 { 1e-6 } else { 1e-7 };
            let mut d = SVector::<f64, 6>::zeros();
            d[k] = h;
            let (r2, p2) = apply(&r, &p, &d);
            residuals(rays, &r2, &p2, &mut buf2);
            cols.push((0..m).map(|i| (buf2[i] - buf[i]) / h).collect());
        }
        for a in 0..6 {
            jtr[a] = (0..m).map(|i| cols[a][i] * buf[i]).sum();
            for b in a..6 {
                let v: f64 = (0..m).map(|i| cols[a][i] * cols[b][i]).sum();
                jtj[(a, b)] = v;
                jtj[(b, a)] = v;
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = jtj;
            for k in 0..6 {
                damped[(k, k)] += lambda * (jtj[(k, k)] + 1e-12);
            }
            let Some(chol) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = -chol.solve(&jtr);
            let (r2, p2) = apply(&r, &p, &step);
            residuals(rays, &r2, &p2, &mut buf2);
            let c2: f64 = buf2.iter().map(|e| e * e).sum();
            if c2 < cost {
                let small = step.norm() < 1e-10 || (cost - c2) < 1e-14 * cost.max(1e-30);
                r = r2;
                p = p2;
                cost = c2;
                lambda = (lambda * 0.3).max(1e-9);
                improved = true;
                if small {
                    return (r, p, (cost / rays.len() as f64).sqrt());
                }
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (r, p, (cost / rays.len().max(1) as f64).sqrt())
}

/// Seeds per view assignment kept for Levenberg–Marquardt (chosen: enough to leave a wrong
/// basin, few enough for 64 candidates to span many assignments).
const SEEDS_PER_ASSIGNMENT: usize = 4;

/// Disambiguate the views of the central LEPD and fit the pose (§5.5): every injective
/// assignment of the (at most `params.max_clusters` largest) clusters to the six views of the
/// central LEPD, seeded at 12 yaws × 15 tilts (upright; 15° six ways; 30° eight ways) with the
/// position in closed form, the best
/// `params.lm_candidates` refined by Levenberg–Marquardt. Hypotheses with an RMS residual under
/// `params.max_fit_rms_rad` and below the ceiling, best first. Needs at least two clusters (one
/// view alone leaves the pose weakly determined).
pub fn hypotheses(camera: &CameraModel, ceiling: &Ceiling, leds: &LedDatabase, sightings: &[Sighting], params: &AcquireParams) -> Vec<Hypothesis> {
    let positions: Vec<Point3<f64>> = sightings.iter().map(|s| led_position(leds, ceiling, s.led)).collect();
    let mut clusters = cluster_sightings(sightings, &positions, params.cluster_gap_m);
    clusters.truncate(params.max_clusters);
    if clusters.len() < 2 {
        return Vec::new();
    }
    let views = central_views();
    // Every injective assignment clusters → views.
    let k = clusters.len();
    let mut assignments: Vec<Vec<usize>> = Vec::new();
    let mut cur = Vec::with_capacity(k);
    fn rec(k: usize, n: usize, cur: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if cur.len() == k {
            out.push(cur.clone());
            return;
        }
        for v in 0..n {
            if !cur.contains(&v) {
                cur.push(v);
                rec(k, n, cur, out);
                cur.pop();
            }
        }
    }
    rec(k, views.len(), &mut cur, &mut assignments);

    let mut seeds: Vec<UnitQuaternion<f64>> = Vec::new();
    for iy in 0..12 {
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), iy as f64 * 30f64.to_radians());
        seeds.push(yaw);
        for (tilt_deg, directions) in [(15.0f64, 6), (30.0, 8)] {
            for it in 0..directions {
                let a = (it as f64 / directions as f64) * std::f64::consts::TAU;
                let axis = nalgebra::Unit::new_normalize(Vector3::new(a.cos(), a.sin(), 0.0));
                seeds.push(UnitQuaternion::from_axis_angle(&axis, tilt_deg.to_radians()) * yaw);
            }
        }
    }
    let top_m = ceiling.height_m() - 0.05;
    let make_rays = |assign: &[usize]| -> Vec<Ray> {
        let mut rays = Vec::new();
        for (c, &vi) in clusters.iter().zip(assign) {
            let view = views[vi];
            for &i in c {
                let uv = camera.ideal_from_measured(view, sightings[i].uv_measured_m);
                let (o, d) = camera.ray_in_ball(view, uv);
                rays.push(Ray { origin_in_ball: o.coords, dir_in_ball: d.into_inner(), led_m: positions[i].coords });
            }
        }
        rays
    };
    let mut buf = Vec::new();
    let mut seeded: Vec<(f64, usize, UnitQuaternion<f64>, Vector3<f64>)> = Vec::new();
    for (ai, assign) in assignments.iter().enumerate() {
        let rays = make_rays(assign);
        let mut mine: Vec<(f64, usize, UnitQuaternion<f64>, Vector3<f64>)> = Vec::new();
        for q in &seeds {
            let Some(p) = position_for(&rays, q) else { continue };
            if !p.z.is_finite() || p.z >= top_m {
                continue;
            }
            mine.push((rms(&rays, q, &p, &mut buf), ai, *q, p));
        }
        // The best few seeds of each assignment: the best seed alone can lie in the basin of a
        // wrong local minimum.
        mine.sort_by(|a, b| a.0.total_cmp(&b.0));
        seeded.extend(mine.into_iter().take(SEEDS_PER_ASSIGNMENT));
    }
    seeded.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    seeded.truncate(params.lm_candidates);
    let mut out: Vec<Hypothesis> = Vec::new();
    for (_, ai, q, p) in seeded {
        let rays = make_rays(&assignments[ai]);
        let (r, p, e) = levenberg_marquardt(&rays, q, p);
        if e <= params.max_fit_rms_rad && p.z < top_m && p.iter().all(|x| x.is_finite()) {
            out.push(Hypothesis {
                world_from_ball: Isometry3::from_parts(Translation3::from(p), r),
                views: assignments[ai].iter().map(|&v| views[v]).collect(),
                rms_rad: e,
            });
        }
    }
    out.sort_by(|a, b| a.rms_rad.total_cmp(&b.rms_rad));
    // Drop near-duplicates (different seeds converging on one pose).
    let mut unique: Vec<Hypothesis> = Vec::new();
    for h in out {
        let dup = unique.iter().any(|u| same_pose(&u.world_from_ball, &h.world_from_ball));
        if !dup {
            unique.push(h);
        }
    }
    unique
}

/// Refine and verify a pose hypothesis by selective measurements (§5.5's last step): a SCAAT
/// filter starts at `start` with position/orientation standard deviations `sigma_p_m`,
/// `sigma_phi_rad`, chooses LEDs for all 26 views from its own estimate as tracking does (§5.3)
/// and updates with them (the LED database is not changed). Returns the converged filter
/// ([`Verification::Fresh`]) once the acceptance rules of [`AcquireParams`] hold, or why the
/// hypothesis failed.
pub fn verify(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, start: &Isometry3<f64>, sigma_p_m: f64, sigma_phi_rad: f64, params: &AcquireParams, count: &mut u32) -> Result<Verification> {
    let p0 = ScaatFilter::diagonal_covariance(sigma_p_m, params.velocity_sigma_m_per_s, sigma_phi_rad, params.angular_velocity_sigma_rad_per_s);
    let mut filter = ScaatFilter::new(start, hw.now_s(), p0, ctx.filter.clone())?;
    let seed = 0xACC0_u64 ^ (ctx.ball as u64) ^ hw.now_s().to_bits();
    let mut selector = Selector::new(ctx.ceiling.len(), seed, SelectParams::default());
    let half_side = 0.5 * ctx.camera.active_side_m(ViewId(0));
    let mut lepds_seen = [false; 6];
    let mut updates = 0u32;
    let mut recent: std::collections::VecDeque<bool> = std::collections::VecDeque::new();
    let window = params.min_updates.max(1) as usize;
    let mut std_history: Vec<f64> = Vec::new();
    // The innovation statistics of the last measurements that reached the gate (a gated one
    // counts as the gate's value).
    const NIS_WINDOW: usize = 20;
    let gate = ctx.filter.gate_chi2;
    let mut nis_recent: std::collections::VecDeque<f64> = std::collections::VecDeque::with_capacity(NIS_WINDOW + 1);
    for _ in 0..params.max_verify_measurements {
        let pose = filter.world_from_ball();
        let ball_pos = pose.translation.vector;
        let now = hw.now_s();
        let leds = ctx.leds;
        let ceiling = ctx.ceiling;
        let (agc, guard, sp) = (&*ctx.agc, &*ctx.guard, ctx.sensor);
        let choice = selector.choose(ctx.camera, &pose, ceiling, half_side, |id| led_position(leds, ceiling, id), |id| {
            let d = agc.drive_for(id.0 as usize, (led_position(leds, ceiling, id).coords - ball_pos).norm());
            guard.earliest_start_s(id, sensor::led_on_time_s(sp, &d)) <= now + sensor::led_on_offset_s(sp, &d)
        });
        let Some(choice) = choice else {
            // Either the hypothesis predicts no visible LED at all (not this pose), or the few
            // LEDs it predicts were flashed so recently that the pulse limits (§4.2, 1:50
            // on:off) do not allow them yet — common near the ceiling's edge, where a ball sees
            // a dozen LEDs: then let one nominal cycle pass, as tracking does.
            let predicted = selector.choose(ctx.camera, &pose, ceiling, half_side, |id| led_position(leds, ceiling, id), |_| true);
            if predicted.is_none() {
                return Ok(Verification::Rejected(LockLoss::NoLedInView));
            }
            hw.wait(sensor::cycle_duration_s(ctx.sensor, &hiball_models::sensor::LedDrive { current_a: 1.0, integrations: 1 }));
            filter.predict(hw.now_s());
            continue;
        };
        let distance = (led_position(leds, ceiling, choice.led).coords - ball_pos).norm();
        let m = flash(ctx, hw, choice.view, choice.led, distance, count)?;
        selector.mark_used(choice.led, m.t_s);
        let ok = match m.outcome {
            Outcome::Seen { uv_m, var_uv_m2 } => {
                let mut led = ctx.leds.get(choice.led.0 as usize).cloned().ok_or_else(|| Error::invalid("led", "out of range"))?;
                let obs = Observation { t_s: m.t_s, view: choice.view, uv_measured_m: uv_m, var_uv_m2 };
                let outcome = filter.update_with(&obs, ctx.camera, &mut led, half_side, false);
                let d2 = match outcome {
                    UpdateOutcome::Updated { mahalanobis2 } => Some(mahalanobis2.min(gate)),
                    UpdateOutcome::Rejected(crate::filter::Rejection::Gate) => Some(gate),
                    UpdateOutcome::Rejected(_) => None,
                };
                if let Some(d2) = d2 {
                    nis_recent.push_back(d2);
                    if nis_recent.len() > NIS_WINDOW {
                        nis_recent.pop_front();
                    }
                }
                matches!(outcome, UpdateOutcome::Updated { .. })
            }
            _ => {
                filter.predict(m.t_s);
                false
            }
        };
        if ok {
            updates += 1;
            lepds_seen[VIEW_TOPOLOGY[choice.view.index()].1] = true;
        }
        recent.push_back(ok);
        if recent.len() > window {
            recent.pop_front();
        }
        let failures = recent.iter().filter(|&&x| !x).count();
        if recent.len() >= window.min(20) && failures as f64 > params.max_failure_fraction * recent.len() as f64 && failures >= 10 {
            return Ok(Verification::Rejected(LockLoss::Misses));
        }
        let p = filter.covariance();
        let std = (0..3).map(|i| p[(i, i)]).fold(0.0f64, f64::max).sqrt();
        if ok {
            std_history.push(std);
        }
        // Levelled off: the last 20 updates shrank the standard deviation by under 5 %, so more
        // measurements of this LED map would not make the pose much better.
        let levelled = std_history.len() > 20 && std >= 0.95 * std_history[std_history.len() - 21];
        if updates >= params.min_updates
            && recent.len() >= window
            && lepds_seen.iter().filter(|&&s| s).count() >= params.min_lepds
            && std <= params.accept_position_std_m
            && levelled
            && nis_recent.len() >= NIS_WINDOW
            && nis_recent.iter().sum::<f64>() <= params.accept_max_mean_nis * NIS_WINDOW as f64
        {
            return Ok(Verification::Fresh(Box::new(filter)));
        }
    }
    // The budget ran out: say which acceptance rule still failed, as the lock monitor would.
    let p = filter.covariance();
    let std = (0..3).map(|i| p[(i, i)]).fold(0.0f64, f64::max).sqrt();
    let why = if nis_recent.len() >= NIS_WINDOW && nis_recent.iter().sum::<f64>() > params.accept_max_mean_nis * NIS_WINDOW as f64 {
        LockLoss::Innovations
    } else if !(std <= params.accept_position_std_m) {
        LockLoss::Uncertain
    } else {
        LockLoss::Recovering
    };
    Ok(Verification::Rejected(why))
}

/// Two poses within 1 cm and 0.01 rad: the same hypothesis.
fn same_pose(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
    (a.translation.vector - b.translation.vector).norm() < 0.01 && a.rotation.angle_to(&b.rotation) < 0.01
}

/// Full acquisition from nothing (§5.5): scan, patch, disambiguate, refine, verify. Returns when
/// a pose is acquired or `params.max_measurements` cycles have been spent.
pub fn acquire(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, params: &AcquireParams) -> Result<AcquireReport> {
    acquire_from(ctx, hw, None, 0, params)
}

/// [`acquire`] or, with `last_good` (the last good pose, its device time in seconds and the
/// filter's velocity then in m/s), [`reacquire_moving`], with the scan going on from position
/// `scan_from` of its sequence (a previous attempt's [`AcquireSummary::scan_next`]): the
/// tracker's way of looking for a ball attempt after attempt, each bounded by
/// [`AcquireParams::max_duration_s`], without flashing the same LEDs first every time.
pub fn acquire_resuming(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, last_good: Option<(&Isometry3<f64>, f64, Vector3<f64>)>, scan_from: usize, params: &AcquireParams) -> Result<AcquireReport> {
    params.validate()?;
    let near = match last_good {
        Some((pose, t_s, v)) => {
            if !(t_s.is_finite() && v.iter().all(|x| x.is_finite())) {
                return Err(Error::invalid("acquire_resuming", "last good time and velocity must be finite"));
            }
            Some(Near { pose, t_s, velocity_m_per_s: v })
        }
        None => None,
    };
    acquire_from(ctx, hw, near, scan_from, params)
}

/// Where a local search starts: the last good pose, its device time (s) and the filter's velocity
/// then (m/s); each local search starts from the position extrapolated to its own time.
#[derive(Debug, Clone, Copy)]
struct Near<'a> {
    pose: &'a Isometry3<f64>,
    t_s: f64,
    velocity_m_per_s: Vector3<f64>,
}

impl Near<'_> {
    /// The last good pose moved on at its velocity to `now_s`, for at most `params.local_for_s`
    /// (a longer extrapolation at constant velocity is not trusted).
    fn at(&self, now_s: f64, params: &AcquireParams) -> Isometry3<f64> {
        let dt = (now_s - self.t_s).clamp(0.0, params.local_for_s);
        let mut pose = *self.pose;
        pose.translation.vector += self.velocity_m_per_s * dt;
        pose
    }
}

/// [`acquire`], and, if `near` is given (the last good pose after a loss of lock), a local
/// search from it first and again every `params.local_every` scan flashes.
fn acquire_from(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, near: Option<Near<'_>>, scan_from: usize, params: &AcquireParams) -> Result<AcquireReport> {
    params.validate()?;
    let started_s = hw.now_s();
    let mut report = AcquireReport {
        summary: AcquireSummary { ball: ctx.ball, started_s, ended_s: started_s, measurements: 0, hits: 0, hypotheses_verified: 0, patch_measurements: 0, verify_measurements: 0, local: false, locked: false, scan_next: 0, rejected: Rejections::default() },
        filter: None,
    };
    let n = ctx.ceiling.len();
    // When each LED was last flashed by the scan or a patch (a moving ball may see it later).
    let mut tried_at = vec![f64::NEG_INFINITY; n];
    let fresh = |tried_at: &[f64], i: usize, now: f64| now - tried_at[i] < params.retry_after_s;
    let mut sightings: Vec<Sighting> = Vec::new();
    let mut sighting_t_s: Vec<f64> = Vec::new();
    let central = ViewId(0);
    let stride = params.scan_stride;
    let scan_sequence = |n: usize, stride: usize| (0..stride).flat_map(move |offset| (offset..n).step_by(stride));
    let mut scan_order = scan_sequence(n, stride).skip(scan_from % n.max(1));
    let mut scan_pos = scan_from % n.max(1);
    let out_of_time = |hw: &dyn Hardware| hw.now_s() - started_s >= params.max_duration_s;
    let mut since_local = params.local_every;
    let mut local_tries = 0u32;
    // The near scan (AcquireParams::near_scan_radius_m): LEDs still to flash, and when it last began.
    let mut near_queue: std::collections::VecDeque<usize> = std::collections::VecDeque::new();
    let mut near_scanned_s = f64::NEG_INFINITY;
    let mut count = 0u32;
    // Hypotheses already verified (and failed): a later patch need not try them again.
    let mut verified: Vec<Isometry3<f64>> = Vec::new();
    'scan: loop {
        // 1. Scan: the next untried LED of the sequence, read by the central LEPD.
        let hit = loop {
            if count >= params.max_measurements || out_of_time(hw) {
                break 'scan;
            }
            // Every `local_every` scan flashes, look again near the last good pose (cheap when
            // nothing is seen: a verification gives up after 20 cycles).
            if let Some(near) = near {
                if since_local >= params.local_every && hw.now_s() - near.t_s <= params.local_search_for_s {
                    since_local = 0;
                    report.summary.hypotheses_verified += 1;
                    let before = count;
                    // Past the extrapolation's horizon, every other search starts from the last
                    // good pose itself (a ball that was standing or swaying is still near it).
                    local_tries += 1;
                    let pose = if hw.now_s() - near.t_s > params.local_for_s && local_tries % 2 == 0 { *near.pose } else { near.at(hw.now_s(), params) };
                    let found = verify(ctx, hw, &pose, params.local_position_sigma_m, params.local_orientation_sigma_rad, params, &mut count)?;
                    report.summary.verify_measurements += count - before;
                    let found = report.summary.rejected.keep(found);
                    if let Some(f) = found {
                        report.filter = Some(f);
                        report.summary.local = true;
                        break 'scan;
                    }
                }
                since_local += 1;
                // Every `near_scan_every_s`, every LED within `near_scan_radius_m` across the
                // ceiling of where the local search starts, nearest first.
                let now = hw.now_s();
                if params.near_scan_radius_m > 0.0 && near_queue.is_empty() && now - near_scanned_s >= params.near_scan_every_s && now - near.t_s <= params.local_search_for_s {
                    near_scanned_s = now;
                    let at = if now - near.t_s > params.local_for_s && local_tries % 2 == 0 { near.pose.translation.vector } else { near.at(now, params).translation.vector };
                    let r = params.near_scan_radius_m;
                    let mut disc: Vec<(f64, usize)> = Vec::new();
                    ctx.ceiling.for_each_led_in_box([at.x - r, at.y - r], [at.x + r, at.y + r], |id| {
                        let d = (ctx.ceiling.led(id).position_m.coords.xy() - at.xy()).norm();
                        if d <= r {
                            disc.push((d, id.0 as usize));
                        }
                    });
                    disc.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                    near_queue.extend(disc.into_iter().map(|(_, i)| i));
                }
            }
            let i = if let Some(i) = near_queue.pop_front() {
                i
            } else {
                let Some(i) = scan_order.next() else {
                    // Every LED tried without lock (the ball was blocked, or moved): start afresh.
                    verified.clear();
                    scan_order = scan_sequence(n, stride).skip(0);
                    scan_pos = 0;
                    continue;
                };
                scan_pos += 1;
                if fresh(&tried_at, i, hw.now_s()) {
                    continue;
                }
                i
            };
            tried_at[i] = hw.now_s();
            let m = flash(ctx, hw, central, LedId(i as u32), params.scan_distance_m, &mut count)?;
            match m.outcome {
                Outcome::Seen { uv_m, .. } => {
                    sightings.push(Sighting { led: LedId(i as u32), uv_measured_m: uv_m });
                    sighting_t_s.push(m.t_s);
                    break i;
                }
                Outcome::Saturated => break i,
                Outcome::NotSeen => {}
            }
        };
        report.summary.hits += 1;
        // 2. Patch around the hit, nearest first.
        let centre = ctx.ceiling.led(LedId(hit as u32)).position_m;
        let r = params.patch_radius_m;
        let mut patch: Vec<(f64, LedId)> = Vec::new();
        let now = hw.now_s();
        ctx.ceiling.for_each_led_in_box([centre.x - r, centre.y - r], [centre.x + r, centre.y + r], |id| {
            let d = (ctx.ceiling.led(id).position_m.coords.xy() - centre.coords.xy()).norm();
            if d <= r && !fresh(&tried_at, id.0 as usize, now) {
                patch.push((d, id));
            }
        });
        patch.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1 .0.cmp(&b.1 .0)));
        // 3. Disambiguate and fit; 4. verify the best few — as soon as the sightings can fix a
        // pose (two clusters, `min_sightings_to_fit` sightings), and again every
        // `refit_every` new sightings: a moving ball must not wait for the whole patch, whose
        // sightings would be smeared over its motion.
        let mut new_since_fit = 0usize;
        let patch_len = patch.len();
        for (k, (_, id)) in patch.into_iter().enumerate() {
            if count >= params.max_measurements || out_of_time(hw) {
                break 'scan;
            }
            tried_at[id.0 as usize] = hw.now_s();
            let before = count;
            let m = flash(ctx, hw, central, id, params.scan_distance_m, &mut count)?;
            report.summary.patch_measurements += count - before;
            if let Outcome::Seen { uv_m, .. } = m.outcome {
                sightings.push(Sighting { led: id, uv_measured_m: uv_m });
                sighting_t_s.push(m.t_s);
                new_since_fit += 1;
            }
            let last = k + 1 == patch_len;
            if (new_since_fit >= params.refit_every && sightings.len() >= params.min_sightings_to_fit) || (last && new_since_fit > 0) {
                new_since_fit = 0;
                let before = count;
                let found = fit_and_verify(ctx, hw, params, &mut sightings, &mut sighting_t_s, &mut verified, &mut report.summary, &mut count)?;
                report.summary.verify_measurements += count - before;
                if let Some(f) = found {
                    report.filter = Some(f);
                    break 'scan;
                }
            }
        }
    }
    report.summary.measurements = count;
    report.summary.scan_next = scan_pos as u32;
    report.summary.ended_s = hw.now_s();
    report.summary.locked = report.filter.is_some();
    Ok(report)
}

/// Steps 3 and 4 on the sightings so far: drop those older than `params.max_sighting_age_s`
/// (a moving ball was elsewhere), disambiguate and fit ([`hypotheses`]), and verify the best
/// `params.verify_candidates` not verified before. Returns the converged filter of the first
/// hypothesis that passes.
#[allow(clippy::too_many_arguments)]
fn fit_and_verify(
    ctx: &mut AcquireContext<'_>,
    hw: &mut dyn Hardware,
    params: &AcquireParams,
    sightings: &mut Vec<Sighting>,
    sighting_t_s: &mut Vec<f64>,
    verified: &mut Vec<Isometry3<f64>>,
    summary: &mut AcquireSummary,
    count: &mut u32,
) -> Result<Option<ScaatFilter>> {
    let oldest = hw.now_s() - params.max_sighting_age_s;
    let mut k = 0;
    sightings.retain(|_| {
        let keep = sighting_t_s[k] >= oldest;
        k += 1;
        keep
    });
    sighting_t_s.retain(|&t| t >= oldest);
    let hyps = hypotheses(ctx.camera, ctx.ceiling, ctx.leds, sightings, params);
    let mut tried = 0;
    for h in &hyps {
        if tried >= params.verify_candidates {
            break;
        }
        if verified.iter().any(|v| same_pose(v, &h.world_from_ball)) {
            continue;
        }
        tried += 1;
        verified.push(h.world_from_ball);
        summary.hypotheses_verified += 1;
        let found = verify(ctx, hw, &h.world_from_ball, params.verify_position_sigma_m, params.verify_orientation_sigma_rad, params, count)?;
        if let Some(f) = summary.rejected.keep(found) {
            return Ok(Some(f));
        }
    }
    Ok(None)
}

/// Reacquisition after loss of lock: first a local search — [`verify`] from the last good pose
/// `last_good` with the wide covariance of `params.local_*` — then the full [`acquire`], which
/// repeats the local search every `params.local_every` scan flashes (an occlusion that ends
/// mid-scan is then recovered locally).
pub fn reacquire_near(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, last_good: &Isometry3<f64>, params: &AcquireParams) -> Result<AcquireReport> {
    params.validate()?;
    let t_s = hw.now_s();
    acquire_from(ctx, hw, Some(Near { pose: last_good, t_s, velocity_m_per_s: Vector3::zeros() }), 0, params)
}

/// [`reacquire_near`] for a moving ball: each local search starts from the last good pose
/// `last_good` (device time `last_good_t_s`) moved on at the filter's velocity then,
/// `velocity_m_per_s` (m/s), to the search's time — where a ball that kept walking is now —
/// for at most `params.local_for_s` (back in lock within 0.5 s).
pub fn reacquire_moving(ctx: &mut AcquireContext<'_>, hw: &mut dyn Hardware, last_good: &Isometry3<f64>, last_good_t_s: f64, velocity_m_per_s: Vector3<f64>, params: &AcquireParams) -> Result<AcquireReport> {
    params.validate()?;
    if !(last_good_t_s.is_finite() && velocity_m_per_s.iter().all(|v| v.is_finite())) {
        return Err(Error::invalid("reacquire_moving", "last good time and velocity must be finite"));
    }
    acquire_from(ctx, hw, Some(Near { pose: last_good, t_s: last_good_t_s, velocity_m_per_s }), 0, params)
}
