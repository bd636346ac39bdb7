//! Reader of the plain-text modal folder used by the public MDyn solver (exported from ABAQUS; metres and
//! radians; whitespace-separated columns, one record per line):
//!
//! - `NodeInformation.txt`: node label, X, Y, Z;
//! - `ModalInformation.txt`: U1 U2 U3 UR1 UR2 UR3 per node, in the order of `NodeInformation.txt`, one
//!   block of node rows per mode, modes stacked;
//! - `FrequencyInformation.txt`: frequency [Hz], damping [% of critical] per mode;
//! - `BeamInformation.txt`: element label, length, node 1, node 2, section;
//! - `VehicleBeams.txt`: the elements the vehicle path travels on (first column; a second column, the
//!   distance from the shear centre to the road surface, is read and kept).
//!
//! The travelled elements become one girder whose nodes are ordered by X (the deck must run along X),
//! named `path`. In a campaign (`solver.modal_model` naming the folder) it is renamed after the bridge
//! girder it models: the bridge file's only girder, or `solver.modal_girder`
//! ([`crate::Campaign::modal_folder_girder`]).
//! Shapes: lateral p = U2, vertical h = U3, torsion α = UR1. Mode shapes are taken as unit-modal-mass
//! normalised, which is what ABAQUS writes with mass normalisation (MDyn assumes the same).

use super::{Girder, ModalError, ModalModel, Mode};

/// The five files' texts, by role.
pub struct MdynTexts<'a> {
    pub nodes: &'a str,
    pub modal: &'a str,
    pub frequencies: &'a str,
    pub beams: &'a str,
    pub vehicle_beams: &'a str,
}

const NODES: &str = "NodeInformation.txt";
const MODAL: &str = "ModalInformation.txt";
const FREQUENCIES: &str = "FrequencyInformation.txt";
const BEAMS: &str = "BeamInformation.txt";
const VEHICLE_BEAMS: &str = "VehicleBeams.txt";

/// The five files of a modal folder, in the order of [`MdynTexts`]' fields.
pub const FILES: [&str; 5] = [NODES, MODAL, FREQUENCIES, BEAMS, VEHICLE_BEAMS];

fn line_error(file: &str, line: usize, message: String) -> ModalError {
    ModalError::Line {
        file: file.into(),
        line,
        message,
    }
}

fn file_error(file: &str, message: &str) -> ModalError {
    ModalError::File {
        file: file.into(),
        message: message.into(),
    }
}

/// The numeric rows of a file (blank and `#` lines skipped) with their line numbers (from 1); a row
/// with fewer than `min_cols` columns or a column that is not a finite number is an error naming the
/// line.
fn rows<'a>(
    file: &'a str,
    text: &'a str,
    min_cols: usize,
) -> impl Iterator<Item = Result<(usize, Vec<f64>), ModalError>> + 'a {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(move |(i, l)| {
            let line = i + 1;
            let mut vals = Vec::new();
            for (c, tok) in l.split_whitespace().enumerate() {
                let v = tok
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        line_error(
                            file,
                            line,
                            format!("column {}: `{tok}` is not a finite number", c + 1),
                        )
                    })?;
                vals.push(v);
            }
            if vals.len() < min_cols {
                return Err(line_error(
                    file,
                    line,
                    format!("expected {min_cols} columns, found {}", vals.len()),
                ));
            }
            Ok((line, vals))
        })
}

