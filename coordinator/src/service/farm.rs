//! The campaign state behind the service's lock: the scheduler, the loaded store rows it indexes, and
//! the workers seen in this run; [`Farm::drain`] turns the scheduler's changes into store writes.

use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;

use wvbi_core::seeds::milli;
use wvbi_core::solver::AssessWindow;
use wvbi_proto::v1 as pb;

use super::ready_age::ReadyAge;
use crate::scheduler::{AdaptivePlan, CriticalSpeed, JobKey, JobState, Millis, Policy, Scheduler};
use crate::store::{
    AdaptiveRow, CriticalRow, CriticalValue, Governing, JobUpdate, Loaded, StateKind, WriteSet,
};

/// What the coordinator knows about a worker in this run.
#[derive(Debug, Clone)]
pub struct WorkerInfo {
    pub name: String,
    /// The instance id it presented at registration, if any (the same instance gets the same id).
    pub instance_id: Option<String>,
    /// The credential it registered with: every later call must carry the same.
    pub credential: String,
    /// The solver version it registered with (every result it reports must carry it).
    pub solver_version: String,
    pub last_seen: Millis,
    /// The worker was told the campaign is complete.
    pub told_complete: bool,
}

/// Job id of each (chain, rung) by index, and (chain, rung) of each job id − 1.
type JobTable = (Vec<u32>, Vec<(u32, u16)>);

/// The campaign state behind the lock.
pub struct Farm {
    pub sched: Scheduler,
    /// The store's campaign, less what only the restore needs (its `jobs`, `job_states` and `known`
    /// are emptied once the farm is built: [`Farm::job_keys`] and [`Farm::key`] say what `jobs` said).
    pub loaded: Loaded,
    /// Every job: as many as the store holds.
    n_jobs: usize,
    /// Job id of (chain, rung), `job_ids[chain * speeds + rung]`, and (chain, rung) of a job id − 1;
    /// `None` while every job id is `chain * speeds + rung + 1` (the store numbers the jobs of a campaign
    /// so; only rungs added to a running campaign come out of that order), which saves the two tables'
    /// 12 bytes per job.
    job_table: Option<JobTable>,
    /// The governing mode of each job's assessed η_G, once it has a result: `modes[chain * speeds +
    /// rung]` (the mode of a V_c is that of its first accident).
    modes: Vec<Option<Governing>>,
    /// The adaptive design (`matrix.records = { … }`), for the rows the store keeps.
    adaptive: Option<wvbi_core::config::AdaptiveRecords>,
    /// Wind-record group id of (group angle mdeg, U_3s mm/s).
    pub(super) group_of: HashMap<(i64, i64), u32>,
    pub workers: HashMap<u64, WorkerInfo>,
    pub(super) next_worker: u64,
    pub policy: Policy,
    /// Which reading of a result the ladders follow (the campaign's `solver.assess`).
    pub assess: AssessWindow,
    /// Results accepted in this run.
    pub accepted: u64,
    /// Worker id and credential of each instance id seen, in this run or stored.
    pub instances: HashMap<String, (u64, String)>,
    /// The rules every reported result must pass (`None` only in tests of the scheduler's shell).
    pub rules: Option<wvbi_core::result_rules::ResultRules>,
    /// Since when each ready job is ready, by the job's index (`chain * speeds + rung`):
    /// [`Farm::oldest_ready`].
    ready_age: ReadyAge,
    /// The time the service's calls see: the system clock, unless a simulation set its own
    /// ([`Farm::simulate_clock`]).
    clock: Option<Arc<AtomicI64>>,
}

/// The scheduler state of a job as the store left it (done, failed, leased to its owner, or ready with
/// its attempts).
fn restored_state(
    status: StateKind,
    attempts: u32,
    error: Option<&str>,
    eta: Option<f64>,
    owner: Option<u64>,
) -> JobState {
    match (status, eta) {
        // The scheduler voids it (`Scheduler::restore`).
        (StateKind::Leased, _) => match owner {
            Some(worker) => JobState::Leased {
                worker,
                attempt: attempts,
                deadline: 0,
            },
            None => JobState::Ready {
                attempts: attempts.saturating_sub(1),
            },
        },
        (StateKind::Done, Some(e)) => JobState::Done { eta_g: e },
        (StateKind::Done, None) => JobState::Done { eta_g: 0.0 },
        (StateKind::Failed, _) => JobState::Failed {
            attempts,
            error: error.unwrap_or_default().to_string(),
        },
        _ => JobState::Ready { attempts },
    }
}

