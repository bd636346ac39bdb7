//! `index.html` of `wvbi report`: one self-contained page (no script, no network) with the campaign
//! (name, seed, solver versions, record counts), what is missing if it is unfinished, the tables with
//! their files, and every figure beside the rows of the table it is drawn from.

use std::fmt::Write;

use super::build::{Fig, Group};
use super::tables::Table;
use super::{CampaignInfo, Options};
use crate::cli::output::Cell;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn cell(c: &Cell) -> String {
    match c {
        Cell::Null => String::new(),
        Cell::Int(i) => i.to_string(),
        Cell::UInt(u) => u.to_string(),
        Cell::Float(f) => {
            let s = format!("{f:.4}");
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        }
        Cell::Text(t) => esc(t),
    }
}

/// The columns shown beside a figure of `table`.
fn shown(table: &str) -> &'static [&'static str] {
    match table {
        "cwc" => &[
            "u3s_m_s",
            "records",
            "mean_vc_kmh",
            "sd_vc_kmh",
            "k",
            "lower_vc_kmh",
            "note",
        ],
        "bootstrap" => &[
            "u3s_m_s",
            "n_r",
            "mean_vc_kmh",
            "p2_5_kmh",
            "p97_5_kmh",
            "w95_kmh",
            "w95_normalised",
        ],
        "table2" => &[
            "u3s_m_s",
            "records",
            "mean_vc_kmh",
            "w95_normalised",
            "fit_a",
            "fit_b",
            "fit_r2",
            "eq9_a",
            "eq9_r2",
            "records_needed",
            "note",
        ],
        "probabilities" => &[
            "u3s_m_s",
            "speed",
            "speed_kmh",
            "records",
            "eta_g_share",
            "eta_o_share",
            "eta_s_share",
            "eta_y_share",
        ],
        "uc" => &[
            "beta_deg",
            "lane",
            "from_beta_deg",
            "from_lane",
            "u_c_m_s",
            "reading",
            "records",
        ],
        _ => &[],
    }
}

fn in_group(t: &Table, r: &[Cell], g: &Group) -> bool {
    let close = |a: Option<f64>, b: f64| a.is_some_and(|a| (a - b).abs() < 1e-6);
    match g {
        Group::Case {
            beta,
            lane,
            vehicle,
        } => {
            close(t.num(r, "beta_deg"), *beta)
                && close(t.num(r, "lane"), *lane as f64)
                && t.text(r, "vehicle") == *vehicle
        }
        Group::Speed { kmh, vehicle } => {
            close(t.num(r, "driving_speed_kmh"), *kmh) && t.text(r, "vehicle") == *vehicle
        }
    }
}

