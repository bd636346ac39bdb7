//! The gRPC contract between the wvbi coordinator and its workers (`wvbi.proto`); compiled by the farm issue.
