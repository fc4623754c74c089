//! The site's LED database store (§5.4 autocalibration, kept across runs): the current map in
//! `leds.json`, the last few maps it replaced in `leds.history/`, and candidates that failed
//! their consistency check kept aside as `leds.rejected-<unix ms>.json`, never made current.
//!
//! Every file is written with [`hiball_models::error::write_atomic`] (exclusive create of a random
//! temporary name, fsync, rename, fsync of the directory), and a save writes the history copy of
//! the old map before the new one replaces it, so a process killed at any moment leaves a
//! current map that loads and is either the old map or the new one.
//!
//! **The consistency check** ([`assess`]) compares a candidate with the current map, per LED.
//! A candidate that refines the current map moves each LED by a step the current covariance
//! expects: if the current estimate `x₀` with covariance `P₀` is honest, the truth lies within
//! `P₀` of it, and a better estimate lies closer to the truth, so the step `d = x₁ − x₀` has
//! `dᵀ P₀⁻¹ d` of order χ²(3) (mean 3). The check counts the LEDs whose step exceeds the 99.9 %
//! point of χ²(3) (`moved_gate_chi2`, 16.27): for an honest refinement ≈ 0.1 % of the changed
//! LEDs, for a map corrupted by a diverged pose, a bad calibration or a run on another
//! installation, most of them. A candidate is **worse** when more than `max_moved_fraction`
//! of the LEDs it changed moved past the gate, or when the filter's recent readings disagree
//! with it: the mean normalised innovation squared `rᵀS⁻¹r` of the last accepted updates in
//! lock (χ²(2), mean 2, when the filter and the map are consistent) above `max_mean_nis`. It is
//! also refused whole if it holds another number of LEDs. LEDs the candidate did not change
//! (no new updates, same position) are not counted. What it cannot see: an error shared by the
//! map and the pose (a rigid shift of the whole map, which no reading can observe), and a slow
//! drift split into many small saves, each within its gate.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use hiball_models::error::write_atomic;
use hiball_tracking::filter::LedDatabase;
use hiball_models::identity::FileIdentity;
use hiball_models::{Error, Result};

/// Largest LED database file read, bytes (a 100,000-LED map is ≈ 25 MB).
pub const MAX_LED_DATABASE_BYTES: u64 = 64 << 20;
/// The history directory's name beside the current map (`leds.json` → `leds.history`).
fn history_dir_of(current: &Path) -> PathBuf {
    let stem = current.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "leds".into());
    current.with_file_name(format!("{stem}.history"))
}

/// The store's options (`[leds]` in `site.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LedStoreOptions {
    /// The current map's file name in the site directory. Default `leds.json`.
    pub file: String,
    /// Save while tracking every this many seconds of device time (0: only at exit). Default 10.
    pub save_interval_s: f64,
    /// Earlier maps kept in the history directory. Default 5.
    pub history: usize,
    /// Rejected candidates kept aside (the oldest are removed). Default 5.
    pub rejected: usize,
    /// The consistency check's gate on one LED's step, `dᵀ P₀⁻¹ d` (χ²(3); default 16.27, its
    /// 99.9 % point).
    pub moved_gate_chi2: f64,
    /// A candidate is worse when more than this fraction of the LEDs it changed moved past the
    /// gate. Default 0.05.
    pub max_moved_fraction: f64,
    /// ... or when the mean NIS of the recent updates in lock is above this (χ²(2) has mean 2).
    /// Default 4.
    pub max_mean_nis: f64,
    /// Updates in lock the NIS mean needs before it is used (fewer: not judged). Default 200.
    pub min_nis_updates: usize,
}

impl Default for LedStoreOptions {
    fn default() -> Self {
        LedStoreOptions { file: "leds.json".into(), save_interval_s: 10.0, history: 5, rejected: 5, moved_gate_chi2: 16.27, max_moved_fraction: 0.05, max_mean_nis: 4.0, min_nis_updates: 200 }
    }
}

impl LedStoreOptions {
    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        let p = Path::new(&self.file);
        if self.file.is_empty() || p.components().count() != 1 || p.is_absolute() {
            return Err(Error::invalid("file", format!("must be a plain file name in the site directory, got {:?}", self.file)));
        }
        if !(self.save_interval_s.is_finite() && self.save_interval_s >= 0.0) {
            return Err(Error::invalid("save_interval_s", format!("must be finite and >= 0, got {}", self.save_interval_s)));
        }
        if self.history > 1000 || self.rejected > 1000 {
            return Err(Error::invalid("history", "history and rejected must be at most 1000"));
        }
        for (k, v) in [("moved_gate_chi2", self.moved_gate_chi2), ("max_mean_nis", self.max_mean_nis)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(k, format!("must be finite and > 0, got {v}")));
            }
        }
        if !(0.0..=1.0).contains(&self.max_moved_fraction) {
            return Err(Error::invalid("max_moved_fraction", format!("must be in [0, 1], got {}", self.max_moved_fraction)));
        }
        Ok(())
    }
}

