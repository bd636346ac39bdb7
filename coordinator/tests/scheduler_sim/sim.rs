//! The simulated farm: a store, a coordinator on it, workers, the clock, the model.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wvbi_coordinator::service::{self, Service, Shared};
use wvbi_coordinator::store::{Applied, MemoryStore};
use wvbi_proto::v1 as pb;

use crate::campaign::{rules, true_eta, variant, Built, Shape, Variant};
use crate::model::Model;
use crate::{err, T0};

/// A job of the campaign as the simulation sees it.
#[derive(Debug, Clone, Copy)]
pub struct JobInfo {
    pub chain: u32,
    pub rung: u16,
    pub scenario: u32,
    pub record: u64,
    /// In the ladder's unit.
    pub speed: f64,
    /// η_G of its result.
    pub eta: f64,
}

/// A simulated worker process.
#[derive(Debug, Clone)]
pub struct SimWorker {
    pub instance: String,
    /// The id the coordinator gave its instance.
    pub id: Option<u64>,
    /// Registered with the coordinator that runs now.
    pub registered: bool,
    /// The jobs it believes it runs.
    pub held: BTreeMap<u64, pb::Job>,
    /// Jobs it sent results of.
    pub reported: Vec<pb::Job>,
}

/// What a report of one result must come to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    Accepted,
    Duplicate,
    Refused,
    /// Depends on another result of the same request (a rung released by it).
    Either,
}

/// One seed's farm.
pub struct Sim {
    pub seed: u64,
    pub rng: ChaCha8Rng,
    pub shape: Shape,
    pub variant: Arc<Variant>,
    pub extended: bool,
    pub store: Arc<MemoryStore>,
    pub shared: Arc<Shared>,
    pub clock: Arc<AtomicI64>,
    pub workers: Vec<SimWorker>,
    pub next_instance: u64,
    pub model: Model,
    /// By job id − 1.
    pub jobs: Vec<JobInfo>,
    /// Job ids by chain and rung.
    pub by_chain: Vec<Vec<u64>>,
    /// Released records per scenario at the last check (adaptive designs).
    pub released: Vec<u64>,
    /// Every event, for the failure message.
    pub trace: Vec<String>,
    pub lease_ms: i64,
    /// A `wvbi retry --failed` put parked jobs back after an extension: the next restart may hold
    /// records again that only those jobs kept released (known, left alone: docs/testing.md).
    pub retried_after_extension: bool,
}

