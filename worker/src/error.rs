//! Error types of the worker crate: [`WorkerError`] (the worker cannot start: token, campaign, modal
//! model); the errors of one job ([`crate::JobError`]) and those that end a running worker
//! ([`crate::Fatal`]) live with the code that raises them.

use std::path::PathBuf;

use thiserror::Error;
use wvbi_core::{ConfigError, ModalError};

/// The worker cannot start: no usable token, or a campaign whose files or modal model cannot be built.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum WorkerError {
    #[error("give --token or --token-file, not both")]
    TokenTwice,
    #[error("a token is required: --token T or --token-file F")]
    NoToken,
    #[error("the token is empty")]
    EmptyToken,
    #[error("--token-file {}: the first line is empty", .file.display())]
    EmptyTokenFile { file: PathBuf },
    #[error("--token-file {}: cannot read: {source}", .file.display())]
    TokenFile {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The campaign's files cannot be parsed or validated.
    #[error(transparent)]
    Campaign(#[from] ConfigError),
    /// The campaign's modal model cannot be read or built.
    #[error(transparent)]
    Modal(#[from] ModalError),
    /// The test-only fault-injection variable is malformed ([`crate::fault`]).
    #[error("{0}")]
    Faults(String),
}
