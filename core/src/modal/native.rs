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

use super::{Girder, ModalError, ModalModel, Mode};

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

/// A JSON syntax or structure error as a [`ModalError::Line`] (serde's own " at line … column …"
/// suffix moved to the front).
fn syntax_error(file: &str, e: &serde_json::Error) -> ModalError {
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let message = full.strip_suffix(&suffix).unwrap_or(&full);
    ModalError::Line {
        file: file.into(),
        line: e.line(),
        message: format!("column {}: {message}", e.column()),
    }
}

/// Reads native JSON; errors name the file and the line (syntax, unknown or missing keys, wrong types)
/// or the field (shape tables that do not fit the girders).
pub fn from_json(file: &str, text: &str) -> Result<ModalModel, ModalError> {
    let f: File = serde_json::from_str(text).map_err(|e| syntax_error(file, &e))?;
    if f.format != FORMAT {
        return Err(ModalError::Field {
            file: file.into(),
            field: "format".into(),
            message: format!("`{}` is not supported; expected `{FORMAT}`", f.format),
        });
    }
    let mut shapes: Vec<Vec<f64>> = f
        .girders
        .iter()
        .map(|g| Vec::with_capacity(f.modes.len() * g.x.len() * 3))
        .collect();
    let mut modes = Vec::new();
    for (n, fm) in f.modes.iter().enumerate() {
        if fm.shapes.len() != f.girders.len() {
            return Err(ModalError::Field {
                file: file.into(),
                field: format!("modes[{n}].shapes"),
                message: format!(
                    "{} shape tables for {} girders; one per girder is needed",
                    fm.shapes.len(),
                    f.girders.len()
                ),
            });
        }
        for (g, s) in fm.shapes.iter().enumerate() {
            let gi = &f.girders[g];
            if s.len() != gi.x.len() {
                return Err(ModalError::Field {
                    file: file.into(),
                    field: format!("modes[{n}].shapes[{g}]"),
                    message: format!(
                        "{} shape rows for the {} nodes of girder {}",
                        s.len(),
                        gi.x.len(),
                        gi.name
                    ),
                });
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
    m.validate().map_err(|source| ModalError::FileModel {
        file: file.into(),
        source,
    })?;
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(shapes: &str) -> String {
        format!(
            r#"{{"format": "{FORMAT}", "name": "t",
  "girders": [{{"name": "south", "y": -7.0, "x": [0.0, 5.0, 10.0]}}],
  "modes": [{{"frequency_hz": 1.0, "damping": 0.01,
    "shapes": {shapes}}}]}}"#
        )
    }

    #[test]
    fn a_good_file_reads() {
        let m = from_json("m.json", &file("[[[0, 0, 0], [0, 1, 0], [0, 0, 0]]]")).expect("valid");
        assert_eq!(m.n_modes(), 1);
        assert_eq!(from_json("m.json", &to_json(&m)).expect("round trip"), m);
    }

    #[test]
    fn too_few_shape_rows_name_the_field() {
        let e = from_json("bad.json", &file("[[[0, 0, 0], [0, 1, 0]]]")).expect_err("2 rows");
        assert_eq!(
            e.to_string(),
            "bad.json: modes[0].shapes[0]: 2 shape rows for the 3 nodes of girder south"
        );
        let e = from_json("bad.json", &file("[]")).expect_err("no table");
        assert_eq!(
            e.to_string(),
            "bad.json: modes[0].shapes: 0 shape tables for 1 girders; one per girder is needed"
        );
    }

    #[test]
    fn a_wrong_shape_value_names_file_and_line_once() {
        let e = from_json("bad.json", &file("[[[0, 0, 0], [0, 1], [0, 0, 0]]]"))
            .expect_err("2 components");
        let t = e.to_string();
        assert!(t.starts_with("bad.json:4: column "), "{t}");
        assert!(t.contains("expected an array of length 3"), "{t}");
        assert_eq!(t.matches("bad.json").count(), 1, "{t}");
        assert!(!t.contains("at line"), "{t}");
        let e = from_json(
            "bad.json",
            &file("[[[0, 0, 0], [0, 1, 0], [0, 0, 0]]]").replace("\"y\"", "\"z\""),
        )
        .expect_err("unknown key");
        assert!(e.to_string().starts_with("bad.json:2: column "), "{e}");
    }

    #[test]
    fn an_inconsistent_model_names_the_file() {
        let text = file("[[[0, 0, 0], [0, 1, 0], [0, 0, 0]]]")
            .replace("[0.0, 5.0, 10.0]", "[0.0, 5.0, 5.0]");
        let e = from_json("bad.json", &text).expect_err("node order");
        assert_eq!(
            e.to_string(),
            "bad.json: girder south: needs two or more nodes with x strictly increasing"
        );
    }
}
