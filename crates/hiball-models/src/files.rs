//! Reading the files the product reads, and the checksum line of the text files it writes.
//!
//! Every input file goes through [`read_text`]: bounded in size before it is read (a regular
//! file's length is checked first; a device or pipe is read at most one byte past the bound, so
//! `/dev/zero` is refused after `max_bytes`, never read to the end of memory), named in every
//! error, and checked to be UTF-8 with the first bad byte's offset and line in the message.
//!
//! Text files the product writes in a format with `#` comments (TUM trajectories, TOML layouts
//! and sensor parameters) end with a checksum line ([`seal_text`]):
//!
//! ```text
//! # hiball-checksum: crc32c:1a2b3c4d
//! ```
//!
//! the CRC-32C of every byte before that line. [`check_text`] verifies it: a file whose
//! checksum does not match (a changed digit, a truncated or appended file) is refused with a
//! message naming the file; a file without the line (written by hand or by another program) is
//! accepted as it is — the formats allow comments, and a hand-edited file is the user's own
//! (delete the checksum line after editing a written one).

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};

/// Largest configuration-like input (layouts, sensor parameters, camera files, LED databases,
/// tuning files, site files), bytes: 64 MiB. Chosen: the largest such file the product writes
/// (an LED database of the UNC ceiling, 3,008 LEDs) is about 1.5 MB.
pub const MAX_CONFIG_BYTES: u64 = 64 << 20;

/// Largest trajectory (TUM) input, bytes: 1 GiB. Chosen: an hour of estimates at 2,000 /s,
/// about 120 bytes a line, is 0.9 GB.
pub const MAX_TRAJECTORY_BYTES: u64 = 1 << 30;

/// The start of the checksum line that ends a text file the product writes.
pub const CHECKSUM_PREFIX: &str = "# hiball-checksum: ";

const CASTAGNOLI: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISCSI);

/// CRC-32C of `bytes` (the `crc` crate's `CRC_32_ISCSI`, as the CIB link's frames use).
pub fn crc32c(bytes: &[u8]) -> u32 {
    CASTAGNOLI.checksum(bytes)
}

/// A running CRC-32C, for a file written as it goes ([`checksum_line_of`] ends it).
pub struct Crc32c(crc::Digest<'static, u32>);

impl std::fmt::Debug for Crc32c {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Crc32c")
    }
}

impl Default for Crc32c {
    fn default() -> Self {
        Crc32c(CASTAGNOLI.digest())
    }
}

impl Crc32c {
    /// Add `bytes`.
    pub fn update(&mut self, bytes: &[u8]) {
        self.0.update(bytes);
    }
    /// The checksum line of everything added (ends with a newline).
    pub fn line(self) -> String {
        format!("{CHECKSUM_PREFIX}crc32c:{:08x}\n", self.0.finalize())
    }
}

/// Read the text file `path` (called `what` in messages, e.g. "camera file"), at most
/// `max_bytes` long, as UTF-8. Errors: [`Error::Io`] naming the file; [`Error::Invalid`] naming
/// it when it is longer than `max_bytes`; [`Error::Parse`] naming it, the line and the byte
/// offset of the first byte that is not UTF-8.
pub fn read_text(path: impl AsRef<Path>, what: &str, max_bytes: u64) -> Result<String> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let too_long = |len: String| Error::invalid(&name, format!("the {what} is {len} bytes, more than the {max_bytes} accepted"));
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = f.metadata().map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::invalid(&name, format!("is a directory, not a {what}")));
    }
    if meta.is_file() && meta.len() > max_bytes {
        return Err(too_long(meta.len().to_string()));
    }
    let mut bytes = Vec::with_capacity(if meta.is_file() { meta.len() as usize } else { 0 });
    f.take(max_bytes.saturating_add(1)).read_to_end(&mut bytes).map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::invalid(&name, format!("the {what} is longer than the {max_bytes} bytes accepted (reading stopped there)")));
    }
    decode_utf8(bytes, &name, what)
}

/// `bytes` as a `String`, or an error naming `source`, the line and the byte offset of the first
/// byte that is not UTF-8.
pub fn decode_utf8(bytes: Vec<u8>, source: &str, what: &str) -> Result<String> {
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let bytes = e.as_bytes();
        let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        Error::parse(source, line, format!("the {what} is not UTF-8 text: byte 0x{:02x} at byte offset {at} is not valid UTF-8", bytes[at]))
    })
}

/// `body` followed by its checksum line (a newline is added first if `body` does not end
/// with one).
pub fn seal_text(body: &str) -> String {
    let mut out = String::with_capacity(body.len() + 48);
    out.push_str(body);
    if !out.is_empty() && !out.ends_with('\n') {
        out.push('\n');
    }
    let mut c = Crc32c::default();
    c.update(out.as_bytes());
    out.push_str(&c.line());
    out
}

