//! `wvbi plan FILE`: what a campaign's matrix amounts to, before anything runs.
//!
//! The time estimate prices every expected job at a CPU cost per simulation: the one `wvbi bench
//! campaign` last measured on this machine when there is one (stored in [`cost_file`]), else the
//! built-in reference benchmarks of `wvbi_core::plan`. Either way the line says which.

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::progress::{count, duration};

/// A per-simulation CPU cost measured by `wvbi bench campaign`, as stored for `wvbi plan`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MeasuredCost {
    /// CPU seconds of the whole process per simulation (solver, inputs, coordinator and store).
    pub cpu_s_per_simulation: f64,
    /// The campaign measured (its name) and its file as given.
    pub campaign: String,
    pub file: String,
    /// Records per scenario run, and solver threads.
    pub records: u64,
    pub threads: usize,
    /// When, seconds since the Unix epoch.
    pub unix_s: u64,
}

/// Where `wvbi bench campaign` stores its figure: `$WVBI_COST_FILE` if set, else
/// `$XDG_CACHE_HOME/wvbi/cost.json`, else `~/.cache/wvbi/cost.json` (None without a home).
pub fn cost_file() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("WVBI_COST_FILE").filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .filter(|p| !p.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|p| !p.is_empty())
                .map(|h| PathBuf::from(h).join(".cache"))
        })?;
    Some(cache.join("wvbi").join("cost.json"))
}

/// Stores a measured cost for `wvbi plan`; returns where (None when there is nowhere to write).
pub fn store_cost(cost: &MeasuredCost) -> Result<Option<PathBuf>> {
    let Some(path) = cost_file() else {
        return Ok(None);
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&path, serde_json::to_string_pretty(cost)? + "\n")?;
    Ok(Some(path))
}

/// The stored cost, if there is a readable one.
fn read_cost() -> Option<(PathBuf, MeasuredCost)> {
    let path = cost_file()?;
    let text = std::fs::read_to_string(&path).ok()?;
    let cost: MeasuredCost = serde_json::from_str(&text).ok()?;
    (cost.cpu_s_per_simulation.is_finite() && cost.cpu_s_per_simulation > 0.0)
        .then_some((path, cost))
}

/// `wvbi plan`: scenarios, chains, jobs, records and a time estimate on `cores` cores.
pub fn plan(file: &Path, cores: Option<usize>, json: bool) -> Result<()> {
    let (src, c) = super::check::load(file)?;
    super::check::preflight(&src, &c)?;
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
    let reference_per_sim = p.cpu_seconds_expected / p.jobs_expected.max(1) as f64;
    let (per_sim, source) = match read_cost() {
        Some((path, m)) => (
            m.cpu_s_per_simulation,
            format!(
                "measured on this machine by `wvbi bench campaign {}` (campaign {}, {} per scenario, \
                 {}), read from {}; the built-in reference would be {:.3} s",
                m.file,
                m.campaign,
                count(m.records, "record", "records"),
                count(m.threads as u64, "thread", "threads"),
                path.display(),
                reference_per_sim
            ),
        ),
        None => (
            reference_per_sim,
            format!(
                "the built-in reference ({} µs per solver step, {} s per wind record; measured on the \
                 development machine); `wvbi bench campaign FILE` measures this machine's and stores it \
                 in {} for `wvbi plan`",
                wvbi_core::plan::REFERENCE_SECONDS_PER_STEP * 1e6,
                wvbi_core::plan::REFERENCE_SECONDS_PER_WIND_RECORD,
                cost_file().map_or_else(|| "~/.cache/wvbi/cost.json".into(), |p| p.display().to_string())
            ),
        ),
    };
    let cpu_expected = per_sim * p.jobs_expected as f64;
    let cpu_worst = per_sim * p.jobs_worst_case as f64;
    outln!(
        "  estimated time on {}: about {} expected, about {} worst case (CPU {} / {})",
        count(cores as u64, "core", "cores"),
        duration(cpu_expected / cores as f64),
        duration(cpu_worst / cores as f64),
        duration(cpu_expected),
        duration(cpu_worst),
    );
    outln!("  assumed CPU per simulation: {per_sim:.3} s, {source}");
    Ok(())
}