impl Farm {
    /// Builds the state from a loaded store; the ladders follow the `assess` reading of the results.
    pub fn new(loaded: Loaded, policy: Policy, assess: AssessWindow) -> Farm {
        Self::with_adaptive(loaded, policy, assess, None)
    }

    /// [`Farm::new`] for a campaign with an adaptive records design (`plan`).
    pub fn with_adaptive(
        mut loaded: Loaded,
        policy: Policy,
        assess: AssessWindow,
        plan: Option<AdaptivePlan>,
    ) -> Farm {
        let mut group_of = HashMap::new();
        let wind_group: Vec<u32> = loaded
            .scenarios
            .iter()
            .map(|s| {
                let k = (s.row.wind_group_mdeg, milli(s.row.u3s));
                let n = group_of.len() as u32;
                *group_of.entry(k).or_insert(n)
            })
            .collect();
        let speeds = loaded.speeds.len() as u16;
        let chains: Vec<(u32, u64)> = loaded
            .chains
            .iter()
            .map(|c| (c.scenario, c.record))
            .collect();
        let n_jobs = chains.len() * speeds as usize;
        let in_order =
            loaded.jobs.len() == n_jobs
                && loaded.jobs.iter().enumerate().all(|(i, &(chain, rung))| {
                    chain as usize * speeds as usize + rung as usize == i
                });
        let job_ids = (!in_order).then(|| {
            let mut job_ids = vec![0u32; n_jobs];
            for (i, &(chain, rung)) in loaded.jobs.iter().enumerate() {
                job_ids[chain as usize * speeds as usize + rung as usize] = i as u32 + 1;
            }
            job_ids
        });
        let mut modes = vec![None; n_jobs];
        // Jobs stored ready whose latest lease ended by expiry: its holder may still take them back.
        let mut expired_holders = Vec::new();
        let known: Vec<(JobKey, JobState)> = loaded
            .known
            .iter()
            .filter_map(|k| {
                let (chain, rung) = *loaded.jobs.get(k.id as usize - 1)?;
                modes[chain as usize * speeds as usize + rung as usize] =
                    k.assessed_governing(assess);
                let eta = k.assessed_eta_g(assess);
                let st = restored_state(
                    k.status,
                    k.attempts,
                    k.last_error.as_deref(),
                    eta,
                    k.lease_owner,
                );
                let key = JobKey { chain, speed: rung };
                if let (StateKind::Ready, Some(o)) = (k.status, k.lease_owner) {
                    expired_holders.push((key, o));
                }
                Some((key, st))
            })
            .collect();
        let adaptive = plan.as_ref().map(|p| p.rule);
        let mut sched =
            Scheduler::restore_adaptive(policy, wind_group, speeds, &chains, known, plan);
        for (k, o) in expired_holders {
            sched.lease_ended(k, o);
        }
        // What only the restore needed (the job table stays only when ids are out of order).
        let keys = std::mem::take(&mut loaded.jobs);
        let job_table = job_ids.map(|ids| (ids, keys));
        loaded.known = Vec::new();
        let next_worker = loaded.max_worker_id + 1;
        let instances = loaded
            .workers
            .iter()
            .map(|w| (w.instance_id.clone(), (w.id, w.credential.clone())))
            .collect();
        let mut farm = Farm {
            sched,
            loaded,
            n_jobs,
            job_table,
            modes,
            adaptive,
            group_of,
            workers: Default::default(),
            next_worker,
            policy,
            assess,
            accepted: 0,
            instances,
            rules: None,
            ready_age: ReadyAge::default(),
            clock: None,
        };
        farm.journal_only_differences();
        farm.loaded.job_states = Vec::new();
        farm.ready_since_start();
        farm
    }

