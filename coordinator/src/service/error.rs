//! The service's errors and their one mapping to gRPC status codes.

use wvbi_proto::tonic::Status;

use super::SolverVersionError;
use crate::store::StoreError;

/// Why a request or the coordinator's start-up failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// The store failed; the coordinator must stop (its memory would be ahead of its database).
    #[error("the coordinator's store failed: {0}")]
    Store(#[from] StoreError),
    /// The campaign cannot be served.
    #[error("{0}")]
    Campaign(String),
    /// A database, worker or result of another solver version than the coordinator's.
    #[error(transparent)]
    SolverVersion(#[from] SolverVersionError),
    /// A worker id the coordinator does not know (for example after a restart).
    #[error("unknown worker {0}: register again")]
    UnknownWorker(u64),
    /// A request field out of its allowed range.
    #[error("{0}")]
    InvalidArgument(String),
    /// No asset with that content hash.
    #[error("no asset with hash {0}")]
    NoSuchAsset(String),
    /// TLS certificate or key, listener, reflection: the server cannot start.
    #[error("{what}: {source}")]
    Transport {
        what: &'static str,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The server task ended with an error or panicked.
    #[error("the gRPC server stopped: {0}")]
    Server(String),
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Status {
        let msg = e.to_string();
        match e {
            ServiceError::Store(_) | ServiceError::Server(_) | ServiceError::Transport { .. } => {
                Status::unavailable(msg)
            }
            ServiceError::UnknownWorker(_) | ServiceError::NoSuchAsset(_) => Status::not_found(msg),
            ServiceError::InvalidArgument(_) => Status::invalid_argument(msg),
            ServiceError::Campaign(_) | ServiceError::SolverVersion(_) => {
                Status::failed_precondition(msg)
            }
        }
    }
}
