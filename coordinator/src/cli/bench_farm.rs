//! `wvbi bench farm`: the coordinator alone, with no-op worker processes over loopback gRPC; and the
//! hidden `wvbi bench-worker` those processes run.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use wvbi_coordinator::service::{self, CoordinatorBuilder};
use wvbi_coordinator::store::{CampaignStore, SqliteStore};
use wvbi_coordinator::token::random_token;
use wvbi_core::CampaignSources;

use super::bench::peak_rss_mb;

/// CPU time of this process (user + system), s, from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = s.rsplit_once(')').map_or("", |x| x.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    // utime and stime are fields 14 and 15 of stat, i.e. 11 and 12 after the state field.
    (ticks(11) + ticks(12)) / 100.0
}

/// The bench worker (a child process of `wvbi bench farm`): a worker in the no-op mode.
pub fn bench_worker(coordinator: String, token: String, batch: usize) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let cfg = wvbi_worker::Config {
            coordinator,
            token,
            ca_pem: None,
            threads: 1,
            cache_mb: 0,
            name: "bench".into(),
            mode: wvbi_worker::Mode::BenchNoOp,
            lease_batch: batch,
            give_up_after: Some(Duration::from_secs(30)),
        };
        wvbi_worker::run(cfg, rx)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    })
}

/// The paper campaign with one scenario, ten speeds and as many records as `jobs` takes; every rung
/// runs.
fn bench_campaign(jobs: u64) -> Result<CampaignSources> {
    let mut src = CampaignSources::embedded_paper();
    let mut v: toml::Value = toml::from_str(&src.campaign_text)?;
    let records = jobs.div_ceil(10);
    let t = v.as_table_mut().context("campaign")?;
    t.insert(
        "matrix".into(),
        toml::Value::try_from(serde_json::json!({
            "cases": [{"lane": 4, "beta_deg": [110.0]}], "gusts_m_s": [28.16], "vehicles": ["vehicle1"],
            "speeds": {"from": 20.0, "to": 65.0, "step": 5.0, "unit": "mph"}, "records": records,
        }))?,
    );
    t.insert(
        "policy".into(),
        toml::Value::try_from(serde_json::json!({
            "stop_at_first_accident": false, "lease_s": 300.0, "max_attempts": 3
        }))?,
    );
    src.campaign_text = toml::to_string(&v)?;
    Ok(src)
}

/// `wvbi bench farm`: the coordinator's throughput, CPU per job and memory on a campaign of `jobs`
/// jobs, with `workers` worker processes in the no-op mode over loopback gRPC, every result durably
/// committed.
pub fn bench_farm(jobs: u64, workers: usize, batch: usize, json: bool) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let db = dir.path().join("bench.wvbi.sqlite");
    let src = bench_campaign(jobs)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let exe = std::env::current_exe()?;
    rt.block_on(async move {
        let t_setup = Instant::now();
        let campaign = service::validate(&src)?;
        let store = Arc::new(SqliteStore::open_coordinator(&db).await?);
        let loaded = service::prepare(&*store, &src, &campaign, false)
            .await?
            .loaded;
        let total = loaded.jobs.len() as u64;
        let token = random_token();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let running = CoordinatorBuilder::new(store.clone(), loaded, service::policy_of(&campaign))
            .token(token.clone())
            // The no-op workers' results carry their own solver version, never this build's.
            .solver_version(wvbi_worker::Mode::BenchNoOp.solver_version())
            .start(listener)
            .await?;
        let setup_s = t_setup.elapsed().as_secs_f64();
        let url = format!("http://{}", running.addr);
        let cpu0 = cpu_seconds();
        let t0 = Instant::now();
        let mut children = Vec::new();
        for _ in 0..workers.max(1) {
            children.push(
                tokio::process::Command::new(&exe)
                    .args(["bench-worker", "--coordinator", &url, "--token", &token])
                    .args(["--batch", &batch.to_string()])
                    .stdout(std::process::Stdio::null())
                    .kill_on_drop(true)
                    .spawn()
                    .context("cannot start a bench worker")?,
            );
        }
        let mut finished = running.shared.finished.subscribe();
        tokio::time::timeout(Duration::from_secs(600), finished.wait_for(|v| *v))
            .await
            .context("the benchmark did not finish within 600 s")??;
        // Everything queued before this point is committed once this returns.
        store.sync().await?;
        let wall = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        for mut c in children {
            let _ = tokio::time::timeout(Duration::from_secs(10), c.wait()).await;
        }
        running.stop().await?;
        let stored = store.state_counts().await?.done as u64;
        store.close().await;
        if stored != total {
            bail!("{stored} results stored for {total} jobs");
        }
        let out = serde_json::json!({
            "jobs": total,
            "workers": workers,
            "lease_batch": batch,
            "jobs_per_s": total as f64 / wall,
            "wall_s": wall,
            "coordinator_cpu_us_per_job": cpu * 1e6 / total as f64,
            "coordinator_peak_rss_mb": peak_rss_mb(),
            "setup_s": setup_s,
        });
        if json {
            outln!("{out}");
        } else {
            outln!(
                "bench farm: {total} jobs, {} over loopback gRPC, lease batch {batch}",
                super::progress::count(
                    workers as u64,
                    "no-op worker process",
                    "no-op worker processes"
                )
            );
            outln!(
                "  {:.0} jobs/s end to end (every result committed), {:.2} s",
                total as f64 / wall,
                wall
            );
            outln!(
                "  coordinator CPU {:.1} µs per job; peak RSS {:.1} MiB (setup {:.2} s, not timed)",
                cpu * 1e6 / total as f64,
                peak_rss_mb(),
                setup_s
            );
        }
        Ok(())
    })
}
