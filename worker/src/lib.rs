//! The stateless wvbi worker (DESIGN.md §3). It rebuilds every stochastic input from its seed, so it
//! never needs to receive or keep anything that matters, and keeps what is expensive to rebuild in
//! bounded caches ([`exec`]). [`client`] leases jobs from a coordinator, runs them on a thread pool and
//! reports the results; the `wvbi-worker` binary and `wvbi run` (in process) both use it.

pub mod cache;
pub mod client;
pub mod exec;

pub use cache::{ByteSize, LruCache};
pub use client::{run, Config, Exit, Fatal, Mode, Stats};
pub use exec::{Executor, JobError, WorkJob};

/// Reads a token given inline or in a file (its first line, trimmed).
pub fn read_token(token: Option<&str>, file: Option<&std::path::Path>) -> Result<String, String> {
    let t = match (token, file) {
        (Some(t), None) => t.trim().to_string(),
        (None, Some(p)) => std::fs::read_to_string(p)
            .map_err(|e| format!("--token-file {}: {e}", p.display()))?
            .lines()
            .next()
            .unwrap_or("")
            .trim()
            .to_string(),
        (Some(_), Some(_)) => return Err("give --token or --token-file, not both".into()),
        (None, None) => return Err("a token is required: --token T or --token-file F".into()),
    };
    if t.is_empty() {
        return Err("the token is empty".into());
    }
    Ok(t)
}
