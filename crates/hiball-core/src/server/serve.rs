//! The simulator's closed loop in real time, every estimate published over VRPN (issue 6
//! item 2): the tracker drives a [`Lab`] and waits for the wall clock to reach each
//! measurement's simulated time, as it would wait for the hardware's measurement clock.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use super::vrpn::{TrackerReport, VrpnServer};
use crate::device::Hardware;
use crate::record::{Recorder, Tap};
use crate::sim::{start_tracker, Lab, RunOptions};
use crate::tracker::TrackerConfig;
use crate::{Error, Result};

/// What a real-time run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeSummary {
    /// Measurement cycles run (one estimate each).
    pub steps: u64,
    /// Estimates published (one VRPN Pos_Quat + Velocity each).
    pub published: u64,
    /// Simulated seconds covered.
    pub sim_duration_s: f64,
    /// Add this to a simulated time to get the Unix time put on its VRPN report, seconds.
    pub unix_from_sim_offset_s: f64,
    /// Largest lag of the loop behind the wall clock, seconds (0 if it always kept up).
    pub max_lag_s: f64,
    /// Estimates not published because their ball was not in lock.
    pub unlocked: u64,
}

/// Run the closed loop on `lab` for `opts.duration_s` simulated seconds (at most the lab's
/// paths), paced so that simulated time advances with the wall clock, and publish every
/// estimate on `server`: sensor = ball index, time = the measurement's time mapped to Unix
/// time, velocity and angular velocity from the filter (angular velocity turned from the
/// ball frame into the world frame). Stops early when `stop` is set.
pub fn serve_simulation(lab: &mut Lab, config: TrackerConfig, opts: &RunOptions, server: &VrpnServer, stop: &AtomicBool) -> Result<ServeSummary> {
    serve_simulation_recorded(lab, config, opts, server, stop, None)
}

/// [`serve_simulation`], recording every measurement and estimate on `recorder` when given
/// (issue 6 item 4; [`Recorder::begin`] is called here, [`Recorder::finish`] is the caller's).
pub fn serve_simulation_recorded(lab: &mut Lab, config: TrackerConfig, opts: &RunOptions, server: &VrpnServer, stop: &AtomicBool, mut recorder: Option<&mut Recorder>) -> Result<ServeSummary> {
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(Error::invalid("duration_s", format!("must be finite and > 0, got {}", opts.duration_s)));
    }
    let duration = opts.duration_s.min(lab.duration_s());
    let mut tracker = start_tracker(lab, config, opts)?;
    let t0 = lab.now_s();
    let end = t0 + duration;
    let wall0 = Instant::now();
    let unix0 = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
    let offset = unix0 - t0;
    if let Some(r) = recorder.as_deref_mut() {
        r.begin(&tracker, offset, None, serde_json::json!({ "command": "serve", "run_options": opts }))?;
    }
    let mut summary = ServeSummary { steps: 0, published: 0, sim_duration_s: 0.0, unix_from_sim_offset_s: offset, max_lag_s: 0.0, unlocked: 0 };
    while lab.now_s() < end && !stop.load(Ordering::Relaxed) {
        let mut tap = Tap::new(lab);
        let e = tracker.step(&mut tap)?;
        if let Some(r) = recorder.as_deref_mut() {
            r.record_step(&tap, &e, &tracker)?;
        }
        summary.steps += 1;
        // Wait for the wall clock to reach the measurement's time; sleep only when ahead by
        // more than a millisecond (the OS sleep granularity), else run on.
        let due = Duration::from_secs_f64((e.t_s - t0).max(0.0));
        let now = wall0.elapsed();
        if due > now + Duration::from_millis(1) {
            std::thread::sleep(due - now);
        } else if now > due {
            summary.max_lag_s = summary.max_lag_s.max((now - due).as_secs_f64());
        }
        // Never report a pose that is not in lock as tracked: VRPN has no "lost" flag, so an
        // unlocked estimate is simply not published.
        if !e.locked {
            summary.unlocked += 1;
            continue;
        }
        let Some(filter) = tracker.filter(e.ball as usize) else { continue };
        let q = e.world_from_ball.rotation;
        let w_world = q * filter.angular_velocity_rad_per_s();
        let v = filter.velocity_m_per_s();
        let p = e.world_from_ball.translation.vector;
        server.publish(&TrackerReport {
            sensor: e.ball as u16,
            t_unix_s: e.t_s + offset,
            position_m: [p.x, p.y, p.z],
            quat_xyzw: [q.i, q.j, q.k, q.w],
            velocity_m_per_s: [v.x, v.y, v.z],
            angular_velocity_rad_per_s: [w_world.x, w_world.y, w_world.z],
        })?;
        summary.published += 1;
        summary.sim_duration_s = e.t_s - t0;
    }
    if let Some(r) = recorder {
        r.snapshot_now(&tracker)?;
    }
    Ok(summary)
}
