//! Sites (`hiball::site`), file identities (`hiball::identity`) and the LED database store.
//! JSON strings in and out: the Python side (`hiball.site`) turns them into dicts.

use pyo3::prelude::*;

use hiball::filter::LedDatabase;
use hiball::identity::{self, FileIdentity};
use hiball::site::{LedStore, LedStoreOptions, Offer, Site};

use crate::ceiling::PyCeiling;
use crate::errors::{py_result, to_py};

fn parse_json<T: serde::de::DeserializeOwned>(what: &str, text: &str) -> PyResult<T> {
    serde_json::from_str(text).map_err(|e| to_py(hiball::Error::invalid(what, e.to_string())))
}

/// Load and check the site in `dir` (every file it names); returns its summary as JSON: the
/// resolved files, the ceiling, the balls, the tracker / acquisition / server / LED-store
/// options, the identity and any warnings. Errors name the file, the line and the key.
#[pyfunction]
fn site_load(py: Python<'_>, dir: std::path::PathBuf) -> PyResult<String> {
    let site = py_result(py.detach(|| Site::load(&dir)))?;
    Ok(site.summary_json().to_string())
}

/// The layout digest of a ceiling (`fnv1a64:<hex>`).
#[pyfunction]
fn layout_digest(ceiling: &PyCeiling) -> String {
    identity::layout_digest(&ceiling.inner)
}

/// The identity (JSON) of a file that belongs to `ceiling`, made in the simulated lab of
/// `sim_seed` when given.
#[pyfunction]
#[pyo3(signature = (ceiling, sim_seed=None))]
fn identity_for_ceiling(ceiling: &PyCeiling, sim_seed: Option<u64>) -> String {
    serde_json::to_string(&FileIdentity::for_ceiling(&ceiling.inner, sim_seed)).expect("identity serialises")
}

/// The identity (JSON) of a file that belongs to ball unit `unit` (a camera model).
#[pyfunction]
#[pyo3(signature = (unit, sim_seed=None))]
fn identity_for_unit(unit: &str, sim_seed: Option<u64>) -> String {
    serde_json::to_string(&FileIdentity::for_unit(unit, sim_seed)).expect("identity serialises")
}

/// The unit name of ball `ball` of the simulated lab of `seed`.
#[pyfunction]
fn simulated_unit(seed: u64, ball: usize) -> String {
    identity::simulated_unit(seed, ball)
}

/// `text` (a JSON object) with its `identity` set to `identity_json`.
#[pyfunction]
fn identity_stamp(text: &str, identity_json: &str, file: &str) -> PyResult<String> {
    let id: FileIdentity = parse_json("identity", identity_json)?;
    py_result(identity::stamp_json_document(text, &id, file))
}

/// The text of the file `path` (a `what`, e.g. "LED database"), at most `max_bytes` long
/// (default: `hiball::files::MAX_CONFIG_BYTES`), as UTF-8; errors name the file (and, for a
/// byte that is not UTF-8, its line and offset).
#[pyfunction]
#[pyo3(signature = (path, what, max_bytes=None))]
fn read_text_file(py: Python<'_>, path: std::path::PathBuf, what: &str, max_bytes: Option<u64>) -> PyResult<String> {
    py_result(py.detach(|| hiball::files::read_text(&path, what, max_bytes.unwrap_or(hiball::files::MAX_CONFIG_BYTES))))
}

/// `text` followed by its checksum line (`hiball::files::seal_text`), for a text file in a
/// format with `#` comments (TUM, TOML).
#[pyfunction]
fn seal_text(text: &str) -> String {
    hiball::files::seal_text(text)
}

/// `text` (a JSON object) with its `checksum` key set (`hiball::files::seal_json`).
#[pyfunction]
fn json_seal(text: &str, file: &str) -> PyResult<String> {
    py_result(hiball::files::seal_json(text, file))
}

/// Check the `checksum` key of the JSON document `text` (from `file`, a `what`) if it has one;
/// returns whether it had one, raises `ParseError` naming the file when it does not match.
#[pyfunction]
fn json_check(text: &str, file: &str, what: &str) -> PyResult<bool> {
    py_result(hiball::files::check_json(text, file, what))
}

