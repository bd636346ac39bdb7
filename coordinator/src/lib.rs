//! The wvbi coordinator's library: the parts of the campaign farm that the `wvbi` binary and the tests
//! share — the synchronous [`scheduler`] core, the SQLite [`store`] and the gRPC [`service`] shell.

pub mod scheduler;
pub mod service;
pub mod store;
