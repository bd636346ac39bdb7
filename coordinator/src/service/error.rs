//! The service's errors and their one mapping to gRPC status codes.

use wvbi_proto::tonic::Status;

use super::SolverVersionError;
use crate::store::StoreError;

impl From<StoreError> for ServiceError {
    fn from(e: StoreError) -> Self {
        ServiceError::Store(e)
    }
}

/// A store error as the user reads it: a refusal of the campaign or the database as it is, or a
/// failure of the store.
fn store_text(e: &StoreError) -> String {
    match e {
        StoreError::CampaignChanged { .. }
        | StoreError::Campaign { .. }
        | StoreError::Config(_)
        | StoreError::NoCampaign
        | StoreError::NoDatabase(_)
        | StoreError::NotCampaign { .. }
        | StoreError::SchemaMismatch { .. }
        | StoreError::Locked(_) => e.to_string(),
        _ => format!("the coordinator's store failed: {e}"),
    }
}

/// Why a request or the coordinator's start-up failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ServiceError {
    /// The store failed, or refused the campaign (a changed campaign, another coordinator on the
    /// database); the coordinator must stop (its memory would be ahead of its database). The store's
    /// text is the message itself, not a source, so that a printed error chain says it once.
    #[error("{}", store_text(.0))]
    Store(StoreError),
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
    /// The call's credential may not act for the worker it names.
    #[error("{0}")]
    PermissionDenied(String),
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
            ServiceError::PermissionDenied(_) => Status::permission_denied(msg),
            ServiceError::Campaign(_) | ServiceError::SolverVersion(_) => {
                Status::failed_precondition(msg)
            }
        }
    }
}

#[cfg(test)]
mod store_text_tests {
    use super::*;

    /// A refused campaign change reads once, without calling it a store failure; a real store failure
    /// says so.
    #[test]
    fn store_errors_print_once() {
        let changed = ServiceError::from(StoreError::CampaignChanged {
            campaign: "c.toml".into(),
            changes: vec!["matrix.gusts_m_s: 34 removed".into()],
        });
        let text = format!("{:#}", anyhow::Error::from(changed));
        assert_eq!(text.matches("34 removed").count(), 1, "{text}");
        assert!(text.starts_with("c.toml: the campaign differs"), "{text}");
        let corrupt = ServiceError::from(StoreError::Corrupt("job 3 twice".into()));
        let text = format!("{:#}", anyhow::Error::from(corrupt));
        assert_eq!(
            text,
            "the coordinator's store failed: the database is inconsistent: job 3 twice; was it edited by hand?"
        );
    }
}
