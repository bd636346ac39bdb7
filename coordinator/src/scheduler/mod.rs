//! The campaign scheduler as a synchronous state machine with an explicit `now` (in the manner of
//! HyperQueue's `tako`, see docs/architecture.md): no sockets, no clock, no database, so every rule is
//! unit-tested directly. The coordinator's async shell feeds it requests and persists what it returns.
//!
//! Units of work: a *chain* is one (scenario, record) with its ladder of driving speeds; a *job* is one
//! (chain, speed). Each scenario runs records 0..quota, and a quota can grow while the campaign runs.
//! This file holds the [`Scheduler`] type, its job table and counts; the rules live by concern:
//!
//! - `ladder.rs`: results climb a chain's ladder (release of the next rung, stop at the first accident)
//!   and decide its critical speed V_c, censored or zero.
//! - `lease.rs`: leases, heartbeats, releases, expiry, failures and retries, with the deadline index.
//! - `ready.rs`: the ready index, ordered by (record, scenario, speed).
//! - [`order`], one file per order: which ready jobs a lease takes (the campaign's
//!   `policy.lease_order`; by default early records of every scenario first, with affinity to the
//!   worker's held wind records).
//! - `restore.rs`: rebuilding the state from the store, and the journal of changes to persist.
//! - `state.rs`: jobs, their states and store codes, counts, settings.

mod adaptive;
mod audit;
mod ladder;
mod lease;
pub mod order;
pub mod ready;
mod restore;
mod state;

use std::collections::{BTreeSet, HashMap};

pub use adaptive::{AdaptivePlan, AdaptiveStage, AdaptiveStatus};
pub use ready::{MAX_RECORDS, MAX_SCENARIOS, MAX_SPEEDS};
pub use state::{
    CriticalSpeed, JobKey, JobState, Lease, LeaseOrder, Millis, Policy, ReportOutcome, StateCounts,
    StateKind, UnknownState,
};
use state::{Packed, Slot};

use ready::ReadyIndex;

/// The scheduler state.
pub struct Scheduler {
    policy: Policy,
    speeds: u16,
    /// Per chain: (scenario, record).
    chains: Vec<(u32, u64)>,
    /// Wind record id of each scenario's records: chains of scenarios with the same id share records.
    wind_group: Vec<u32>,
    quota: Vec<u64>,
    /// Job states, dense: `jobs[chain * speeds + speed]`; the holder and deadline of each leased job
    /// are in `leases`, the error of each failed one in `errors`.
    jobs: Vec<Packed>,
    leases: HashMap<JobKey, (u64, Millis)>,
    errors: HashMap<JobKey, String>,
    /// The η_G of done jobs that [`Packed`] cannot hold (NaNs of one pattern; none in practice).
    etas_aside: HashMap<JobKey, f64>,
    /// Ready jobs by (record, scenario, speed).
    ready: ReadyIndex,
    /// Lease deadlines, so that expiry costs O(expired) instead of a scan of every job.
    deadlines: BTreeSet<(Millis, JobKey)>,
    critical: HashMap<u32, CriticalSpeed>,
    chain_of: HashMap<(u32, u64), u32>,
    /// Jobs by state.
    counts: StateCounts,
    changed_jobs: Vec<JobKey>,
    /// The journal holds every job, whatever `changed_jobs` says: a restore touches them all, and
    /// journals them so without a key per change (two per job and more, before).
    changed_all: bool,
    changed_chains: Vec<u32>,
    /// Attempts of waiting jobs that had some ([`Scheduler::restore`] leaves them waiting for their
    /// ladder or the adaptive design): kept until the job is released, so that the store keeps them
    /// too ([`Scheduler::waiting_attempts`]).
    restored_attempts: HashMap<JobKey, u32>,
    /// The error a worker last reported for a job its failure sent back to the queue, so that a job
    /// parked by a later lease expiry still says why its earlier attempts failed. Memory only: a
    /// restart forgets it (the parked job then says only that its lease expired).
    reported_errors: HashMap<JobKey, String>,
    /// The workers whose leases of a job ended without a result (expired, or voided by a restart),
    /// for jobs that have no result yet ([`EndedLeases`]).
    ended: HashMap<JobKey, EndedLeases>,
    /// The adaptive records design, if the campaign has one (`adaptive.rs`).
    adaptive: Option<adaptive::Adaptive>,
    /// Leases that expired since this scheduler was built ([`Scheduler::leases_expired`]).
    expired: u64,
}

