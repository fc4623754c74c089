//! `hiball._hiball`: the thin PyO3 binding over `hiball-core`. numpy in and out; every Rust
//! error becomes a Python exception that keeps its message and subclasses the matching builtin
//! (see [`errors`]). One file per core module; each has a `register` function.

use pyo3::prelude::*;

mod ball;
mod batch;
mod bound;
mod ceiling;
mod cib;
mod errors;
mod motion;
mod record;
mod sensor;
mod server;
mod sim;
mod site;
mod tune;

#[pymodule]
fn _hiball(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(m)?;
    ball::register(m)?;
    batch::register(m)?;
    bound::register(m)?;
    ceiling::register(m)?;
    sensor::register(m)?;
    motion::register(m)?;
    sim::register(m)?;
    server::register(m)?;
    cib::register(m)?;
    record::register(m)?;
    site::register(m)?;
    tune::register(m)?;
    Ok(())
}
