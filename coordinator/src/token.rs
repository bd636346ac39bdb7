//! Bearer tokens of the coordinator: generated, given, or kept beside the database in `<db>.token`.

use std::io::Write;
use std::path::{Path, PathBuf};

/// A token problem.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TokenError {
    #[error("{}: {what}: {source}", path.display())]
    Io {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Read(String),
}

/// A random token: 32 bytes from the operating system's generator (through `rand`'s ThreadRng, a
/// CSPRNG seeded from it), as hex.
pub fn random_token() -> String {
    use rand::RngCore;
    let mut b = [0u8; 32];
    rand::rng().fill_bytes(&mut b);
    wvbi_core::config::hex(&b)
}

/// Where the token of a database is kept.
pub fn token_path(db: &Path) -> PathBuf {
    PathBuf::from(format!("{}.token", db.display()))
}

/// The token of `serve`: given (`token`, `token_file`), read from `<db>.token`, or generated into it
/// (mode 0600, written whole or not at all). `Ok((token, Some(path)))` when it was generated.
pub fn serve_token(
    token: Option<&str>,
    token_file: Option<&Path>,
    db: &Path,
) -> Result<(String, Option<PathBuf>), TokenError> {
    if token.is_some() || token_file.is_some() {
        return Ok((
            wvbi_worker::read_token(token, token_file)
                .map_err(|e| TokenError::Read(e.to_string()))?,
            None,
        ));
    }
    let path = token_path(db);
    if path.exists() {
        return Ok((
            wvbi_worker::read_token(None, Some(&path))
                .map_err(|e| TokenError::Read(e.to_string()))?,
            None,
        ));
    }
    let t = random_token();
    let tmp = path.with_extension("token.partial");
    let io = |what| {
        let p = tmp.clone();
        move |source| TokenError::Io {
            path: p,
            what,
            source,
        }
    };
    {
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(io("cannot write"))?;
        writeln!(f, "{t}").map_err(io("cannot write"))?;
        f.sync_all().map_err(io("cannot write"))?;
    }
    std::fs::rename(&tmp, &path).map_err(|source| TokenError::Io {
        path: path.clone(),
        what: "cannot write",
        source,
    })?;
    Ok((t, Some(path)))
}