    /// After a restore, keeps in the scheduler's journal only what differs from the store.
    fn journal_only_differences(&mut self) {
        let (jobs, mut chains_changed) = self.sched.drain_changes();
        // A chain the restore left undecided is not in the journal (this scheduler never decided
        // it), though the store may hold a V_c for it: one that a speed added below it voided.
        chains_changed.extend(
            self.loaded
                .critical
                .keys()
                .filter(|c| self.sched.critical_speed(**c).is_none()),
        );
        chains_changed.sort_unstable();
        chains_changed.dedup();
        let keep: HashSet<JobKey> = jobs
            .into_iter()
            .filter(|k| {
                let id = self.job_id(*k) as usize;
                let stored = self.loaded.job_states.get(id.wrapping_sub(1)).copied();
                self.sched.state(*k).as_ref().map(JobState::kind) != stored
            })
            .collect();
        let chains_keep: Vec<u32> = chains_changed
            .into_iter()
            .filter(|c| {
                let now = self.sched.critical_speed(*c);
                let stored = self.loaded.critical.get(c);
                match (now, stored) {
                    (None, None) => false,
                    (Some(_), None) | (None, Some(_)) => true,
                    (Some(CriticalSpeed::Censored), Some((_, censored, _))) => !censored,
                    (Some(cs @ CriticalSpeed::Found(r)), Some((v, censored, mode))) => {
                        let m_s = r.map_or(0.0, |r| self.loaded.speeds[r as usize].1.m_s);
                        // A row stored before the store kept the mode gets it now.
                        *censored
                            || m_s.to_bits() != v.to_bits()
                            || *mode != self.first_accident_mode(*c, cs)
                    }
                }
            })
            .collect();
        // Put the changes the store does not hold back in the journal.
        self.sched
            .journal(keep.into_iter(), chains_keep.into_iter());
    }

    /// Now, as every call of the service sees it (milliseconds since the Unix epoch): the system
    /// clock, or the simulated one.
    pub fn now(&self) -> Millis {
        match &self.clock {
            Some(t) => t.load(Ordering::Relaxed),
            None => crate::store::now_ms(),
        }
    }

    /// Replaces the system clock by `t` (a deterministic simulation of the farm moves it itself;
    /// `coordinator/tests/scheduler_sim/`).
    #[doc(hidden)]
    pub fn simulate_clock(&mut self, t: Arc<AtomicI64>) {
        self.clock = Some(t);
    }

    fn speeds(&self) -> usize {
        self.loaded.speeds.len()
    }

    /// The job id of a scheduler key.
    pub fn job_id(&self, k: JobKey) -> u64 {
        let i = k.chain as usize * self.speeds() + k.speed as usize;
        match &self.job_table {
            Some((ids, _)) => ids[i] as u64,
            None => {
                assert!(i < self.n_jobs, "job {k:?} is not in the campaign");
                i as u64 + 1
            }
        }
    }

    /// The scheduler key of a job id.
    pub fn key(&self, id: u64) -> Option<JobKey> {
        let i = (id as usize).checked_sub(1)?;
        let (chain, speed) = match &self.job_table {
            Some((_, keys)) => *keys.get(i)?,
            None if i < self.n_jobs => {
                let n = self.speeds();
                ((i / n) as u32, (i % n) as u16)
            }
            None => return None,
        };
        Some(JobKey { chain, speed })
    }