/// The `identity` (JSON) of a JSON document, or `None`.
#[pyfunction]
fn identity_read(text: &str, file: &str) -> PyResult<Option<String>> {
    Ok(py_result(identity::from_json_document(text, file))?.map(|id| serde_json::to_string(&id).expect("identity serialises")))
}

/// Check the identity `found_json` (or `None`) of `file` against `expected_json`: raises for
/// another ceiling, returns the warnings (another unit or seed, no identity).
#[pyfunction]
fn identity_check(found_json: Option<&str>, expected_json: &str, file: &str, what: &str) -> PyResult<Vec<String>> {
    let found: Option<FileIdentity> = found_json.map(|t| parse_json("identity", t)).transpose()?;
    let expected: FileIdentity = parse_json("identity", expected_json)?;
    py_result(identity::check(found.as_ref(), &expected, file, what))
}

/// The LED database store of a site directory (`hiball::site::LedStore`).
#[pyclass(name = "LedStore", module = "hiball._hiball", unsendable)]
pub struct PyLedStore {
    inner: LedStore,
}

#[pymethods]
impl PyLedStore {
    /// Open the store in `dir` for `ceiling` (identity: its layout digest and `sim_seed`);
    /// `options_json` overrides the `[leds]` options. Loads the current map, when there is one.
    #[new]
    #[pyo3(signature = (dir, ceiling, sim_seed=None, options_json=None))]
    fn new(dir: std::path::PathBuf, ceiling: &PyCeiling, sim_seed: Option<u64>, options_json: Option<&str>) -> PyResult<Self> {
        let opts: LedStoreOptions = match options_json {
            Some(t) => parse_json("LED store options", t)?,
            None => LedStoreOptions::default(),
        };
        let id = FileIdentity::for_ceiling(&ceiling.inner, sim_seed);
        Ok(PyLedStore { inner: py_result(LedStore::open(&dir, opts, id, ceiling.inner.len()))? })
    }

    /// Offer a candidate map (its JSON file format) with the NIS of the recent updates in lock;
    /// returns JSON: `{"outcome": "saved" | "rejected" | "unchanged", "path", "assessment"}`.
    #[pyo3(signature = (led_database_json, recent_nis=Vec::new()))]
    fn offer(&mut self, led_database_json: &str, recent_nis: Vec<f64>) -> PyResult<String> {
        let db = py_result(LedDatabase::from_json(led_database_json, "candidate LED database", None))?;
        let out = match py_result(self.inner.offer(&db, &recent_nis))? {
            Offer::Saved { path, assessment } => serde_json::json!({"outcome": "saved", "path": path.display().to_string(), "assessment": assessment}),
            Offer::Rejected { path, assessment } => serde_json::json!({"outcome": "rejected", "path": path.display().to_string(), "assessment": assessment}),
            Offer::Unchanged => serde_json::json!({"outcome": "unchanged"}),
        };
        Ok(out.to_string())
    }

    /// The current map (JSON file format), or `None`.
    fn current_json(&self) -> Option<String> {
        self.inner.current().map(|d| d.to_json())
    }

    /// The history's files, oldest first.
    fn history(&self) -> PyResult<Vec<String>> {
        Ok(py_result(self.inner.history())?.into_iter().map(|p| p.display().to_string()).collect())
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(site_load, m)?)?;
    m.add_function(wrap_pyfunction!(layout_digest, m)?)?;
    m.add_function(wrap_pyfunction!(identity_for_ceiling, m)?)?;
    m.add_function(wrap_pyfunction!(identity_for_unit, m)?)?;
    m.add_function(wrap_pyfunction!(simulated_unit, m)?)?;
    m.add_function(wrap_pyfunction!(identity_stamp, m)?)?;
    m.add_function(wrap_pyfunction!(identity_read, m)?)?;
    m.add_function(wrap_pyfunction!(identity_check, m)?)?;
    m.add_function(wrap_pyfunction!(read_text_file, m)?)?;
    m.add_function(wrap_pyfunction!(json_seal, m)?)?;
    m.add_function(wrap_pyfunction!(seal_text, m)?)?;
    m.add_function(wrap_pyfunction!(json_check, m)?)?;
    m.add_class::<PyLedStore>()?;
    Ok(())
}
