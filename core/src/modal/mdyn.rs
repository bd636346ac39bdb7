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
//! The travelled elements become one girder whose nodes are ordered by X (the deck must run along X).
//! Shapes: lateral p = U2, vertical h = U3, torsion α = UR1. Mode shapes are taken as unit-modal-mass
//! normalised, which is what ABAQUS writes with mass normalisation (MDyn assumes the same).

use super::{Girder, ModalModel, Mode};

/// An error naming the file and line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct MdynError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

/// The five files' texts, by role.
pub struct MdynTexts<'a> {
    pub nodes: &'a str,
    pub modal: &'a str,
    pub frequencies: &'a str,
    pub beams: &'a str,
    pub vehicle_beams: &'a str,
}

fn rows<'a>(
    file: &'a str,
    text: &'a str,
    min_cols: usize,
) -> impl Iterator<Item = Result<(usize, Vec<f64>), MdynError>> + 'a {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(move |(i, l)| {
            let vals: Result<Vec<f64>, _> = l.split_whitespace().map(str::parse::<f64>).collect();
            match vals {
                Ok(v) if v.len() >= min_cols => Ok((i + 1, v)),
                Ok(v) => Err(MdynError {
                    file: file.into(),
                    line: i + 1,
                    message: format!("expected {min_cols} columns, found {}", v.len()),
                }),
                Err(e) => Err(MdynError {
                    file: file.into(),
                    line: i + 1,
                    message: format!("not a number: {e}"),
                }),
            }
        })
}

/// Parses an MDyn folder into a one-girder modal model.
pub fn parse(t: &MdynTexts, name: &str) -> Result<ModalModel, MdynError> {
    let err = |file: &str, line: usize, message: String| MdynError {
        file: file.into(),
        line,
        message,
    };
    let mut nodes: Vec<(i64, [f64; 3])> = Vec::new();
    for r in rows("NodeInformation.txt", t.nodes, 4) {
        let (_, v) = r?;
        nodes.push((v[0] as i64, [v[1], v[2], v[3]]));
    }
    if nodes.is_empty() {
        return Err(err("NodeInformation.txt", 0, "no nodes".into()));
    }
    let mut modes = Vec::new();
    for r in rows("FrequencyInformation.txt", t.frequencies, 2) {
        let (line, v) = r?;
        if v[0].is_nan() || v[0] <= 0.0 || !(0.0..100.0).contains(&v[1]) {
            return Err(err(
                "FrequencyInformation.txt",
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
        return Err(err("FrequencyInformation.txt", 0, "no modes".into()));
    }
    let modal: Vec<(usize, Vec<f64>)> =
        rows("ModalInformation.txt", t.modal, 6).collect::<Result<_, _>>()?;
    let nn = nodes.len();
    if modal.len() != nn * modes.len() {
        let line = modal.last().map_or(0, |r| r.0);
        return Err(err(
            "ModalInformation.txt",
            line,
            format!(
                "{} rows, but {} nodes × {} modes = {} are needed",
                modal.len(),
                nn,
                modes.len(),
                nn * modes.len()
            ),
        ));
    }
    let mut beams: std::collections::HashMap<i64, (i64, i64)> = Default::default();
    for r in rows("BeamInformation.txt", t.beams, 4) {
        let (_, v) = r?;
        beams.insert(v[0] as i64, (v[2] as i64, v[3] as i64));
    }
    let index: std::collections::HashMap<i64, usize> =
        nodes.iter().enumerate().map(|(i, n)| (n.0, i)).collect();
    let mut path: Vec<usize> = Vec::new();
    for r in rows("VehicleBeams.txt", t.vehicle_beams, 1) {
        let (line, v) = r?;
        let e = v[0] as i64;
        let (a, b) = *beams.get(&e).ok_or_else(|| {
            err(
                "VehicleBeams.txt",
                line,
                format!("element {e} is not in BeamInformation.txt"),
            )
        })?;
        for n in [a, b] {
            let i = *index.get(&n).ok_or_else(|| {
                err(
                    "BeamInformation.txt",
                    0,
                    format!("node {n} of element {e} is not in NodeInformation.txt"),
                )
            })?;
            path.push(i);
        }
    }
    path.sort_by(|a, b| nodes[*a].1[0].total_cmp(&nodes[*b].1[0]));
    path.dedup();
    if path.len() < 2 {
        return Err(err(
            "VehicleBeams.txt",
            0,
            "the vehicle path needs at least one element".into(),
        ));
    }
    let x: Vec<f64> = path.iter().map(|&i| nodes[i].1[0]).collect();
    if x.windows(2).any(|w| w[1] <= w[0]) {
        return Err(err(
            "NodeInformation.txt",
            0,
            "two nodes of the vehicle path share an X coordinate".into(),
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
    m.validate()
        .map_err(|e| err("ModalInformation.txt", 0, e))?;
    Ok(m)
}
