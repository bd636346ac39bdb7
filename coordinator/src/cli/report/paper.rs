//! `wvbi report --compare-paper FILE.md`: the paper's stated figures beside a run of
//! `examples/paper-subset.toml` (and, with `--baseline DB`, beside a second run of the same matrix with
//! other inputs), each row labelled by what limits the comparison. Every number of the run is read from
//! the tables `wvbi report` writes (the `wvbi results` queries) or, for the first frequencies and the
//! single crossing of the paper's Figs 5–6, computed from the campaign stored in the database.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::{tables, Options, Table};

/// The comparison's inputs.
pub struct PaperArgs {
    pub db: PathBuf,
    pub baseline: Option<PathBuf>,
    pub out: PathBuf,
    /// Wall time of the run (and of the baseline), seconds, as `wvbi run` printed it.
    pub wall_s: Option<f64>,
    pub baseline_wall_s: Option<f64>,
    pub options: Options,
}

/// The paper's case of Figs 5–6: Vehicle 1 at 40 mph (64.4 km/h), Lane 1, β = 90°, U_3s = 22.35 m/s.
const FIG56: (f64, u32, f64, f64) = (90.0, 1, 22.35, 40.0 * 0.44704);
/// The scenario of §4.1's numbers: β = 110°, Lane 4, U_3s = 28.16 m/s.
const SEC41: (f64, u32, f64) = (110.0, 4, 28.16);

/// Table 2 of the paper for the angle-lane pairs of `examples/paper-subset.toml`: (β, lane, U_3s, a).
const PAPER_TABLE2: [(f64, u32, f64, f64); 12] = [
    (70.0, 1, 28.16, 0.55),
    (70.0, 1, 34.13, 0.98),
    (90.0, 1, 28.16, 0.13),
    (90.0, 1, 34.13, 3.25),
    (90.0, 4, 22.21, 0.48),
    (90.0, 4, 28.16, 0.41),
    (90.0, 4, 34.13, 0.38),
    (110.0, 4, 22.21, 0.71),
    (110.0, 4, 28.16, 0.89),
    (110.0, 4, 34.13, 1.34),
    (120.0, 4, 22.21, 0.70),
    (120.0, 4, 28.16, 1.12),
];

/// One run's figures.
struct RunFigures {
    name: String,
    hash: String,
    solvers: String,
    simulations: usize,
    solver_cpu_s: f64,
    complete: bool,
    first_lateral: Option<(f64, String)>,
    first_vertical: Option<(f64, String)>,
    modes_to_5hz: usize,
    fig56: Option<[f64; 3]>,
    fig56_governing: String,
    tables: Vec<Table>,
}

fn find<'a>(tables: &'a [Table], name: &str) -> Result<&'a Table> {
    tables
        .iter()
        .find(|t| t.name == name)
        .with_context(|| format!("the report has no table {name}"))
}

fn near(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-6)
}

impl RunFigures {
    async fn read(db: &Path, o: &Options) -> Result<RunFigures> {
        let store = crate::cli::db::open(db).await?;
        let r = Self::read_store(&store, db, o).await;
        wvbi_coordinator::store::CampaignStore::close(&store).await;
        r
    }

