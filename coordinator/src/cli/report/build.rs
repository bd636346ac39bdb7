//! The figures of `wvbi report`, described from the report's written tables (so a figure shows
//! exactly its table's numbers): per (β, lane, vehicle) the critical wind curve (paper Figs 7, 11,
//! 12), the bootstrap scatter with its bands (Figs 8–9), Ŵ95 on log-log axes with both fits (Fig. 10)
//! and the accident probabilities per mode; per driving speed and vehicle the polar U_c(β) (Fig. 13).

use std::collections::BTreeMap;

use anyhow::Result;
use wvbi_core::seeds::milli;

use super::figures::{colour, marker, Figure, Layer, Marker, Panel, Polar, PROTOCOL};
use super::tables::Table;
use super::Options;
use crate::cli::output::Cell;
use crate::cli::protocol::ProtocolRow;

/// One figure to draw, with its file stem and what it shows.
#[derive(Debug, Clone)]
pub struct Fig {
    pub name: String,
    pub title: String,
    pub shows: String,
    /// The table the figure is drawn from (its `name`).
    pub table: &'static str,
    /// The rows of `table` the figure shows, by the key columns, for the index page.
    pub group: Group,
    pub figure: Figure,
}

/// What part of a table a figure shows.
#[derive(Debug, Clone, PartialEq)]
pub enum Group {
    /// The rows of one (β, lane, vehicle).
    Case {
        beta: f64,
        lane: i64,
        vehicle: String,
    },
    /// The rows of one driving speed (km/h) and vehicle.
    Speed { kmh: f64, vehicle: String },
}

const KMH_PER_MPH: f64 = 1.609344;

/// A file-name-safe form of a vehicle name.
fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn num_text(v: f64) -> String {
    let s = format!("{v:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// The (β, lane, vehicle) cases of a table, in its row order, with their rows.
type Case<'a> = ((f64, i64, String), Vec<&'a Vec<Cell>>);
type Cases<'a> = Vec<Case<'a>>;

fn cases<'a>(t: &'a Table) -> Cases<'a> {
    let mut order: Vec<(i64, i64, String)> = Vec::new();
    let mut by: BTreeMap<(i64, i64, String), Case<'a>> = BTreeMap::new();
    for r in &t.rows {
        let beta = t.num(r, "beta_deg").unwrap_or(f64::NAN);
        let lane = t.num(r, "lane").unwrap_or(0.0) as i64;
        let v = t.text(r, "vehicle");
        let key = (milli(beta), lane, v.clone());
        if !by.contains_key(&key) {
            order.push(key.clone());
        }
        by.entry(key)
            .or_insert_with(|| ((beta, lane, v), Vec::new()))
            .1
            .push(r);
    }
    order.into_iter().filter_map(|k| by.remove(&k)).collect()
}

/// Rows of one case grouped by gust level, in gust order: (U_3s, rows).
fn by_gust<'a>(t: &Table, rows: &[&'a Vec<Cell>]) -> Vec<(f64, Vec<&'a Vec<Cell>>)> {
    let mut by: BTreeMap<i64, (f64, Vec<&'a Vec<Cell>>)> = BTreeMap::new();
    for r in rows {
        let u = t.num(r, "u3s_m_s").unwrap_or(f64::NAN);
        by.entry(milli(u))
            .or_insert_with(|| (u, Vec::new()))
            .1
            .push(r);
    }
    by.into_values().collect()
}

fn find<'a>(tables: &'a [Table], name: &str) -> Option<&'a Table> {
    tables.iter().find(|t| t.name == name)
}

fn case_title(beta: f64, lane: i64, vehicle: &str) -> String {
    format!("β = {}°, Lane {lane}, {vehicle}", num_text(beta))
}

fn case_name(kind: &str, beta: f64, lane: i64, vehicle: &str) -> String {
    format!("{kind}-b{}-l{lane}-{}", num_text(beta), slug(vehicle))
}

/// A range padded by 5 % (a degenerate one widened by 1).
fn padded(lo: f64, hi: f64) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    let d = (hi - lo) * 0.05;
    (lo - d, hi + d)
}