    /// (chain, rung) of every job, by job id − 1 (what the store loaded).
    pub fn job_keys(&self) -> impl Iterator<Item = (u32, u16)> + '_ {
        let n = match &self.job_table {
            Some((_, keys)) => keys.len(),
            None => self.n_jobs,
        };
        (1..=n as u64).filter_map(|id| self.key(id).map(|k| (k.chain, k.speed)))
    }

    /// The governing mode of a chain's first accident (none when censored or unknown).
    fn first_accident_mode(&self, chain: u32, c: CriticalSpeed) -> Option<Governing> {
        let rung = match c {
            CriticalSpeed::Found(Some(r)) => r as usize + 1,
            CriticalSpeed::Found(None) => 0,
            CriticalSpeed::Censored => return None,
        };
        self.modes
            .get(chain as usize * self.speeds() + rung)
            .copied()
            .flatten()
    }

    /// Records the governing mode of a job's assessed result (call when it is accepted).
    pub fn set_mode(&mut self, k: JobKey, mode: Option<Governing>) {
        let i = k.chain as usize * self.speeds() + k.speed as usize;
        if let Some(m) = self.modes.get_mut(i) {
            *m = mode;
        }
    }

    /// The stored form of a chain's critical speed.
    fn critical_value(&self, chain: u32, c: CriticalSpeed) -> CriticalValue {
        let sp = &self.loaded.speeds;
        let governing = self.first_accident_mode(chain, c);
        match c {
            CriticalSpeed::Found(Some(r)) => CriticalValue {
                m_s: sp[r as usize].1.m_s,
                kmh: sp[r as usize].1.kmh,
                speed: Some(sp[r as usize].1.value),
                censored: false,
                first_accident_kmh: sp.get(r as usize + 1).map(|s| s.1.kmh),
                governing,
            },
            CriticalSpeed::Found(None) => CriticalValue {
                m_s: 0.0,
                kmh: 0.0,
                speed: Some(0.0),
                censored: false,
                first_accident_kmh: sp.first().map(|s| s.1.kmh),
                governing,
            },
            CriticalSpeed::Censored => {
                let top = sp[sp.len() - 1].1;
                CriticalValue {
                    m_s: top.m_s,
                    kmh: top.kmh,
                    speed: Some(top.value),
                    censored: true,
                    first_accident_kmh: None,
                    governing: None,
                }
            }
        }
    }

    /// The state changes since the last call, as store writes.
    pub fn drain(&mut self, w: &mut WriteSet) {
        let (mut jobs, chains) = self.sched.drain_changes();
        // A job's current state is what is written, so each job once is enough.
        jobs.sort_unstable();
        jobs.dedup();
        w.jobs.reserve(jobs.len());
        let now = self.now();
        for k in jobs {
            let st = self.sched.state(k);
            let ready = matches!(st, Some(JobState::Ready { .. }));
            self.ready_age.track(
                k.chain as usize * self.speeds() + k.speed as usize,
                ready,
                now,
            );
            let kind = st.as_ref().map_or(StateKind::Waiting, JobState::kind);
            let (attempts, owner, deadline_ms, error) = match st {
                // The owner of a ready job is the holder that may take it back after a restart.
                Some(JobState::Ready { attempts }) => {
                    (Some(attempts), self.sched.adoptable(k), None, None)
                }
                Some(JobState::Leased {
                    worker,
                    attempt,
                    deadline,
                }) => (Some(attempt), Some(worker), Some(deadline), None),
                Some(JobState::Failed { attempts, error }) => {
                    (Some(attempts), None, None, Some(error))
                }
                // A waiting job's count is the scheduler's: a lease that a restart voided before
                // its ladder left the job waiting is not an attempt, though the store counted it.
                Some(JobState::Waiting) => (Some(self.sched.waiting_attempts(k)), None, None, None),
                // Done, skipped: the stored attempt count stays.
                _ => (None, None, None, None),
            };
            w.jobs.push(JobUpdate {
                id: self.job_id(k),
                status: kind,
                attempts,
                owner,
                deadline_ms,
                error,
            });
        }
        for chain in chains {
            let value = self
                .sched
                .critical_speed(chain)
                .map(|c| self.critical_value(chain, c));
            w.critical.push(CriticalRow {
                chain_id: chain as u64 + 1,
                value,
            });
        }
        if let Some(rule) = self.adaptive {
            for sc in self.sched.drain_adaptive() {
                if let Some(a) = self.sched.adaptive_status(sc) {
                    w.adaptive.push(AdaptiveRow {
                        scenario_id: self.loaded.scenarios[sc as usize].id,
                        released: a.released,
                        evaluated: a.evaluated,
                        mean_vc_kmh: a.mean_vc_kmh,
                        w95_normalised: a.w95_normalised,
                        need: a.need,
                        target_w95: rule.target_w95,
                        max_records: rule.max,
                        stage: a.stage.as_str().to_string(),
                    });
                }
            }
        }
    }

    /// The protocol message of a leased job.
    pub fn job_message(&self, k: JobKey, attempt: u32) -> pb::Job {
        let ch = self.loaded.chains[k.chain as usize];
        let s = &self.loaded.scenarios[ch.scenario as usize].row;
        let speed = self.loaded.speeds[k.speed as usize].1;
        pb::Job {
            job_id: self.job_id(k),
            attempt,
            scenario: Some(pb::Scenario {
                beta_deg: s.beta_deg,
                lane: s.lane,
                u3s: s.u3s,
                vehicle: s.vehicle.clone(),
            }),
            record: ch.record,
            speed_kmh: speed.kmh,
            speed_m_s: speed.m_s,
            wind_record: Some(pb::WindRecordKey {
                group_angle_mdeg: s.wind_group_mdeg,
                u3s_mm_s: milli(s.u3s),
                record: ch.record,
            }),
            wind_seed: ch.wind_seed,
            road_seed: ch.road_seed,
            track_distance_mm: s.track_mm,
        }
    }

    /// The lane and speed (m/s) of a job, for the result rules.
    pub fn lane_and_speed(&self, k: JobKey) -> (u32, f64) {
        let ch = self.loaded.chains[k.chain as usize];
        let lane = self.loaded.scenarios[ch.scenario as usize].row.lane;
        (lane, self.loaded.speeds[k.speed as usize].1.m_s)
    }

    /// Every job the restored scheduler holds ready is ready since now (the coordinator's start).
    fn ready_since_start(&mut self) {
        let now = self.now();
        let speeds = self.speeds();
        self.ready_age = ReadyAge::new(self.n_jobs);
        for i in 0..self.n_jobs {
            let k = JobKey {
                chain: (i / speeds.max(1)) as u32,
                speed: (i % speeds.max(1)) as u16,
            };
            if matches!(self.sched.state(k), Some(JobState::Ready { .. })) {
                self.ready_age.track(i, true, now);
            }
        }
    }

    /// Since when the job that has been ready longest is ready (`None`: no job is ready).
    pub fn oldest_ready(&mut self) -> Option<Millis> {
        self.ready_age.oldest()
    }

    /// Whether every worker seen within `recent_ms` has been told that the campaign is complete.
    pub fn workers_told(&self, now: Millis, recent_ms: Millis) -> bool {
        self.workers
            .values()
            .all(|w| w.told_complete || now - w.last_seen > recent_ms)
    }
}

