//! Serving: the sinks that publish the product loop's estimates ([`hiball_tracking::session::run`],
//! which drives any [`hiball_models::device::Hardware`] — the simulator, an interface board, a
//! recording) and thin entry points that run the loop in real time with them.
//!
//! A sink is anything that takes estimates as they are made ([`EstimateSink`]): the VRPN server
//! ([`VrpnSink`]), the live viewer's feed ([`super::feed::ViewerFeed`]), a recorder
//! ([`RecorderSink`]). The loop calls each in order after every measurement cycle, with the
//! same [`Step`].

use std::io::Write;
use std::sync::atomic::AtomicBool;

use super::vrpn::{TrackerReport, VrpnServer};
use hiball_models::device::Hardware;
use hiball_io::record::Recorder;
pub use hiball_tracking::session::{EstimateSink, SessionOptions, Step};
use hiball_tracking::session::{self, SessionSummary};
use hiball_tracking::tracker::{Estimate, Tracker};
use hiball_models::Result;

/// What a real-time run did (the session's summary).
pub type ServeSummary = SessionSummary;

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
        let Some(report) = tracker_report(e, step.tracker, step.t_unix_s) else { return Ok(()) };
        // Stamped with the measurement's arrival, so that the server can measure latency when
        // asked to (`VrpnConfig::measure_latency`; free otherwise).
        match step.measurement {
            Some((_, arrived, _)) => self.server.publish_stamped(&report, arrived),
            None => self.server.publish(&report),
        }
    }
}

/// The VRPN report of estimate `e` made by `tracker`, stamped `t_unix_s`: sensor = ball index,
/// velocity and angular velocity from the ball's filter (angular velocity turned from the ball
/// frame into the world frame); `None` when the ball has no filter.
pub fn tracker_report(e: &Estimate, tracker: &Tracker, t_unix_s: f64) -> Option<TrackerReport> {
    let filter = tracker.filter(e.ball as usize)?;
    let q = e.world_from_ball.rotation;
    let w_world = q * filter.angular_velocity_rad_per_s();
    let v = filter.velocity_m_per_s();
    let p = e.world_from_ball.translation.vector;
    Some(TrackerReport {
        sensor: e.ball as u16,
        t_unix_s,
        position_m: [p.x, p.y, p.z],
        quat_xyzw: [q.i, q.j, q.k, q.w],
        velocity_m_per_s: [v.x, v.y, v.z],
        angular_velocity_rad_per_s: [w_world.x, w_world.y, w_world.z],
    })
}

/// Records every step's measurement and estimate, and LED database snapshots, on a
/// [`Recorder`]: [`Recorder::begin`] is called before the first step and a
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
    fn begin(&mut self, tracker: &Tracker, unix_from_sim_offset_s: f64, opts: &SessionOptions, notes: &serde_json::Value) -> Result<()> {
        let notes = serde_json::json!({ "command": self.command, "session": opts, "notes": notes });
        self.recorder.begin_session(tracker, unix_from_sim_offset_s, None, notes, opts.use_acquisition.then_some(&opts.acquire))
    }
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        // Acquisition's measurements first, in the order they were made: a replay serves them
        // again in that order (see `hiball_io::record::ReplayDevice`).
        for (t_request_s, _, m) in step.acquisition {
            self.recorder.record_acquisition(*t_request_s, m)?;
        }
        let measured = step.measurement.as_ref().map(|(t_request_s, _, m)| (*t_request_s, m));
        self.recorder.record(measured, step.estimate, step.tracker)
    }
    fn finish(&mut self, tracker: &Tracker, _summary: &ServeSummary) -> Result<()> {
        self.recorder.snapshot_now(tracker)
    }
}

/// Run the product loop on `hw` with `tracker` as `opts` say (set `opts.real_time` to pace it by
/// the wall clock), publishing every locked estimate on `server` (see [`VrpnSink`]). Stops
/// early when `stop` is set.
pub fn serve(hw: &mut dyn Hardware, tracker: &mut Tracker, opts: &SessionOptions, server: &VrpnServer, stop: &AtomicBool) -> Result<ServeSummary> {
    session::run(hw, tracker, opts, &mut [&mut VrpnSink::new(server)], stop, &serde_json::Value::Null)
}

/// [`serve()`], recording every measurement (acquisition's too) and estimate on `recorder`
/// ([`Recorder::begin_session`] is called here, [`Recorder::finish`] is the caller's).
pub fn serve_recorded<W: Write>(hw: &mut dyn Hardware, tracker: &mut Tracker, opts: &SessionOptions, server: &VrpnServer, stop: &AtomicBool, recorder: &mut Recorder<W>) -> Result<ServeSummary> {
    let mut vrpn = VrpnSink::new(server);
    session::run(hw, tracker, opts, &mut [&mut vrpn, &mut RecorderSink::new(recorder, "serve")], stop, &serde_json::Value::Null)
}