fn html_table(t: &Table, g: &Group) -> String {
    let cols: Vec<(usize, &str)> = shown(t.name)
        .iter()
        .filter_map(|c| t.col(c).map(|i| (i, *c)))
        .collect();
    let mut s = String::from("<table><thead><tr>");
    for (_, c) in &cols {
        let _ = write!(s, "<th>{}</th>", esc(c));
    }
    s.push_str("</tr></thead><tbody>\n");
    for r in t.rows.iter().filter(|r| in_group(t, r, g)) {
        s.push_str("<tr>");
        for (i, _) in &cols {
            let _ = write!(s, "<td>{}</td>", r.get(*i).map(cell).unwrap_or_default());
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody></table>");
    s
}

const STYLE: &str = "body{font-family:sans-serif;margin:1.5em;max-width:110em;color:#111}\
h1{font-size:1.6em}h2{margin-top:1.6em;border-bottom:1px solid #999}\
.fig{display:flex;flex-wrap:wrap;gap:1.2em;align-items:flex-start;margin:1em 0 2em}\
.fig img{width:640px;max-width:100%;border:1px solid #ccc}\
.rows{max-height:32em;overflow:auto;font-size:.85em}\
table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:.15em .5em;text-align:right}\
th{background:#eee}.missing{background:#fff3cd;border:1px solid #c90;padding:.5em 1em}\
.done{background:#e6f4e6;border:1px solid #393;padding:.5em 1em}code{background:#f2f2f2}";

/// The index page.
pub fn index(info: &CampaignInfo, tables: &[Table], figs: &[Fig], o: &Options) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>wvbi report: {name}</title><style>{STYLE}</style></head><body>\n\
         <h1>wvbi report: campaign <code>{name}</code></h1>\n",
        name = esc(&info.name)
    );
    let versions = info
        .solver_versions
        .iter()
        .map(|(v, n)| format!("{} ({n} results)", esc(v)))
        .collect::<Vec<_>>()
        .join(", ");
    let per = info
        .records_per_scenario
        .iter()
        .map(|n| n.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let _ = write!(
        s,
        "<table><tbody>\
         <tr><th>campaign</th><td>{}</td></tr>\
         <tr><th>seed</th><td>{}</td></tr>\
         <tr><th>campaign hash</th><td><code>{}</code></td></tr>\
         <tr><th>solver versions</th><td>{}</td></tr>\
         <tr><th>scenarios</th><td>{}</td></tr>\
         <tr><th>records per scenario</th><td>{}</td></tr>\
         <tr><th>records decided (V_c known)</th><td>{} of {}</td></tr>\
         <tr><th>jobs</th><td>{} total: {} done, {} skipped, {} open, {} failed, {} held back</td></tr>\
         <tr><th>options</th><td>k = {}, driving speeds {} mph, B = {}, target Ŵ95 = {}</td></tr>\
         </tbody></table>",
        esc(&info.name),
        info.seed,
        esc(&info.hash),
        if versions.is_empty() { "none yet".into() } else { versions },
        info.scenarios,
        per,
        info.records_decided,
        info.records_planned,
        info.jobs_total,
        info.jobs_done,
        info.jobs_skipped,
        info.jobs_open,
        info.jobs_failed,
        info.jobs_held,
        o.k,
        o.speeds_mph
            .iter()
            .map(|v| v.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        o.replicates,
        o.target_w95,
    );
    s.push('\n');
    if info.complete {
        s.push_str("<p class=\"done\">The campaign is finished: every figure and table rests on all its records.</p>\n");
    } else {
        s.push_str("<div class=\"missing\"><p><b>The campaign is unfinished</b>: the tables and figures rest on the records decided so far. Missing:</p><ul>\n");
        for m in &info.missing {
            let _ = writeln!(s, "<li>{}</li>", esc(m));
        }
        s.push_str("</ul></div>\n");
    }
    s.push_str("<h2>Tables</h2>\n<table><thead><tr><th>table</th><th>files</th><th>rows</th><th>shows</th><th>the same rows as</th></tr></thead><tbody>\n");
    for t in tables {
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td><a href=\"tables/{n}.csv\">CSV</a> <a href=\"tables/{n}.json\">JSON</a></td>\
             <td>{}</td><td style=\"text-align:left\">{}</td><td style=\"text-align:left\"><code>{}</code></td></tr>",
            esc(&t.title),
            t.rows.len(),
            esc(&t.shows),
            esc(&t.query),
            n = t.name
        );
    }
    s.push_str("</tbody></table>\n");
    let sections = [
        ("cwc", "Critical wind curves (Figs 7, 11, 12)"),
        ("bootstrap", "Bootstrap of V_c against N_r (Figs 8, 9)"),
        (
            "table2",
            "Ŵ95 against N_r with the fits of Eqs. 8–9 (Fig. 10, Table 2)",
        ),
        ("probabilities", "Accident probabilities per mode"),
        ("uc", "Admissible gust U_c(β) (Fig. 13)"),
    ];
    for (table, heading) in sections {
        let _ = writeln!(s, "<h2>{}</h2>", esc(heading));
        let of: Vec<&Fig> = figs.iter().filter(|f| f.table == table).collect();
        if of.is_empty() {
            s.push_str("<p class=\"missing\">No figure: no case has the decided records it needs yet.</p>\n");
            continue;
        }
        let Some(t) = tables.iter().find(|t| t.name == table) else {
            continue;
        };
        for f in of {
            let img = if o.svg {
                format!("figures/{}.svg", f.name)
            } else {
                format!("figures/{}.png", f.name)
            };
            let mut links = Vec::new();
            if o.svg {
                links.push(format!("<a href=\"figures/{}.svg\">SVG</a>", f.name));
            }
            if o.png {
                links.push(format!("<a href=\"figures/{}.png\">PNG</a>", f.name));
            }
            let _ = writeln!(
                s,
                "<h3>{title}</h3>\n<div class=\"fig\"><img src=\"{img}\" alt=\"{title}\">\
                 <div><p>{links} · rows of <a href=\"tables/{t}.csv\">tables/{t}.csv</a></p>\
                 <div class=\"rows\">{rows}</div></div></div>",
                title = esc(&f.title),
                links = links.join(" "),
                t = table,
                rows = html_table(t, &f.group),
            );
        }
    }
    s.push_str("<p>Written by <code>wvbi report</code>; <a href=\"report.json\">report.json</a> lists every file with what it shows.</p>\n</body></html>\n");
    s
}