/// Every figure of the report.
pub fn figures(
    tables: &[Table],
    protocol: Option<&[ProtocolRow]>,
    o: &Options,
) -> Result<Vec<Fig>> {
    let mut out = Vec::new();
    if let Some(t) = find(tables, "cwc") {
        out.extend(cwc_figures(t, protocol, o));
    }
    if let Some(t) = find(tables, "bootstrap") {
        out.extend(bootstrap_figures(t, find(tables, "replicate-means"), o));
    }
    if let (Some(curve), Some(t2)) = (find(tables, "bootstrap"), find(tables, "table2")) {
        out.extend(w95_figures(curve, t2, o));
    }
    if let Some(t) = find(tables, "probabilities") {
        out.extend(probability_figures(t));
    }
    if let Some(t) = find(tables, "uc") {
        out.extend(polar_figures(t, o));
    }
    Ok(out)
}

/// The protocol's allowed (gust, speed) region at β as a staircase polygon: a speed is allowed up to
/// the highest gust of the rows at that speed or faster, clamped to the axes `x`, `y`.
fn protocol_region(
    p: &[ProtocolRow],
    beta: f64,
    x: (f64, f64),
    y: (f64, f64),
) -> Option<Vec<(f64, f64)>> {
    let mut rows: Vec<(f64, f64)> = p
        .iter()
        .filter(|r| r.applies(beta))
        .map(|r| (r.driving_speed_mph * KMH_PER_MPH, r.max_gust_m_s))
        .collect();
    if rows.is_empty() {
        return None;
    }
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    let cx = |g: f64| g.clamp(x.0, x.1);
    let cy = |v: f64| v.clamp(y.0, y.1);
    let mut poly = vec![(x.0, cy(0.0))];
    let mut below = cy(0.0);
    for i in 0..rows.len() {
        let g = rows[i..].iter().map(|r| r.1).fold(f64::MIN, f64::max);
        poly.push((cx(g), below));
        poly.push((cx(g), cy(rows[i].0)));
        below = cy(rows[i].0);
    }
    poly.push((x.0, below));
    Some(poly)
}

fn cwc_figures(t: &Table, protocol: Option<&[ProtocolRow]>, o: &Options) -> Vec<Fig> {
    let mut figs = Vec::new();
    for ((beta, lane, vehicle), rows) in cases(t) {
        let pts: Vec<(f64, f64, f64, f64)> = rows
            .iter()
            .filter_map(|r| {
                Some((
                    t.num(r, "u3s_m_s")?,
                    t.num(r, "mean_vc_kmh")?,
                    t.num(r, "sd_vc_kmh")?,
                    t.num(r, "lower_vc_kmh")?,
                ))
            })
            .collect();
        if pts.is_empty() {
            continue;
        }
        let gusts: Vec<f64> = pts.iter().map(|p| p.0).collect();
        let mut xlo = gusts.iter().copied().fold(f64::MAX, f64::min);
        let mut xhi = gusts.iter().copied().fold(f64::MIN, f64::max);
        let mut yhi = pts.iter().map(|p| p.1 + p.2).fold(0.0, f64::max);
        let applying: Vec<&ProtocolRow> = protocol
            .map(|p| p.iter().filter(|r| r.applies(beta)).collect())
            .unwrap_or_default();
        for r in &applying {
            xlo = xlo.min(r.max_gust_m_s);
            xhi = xhi.max(r.max_gust_m_s);
            yhi = yhi.max(r.driving_speed_mph * KMH_PER_MPH);
        }
        let x = padded(xlo, xhi);
        let y = (0.0, (yhi * 1.08).max(10.0));
        let mut layers = Vec::new();
        if let Some(poly) = protocol.and_then(|p| protocol_region(p, beta, x, y)) {
            layers.push(Layer::Region {
                polygon: poly,
                colour: PROTOCOL,
                opacity: 0.45,
                label: Some("protocol: allowed gust and speed".into()),
            });
        }
        layers.push(Layer::Band {
            x: gusts.clone(),
            lo: pts.iter().map(|p| p.1 - p.2).collect(),
            hi: pts.iter().map(|p| p.1 + p.2).collect(),
            colour: colour(2),
            opacity: 0.25,
            label: Some("μ ± σ".into()),
        });
        layers.push(Layer::Line {
            points: pts.iter().map(|p| (p.0, p.1)).collect(),
            colour: colour(0),
            dashed: false,
            width: 3,
            marker: Some(Marker::Circle),
            label: Some("mean μ of V_c".into()),
        });
        layers.push(Layer::Line {
            points: pts.iter().map(|p| (p.0, p.3)).collect(),
            colour: colour(4),
            dashed: true,
            width: 3,
            marker: Some(Marker::Square),
            label: Some(format!("μ − {}σ", num_text(o.k))),
        });
        let title = format!("Critical wind curve, {}", case_title(beta, lane, &vehicle));
        figs.push(Fig {
            name: case_name("cwc", beta, lane, &vehicle),
            shows: format!(
                "{title}: μ of the decided V_c against the gust level with a μ ± σ band and μ − {}σ{} \
                 (paper Figs 7, 11, 12)",
                num_text(o.k),
                if applying.is_empty() { "" } else { ", the protocol shaded" }
            ),
            title: title.clone(),
            table: "cwc",
            group: Group::Case { beta, lane, vehicle: vehicle.clone() },
            figure: Figure::Panels {
                title: title.clone(),
                cols: 1,
                size: (900, 620),
                panels: vec![Panel {
                    title,
                    x_label: "3-s gust U_3s (m/s)".into(),
                    y_label: "critical driving speed V_c (km/h)".into(),
                    x,
                    y,
                    log_x: false,
                    log_y: false,
                    layers,
                }],
            },
        });
    }
    figs
}

