//! The stateless wvbi worker. It rebuilds every stochastic input from its seed (so it never needs to
//! receive or keep anything that matters) and keeps what is expensive to rebuild in bounded caches;
//! leasing, running and reporting jobs follow with the farm.

pub mod cache;

pub use cache::{ByteSize, LruCache};
