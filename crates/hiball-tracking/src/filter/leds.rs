//! The LED database of online autocalibration (paper §5.4): per LED a position estimate and a 3×3
//! covariance, kept outside the HiBall filter and swapped into its augmented state for one cycle
//! at a time. Saved and loaded so that a restarted tracker keeps what it learned.
//!
//! File format (JSON, written atomically): `{"format": "hiball-led-database", "version": 1,
//! "leds": [{"position_m": [x, y, z], "covariance_m2": [xx, xy, xz, yy, yz, zz], "updates": n},
//! ...], "identity": {...}, "checksum": "fnv1a64:<hex>"}`; the checksum covers the serialised
//! `leds` array (and the identity, when there is one), so a file damaged anywhere is refused as a
//! whole, never half-read. `identity` ([`hiball_models::identity::FileIdentity`]) says which ceiling (its
//! layout digest) and which simulated seed the map was learned on; files written before it
//! existed have none and still load.

use nalgebra::{Matrix3, Point3, Vector3};

use hiball_models::error::write_atomic;
use hiball_models::identity::{self, FileIdentity};
use hiball_models::{Error, Result};

const FORMAT: &str = "hiball-led-database";
const VERSION: u32 = 1;

/// One LED's autocalibration state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LedEstimate {
    /// Estimated position, world metres.
    pub position_m: Vector3<f64>,
    /// Covariance of the estimate, m².
    pub covariance_m2: Matrix3<f64>,
    /// Number of measurements that have refined it.
    pub updates: u32,
    /// Time it was last used, seconds (for the LED random walk).
    pub last_used_s: f64,
    /// Consecutive readings of this LED rejected by the innovation gate (reset by any accepted
    /// reading). When it reaches [`crate::filter::FilterParams::led_reopen_after_rejections`]
    /// while the filter's other readings agree with its pose, the LED itself is the suspect (a
    /// bumped panel) and its covariance is re-opened (§5.4). Run-time state: not saved in the
    /// file (a restarted tracker starts every count at 0).
    pub gate_rejections: u32,
    /// Readings left for which a re-opened LED is refined even when the caller would hold it
    /// (the tracker's parallax rule, see [`crate::filter::ScaatFilter::update_with`]); set to
    /// [`crate::filter::FilterParams::led_relearn_readings`] when the LED is re-opened. Run-time
    /// state, not saved.
    pub relearn_readings: u32,
}

/// Every LED's estimate, indexed like the ceiling's LEDs.
#[derive(Debug, Clone, PartialEq)]
pub struct LedDatabase {
    leds: Vec<LedEstimate>,
    /// What the map belongs to (written into its file; `None` until set, or when read from a
    /// file without one).
    identity: Option<FileIdentity>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct LedRecord {
    position_m: [f64; 3],
    covariance_m2: [f64; 6],
    updates: u32,
}

#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRepr {
    format: String,
    version: u32,
    leds: Vec<LedRecord>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    identity: Option<FileIdentity>,
    checksum: String,
}

/// The checksum of the serialised `leds` array, followed by the identity's when there is one.
fn checksum(leds: &[LedRecord], id: Option<&FileIdentity>) -> String {
    let mut body = serde_json::to_string(leds).expect("LED records always serialise");
    if let Some(id) = id {
        body.push('\n');
        body.push_str(&serde_json::to_string(id).expect("identity serialises"));
    }
    format!("fnv1a64:{:016x}", fnv1a64(body.as_bytes()))
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}

impl LedDatabase {
    /// Start from the design positions, each with an isotropic standard deviation `sigma_m` per
    /// axis (the expected installation error, §6.2.2).
    pub fn from_design(design_positions_m: &[Point3<f64>], sigma_m: f64) -> Result<Self> {
        if !(sigma_m.is_finite() && sigma_m > 0.0) {
            return Err(Error::invalid("LED sigma", format!("must be finite and > 0, got {sigma_m}")));
        }
        let cov = Matrix3::identity() * (sigma_m * sigma_m);
        Ok(LedDatabase {
            leds: design_positions_m.iter().map(|p| LedEstimate { position_m: p.coords, covariance_m2: cov, updates: 0, last_used_s: 0.0, gate_rejections: 0, relearn_readings: 0 }).collect(),
            identity: None,
        })
    }

