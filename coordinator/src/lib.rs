//! The wvbi coordinator's library: the parts of the campaign farm that the `wvbi` binary and the tests
//! share — the synchronous [`scheduler`] core, the [`store`] behind its `CampaignStore` trait (SQLite and
//! in memory), the gRPC [`service`] shell and the coordinator's bearer [`token`]s.

pub mod credentials;
pub mod metrics;
pub mod scheduler;
pub mod service;
pub mod store;
pub mod token;
