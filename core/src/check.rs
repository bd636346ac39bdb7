//! Checks of a campaign as a whole, before anything runs (`wvbi check`; `plan`, `run` and `serve` run
//! them too): the modal model against the bridge geometry (length, girders, lanes), a structure that
//! would silently default to the reference bridge's, the coefficient tables' angle ranges and the wind
//! points against the deck and the approach. What one file says on its own is checked when the
//! campaign is built ([`crate::CampaignSources::build`]); these are the rules between files.

use crate::config::{Campaign, CampaignSources};
use crate::modal::ModalModel;

/// How a checked item fared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Severity {
    Ok,
    /// The campaign runs, but maybe not as the user thinks: said, never fatal.
    Warning,
    /// The campaign must not run.
    Error,
}

/// One checked item: what was checked and what was found.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    pub severity: Severity,
    /// What was checked, e.g. "modal model length".
    pub item: String,
    pub message: String,
}

/// The findings of [`check`], in the order checked.
#[derive(Debug, Clone, Default)]
pub struct CheckReport {
    pub findings: Vec<Finding>,
}

impl CheckReport {
    fn push(&mut self, severity: Severity, item: &str, message: impl Into<String>) {
        self.findings.push(Finding {
            severity,
            item: item.into(),
            message: message.into(),
        });
    }

    /// The findings of one severity.
    pub fn of(&self, severity: Severity) -> impl Iterator<Item = &Finding> {
        self.findings.iter().filter(move |f| f.severity == severity)
    }

    /// The errors, one a line, or `None` when there is none.
    pub fn error_text(&self) -> Option<String> {
        let lines: Vec<&str> = self
            .of(Severity::Error)
            .map(|f| f.message.as_str())
            .collect();
        (!lines.is_empty()).then(|| lines.join("\n"))
    }
}

/// Runs every check. The modal model is built here (the FE model of the bridge file, or read from
/// `solver.modal_model`); one that cannot be built is itself an error of the report.
pub fn check(src: &CampaignSources, c: &Campaign) -> CheckReport {
    let mut r = CheckReport::default();
    structure_source(src, c, &mut r);
    match crate::job::campaign_modal_model_untruncated(c) {
        Ok(full) => {
            let mut m = full.clone();
            m.truncate(c.spec.solver.mode_cap_hz, c.spec.solver.max_modes);
            modal_against_bridge(c, &full, &m, &mut r);
        }
        Err(e) => r.push(Severity::Error, "modal model", e.to_string()),
    }
    deck_coefficients(src, c, &mut r);
    vehicle_tables(c, &mut r);
    wind_points(c, &mut r);
    r
}

/// Where the modal model comes from, and the bridge file without `[structure]` and no modal model.
fn structure_source(src: &CampaignSources, c: &Campaign, r: &mut CheckReport) {
    let bf = &c.bridge_file;
    let item = "modal model source";
    if let Some((name, _)) = &c.modal_folder {
        r.push(
            Severity::Ok,
            item,
            format!("solver.modal_model = {name:?}: an MDyn/ABAQUS modal folder"),
        );
    } else if let Some((name, _)) = &c.modal_model_text {
        r.push(
            Severity::Ok,
            item,
            format!("solver.modal_model = {name:?}: a native modal file"),
        );
    } else if c.bridge.spec.structure.is_some() {
        r.push(
            Severity::Ok,
            item,
            format!("the FE model of {bf}, from its [structure] section"),
        );
    } else if is_reference_geometry(c) {
        r.push(
            Severity::Ok,
            item,
            format!(
                "the FE model of {bf} with the reference bridge's structure (no [structure] section; \
                 its spans are the reference bridge's)"
            ),
        );
    } else {
        r.push(
            Severity::Error,
            item,
            format!(
                "{}: the bridge file {bf} has no [structure] section and the campaign gives no \
                 solver.modal_model, so the reference (Orwell) bridge's structure would be used on this \
                 geometry (haunches at P9 and P10, restraint at P8–P14); give solver.modal_model (a \
                 native .json modal file or an MDyn/ABAQUS modal folder, relative to the campaign \
                 file) or a [structure] section in {bf}",
                src.campaign_name
            ),
        );
    }
}