/// (N_r, mean, P2.5, P97.5, Ŵ95) of a gust level's curve rows.
fn curve_points(t: &Table, rows: &[&Vec<Cell>]) -> Vec<(f64, f64, f64, f64, Option<f64>)> {
    rows.iter()
        .filter_map(|r| {
            Some((
                t.num(r, "n_r")?,
                t.num(r, "mean_vc_kmh")?,
                t.num(r, "p2_5_kmh")?,
                t.num(r, "p97_5_kmh")?,
                t.num(r, "w95_normalised"),
            ))
        })
        .collect()
}

fn bootstrap_figures(t: &Table, scatter: Option<&Table>, o: &Options) -> Vec<Fig> {
    let scatter_cases = scatter.map(cases).unwrap_or_default();
    let mut figs = Vec::new();
    for ((beta, lane, vehicle), rows) in cases(t) {
        let levels = by_gust(t, &rows);
        let mut layers = Vec::new();
        let (mut ylo, mut yhi, mut nmax) = (f64::MAX, f64::MIN, 1.0f64);
        let dots = scatter_cases
            .iter()
            .find(|(k, _)| milli(k.0) == milli(beta) && k.1 == lane && k.2 == vehicle);
        let dot_levels = match (scatter, dots) {
            (Some(s), Some((_, r))) => by_gust(s, r),
            _ => Vec::new(),
        };
        for (i, (u, rows)) in levels.iter().enumerate() {
            let pts = curve_points(t, rows);
            if pts.is_empty() {
                continue;
            }
            for p in &pts {
                ylo = ylo.min(p.2);
                yhi = yhi.max(p.3);
                nmax = nmax.max(p.0);
            }
            let c = colour(i);
            layers.push(Layer::Band {
                x: pts.iter().map(|p| p.0).collect(),
                lo: pts.iter().map(|p| p.2).collect(),
                hi: pts.iter().map(|p| p.3).collect(),
                colour: c,
                opacity: 0.15,
                label: None,
            });
            if let (Some(s), Some((_, d))) = (
                scatter,
                dot_levels.iter().find(|(g, _)| milli(*g) == milli(*u)),
            ) {
                let points: Vec<(f64, f64)> = d
                    .iter()
                    .filter_map(|r| Some((s.num(r, "n_r")?, s.num(r, "replicate_mean_kmh")?)))
                    .collect();
                layers.push(Layer::Points {
                    points,
                    colour: c,
                    marker: marker(i),
                    size: 2,
                    filled: false,
                    label: None,
                });
            }
            for edge in [2usize, 3] {
                layers.push(Layer::Line {
                    points: pts
                        .iter()
                        .map(|p| (p.0, if edge == 2 { p.2 } else { p.3 }))
                        .collect(),
                    colour: c,
                    dashed: true,
                    width: 1,
                    marker: None,
                    label: None,
                });
            }
            layers.push(Layer::Line {
                points: pts.iter().map(|p| (p.0, p.1)).collect(),
                colour: c,
                dashed: i % 2 == 1,
                width: 3,
                marker: None,
                label: Some(format!("U_3s = {} m/s: mean", num_text(*u))),
            });
        }
        if layers.is_empty() {
            continue;
        }
        // Legend entries for the kinds of marks, in grey.
        let grey = plotters::style::RGBColor(110, 110, 110);
        layers.push(Layer::Line {
            points: vec![],
            colour: grey,
            dashed: true,
            width: 1,
            marker: None,
            label: Some("2.5 and 97.5 percentiles (band)".into()),
        });
        layers.push(Layer::Points {
            points: vec![],
            colour: grey,
            marker: Marker::Circle,
            size: 3,
            filled: false,
            label: Some(format!("replicate means (first {})", o.scatter_replicates)),
        });
        let title = format!("Bootstrap of V_c, {}", case_title(beta, lane, &vehicle));
        figs.push(Fig {
            name: case_name("bootstrap", beta, lane, &vehicle),
            shows: format!(
                "{title}: per gust level the mean of B = {} bootstrap replicate means of V_c against N_r \
                 with the 2.5–97.5 percentile band, and replicate means at selected N_r (paper Figs 8–9)",
                o.replicates
            ),
            title: title.clone(),
            table: "bootstrap",
            group: Group::Case { beta, lane, vehicle: vehicle.clone() },
            figure: Figure::Panels {
                title: title.clone(),
                cols: 1,
                size: (900, 620),
                panels: vec![Panel {
                    title,
                    x_label: "records in the bootstrap sample N_r".into(),
                    y_label: "V_c of the bootstrap sample (km/h)".into(),
                    x: (0.0, nmax + 1.0),
                    y: padded(ylo.min(yhi), yhi),
                    log_x: false,
                    log_y: false,
                    layers,
                }],
            },
        });
    }
    figs
}