/// Who held a job's ended leases: what decides whether a worker may re-adopt the job (a heartbeat) or
/// report it late (a result).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EndedLeases {
    /// Every worker whose lease of the job ended without a result, oldest first.
    pub earlier: Vec<u64>,
    /// The worker whose lease was the job's latest one, when it ended by expiry or by a restart of
    /// the coordinator (not by a release or a failure report): it may take the job back.
    pub adoptable: Option<u64>,
}

impl Scheduler {
    /// A campaign with `wind_group[s]` the wind-record group of scenario s, `quota[s]` its records and
    /// `speeds` rungs per ladder.
    ///
    /// Panics beyond [`MAX_SCENARIOS`] scenarios or [`MAX_SPEEDS`] speeds (the store refuses such
    /// campaigns first).
    pub fn new(policy: Policy, wind_group: Vec<u32>, quota: Vec<u64>, speeds: u16) -> Self {
        Self::with_plan(policy, wind_group, quota, speeds, None)
    }

    /// [`Scheduler::new`] with an adaptive records design: each scenario's records beyond its pilot
    /// are held until the estimates release them (`adaptive.rs`).
    pub fn new_adaptive(
        policy: Policy,
        wind_group: Vec<u32>,
        quota: Vec<u64>,
        speeds: u16,
        plan: AdaptivePlan,
    ) -> Self {
        Self::with_plan(policy, wind_group, quota, speeds, Some(plan))
    }

    fn with_plan(
        policy: Policy,
        wind_group: Vec<u32>,
        quota: Vec<u64>,
        speeds: u16,
        plan: Option<AdaptivePlan>,
    ) -> Self {
        assert!(
            wind_group.len() < MAX_SCENARIOS && (speeds as usize) < MAX_SPEEDS,
            "the scheduler takes fewer than {MAX_SCENARIOS} scenarios and {MAX_SPEEDS} speeds"
        );
        let mut s = Scheduler {
            policy,
            speeds,
            chains: Vec::new(),
            wind_group,
            quota: vec![0; quota.len()],
            jobs: Vec::new(),
            leases: HashMap::new(),
            errors: HashMap::new(),
            etas_aside: HashMap::new(),
            ready: ReadyIndex::default(),
            deadlines: BTreeSet::new(),
            critical: HashMap::new(),
            chain_of: HashMap::new(),
            counts: StateCounts::default(),
            changed_jobs: Vec::new(),
            changed_all: false,
            changed_chains: Vec::new(),
            restored_attempts: HashMap::new(),
            reported_errors: HashMap::new(),
            ended: HashMap::new(),
            adaptive: plan.map(|p| adaptive::Adaptive::new(p, quota.len())),
            expired: 0,
        };
        for (sc, q) in quota.into_iter().enumerate() {
            s.grow_quota(sc as u32, q);
        }
        s
    }

    /// Raises scenario `sc`'s record quota to `records` (never lowers it); new chains are released.
    pub fn grow_quota(&mut self, sc: u32, records: u64) {
        let old = self.quota[sc as usize];
        let records = records.min(MAX_RECORDS);
        for r in old..records {
            let chain = self.chains.len() as u32;
            self.chains.push((sc, r));
            self.chain_of.insert((sc, r), chain);
            let held = self.is_held(sc, r);
            if held {
                if let Some(a) = self.adaptive.as_mut() {
                    a.held_chains += 1;
                }
            }
            for sp in 0..self.speeds {
                let released = !held && (sp == 0 || !self.policy.stop_at_first_accident);
                let st = if released {
                    JobState::Ready { attempts: 0 }
                } else {
                    JobState::Waiting
                };
                if released {
                    self.push_ready(JobKey { chain, speed: sp });
                }
                self.set(JobKey { chain, speed: sp }, st);
            }
        }
        self.quota[sc as usize] = self.quota[sc as usize].max(records);
    }

