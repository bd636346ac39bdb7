//! `wvbi report`: the paper's tables and figures (§4: Figs 7–13, Table 2) from a campaign database,
//! in one folder with an index page (docs/report.md). Every table is computed once by the functions
//! of the `wvbi results` queries (so its numbers are the queries' numbers), written as CSV and JSON,
//! and every figure is drawn from those written rows. The folder:
//! - `tables/NAME.csv`, `tables/NAME.json`;
//! - `figures/NAME.svg`, `figures/NAME.png` (the formats asked for);
//! - `index.html`: every figure beside its table, the campaign, what is missing if it is unfinished;
//! - `report.json`: every file with what it shows.
//!
//! Nothing written depends on the time or the machine: the same database gives the same bytes.

mod build;
pub(super) mod figures;
mod html;
mod paper;
mod tables;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::Serialize;

pub use tables::Table;

/// `wvbi report`'s arguments.
#[derive(clap::Args, Clone)]
pub struct ReportArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// The folder written (created if missing; files of the report in it are replaced).
    #[arg(long, required_unless_present = "compare_paper")]
    pub out: Option<PathBuf>,
    /// Instead of the report folder, write the paper comparison (Markdown) of a run of
    /// examples/paper-subset.toml to this file: the paper's stated figures beside the run's.
    #[arg(long, value_name = "FILE.md")]
    pub compare_paper: Option<PathBuf>,
    /// With --compare-paper: a second campaign database of the same matrix with other inputs, shown in
    /// its own column.
    #[arg(long, value_name = "DB", requires = "compare_paper")]
    pub baseline: Option<PathBuf>,
    /// With --compare-paper: the run's wall time in seconds (as `wvbi run` printed it), quoted in the
    /// file.
    #[arg(long, requires = "compare_paper")]
    pub wall_s: Option<f64>,
    /// With --baseline: the baseline run's wall time in seconds.
    #[arg(long, requires = "baseline")]
    pub baseline_wall_s: Option<f64>,
    /// Figure formats, comma-separated: svg, png.
    #[arg(long, value_delimiter = ',', default_values_t = [String::from("svg"), String::from("png")],
          value_parser = ["svg", "png"])]
    pub format: Vec<String>,
    /// The k of the conservative curve μ − kσ.
    #[arg(long, default_value_t = wvbi_core::stats::DEFAULT_K)]
    pub k: f64,
    /// Driving speeds of the U_c(β) polar plots (Fig. 13), mph, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [40.0, 70.0])]
    pub speeds_mph: Vec<f64>,
    /// An operator's wind protocol table (the CSV of `wvbi results --protocol`): compared with the
    /// curves and shaded in the critical wind curve figures.
    #[arg(long, value_name = "FILE")]
    pub protocol: Option<PathBuf>,
    /// Bootstrap resamples per N_r (B).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(10..=100_000))]
    pub replicates: u32,
    /// The Ŵ95 the records needed are computed for.
    #[arg(long, default_value_t = wvbi_core::stats::DEFAULT_TARGET_WIDTH)]
    pub target_w95: f64,
    /// Replicate means per N_r drawn in the bootstrap scatter (and written in its table): the first
    /// ones in draw order.
    #[arg(long, default_value_t = 100)]
    pub scatter_replicates: usize,
}

/// What the report is asked for, checked.
#[derive(Debug, Clone)]
pub struct Options {
    pub svg: bool,
    pub png: bool,
    pub k: f64,
    pub speeds_mph: Vec<f64>,
    pub replicates: usize,
    pub target_w95: f64,
    pub scatter_replicates: usize,
}

/// One file of the report, as `report.json` lists it.
#[derive(Debug, Clone, Serialize)]
pub struct FileEntry {
    /// Relative to the report folder, with `/`.
    pub path: String,
    /// `table`, `figure` or `page`.
    pub kind: &'static str,
    pub format: String,
    pub shows: String,
}

/// The campaign as the index page describes it.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignInfo {
    pub name: String,
    pub seed: u64,
    pub hash: String,
    pub solver_versions: Vec<(String, u64)>,
    pub scenarios: usize,
    pub records_per_scenario: Vec<u64>,
    pub records_planned: u64,
    pub records_decided: u64,
    pub jobs_total: usize,
    pub jobs_done: usize,
    pub jobs_skipped: usize,
    pub jobs_open: usize,
    pub jobs_failed: usize,
    pub jobs_held: u64,
    pub complete: bool,
    /// What is missing, one line each (empty when the campaign is finished).
    pub missing: Vec<String>,
}

