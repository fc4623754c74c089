//! The simulator's closed loop in real time, every estimate handed to a list of sinks (issue 6
//! item 2): the tracker drives a [`Lab`] and waits for the wall clock to reach each
//! measurement's simulated time, as it would wait for the hardware's measurement clock.
//!
//! A sink is anything that takes estimates as they are made ([`EstimateSink`]): the VRPN server
//! ([`VrpnSink`]), the live viewer's feed ([`super::feed::ViewerFeed`]), a recorder
//! ([`RecorderSink`], issue 6 item 4). The loop calls each in order after every measurement
//! cycle, with the same [`Step`].

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use nalgebra::Isometry3;

use super::vrpn::{TrackerReport, VrpnServer};
use crate::device::{Hardware, Measurement};
use crate::record::{Recorder, Tap};
use crate::sim::{start_tracker, Lab, RunOptions};
use crate::tracker::{Estimate, Tracker, TrackerConfig};
use crate::{Error, Result};

/// What a real-time run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServeSummary {
    /// Measurement cycles run (one estimate each).
    pub steps: u64,
    /// Estimates in lock (the ones published over VRPN: one Pos_Quat + Velocity each).
    pub published: u64,
    /// Simulated seconds covered.
    pub sim_duration_s: f64,
    /// Add this to a simulated time to get the Unix time put on its reports, seconds.
    pub unix_from_sim_offset_s: f64,
    /// Largest lag of the loop behind the wall clock, seconds (0 if it always kept up).
    pub max_lag_s: f64,
    /// Estimates not in lock (withheld from VRPN, shown as such by the viewer).
    pub unlocked: u64,
    /// The run was stopped early by the stop flag.
    pub stopped: bool,
}

/// What the loop hands every sink after one measurement cycle.
#[derive(Clone, Copy)]
pub struct Step<'a> {
    /// The estimate just made.
    pub estimate: &'a Estimate,
    /// The tracker after the step (its filters, LED database and counters).
    pub tracker: &'a Tracker,
    /// `estimate.t_s` as Unix time, seconds.
    pub t_unix_s: f64,
    /// The simulator's true pose of the ball at the estimate's time, for scoring only (`None`
    /// from real hardware).
    pub truth: Option<Isometry3<f64>>,
    /// The measurement this step fused, if the cycle made one: the hardware time its request
    /// was made, the wall-clock instant it arrived at the host, and the measurement.
    pub measurement: Option<(f64, Instant, Measurement)>,
}

/// A consumer of estimates: called once per measurement cycle, in order, from the tracking
/// loop's thread, so it must not wait on the network (queue and return).
pub trait EstimateSink {
    /// Called once before [`EstimateSink::begin`] with the tracker as it is made, for a sink
    /// that sets it up (the LED database store loads the site's map into it). Default: nothing.
    fn prepare(&mut self, _tracker: &mut Tracker) -> Result<()> {
        Ok(())
    }
    /// Called once before the first step with the tracker as it starts and the offset that
    /// turns simulated into Unix time. Default: nothing.
    fn begin(&mut self, _tracker: &Tracker, _unix_from_sim_offset_s: f64, _opts: &RunOptions) -> Result<()> {
        Ok(())
    }
    /// Take one step's estimate. An error stops the run.
    fn publish(&mut self, step: &Step<'_>) -> Result<()>;
    /// Called once after the last step, with the tracker as it ends. Default: nothing.
    fn finish(&mut self, _tracker: &Tracker, _summary: &ServeSummary) -> Result<()> {
        Ok(())
    }
}

/// Publishes every locked estimate on a [`VrpnServer`]: sensor = ball index, time = the
/// measurement's time as Unix time, velocity and angular velocity from the filter (angular
/// velocity turned from the ball frame into the world frame). VRPN has no "lost" flag, so an
/// unlocked estimate is simply not published: a pose not in lock is never reported as tracked.
pub struct VrpnSink<'a> {
    server: &'a VrpnServer,
}

impl<'a> VrpnSink<'a> {
    /// A sink publishing on `server`.
    pub fn new(server: &'a VrpnServer) -> Self {
        VrpnSink { server }
    }
}

impl EstimateSink for VrpnSink<'_> {
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let e = step.estimate;
        if !e.locked {
            return Ok(());
        }
        let Some(filter) = step.tracker.filter(e.ball as usize) else { return Ok(()) };
        let q = e.world_from_ball.rotation;
        let w_world = q * filter.angular_velocity_rad_per_s();
        let v = filter.velocity_m_per_s();
        let p = e.world_from_ball.translation.vector;
        let report = TrackerReport {
            sensor: e.ball as u16,
            t_unix_s: step.t_unix_s,
            position_m: [p.x, p.y, p.z],
            quat_xyzw: [q.i, q.j, q.k, q.w],
            velocity_m_per_s: [v.x, v.y, v.z],
            angular_velocity_rad_per_s: [w_world.x, w_world.y, w_world.z],
        };
        // Stamped with the measurement's arrival, so that the server can measure latency when
        // asked to (`VrpnConfig::measure_latency`; free otherwise).
        match step.measurement {
            Some((_, arrived, _)) => self.server.publish_stamped(&report, arrived),
            None => self.server.publish(&report),
        }
    }
}

