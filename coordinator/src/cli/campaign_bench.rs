//! `wvbi bench campaign FILE [--records K] [--json]`: a real campaign (the real solver and inputs, the
//! coordinator, its store and a local worker over loopback gRPC, as `wvbi run`) on the first K records of
//! every scenario, with where the time went and the extrapolation to the campaign's full record count.
//! A campaign's first K records are a prefix of the full campaign's (seeds depend on values, not
//! positions), so the run is a piece of the real one.

use std::path::Path;
use std::sync::atomic::Ordering;

use anyhow::{Context, Result};
use wvbi_worker::exec::STATS;

/// The worker counters, read at one moment.
#[derive(Debug, Clone, Copy, Default)]
struct Counters {
    wind_models: u64,
    wind_model_s: f64,
    synthesized: u64,
    synthesis_s: f64,
    reoriented: u64,
    reorient_s: f64,
    deck_loads: u64,
    deck_loads_s: f64,
    roads: u64,
    road_s: f64,
    jobs: u64,
    solve_s: f64,
    steps: u64,
}

fn counters() -> Counters {
    let n = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    let s = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed) as f64 * 1e-9;
    Counters {
        wind_models: n(&STATS.wind_models),
        wind_model_s: s(&STATS.wind_model_ns),
        synthesized: n(&STATS.records_synthesized),
        synthesis_s: s(&STATS.synthesis_ns),
        reoriented: n(&STATS.records_reoriented),
        reorient_s: s(&STATS.reorient_ns),
        deck_loads: n(&STATS.deck_loads),
        deck_loads_s: s(&STATS.deck_loads_ns),
        roads: n(&STATS.roads),
        road_s: s(&STATS.road_ns),
        jobs: n(&STATS.jobs),
        solve_s: s(&STATS.solve_ns),
        steps: n(&STATS.steps),
    }
}

/// This process's CPU time (user + system), seconds, from /proc/self/stat.
fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let after = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // sysconf(_SC_CLK_TCK) is 100 on Linux for every architecture this runs on.
    Some(ticks / 100.0)
}

/// CPU time (user + system), seconds, of this process's threads whose name starts with `prefix`, from
/// /proc/self/task/*/stat (threads that have ended are not counted).
fn threads_cpu_s(prefix: &str) -> Option<f64> {
    let mut total = 0.0;
    for t in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        let Ok(stat) = std::fs::read_to_string(t.path().join("stat")) else {
            continue;
        };
        let Some((head, after)) = stat.rsplit_once(')') else {
            continue;
        };
        let named = head
            .split_once('(')
            .is_some_and(|(_, name)| name.starts_with(prefix));
        let f: Vec<&str> = after.split_whitespace().collect();
        if let (true, Some(u), Some(s)) = (named, f.get(11), f.get(12)) {
            total += u.parse::<f64>().unwrap_or(0.0) + s.parse::<f64>().unwrap_or(0.0);
        }
    }
    Some(total / 100.0)
}

/// This process's peak resident set (VmHWM), MB.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The campaign text with `[matrix] records = K`.
fn with_records(text: &str, file: &Path, k: u64) -> Result<String> {
    let mut v: toml::Table =
        toml::from_str(text).with_context(|| format!("{}: not TOML", file.display()))?;
    let m = v
        .get_mut("matrix")
        .and_then(|m| m.as_table_mut())
        .with_context(|| format!("{}: no [matrix]", file.display()))?;
    m.insert("records".into(), toml::Value::Integer(k as i64));
    Ok(toml::to_string(&v)?)
}

/// The wall time of the full campaign from a run of its first records: the run's wall time without
/// its once-per-worker part, times `scale` (full records / records run), plus that part once. The
/// once-per-worker part is the wind models' build (`fixed_cpu_s`, one model per wind group and gust,
/// kept by the worker for the whole campaign), turned into wall time at the run's own ratio of wall to
/// CPU time. Everything else (records, deck loads, roads, simulations, the coordinator's work) grows
/// with the records.
fn extrapolate(wall_s: f64, cpu_s: f64, fixed_cpu_s: f64, scale: f64) -> (f64, f64) {
    let fixed_wall = if cpu_s > 0.0 && cpu_s.is_finite() {
        (fixed_cpu_s * wall_s / cpu_s).clamp(0.0, wall_s)
    } else {
        0.0
    };
    (fixed_wall + (wall_s - fixed_wall) * scale, fixed_wall)
}

