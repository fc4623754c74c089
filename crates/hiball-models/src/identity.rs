//! What a file belongs to: the identity every file the product writes records (an LED database,
//! a camera model, a tuning file, a site), and the one rule for checking it when the file is read.
//!
//! An identity names the ceiling by a digest of its layout (every LED's design position, emission
//! axis and hardware address, §4.2: two ceilings with the same LEDs in the same places on the same
//! ports are the same ceiling, whatever their file is called), the ball unit a calibration belongs
//! to (§5.1: each HiBall is calibrated on its own), the seed of a simulated lab or unit (the
//! simulator draws each installation's LED error and each unit's optics from it), the software
//! version that wrote it and its units.
//!
//! Checking ([`check`]): a file for another ceiling is refused (its LED ids mean other LEDs); a
//! file for another unit or another simulated seed is loaded with a warning that says why the
//! figures will suffer (the user may mean it: a spare unit's calibration, a map learned on a
//! neighbouring seed); a file without an identity (written before identities existed) is loaded
//! with a note.

use serde::{Deserialize, Serialize};

use crate::ceiling::Ceiling;
use crate::{Error, Result};

/// The units every file of the product uses (stated once, as in the crate docs).
pub const UNITS: &str = "SI: metres, seconds, radians; quaternions x y z w (Hamilton)";

/// The software that writes files: `hiball <version>`.
pub fn software() -> String {
    format!("hiball {}", env!("CARGO_PKG_VERSION"))
}

/// What a file belongs to (see the module docs). Serialised as a JSON/TOML table `identity`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileIdentity {
    /// [`layout_digest`] of the ceiling the file is for (`None` for files that belong to a ball
    /// only, such as a camera model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layout_digest: Option<String>,
    /// The ceiling's name, for messages (not compared).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ceiling: Option<String>,
    /// The ball unit the file belongs to (a camera model: the unit calibrated), e.g. a serial
    /// number, or [`simulated_unit`] for a simulated one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ball_unit: Option<String>,
    /// The seed of the simulated lab the file was made in (`None` for real hardware).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim_seed: Option<u64>,
    /// The software that wrote it ([`software`]; not compared).
    pub software: String,
    /// Its units ([`UNITS`]).
    pub units: String,
}

impl FileIdentity {
    /// The identity of a file that belongs to `ceiling` (an LED database, a site), made in the
    /// simulated lab of `sim_seed` when given.
    pub fn for_ceiling(ceiling: &Ceiling, sim_seed: Option<u64>) -> Self {
        FileIdentity {
            layout_digest: Some(layout_digest(ceiling)),
            ceiling: Some(ceiling.name().to_string()),
            ball_unit: None,
            sim_seed,
            software: software(),
            units: UNITS.to_string(),
        }
    }

    /// The identity of a file that belongs to one ball unit (a camera model).
    pub fn for_unit(ball_unit: &str, sim_seed: Option<u64>) -> Self {
        FileIdentity { layout_digest: None, ceiling: None, ball_unit: Some(ball_unit.to_string()), sim_seed, software: software(), units: UNITS.to_string() }
    }
}

/// The unit name of ball `ball` of the simulated lab of `seed`: `sim-seed<S>-ball<I>`.
pub fn simulated_unit(seed: u64, ball: usize) -> String {
    format!("sim-seed{seed}-ball{ball}")
}

/// A digest of the ceiling's layout: FNV-1a (64-bit) over every LED's id, design position and
/// emission axis (the `f64` bit patterns) and hardware address (port, panel-select code, LED), in
/// id order; written `fnv1a64:<16 hex digits>`. Two ceilings agree exactly when their LEDs do.
pub fn layout_digest(ceiling: &Ceiling) -> String {
    let mut h = Fnv::new();
    h.u64(ceiling.len() as u64);
    for led in ceiling.leds() {
        h.u64(led.id.0 as u64);
        for v in led.position_m.coords.iter().chain(led.normal.iter()) {
            h.u64(v.to_bits());
        }
        h.u64(led.address.port as u64);
        h.u64(led.address.panel_code as u64);
        h.u64(led.address.led as u64);
    }
    format!("fnv1a64:{:016x}", h.0)
}

/// FNV-1a, 64-bit (a content fingerprint, not a cryptographic hash).
pub(crate) struct Fnv(pub(crate) u64);

