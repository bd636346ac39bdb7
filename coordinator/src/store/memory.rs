//! A campaign store in memory: the same rules as the SQLite store (ids from 1 and dense, one result per
//! job, extend-only campaign changes, write sets applied atomically), with nothing on disk. The scheduler
//! and service tests use it, and the shared test suite proves it interchangeable with [`SqliteStore`].
//!
//! [`SqliteStore`]: super::SqliteStore

use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::sync::{Mutex, MutexGuard};

use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_core::seeds::{road_record_seed, wind_record_seed};

use super::*;

#[derive(Debug, Clone)]
struct MemJob {
    chain_id: i64,
    speed_id: i64,
    status: StateKind,
    attempts: u32,
    owner: Option<u64>,
    deadline_ms: Option<i64>,
    error: Option<String>,
}

#[derive(Debug, Clone)]
struct MemSpeed {
    value: f64,
    unit: String,
    m_s: f64,
    kmh: f64,
}

#[derive(Debug, Clone)]
struct MemRequest {
    kind: String,
    argument: Option<String>,
    done: Option<String>,
}

#[derive(Debug, Default)]
struct Tables {
    /// (name, hash, sources), in the order applied.
    specs: Vec<(String, String, CampaignSources)>,
    scenarios: Vec<StoredScenario>,
    speeds: Vec<MemSpeed>,
    chains: Vec<ChainRow>,
    jobs: Vec<MemJob>,
    /// By job id: the result and when it was reported.
    results: BTreeMap<u64, (ResultRow, i64)>,
    critical: BTreeMap<u64, CriticalValue>,
    /// By scenario id: the adaptive design's state.
    adaptive: BTreeMap<i64, AdaptiveRow>,
    /// By id: the worker, when it was last seen, its results.
    workers: BTreeMap<u64, (WorkerRow, i64, u64)>,
    requests: Vec<MemRequest>,
    /// Superseded results, in the order superseded: (result, when reported, request id, credential).
    superseded: Vec<(ResultRow, i64, i64, String)>,
    /// Set when a write set failed: every later commit fails too, as in the SQLite store.
    broken: Option<String>,
    /// Stored bootstrap curves by scenario id.
    statistics: BTreeMap<i64, ScenarioStatistics>,
}

/// A campaign store in memory.
#[derive(Debug, Default)]
pub struct MemoryStore {
    t: Mutex<Tables>,
}

impl MemoryStore {
    pub fn new() -> MemoryStore {
        MemoryStore::default()
    }