/// What the consistency check found ([`assess`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Assessment {
    /// LEDs the candidate changed (more updates or another position than the current map).
    pub changed: usize,
    /// ... of which moved past the gate.
    pub moved_past_gate: usize,
    /// Largest `dᵀ P₀⁻¹ d` over the changed LEDs.
    pub max_step_chi2: f64,
    /// Mean NIS of the recent updates in lock, when there were enough.
    pub mean_nis: Option<f64>,
    /// Why the candidate is worse (`None`: it is not).
    pub worse: Option<String>,
}

/// Compare `candidate` with `current` (see the module docs). `recent_nis` holds the NIS
/// `rᵀS⁻¹r` of the recent accepted updates in lock.
pub fn assess(current: &LedDatabase, candidate: &LedDatabase, recent_nis: &[f64], opts: &LedStoreOptions) -> Assessment {
    let mut a = Assessment { changed: 0, moved_past_gate: 0, max_step_chi2: 0.0, mean_nis: None, worse: None };
    if current.len() != candidate.len() {
        a.worse = Some(format!("it holds {} LEDs, the current map {}", candidate.len(), current.len()));
        return a;
    }
    for (c0, c1) in current.leds().iter().zip(candidate.leds()) {
        let d: Vector3<f64> = c1.position_m - c0.position_m;
        if c1.updates == c0.updates && d == Vector3::zeros() {
            continue;
        }
        a.changed += 1;
        let chi2 = match c0.covariance_m2.cholesky() {
            Some(ch) => d.dot(&ch.solve(&d)),
            None => f64::INFINITY,
        };
        let chi2 = if chi2.is_finite() { chi2 } else { f64::INFINITY };
        a.max_step_chi2 = a.max_step_chi2.max(chi2);
        if chi2 > opts.moved_gate_chi2 {
            a.moved_past_gate += 1;
        }
    }
    let finite: Vec<f64> = recent_nis.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.len() >= opts.min_nis_updates.max(1) {
        a.mean_nis = Some(finite.iter().sum::<f64>() / finite.len() as f64);
    }
    if a.changed > 0 && a.moved_past_gate as f64 > opts.max_moved_fraction * a.changed as f64 {
        a.worse = Some(format!(
            "{} of the {} LEDs it changed moved further than the current map's covariance allows (step dᵀP⁻¹d > {}; largest {:.1})",
            a.moved_past_gate, a.changed, opts.moved_gate_chi2, a.max_step_chi2
        ));
    } else if let Some(m) = a.mean_nis.filter(|m| *m > opts.max_mean_nis) {
        a.worse = Some(format!("the filter's recent readings disagree with it: mean normalised innovation {m:.2} > {} (χ²(2) has mean 2)", opts.max_mean_nis));
    }
    a
}

/// What [`LedStore::offer`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Offer {
    /// The candidate is the current map now (the old one went to the history).
    Saved {
        /// The current map's file.
        path: PathBuf,
        /// The check's figures.
        assessment: Assessment,
    },
    /// The candidate was found worse and kept aside; the current map is unchanged.
    Rejected {
        /// Where the candidate was written.
        path: PathBuf,
        /// The check's figures and its reason.
        assessment: Assessment,
    },
    /// Nothing changed since the current map: nothing written.
    Unchanged,
}

/// The store (see the module docs).
#[derive(Debug)]
pub struct LedStore {
    dir: PathBuf,
    path: PathBuf,
    history_dir: PathBuf,
    opts: LedStoreOptions,
    identity: FileIdentity,
    n_leds: usize,
    current: Option<LedDatabase>,
    seq: u64,
}

fn unix_ms() -> u128 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis()).unwrap_or(0)
}

impl LedStore {
    /// Open the store of the site in `dir` for a ceiling of `n_leds` LEDs whose files have
    /// `identity`: loads the current map, when there is one (refused when damaged, truncated or
    /// another ceiling's).
    pub fn open(dir: impl AsRef<Path>, opts: LedStoreOptions, identity: FileIdentity, n_leds: usize) -> Result<LedStore> {
        opts.validate()?;
        let dir = dir.as_ref().to_path_buf();
        let path = dir.join(&opts.file);
        let history_dir = history_dir_of(&path);
        let mut store = LedStore { dir, path, history_dir, opts, identity, n_leds, current: None, seq: 0 };
        store.remove_stale_temporaries();
        store.current = store.read_current()?;
        Ok(store)
    }

