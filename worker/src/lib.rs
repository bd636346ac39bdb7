//! The stateless wvbi worker (docs/architecture.md). It rebuilds every stochastic input from its seed, so it
//! never needs to receive or keep anything that matters, and keeps what is expensive to rebuild in
//! bounded caches ([`exec`]). [`client`] leases jobs from a coordinator, runs them on a thread pool and
//! reports the results; the `wvbi-worker` binary and `wvbi run` (in process) both use it.

pub mod cache;
pub mod client;
mod error;
pub mod exec;
pub mod fault;
pub mod logging;

pub use cache::{ByteSize, LruCache};
pub use client::{result_message, run, Config, Exit, Fatal, Mode, Stats};
pub use error::WorkerError;
pub use exec::{Executor, JobError, WorkJob};

/// Reads a token given inline or in a file (its first line, trimmed).
pub fn read_token(
    token: Option<&str>,
    file: Option<&std::path::Path>,
) -> Result<String, WorkerError> {
    match (token, file) {
        (Some(t), None) => {
            let t = t.trim();
            if t.is_empty() {
                return Err(WorkerError::EmptyToken);
            }
            Ok(t.to_string())
        }
        (None, Some(p)) => {
            let text = std::fs::read_to_string(p).map_err(|source| WorkerError::TokenFile {
                file: p.to_path_buf(),
                source,
            })?;
            let t = text.lines().next().unwrap_or("").trim();
            if t.is_empty() {
                return Err(WorkerError::EmptyTokenFile {
                    file: p.to_path_buf(),
                });
            }
            Ok(t.to_string())
        }
        (Some(_), Some(_)) => Err(WorkerError::TokenTwice),
        (None, None) => Err(WorkerError::NoToken),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_inline_or_from_the_first_line_of_a_file() {
        assert_eq!(read_token(Some(" abc \n"), None).expect("inline"), "abc");
        let dir = std::env::temp_dir().join(format!("wvbi-token-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let f = dir.join("t.token");
        std::fs::write(&f, "  secret\nignored\n").expect("write");
        assert_eq!(read_token(None, Some(&f)).expect("file"), "secret");
        std::fs::write(&f, "\nsecret\n").expect("write");
        let e = read_token(None, Some(&f)).expect_err("empty first line");
        assert_eq!(
            e.to_string(),
            format!("--token-file {}: the first line is empty", f.display())
        );
        let missing = dir.join("missing.token");
        let e = read_token(None, Some(&missing)).expect_err("missing file");
        assert!(
            e.to_string().starts_with(&format!(
                "--token-file {}: cannot read: ",
                missing.display()
            )),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
        assert!(matches!(
            read_token(Some("a"), Some(&f)),
            Err(WorkerError::TokenTwice)
        ));
        assert!(matches!(read_token(None, None), Err(WorkerError::NoToken)));
        assert!(matches!(
            read_token(Some("  "), None),
            Err(WorkerError::EmptyToken)
        ));
    }
}
