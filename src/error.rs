//! The library's one error type.
//!
//! Errors of the crates underneath (csv, toml, serde_json, wgpu) are kept as
//! [`std::error::Error::source`]s, not copied into the message: a variant's own message says
//! what was being done, its source says what the crate reported, and `{:#}` of an
//! `anyhow::Error` (what the binary prints) or [`Error::report`] joins them with `: `. The one
//! exception is [`Error::Io`] (see there).

use std::path::PathBuf;

/// The error of a crate underneath, kept as the source of an [`Error`].
pub type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

/// `: key `k`` when a key is known, else nothing.
fn at_key(key: &Option<String>) -> String {
    key.as_ref()
        .map_or(String::new(), |k| format!(": key `{k}`"))
}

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
    #[error("cannot read configuration {path}{}", at_key(.key))]
    ConfigParse {
        /// The file.
        path: PathBuf,
        /// The dotted key the parser stopped at, where it can be told.
        key: Option<String>,
        /// The TOML parser's error (it says what was expected, with the line).
        #[source]
        source: Source,
    },
    /// A run folder that cannot be used as one (`--out` names an existing, non-empty folder, a
    /// symbolic link, or a path without a name); says what it must be.
    #[error("the run folder {path} cannot be used: it must be {allowed}")]
    OutFolder {
        /// The folder as given.
        path: PathBuf,
        /// What a run folder must be, in words.
        allowed: String,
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
    /// The work was asked to stop (a signal, or Ctrl-C in the Python binding) and stopped at a
    /// safe point; `signal` is the signal number (2: SIGINT, 15: SIGTERM).
    #[error("interrupted by signal {signal}")]
    Interrupted {
        /// The signal number of the request.
        signal: i32,
    },
    /// A numerical failure, e.g. a covariance that is not positive definite.
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// The CPU evaluator's thread pool could not be started.
    #[error("cannot start {threads} CPU threads")]
    ThreadPool {
        /// Threads asked for.
        threads: usize,
        /// Rayon's error.
        #[source]
        source: rayon::ThreadPoolBuildError,
    },
    /// The GPU path failed or the device cannot meet a request (the message names the limit).
    #[error("GPU: {0}")]
    Gpu(String),
    /// A wgpu call failed (opening the device, waiting for it, mapping a buffer).
    #[error("GPU: {context}")]
    Wgpu {
        /// What was being done.
        context: String,
        /// wgpu's error (or the channel's, when a callback never came).
        #[source]
        source: Source,
    },
    /// A study spec that cannot be read or names a bad key or value (the message says which
    /// and what is allowed).
    #[error("study spec {path}: {message}")]
    Spec {
        /// The spec file.
        path: PathBuf,
        /// What is wrong.
        message: String,
        /// The TOML parser's error, where it found one.
        #[source]
        source: Option<Source>,
    },
    /// A study store that is damaged, foreign to the spec, or cannot be merged.
    #[error("study store {path}: {message}")]
    Store {
        /// The store's folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
        /// The csv or serde_json error underneath, if any.
        #[source]
        source: Option<Source>,
    },
    /// `ceslam study compare` cannot compare what it was given (the message says what and what
    /// is allowed).
    #[error("study compare: {0}")]
    Compare(String),
    /// A figure could not be drawn (missing or malformed input, or the drawing backend failed).
    #[error("plot: {0}")]
    Plot(String),
    /// A CSV file that a figure is drawn from cannot be read or parsed.
    #[error("plot: {context}")]
    PlotCsv {
        /// The file and what was being done.
        context: String,
        /// The csv crate's error.
        #[source]
        source: csv::Error,
    },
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

    /// This error and its sources, joined with `: ` (what the binary prints).
    pub fn report(&self) -> String {
        let mut out = self.to_string();
        let mut next = std::error::Error::source(self);
        while let Some(e) = next {
            out.push_str(": ");
            out.push_str(e.to_string().trim_end());
            next = e.source();
        }
        out
    }

    /// An [`Error::Wgpu`] from what was being done and wgpu's error.
    pub fn wgpu(context: impl Into<String>, source: impl Into<Source>) -> Self {
        Error::Wgpu {
            context: context.into(),
            source: source.into(),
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