    /// The chain of (scenario, record).
    pub fn chain(&self, scenario: u32, record: u64) -> Option<u32> {
        self.chain_of.get(&(scenario, record)).copied()
    }

    /// (scenario, record) of a chain.
    pub fn chain_info(&self, chain: u32) -> (u32, u64) {
        self.chains[chain as usize]
    }

    pub fn state(&self, job: JobKey) -> Option<JobState> {
        self.job(job)
    }

    /// The wind record (group, record) of a chain.
    pub fn wind_record(&self, chain: u32) -> (u32, u64) {
        let (sc, r) = self.chains[chain as usize];
        (self.wind_group[sc as usize], r)
    }

    fn index(&self, k: JobKey) -> usize {
        k.chain as usize * self.speeds as usize + k.speed as usize
    }

    /// A job's slot in the table.
    fn slot(&self, k: JobKey) -> Option<Slot> {
        if k.speed >= self.speeds {
            return None;
        }
        let p = *self.jobs.get(self.index(k))?;
        Some(p.unpack().unwrap_or_else(|| Slot::Done {
            eta_g: self.etas_aside.get(&k).copied().unwrap_or_default(),
        }))
    }

    /// A job's state, from its slot and the tables beside it.
    fn job(&self, k: JobKey) -> Option<JobState> {
        Some(match self.slot(k)? {
            Slot::Waiting => JobState::Waiting,
            Slot::Ready { attempts } => JobState::Ready { attempts },
            Slot::Leased { attempt } => {
                let (worker, deadline) = self.leases.get(&k).copied().unwrap_or_default();
                JobState::Leased {
                    worker,
                    attempt,
                    deadline,
                }
            }
            Slot::Done { eta_g } => JobState::Done { eta_g },
            Slot::Skipped => JobState::Skipped,
            Slot::Failed { attempts } => JobState::Failed {
                attempts,
                error: self.errors.get(&k).cloned().unwrap_or_default(),
            },
        })
    }

    /// Sets a job's state, keeping the counts and journalling the change.
    fn set(&mut self, job: JobKey, st: JobState) {
        let i = self.index(job);
        if i >= self.jobs.len() {
            self.counts.waiting += i + 1 - self.jobs.len();
            self.jobs.resize(i + 1, Packed::WAITING);
        }
        *self.counts.get_mut(st.kind()) += 1;
        let slot = match st {
            JobState::Waiting => Slot::Waiting,
            JobState::Ready { attempts } => Slot::Ready { attempts },
            JobState::Leased {
                worker,
                attempt,
                deadline,
            } => {
                self.leases.insert(job, (worker, deadline));
                Slot::Leased { attempt }
            }
            JobState::Done { eta_g } => Slot::Done { eta_g },
            JobState::Skipped => Slot::Skipped,
            JobState::Failed { attempts, error } => {
                self.errors.insert(job, error);
                Slot::Failed { attempts }
            }
        };
        let packed = Packed::pack(slot).unwrap_or_else(|| {
            if let Slot::Done { eta_g } = slot {
                self.etas_aside.insert(job, eta_g);
            }
            Packed::DONE_ASIDE
        });
        let old = std::mem::replace(&mut self.jobs[i], packed);
        let (was, is) = (old.kind(), slot.kind());
        *self.counts.get_mut(was) -= 1;
        if was == StateKind::Leased && is != StateKind::Leased {
            self.leases.remove(&job);
        }
        if was == StateKind::Failed && is != StateKind::Failed {
            self.errors.remove(&job);
        }
        if old == Packed::DONE_ASIDE && packed != Packed::DONE_ASIDE {
            self.etas_aside.remove(&job);
        }
        if !self.changed_all {
            self.changed_jobs.push(job);
        }
    }

    /// The attempts of a waiting job: those it had when a restore left it waiting (0 for most).
    pub fn waiting_attempts(&self, job: JobKey) -> u32 {
        self.restored_attempts.get(&job).copied().unwrap_or(0)
    }