fn w95_figures(curve: &Table, t2: &Table, o: &Options) -> Vec<Fig> {
    let t2_cases = cases(t2);
    let mut figs = Vec::new();
    for ((beta, lane, vehicle), rows) in cases(curve) {
        let levels = by_gust(curve, &rows);
        let fits = t2_cases
            .iter()
            .find(|(k, _)| milli(k.0) == milli(beta) && k.1 == lane && k.2 == vehicle)
            .map(|(_, r)| by_gust(t2, r))
            .unwrap_or_default();
        let mut layers = Vec::new();
        let (mut ylo, mut yhi, mut nmax) = (f64::MAX, f64::MIN, 1.0f64);
        for (i, (u, rows)) in levels.iter().enumerate() {
            let pts: Vec<(f64, f64)> = curve_points(curve, rows)
                .iter()
                .filter_map(|p| p.4.filter(|w| *w > 0.0).map(|w| (p.0, w)))
                .collect();
            if pts.is_empty() {
                continue;
            }
            for p in &pts {
                ylo = ylo.min(p.1);
                yhi = yhi.max(p.1);
                nmax = nmax.max(p.0);
            }
            let c = colour(i);
            layers.push(Layer::Points {
                points: pts.clone(),
                colour: c,
                marker: marker(i),
                size: 3,
                filled: true,
                label: Some(format!("U_3s = {} m/s", num_text(*u))),
            });
            let fit = fits
                .iter()
                .find(|(g, _)| milli(*g) == milli(*u))
                .and_then(|(_, r)| r.first().copied());
            let ns: Vec<f64> = pts.iter().map(|p| p.0).collect();
            if let Some(r) = fit {
                if let (Some(a), Some(b)) = (t2.num(r, "fit_a"), t2.num(r, "fit_b")) {
                    layers.push(Layer::Line {
                        points: ns.iter().map(|&n| (n, a * n.powf(b))).collect(),
                        colour: c,
                        dashed: false,
                        width: 2,
                        marker: None,
                        label: None,
                    });
                }
                if let Some(a) = t2.num(r, "eq9_a") {
                    let line: Vec<(f64, f64)> = ns.iter().map(|&n| (n, a / n.sqrt())).collect();
                    for p in &line {
                        ylo = ylo.min(p.1);
                        yhi = yhi.max(p.1);
                    }
                    layers.push(Layer::Line {
                        points: line,
                        colour: c,
                        dashed: true,
                        width: 2,
                        marker: None,
                        label: None,
                    });
                }
            }
        }
        if layers.is_empty() {
            continue;
        }
        let grey = plotters::style::RGBColor(110, 110, 110);
        ylo = ylo.min(o.target_w95);
        yhi = yhi.max(o.target_w95);
        let x = (0.9, (nmax * 1.1).max(2.0));
        layers.push(Layer::Line {
            points: vec![(x.0, o.target_w95), (x.1, o.target_w95)],
            colour: plotters::style::RGBColor(200, 30, 30),
            dashed: true,
            width: 1,
            marker: None,
            label: Some(format!("target Ŵ95 = {}", num_text(o.target_w95))),
        });
        layers.push(Layer::Line {
            points: vec![],
            colour: grey,
            dashed: false,
            width: 2,
            marker: None,
            label: Some("fit Ŵ95 = a N_r^b (Eq. 8)".into()),
        });
        layers.push(Layer::Line {
            points: vec![],
            colour: grey,
            dashed: true,
            width: 2,
            marker: None,
            label: Some("fit Ŵ95 = a / √N_r (Eq. 9)".into()),
        });
        let title = format!(
            "Normalised 95 % width Ŵ95, {}",
            case_title(beta, lane, &vehicle)
        );
        figs.push(Fig {
            name: case_name("w95", beta, lane, &vehicle),
            shows: format!(
                "{title}: Ŵ95 against N_r on log-log axes per gust level, with the fits of Eq. 8 (solid) \
                 and Eq. 9 (dashed) and the target (paper Fig. 10)"
            ),
            title: title.clone(),
            table: "table2",
            group: Group::Case { beta, lane, vehicle: vehicle.clone() },
            figure: Figure::Panels {
                title: title.clone(),
                cols: 1,
                size: (900, 620),
                panels: vec![Panel {
                    title,
                    x_label: "records N_r (log scale)".into(),
                    y_label: "Ŵ95 = W95 / mean V_c (log scale)".into(),
                    x,
                    y: (ylo * 0.8, yhi * 1.25),
                    log_x: true,
                    log_y: true,
                    layers,
                }],
            },
        });
    }
    figs
}

