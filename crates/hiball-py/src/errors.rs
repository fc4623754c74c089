//! Rust errors → Python exceptions. Each class subclasses the matching builtin, so
//! `except ValueError` and `except OSError` work as a Python user expects (pydantic-core's
//! `ValidationError` extends `ValueError` in the same way). The classes live in `hiball._hiball`,
//! their importable module, so they pickle (by name, with their message) and cross process
//! boundaries: a multiprocessing pool or a Dask worker re-raises them in the caller.

use pyo3::create_exception;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

create_exception!(hiball._hiball, ParseError, PyValueError, "A malformed input file; the message names the file, the line and what is wrong.");
create_exception!(hiball._hiball, InvalidInputError, PyValueError, "An argument out of its domain; the message names it and what is wrong.");
create_exception!(hiball._hiball, LimitError, PyValueError, "A request refused because it would break an LED's pulse limits (paper §4.2).");
create_exception!(hiball._hiball, HiballIOError, PyOSError, "A file could not be read or written.");

/// Map a core error to its Python exception, keeping the message.
pub fn to_py(err: hiball::Error) -> PyErr {
    let msg = err.to_string();
    match err {
        hiball::Error::Parse { .. } => ParseError::new_err(msg),
        hiball::Error::Invalid { .. } => InvalidInputError::new_err(msg),
        hiball::Error::Limit(_) => LimitError::new_err(msg),
        hiball::Error::Io { .. } => HiballIOError::new_err(msg),
    }
}

/// `?`-friendly conversion: `core_call().map_err(to_py)?` or `py_result(core_call())?`.
pub fn py_result<T>(r: hiball::Result<T>) -> PyResult<T> {
    r.map_err(to_py)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("ParseError", py.get_type::<ParseError>())?;
    m.add("InvalidInputError", py.get_type::<InvalidInputError>())?;
    m.add("LimitError", py.get_type::<LimitError>())?;
    m.add("HiballIOError", py.get_type::<HiballIOError>())?;
    Ok(())
}