#[cfg(test)]
mod tests {
    use wvbi_core::config::CampaignSources;

    use super::*;
    use crate::store::{CampaignStore, Filter, MemoryStore, ResultRow, StoredMax, WriteSet};

    /// The paper's inputs with one scenario, one record, the ladder `from`..40 mph, step 10, and
    /// early stopping.
    fn sources(from: u32, max_attempts: u32) -> CampaignSources {
        let mut src = CampaignSources::embedded_paper();
        let head = src
            .campaign_text
            .split("[matrix]")
            .next()
            .unwrap()
            .to_string();
        src.campaign_text = format!(
            "{head}[matrix]\ncases = [{{ lane = 4, beta_deg = [110] }}]\ngusts_m_s = [28.16]\n\
             vehicles = [\"vehicle1\"]\nspeeds = {{ from = {from}, to = 40, step = 10, unit = \
             \"mph\" }}\nrecords = 1\n\n[policy]\nstop_at_first_accident = true\nlease_s = 1\n\
             max_attempts = {max_attempts}\n"
        );
        src
    }

    /// Applies the campaign and restores a farm from the store, committing what the restore
    /// changed, as a coordinator's start does.
    async fn start(store: &MemoryStore, from: u32, max_attempts: u32) -> Farm {
        let src = sources(from, max_attempts);
        let c = src.build().unwrap();
        store.apply_campaign(&src, &c).await.unwrap();
        let loaded = store.load().await.unwrap();
        let mut farm = Farm::new(loaded, super::super::policy_of(&c), c.spec.solver.assess);
        let mut w = WriteSet::default();
        farm.drain(&mut w);
        store.commit(w).await.unwrap();
        farm
    }