/// `wvbi report`.
pub fn report(a: ReportArgs) -> Result<()> {
    let db = super::db::find_db(a.db.clone())?;
    anyhow::ensure!(
        a.k.is_finite() && a.k >= 0.0,
        "--k {}: allowed a number ≥ 0 (the paper's is 2)",
        a.k
    );
    anyhow::ensure!(
        a.target_w95.is_finite() && a.target_w95 > 0.0,
        "--target-w95 {}: allowed a positive number (the paper's is 0.15)",
        a.target_w95
    );
    for v in &a.speeds_mph {
        anyhow::ensure!(
            v.is_finite() && *v > 0.0,
            "--speeds-mph {v}: allowed positive driving speeds"
        );
    }
    let protocol = a
        .protocol
        .as_deref()
        .map(super::protocol::read)
        .transpose()?;
    let options = Options {
        svg: a.format.iter().any(|f| f == "svg"),
        png: a.format.iter().any(|f| f == "png"),
        k: a.k,
        speeds_mph: a.speeds_mph.clone(),
        replicates: a.replicates as usize,
        target_w95: a.target_w95,
        scatter_replicates: a.scatter_replicates,
    };
    if let Some(md) = &a.compare_paper {
        return paper::compare(
            &paper::PaperArgs {
                db,
                baseline: a.baseline.clone(),
                out: md.clone(),
                wall_s: a.wall_s,
                baseline_wall_s: a.baseline_wall_s,
                options,
            },
            &paper::today(),
        );
    }
    let Some(out) = a.out.as_deref() else {
        bail!("--out FOLDER is needed (or --compare-paper FILE.md)")
    };
    let (info, tables, files) = build_report(&db, out, &options, protocol.as_deref())?;
    let figures = files.iter().filter(|f| f.kind == "figure").count();
    let table_files = files.iter().filter(|f| f.kind == "table").count();
    outln!(
        "{}: {} tables ({} files), {} figure files, index.html, report.json{}",
        out.display(),
        tables.len(),
        table_files,
        figures,
        if info.complete {
            String::new()
        } else {
            format!("; the campaign is unfinished ({})", info.missing.join("; "))
        }
    );
    Ok(())
}

/// Reads `db` and writes the whole report into `out`: the campaign, the tables and the files written.
pub fn build_report(
    db: &Path,
    out: &Path,
    options: &Options,
    protocol: Option<&[super::protocol::ProtocolRow]>,
) -> Result<(CampaignInfo, Vec<Table>, Vec<FileEntry>)> {
    let (info, tables) = super::db::runtime()?.block_on(async {
        let store = super::db::open(db).await?;
        let r = tables::gather(&store, db, options, protocol).await;
        wvbi_coordinator::store::CampaignStore::close(&store).await;
        r
    })?;
    let files = write(out, &info, &tables, protocol, options)?;
    Ok((info, tables, files))
}

/// Writes the whole report into `out` from the gathered tables; returns the files written (the
/// manifest's list, `report.json` itself last).
pub fn write(
    out: &Path,
    info: &CampaignInfo,
    tables: &[Table],
    protocol: Option<&[super::protocol::ProtocolRow]>,
    o: &Options,
) -> Result<Vec<FileEntry>> {
    if out.exists() && !out.is_dir() {
        bail!("--out {}: not a folder", out.display());
    }
    for sub in ["tables", "figures"] {
        std::fs::create_dir_all(out.join(sub))
            .with_context(|| format!("cannot create {}", out.join(sub).display()))?;
    }
    let mut files = Vec::new();
    for t in tables {
        for (ext, text) in [("csv", t.csv()), ("json", t.json())] {
            let path = format!("tables/{}.{ext}", t.name);
            write_file(&out.join(&path), text.as_bytes())?;
            files.push(FileEntry {
                path,
                kind: "table",
                format: ext.into(),
                shows: t.shows.clone(),
            });
        }
    }
    let figs = build::figures(tables, protocol, o)?;
    let rendered = render_all(out, &figs, o)?;
    files.extend(rendered);
    let page = html::index(info, tables, &figs, o);
    write_file(&out.join("index.html"), page.as_bytes())?;
    files.push(FileEntry {
        path: "index.html".into(),
        kind: "page",
        format: "html".into(),
        shows: "the report's index: the campaign, what is missing, every figure beside its table"
            .into(),
    });
    files.push(FileEntry {
        path: "report.json".into(),
        kind: "page",
        format: "json".into(),
        shows: "this manifest: every file of the report with what it shows".into(),
    });
    let manifest = serde_json::json!({
        "campaign": info,
        "options": {
            "k": o.k,
            "speeds_mph": o.speeds_mph,
            "replicates": o.replicates,
            "target_w95": o.target_w95,
            "scatter_replicates": o.scatter_replicates,
            "svg": o.svg,
            "png": o.png,
        },
        "files": files,
    });
    let mut text = serde_json::to_string_pretty(&manifest)?;
    text.push('\n');
    write_file(&out.join("report.json"), text.as_bytes())?;
    Ok(files)
}

/// Renders every figure in the formats asked for, in parallel (each figure is independent).
fn render_all(out: &Path, figs: &[build::Fig], o: &Options) -> Result<Vec<FileEntry>> {
    use rayon::prelude::*;
    let per: Vec<Result<Vec<FileEntry>>> = figs
        .par_iter()
        .map(|f| {
            let mut files = Vec::new();
            if o.svg {
                let path = format!("figures/{}.svg", f.name);
                let text = figures::svg(&f.figure).with_context(|| format!("figure {}", f.name))?;
                write_file(&out.join(&path), text.as_bytes())?;
                files.push(FileEntry {
                    path,
                    kind: "figure",
                    format: "svg".into(),
                    shows: f.shows.clone(),
                });
            }
            if o.png {
                let path = format!("figures/{}.png", f.name);
                figures::png(&f.figure, &out.join(&path))
                    .with_context(|| format!("figure {}", f.name))?;
                files.push(FileEntry {
                    path,
                    kind: "figure",
                    format: "png".into(),
                    shows: f.shows.clone(),
                });
            }
            Ok(files)
        })
        .collect();
    let mut files = Vec::new();
    for p in per {
        files.extend(p?);
    }
    Ok(files)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}