    fn lock(&self) -> MutexGuard<'_, Tables> {
        self.t.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Tables {
    fn key(&self, scenario_id: i64) -> ScenarioKey {
        ScenarioKey::new(scenario_id, &self.scenarios[(scenario_id - 1) as usize].row)
    }

    /// The chain and speed of a job id, checked.
    fn job(&self, id: u64) -> Result<(&MemJob, &ChainRow, &MemSpeed), StoreError> {
        let j = self
            .jobs
            .get((id as usize).wrapping_sub(1))
            .ok_or(StoreError::NoSuchJob {
                id,
                jobs: self.jobs.len() as u64,
            })?;
        Ok((
            j,
            &self.chains[(j.chain_id - 1) as usize],
            &self.speeds[(j.speed_id - 1) as usize],
        ))
    }

    /// Checks a write set against the tables without changing them, so that a bad one changes nothing.
    fn check(&self, w: &WriteSet) -> Result<(), StoreError> {
        let jobs = self.jobs.len() as u64;
        for u in &w.jobs {
            if u.id == 0 || u.id > jobs {
                return Err(StoreError::Corrupt(format!(
                    "update of unknown job {}",
                    u.id
                )));
            }
        }
        for r in &w.results {
            if r.job_id == 0 || r.job_id > jobs {
                return Err(StoreError::Corrupt(format!(
                    "result of unknown job {}",
                    r.job_id
                )));
            }
        }
        for a in &w.adaptive {
            if a.scenario_id < 1 || a.scenario_id > self.scenarios.len() as i64 {
                return Err(StoreError::Corrupt(format!(
                    "adaptive state of unknown scenario {}",
                    a.scenario_id
                )));
            }
        }
        for c in &w.critical {
            if c.chain_id == 0 || c.chain_id > self.chains.len() as u64 {
                return Err(StoreError::Corrupt(format!(
                    "V_c of unknown chain {}",
                    c.chain_id
                )));
            }
        }
        let mut ids = HashSet::new();
        for wr in &w.workers {
            // A stored worker's id again is that worker registering again (its row is updated).
            if !ids.insert(wr.id) {
                return Err(StoreError::Corrupt(format!(
                    "worker {} registered twice",
                    wr.id
                )));
            }
        }
        Ok(())
    }

    fn apply(&mut self, w: &WriteSet, now: i64) {
        for wr in &w.workers {
            let (registered, results) = self
                .workers
                .get(&wr.id)
                .map_or((now, 0), |(_, at, n)| (*at, *n));
            self.workers
                .insert(wr.id, (wr.clone(), registered, results));
        }
        for x in &w.superseded {
            if let Some((r, at)) = self.results.remove(&x.job_id) {
                self.superseded
                    .push((r, at, x.request_id, x.credential.clone()));
            }
        }
        for u in &w.jobs {
            let j = &mut self.jobs[(u.id - 1) as usize];
            j.status = u.status;
            if let Some(a) = u.attempts {
                j.attempts = a;
            }
            j.owner = u.owner;
            j.deadline_ms = u.deadline_ms;
            if let Some(e) = &u.error {
                j.error = Some(e.clone());
            }
        }
        for r in &w.results {
            // One result per job: the first one stays.
            self.results.entry(r.job_id).or_insert((r.clone(), now));
        }
        for c in &w.critical {
            match c.value {
                Some(v) => {
                    self.critical.insert(c.chain_id, v);
                }
                None => {
                    self.critical.remove(&c.chain_id);
                }
            }
        }
        for a in &w.adaptive {
            self.adaptive.insert(a.scenario_id, a.clone());
        }
        for s in &w.seen {
            if let Some(wr) = self.workers.get_mut(&s.id) {
                wr.1 = s.at_ms;
                wr.2 += s.results;
            }
        }
        for (id, outcome) in &w.requests_done {
            if let Some(r) = self.requests.get_mut((*id as usize).wrapping_sub(1)) {
                r.done = Some(outcome.clone());
            }
        }
    }

    /// Jobs whose result was sent by a worker registered with `credential`, by id.
    fn results_under(&self, credential: &str) -> Vec<u64> {
        self.results
            .iter()
            .filter(|(_, (r, _))| {
                self.workers
                    .get(&r.worker_id)
                    .is_some_and(|w| w.0.credential == credential)
            })
            .map(|(id, _)| *id)
            .collect()
    }

    fn add_campaign(&mut self, src: &CampaignSources, campaign: &Campaign, ex: &Expanded) {
        let hash = src.content_hash();
        if !self.specs.iter().any(|s| s.1 == hash) {
            self.specs
                .push((campaign.spec.name.clone(), hash, src.clone()));
        }
        for s in &ex.scenarios {
            let same = |x: &StoredScenario| {
                x.row.lane == s.lane
                    && x.row.beta_deg == s.beta_deg
                    && x.row.u3s == s.u3s
                    && x.row.vehicle == s.vehicle
            };
            match self.scenarios.iter_mut().find(|x| same(x)) {
                Some(x) => x.records = x.records.max(ex.records),
                None => {
                    let id = self.scenarios.len() as i64 + 1;
                    self.scenarios.push(StoredScenario {
                        id,
                        row: s.clone(),
                        records: ex.records,
                    });
                }
            }
        }
        for sp in &ex.speeds {
            if !self
                .speeds
                .iter()
                .any(|x| x.unit == ex.unit && x.value == sp.value)
            {
                self.speeds.push(MemSpeed {
                    value: sp.value,
                    unit: ex.unit.to_string(),
                    m_s: sp.m_s,
                    kmh: sp.kmh,
                });
            }
        }
        let existing: HashSet<(u32, u64)> =
            self.chains.iter().map(|c| (c.scenario, c.record)).collect();
        let seed = campaign.spec.seed;
        for (i, s) in self.scenarios.iter().enumerate() {
            for r in 0..ex.records {
                if !existing.contains(&(i as u32, r)) {
                    self.chains.push(ChainRow {
                        scenario: i as u32,
                        record: r,
                        wind_seed: wind_record_seed(
                            seed,
                            s.row.wind_group_mdeg as f64 / 1000.0,
                            s.row.u3s,
                            r,
                        ),
                        road_seed: road_record_seed(seed, r, s.row.track_mm as f64 / 1000.0),
                    });
                }
            }
        }
        let min = self
            .speeds
            .iter()
            .map(|s| s.value)
            .fold(f64::INFINITY, f64::min);
        let all_ready = !campaign.spec.policy.stop_at_first_accident;
        let have: HashSet<(i64, i64)> =
            self.jobs.iter().map(|j| (j.chain_id, j.speed_id)).collect();
        for c in 1..=self.chains.len() as i64 {
            for (k, sp) in self.speeds.iter().enumerate() {
                let s = k as i64 + 1;
                if !have.contains(&(c, s)) {
                    self.jobs.push(MemJob {
                        chain_id: c,
                        speed_id: s,
                        status: if all_ready || sp.value == min {
                            StateKind::Ready
                        } else {
                            StateKind::Waiting
                        },
                        attempts: 0,
                        owner: None,
                        deadline_ms: None,
                        error: None,
                    });
                }
            }
        }
    }

    fn speeds_sorted(&self) -> Vec<(i64, SpeedRow)> {
        let mut v: Vec<(i64, SpeedRow)> = self
            .speeds
            .iter()
            .enumerate()
            .map(|(i, s)| {
                (
                    i as i64 + 1,
                    SpeedRow {
                        value: s.value,
                        m_s: s.m_s,
                        kmh: s.kmh,
                    },
                )
            })
            .collect();
        v.sort_by(|a, b| a.1.value.total_cmp(&b.1.value));
        v
    }

    fn load(&self) -> Result<Loaded, StoreError> {
        let Some((_, hash, sources)) = self.specs.last() else {
            return Err(StoreError::NoCampaign);
        };
        let speeds = self.speeds_sorted();
        let mut rung = vec![0u16; speeds.len()];
        for (i, (id, _)) in speeds.iter().enumerate() {
            rung[(*id - 1) as usize] = i as u16;
        }
        let known = self
            .jobs
            .iter()
            .enumerate()
            .filter(|(_, j)| {
                j.attempts > 0
                    || j.owner.is_some()
                    || matches!(j.status, StateKind::Done | StateKind::Failed)
            })
            .map(|(i, j)| {
                let id = i as u64 + 1;
                KnownJob {
                    id,
                    status: j.status,
                    attempts: j.attempts,
                    last_error: j.error.clone(),
                    eta_g: self
                        .results
                        .get(&id)
                        .and_then(|r| r.0.eta[3].map(|m| m.value)),
                    deck_eta_g: self
                        .results
                        .get(&id)
                        .and_then(|r| r.0.deck_eta[3].map(|m| m.value)),
                    governing: self.results.get(&id).and_then(|r| r.0.governing),
                    deck_governing: self.results.get(&id).and_then(|r| r.0.deck_governing),
                    lease_owner: j.owner,
                }
            })
            .collect();
        Ok(Loaded {
            sources: sources.clone(),
            hash: hash.clone(),
            scenarios: self.scenarios.clone(),
            chains: self.chains.clone(),
            unit: speeds
                .first()
                .map(|s| self.speeds[(s.0 - 1) as usize].unit.clone())
                .unwrap_or_default(),
            jobs: self
                .jobs
                .iter()
                .map(|j| ((j.chain_id - 1) as u32, rung[(j.speed_id - 1) as usize]))
                .collect(),
            job_states: self.jobs.iter().map(|j| j.status).collect(),
            critical: self
                .critical
                .iter()
                .map(|(c, v)| ((*c - 1) as u32, (v.m_s, v.censored, v.governing)))
                .collect(),
            known,
            max_worker_id: self.workers.keys().next_back().copied().unwrap_or(0),
            workers: self
                .workers
                .iter()
                .filter_map(|(id, (r, _, _))| {
                    Some(super::KnownWorker {
                        id: *id,
                        instance_id: r.instance_id.clone()?,
                        credential: r.credential.clone(),
                    })
                })
                .collect(),
            speeds,
        })
    }

    fn counts(&self) -> StateCounts {
        let mut c = StateCounts::default();
        for j in &self.jobs {
            c.add(j.status, 1);
        }
        c
    }

    fn status(&self, now: i64) -> Result<Status, StoreError> {
        let (campaign, hash, _) = self.specs.last().ok_or(StoreError::NoCampaign)?;
        let recent = self
            .results
            .values()
            .filter(|(_, at)| *at >= now - 60_000)
            .count();
        let mut scenarios: Vec<ScenarioStatus> = self
            .scenarios
            .iter()
            .map(|s| ScenarioStatus {
                id: s.id,
                beta_deg: s.row.beta_deg,
                lane: s.row.lane,
                u3s_m_s: s.row.u3s,
                vehicle: s.row.vehicle.clone(),
                records: s.records,
                records_decided: 0,
                jobs_done: 0,
                jobs_open: 0,
                jobs_failed: 0,
                adaptive: self.adaptive.get(&s.id).cloned(),
                jobs_held: self.adaptive.get(&s.id).map_or(0, |a| {
                    s.records.saturating_sub(a.released) * self.speeds.len() as u64
                }),
            })
            .collect();
        for c in self.critical.keys() {
            scenarios[self.chains[(*c - 1) as usize].scenario as usize].records_decided += 1;
        }
        for j in &self.jobs {
            let s = &mut scenarios[self.chains[(j.chain_id - 1) as usize].scenario as usize];
            match j.status {
                StateKind::Done => s.jobs_done += 1,
                StateKind::Failed => s.jobs_failed += 1,
                StateKind::Waiting | StateKind::Ready | StateKind::Leased => s.jobs_open += 1,
                StateKind::Skipped => {}
            }
        }
        let workers = self
            .workers
            .values()
            .map(|(w, seen, results)| WorkerStatus {
                id: w.id,
                name: w.name.clone(),
                hostname: w.hostname.clone(),
                threads: w.threads,
                solver_version: w.solver_version.clone(),
                credential: w.credential.clone(),
                last_seen_s_ago: (now - seen) as f64 / 1000.0,
                results: *results,
            })
            .collect();
        let mut status = Status::new(
            campaign.clone(),
            hash.clone(),
            self.counts(),
            recent as f64 / 60.0,
            scenarios,
            workers,
            self.solver_versions(),
        );
        status.superseded_results = self.superseded.len() as u64;
        Ok(status)
    }

    fn solver_versions(&self) -> Vec<VersionCount> {
        let mut n: BTreeMap<&str, u64> = BTreeMap::new();
        for (r, _) in self.results.values() {
            *n.entry(r.solver_version.as_str()).or_default() += 1;
        }
        n.into_iter()
            .map(|(v, results)| VersionCount {
                solver_version: v.to_string(),
                results,
            })
            .collect()
    }
}

#[async_trait::async_trait]
impl CampaignStore for MemoryStore {
    async fn apply_campaign(
        &self,
        src: &CampaignSources,
        campaign: &Campaign,
    ) -> Result<Applied, StoreError> {
        let hash = src.content_hash();
        let ex = expand(campaign)?;
        let mut t = self.lock();
        let outcome = match t.specs.last() {
            Some((_, h, _)) if *h == hash => return Ok(Applied::Unchanged),
            Some((_, _, old)) => Applied::Extended(compare(old, src)?),
            None => Applied::Created,
        };
        t.add_campaign(src, campaign, &ex);
        Ok(outcome)
    }

