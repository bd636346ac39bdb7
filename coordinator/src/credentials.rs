//! Per-worker credentials (`wvbi serve --tokens-file F`): one `name token` pair per line, beside the
//! campaign's shared token. Each worker (or group of workers) gets its own token, so that one can be
//! revoked by removing its line and sending the coordinator SIGHUP, and the results it sent can be
//! told apart (`workers.credential`).
//!
//! The file: one credential per line, `NAME TOKEN` separated by spaces or tabs; blank lines and lines
//! starting with `#` are ignored. A name is 1–64 characters of `0-9A-Za-z._-` and not `shared` (the
//! name of the shared token); a token is at least [`MIN_TOKEN_BYTES`] bytes of printable ASCII without
//! spaces. Names and tokens are unique.

use std::path::{Path, PathBuf};

/// The shortest token accepted, bytes (128 bits of hex need 32).
pub const MIN_TOKEN_BYTES: usize = 16;

/// The name of the campaign's shared token as a credential.
pub const SHARED: &str = "shared";

/// A credentials file that cannot be used, with the file and line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CredentialsError {
    #[error("--tokens-file {}: cannot read: {source}", .path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("--tokens-file {}:{line}: {message}", .path.display())]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("--tokens-file {}: no credentials (expected lines `NAME TOKEN`)", .path.display())]
    Empty { path: PathBuf },
}

/// Named tokens, in file order.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Credentials {
    pub named: Vec<(String, String)>,
}

impl Credentials {
    /// Reads and checks a credentials file.
    pub fn read(path: &Path) -> Result<Credentials, CredentialsError> {
        let text = std::fs::read_to_string(path).map_err(|source| CredentialsError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses the text of a credentials file (`path` names it in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Credentials, CredentialsError> {
        let mut named: Vec<(String, String)> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let bad = |message: String| CredentialsError::Line {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            };
            let mut parts = line.split_whitespace();
            let (Some(name), Some(token), None) = (parts.next(), parts.next(), parts.next()) else {
                return Err(bad("expected `NAME TOKEN` (two fields)".into()));
            };
            let name_ok = (1..=64).contains(&name.len())
                && name
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"._-".contains(&b));
            if !name_ok {
                return Err(bad(format!(
                    "name `{name}`: expected 1 to 64 characters of 0-9, A-Z, a-z, `.`, `_` and `-`"
                )));
            }
            if name == SHARED {
                return Err(bad(format!(
                    "name `{SHARED}` is reserved for the shared token (--token, --token-file)"
                )));
            }
            if token.len() < MIN_TOKEN_BYTES || !token.bytes().all(|b| b.is_ascii_graphic()) {
                return Err(bad(format!(
                    "the token of `{name}` must be at least {MIN_TOKEN_BYTES} bytes of printable ASCII \
                     (it has {})",
                    token.len()
                )));
            }
            if named.iter().any(|(n, _)| n == name) {
                return Err(bad(format!("name `{name}` given twice")));
            }
            if let Some((other, _)) = named.iter().find(|(_, t)| t == token) {
                return Err(bad(format!("the token of `{name}` is also `{other}`'s")));
            }
            named.push((name.to_string(), token.to_string()));
        }
        if named.is_empty() {
            return Err(CredentialsError::Empty {
                path: path.to_path_buf(),
            });
        }
        Ok(Credentials { named })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Credentials, String> {
        Credentials::parse(Path::new("t.tokens"), text).map_err(|e| e.to_string())
    }

    #[test]
    fn a_credentials_file_parses_and_each_mistake_names_its_line() {
        let c = parse("# workers\nnode-1 0123456789abcdef0123\n\n node.2\t fedcba9876543210xx \n")
            .unwrap();
        assert_eq!(
            c.named,
            [
                ("node-1".to_string(), "0123456789abcdef0123".to_string()),
                ("node.2".to_string(), "fedcba9876543210xx".to_string())
            ]
        );
        let long = "0123456789abcdef";
        for (text, want) in [
            ("a\n", "t.tokens:1: expected `NAME TOKEN` (two fields)"),
            ("a b c\n", "t.tokens:1: expected `NAME TOKEN`"),
            (
                "# x\nn short\n",
                "t.tokens:2: the token of `n` must be at least 16 bytes",
            ),
            (
                &format!("shared {long}\n"),
                "t.tokens:1: name `shared` is reserved",
            ),
            (
                &format!("a/b {long}\n"),
                "t.tokens:1: name `a/b`: expected 1 to 64",
            ),
            (
                &format!("a {long}1\na {long}2\n"),
                "t.tokens:2: name `a` given twice",
            ),
            (
                &format!("a {long}\nb {long}\n"),
                "t.tokens:2: the token of `b` is also `a`'s",
            ),
            ("# only comments\n", "t.tokens: no credentials"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }
}