    async fn read_store(
        store: &dyn wvbi_coordinator::store::CampaignStore,
        db: &Path,
        o: &Options,
    ) -> Result<RunFigures> {
        let Some(c) = crate::cli::results::stored_campaign(store).await? else {
            anyhow::bail!("{}: no campaign stored", db.display())
        };
        let (info, tables) = tables::gather(store, db, o, None).await?;
        let results = store
            .results(&wvbi_coordinator::store::Filter::default())
            .await?;
        let solver_cpu_s = results
            .iter()
            .map(|r| r.result.wall_time_ms as f64 / 1000.0)
            .sum();
        let modal = wvbi_core::job::campaign_modal_model(&c).map_err(anyhow::Error::msg)?;
        let first = |kind: wvbi_core::modal::ModeKind| {
            (0..modal.n_modes())
                .find(|&n| modal.kind(n) == kind)
                .map(|n| {
                    let (_, x) = crate::cli::bridge::peak(&modal, n);
                    (
                        modal.modes[n].frequency_hz,
                        modal.span_name(x).unwrap_or_else(|| "-".into()),
                    )
                })
        };
        let modes_to_5hz = modal.modes.iter().filter(|m| m.frequency_hz <= 5.0).count();
        let (fig56, fig56_governing) = match c.vehicles.first() {
            Some(v) => {
                let j = wvbi_core::job::Job {
                    scenario: wvbi_core::job::Scenario {
                        beta_deg: FIG56.0,
                        lane: FIG56.1,
                        u3s: FIG56.2,
                        vehicle: v.name.clone(),
                    },
                    record: 0,
                    speed: FIG56.3,
                };
                let one = crate::cli::simulate::crossing(&c, &modal, &j, &[], None)?;
                let read = one.result.assessed(c.spec.solver.assess);
                let v = |m: Option<wvbi_core::solver::Maximum>| m.map_or(f64::NAN, |m| m.value);
                let gov = read
                    .governing
                    .and_then(|g| serde_json::to_value(g).ok())
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_else(|| "-".into());
                (Some([v(read.eta_o), v(read.eta_s), v(read.eta_y)]), gov)
            }
            None => (None, "-".into()),
        };
        Ok(RunFigures {
            name: info.name.clone(),
            hash: info.hash.clone(),
            solvers: info
                .solver_versions
                .iter()
                .map(|(v, n)| format!("\"{v}\" ({n} results)"))
                .collect::<Vec<_>>()
                .join(", "),
            simulations: results.len(),
            solver_cpu_s,
            complete: info.complete,
            first_lateral: first(wvbi_core::modal::ModeKind::Lateral),
            first_vertical: first(wvbi_core::modal::ModeKind::Vertical),
            modes_to_5hz,
            fig56,
            fig56_governing,
            tables,
        })
    }

    /// The bootstrap row of (β, lane, U_3s) at N_r = n: (mean, P2.5, P97.5, W95).
    fn band(&self, (b, l, u): (f64, u32, f64), n: usize) -> Option<[f64; 4]> {
        let t = find(&self.tables, "bootstrap").ok()?;
        let row = t.rows.iter().find(|r| {
            near(t.num(r, "beta_deg"), b)
                && near(t.num(r, "lane"), l as f64)
                && near(t.num(r, "u3s_m_s"), u)
                && near(t.num(r, "n_r"), n as f64)
        })?;
        Some([
            t.num(row, "mean_vc_kmh")?,
            t.num(row, "p2_5_kmh")?,
            t.num(row, "p97_5_kmh")?,
            t.num(row, "w95_kmh")?,
        ])
    }

    /// Column `col` of Table 2's row for (β, lane, U_3s).
    fn table2(&self, (b, l, u): (f64, u32, f64), col: &str) -> Option<f64> {
        let t = find(&self.tables, "table2").ok()?;
        let row = t.rows.iter().find(|r| {
            near(t.num(r, "beta_deg"), b)
                && near(t.num(r, "lane"), l as f64)
                && near(t.num(r, "u3s_m_s"), u)
        })?;
        t.num(row, col)
    }

    /// The run's own (β, lane) cases of the U_c table.
    fn cases(&self) -> Vec<(f64, i64)> {
        let Ok(t) = find(&self.tables, "uc") else {
            return Vec::new();
        };
        t.rows
            .iter()
            .filter(|r| {
                t.num(r, "beta_deg") == t.num(r, "from_beta_deg")
                    && t.num(r, "lane") == t.num(r, "from_lane")
            })
            .filter_map(|r| Some((t.num(r, "beta_deg")?, t.num(r, "lane")? as i64)))
            .collect()
    }

    /// U_c and its reading of case (β, lane) at a driving speed (km/h).
    fn uc(&self, b: f64, l: i64, kmh: f64) -> Option<(f64, String)> {
        let t = find(&self.tables, "uc").ok()?;
        let row = t.rows.iter().find(|r| {
            near(t.num(r, "beta_deg"), b)
                && near(t.num(r, "from_beta_deg"), b)
                && near(t.num(r, "lane"), l as f64)
                && near(t.num(r, "from_lane"), l as f64)
                && near(t.num(r, "driving_speed_kmh"), kmh)
        })?;
        Some((t.num(row, "u_c_m_s")?, t.text(row, "reading")))
    }