    async fn latest_spec(&self) -> Result<Option<(String, CampaignSources)>, StoreError> {
        Ok(self
            .lock()
            .specs
            .last()
            .map(|(_, h, s)| (h.clone(), s.clone())))
    }

    async fn load(&self) -> Result<Loaded, StoreError> {
        self.lock().load()
    }

    fn commit_queued(&self, w: WriteSet) -> CommitFuture {
        let mut t = self.lock();
        let res = match &t.broken {
            Some(e) => Err(StoreError::WriterStopped(e.clone())),
            None => match t.check(&w) {
                Ok(()) => {
                    t.apply(&w, now_ms());
                    Ok(())
                }
                Err(e) => {
                    let msg = e.to_string();
                    t.broken = Some(msg.clone());
                    Err(StoreError::WriterStopped(msg))
                }
            },
        };
        Box::pin(async move { res })
    }

    async fn sync(&self) -> Result<(), StoreError> {
        match &self.lock().broken {
            Some(e) => Err(StoreError::WriterStopped(e.clone())),
            None => Ok(()),
        }
    }

    async fn open_requests(&self) -> Result<Vec<StoreRequest>, StoreError> {
        Ok(self
            .lock()
            .requests
            .iter()
            .enumerate()
            .filter(|(_, r)| r.done.is_none())
            .map(|(i, r)| StoreRequest {
                id: i as i64 + 1,
                kind: RequestKind::parse(&r.kind, r.argument.as_deref()),
            })
            .collect())
    }

