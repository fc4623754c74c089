//! The tracking loop (paper §5.3): for each HiBall in turn, choose a view and an LED from the
//! current estimate, drive the LED by automatic gain control, ask the hardware for one
//! measurement, and fuse it with the SCAAT filter — one estimate after every measurement, stamped
//! with the measurement's time.
//!
//! The tracker sees only what real hardware gives ([`crate::device::Hardware`]): measurements,
//! signal strengths and timing, plus the ceiling's *design* LED positions. It runs unchanged
//! against the simulator, a CIB driver or a replay.

use nalgebra::{Isometry3, Point3, SMatrix, Translation3, UnitQuaternion};

use crate::acquire::{self, AcquireContext, AcquireParams, AcquireSummary};
use crate::ball::{CameraModel, ViewId};
use crate::ceiling::{Ceiling, LedId, PulseGuard};
use crate::device::{Hardware, MeasureRequest, Measurement, Outcome};
use crate::filter::{FilterParams, LedDatabase, Observation, Rejection, ScaatFilter, UpdateOutcome, UpdateStats, STATE_DIM};
use crate::select::{Choice, SelectParams, Selector};
use crate::sensor::{self, Agc, LedDrive, SensorParams};
use crate::{Error, Result};

/// When a ball is considered to have lost lock (§5.5: "the filter diverges and 'loses lock' as a
/// result of blocked sensor views, for example"). Recovery is the acquisition issue's; here loss
/// is detected, counted and reported.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LockParams {
    /// Lock is lost when the filter's position standard deviation (largest axis) exceeds this, m.
    /// Default 0.02 m: with views under 6° wide, a pose uncertain by centimetres no longer predicts
    /// which LEDs a view sees (§6.1.1).
    pub max_position_std_m: f64,
    /// Lock is lost after this many measurement cycles in a row without a successful update
    /// (not seen, saturated, rejected, no candidate). Default 400 (≈ 0.2 s at 2 kHz).
    pub max_failures_in_a_row: u32,
}

impl Default for LockParams {
    fn default() -> Self {
        LockParams { max_position_std_m: 0.02, max_failures_in_a_row: 400 }
    }
}

/// Everything the tracker is configured with.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// The SCAAT filter's tunables.
    pub filter: FilterParams,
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
    /// The normalised innovation squared `rᵀS⁻¹r` of the measurement fused (§5.3; chi-square with
    /// 2 degrees of freedom when the filter is consistent); NaN unless the step updated.
    pub innovation_mahalanobis2: f64,
}