    /// V_c of a chain once its ladder has decided it.
    pub fn critical_speed(&self, chain: u32) -> Option<CriticalSpeed> {
        self.critical.get(&chain).copied()
    }

    /// Jobs by state.
    pub fn counts(&self) -> StateCounts {
        self.counts
    }

    /// Leases that expired since this scheduler was built (not those a restore voided).
    pub fn leases_expired(&self) -> u64 {
        self.expired
    }

    /// Whether nothing is left that can run: no job is ready or leased. The jobs still waiting are
    /// then those an adaptive design holds back and, with `stop_at_first_accident`, the rungs above
    /// a rung parked as failed, which run only after `wvbi retry --failed` (as without early
    /// stopping, where a parked job is all that is left of its ladder).
    pub fn finished(&self) -> bool {
        self.counts.ready + self.counts.leased == 0
    }
}

/// What the tests of every part share.
#[cfg(test)]
mod testing {
    use std::collections::HashSet;

    use super::{LeaseOrder, Policy};

    pub fn policy(stop: bool) -> Policy {
        Policy {
            stop_at_first_accident: stop,
            lease_ms: 1000,
            max_attempts: 3,
            lease_order: LeaseOrder::default(),
        }
    }

    pub fn none() -> HashSet<(u32, u64)> {
        HashSet::new()
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{none, policy};
    use super::*;

    #[test]
    fn quotas_grow_while_running() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 2);
        let l = s.lease(1, 0, 5, &none());
        assert_eq!(l.len(), 1);
        s.grow_quota(0, 3);
        s.grow_quota(0, 2); // never lowers
        assert_eq!(s.counts().ready, 2, "records 1 and 2 released");
        assert!(s.chain(0, 2).is_some() && s.chain(0, 3).is_none());
    }

    #[test]
    fn an_eta_the_table_cannot_pack_is_kept_aside_bit_for_bit() {
        let mut s = Scheduler::new(policy(false), vec![0], vec![1], 2);
        let l = s.lease(1, 0, 2, &none());
        let odd = f64::from_bits(0xFFFF_0000_0000_0007);
        s.complete(l[0].job, odd);
        s.complete(l[1].job, 0.5);
        match s.state(l[0].job) {
            Some(JobState::Done { eta_g }) => assert_eq!(eta_g.to_bits(), odd.to_bits()),
            other => panic!("{other:?}"),
        }
        assert_eq!(s.state(l[1].job), Some(JobState::Done { eta_g: 0.5 }));
        assert_eq!((s.counts().done, s.etas_aside.len()), (2, 1));
        assert_eq!(s.audit(), Ok(()));
        // Run again: the η_G kept aside goes.
        s.supersede(&[l[0].job]);
        assert_eq!(s.state(l[0].job), Some(JobState::Ready { attempts: 0 }));
        assert!(s.etas_aside.is_empty());
    }

    #[test]
    fn a_parked_rung_does_not_keep_the_campaign_from_finishing() {
        // With early stopping, the rungs above a parked rung wait for `wvbi retry --failed`: once
        // nothing else can run, the campaign is finished (it was never, before: `wvbi run` waited
        // for ever).
        let mut s = Scheduler::new(policy(true), vec![0], vec![2], 3);
        let l = s.lease(1, 0, 2, &none());
        assert_eq!(l.len(), 2);
        s.fail(l[0].job, 1, 1, "diverged".into(), false);
        assert!(!s.finished(), "record 1 still runs");
        s.complete(l[1].job, 1.5);
        assert_eq!((s.counts().waiting, s.counts().failed), (2, 1));
        assert!(s.finished());
        assert_eq!(s.audit(), Ok(()));
        // A retry puts the parked rung back: not finished until its ladder is.
        assert_eq!(s.retry_failed(), 1);
        assert!(!s.finished());
        let l = s.lease(1, 0, 2, &none());
        s.complete(l[0].job, 1.2);
        assert!(s.finished());
        assert_eq!(s.counts().skipped, 4, "rungs 1 and 2 of both records");
    }
}