/// Check the checksum line of `text` (from `source`, a `what`). Returns the text before the
/// line and whether there was one. Errors ([`Error::Parse`], naming `source` and the line): the
/// checksum does not match; the line is malformed; a checksum line that is not the last line
/// (something was appended after it).
pub fn check_text<'a>(text: &'a str, source: &str, what: &str) -> Result<(&'a str, bool)> {
    let trimmed = text.strip_suffix('\n').unwrap_or(text);
    let start = trimmed.rfind('\n').map_or(0, |k| k + 1);
    let last = &trimmed[start..];
    let line_no = |offset: usize| text.as_bytes()[..offset].iter().filter(|&&b| b == b'\n').count() + 1;
    if !last.starts_with(CHECKSUM_PREFIX) {
        if let Some(k) = text.match_indices(CHECKSUM_PREFIX).map(|(k, _)| k).find(|&k| k == 0 || text.as_bytes()[k - 1] == b'\n') {
            return Err(Error::parse(source, line_no(k), format!("the {what}'s checksum line is not its last line: lines were added after it (two files joined?)")));
        }
        return Ok((text, false));
    }
    let body = &text[..start];
    let want = last[CHECKSUM_PREFIX.len()..].trim();
    let Some(hex) = want.strip_prefix("crc32c:").filter(|h| h.len() == 8 && h.bytes().all(|b| b.is_ascii_hexdigit())) else {
        return Err(Error::parse(source, line_no(start), format!("malformed checksum line (expected `{CHECKSUM_PREFIX}crc32c:` and 8 hex digits)")));
    };
    let got = format!("{:08x}", crc32c(body.as_bytes()));
    if !hex.eq_ignore_ascii_case(&got) {
        return Err(Error::parse(
            source,
            line_no(start),
            format!("the {what}'s checksum does not match (the file says crc32c:{hex}, its contents give crc32c:{got}): it was damaged or edited after it was written; to use an edited file, delete its last line"),
        ));
    }
    Ok((body, true))
}

/// The checksum of a JSON document: CRC-32C of its compact serialisation without its
/// `checksum` key (so re-indenting the file keeps it valid; changing any value does not).
pub fn json_checksum(doc: &serde_json::Value) -> String {
    format!("crc32c:{:08x}", crc32c(serde_json::to_string(doc).expect("JSON serialises").as_bytes()))
}

/// `text` (a JSON object, from `source`) with a `checksum` key set to the checksum of the rest,
/// pretty-printed: the JSON files the product writes carry it (JSON has no comments for a
/// checksum line).
pub fn seal_json(text: &str, source: &str) -> Result<String> {
    let mut doc: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::parse(source, e.line(), format!("not valid JSON: {e}")))?;
    let obj = doc.as_object_mut().ok_or_else(|| Error::parse(source, 1, "not a JSON object"))?;
    obj.remove("checksum");
    let sum = json_checksum(&doc);
    doc.as_object_mut().expect("an object").insert("checksum".into(), serde_json::Value::String(sum));
    Ok(serde_json::to_string_pretty(&doc).expect("JSON serialises") + "\n")
}

/// Check the `checksum` key of the JSON object `text` (from `source`, a `what`), if it has one.
/// Returns whether it had one. Errors ([`Error::Parse`] naming `source` and the key's line): the
/// checksum does not match, or is not a string. A document that is not JSON is left to the
/// caller's parser (which names the line): `Ok(false)`.
pub fn check_json(text: &str, source: &str, what: &str) -> Result<bool> {
    let Ok(mut doc) = serde_json::from_str::<serde_json::Value>(text) else { return Ok(false) };
    let Some(obj) = doc.as_object_mut() else { return Ok(false) };
    let Some(found) = obj.remove("checksum") else { return Ok(false) };
    let line = text.find("\"checksum\"").map_or(0, |k| text.as_bytes()[..k].iter().filter(|&&b| b == b'\n').count() + 1);
    let Some(found) = found.as_str().map(str::to_owned) else {
        return Err(Error::parse(source, line, format!("the {what}'s `checksum` must be a string")));
    };
    let got = json_checksum(&doc);
    if found != got {
        return Err(Error::parse(
            source,
            line,
            format!("the {what}'s checksum does not match (the file says {found}, its contents give {got}): it was damaged or edited after it was written; to use an edited file, delete its `checksum` key"),
        ));
    }
    Ok(true)
}