    fn read_current(&self) -> Result<Option<LedDatabase>> {
        if !self.path.exists() {
            return Ok(None);
        }
        let text = hiball_models::files::read_text(&self.path, "LED database", MAX_LED_DATABASE_BYTES)?;
        let (db, _) = LedDatabase::from_json_for(&text, &self.path.display().to_string(), &self.identity, Some(self.n_leds))?;
        Ok(Some(db))
    }

    /// The current map (as loaded or last saved).
    pub fn current(&self) -> Option<&LedDatabase> {
        self.current.as_ref()
    }
    /// The current map's file.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The history directory.
    pub fn history_dir(&self) -> &Path {
        &self.history_dir
    }
    /// The store's options.
    pub fn options(&self) -> &LedStoreOptions {
        &self.opts
    }

    /// Offer `candidate` (the tracker's map now) with the NIS of the recent updates in lock: it
    /// becomes current unless the consistency check finds it worse than the current map, in
    /// which case it is kept aside. With no current map yet, any candidate of the right size is
    /// saved.
    pub fn offer(&mut self, candidate: &LedDatabase, recent_nis: &[f64]) -> Result<Offer> {
        if candidate.len() != self.n_leds {
            return Err(Error::invalid("LED database", format!("holds {} LEDs but the ceiling has {}", candidate.len(), self.n_leds)));
        }
        let mut cand = candidate.clone();
        cand.set_identity(Some(self.identity.clone()));
        let assessment = match &self.current {
            Some(cur) => {
                let a = assess(cur, &cand, recent_nis, &self.opts);
                if a.changed == 0 {
                    return Ok(Offer::Unchanged);
                }
                a
            }
            None => assess(&cand, &cand, recent_nis, &self.opts),
        };
        let stamp = unix_ms();
        self.seq += 1;
        if assessment.worse.is_some() {
            let path = self.dir.join(format!("{}.rejected-{stamp:013}-{:04}.json", self.stem(), self.seq % 10_000));
            write_atomic(&path, cand.to_json().as_bytes())?;
            self.prune(&self.dir.clone(), &format!("{}.rejected-", self.stem()), self.opts.rejected)?;
            return Ok(Offer::Rejected { path, assessment });
        }
        // History first: the old map is safe before the new one replaces it.
        if self.path.exists() && self.opts.history > 0 {
            std::fs::create_dir_all(&self.history_dir).map_err(|e| Error::io(&self.history_dir, e))?;
            let old = std::fs::read(&self.path).map_err(|e| Error::io(&self.path, e))?;
            let h = self.history_dir.join(format!("{}-{stamp:013}-{:04}.json", self.stem(), self.seq % 10_000));
            write_atomic(&h, &old)?;
            self.prune(&self.history_dir.clone(), &format!("{}-", self.stem()), self.opts.history)?;
        }
        write_atomic(&self.path, cand.to_json().as_bytes())?;
        self.current = Some(cand);
        Ok(Offer::Saved { path: self.path.clone(), assessment })
    }

    /// Remove temporary files a killed writer left (`.NAME.tmp-*` of [`write_atomic`]); a site
    /// is written by one process at a time, so none of them is being written now.
    fn remove_stale_temporaries(&self) {
        for dir in [&self.dir, &self.history_dir] {
            let Ok(entries) = std::fs::read_dir(dir) else { continue };
            for e in entries.flatten() {
                let n = e.file_name().to_string_lossy().into_owned();
                if n.starts_with('.') && n.contains(".tmp-") && n.contains(&self.stem()) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    fn stem(&self) -> String {
        self.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "leds".into())
    }

    /// Keep the newest `keep` files of `dir` whose names start with `prefix` and end `.json`.
    fn prune(&self, dir: &Path, prefix: &str, keep: usize) -> Result<()> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, e))?
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(prefix) && n.ends_with(".json"))
            .collect();
        names.sort();
        let excess = names.len().saturating_sub(keep);
        for n in &names[..excess] {
            let p = dir.join(n);
            std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
        }
        Ok(())
    }

    /// The history's files, oldest first.
    pub fn history(&self) -> Result<Vec<PathBuf>> {
        if !self.history_dir.exists() {
            return Ok(Vec::new());
        }
        let mut v: Vec<PathBuf> = std::fs::read_dir(&self.history_dir)
            .map_err(|e| Error::io(&self.history_dir, e))?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "json"))
            .collect();
        v.sort();
        Ok(v)
    }
}
