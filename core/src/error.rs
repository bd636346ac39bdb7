//! Error types of the core crate.

use thiserror::Error;

/// A campaign or bridge file, or a table it refers to, that cannot be used, with the file and the key
/// or line it concerns.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file is not valid TOML or does not match the expected structure (unknown or missing key,
    /// wrong type; the message comes from the TOML parser and names the key, line and column), or a
    /// table as a whole is unusable (too few rows).
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    /// A line of a table (CSV) is malformed or out of order; `line` counts from 1.
    #[error("{file}:{line}: {message}")]
    Line {
        file: String,
        line: usize,
        message: String,
    },
    /// A key has a value outside its allowed range or set.
    #[error("{file}: key `{key}`: {message}")]
    Invalid {
        file: String,
        key: String,
        message: String,
    },
    /// A file the campaign refers to could not be read.
    #[error("{file}: cannot read: {message}")]
    Io { file: String, message: String },
}

impl ConfigError {
    pub(crate) fn line(file: &str, line: usize, message: impl Into<String>) -> Self {
        ConfigError::Line {
            file: file.to_string(),
            line,
            message: message.into(),
        }
    }

    pub(crate) fn invalid(file: &str, key: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError::Invalid {
            file: file.to_string(),
            key: key.into(),
            message: message.into(),
        }
    }
}

/// A request for a stochastic input that does not fit the campaign (unknown lane, angle out of range…).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum InputError {
    #[error("{what}: {value} is not allowed; allowed: {allowed}")]
    OutOfRange {
        what: &'static str,
        value: String,
        allowed: String,
    },
    #[error("wind model: {0}")]
    Model(String),
    /// The crossing cannot be integrated (bad solver input or a failed factorisation).
    #[error(transparent)]
    Solver(#[from] crate::solver::SolverError),
}