    async fn request_supersede(
        &self,
        credential: &str,
    ) -> Result<Option<SupersedeRequest>, StoreError> {
        let mut t = self.lock();
        let results = t.results_under(credential).len() as u64;
        if results == 0 {
            return Ok(None);
        }
        let kind = RequestKind::SupersedeCredential(credential.to_string());
        t.requests.push(MemRequest {
            kind: kind.as_str().to_string(),
            argument: Some(credential.to_string()),
            done: None,
        });
        Ok(Some(SupersedeRequest {
            id: t.requests.len() as i64,
            results,
        }))
    }

    async fn results_under_credential(&self, credential: &str) -> Result<Vec<u64>, StoreError> {
        Ok(self.lock().results_under(credential))
    }

    async fn request_retry_failed(&self) -> Result<Option<RetryRequest>, StoreError> {
        let mut t = self.lock();
        let failed = t.counts().failed as u64;
        if failed == 0 {
            return Ok(None);
        }
        t.requests.push(MemRequest {
            kind: RequestKind::RetryFailed.as_str().to_string(),
            argument: None,
            done: None,
        });
        Ok(Some(RetryRequest {
            id: t.requests.len() as i64,
            failed,
        }))
    }

    async fn request_outcome(&self, id: i64) -> Result<Option<String>, StoreError> {
        Ok(self
            .lock()
            .requests
            .get((id as usize).wrapping_sub(1))
            .and_then(|r| r.done.clone()))
    }