/// Records every step's measurement and estimate, and LED database snapshots, on a
/// [`Recorder`] (issue 6 item 4): [`Recorder::begin`] is called before the first step and a
/// last snapshot after the last; closing the file ([`Recorder::finish`]) is the caller's.
pub struct RecorderSink<'a, W: Write> {
    recorder: &'a mut Recorder<W>,
    command: &'static str,
}

impl<'a, W: Write> RecorderSink<'a, W> {
    /// A sink recording on `recorder`; `command` names the run in the file's metadata notes.
    pub fn new(recorder: &'a mut Recorder<W>, command: &'static str) -> Self {
        RecorderSink { recorder, command }
    }
}

impl<W: Write> EstimateSink for RecorderSink<'_, W> {
    fn begin(&mut self, tracker: &Tracker, unix_from_sim_offset_s: f64, opts: &RunOptions) -> Result<()> {
        self.recorder.begin(tracker, unix_from_sim_offset_s, None, serde_json::json!({ "command": self.command, "run_options": opts }))
    }
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let measured = step.measurement.as_ref().map(|(t_request_s, _, m)| (*t_request_s, m));
        self.recorder.record(measured, step.estimate, step.tracker)
    }
    fn finish(&mut self, tracker: &Tracker, _summary: &ServeSummary) -> Result<()> {
        self.recorder.snapshot_now(tracker)
    }
}

/// Run the closed loop on `lab` for `opts.duration_s` simulated seconds (at most the lab's
/// paths), paced so that simulated time advances with the wall clock, and publish every locked
/// estimate on `server` (see [`VrpnSink`]). Stops early when `stop` is set.
pub fn serve_simulation(lab: &mut Lab, config: TrackerConfig, opts: &RunOptions, server: &VrpnServer, stop: &AtomicBool) -> Result<ServeSummary> {
    serve_simulation_to(lab, config, opts, &mut [&mut VrpnSink::new(server)], stop)
}

/// [`serve_simulation`], recording every measurement and estimate on `recorder` when given
/// (issue 6 item 4; [`Recorder::begin`] is called here, [`Recorder::finish`] is the caller's).
pub fn serve_simulation_recorded<W: Write>(lab: &mut Lab, config: TrackerConfig, opts: &RunOptions, server: &VrpnServer, stop: &AtomicBool, recorder: Option<&mut Recorder<W>>) -> Result<ServeSummary> {
    let mut vrpn = VrpnSink::new(server);
    match recorder {
        Some(r) => serve_simulation_to(lab, config, opts, &mut [&mut vrpn, &mut RecorderSink::new(r, "serve")], stop),
        None => serve_simulation_to(lab, config, opts, &mut [&mut vrpn], stop),
    }
}

/// [`serve_simulation`] with any list of sinks: each gets every step, in the order given.
pub fn serve_simulation_to(lab: &mut Lab, config: TrackerConfig, opts: &RunOptions, sinks: &mut [&mut dyn EstimateSink], stop: &AtomicBool) -> Result<ServeSummary> {
    if !(opts.duration_s.is_finite() && opts.duration_s > 0.0) {
        return Err(Error::invalid("duration_s", format!("must be finite and > 0, got {}", opts.duration_s)));
    }
    let duration = opts.duration_s.min(lab.duration_s());
    let mut tracker = start_tracker(lab, config, opts)?;
    for sink in sinks.iter_mut() {
        sink.prepare(&mut tracker)?;
    }
    let t0 = lab.now_s();
    let end = t0 + duration;
    let wall0 = Instant::now();
    let unix0 = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0);
    let offset = unix0 - t0;
    for sink in sinks.iter_mut() {
        sink.begin(&tracker, offset, opts)?;
    }
    let mut summary = ServeSummary { steps: 0, published: 0, sim_duration_s: 0.0, unix_from_sim_offset_s: offset, max_lag_s: 0.0, unlocked: 0, stopped: false };
    while lab.now_s() < end {
        if stop.load(Ordering::Relaxed) {
            summary.stopped = true;
            break;
        }
        let (e, measurement) = {
            let mut tap = Tap::new(lab);
            let e = tracker.step(&mut tap)?;
            (e, tap.last)
        };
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
        if e.locked {
            summary.published += 1;
        } else {
            summary.unlocked += 1;
        }
        let step = Step { estimate: &e, tracker: &tracker, t_unix_s: e.t_s + offset, truth: Some(lab.truth().world_from_ball(e.ball, e.t_s)), measurement };
        for sink in sinks.iter_mut() {
            sink.publish(&step)?;
        }
        summary.sim_duration_s = e.t_s - t0;
    }
    for sink in sinks.iter_mut() {
        sink.finish(&tracker, &summary)?;
    }
    Ok(summary)
}
