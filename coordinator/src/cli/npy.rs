//! NumPy `.npy` (format 1.0) writing, and the atomic file writes every command uses: data goes to a
//! temporary file beside the target and is renamed over it only when complete, so an interrupted or
//! failed command never leaves a half-written file under the user's name.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// Writes `path` atomically: `fill` writes the content to a temporary file, which is then synced and
/// renamed over `path`. On error the temporary file is removed and `path` is untouched.
pub fn write_atomic(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<()> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file name", path.display()))?;
    let tmp: PathBuf = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut w = BufWriter::with_capacity(1 << 20, File::create(&tmp)?);
        fill(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("{}: cannot write", path.display()));
    }
    Ok(())
}

/// The `.npy` header for a C-ordered array of `descr` (e.g. `<f8`) and `shape`.
pub fn header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if dims.len() == 1 {
        format!("({},)", dims[0])
    } else {
        format!("({})", dims.join(", "))
    };
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Magic (6) + version (2) + header length (2) + dict + padding + '\n', a multiple of 64 bytes.
    let unpadded = 10 + dict.len() + 1;
    let total = unpadded.div_ceil(64) * 64;
    let mut h = Vec::with_capacity(total);
    h.extend_from_slice(b"\x93NUMPY\x01\x00");
    h.extend_from_slice(&((total - 10) as u16).to_le_bytes());
    h.extend_from_slice(dict.as_bytes());
    h.resize(total - 1, b' ');
    h.push(b'\n');
    h
}

/// A sample type that can be written little-endian.
pub trait LeBytes: Copy {
    const DESCR: &'static str;
    fn write_le(self, w: &mut impl Write) -> std::io::Result<()>;
}

impl LeBytes for f64 {
    const DESCR: &'static str = "<f8";
    fn write_le(self, w: &mut impl Write) -> std::io::Result<()> {
        w.write_all(&self.to_le_bytes())
    }
}

impl LeBytes for f32 {
    const DESCR: &'static str = "<f4";
    fn write_le(self, w: &mut impl Write) -> std::io::Result<()> {
        w.write_all(&self.to_le_bytes())
    }
}

/// Writes a C-ordered array as `.npy`, atomically.
pub fn write_npy<T: LeBytes>(path: &Path, shape: &[usize], data: &[T]) -> Result<()> {
    anyhow::ensure!(
        shape.iter().product::<usize>() == data.len(),
        "array shape does not match its data"
    );
    write_atomic(path, |w| {
        w.write_all(&header(T::DESCR, shape))?;
        for v in data {
            v.write_le(w)?;
        }
        Ok(())
    })
}

/// Writes pretty JSON, atomically.
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    write_atomic(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        w.write_all(b"\n")
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_aligned_and_parsable() {
        let h = header("<f8", &[3, 124, 100000]);
        assert_eq!(h.len() % 64, 0);
        assert_eq!(&h[..8], b"\x93NUMPY\x01\x00");
        let len = u16::from_le_bytes([h[8], h[9]]) as usize;
        assert_eq!(len + 10, h.len());
        let text = std::str::from_utf8(&h[10..]).unwrap();
        assert!(text
            .starts_with("{'descr': '<f8', 'fortran_order': False, 'shape': (3, 124, 100000), }"));
        assert!(text.ends_with('\n'));
        assert!(std::str::from_utf8(&header("<f4", &[7])[10..])
            .unwrap()
            .contains("(7,)"));
    }

    #[test]
    fn failed_write_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        let r = write_atomic(&p, |_| Err(std::io::Error::other("boom")));
        assert!(r.is_err());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        write_npy(&p, &[2], &[1.0f64, 2.0]).unwrap();
        let b = std::fs::read(&p).unwrap();
        let h = header("<f8", &[2]).len();
        assert_eq!(b.len(), h + 16);
        assert_eq!(
            f64::from_le_bytes(b[h + 8..h + 16].try_into().unwrap()),
            2.0
        );
    }
}