/// Whether the bridge's spans are the reference bridge's (whose structure the defaults describe).
fn is_reference_geometry(c: &Campaign) -> bool {
    let reference = crate::CampaignSources::embedded_paper();
    crate::Bridge::parse(&reference.bridge_name, &reference.bridge_text)
        .is_ok_and(|b| b.spec.deck.spans_m == c.bridge.spec.deck.spans_m)
}

fn fmt_m(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The modal model's girders, length, supports and modes against the bridge geometry and the lanes.
fn modal_against_bridge(c: &Campaign, full: &ModalModel, m: &ModalModel, r: &mut CheckReport) {
    let bf = &c.bridge_file;
    let mf = modal_name(c);
    let b = &c.bridge;
    let spans: Vec<String> = b.spec.deck.spans_m.iter().map(|&s| fmt_m(s)).collect();
    let tol = 1e-3 * b.length.max(1.0);
    let mut length_ok = true;
    for g in &m.girders {
        let (x0, x1) = (g.x[0], g.x[g.x.len() - 1]);
        if (x0).abs() > tol || (x1 - b.length).abs() > tol {
            length_ok = false;
            r.push(
                Severity::Error,
                "modal model length",
                format!(
                    "{mf}: girder `{}` runs from x = {} to {} m ({} m long), but the deck of the bridge \
                     file {bf} is {} m long (deck.spans_m = [{}]); the modal girders must run from x = 0 \
                     to {} m",
                    g.name,
                    fmt_m(x0),
                    fmt_m(x1),
                    fmt_m(x1 - x0),
                    fmt_m(b.length),
                    spans.join(", "),
                    fmt_m(b.length)
                ),
            );
        }
    }
    if length_ok {
        r.push(
            Severity::Ok,
            "modal model length",
            format!(
                "{mf}: {} from x = 0 to {} m, the deck of {bf}",
                count(m.girders.len(), "girder", "girders"),
                fmt_m(b.length)
            ),
        );
    }
    if !m.supports.is_empty() {
        let same = m.supports.len() == b.pier_x.len()
            && m.supports
                .iter()
                .zip(&b.pier_x)
                .all(|(a, p)| (a - p).abs() <= tol);
        if !same {
            let list = |v: &[f64]| v.iter().map(|&x| fmt_m(x)).collect::<Vec<_>>().join(", ");
            r.push(
                Severity::Warning,
                "supports",
                format!(
                    "{mf}: supports at x = {} m, but the piers of {bf} are at x = {} m (span names in \
                     reports follow the modal model's)",
                    list(&m.supports),
                    list(&b.pier_x)
                ),
            );
        }
    }
    if m.n_modes() == 0 {
        r.push(
            Severity::Error,
            "modes",
            format!(
                "{mf}: none of its {} is at or below solver.mode_cap_hz = {} Hz (the lowest is {} Hz); \
                 raise solver.mode_cap_hz",
                count(full.n_modes(), "mode", "modes"),
                c.spec.solver.mode_cap_hz,
                full.modes
                    .iter()
                    .map(|x| x.frequency_hz)
                    .fold(f64::INFINITY, f64::min)
            ),
        );
        return;
    }
    r.push(
        Severity::Ok,
        "modes",
        format!(
            "{} of {} kept (≤ {} Hz, at most {}), {:.3} to {:.3} Hz",
            m.n_modes(),
            full.n_modes(),
            c.spec.solver.mode_cap_hz,
            c.spec.solver.max_modes,
            m.modes[0].frequency_hz,
            m.modes[m.n_modes() - 1].frequency_hz
        ),
    );
    girders_and_lanes(c, m, &mf, r);
}

/// The modal girder of each lane ([`crate::job::lane_girder`]): named like the lane's bridge girder,
/// else the only one when both files have one girder. A lane without one is an error when the matrix
/// runs it and a warning otherwise (it cannot be simulated); a matrix lane on a girder no kept mode
/// moves is an error.
fn girders_and_lanes(c: &Campaign, m: &ModalModel, mf: &str, r: &mut CheckReport) {
    let bf = &c.bridge_file;
    let b = &c.bridge;
    let names: Vec<&str> = m.girders.iter().map(|g| g.name.as_str()).collect();
    let bridge_names: Vec<&str> = b.spec.girders.iter().map(|g| g.name.as_str()).collect();
    let matrix_lanes: Vec<u32> = c
        .spec
        .matrix
        .iter()
        .flat_map(|x| &x.cases)
        .map(|k| k.lane)
        .collect();
    let mut mapping = Vec::new();
    let (mut unmapped_matrix, mut unmapped_other) = (Vec::new(), Vec::new());
    for lane in &b.lanes {
        let bname = &b.spec.girders[lane.girder].name;
        let Ok(g) = crate::job::lane_girder(c, m, lane.id) else {
            mapping.push(format!(
                "lane {} (girder `{bname}` of {bf}) → no modal girder",
                lane.id
            ));
            if matrix_lanes.contains(&lane.id) {
                unmapped_matrix.push(lane.id);
            } else {
                unmapped_other.push(lane.id);
            }
            continue;
        };
        mapping.push(format!(
            "lane {} (girder `{bname}` of {bf}) → modal girder `{}`",
            lane.id, m.girders[g].name
        ));
        if matrix_lanes.contains(&lane.id) && crate::job::girder_modes(m, g).is_empty() {
            r.push(
                Severity::Error,
                "lanes",
                format!(
                    "{mf}: lane {} of the matrix runs on modal girder `{}`, which none of the kept modes \
                     moves",
                    lane.id, m.girders[g].name
                ),
            );
        }
    }
    let how = if c.modal_folder.is_some() {
        match &c.spec.solver.modal_girder {
            Some(g) => format!(
                "; the folder's one girder (its vehicle path) is `{g}`, named by solver.modal_girder"
            ),
            None => format!(
                "; the folder's one girder (its vehicle path) is the bridge file's only girder `{}`",
                bridge_names[0]
            ),
        }
    } else if names.len() == 1 && bridge_names.len() == 1 && names[0] != bridge_names[0] {
        format!(
            "; the modal model has one girder (`{}`), the bridge file one (`{}`): the names differ \
             but the mapping is the only one possible",
            names[0], bridge_names[0]
        )
    } else {
        String::new()
    };
    let fix = if c.modal_folder.is_some() {
        "set solver.modal_girder to the bridge girder the folder models"
    } else {
        "name the modal girders like the bridge file's"
    };
    let unmapped = |lanes: &[u32]| {
        format!(
            "{mf} has girders {} and {bf} has girders {}: no modal girder is named like the bridge \
             girder of {}. Mapping: {}",
            quote(&names),
            quote(&bridge_names),
            count_lanes(lanes),
            mapping.join("; ")
        )
    };
    if !unmapped_matrix.is_empty() {
        r.push(
            Severity::Error,
            "girders and lanes",
            format!(
                "{}; the matrix runs {} there, so {fix}",
                unmapped(&unmapped_matrix),
                if unmapped_matrix.len() == 1 {
                    "it"
                } else {
                    "them"
                }
            ),
        );
    } else if !unmapped_other.is_empty() {
        r.push(
            Severity::Warning,
            "girders and lanes",
            format!(
                "{}; the matrix does not run {}, but `wvbi simulate` would refuse {}; {fix} if they \
                 are meant to run",
                unmapped(&unmapped_other),
                if unmapped_other.len() == 1 { "it" } else { "them" },
                if unmapped_other.len() == 1 { "it" } else { "them" }
            ),
        );
    } else {
        r.push(
            Severity::Ok,
            "girders and lanes",
            format!("{}{how}", mapping.join("; ")),
        );
    }
}

fn quote(v: &[&str]) -> String {
    v.iter()
        .map(|s| format!("`{s}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn count_lanes(l: &[u32]) -> String {
    let ids: Vec<String> = l.iter().map(u32::to_string).collect();
    format!(
        "{} {}",
        if l.len() == 1 { "lane" } else { "lanes" },
        ids.join(", ")
    )
}

fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// The name of the modal source in messages.
fn modal_name(c: &Campaign) -> String {
    match (&c.modal_folder, &c.modal_model_text) {
        (Some((name, _)), _) => format!("modal folder {name}"),
        (_, Some((name, _))) => format!("modal file {name}"),
        _ => format!("the FE model of {}", c.bridge_file),
    }
}

/// The deck's loads read C and dC/dα at α = 0 (quasi-steady, `loads::deck`): the table must have rows
/// on both sides of 0, or the slopes there are silently 0 (the interpolation is held beyond the ends).
fn deck_coefficients(src: &CampaignSources, c: &Campaign, r: &mut CheckReport) {
    let item = "deck coefficients";
    let Some(name) = &c.spec.solver.deck_coefficients else {
        r.push(
            Severity::Ok,
            item,
            "the shipped generic box-girder table (a substitute)",
        );
        return;
    };
    let text = src
        .tables
        .iter()
        .find(|(n, _)| n == name)
        .map_or("", |(_, t)| t.as_str());
    let alphas: Vec<f64> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .filter_map(|l| l.split(',').next()?.trim().parse::<f64>().ok())
        .collect();
    let (lo, hi) = (
        alphas.first().copied().unwrap_or(f64::NAN),
        alphas.last().copied().unwrap_or(f64::NAN),
    );
    if lo < 0.0 && hi > 0.0 {
        r.push(
            Severity::Ok,
            item,
            format!("{name}: alpha_deg covers {lo} to {hi}°, around α = 0° where the deck loads read C and dC/dα"),
        );
    } else {
        r.push(
            Severity::Error,
            item,
            format!(
                "{name}: alpha_deg covers {lo} to {hi}°; the deck loads read C and dC/dα at α = 0°, so the \
                 table needs rows on both sides of 0 (allowed: first alpha_deg < 0 < last alpha_deg)"
            ),
        );
    }
}

/// Vehicle tables cover the yaw angle 0–180° (enforced when they are read); said per vehicle.
fn vehicle_tables(c: &Campaign, r: &mut CheckReport) {
    for (v, e) in c.vehicles.iter().zip(&c.spec.vehicles) {
        let table = e
            .aero_table
            .clone()
            .unwrap_or_else(|| "the shipped generic high-sided table (a substitute)".into());
        let lanes: Vec<String> = v.lane_aero.iter().map(|(l, _)| l.to_string()).collect();
        r.push(
            Severity::Ok,
            "vehicle tables",
            format!(
                "{}: {} ({}), {table}{}; psi_deg covers 0 to 180°",
                v.name,
                e.file,
                v.file.name,
                if lanes.is_empty() {
                    String::new()
                } else {
                    format!(", lane tables for lanes {}", lanes.join(", "))
                }
            ),
        );
    }
}

/// The deck wind points cover the deck (the bridge file guarantees it); the platform points cover the
/// approach and the run-out (beyond the farthest point the wind is held at that point's).
fn wind_points(c: &Campaign, r: &mut CheckReport) {
    let b = &c.bridge;
    let bf = &c.bridge_file;
    let deck = b.deck_node_count();
    r.push(
        Severity::Ok,
        "wind points",
        format!(
            "{deck} deck points from x = 0 to {} m (wind_nodes.deck of {bf})",
            fmt_m(b.length)
        ),
    );
    let far = b
        .spec
        .wind_nodes
        .platform_offsets_m
        .iter()
        .copied()
        .fold(0.0, f64::max);
    let road = &c.spec.road;
    let need = road.approach_m.max(road.runout_m);
    if far + 1e-9 < need {
        r.push(
            Severity::Warning,
            "wind points",
            format!(
                "the farthest approach-platform point of {bf} is {} m beyond the abutments \
                 (wind_nodes.platform_offsets_m), but the vehicle drives road.approach_m = {} m before \
                 the deck and road.runout_m = {} m after it; beyond {} m it sees the wind of that point",
                fmt_m(far),
                fmt_m(road.approach_m),
                fmt_m(road.runout_m),
                fmt_m(far)
            ),
        );
    }
}