fn probability_figures(t: &Table) -> Vec<Fig> {
    let modes = [
        ("eta_g", "η_G (any mode)"),
        ("eta_o", "η_o overturning"),
        ("eta_s", "η_s side-slipping"),
        ("eta_y", "η_y yawing"),
    ];
    let mut figs = Vec::new();
    for ((beta, lane, vehicle), rows) in cases(t) {
        let levels = by_gust(t, &rows);
        let xs: Vec<f64> = rows.iter().filter_map(|r| t.num(r, "speed_kmh")).collect();
        let x = padded(
            xs.iter().copied().fold(f64::MAX, f64::min),
            xs.iter().copied().fold(f64::MIN, f64::max),
        );
        let mut panels = Vec::new();
        for (mode, name) in modes {
            let mut layers = Vec::new();
            for (i, (u, rows)) in levels.iter().enumerate() {
                let pts: Vec<(f64, f64, f64, f64)> = rows
                    .iter()
                    .filter_map(|r| {
                        Some((
                            t.num(r, "speed_kmh")?,
                            t.num(r, &format!("{mode}_share"))?,
                            t.num(r, &format!("{mode}_ci95_low"))?,
                            t.num(r, &format!("{mode}_ci95_high"))?,
                        ))
                    })
                    .collect();
                if pts.is_empty() {
                    continue;
                }
                let c = colour(i);
                layers.push(Layer::Band {
                    x: pts.iter().map(|p| p.0).collect(),
                    lo: pts.iter().map(|p| p.2).collect(),
                    hi: pts.iter().map(|p| p.3).collect(),
                    colour: c,
                    opacity: 0.12,
                    label: None,
                });
                layers.push(Layer::Line {
                    points: pts.iter().map(|p| (p.0, p.1)).collect(),
                    colour: c,
                    dashed: i % 2 == 1,
                    width: 2,
                    marker: Some(marker(i)),
                    label: Some(format!("U_3s = {} m/s", num_text(*u))),
                });
            }
            panels.push(Panel {
                title: name.into(),
                x_label: "driving speed (km/h)".into(),
                y_label: "accident probability".into(),
                x,
                y: (0.0, 1.05),
                log_x: false,
                log_y: false,
                layers,
            });
        }
        let title = format!(
            "Accident probabilities, {}",
            case_title(beta, lane, &vehicle)
        );
        figs.push(Fig {
            name: case_name("probabilities", beta, lane, &vehicle),
            shows: format!(
                "{title}: per mode (η_G, η_o, η_s, η_y) the share of records with an accident against the \
                 driving speed per gust level, with Wilson 95 % bands"
            ),
            title: title.clone(),
            table: "probabilities",
            group: Group::Case { beta, lane, vehicle: vehicle.clone() },
            figure: Figure::Panels {
                title,
                cols: 2,
                size: (1200, 900),
                panels,
            },
        });
    }
    figs
}