    async fn state_counts(&self) -> Result<StateCounts, StoreError> {
        Ok(self.lock().counts())
    }

    async fn status(&self, now: i64) -> Result<Status, StoreError> {
        self.lock().status(now)
    }

    async fn decided(&self) -> Result<Decided, StoreError> {
        let t = self.lock();
        Ok(Decided {
            chains: t.chains.len() as u64,
            decided: t.critical.len() as u64,
        })
    }

    async fn solver_versions(&self) -> Result<Vec<VersionCount>, StoreError> {
        Ok(self.lock().solver_versions())
    }

    async fn results(&self, f: &Filter) -> Result<Vec<ResultRecord>, StoreError> {
        let t = self.lock();
        let mut out = Vec::new();
        for (id, (r, _)) in &t.results {
            let (_, chain, speed) = t.job(*id)?;
            let s = &t.scenarios[chain.scenario as usize];
            let credential = t.workers.get(&r.worker_id).map(|w| w.0.credential.as_str());
            if !f.matches(&s.row, chain.record)
                || !f.matches_version(&r.solver_version)
                || !f.matches_credential(credential)
            {
                continue;
            }
            out.push(ResultRecord {
                job_id: *id,
                scenario: t.key(s.id),
                record: chain.record,
                speed: speed.value,
                speed_unit: speed.unit.clone(),
                speed_kmh: speed.kmh,
                result: r.clone(),
            });
        }
        out.sort_by(|a, b| {
            (a.scenario.scenario_id, a.record)
                .cmp(&(b.scenario.scenario_id, b.record))
                .then(a.speed.total_cmp(&b.speed))
        });
        Ok(out)
    }

    async fn critical_speeds(&self, f: &Filter) -> Result<Vec<CriticalRecord>, StoreError> {
        let t = self.lock();
        // With a solver version: the chains with a result of another version are left out.
        let mut mixed = HashSet::new();
        for (id, (r, _)) in &t.results {
            if !f.matches_version(&r.solver_version) {
                mixed.insert(t.job(*id)?.0.chain_id as u64);
            }
        }
        let mut out: Vec<CriticalRecord> = t
            .critical
            .iter()
            .filter(|(c, _)| !mixed.contains(*c))
            .filter_map(|(c, v)| {
                let chain = &t.chains[(*c - 1) as usize];
                let s = &t.scenarios[chain.scenario as usize];
                f.matches(&s.row, chain.record).then(|| CriticalRecord {
                    scenario: t.key(s.id),
                    record: chain.record,
                    value: *v,
                })
            })
            .collect();
        out.sort_by_key(|r| (r.scenario.scenario_id, r.record));
        Ok(out)
    }