impl Fnv {
    pub(crate) fn new() -> Self {
        Fnv(0xcbf29ce484222325)
    }
    pub(crate) fn bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= b as u64;
            self.0 = self.0.wrapping_mul(0x100000001b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
}

/// Check the identity `found` in `file` (what the file says it belongs to; `None` when it says
/// nothing) against `expected` (what this run is). `what` names the kind of file in messages
/// ("LED database", "camera model").
///
/// Returns the warnings to show (each a whole sentence naming the file) or refuses:
/// - another ceiling (both have a layout digest and they differ): [`Error::Invalid`], refused;
/// - another ball unit (both name one): a warning;
/// - another simulated seed, or a simulated file on real hardware or the reverse: a warning;
/// - no identity at all: a note that it was loaded unchecked.
pub fn check(found: Option<&FileIdentity>, expected: &FileIdentity, file: &str, what: &str) -> Result<Vec<String>> {
    let Some(found) = found else {
        return Ok(vec![format!("{file}: this {what} records no identity (written by an older version); loaded without checking which ceiling, unit or seed it belongs to")]);
    };
    let mut warnings = Vec::new();
    if let (Some(a), Some(b)) = (&found.layout_digest, &expected.layout_digest) {
        if a != b {
            let name = |id: &FileIdentity| id.ceiling.as_deref().map(|n| format!(" ({n:?})")).unwrap_or_default();
            return Err(Error::invalid(
                file,
                format!("this {what} is for another ceiling: its layout digest is {a}{}, this ceiling's is {b}{}; its LED numbers would name other LEDs", name(found), name(expected)),
            ));
        }
    }
    if let (Some(a), Some(b)) = (&found.ball_unit, &expected.ball_unit) {
        if a != b {
            warnings.push(format!("{file}: this {what} belongs to ball unit {a:?}, but it is used for unit {b:?}: another unit's optics differ, so expect larger errors"));
        }
    }
    let other_unit = !warnings.is_empty();
    match (found.sim_seed, expected.sim_seed) {
        // Another unit already says it all (a simulated unit's name carries its seed).
        _ if other_unit => {}
        (Some(a), Some(b)) if a != b => warnings.push(format!(
            "{file}: this {what} was made in the simulated lab of seed {a}, but this run is seed {b}: each seed is another installation (other LED errors, other unit optics), so expect much larger errors"
        )),
        (Some(a), None) => warnings.push(format!("{file}: this {what} was made in the simulated lab (seed {a}), but this run is on real hardware")),
        (None, Some(b)) => warnings.push(format!("{file}: this {what} was made on real hardware, but this run is the simulated lab (seed {b})")),
        _ => {}
    }
    Ok(warnings)
}

/// The `identity` object of a JSON document, if it has one. Errors name `file` when the object
/// is there but malformed.
pub fn from_json_document(text: &str, file: &str) -> Result<Option<FileIdentity>> {
    let doc: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::parse(file, e.line(), format!("not valid JSON: {e}")))?;
    match doc.get("identity") {
        None => Ok(None),
        Some(v) => serde_json::from_value(v.clone()).map(Some).map_err(|e| Error::parse(file, 0, format!("`identity`: {e}"))),
    }
}

/// `text` (a JSON object) with its `identity` set to `id`, pretty-printed, with its `checksum`
/// (`crate::files::seal_json`).
pub fn stamp_json_document(text: &str, id: &FileIdentity, file: &str) -> Result<String> {
    let mut doc: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::parse(file, e.line(), format!("not valid JSON: {e}")))?;
    let obj = doc.as_object_mut().ok_or_else(|| Error::parse(file, 1, "not a JSON object"))?;
    obj.insert("identity".into(), serde_json::to_value(id).expect("identity serialises"));
    // sealed again: a checksum covers the identity too
    crate::files::seal_json(&serde_json::to_string(&doc).expect("JSON serialises"), file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digest_tells_ceilings_apart() {
        let unc = Ceiling::unc_default();
        assert_eq!(layout_digest(&unc), layout_digest(&Ceiling::unc_default()));
        let rect = Ceiling::rectangle(4, 4, 2.95).unwrap();
        assert_ne!(layout_digest(&unc), layout_digest(&rect));
        let lower = Ceiling::rectangle(4, 4, 2.9).unwrap();
        assert_ne!(layout_digest(&rect), layout_digest(&lower));
    }

    #[test]
    fn check_refuses_another_ceiling_and_warns_on_another_seed_or_unit() {
        let unc = Ceiling::unc_default();
        let rect = Ceiling::rectangle(4, 4, 2.95).unwrap();
        let here = FileIdentity::for_ceiling(&unc, Some(2));
        assert!(check(Some(&here), &here, "f", "LED database").unwrap().is_empty());
        let err = check(Some(&FileIdentity::for_ceiling(&rect, Some(2))), &here, "leds.json", "LED database").unwrap_err().to_string();
        assert!(err.contains("leds.json") && err.contains("another ceiling"), "{err}");
        let w = check(Some(&FileIdentity::for_ceiling(&unc, Some(1))), &here, "leds.json", "LED database").unwrap();
        assert!(w.len() == 1 && w[0].contains("seed 1") && w[0].contains("seed 2") && w[0].starts_with("leds.json"), "{w:?}");
        let w = check(Some(&FileIdentity::for_unit("a", None)), &FileIdentity::for_unit("b", None), "cam.json", "camera model").unwrap();
        assert!(w.len() == 1 && w[0].contains("\"a\"") && w[0].contains("\"b\""), "{w:?}");
        let w = check(None, &here, "old.json", "LED database").unwrap();
        assert!(w.len() == 1 && w[0].contains("no identity"), "{w:?}");
    }

    #[test]
    fn stamp_and_read_back() {
        let id = FileIdentity::for_unit("u1", Some(3));
        let text = stamp_json_document("{\"format\": \"x\"}", &id, "f").unwrap();
        assert_eq!(from_json_document(&text, "f").unwrap(), Some(id));
        assert_eq!(from_json_document("{}", "f").unwrap(), None);
        assert!(from_json_document("{\"identity\": {\"bogus\": 1}}", "f.json").unwrap_err().to_string().contains("f.json"));
    }
}
