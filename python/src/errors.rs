//! The library's errors as Python exceptions, with the text the CLI prints
//! ([`ceslam::Error::report`]).

use std::io::ErrorKind;

use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyKeyboardInterrupt, PyOSError, PyPermissionError,
    PyRuntimeError, PyValueError,
};
use pyo3::{create_exception, PyErr};

create_exception!(
    _ceslam,
    CeslamError,
    PyRuntimeError,
    "A failure of ceslam's library that is none of the more specific errors."
);
create_exception!(
    _ceslam,
    ConfigError,
    PyValueError,
    "A configuration or study spec key, value or file that is refused; the message names the key, the value and the rule."
);
create_exception!(
    _ceslam,
    GpuError,
    PyRuntimeError,
    "The GPU path failed or no adapter can serve it."
);
create_exception!(
    _ceslam,
    StoreError,
    PyRuntimeError,
    "A study store that is damaged, foreign to its spec, or cannot be compared."
);

/// The Python exception of a library error: `ConfigError` for configuration and spec errors,
/// `GpuError` for the GPU path, `StoreError` for stores, an `OSError` (the subclass of its
/// kind) for files (`FileExistsError` for an `out` folder that cannot be a new run folder),
/// `KeyboardInterrupt` for a stop request, `CeslamError` for the rest.
pub(crate) fn to_py(e: ceslam::Error) -> PyErr {
    use ceslam::Error as E;
    let text = e.report();
    match &e {
        E::InvalidConfig { .. } | E::ConfigParse { .. } | E::Spec { .. } => {
            ConfigError::new_err(text)
        }
        E::Gpu(_) | E::Wgpu { .. } => GpuError::new_err(text),
        E::Store { .. } | E::Compare(_) => StoreError::new_err(text),
        E::Io { error, .. } => match error.kind() {
            ErrorKind::NotFound => PyFileNotFoundError::new_err(text),
            ErrorKind::PermissionDenied => PyPermissionError::new_err(text),
            ErrorKind::AlreadyExists => PyFileExistsError::new_err(text),
            _ => PyOSError::new_err(text),
        },
        E::Locked { .. } => PyOSError::new_err(text),
        E::OutFolder { .. } => PyFileExistsError::new_err(text),
        E::Interrupted { .. } => PyKeyboardInterrupt::new_err(text),
        _ => CeslamError::new_err(text),
    }
}

/// A `ConfigError` for an argument of the binding itself, in the library's words:
/// "invalid configuration: `name` = value; allowed: rule".
pub(crate) fn invalid(name: &str, value: impl std::fmt::Display, allowed: &str) -> PyErr {
    to_py(ceslam::Error::invalid(name, value, allowed))
}