/// `wvbi bench campaign`.
pub fn bench_campaign(
    file: &Path,
    records: u64,
    local: super::run::Local,
    json: bool,
) -> Result<()> {
    let threads = local.threads;
    anyhow::ensure!(records >= 1, "--records {records}: allowed 1 or more");
    let (mut src, full) = super::run::load_sources(file)?;
    let full_records = full
        .spec
        .matrix
        .as_ref()
        .map(|m| m.records.quota())
        .with_context(|| format!("{}: no [matrix]", file.display()))?;
    let k = records.min(full_records);
    src.campaign_text = with_records(&src.campaign_text, file, k)?;
    let campaign = wvbi_coordinator::service::validate(&src)
        .map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    let plan = wvbi_core::plan::plan(&campaign);
    let full_plan = wvbi_core::plan::plan(&full);
    let dir = tempfile::tempdir()?;
    let db = dir.path().join("bench.wvbi.sqlite");
    let rayon_cpu = || threads_cpu_s(super::RAYON_THREAD_PREFIX);
    let (c0, cpu0, par0) = (counters(), process_cpu_s(), rayon_cpu());
    let t0 = std::time::Instant::now();
    super::run::run_sources(
        &src,
        &campaign,
        &db,
        local,
        super::run::Progress::Quiet,
        false,
    )?;
    let wall = t0.elapsed().as_secs_f64();
    let (c1, cpu1, par1) = (counters(), process_cpu_s(), rayon_cpu());
    let d = |a: f64, b: f64| b - a;
    let sims = c1.jobs - c0.jobs;
    let cpu = match (cpu0, cpu1) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    let split = [
        ("wind_model_build", d(c0.wind_model_s, c1.wind_model_s)),
        ("record_generation", d(c0.synthesis_s, c1.synthesis_s)),
        ("record_reorientation", d(c0.reorient_s, c1.reorient_s)),
        ("deck_loads", d(c0.deck_loads_s, c1.deck_loads_s)),
        ("road", d(c0.road_s, c1.road_s)),
        ("time_stepping", d(c0.solve_s, c1.solve_s)),
        (
            "parallel_helpers",
            match (par0, par1) {
                (Some(a), Some(b)) => b - a,
                _ => 0.0,
            },
        ),
    ];
    let parts: f64 = split.iter().map(|p| p.1).sum();
    let other = cpu - parts;
    let record_builds = c1.synthesized - c0.synthesized;
    let cpu_ms = cpu / sims.max(1) as f64 * 1000.0;
    // The time stepping per solver step, to set beside `wvbi bench simulate`'s steps/s: the campaign's
    // CPU per simulation over its stepping alone (steps × this) is what the other parts cost.
    let steps = c1.steps - c0.steps;
    let stepping_s = d(c0.solve_s, c1.solve_s);
    let us_per_step = stepping_s / steps.max(1) as f64 * 1e6;
    let mean_steps = steps as f64 / sims.max(1) as f64;
    let cpu_over_stepping = if stepping_s > 0.0 {
        cpu / stepping_s
    } else {
        f64::NAN
    };
    let scale = full_records as f64 / k as f64;
    let (extrapolated, fixed_wall) = extrapolate(wall, cpu, split[0].1, scale);
    let rss = peak_rss_mb();
    // The figure `wvbi plan` prices its estimate with (a failure to store it is only a warning).
    let stored = if cpu.is_finite() && sims > 0 {
        let cost = super::plan::MeasuredCost {
            cpu_s_per_simulation: cpu / sims as f64,
            campaign: campaign.spec.name.clone(),
            file: file.display().to_string(),
            records: k,
            threads,
            unix_s: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        };
        match super::plan::store_cost(&cost) {
            Ok(p) => p,
            Err(e) => {
                eprintln!(
                    "warning: the measured cost per simulation was not stored for `wvbi plan`: {e}"
                );
                None
            }
        }
    } else {
        None
    };
    if json {
        let mut split_json = serde_json::Map::new();
        for (name, s) in split {
            split_json.insert(name.into(), serde_json::json!(s));
        }
        split_json.insert(
            "coordinator_store_and_other".into(),
            serde_json::json!(other),
        );
        outln!(
            "{}",
            serde_json::json!({
                "campaign": campaign.spec.name,
                "records": k,
                "full_records": full_records,
                "threads": threads,
                "cache_mb": local.cache_mb,
                "wall_s": wall,
                "simulations": sims,
                "simulations_per_s": sims as f64 / wall,
                "cpu_s": cpu,
                "cpu_ms_per_simulation": cpu_ms,
                "steps": steps,
                "mean_steps_per_simulation": mean_steps,
                "time_stepping_us_per_step": us_per_step,
                "cpu_over_time_stepping": cpu_over_stepping,
                "split": split_json,
                "record_builds": record_builds,
                "records_reoriented": c1.reoriented - c0.reoriented,
                "records_distinct": plan.wind_records,
                "deck_load_builds": c1.deck_loads - c0.deck_loads,
                "wind_model_builds": c1.wind_models - c0.wind_models,
                "road_builds": c1.roads - c0.roads,
                "roads_distinct": plan.road_records,
                "worker_peak_rss_mb": rss,
                "full_expected_simulations": full_plan.jobs_expected,
                "extrapolated_full_wall_s": extrapolated,
                "extrapolation_once_per_worker_wall_s": fixed_wall,
                "cost_file": stored.as_ref().map(|p| p.display().to_string()),
            })
        );
        return Ok(());
    }
    outln!(
        "{}: the first {k} of {full_records} records of every scenario, local worker with {} and a {} MiB record cache",
        campaign.spec.name,
        super::progress::count(threads as u64, "solver thread", "solver threads"),
        local.cache_mb
    );
    outln!(
        "  wall {wall:.1} s, {sims} simulations ({:.1}/s), CPU {cpu:.1} s = {cpu_ms:.1} ms per simulation",
        sims as f64 / wall
    );
    outln!(
        "  time stepping {us_per_step:.2} µs per step, {mean_steps:.0} steps per simulation on average; the whole CPU is {cpu_over_stepping:.2} × the time stepping's"
    );
    outln!("  CPU split (CPU time of the solver threads inside each part; parallel_helpers: the rayon threads that run the parallel parts of record synthesis and deck loads, and of the coordinator's bootstrap curves):");
    for (name, s) in split {
        outln!("    {name:<22} {s:>8.1} s  ({:>4.1} %)", 100.0 * s / cpu);
    }
    outln!(
        "    {:<22} {other:>8.1} s  ({:>4.1} %)  (the rest of the process CPU: coordinator, store, gRPC, solver threads between parts)",
        "coordinator, other",
        100.0 * other / cpu
    );
    outln!(
        "  wind records: {record_builds} synthesised, {} presented from the other case of their wind group, {} distinct; {} deck loads; {} wind models; roads {} built of {} distinct",
        c1.reoriented - c0.reoriented,
        plan.wind_records,
        c1.deck_loads - c0.deck_loads,
        c1.wind_models - c0.wind_models,
        c1.roads - c0.roads,
        plan.road_records
    );
    outln!(
        "  peak resident memory of this process (coordinator and worker): {}",
        rss.map_or("unknown".into(), |r| format!("{r:.0} MB"))
    );
    outln!(
        "  the full campaign ({full_records} records, about {} simulations expected): about {} wall at this rate (this run × {scale:.1}, but its {fixed_wall:.1} s of wind-model builds once: a worker builds them once per campaign; this machine's speed varies with load)",
        full_plan.jobs_expected,
        super::progress::duration(extrapolated)
    );
    if let Some(p) = &stored {
        outln!(
            "  CPU per simulation stored in {} for `wvbi plan`",
            p.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::extrapolate;

    #[test]
    fn the_wind_model_builds_are_counted_once_and_the_rest_scaled() {
        // 100 s wall on 200 s CPU, 20 s CPU of it wind models (10 s wall), 20 times the records.
        let (full, fixed) = extrapolate(100.0, 200.0, 20.0, 20.0);
        assert_eq!(fixed, 10.0);
        assert_eq!(full, 10.0 + 90.0 * 20.0);
        // The whole run, or no CPU figure: plain scaling of what there is.
        assert_eq!(extrapolate(100.0, 200.0, 20.0, 1.0).0, 100.0);
        assert_eq!(extrapolate(100.0, f64::NAN, 20.0, 20.0), (2000.0, 0.0));
        // A fixed part larger than the run (clock skew between the counters) is capped at the run.
        assert_eq!(extrapolate(10.0, 10.0, 50.0, 5.0), (10.0, 10.0));
    }
}