impl Sim {
    /// The farm of a seed: its campaign in a new store, a coordinator, workers (with `faults`, 1 to
    /// 3; else one).
    pub async fn new(seed: u64, faults: bool) -> Result<Sim, String> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let shape = Shape::random(&mut rng);
        let variant = variant(shape);
        let store = Arc::new(MemoryStore::new());
        let clock = Arc::new(AtomicI64::new(T0));
        let shared = Self::coordinator(&store, &variant.base, &clock, false).await?;
        let mut sim = Sim {
            seed,
            rng,
            shape,
            variant,
            extended: false,
            store,
            shared,
            clock,
            workers: Vec::new(),
            next_instance: 0,
            model: Model::default(),
            jobs: Vec::new(),
            by_chain: Vec::new(),
            released: Vec::new(),
            trace: Vec::new(),
            lease_ms: 1000,
            retried_after_extension: false,
        };
        sim.index_jobs()?;
        let n = if faults {
            sim.rng.random_range(1..=3)
        } else {
            1
        };
        for _ in 0..n {
            sim.add_worker();
        }
        sim.log(format!("shape {shape:?}, {} jobs", sim.jobs.len()));
        Ok(sim)
    }

    /// Applies `built` to the store and starts a coordinator on it, as `wvbi serve` does.
    pub async fn coordinator(
        store: &Arc<MemoryStore>,
        built: &Built,
        clock: &Arc<AtomicI64>,
        extension: bool,
    ) -> Result<Arc<Shared>, String> {
        let prepared = service::prepare(&**store, &built.src, &built.campaign, false)
            .await
            .map_err(err("prepare"))?;
        match (&prepared.applied, extension) {
            (Applied::Extended(_), true) | (Applied::Created | Applied::Unchanged, false) => {}
            (other, _) => return Err(format!("applying the campaign: {other:?}")),
        }
        let speeds: Vec<f64> = prepared.loaded.speeds.iter().map(|s| s.1.value).collect();
        ensure!(
            speeds == built.ladder,
            "the store's ladder {speeds:?} is not the campaign's {:?}",
            built.ladder
        );
        let cap = built.campaign.spec.policy.max_attempts;
        for k in &prepared.loaded.known {
            ensure!(
                k.attempts <= cap,
                "the store holds job {} with {} attempts (max {cap})",
                k.id,
                k.attempts
            );
        }
        let shared = Shared::restore(
            store.clone(),
            prepared.loaded,
            service::policy_of(&built.campaign),
            &built.campaign,
            Some(rules().clone()),
            wvbi_core::SOLVER_VERSION.to_string(),
        )
        .await
        .map_err(err("restore"))?;
        shared.lock().simulate_clock(clock.clone());
        Ok(shared)
    }

    /// The campaign applied now.
    pub fn built(&self) -> &Built {
        if self.extended {
            &self.variant.extended
        } else {
            &self.variant.base
        }
    }

    /// Records an event (and prints it, with `WVBI_SIM_TRACE`).
    pub fn log(&mut self, line: String) {
        if std::env::var_os("WVBI_SIM_TRACE").is_some() {
            eprintln!("[{}] {line}", self.now() - T0);
        }
        self.trace.push(format!("[{}] {line}", self.now() - T0));
    }

    /// The simulated clock.
    pub fn now(&self) -> i64 {
        self.clock.load(Ordering::Relaxed)
    }

    /// Moves the clock on.
    pub fn advance(&mut self, ms: i64) {
        self.clock.fetch_add(ms, Ordering::Relaxed);
    }

    /// The coordinator's service, as the gRPC server calls it.
    pub fn svc(&self) -> Service {
        Service {
            shared: self.shared.clone(),
        }
    }

    /// The campaign's jobs as the coordinator that runs now loaded them.
    pub fn index_jobs(&mut self) -> Result<(), String> {
        let f = self.shared.lock();
        let l = &f.loaded;
        let mut jobs = Vec::new();
        let mut by_chain = vec![vec![0u64; l.speeds.len()]; l.chains.len()];
        for (i, (chain, rung)) in f.job_keys().enumerate() {
            let c = l.chains[chain as usize];
            let s = &l.scenarios[c.scenario as usize].row;
            let speed = l.speeds[rung as usize].1.value;
            jobs.push(JobInfo {
                chain,
                rung,
                scenario: c.scenario,
                record: c.record,
                speed,
                eta: true_eta(self.seed, s.lane, s.beta_deg, s.u3s, c.record, speed),
            });
            by_chain[chain as usize][rung as usize] = i as u64 + 1;
        }
        // Ids are never reused: the jobs known before keep their meaning.
        for (old, new) in self.jobs.iter().zip(&jobs) {
            ensure!(
                (old.scenario, old.record, old.speed) == (new.scenario, new.record, new.speed),
                "a job id changed meaning: {old:?} → {new:?}"
            );
        }
        let scenarios = l.scenarios.len();
        drop(f);
        self.jobs = jobs;
        self.by_chain = by_chain;
        self.released.resize(scenarios, 0);
        Ok(())
    }

    /// A job by id.
    pub fn info(&self, job: u64) -> Option<JobInfo> {
        self.jobs.get((job as usize).wrapping_sub(1)).copied()
    }

    /// Starts a worker process with a new instance id.
    pub fn add_worker(&mut self) {
        let instance = format!("sim{:016x}{:08x}", self.seed, self.next_instance);
        self.next_instance += 1;
        self.workers.push(SimWorker {
            instance,
            id: None,
            registered: false,
            held: BTreeMap::new(),
            reported: Vec::new(),
        });
    }

    /// A job message for any job (what a forging worker would send).
    pub fn job_message(&self, job: u64) -> Option<pb::Job> {
        let f = self.shared.lock();
        f.key(job).map(|k| f.job_message(k, 1))
    }
}
