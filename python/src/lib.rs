//! `ceslam._ceslam`, the native module of the `ceslam` Python package: the library's
//! configuration, sector problems and evaluators, missions, the CE planner on one sector and
//! studies, with NumPy arrays in and out. The pure-Python `ceslam/__init__.py` re-exports it
//! and wraps the results (tables as dicts of arrays, `.to_pandas()`).
//!
//! Long calls run on a worker thread with the GIL released while the calling thread watches
//! for Ctrl-C ([`worker`]); errors become the exceptions of [`errors`].

use pyo3::prelude::*;

mod config;
mod errors;
mod evaluate;
mod mission;
mod study;
mod tables;
mod worker;

/// The native module.
#[pymodule]
fn _ceslam(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    // NumPy's C API is loaded now: loaded on first use instead, a KeyboardInterrupt pending
    // at that moment would fail the import.
    numpy::PyArray1::<f64>::zeros(py, 0, false);
    m.add("CeslamError", py.get_type::<errors::CeslamError>())?;
    m.add("ConfigError", py.get_type::<errors::ConfigError>())?;
    m.add("GpuError", py.get_type::<errors::GpuError>())?;
    m.add("StoreError", py.get_type::<errors::StoreError>())?;
    m.add("__version__", ceslam::output::VERSION)?;
    m.add("GIT_COMMIT", ceslam::output::GIT_COMMIT)?;
    m.add_class::<config::Config>()?;
    m.add_class::<evaluate::SectorProblem>()?;
    m.add_class::<evaluate::Evaluator>()?;
    m.add_function(wrap_pyfunction!(mission::run_native, m)?)?;
    m.add_function(wrap_pyfunction!(mission::minimise_native, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::rust_evaluate_seconds, m)?)?;
    m.add_function(wrap_pyfunction!(study::study_native, m)?)?;
    m.add_function(wrap_pyfunction!(study::read_store_native, m)?)?;
    Ok(())
}