    #[tokio::test]
    async fn a_speed_added_below_a_decided_ladder_clears_its_stored_critical_speed() {
        let store = MemoryStore::new();
        let mut farm = start(&store, 20, 3).await;
        // The lowest speed, 20 mph, fails: V_c = 0 is decided and stored.
        let l = farm.sched.lease(1, 0, 1, &HashSet::new());
        assert_eq!(
            farm.sched.complete(l[0].job, 1.5),
            crate::scheduler::ReportOutcome::Accepted
        );
        let m = Some(StoredMax {
            value: 1.5,
            t_s: 0.0,
            x_m: 0.0,
        });
        let mut w = WriteSet {
            results: vec![ResultRow {
                job_id: farm.job_id(l[0].job),
                attempt: 1,
                eta: [m; 4],
                governing: Some(Governing::Overturning),
                deck_eta: [m; 4],
                deck_governing: Some(Governing::Overturning),
                steps: 1,
                solver_version: "test".into(),
                worker_id: 1,
                wall_time_ms: 0,
                wind_seed: 0,
                road_seed: 0,
            }],
            ..Default::default()
        };
        farm.drain(&mut w);
        store.commit(w).await.unwrap();
        let stored = store.critical_speeds(&Filter::default()).await.unwrap();
        assert_eq!(stored.len(), 1);
        assert_eq!(stored[0].value.speed, Some(0.0));
        // 10 mph is added below: the ladder is undecided until it ran, in the store too (the V_c
        // of the old ladder stayed there, before).
        let farm = start(&store, 10, 3).await;
        let chain = farm.sched.chain(0, 0).unwrap();
        assert_eq!(farm.sched.critical_speed(chain), None);
        assert!(store
            .critical_speeds(&Filter::default())
            .await
            .unwrap()
            .is_empty());
    }

    #[tokio::test]
    async fn the_oldest_ready_job_is_ready_since_its_last_change() {
        let store = MemoryStore::new();
        let before = crate::store::now_ms();
        let mut farm = start(&store, 20, 3).await;
        // The first rung is ready since the start.
        let t0 = farm.oldest_ready().unwrap();
        assert!((before..=crate::store::now_ms()).contains(&t0), "{t0}");
        let clock = Arc::new(AtomicI64::new(t0 + 5_000));
        farm.simulate_clock(clock.clone());
        let l = farm.sched.lease(1, t0 + 5_000, 1, &HashSet::new());
        farm.drain(&mut WriteSet::default());
        assert_eq!(farm.oldest_ready(), None, "leased: nothing is ready");
        // The lease (1 s) expires: ready again from then.
        clock.store(t0 + 7_000, Ordering::Relaxed);
        assert_eq!(farm.sched.expire(t0 + 7_000), 1);
        farm.drain(&mut WriteSet::default());
        assert_eq!(farm.oldest_ready(), Some(t0 + 7_000));
        // A safe result releases the next rung, ready since the result.
        let l2 = farm.sched.lease(2, t0 + 8_000, 1, &HashSet::new());
        assert_eq!(l2[0].job, l[0].job);
        clock.store(t0 + 9_000, Ordering::Relaxed);
        farm.sched.complete(l2[0].job, 0.5);
        farm.drain(&mut WriteSet::default());
        assert_eq!(farm.oldest_ready(), Some(t0 + 9_000));
    }

    #[tokio::test]
    async fn a_voided_lease_that_its_ladder_leaves_waiting_is_no_attempt() {
        // One attempt allowed. 20 mph is leased when the coordinator stops, and the campaign comes
        // back with 10 mph below it: 20 waits for 10, and its voided lease is no attempt, in the
        // store too (which kept the lease's count for the waiting job, before: after one more
        // restart, 20 was leased under attempt 2 of 1).
        let store = MemoryStore::new();
        let mut farm = start(&store, 20, 1).await;
        let l = farm.sched.lease(1, 0, 1, &HashSet::new());
        assert_eq!(l[0].attempt, 1);
        let mut w = WriteSet::default();
        farm.drain(&mut w);
        store.commit(w).await.unwrap();
        let farm = start(&store, 10, 1).await;
        let twenty = JobKey {
            chain: farm.sched.chain(0, 0).unwrap(),
            speed: 1,
        };
        assert_eq!(farm.sched.state(twenty), Some(JobState::Waiting));
        let mut farm = start(&store, 10, 1).await;
        let l = farm.sched.lease(2, 0, 1, &HashSet::new());
        assert_eq!((l[0].job.speed, l[0].attempt), (0, 1));
        farm.sched.complete(l[0].job, 0.5);
        let l = farm.sched.lease(2, 0, 1, &HashSet::new());
        assert_eq!((l[0].job, l[0].attempt), (twenty, 1));
    }
}
