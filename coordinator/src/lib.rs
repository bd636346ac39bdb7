//! The wvbi coordinator's library: the parts of the campaign farm that the `wvbi` binary and the tests
//! share. Today: the synchronous scheduler core.

pub mod scheduler;