    /// The lowest admissible gust U_c over the run's own (β, lane) cases at a driving speed (km/h):
    /// (U_c, β, lane, reading).
    fn lowest_uc(&self, kmh: f64) -> Option<(f64, f64, i64, String)> {
        let t = find(&self.tables, "uc").ok()?;
        t.rows
            .iter()
            .filter(|r| {
                near(t.num(r, "driving_speed_kmh"), kmh)
                    && t.num(r, "beta_deg") == t.num(r, "from_beta_deg")
                    && t.num(r, "lane") == t.num(r, "from_lane")
            })
            .filter_map(|r| {
                Some((
                    t.num(r, "u_c_m_s")?,
                    t.num(r, "beta_deg")?,
                    t.num(r, "lane")? as i64,
                    t.text(r, "reading"),
                ))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

fn f(v: Option<f64>, digits: usize) -> String {
    v.filter(|v| v.is_finite())
        .map_or("–".into(), |v| format!("{v:.digits$}"))
}

fn band_text(b: Option<[f64; 4]>) -> String {
    b.map_or("–".into(), |b| {
        format!("{:.0}–{:.0} (W95 = {:.0})", b[1], b[2], b[3])
    })
}

fn uc_text(u: Option<(f64, f64, i64, String)>) -> String {
    u.map_or("–".into(), |(u, b, l, reading)| {
        let note = if reading == "interpolated" {
            String::new()
        } else {
            format!("; {reading}")
        };
        format!("{u:.1} m/s (β = {b}°, Lane {l}{note})")
    })
}

fn uc_cell(u: Option<(f64, String)>) -> String {
    match u {
        None => "–".into(),
        Some((u, r)) if r.starts_with("above") => format!("≥ {u:.1}"),
        Some((u, r)) if r.starts_with("below") => format!("≤ {u:.1}"),
        Some((u, _)) => format!("{u:.1}"),
    }
}

/// The rows of the main table: (quantity, paper, one cell per run, what limits the comparison).
fn rows(runs: &[RunFigures], o: &Options) -> Vec<(String, String, Vec<String>, String)> {
    let mut out = Vec::new();
    let mut row = |q: &str, paper: &str, cell: &dyn Fn(&RunFigures) -> String, limit: &str| {
        out.push((
            q.to_string(),
            paper.to_string(),
            runs.iter().map(cell).collect(),
            limit.to_string(),
        ));
    };
    let freq = |m: &Option<(f64, String)>| {
        m.as_ref()
            .map_or("–".into(), |(f, s)| format!("{f:.3} Hz ({s})"))
    };
    let model = "the reference bridge's own FE model (not the paper's 16,000-DOF one) has its \
                 stiffnesses scaled to the paper's two first frequencies (docs/physics.md §3), so these \
                 agree by construction; the count of modes up to 5 Hz is not constructed";
    row(
        "First lateral deck mode",
        "0.5 Hz (main and adjacent spans, P8–P11)",
        &|r| freq(&r.first_lateral),
        model,
    );
    row(
        "First vertical deck mode",
        "0.77 Hz (the same spans)",
        &|r| freq(&r.first_vertical),
        model,
    );
    row(
        "Modes up to 5 Hz",
        "74",
        &|r| r.modes_to_5hz.to_string(),
        model,
    );
    row(
        "Figs 5–6: η_o, η_s, η_y (max over the deck), Vehicle 1, 64.4 km/h, Lane 1, β = 90°, U_3s = 22.35 m/s",
        "all below 1; yawing highest",
        &|r| {
            r.fig56.map_or("–".into(), |e| {
                format!(
                    "{:.2}, {:.2}, {:.2}; {} governs",
                    e[0], e[1], e[2], r.fig56_governing
                )
            })
        },
        "one record: the paper's realisation 1 and record 0 here are different random draws; \
         vehicle coefficients (see below)",
    );
    let coeff = "vehicle coefficients: the generic off-bridge table (a substitute) and, with lane \
                 tables, the assumed lane factors of examples/aero/orwell-lanes.toml";
    row(
        "Mean V_c of all records, β = 110°, Lane 4, U_3s = 28.16 m/s (km/h)",
        "≈ 86 (inside 78–95 at 20 records)",
        &|r| f(r.table2(SEC41, "mean_vc_kmh"), 1),
        coeff,
    );
    row(
        "95 % band of the mean V_c at N_r = 1 (km/h)",
        "64–111 (W95 = 47)",
        &|r| band_text(r.band(SEC41, 1)),
        "bootstrap of 30 records here, 100 in the paper; coefficients",
    );
    row(
        "95 % band at N_r = 20 (km/h)",
        "78–95 (W95 = 17)",
        &|r| band_text(r.band(SEC41, 20)),
        "bootstrap of 30 records here, 100 in the paper; coefficients",
    );
    row(
        "Table 2: a of Ŵ95 = a/√N_r at that scenario",
        "0.89",
        &|r| f(r.table2(SEC41, "eq9_a"), 2),
        "the fit is over N_r = 1…30 here, 1…100 in the paper",
    );
    row(
        "Free-fit slope b of Eq. 8 at that scenario",
        "≈ −0.5 in every case",
        &|r| f(r.table2(SEC41, "fit_b"), 3),
        "the fit is over N_r = 1…30 here",
    );
    row(
        &format!("Records needed for Ŵ95 = {} at that scenario", o.target_w95),
        "(0.89 / 0.15)² ≈ 35.2, so 36 (the paper ran 100)",
        &|r| f(r.table2(SEC41, "records_needed"), 0),
        "Eq. 9 from this run's a",
    );
    let uc = |kmh: f64| move |r: &RunFigures| uc_text(r.lowest_uc(kmh));
    let angles =
        "this campaign has 5 angle-lane pairs (Lane 1 at 70°, 90°; Lane 4 at 90°, 110°, 120°), \
                  the paper 12 (45°–135°); μ − 2σ of 30 records, the paper's of 100";
    row(
        "Critical lane and angle, and the lowest admissible gust U_c (μ − 2σ), at 40 mph (64.4 km/h)",
        "Lane 4 at β = 110°–135°; no accident below 26.8 m/s (60 mph) at any angle",
        &uc(40.0 * 1.609344),
        angles,
    );
    row(
        "The same at 70 mph (112.7 km/h)",
        "Lane 4 at β = 110°–135°; U_c down to 22.4 m/s (50 mph)",
        &uc(70.0 * 1.609344),
        angles,
    );
    out
}

/// Writes the comparison as Markdown.
fn markdown(a: &PaperArgs, runs: &[RunFigures], date: &str) -> String {
    let o = &a.options;
    let mut s = String::new();
    let labels: Vec<String> = runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            if i == 0 {
                format!("this run (`{}`)", r.name)
            } else {
                format!("baseline (`{}`)", r.name)
            }
        })
        .collect();
    let _ = writeln!(s, "# The paper's figures beside a run of wvbi\n");
    let _ = writeln!(
        s,
        "Generated by `wvbi report --compare-paper` on {date} from the campaign database{} \
         ([examples/paper-subset.toml](../examples/paper-subset.toml): Vehicle 1; Lane 1 at 70° and 90°, \
         Lane 4 at 90°, 110° and 120°; the five gust levels; 30 records). Do not edit: run the commands \
         of the last section again. The paper is Camara, Jagadeesh & Divall, *Wind-vehicle-bridge \
         interaction and driving safety reliability under skew winds*; its numbers below are quoted from \
         its text, Table 2 and Figs 5–13.\n",
        if runs.len() > 1 { "s" } else { "" }
    );
    let walls = [a.wall_s, a.baseline_wall_s];
    for (i, r) in runs.iter().enumerate() {
        let _ = writeln!(
            s,
            "- **{}**: campaign hash `{}`, solver version {}, {} simulations{}, {:.0} s of solver time \
             (the sum over simulations){}.",
            labels[i],
            &r.hash[..r.hash.len().min(16)],
            r.solvers,
            r.simulations,
            if r.complete { "" } else { " (unfinished)" },
            r.solver_cpu_s,
            walls[i].map_or(String::new(), |w| format!(
                ", {w:.0} s wall time on a 2-core machine"
            ))
        );
    }
    let _ = writeln!(s);
    let _ = write!(s, "| quantity | paper |");
    for l in &labels {
        let _ = write!(s, " {l} |");
    }
    let _ = writeln!(s, " what limits the comparison |");
    let _ = writeln!(s, "|{}", "---|".repeat(3 + labels.len()));
    for (q, paper, cells, limit) in rows(runs, o) {
        let _ = writeln!(s, "| {q} | {paper} | {} | {limit} |", cells.join(" | "));
    }
    let _ = writeln!(
        s,
        "\n## Table 2: a of Ŵ95 = a/√N_r (Eq. 9) and the free slope b (Eq. 8)\n"
    );
    let _ = write!(s, "| β | lane | U_3s [m/s] | paper a |");
    for l in &labels {
        let _ = write!(s, " a, {l} | b, {l} |");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "|{}", "---|".repeat(4 + 2 * labels.len()));
    for (b, l, u, pa) in PAPER_TABLE2 {
        let _ = write!(s, "| {b} | {l} | {u} | {pa:.2} |");
        for r in runs {
            let _ = write!(
                s,
                " {} | {} |",
                f(r.table2((b, l, u), "eq9_a"), 2),
                f(r.table2((b, l, u), "fit_b"), 2)
            );
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "\nA scenario without accidents (every record safe up to the top of the ladder) has Ŵ95 = 0 and \
         no fit (–); the paper lists only cases \"with significant driving accident risks\".\n"
    );
    let _ = writeln!(
        s,
        "## Admissible gust U_c (μ − {}σ) per case (paper Fig. 13)\n",
        o.k
    );
    let _ = write!(s, "| β | lane |");
    for l in &labels {
        let _ = write!(s, " 40 mph, {l} | 70 mph, {l} |");
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "|{}", "---|".repeat(2 + 2 * labels.len()));
    let mut cases: Vec<(f64, i64)> = runs.iter().flat_map(RunFigures::cases).collect();
    cases.sort_by(|a, b| {
        (a.1, a.0)
            .partial_cmp(&(b.1, b.0))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    cases.dedup();
    for (b, l) in cases {
        let _ = write!(s, "| {b} | {l} |");
        for r in runs {
            for mph in [40.0, 70.0] {
                let _ = write!(s, " {} |", uc_cell(r.uc(b, l, mph * 1.609344)));
            }
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "\nThe paper's Fig. 13 over its 12 cases: at 40 mph no accident below 26.8 m/s at any angle; at \
         70 mph U_c falls to 22.4 m/s, at β = 110°–135° on Lane 4. \"≥ x\" means safe at every gust \
         level up to x; \"≤ x\" unsafe at every level down to x.\n"
    );
    let _ = writeln!(s, "## How this file was made\n");
    let _ = writeln!(s, "```sh");
    for r in runs {
        let _ = writeln!(s, "wvbi run examples/{0}.toml --db {0}.wvbi.sqlite", r.name);
    }
    let _ = write!(
        s,
        "wvbi report --compare-paper docs/paper-comparison.md --db {}.wvbi.sqlite",
        runs[0].name
    );
    let _ = write!(s, " --wall-s SECONDS");
    if let Some(b) = runs.get(1) {
        let _ = write!(
            s,
            " --baseline {}.wvbi.sqlite --baseline-wall-s SECONDS",
            b.name
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "```");
    s
}

/// Today's date (UTC) as YYYY-MM-DD.
pub fn today() -> String {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    civil(days)
}

/// The proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil(days: i64) -> String {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// `wvbi report --compare-paper`.
pub fn compare(a: &PaperArgs, date: &str) -> Result<()> {
    let rt = crate::cli::db::runtime()?;
    let mut runs = vec![rt.block_on(RunFigures::read(&a.db, &a.options))?];
    if let Some(b) = &a.baseline {
        runs.push(rt.block_on(RunFigures::read(b, &a.options))?);
    }
    let text = markdown(a, &runs, date);
    crate::cli::npy::write_atomic(&a.out, |w| std::io::Write::write_all(w, text.as_bytes()))?;
    outln!("wrote {}", a.out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn civil_dates() {
        assert_eq!(super::civil(0), "1970-01-01");
        assert_eq!(super::civil(20_806), "2026-12-19");
        assert_eq!(super::civil(11_016), "2000-02-29");
    }
}
