//! The serve loop's LED database sink: saves the tracker's map into the site's
//! [`LedStore`] while tracking (every `save_interval_s` of device time)
//! and at exit — only maps that balls in lock made, each through the store's consistency check
//! (paper §5.4: autocalibration, kept across runs).
//!
//! "Only from balls in lock": the map changes only through accepted updates; the sink counts
//! the updates made while their ball was not in lock since the last save, and a save is skipped
//! (and its interval restarted) when there was any, so a map a diverging pose may have written
//! into is never offered. The NIS `rᵀS⁻¹r` of the updates in lock since the last save (at most
//! [`NIS_WINDOW`]) goes with each offer, for the check's innovation test.

use std::collections::VecDeque;

use hiball_tracking::session::{EstimateSink, Step};
use hiball_models::ball::CameraModel;
use hiball_tracking::filter::LedDatabase;
use hiball_io::site::{LedStore, Offer};
use hiball_tracking::tracker::Tracker;
use hiball_models::Result;

/// Most recent updates in lock whose NIS goes with an offer.
pub const NIS_WINDOW: usize = 2000;

/// What the sink did over a run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LedStoreReport {
    /// Maps saved as current.
    pub saved: u64,
    /// Candidates found worse and kept aside.
    pub rejected: u64,
    /// Saves skipped because a ball updated the map while not in lock.
    pub skipped_unlocked: u64,
    /// Offers with nothing new.
    pub unchanged: u64,
    /// The last rejection's reason.
    pub last_rejection: Option<String>,
}

/// Saves the map at intervals and at exit (see the module docs).
pub struct LedStoreSink {
    store: LedStore,
    last_save_t_s: Option<f64>,
    unlocked_updates: u64,
    nis: VecDeque<f64>,
    report: LedStoreReport,
}

impl LedStoreSink {
    /// A sink saving into `store`.
    pub fn new(store: LedStore) -> Self {
        LedStoreSink { store, last_save_t_s: None, unlocked_updates: 0, nis: VecDeque::new(), report: LedStoreReport::default() }
    }
    /// The map to start from: the store's current map (load it into the tracker before the run).
    pub fn initial_map(&self) -> Option<&LedDatabase> {
        self.store.current()
    }
    /// What it did.
    pub fn report(&self) -> &LedStoreReport {
        &self.report
    }

    fn try_save(&mut self, tracker: &Tracker, t_s: f64) -> Result<()> {
        self.last_save_t_s = Some(t_s);
        if self.unlocked_updates > 0 {
            self.report.skipped_unlocked += 1;
        } else {
            let nis: Vec<f64> = self.nis.iter().copied().collect();
            match self.store.offer(tracker.led_database(), &nis)? {
                Offer::Saved { .. } => self.report.saved += 1,
                Offer::Rejected { assessment, .. } => {
                    self.report.rejected += 1;
                    self.report.last_rejection = assessment.worse;
                }
                Offer::Unchanged => self.report.unchanged += 1,
            }
        }
        self.unlocked_updates = 0;
        self.nis.clear();
        Ok(())
    }
}

impl EstimateSink for LedStoreSink {
    fn prepare(&mut self, tracker: &mut Tracker) -> Result<()> {
        match self.store.current() {
            Some(db) => tracker.set_led_database(db.clone()),
            None => Ok(()),
        }
    }
    fn publish(&mut self, step: &Step<'_>) -> Result<()> {
        let e = step.estimate;
        if let Some(m) = e.mahalanobis2 {
            if e.locked {
                if self.nis.len() == NIS_WINDOW {
                    self.nis.pop_front();
                }
                self.nis.push_back(m);
            } else {
                self.unlocked_updates += 1;
            }
        }
        let start = *self.last_save_t_s.get_or_insert(e.t_s);
        let interval = self.store.options().save_interval_s;
        if interval > 0.0 && e.t_s - start >= interval {
            self.try_save(step.tracker, e.t_s)?;
        }
        Ok(())
    }
    fn finish(&mut self, tracker: &Tracker, _summary: &hiball_tracking::session::SessionSummary) -> Result<()> {
        let t = self.last_save_t_s.unwrap_or(0.0);
        self.try_save(tracker, t)
    }
}


/// Gives each ball the site's bench calibration (§5.1) before the first step: the camera model
/// of ball `i` is the site's `[[ball]]` `i`. Publishes nothing.
pub struct SiteCamerasSink {
    cameras: Vec<CameraModel>,
}

impl SiteCamerasSink {
    /// A sink setting these camera models, one per ball in order.
    pub fn new(cameras: Vec<CameraModel>) -> Self {
        SiteCamerasSink { cameras }
    }
}

impl EstimateSink for SiteCamerasSink {
    fn prepare(&mut self, tracker: &mut Tracker) -> Result<()> {
        for (i, c) in self.cameras.iter().enumerate() {
            tracker.set_camera(i, c.clone())?;
        }
        Ok(())
    }
    fn publish(&mut self, _step: &Step<'_>) -> Result<()> {
        Ok(())
    }
}