/// [`read_text`] then [`check_text`]: the text before the checksum line.
pub fn read_checked_text(path: impl AsRef<Path>, what: &str, max_bytes: u64) -> Result<String> {
    let path = path.as_ref();
    let text = read_text(path, what, max_bytes)?;
    let (body, sealed) = check_text(&text, &path.display().to_string(), what)?;
    if !sealed {
        return Ok(text);
    }
    let n = body.len();
    let mut text = text;
    text.truncate(n);
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str, bytes: &[u8]) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("hiball-files-{}-{:x}", std::process::id(), rand::random::<u32>()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        p
    }

    #[cfg(unix)]
    #[test]
    fn dev_zero_is_refused_at_the_bound_not_read_to_the_end_of_memory() {
        // Defect: `--leds /dev/zero` / `--tuning /dev/zero` allocated 5 GB before failing.
        let err = read_text("/dev/zero", "LED database", 1 << 20).unwrap_err().to_string();
        assert!(err.contains("/dev/zero") && err.contains("longer than"), "{err}");
    }

    #[test]
    fn a_large_regular_file_is_refused_before_it_is_read() {
        let p = scratch("big.toml", &vec![b'#'; 2000]);
        let err = read_text(&p, "layout", 1000).unwrap_err().to_string();
        assert!(err.contains("big.toml") && err.contains("2000 bytes"), "{err}");
    }

    #[test]
    fn non_utf8_names_the_file_line_and_byte_offset() {
        // Defect: non-UTF-8 input gave a bare codec error.
        let p = scratch("cam.json", b"{\n \"a\": \"\xff\"\n}\n");
        let err = read_text(&p, "camera file", 1000).unwrap_err().to_string();
        assert!(err.contains("cam.json:2:") && err.contains("byte offset 9") && err.contains("0xff"), "{err}");
    }

    #[test]
    fn a_sealed_text_round_trips_and_a_one_digit_change_is_refused() {
        let body = "1.0 2.0 3.0\n4.0 5.0 6.0\n";
        let sealed = seal_text(body);
        assert_eq!(check_text(&sealed, "x.tum", "trajectory").unwrap(), (body, true));
        let damaged = sealed.replacen("5.0", "5.1", 1);
        let err = check_text(&damaged, "x.tum", "trajectory").unwrap_err().to_string();
        assert!(err.contains("x.tum:3:") && err.contains("checksum does not match"), "{err}");
        // a file joined to another: the checksum line is no longer last
        let joined = sealed.clone() + "7.0 8.0 9.0\n";
        assert!(check_text(&joined, "x.tum", "trajectory").unwrap_err().to_string().contains("not its last line"));
        // a hand-written file (no checksum line) is accepted as it is
        assert_eq!(check_text(body, "x.tum", "trajectory").unwrap(), (body, false));
        // a malformed checksum line
        let bad = format!("{body}{CHECKSUM_PREFIX}crc32c:xyz\n");
        assert!(check_text(&bad, "x.tum", "trajectory").unwrap_err().to_string().contains("malformed"));
        // the running CRC gives the same line as seal_text
        let mut c = Crc32c::default();
        c.update(body.as_bytes());
        assert_eq!(format!("{body}{}", c.line()), sealed);
    }

    #[test]
    fn a_sealed_json_document_survives_reindenting_and_refuses_a_changed_digit() {
        let sealed = seal_json(r#"{"format": "x", "a": [1.5, 2.25], "b": {"c": "d"}}"#, "x.json").unwrap();
        assert!(check_json(&sealed, "x.json", "camera file").unwrap());
        let compact = serde_json::to_string(&serde_json::from_str::<serde_json::Value>(&sealed).unwrap()).unwrap();
        assert!(check_json(&compact, "x.json", "camera file").unwrap());
        let damaged = sealed.replacen("2.25", "2.26", 1);
        let err = check_json(&damaged, "x.json", "camera file").unwrap_err().to_string();
        assert!(err.starts_with("x.json:") && err.contains("checksum does not match"), "{err}");
        // resealing replaces the old checksum; a document without one is accepted as it is
        assert_eq!(seal_json(&sealed, "x.json").unwrap(), sealed);
        assert!(!check_json(r#"{"a": 1}"#, "x.json", "camera file").unwrap());
    }

    /// The text with its first non-zero digit after an `=` changed by one.
    fn bump_first_digit(text: &str) -> Vec<u8> {
        let eq = text.find("= ").unwrap();
        let k = eq + text[eq..].find(|c: char| c.is_ascii_digit() && c != '0').unwrap();
        let mut b = text.as_bytes().to_vec();
        b[k] = if b[k] == b'9' { b'8' } else { b[k] + 1 };
        b
    }

    #[test]
    fn a_sealed_layout_or_sensor_file_with_a_changed_digit_is_refused_by_its_reader() {
        // Defect: a one-digit change in a layout was accepted silently. A layout the product
        // sealed is checked; the same text without the line still loads.
        let example = include_str!("../data/example_layout.toml");
        let sealed = seal_text(example);
        let p = scratch("layout.toml", sealed.as_bytes());
        assert!(crate::ceiling::Ceiling::from_file(&p).is_ok());
        std::fs::write(&p, bump_first_digit(&sealed)).unwrap();
        let err = crate::ceiling::Ceiling::from_file(&p).unwrap_err().to_string();
        assert!(err.contains("layout.toml:") && err.contains("checksum does not match"), "{err}");
        std::fs::write(&p, example).unwrap();
        assert!(crate::ceiling::Ceiling::from_file(&p).is_ok());
        let params = crate::sensor::SensorParams::default().to_toml_string().unwrap();
        let q = scratch("sensor.toml", &bump_first_digit(&seal_text(&params)));
        let err = crate::sensor::SensorParams::from_toml_file(&q).unwrap_err().to_string();
        assert!(err.contains("sensor.toml:") && err.contains("checksum does not match"), "{err}");
    }

    #[test]
    fn crc32c_check_value() {
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }
}