/// Parses an MDyn folder into a one-girder modal model named `name`, its girder named `path`. Errors name the file (by its name in the
/// folder) and, where one line is at fault, the line.
pub fn parse(t: &MdynTexts, name: &str) -> Result<ModalModel, ModalError> {
    let mut nodes: Vec<(i64, [f64; 3])> = Vec::new();
    for r in rows(NODES, t.nodes, 4) {
        let (_, v) = r?;
        nodes.push((v[0] as i64, [v[1], v[2], v[3]]));
    }
    if nodes.is_empty() {
        return Err(file_error(NODES, "no nodes"));
    }
    let mut modes = Vec::new();
    for r in rows(FREQUENCIES, t.frequencies, 2) {
        let (line, v) = r?;
        if v[0].is_nan() || v[0] <= 0.0 || !(0.0..100.0).contains(&v[1]) {
            return Err(line_error(
                FREQUENCIES,
                line,
                format!(
                    "frequency {} Hz and damping {} %: need f > 0, 0 ≤ ξ < 100 %",
                    v[0], v[1]
                ),
            ));
        }
        modes.push(Mode {
            frequency_hz: v[0],
            damping: v[1] / 100.0,
        });
    }
    if modes.is_empty() {
        return Err(file_error(FREQUENCIES, "no modes"));
    }
    let modal: Vec<(usize, Vec<f64>)> = rows(MODAL, t.modal, 6).collect::<Result<_, _>>()?;
    let nn = nodes.len();
    if modal.len() != nn * modes.len() {
        let message = format!(
            "{} rows, but {} nodes × {} modes = {} are needed",
            modal.len(),
            nn,
            modes.len(),
            nn * modes.len()
        );
        return Err(match modal.last() {
            Some(&(line, _)) => line_error(MODAL, line, message),
            None => file_error(MODAL, &message),
        });
    }
    // Element label → (node 1, node 2, line).
    let mut beams: std::collections::HashMap<i64, (i64, i64, usize)> = Default::default();
    for r in rows(BEAMS, t.beams, 4) {
        let (line, v) = r?;
        beams.insert(v[0] as i64, (v[2] as i64, v[3] as i64, line));
    }
    let index: std::collections::HashMap<i64, usize> =
        nodes.iter().enumerate().map(|(i, n)| (n.0, i)).collect();
    let mut path: Vec<usize> = Vec::new();
    for r in rows(VEHICLE_BEAMS, t.vehicle_beams, 1) {
        let (line, v) = r?;
        let e = v[0] as i64;
        let (a, b, beam_line) = *beams.get(&e).ok_or_else(|| {
            line_error(
                VEHICLE_BEAMS,
                line,
                format!("element {e} is not in {BEAMS}"),
            )
        })?;
        for n in [a, b] {
            let i = *index.get(&n).ok_or_else(|| {
                line_error(
                    BEAMS,
                    beam_line,
                    format!("node {n} of element {e} is not in {NODES}"),
                )
            })?;
            path.push(i);
        }
    }
    path.sort_by(|a, b| nodes[*a].1[0].total_cmp(&nodes[*b].1[0]));
    path.dedup();
    if path.len() < 2 {
        return Err(file_error(
            VEHICLE_BEAMS,
            "the vehicle path needs at least one element",
        ));
    }
    let x: Vec<f64> = path.iter().map(|&i| nodes[i].1[0]).collect();
    if let Some(w) = x.windows(2).position(|w| w[1] <= w[0]) {
        return Err(file_error(
            NODES,
            &format!(
                "two nodes of the vehicle path share the X coordinate {}",
                x[w]
            ),
        ));
    }
    let y = nodes[path[0]].1[1];
    let mut shapes = Vec::with_capacity(modes.len() * path.len() * 3);
    for n in 0..modes.len() {
        for &i in &path {
            let v = &modal[n * nn + i].1;
            shapes.extend_from_slice(&[v[1], v[2], v[3]]);
        }
    }
    let m = ModalModel {
        name: name.into(),
        girders: vec![Girder {
            name: "path".into(),
            y,
            x,
        }],
        modes,
        shapes: vec![shapes],
        supports: Vec::new(),
    };
    m.validate().map_err(|source| ModalError::FileModel {
        file: MODAL.into(),
        source,
    })?;
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-element beam along X with one mode.
    fn texts<'a>(nodes: &'a str, modal: &'a str) -> MdynTexts<'a> {
        MdynTexts {
            nodes,
            modal,
            frequencies: "1.5 2.0\n",
            beams: "1 5.0 11 12 1\n2 5.0 12 13 1\n",
            vehicle_beams: "1 0.5\n2 0.5\n",
        }
    }

    const NODES_OK: &str = "11 0.0 0.0 0.0\n12 5.0 0.0 0.0\n13 10.0 0.0 0.0\n";
    const MODAL_OK: &str = "0 0 0 0 0 0\n0 0 1 0 0 0\n0 0 0 0 0 0\n";

    #[test]
    fn a_good_folder_reads() {
        let m = parse(&texts(NODES_OK, MODAL_OK), "beam").expect("valid folder");
        assert_eq!(m.girders[0].x, vec![0.0, 5.0, 10.0]);
        assert_eq!(m.modes[0].damping, 0.02);
    }

    #[test]
    fn a_malformed_line_names_file_line_and_column() {
        let nodes = "# label x y z\n11 0.0 0.0 0.0\n12 5.0 abc 0.0\n13 10.0 0.0 0.0\n";
        let e = parse(&texts(nodes, MODAL_OK), "beam").expect_err("bad number");
        assert_eq!(
            e.to_string(),
            "NodeInformation.txt:3: column 3: `abc` is not a finite number"
        );
        assert!(matches!(e, ModalError::Line { line: 3, .. }), "{e:?}");
    }

    #[test]
    fn a_missing_column_names_file_and_line() {
        let modal = "0 0 0 0 0 0\n0 0 1 0 0\n0 0 0 0 0 0\n";
        let e = parse(&texts(NODES_OK, modal), "beam").expect_err("short row");
        assert_eq!(
            e.to_string(),
            "ModalInformation.txt:2: expected 6 columns, found 5"
        );
    }

    #[test]
    fn a_missing_node_names_the_beam_line() {
        let beams = "1 5.0 11 12 1\n2 5.0 12 14 1\n";
        let e = parse(
            &MdynTexts {
                beams,
                ..texts(NODES_OK, MODAL_OK)
            },
            "beam",
        )
        .expect_err("node 14");
        assert_eq!(
            e.to_string(),
            "BeamInformation.txt:2: node 14 of element 2 is not in NodeInformation.txt"
        );
    }

    #[test]
    fn an_empty_file_is_named_once() {
        let e = parse(&texts("", MODAL_OK), "beam").expect_err("no nodes");
        assert_eq!(e.to_string(), "NodeInformation.txt: no nodes");
    }
}
