//! Reading a modal model from any supported source, chosen by what the path is: a modal folder (the
//! MDyn/ABAQUS text files), a native `.json` file, or a TOML file — a `[simply_supported]` beam, or a
//! bridge geometry file whose deck is built by the project's FE model (`fe.rs`). Formats: `docs/formats.md`,
//! "Modal models".

use std::path::Path;

use super::{beam::BeamFile, fe, mdyn, native, ModalError, ModalModel};

/// Why a modal source could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LoadError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Modal(#[from] ModalError),
    #[error("{0}")]
    Config(#[from] crate::ConfigError),
    #[error("{file}: not valid TOML: {message}")]
    Toml { file: String, message: String },
    /// A file of a modal folder (the message names the file inside the folder).
    #[error("{folder}/{source}")]
    Folder {
        folder: String,
        #[source]
        source: ModalError,
    },
    /// The FE model of a bridge geometry file failed.
    #[error("{file}: {source}")]
    Structure {
        file: String,
        #[source]
        source: ModalError,
    },
    #[error("{0}: not a modal folder, a native .json modal file or a bridge .toml")]
    Kind(String),
}

fn read(path: &Path) -> Result<String, LoadError> {
    std::fs::read_to_string(path).map_err(|source| LoadError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads an MDyn/ABAQUS modal folder: the model is named after the folder, its one girder `path` (no
/// bridge file here to name it after; a campaign names it, see [`crate::Campaign::modal_folder_girder`]).
fn folder(path: &Path) -> Result<ModalModel, LoadError> {
    let file = |name: &str| read(&path.join(name));
    let (nodes, modal, freqs, beams, vb) = (
        file("NodeInformation.txt")?,
        file("ModalInformation.txt")?,
        file("FrequencyInformation.txt")?,
        file("BeamInformation.txt")?,
        file("VehicleBeams.txt")?,
    );
    let texts = mdyn::MdynTexts {
        nodes: &nodes,
        modal: &modal,
        frequencies: &freqs,
        beams: &beams,
        vehicle_beams: &vb,
    };
    let name = path
        .file_name()
        .map_or("modal folder".into(), |n| n.to_string_lossy().to_string());
    mdyn::parse(&texts, &name).map_err(|source| LoadError::Folder {
        folder: path.display().to_string(),
        source,
    })
}

/// Reads a modal model from a modal folder, a native `.json` file or a TOML file (a
/// `[simply_supported]` beam, or a bridge geometry file built by the FE model, its `[structure]` or the
/// reference bridge's defaults).
pub fn load(path: &Path) -> Result<ModalModel, LoadError> {
    if path.is_dir() {
        return folder(path);
    }
    let text = read(path)?;
    let file = path.display().to_string();
    match path.extension().and_then(|e| e.to_str()) {
        Some("json") => Ok(native::from_json(&file, &text)?),
        Some("toml") => {
            let value: toml::Value = toml::from_str(&text).map_err(|e| LoadError::Toml {
                file: file.clone(),
                message: e.to_string(),
            })?;
            if value.get("simply_supported").is_some() {
                Ok(BeamFile::parse(&file, &text)?)
            } else {
                let bridge = crate::Bridge::parse(&file, &text)?;
                let spec = bridge.spec.structure.clone().unwrap_or_default();
                let (m, _report) = fe::reference_modes(&bridge, &spec)
                    .map_err(|source| LoadError::Structure { file, source })?;
                Ok(m)
            }
        }
        _ => Err(LoadError::Kind(file)),
    }
}
