//! wvbi's native modal file: one JSON object
//!
//! ```json
//! { "format": "wvbi-modal-v1", "name": "…",
//!   "girders": [ { "name": "south", "y": -7.0, "x": [0.0, 5.0, …] } ],
//!   "modes": [ { "frequency_hz": 0.5, "damping": 0.01,
//!                "shapes": [ [ [p, h, alpha], … one per node of girder 0 ], … one per girder ] } ] }
//! ```
//!
//! Units: metres, radians, Hz; shapes normalised to unit modal mass; damping as a ratio (0.01 = 1 %).

use serde::{Deserialize, Serialize};

use super::{Girder, ModalModel, Mode};

pub const FORMAT: &str = "wvbi-modal-v1";

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    format: String,
    name: String,
    girders: Vec<Girder>,
    modes: Vec<FileMode>,
    /// x of the supports P1, P2, …, when known (optional).
    #[serde(default)]
    supports: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileMode {
    frequency_hz: f64,
    damping: f64,
    shapes: Vec<Vec<[f64; 3]>>,
}

/// Writes a model as native JSON.
pub fn to_json(m: &ModalModel) -> String {
    let modes = (0..m.n_modes())
        .map(|n| FileMode {
            frequency_hz: m.modes[n].frequency_hz,
            damping: m.modes[n].damping,
            shapes: m
                .girders
                .iter()
                .enumerate()
                .map(|(g, gi)| {
                    let nn = gi.x.len();
                    (0..nn)
                        .map(|j| {
                            let s = &m.shapes[g][(n * nn + j) * 3..(n * nn + j) * 3 + 3];
                            [s[0], s[1], s[2]]
                        })
                        .collect()
                })
                .collect(),
        })
        .collect();
    let f = File {
        format: FORMAT.into(),
        name: m.name.clone(),
        girders: m.girders.clone(),
        modes,
        supports: m.supports.clone(),
    };
    serde_json::to_string(&f).unwrap_or_default()
}

/// Reads native JSON; errors name the file and, for syntax errors, the line.
pub fn from_json(file: &str, text: &str) -> Result<ModalModel, String> {
    let f: File = serde_json::from_str(text).map_err(|e| format!("{file}:{}: {e}", e.line()))?;
    if f.format != FORMAT {
        return Err(format!(
            "{file}: format `{}` is not supported; expected `{FORMAT}`",
            f.format
        ));
    }
    let mut shapes: Vec<Vec<f64>> = f
        .girders
        .iter()
        .map(|g| Vec::with_capacity(f.modes.len() * g.x.len() * 3))
        .collect();
    let mut modes = Vec::new();
    for (n, fm) in f.modes.iter().enumerate() {
        if fm.shapes.len() != f.girders.len() {
            return Err(format!(
                "{file}: mode {}: {} shape tables for {} girders",
                n + 1,
                fm.shapes.len(),
                f.girders.len()
            ));
        }
        for (g, s) in fm.shapes.iter().enumerate() {
            if s.len() != f.girders[g].x.len() {
                return Err(format!(
                    "{file}: mode {}, girder {}: {} shape rows for {} nodes",
                    n + 1,
                    g,
                    s.len(),
                    f.girders[g].x.len()
                ));
            }
            for v in s {
                shapes[g].extend_from_slice(v);
            }
        }
        modes.push(Mode {
            frequency_hz: fm.frequency_hz,
            damping: fm.damping,
        });
    }
    let m = ModalModel {
        name: f.name,
        girders: f.girders,
        modes,
        shapes,
        supports: f.supports,
    };
    m.validate().map_err(|e| format!("{file}: {e}"))?;
    Ok(m)
}
