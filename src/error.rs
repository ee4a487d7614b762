//! The library's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in `ceslam`'s library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value outside its allowed range; names the field, the value and the rule.
    #[error("invalid configuration: `{field}` = {value}; allowed: {allowed}")]
    InvalidConfig {
        /// Dotted key, e.g. `planner.elite_fraction`.
        field: String,
        /// The rejected value as written.
        value: String,
        /// The rule the value broke, in words.
        allowed: String,
    },
    /// A configuration file that is not valid TOML or has unknown or mistyped keys.
    #[error("cannot read configuration {path}: {message}")]
    ConfigParse {
        /// The file.
        path: PathBuf,
        /// The parser's message (it names the key and what was expected).
        message: String,
    },
    /// A file or folder could not be read or written.
    /// (The OS error is a field, not a `source`, so that error chains print it once.)
    #[error("{context}: {error}")]
    Io {
        /// What was being done, with the path.
        context: String,
        /// The operating system's error.
        error: std::io::Error,
    },
    /// A folder or store another live process is writing (its lock file names it).
    #[error("{what} is in use by {holder} (lock file {path}); if that process no longer runs, remove the lock file")]
    Locked {
        /// What is locked, e.g. `the study store S`.
        what: String,
        /// The holder, e.g. `pid 123 on host h`.
        holder: String,
        /// The lock file.
        path: PathBuf,
    },
    /// A numerical failure, e.g. a covariance that is not positive definite.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The GPU path failed or the device cannot meet a request (the message names the limit).
    #[error("GPU: {0}")]
    Gpu(String),
    /// A study spec that cannot be read or names a bad key or value (the message says which
    /// and what is allowed).
    #[error("study spec {path}: {message}")]
    Spec {
        /// The spec file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A study store that is damaged, foreign to the spec, or cannot be merged.
    #[error("study store {path}: {message}")]
    Store {
        /// The store's folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A figure could not be drawn (missing or malformed input, or the drawing backend failed).
    #[error("plot: {0}")]
    Plot(String),
}

impl Error {
    /// An [`Error::InvalidConfig`] from its three parts.
    pub fn invalid(field: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        Error::InvalidConfig {
            field: field.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }

    /// An [`Error::Io`] with a context line.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Error::Io {
            context: context.into(),
            error: source,
        }
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
