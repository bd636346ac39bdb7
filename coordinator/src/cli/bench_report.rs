//! `wvbi bench report`: the cost of the whole `wvbi report` (every table, every figure as SVG and
//! PNG, index.html, report.json) on a finished campaign of the paper's size: the embedded
//! `examples/paper.toml` (120 scenarios × 100 records) with the synthetic ladders of
//! `wvbi bench stats`, its curves stored by a coordinator as a real campaign's are, the example
//! protocol compared. The report runs on one thread (a rayon pool of one); the target is ≤ 10 s.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};

use super::report::{build_report, Options};

/// The example protocol table, compared and shaded as `--protocol examples/protocol-example.csv`.
const PROTOCOL: &str = include_str!("../../../examples/protocol-example.csv");

/// `wvbi bench report`: `repeats` reports (the median is reported); `keep`: write the last one there.
pub fn bench_report(repeats: usize, keep: Option<PathBuf>, json: bool) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let db = dir.path().join("paper.wvbi.sqlite");
    let records = super::bench_stats::paper_records()?;
    let (jobs, results, _, _) =
        super::db::runtime()?.block_on(super::bench_stats::paper_database(&db, &records))?;
    let protocol = super::protocol::parse(PROTOCOL, std::path::Path::new("protocol-example.csv"))?;
    let options = Options {
        svg: true,
        png: true,
        k: wvbi_core::stats::DEFAULT_K,
        speeds_mph: vec![40.0, 70.0],
        replicates: 1000,
        target_w95: wvbi_core::stats::DEFAULT_TARGET_WIDTH,
        scatter_replicates: 100,
    };
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut times = Vec::new();
    let mut last = None;
    for i in 0..repeats {
        let out = match (&keep, i + 1 == repeats) {
            (Some(k), true) => k.clone(),
            _ => dir.path().join(format!("report-{i}")),
        };
        let t = Instant::now();
        let r = pool.install(|| build_report(&db, &out, &options, Some(&protocol)))?;
        times.push(t.elapsed().as_secs_f64());
        last = Some((r, out));
    }
    let Some(((info, tables, files), out)) = last else {
        bail!("no repeat")
    };
    if !info.complete {
        bail!(
            "the synthetic campaign is not finished: {}",
            info.missing.join("; ")
        );
    }
    let bytes: u64 = files
        .iter()
        .filter_map(|f| std::fs::metadata(out.join(&f.path)).ok())
        .map(|m| m.len())
        .sum();
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let figures = files.iter().filter(|f| f.kind == "figure").count();
    if json {
        outln!(
            "{}",
            serde_json::json!({
                "scenarios": info.scenarios,
                "records": info.records_decided,
                "jobs": jobs,
                "results": results,
                "tables": tables.len(),
                "figure_files": figures,
                "files": files.len(),
                "bytes": bytes,
                "report_s": median,
                "report_min_s": times[0],
                "report_max_s": times[times.len() - 1],
                "repeats": repeats,
                "threads": 1,
                "target_s": 10.0,
            })
        );
    } else {
        outln!(
            "wvbi report of a finished synthetic paper campaign ({} scenarios × {} records, {} results) \
             on one thread: {median:.2} s median of {repeats} (min {:.2}, max {:.2}; issue target: ≤ 10 s; this machine's speed varies with load): \
             {} tables, {figures} figure files, {} files, {:.1} MB",
            info.scenarios,
            info.records_decided / info.scenarios.max(1) as u64,
            results,
            times[0],
            times[times.len() - 1],
            tables.len(),
            files.len(),
            bytes as f64 / 1e6
        );
        if let Some(k) = &keep {
            outln!("report kept in {}", k.display());
        }
    }
    Ok(())
}
