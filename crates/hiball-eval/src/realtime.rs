//! What the real-time probes share (`bench_latency`, `load_churn`): the simulated lab paced to
//! the wall clock, and percentiles.

use std::time::{Duration, Instant};

use hiball::device::{Hardware, MeasureRequest, Measurement};
use hiball::sim::Lab;

/// The lab as hardware that answers no sooner than the wall clock reaches the lab's clock
/// (lab time `t0_s` at `wall0`), as a real board would.
pub struct Paced<'a> {
    /// The lab.
    pub lab: &'a mut Lab,
    /// Wall-clock instant of lab time `t0_s`.
    pub wall0: Instant,
    /// Lab time at `wall0`, seconds.
    pub t0_s: f64,
}

impl Paced<'_> {
    /// The wall-clock instant the lab's clock is due at.
    pub fn due(&self) -> Instant {
        self.wall0 + Duration::from_secs_f64((self.lab.now_s() - self.t0_s).max(0.0))
    }

    /// Sleep, never spin, until the lab's clock is due, so the pacing leaves the CPU to the
    /// server's threads; a late wake-up only delays the arrival stamp, which is taken after it.
    pub fn wait_for_clock(&self) {
        let due = self.due();
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
    }
}

impl Hardware for Paced<'_> {
    fn measure(&mut self, request: &MeasureRequest) -> hiball::Result<Measurement> {
        let m = self.lab.measure(request)?;
        self.wait_for_clock();
        Ok(m)
    }
    fn now_s(&self) -> f64 {
        self.lab.now_s()
    }
    fn wait(&mut self, dt_s: f64) {
        self.lab.wait(dt_s);
        self.wait_for_clock();
    }
}

/// The `p`-th percentile (0–100, nearest rank) of `sorted`; NaN when empty.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}