fn polar_figures(t: &Table, o: &Options) -> Vec<Fig> {
    let mut figs = Vec::new();
    let mut vehicles: Vec<String> = Vec::new();
    for r in &t.rows {
        let v = t.text(r, "vehicle");
        if !vehicles.contains(&v) {
            vehicles.push(v);
        }
    }
    for mph in &o.speeds_mph {
        let kmh = mph * KMH_PER_MPH;
        for v in &vehicles {
            let mut by_lane: BTreeMap<i64, BTreeMap<i64, (f64, f64)>> = BTreeMap::new();
            let mut env: BTreeMap<i64, (f64, f64)> = BTreeMap::new();
            for r in &t.rows {
                if t.text(r, "vehicle") != *v
                    || t.num(r, "driving_speed_kmh").map(milli) != Some(milli(kmh))
                {
                    continue;
                }
                let (Some(b), Some(l), Some(u)) =
                    (t.num(r, "beta_deg"), t.num(r, "lane"), t.num(r, "u_c_m_s"))
                else {
                    continue;
                };
                by_lane
                    .entry(l as i64)
                    .or_default()
                    .insert(milli(b), (b, u));
                let e = env.entry(milli(b)).or_insert((b, u));
                e.1 = e.1.min(u);
            }
            if by_lane.is_empty() {
                continue;
            }
            let top = env.values().map(|p| p.1).fold(0.0, f64::max);
            let r_max = ((top * 1.1) / 5.0).ceil().max(1.0) * 5.0;
            let title = format!(
                "Admissible gust U_c(β) at {} mph ({} km/h), {v}",
                num_text(*mph),
                num_text(kmh)
            );
            figs.push(Fig {
                name: format!("polar-uc-{}mph-{}", num_text(*mph), slug(v)),
                shows: format!(
                    "{title}: per lane the admissible 3-s gust U_c read off μ − {}σ against the wind \
                     incidence β (radius m/s), the unsafe region outside the lowest lane's U_c shaded \
                     (paper Fig. 13)",
                    num_text(o.k)
                ),
                title: title.clone(),
                table: "uc",
                group: Group::Speed { kmh, vehicle: v.clone() },
                figure: Figure::Polar(
                    Polar {
                        title,
                        r_max,
                        series: by_lane
                            .into_iter()
                            .map(|(l, pts)| (format!("Lane {l}"), pts.into_values().collect()))
                            .collect(),
                        envelope: env.into_values().collect(),
                    },
                    (900, 680),
                ),
            });
        }
    }
    figs
}