    async fn failed(&self) -> Result<Vec<FailedJob>, StoreError> {
        let t = self.lock();
        let mut out = Vec::new();
        for (i, j) in t.jobs.iter().enumerate() {
            if j.status != StateKind::Failed {
                continue;
            }
            let (_, chain, speed) = t.job(i as u64 + 1)?;
            out.push(FailedJob {
                job_id: i as u64 + 1,
                scenario: t.key(chain.scenario as i64 + 1),
                record: chain.record,
                speed: speed.value,
                speed_unit: speed.unit.clone(),
                attempts: j.attempts,
                error: j.error.clone(),
            });
        }
        Ok(out)
    }

    async fn job_for_replay(&self, id: u64) -> Result<ReplayJob, StoreError> {
        let t = self.lock();
        let (_, _, sources) = t.specs.last().ok_or(StoreError::NoCampaign)?;
        let (_, chain, speed) = t.job(id)?;
        Ok(ReplayJob {
            sources: sources.clone(),
            scenario: t.scenarios[chain.scenario as usize].row.clone(),
            record: chain.record,
            speed_m_s: speed.m_s,
            wind_seed: chain.wind_seed,
            road_seed: chain.road_seed,
            stored: t.results.get(&id).map(|r| r.0.eta),
            stored_deck: t.results.get(&id).map(|r| r.0.deck_eta),
        })
    }

    async fn backup(&self, out: &Path) -> Result<(), StoreError> {
        Err(StoreError::Io {
            path: out.to_path_buf(),
            what: "an in-memory store has no file to back up",
            source: std::io::Error::from(std::io::ErrorKind::Unsupported),
        })
    }

    async fn close(&self) {}

    async fn ladder_states(&self, f: &Filter) -> Result<Vec<JobStateRecord>, StoreError> {
        let t = self.lock();
        let mut out = Vec::new();
        for i in 0..t.jobs.len() {
            let id = i as u64 + 1;
            let (j, chain, speed) = t.job(id)?;
            let s = &t.scenarios[chain.scenario as usize];
            if !f.matches(&s.row, chain.record) {
                continue;
            }
            out.push(JobStateRecord {
                job_id: id,
                scenario: t.key(s.id),
                record: chain.record,
                speed: speed.value,
                speed_unit: speed.unit.clone(),
                speed_kmh: speed.kmh,
                state: j.status,
            });
        }
        out.sort_by(|a, b| {
            (a.scenario.scenario_id, a.record)
                .cmp(&(b.scenario.scenario_id, b.record))
                .then(a.speed.total_cmp(&b.speed))
        });
        Ok(out)
    }

    async fn commit_statistics(
        &self,
        put: &[ScenarioStatistics],
        remove: &[i64],
    ) -> Result<(), StoreError> {
        let mut t = self.lock();
        let scenarios = t.scenarios.len() as i64;
        if let Some(s) = put
            .iter()
            .find(|s| s.scenario_id < 1 || s.scenario_id > scenarios)
        {
            return Err(StoreError::Corrupt(format!(
                "statistics of unknown scenario {}",
                s.scenario_id
            )));
        }
        for id in remove {
            t.statistics.remove(id);
        }
        for s in put {
            t.statistics.insert(s.scenario_id, s.clone());
        }
        Ok(())
    }

    async fn statistics(&self, f: &Filter) -> Result<Vec<ScenarioStatistics>, StoreError> {
        let t = self.lock();
        let all_records = Filter {
            record: None,
            ..f.clone()
        };
        Ok(t.statistics
            .values()
            .filter(|s| {
                s.fingerprint.format_version == CURVE_FORMAT
                    && t.scenarios
                        .get((s.scenario_id - 1) as usize)
                        .is_some_and(|x| all_records.matches(&x.row, 0))
            })
            .cloned()
            .collect())
    }
}