/// Per-ball tracking state.
#[derive(Debug, Clone)]
struct BallTracker {
    filter: ScaatFilter,
    camera: CameraModel,
    selector: Selector,
    failures_in_a_row: u32,
    locked: bool,
    lost_lock: u32,
    // --- acquisition (issue 4, §5.5) ---
    /// Lock is regained only through acquisition ([`Tracker::acquire`]), never by the filter
    /// alone, so a diverged pose is never reported as tracked. Set by [`Tracker::new_unlocked`]
    /// and by every successful acquisition.
    relock_by_acquisition: bool,
    /// The pose of the last successful update while in lock: where the local search starts.
    last_good: Option<Isometry3<f64>>,
}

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
    /// host's knowledge of its sensor electronics (for AGC and timing).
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
        let mut balls = Vec::new();
        for (i, (camera, (pose, p0))) in cameras.into_iter().zip(initial).enumerate() {
            let filter = ScaatFilter::new(&pose, t0_s, p0, config.filter.clone())?;
            let selector = Selector::new(ceiling.len(), config.seed.wrapping_add(0x9E37_79B9_7F4A_7C15u64.wrapping_mul(i as u64 + 1)), config.select.clone());
            balls.push(BallTracker { filter, camera, selector, failures_in_a_row: 0, locked: true, lost_lock: 0, relock_by_acquisition: false, last_good: None });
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
            b.relock_by_acquisition = true;
        }
        Ok(t)
    }

    /// Whether ball `ball` is in lock (`false` for an unknown ball).
    pub fn is_locked(&self, ball: usize) -> bool {
        self.balls.get(ball).is_some_and(|b| b.locked)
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
        let Tracker { ceiling, sensor, leds, agc, guard, balls, config, acquisitions, .. } = self;
        let n_balls = balls.len();
        let b = balls.get_mut(ball).ok_or_else(|| Error::invalid("ball", format!("{ball} out of range ({n_balls} balls)")))?;
        let mut ctx = AcquireContext { ceiling, leds, sensor, agc, guard, camera: &b.camera, filter: &config.filter, ball: ball as u8 };
        let report = match b.last_good {
            Some(pose) => acquire::reacquire_near(&mut ctx, hw, &pose, params)?,
            None => acquire::acquire(&mut ctx, hw, params)?,
        };
        let summary = report.summary;
        if let Some(filter) = report.filter {
            b.filter = filter;
            b.locked = true;
            b.failures_in_a_row = 0;
            b.relock_by_acquisition = true;
            b.last_good = Some(b.filter.world_from_ball());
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
    pub fn filter(&self, ball: usize) -> Option<&ScaatFilter> {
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

        let mut innovation = f64::NAN;
        let kind = match m.outcome {
            Outcome::Seen { uv_m, var_uv_m2 } => {
                let led = leds.get_mut(led_index).ok_or_else(|| Error::invalid("led", "out of range"))?;
                b.filter.age_led(led, m.t_s - led.last_used_s);
                led.last_used_s = m.t_s;
                let obs = Observation { t_s: m.t_s, view: choice.view, uv_measured_m: uv_m, var_uv_m2 };
                let anchor = led_anchor_m[led_index].get_or_insert(ball_pos);
                let refine = (ball_pos - *anchor).norm() >= config.autocal_min_baseline_m
                    && Self::position_std(&b.filter) <= config.autocal_max_position_std_m;
                match b.filter.update_with(&obs, &b.camera, led, half_side, refine) {
                    UpdateOutcome::Updated { mahalanobis2 } => {
                        innovation = mahalanobis2;
                        StepKind::Updated
                    }
                    UpdateOutcome::Rejected(r) => StepKind::Rejected(r),
                }
            }
            Outcome::NotSeen => {
                stats.not_seen += 1;
                b.filter.predict(m.t_s);
                StepKind::NotSeen
            }
            Outcome::Saturated => {
                stats.saturated += 1;
                b.filter.predict(m.t_s);
                StepKind::Saturated
            }
        };
        Self::track_lock(b, config, stats, kind == StepKind::Updated);
        if b.locked && kind == StepKind::Updated {
            b.last_good = Some(b.filter.world_from_ball());
        }
        Ok(Self::estimate(b, ball, m.t_s, kind, Some(choice), innovation))
    }

    /// A cycle in which ball `ball` had no candidate LED and time moved on to `t_s`: predict to
    /// it and count the failure (§5.3).
    pub fn apply_no_candidate(&mut self, ball: usize, t_s: f64) -> Result<Estimate> {
        let n_balls = self.balls.len();
        let Tracker { balls, stats, config, .. } = self;
        let b = balls.get_mut(ball).ok_or_else(|| Error::invalid("ball", format!("{ball} out of range ({n_balls} balls)")))?;
        stats.no_candidate += 1;
        b.filter.predict(t_s);
        Self::track_lock(b, config, stats, false);
        Ok(Self::estimate(b, ball, t_s, StepKind::NoCandidate, None, f64::NAN))
    }

    fn track_lock(b: &mut BallTracker, config: &TrackerConfig, stats: &mut TrackerStats, success: bool) {
        b.failures_in_a_row = if success { 0 } else { b.failures_in_a_row.saturating_add(1) };
        let std = Self::position_std(&b.filter);
        let ok = std <= config.lock.max_position_std_m && b.failures_in_a_row < config.lock.max_failures_in_a_row;
        if b.locked && !ok {
            b.lost_lock += 1;
            stats.lost_lock += 1;
        }
        // With acquisition in use, lock once lost comes back only through acquisition.
        b.locked = ok && (b.locked || !b.relock_by_acquisition);
    }

    fn position_std(filter: &ScaatFilter) -> f64 {
        let p = filter.covariance();
        (0..3).map(|i| p[(i, i)]).fold(0.0f64, f64::max).sqrt()
    }

    fn estimate(b: &BallTracker, ball: usize, t_s: f64, kind: StepKind, choice: Option<Choice>, innovation_mahalanobis2: f64) -> Estimate {
        Estimate {
            t_s,
            ball: ball as u8,
            world_from_ball: b.filter.world_from_ball(),
            kind,
            choice,
            locked: b.locked,
            position_std_m: Self::position_std(&b.filter),
            innovation_mahalanobis2,
        }
    }
}