    /// Number of LEDs.
    pub fn len(&self) -> usize {
        self.leds.len()
    }
    /// `true` when there are no LEDs.
    pub fn is_empty(&self) -> bool {
        self.leds.is_empty()
    }
    /// The estimate of LED `i`.
    pub fn get(&self, i: usize) -> Option<&LedEstimate> {
        self.leds.get(i)
    }
    /// Mutable access for the filter's augmented update.
    pub fn get_mut(&mut self, i: usize) -> Option<&mut LedEstimate> {
        self.leds.get_mut(i)
    }
    /// All estimates.
    pub fn leds(&self) -> &[LedEstimate] {
        &self.leds
    }

    /// What the map belongs to, when known.
    pub fn identity(&self) -> Option<&FileIdentity> {
        self.identity.as_ref()
    }
    /// Say what the map belongs to (written into its file from now on).
    pub fn set_identity(&mut self, id: Option<FileIdentity>) {
        self.identity = id;
    }

    /// Serialise to the file format (see the module docs).
    pub fn to_json(&self) -> String {
        let leds: Vec<LedRecord> = self
            .leds
            .iter()
            .map(|l| {
                let c = &l.covariance_m2;
                LedRecord {
                    position_m: [l.position_m.x, l.position_m.y, l.position_m.z],
                    covariance_m2: [c[(0, 0)], c[(0, 1)], c[(0, 2)], c[(1, 1)], c[(1, 2)], c[(2, 2)]],
                    updates: l.updates,
                }
            })
            .collect();
        let checksum = checksum(&leds, self.identity.as_ref());
        let repr = FileRepr { format: FORMAT.into(), version: VERSION, leds, identity: self.identity.clone(), checksum };
        serde_json::to_string_pretty(&repr).expect("LED database always serialises")
    }

    /// Parse the file format, validating everything before returning: format and version, the
    /// checksum, the LED count (`expected_leds`, when given), finite values and positive-definite
    /// covariances. `source` names the input in errors.
    pub fn from_json(src: &str, source: &str, expected_leds: Option<usize>) -> Result<Self> {
        let repr: FileRepr = serde_json::from_str(src).map_err(|e| {
            let what = if e.is_eof() { "truncated LED database (the file ends early)" } else { "not an LED database" };
            Error::parse(source, e.line(), format!("{what}: {e}"))
        })?;
        if repr.format != FORMAT {
            return Err(Error::parse(source, 0, format!("format is {:?}, expected {FORMAT:?}", repr.format)));
        }
        if repr.version != VERSION {
            return Err(Error::parse(source, 0, format!("version {} is not supported (expected {VERSION})", repr.version)));
        }
        let want = checksum(&repr.leds, repr.identity.as_ref());
        if repr.checksum != want {
            return Err(Error::parse(source, 0, format!("LED database checksum mismatch (file says {}, contents give {want}): the file is damaged", repr.checksum)));
        }
        if let Some(n) = expected_leds {
            if repr.leds.len() != n {
                return Err(Error::parse(source, 0, format!("holds {} LEDs but the ceiling has {n}", repr.leds.len())));
            }
        }
        let mut leds = Vec::with_capacity(repr.leds.len());
        for (i, r) in repr.leds.iter().enumerate() {
            let c = r.covariance_m2;
            let cov = Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
            if !r.position_m.iter().chain(c.iter()).all(|v| v.is_finite()) {
                return Err(Error::parse(source, 0, format!("LED {i}: non-finite value")));
            }
            if cov.cholesky().is_none() {
                return Err(Error::parse(source, 0, format!("LED {i}: covariance is not positive definite")));
            }
            leds.push(LedEstimate { position_m: Vector3::from(r.position_m), covariance_m2: cov, updates: r.updates, last_used_s: 0.0, gate_rejections: 0, relearn_readings: 0 });
        }
        Ok(LedDatabase { leds, identity: repr.identity })
    }

    /// [`LedDatabase::from_json`] for this run: refused when the file is for another ceiling,
    /// loaded with warnings when it was learned on another simulated seed or has no identity
    /// ([`identity::check`]). The loaded map takes `expected` as its identity (it is this run's
    /// map from now on). Returns the map and the warnings.
    pub fn from_json_for(src: &str, source: &str, expected: &FileIdentity, expected_leds: Option<usize>) -> Result<(Self, Vec<String>)> {
        // Identity before size: "another ceiling" says more than "another number of LEDs".
        let mut db = Self::from_json(src, source, None)?;
        let warnings = identity::check(db.identity.as_ref(), expected, source, "LED database")?;
        if let Some(n) = expected_leds {
            if db.len() != n {
                return Err(Error::parse(source, 0, format!("holds {} LEDs but the ceiling has {n}", db.len())));
            }
        }
        db.identity = Some(expected.clone());
        Ok((db, warnings))
    }

