//! `wvbi plan FILE`: what a campaign's matrix amounts to, before anything runs.

use std::path::Path;

use anyhow::Result;

/// `wvbi plan`: scenarios, chains, jobs, records and a time estimate on `cores` cores.
pub fn plan(file: &Path, cores: Option<usize>, json: bool) -> Result<()> {
    let c = super::inputs::load_campaign(file)?;
    let p = wvbi_core::plan::plan(&c);
    if json {
        outln!("{}", serde_json::to_string(&p)?);
        return Ok(());
    }
    if c.spec.matrix.is_none() {
        anyhow::bail!("{}: the campaign has no [matrix] section", file.display());
    }
    let cores = cores
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let hours = |s: f64| s / 3600.0;
    outln!("{}: {}", file.display(), c.spec.name);
    outln!("  scenarios (β, lane, gust, vehicle)  {:>10}", p.scenarios);
    outln!("  ladder chains (scenario, record)    {:>10}", p.chains);
    if let Some(a) = c.spec.matrix.as_ref().and_then(|m| m.records.adaptive()) {
        outln!(
            "  adaptive records: pilot {}, target Ŵ95 {}, max {} per scenario; the counts are for max \
             (at least {} chains run: the pilots)",
            a.pilot,
            a.target_w95,
            a.max,
            p.scenarios as u64 * a.pilot
        );
    }
    outln!("  speeds per ladder                   {:>10}", p.speeds);
    outln!(
        "  jobs, worst case                    {:>10}",
        p.jobs_worst_case
    );
    outln!(
        "  jobs, expected                      {:>10}  ({})",
        p.jobs_expected,
        if c.spec.policy.stop_at_first_accident {
            "ladders stop at the first accident: the paper's share of the worst case, before anything has run"
        } else {
            "every speed of every ladder runs"
        }
    );
    outln!(
        "  wind records                        {:>10}",
        p.wind_records
    );
    outln!(
        "  road records                        {:>10}",
        p.road_records
    );
    outln!(
        "  estimated time on {cores} core(s): {:.1} h expected, {:.1} h worst case (CPU {:.1} h / {:.1} h; from the reference benchmarks: {} µs per step, {} s per wind record)",
        hours(p.cpu_seconds_expected) / cores as f64,
        hours(p.cpu_seconds_worst_case) / cores as f64,
        hours(p.cpu_seconds_expected),
        hours(p.cpu_seconds_worst_case),
        wvbi_core::plan::REFERENCE_SECONDS_PER_STEP * 1e6,
        wvbi_core::plan::REFERENCE_SECONDS_PER_WIND_RECORD,
    );
    Ok(())
}
