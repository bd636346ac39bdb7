//! Campaign and bridge specifications: the TOML files a user writes, parsed strictly
//! (`deny_unknown_fields`) and validated, with errors that name the file, the key and the allowed values.

pub mod bridge;
pub mod campaign;
pub mod matrix;
pub mod solver;

use std::path::{Path, PathBuf};

pub use bridge::{Bridge, BridgeSpec, Direction, Lane, PointKind, WindPoint};
pub use campaign::{
    Campaign, CampaignSpec, CampaignVehicle, Kernels, Numerics, RoadClass, RoadCoherenceModel,
    RoadSettings, Variance, WindSettings,
};
pub use matrix::{AdaptiveRecords, Records};

use crate::error::ConfigError;

/// The texts a campaign is made of, by file name: the campaign file, the bridge file it names, and any
/// tables they refer to. Parsing works on these texts so that a worker can build the same campaign from
/// assets it received over the network; [`CampaignSources::load`] reads them from disk.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CampaignSources {
    pub campaign_name: String,
    pub campaign_text: String,
    pub bridge_name: String,
    pub bridge_text: String,
    /// Extra tables (e.g. a road coherence CSV) by the path written in the campaign file.
    pub tables: Vec<(String, String)>,
}

fn read(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        file: path.display().to_string(),
        message: e.to_string(),
    })
}

fn resolve(base: &Path, rel: &str) -> PathBuf {
    let p = Path::new(rel);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.parent().unwrap_or(Path::new(".")).join(p)
    }
}

impl CampaignSources {
    /// Reads a campaign file and the files it refers to (paths relative to the campaign file).
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let campaign_name = path.display().to_string();
        let campaign_text = read(path)?;
        let spec = CampaignSpec::parse(&campaign_name, &campaign_text)?;
        campaign::check_path_keys(&campaign_name, &spec)?;
        let bridge_path = resolve(path, &spec.bridge);
        let bridge_name = bridge_path.display().to_string();
        let bridge_text = read(&bridge_path)?;
        let mut tables = Vec::new();
        let mut files: Vec<&String> = spec.road.coherence_table.iter().collect();
        files.extend(spec.solver.deck_coefficients.iter());
        if let Some(m) = &spec.solver.modal_model {
            if resolve(path, m).is_dir() {
                // An MDyn/ABAQUS modal folder: its five files, each by `folder/name`.
                for f in crate::modal::mdyn::FILES {
                    let name = format!("{}/{f}", m.trim_end_matches('/'));
                    tables.push((name.clone(), read(&resolve(path, &name))?));
                }
            } else {
                files.push(m);
            }
        }
        for v in &spec.vehicles {
            files.push(&v.file);
            files.extend(v.aero_table.iter());
            for t in &v.lane_aero_tables {
                files.extend(t.file.iter().chain(t.derive.iter()));
            }
        }
        for t in files {
            if !tables.iter().any(|(n, _): &(String, String)| n == t) {
                tables.push((t.clone(), read(&resolve(path, t))?));
            }
        }
        Ok(CampaignSources {
            campaign_name,
            campaign_text,
            bridge_name,
            bridge_text,
            tables,
        })
    }

    /// Parses and validates everything.
    pub fn build(&self) -> Result<Campaign, ConfigError> {
        Campaign::from_sources(self)
    }
}

/// Maps a TOML deserialisation error to a [`ConfigError`] naming the file.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    file: &str,
    text: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_string(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// Checks that a number is finite and inside `[lo, hi]`.
pub(crate) fn check_range(
    file: &str,
    key: &str,
    v: f64,
    lo: f64,
    hi: f64,
) -> Result<(), ConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            key,
            format!("{v} is out of range; allowed: {lo} to {hi}"),
        ))
    }
}

impl CampaignSources {
    /// The shipped paper campaign (`examples/paper.toml` with its bridge and vehicles), embedded.
    pub fn embedded_paper() -> Self {
        CampaignSources {
            campaign_name: "examples/paper.toml".into(),
            campaign_text: include_str!("../../../examples/paper.toml").into(),
            bridge_name: "examples/orwell.toml".into(),
            bridge_text: include_str!("../../../examples/orwell.toml").into(),
            tables: vec![
                (
                    "vehicles/vehicle1.toml".into(),
                    include_str!("../../../examples/vehicles/vehicle1.toml").into(),
                ),
                (
                    "vehicles/vehicle2.toml".into(),
                    include_str!("../../../examples/vehicles/vehicle2.toml").into(),
                ),
                (
                    "aero/orwell-lanes.toml".into(),
                    include_str!("../../../examples/aero/orwell-lanes.toml").into(),
                ),
            ],
        }
    }
}

impl CampaignSources {
    /// The SHA-256 (64 lowercase hex digits) of the campaign's contents: the campaign text, the bridge
    /// text and every table by the name the campaign file gives it, in name order. File locations on the
    /// machine that read them are left out, so the same files give the same hash from any directory.
    pub fn content_hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let mut h = Sha256::new();
        let mut put = |s: &str| {
            h.update((s.len() as u64).to_le_bytes());
            h.update(s.as_bytes());
        };
        put("wvbi-campaign-bundle-v1");
        put(&self.campaign_text);
        put(&self.bridge_text);
        let mut tables: Vec<&(String, String)> = self.tables.iter().collect();
        tables.sort();
        for (name, text) in tables {
            put(name);
            put(text);
        }
        hex(&h.finalize())
    }

    /// The sources as one JSON document (what the store keeps and workers fetch).
    pub fn to_bundle(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Reads a bundle written by [`CampaignSources::to_bundle`].
    pub fn from_bundle(text: &str) -> Result<Self, ConfigError> {
        serde_json::from_str(text).map_err(|e| ConfigError::Parse {
            file: "campaign bundle".into(),
            message: e.to_string(),
        })
    }
}

/// Lowercase hex of bytes.
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