    /// Write the database to `path` atomically.
    pub fn save(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        write_atomic(path, self.to_json().as_bytes())
    }

    /// Read a database from `path` (see [`LedDatabase::from_json`]).
    pub fn load(path: impl AsRef<std::path::Path>, expected_leds: Option<usize>) -> Result<Self> {
        let path = path.as_ref();
        let src = hiball_models::files::read_text(path, "LED database", hiball_models::files::MAX_CONFIG_BYTES)?;
        Self::from_json(&src, &path.display().to_string(), expected_leds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn db() -> LedDatabase {
        let pts: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(i as f64 * 0.076, 0.3, 3.0)).collect();
        let mut d = LedDatabase::from_design(&pts, 0.005).unwrap();
        d.get_mut(2).unwrap().position_m.x += 1e-3;
        d.get_mut(2).unwrap().covariance_m2[(0, 1)] = 1e-7;
        d.get_mut(2).unwrap().covariance_m2[(1, 0)] = 1e-7;
        d.get_mut(2).unwrap().updates = 42;
        d
    }

    #[test]
    fn round_trip_is_exact() {
        let d = db();
        let back = LedDatabase::from_json(&d.to_json(), "mem", Some(5)).unwrap();
        assert_eq!(back, d);
    }

    #[test]
    fn damaged_file_is_refused_whole() {
        let s = db().to_json();
        let damaged = s.replacen("0.076", "0.077", 1);
        assert_ne!(damaged, s);
        let err = LedDatabase::from_json(&damaged, "leds.json", None).unwrap_err().to_string();
        assert!(err.contains("leds.json") && err.contains("checksum"), "{err}");
        let truncated = &s[..s.len() / 2];
        assert!(LedDatabase::from_json(truncated, "leds.json", None).is_err());
        let err = LedDatabase::from_json(&s, "leds.json", Some(6)).unwrap_err().to_string();
        assert!(err.contains("6"), "{err}");
    }

    #[test]
    fn identity_round_trips_and_is_checked() {
        let unc = hiball_models::ceiling::Ceiling::unc_default();
        let mut d = db();
        d.set_identity(Some(FileIdentity::for_ceiling(&unc, Some(1))));
        let text = d.to_json();
        assert_eq!(LedDatabase::from_json(&text, "mem", Some(5)).unwrap(), d);
        // Tampering with the identity breaks the checksum.
        let tampered = text.replacen("\"sim_seed\": 1", "\"sim_seed\": 2", 1);
        assert_ne!(tampered, text);
        assert!(LedDatabase::from_json(&tampered, "leds.json", None).unwrap_err().to_string().contains("checksum"));
        let (_, w) = LedDatabase::from_json_for(&text, "leds.json", &FileIdentity::for_ceiling(&unc, Some(2)), Some(5)).unwrap();
        assert!(w.len() == 1 && w[0].contains("seed 1"), "{w:?}");
        let rect = hiball_models::ceiling::Ceiling::rectangle(2, 2, 2.95).unwrap();
        assert!(LedDatabase::from_json_for(&text, "leds.json", &FileIdentity::for_ceiling(&rect, Some(1)), Some(5)).is_err());
        // A file without identity (the format before identities) still loads, with a note.
        let (_, w) = LedDatabase::from_json_for(&db().to_json(), "old.json", &FileIdentity::for_ceiling(&unc, Some(1)), Some(5)).unwrap();
        assert!(w.len() == 1 && w[0].contains("no identity"), "{w:?}");
    }

    #[test]
    fn truncated_file_says_so_and_names_it() {
        let s = db().to_json();
        let err = LedDatabase::from_json(&s[..s.len() - 40], "site/leds.json", None).unwrap_err().to_string();
        assert!(err.starts_with("site/leds.json:") && err.contains("truncated"), "{err}");
    }

    #[test]
    fn save_and_load() {
        let dir = std::env::temp_dir().join(format!("hiball-leddb-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("leds.json");
        let d = db();
        d.save(&path).unwrap();
        assert_eq!(LedDatabase::load(&path, Some(5)).unwrap(), d);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
