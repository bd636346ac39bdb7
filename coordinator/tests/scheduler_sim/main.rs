//! A deterministic simulation of the campaign farm's scheduling (docs/testing.md, "Deterministic
//! simulation of the scheduler").
//!
//! Each seed builds a small campaign, puts it in an in-memory store and drives the coordinator's own
//! service handlers (`Service`, in process: no sockets, a simulated clock) through a random
//! interleaving of leases, heartbeats, reports (on time, late, duplicated, from the wrong worker,
//! from a worker that never held the job), failures, releases, lease expiry, restarts of the
//! coordinator (the scheduler rebuilt from the store by `Shared::restore`, the path `wvbi serve`
//! takes), campaign extensions, lost workers, workers that register again under the same identity,
//! `wvbi retry --failed` requests and adaptive record growth. After every event it checks the
//! invariants (`Sim::check`); then honest workers must finish the campaign within a bound.
//!
//! `WVBI_SIM_SEED=N` runs seed N alone (`WVBI_SIM_TRACE=1` prints its events), `WVBI_SIM_SEEDS=N`
//! runs seeds 0..N instead of the default count.

// Test code: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::panic::AssertUnwindSafe;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

use rand::Rng;
use wvbi_coordinator::store::CampaignStore;

use crate::campaign::rules;
use crate::sim::Sim;

/// Seeds run by `cargo test` when `WVBI_SIM_SEEDS` does not say.
const DEFAULT_SEEDS: u64 = 5000;
/// The simulated clock's start (ms since the epoch).
const T0: i64 = 1_700_000_000_000;

/// Counts over all seeds, to see what the simulation reached.
#[derive(Default)]
struct Coverage {
    seeds: AtomicU64,
    events: AtomicU64,
    restarts: AtomicU64,
    extensions: AtomicU64,
    late_accepted: AtomicU64,
    adoptions: AtomicU64,
    duplicates: AtomicU64,
    refused: AtomicU64,
    parked: AtomicU64,
    adaptive_growth: AtomicU64,
    honest_steps_max: AtomicU64,
    compared: AtomicU64,
}

/// The counts of this process.
fn coverage() -> &'static Coverage {
    static C: OnceLock<Coverage> = OnceLock::new();
    C.get_or_init(Default::default)
}

/// Adds `n` to a count.
fn bump(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

/// Returns the formatted error unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($fmt:tt)+) => {
        if !$cond {
            return Err(format!($($fmt)+));
        }
    };
}

mod calls;
mod campaign;
mod checks;
mod events;
mod model;
mod reference;
mod sim;

/// A closure that names what failed before its error.
fn err<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> String + '_ {
    move |e| format!("{what}: {e}")
}

/// One seed: the random phase, then honest workers to the end, then (when nothing was parked and the
/// campaign was not extended) the same campaign without faults must end the same way.
async fn run_seed(seed: u64) -> Result<(), (String, Vec<String>)> {
    let mut sim = Sim::new(seed, true).await.map_err(|e| (e, vec![]))?;
    let r = run_phases(&mut sim).await;
    let trace = std::mem::take(&mut sim.trace);
    r.map_err(|e| (e, trace))
}

async fn run_phases(sim: &mut Sim) -> Result<(), String> {
    sim.check().await?;
    let events = sim.rng.random_range(30..=220);
    for _ in 0..events {
        sim.random_event().await?;
        sim.check().await?;
    }
    bump(&coverage().events, events);
    sim.log("honest workers from here".into());
    let steps = sim.honest().await?;
    coverage()
        .honest_steps_max
        .fetch_max(steps as u64, Ordering::Relaxed);
    sim.finished_checks().await?;
    let parked = sim
        .store
        .state_counts()
        .await
        .map_err(err("counts"))?
        .failed;
    if sim.extended || parked > 0 {
        return Ok(());
    }
    // The same campaign with one honest worker and no faults.
    let mut clean = Sim::new(sim.seed, false).await?;
    clean.check().await?;
    clean.honest().await?;
    clean.finished_checks().await?;
    let (a, b) = (sim.outcome().await?, clean.outcome().await?);
    ensure!(
        a == b,
        "faults changed the outcome:\n with faults {a:?}\n without    {b:?}"
    );
    bump(&coverage().compared, 1);
    Ok(())
}

/// Seeds from the environment: `WVBI_SIM_SEED=N` alone, or `0..WVBI_SIM_SEEDS`.
fn seeds() -> Vec<u64> {
    let var = |k: &str| {
        std::env::var(k)
            .ok()
            .map(|v| v.trim().parse::<u64>().unwrap())
    };
    match var("WVBI_SIM_SEED") {
        Some(s) => vec![s],
        None => (0..var("WVBI_SIM_SEEDS").unwrap_or(DEFAULT_SEEDS)).collect(),
    }
}

#[test]
fn the_scheduler_keeps_its_invariants_under_random_interleavings() {
    let seeds = seeds();
    let t0 = Instant::now();
    rules();
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, 2);
    let failures: Mutex<Vec<(u64, String, Vec<String>)>> = Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for t in 0..threads {
            let seeds = &seeds;
            let failures = &failures;
            s.spawn(move || {
                let rt = tokio::runtime::Builder::new_current_thread()
                    .build()
                    .unwrap();
                for &seed in seeds.iter().skip(t).step_by(threads) {
                    if failures.lock().unwrap().len() >= 5 {
                        break;
                    }
                    let r =
                        std::panic::catch_unwind(AssertUnwindSafe(|| rt.block_on(run_seed(seed))));
                    bump(&coverage().seeds, 1);
                    let failed = match r {
                        Ok(Ok(())) => None,
                        Ok(Err((e, trace))) => Some((e, trace)),
                        Err(p) => Some((
                            format!(
                                "panicked: {}",
                                p.downcast_ref::<String>()
                                    .cloned()
                                    .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                                    .unwrap_or_default()
                            ),
                            vec![],
                        )),
                    };
                    if let Some((e, trace)) = failed {
                        failures.lock().unwrap().push((seed, e, trace));
                    }
                }
            });
        }
    });
    let c = coverage();
    let n = |a: &AtomicU64| a.load(Ordering::Relaxed);
    eprintln!(
        "scheduler simulation: {} seeds in {:.1} s; {} random events, {} restarts, {} extensions, \
         {} late results accepted, {} adoptions, {} duplicates, {} refusals, {} jobs parked, {} \
         adaptive growths, {} outcomes compared with a run without faults, at most {} honest steps",
        n(&c.seeds),
        t0.elapsed().as_secs_f64(),
        n(&c.events),
        n(&c.restarts),
        n(&c.extensions),
        n(&c.late_accepted),
        n(&c.adoptions),
        n(&c.duplicates),
        n(&c.refused),
        n(&c.parked),
        n(&c.adaptive_growth),
        n(&c.compared),
        n(&c.honest_steps_max),
    );
    let mut failures = failures.into_inner().unwrap();
    failures.sort_by_key(|f| f.0);
    if let Some((seed, e, trace)) = failures.first() {
        let tail: Vec<&String> = trace.iter().rev().take(40).rev().collect();
        panic!(
            "seed {seed} failed: {e}\n\nlast events:\n{}\n\nfailing seeds: {:?}\nreproduce with:\n  \
             WVBI_SIM_SEED={seed} WVBI_SIM_TRACE=1 cargo test --release -p wvbi-coordinator --test \
             scheduler_sim\n",
            tail.iter()
                .map(|s| format!("  {s}"))
                .collect::<Vec<_>>()
                .join("\n"),
            failures.iter().map(|f| f.0).collect::<Vec<_>>()
        );
    }
}
