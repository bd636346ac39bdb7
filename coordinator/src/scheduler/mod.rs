//! The campaign scheduler as a synchronous state machine with an explicit `now` (STYLE.md: HyperQueue's
//! `tako`): no sockets, no clock, no database, so every rule is unit-tested directly. The coordinator's
//! async shell feeds it requests and persists what it returns.
//!
//! Units of work (DESIGN.md §3): a *chain* is one (scenario, record) with its ladder of driving speeds;
//! a *job* is one (chain, speed). Rules:
//!
//! - **Ladder.** With `stop_at_first_accident` the next speed of a chain is released only after the
//!   previous one came back safe (η_G < 1); the chain ends at its first accident. Otherwise every speed
//!   is released at once.
//! - **Order.** Ready jobs are leased lowest record index first, then scenario, then speed, so that early
//!   records of every scenario complete first and partial results mean something.
//! - **Quotas.** Each scenario runs records 0..quota; a quota can grow while the campaign runs.
//! - **Affinity.** A worker that holds wind records is offered jobs on those records first.
//! - **Leases.** A lease expires at its deadline and the job returns to the queue with its attempt count;
//!   after `max_attempts` attempts it is parked as failed with its last error. A result is stored once:
//!   reports for a finished job are duplicates; a late report from an expired lease is accepted if the
//!   job has no result yet. Nothing regresses a finished job.
//! - **Critical speed (PHYSICS.md §7).** V_c of a chain is the highest safe speed below its first
//!   accident, 0 if the lowest speed already fails, and the top speed flagged *censored* if none fails.

use std::collections::{BTreeSet, HashMap, HashSet};

/// Order key of a ready job: (record, scenario, speed, chain).
type ReadyKey = (u64, u32, u16, u32);

/// Limits of the packed ready index: records < 2^32, scenarios < 2^20, speeds < 2^12 per ladder.
pub const MAX_SCENARIOS: usize = 1 << 20;
pub const MAX_SPEEDS: usize = 1 << 12;
pub const MAX_RECORDS: u64 = 1 << 32;

/// A ready job packed in 64 bits, ordered like (record, scenario, speed): 8 bytes per ready job.
fn pack(record: u64, scenario: u32, speed: u16) -> u64 {
    (record << 32) | ((scenario as u64) << 12) | speed as u64
}

fn unpack(k: u64) -> (u64, u32, u16) {
    (k >> 32, ((k >> 12) & 0xF_FFFF) as u32, (k & 0xFFF) as u16)
}

/// Milliseconds since the Unix epoch (the scheduler never reads a clock).
pub type Millis = i64;

/// A job: index of its chain and of its speed on the ladder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobKey {
    pub chain: u32,
    pub speed: u16,
}

/// Where a job is.
#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    /// Not yet released (its ladder has not reached it).
    Waiting,
    Ready {
        attempts: u32,
    },
    Leased {
        worker: u64,
        attempt: u32,
        deadline: Millis,
    },
    Done {
        eta_g: f64,
    },
    /// The ladder stopped below this speed: it will never run.
    Skipped,
    Failed {
        attempts: u32,
        error: String,
    },
}

/// A chain's critical speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CriticalSpeed {
    /// Highest safe speed (index into the ladder) below the first accident; `None` when the lowest speed
    /// already fails (V_c = 0).
    Found(Option<u16>),
    /// No speed failed: V_c is the top speed, censored.
    Censored,
}

/// Scheduler settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    pub stop_at_first_accident: bool,
    pub lease_ms: Millis,
    pub max_attempts: u32,
}

/// A lease handed to a worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lease {
    pub job: JobKey,
    pub attempt: u32,
    pub deadline: Millis,
}

/// What happened to a report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportOutcome {
    Accepted,
    /// The job already had a result; this one is ignored.
    Duplicate,
    /// The job is not part of the campaign.
    Unknown,
}

/// The scheduler state.
pub struct Scheduler {
    policy: Policy,
    speeds: u16,
    /// Per chain: (scenario, record).
    chains: Vec<(u32, u64)>,
    /// Wind record id of each scenario's records: chains of scenarios with the same id share records.
    wind_group: Vec<u32>,
    quota: Vec<u64>,
    /// Job states, dense: `jobs[chain * speeds + speed]`.
    jobs: Vec<JobState>,
    /// Ready jobs by (record, scenario, speed, chain).
    ready: BTreeSet<u64>,
    /// Lease deadlines, so that expiry costs O(expired) instead of a scan of every job.
    deadlines: BTreeSet<(Millis, JobKey)>,
    critical: HashMap<u32, CriticalSpeed>,
    chain_of: HashMap<(u32, u64), u32>,
    /// Jobs by state, indexed as [`Scheduler::counts`].
    counts: [usize; 6],
    changed_jobs: Vec<JobKey>,
    changed_chains: Vec<u32>,
    /// Attempts of waiting jobs while [`Scheduler::restore`] walks the ladders.
    restored_attempts: HashMap<JobKey, u32>,
}

/// Index of a state in [`Scheduler::counts`] (and in the store's state list).
pub fn state_index(s: &JobState) -> usize {
    match s {
        JobState::Waiting => 0,
        JobState::Ready { .. } => 1,
        JobState::Leased { .. } => 2,
        JobState::Done { .. } => 3,
        JobState::Skipped => 4,
        JobState::Failed { .. } => 5,
    }
}

impl Scheduler {
    /// A campaign with `wind_group[s]` the wind-record group of scenario s, `quota[s]` its records and
    /// `speeds` rungs per ladder.
    ///
    /// Panics beyond [`MAX_SCENARIOS`] scenarios or [`MAX_SPEEDS`] speeds (the store refuses such
    /// campaigns first).
    pub fn new(policy: Policy, wind_group: Vec<u32>, quota: Vec<u64>, speeds: u16) -> Self {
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
            ready: BTreeSet::new(),
            deadlines: BTreeSet::new(),
            critical: HashMap::new(),
            chain_of: HashMap::new(),
            counts: [0; 6],
            changed_jobs: Vec::new(),
            changed_chains: Vec::new(),
            restored_attempts: HashMap::new(),
        };
        for (sc, q) in quota.into_iter().enumerate() {
            s.grow_quota(sc as u32, q);
        }
        s
    }

    /// Rebuilds the state of a campaign from what the store holds: `chains[i]` is (scenario, record) of
    /// chain i, and `known` the jobs that have a result or were parked as failed, with the attempts of
    /// every other job that was ever leased. Everything else starts waiting, and every ladder is walked
    /// again, so that a campaign extended with new speeds or records resumes where it stands: leases
    /// of a previous run are void (their late reports are still accepted), skipped rungs are
    /// re-derived, and V_c is recomputed.
    pub fn restore(
        policy: Policy,
        wind_group: Vec<u32>,
        speeds: u16,
        chains: &[(u32, u64)],
        known: impl IntoIterator<Item = (JobKey, JobState)>,
    ) -> Self {
        let n_sc = wind_group.len();
        let mut s = Scheduler::new(policy, wind_group, vec![0; n_sc], speeds);
        s.jobs.reserve_exact(chains.len() * speeds as usize);
        for (i, &(sc, r)) in chains.iter().enumerate() {
            s.chains.push((sc, r));
            s.chain_of.insert((sc, r), i as u32);
            s.quota[sc as usize] = s.quota[sc as usize].max(r + 1);
            for sp in 0..speeds {
                s.set(
                    JobKey {
                        chain: i as u32,
                        speed: sp,
                    },
                    JobState::Waiting,
                );
            }
        }
        for (k, st) in known {
            if (k.chain as usize) < chains.len() && k.speed < speeds {
                let st = match st {
                    JobState::Done { .. } | JobState::Failed { .. } => st,
                    JobState::Ready { attempts }
                    | JobState::Leased {
                        attempt: attempts, ..
                    } => JobState::Ready { attempts },
                    JobState::Waiting | JobState::Skipped => JobState::Waiting,
                };
                s.set(k, st);
            }
        }
        for chain in 0..chains.len() as u32 {
            let (sc, r) = s.chains[chain as usize];
            for sp in 0..speeds {
                let k = JobKey { chain, speed: sp };
                // Without early stopping every open rung is ready; with it, the walk below releases one.
                let attempts = match s.job(k) {
                    Some(JobState::Ready { attempts }) => Some(*attempts),
                    Some(JobState::Waiting) => Some(0),
                    _ => None,
                };
                if let Some(attempts) = attempts {
                    if !policy.stop_at_first_accident {
                        s.set(k, JobState::Ready { attempts });
                        s.push_ready((r, sc, sp, chain));
                    } else if attempts > 0 {
                        // Keep the attempt count, but let the ladder decide whether it is released.
                        s.set(k, JobState::Waiting);
                        s.restored_attempts.insert(k, attempts);
                    }
                }
            }
            s.advance_ladder(chain);
        }
        s.restored_attempts.clear();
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
            for sp in 0..self.speeds {
                let released = sp == 0 || !self.policy.stop_at_first_accident;
                let st = if released {
                    JobState::Ready { attempts: 0 }
                } else {
                    JobState::Waiting
                };
                if released {
                    self.push_ready((r, sc, sp, chain));
                }
                self.set(JobKey { chain, speed: sp }, st);
            }
        }
        self.quota[sc as usize] = self.quota[sc as usize].max(records);
    }

    fn push_ready(&mut self, k: ReadyKey) {
        self.ready.insert(pack(k.0, k.1, k.2));
    }

    fn pop_ready(&mut self, k: &ReadyKey) {
        self.ready.remove(&pack(k.0, k.1, k.2));
    }

    /// Removes a job's lease deadline, if it has one.
    fn drop_deadline(&mut self, job: JobKey) {
        if let Some(JobState::Leased { deadline, .. }) = self.job(job) {
            self.deadlines.remove(&(*deadline, job));
        }
    }

    /// The chain of (scenario, record).
    pub fn chain(&self, scenario: u32, record: u64) -> Option<u32> {
        self.chain_of.get(&(scenario, record)).copied()
    }

    /// (scenario, record) of a chain.
    pub fn chain_info(&self, chain: u32) -> (u32, u64) {
        self.chains[chain as usize]
    }

    pub fn state(&self, job: JobKey) -> Option<&JobState> {
        self.job(job)
    }

    /// The wind record (group, record) of a chain.
    pub fn wind_record(&self, chain: u32) -> (u32, u64) {
        let (sc, r) = self.chains[chain as usize];
        (self.wind_group[sc as usize], r)
    }

    /// Leases up to `max` ready jobs to `worker`, those on wind records it holds first.
    pub fn lease(
        &mut self,
        worker: u64,
        now: Millis,
        max: usize,
        held: &HashSet<(u32, u64)>,
    ) -> Vec<Lease> {
        self.expire(now);
        let mut picked: Vec<u64> = Vec::with_capacity(max.min(self.ready.len()));
        if !held.is_empty() {
            // Ready jobs of a record are contiguous in `ready` (it is ordered by record first); those of
            // the held wind group are picked out of that range.
            let mut candidates: Vec<u64> = Vec::new();
            for &(g, r) in held {
                if r >= MAX_RECORDS {
                    continue;
                }
                candidates.extend(
                    self.ready
                        .range(pack(r, 0, 0)..pack(r + 1, 0, 0))
                        .filter(|k| self.wind_group[unpack(**k).1 as usize] == g)
                        .take(max),
                );
            }
            candidates.sort_unstable();
            picked.extend(candidates.into_iter().take(max));
        }
        if picked.is_empty() {
            picked.extend(self.ready.iter().take(max));
        } else if picked.len() < max {
            let chosen: HashSet<u64> = picked.iter().copied().collect();
            let more: Vec<u64> = self
                .ready
                .iter()
                .filter(|k| !chosen.contains(k))
                .take(max - picked.len())
                .copied()
                .collect();
            picked.extend(more);
        }
        let deadline = now + self.policy.lease_ms;
        let mut out = Vec::with_capacity(picked.len());
        for p in picked {
            self.ready.remove(&p);
            let (r, sc, speed) = unpack(p);
            let Some(chain) = self.chain(sc, r) else {
                continue;
            };
            let job = JobKey { chain, speed };
            let attempts = match self.job(job) {
                Some(JobState::Ready { attempts }) => *attempts,
                _ => continue,
            };
            let attempt = attempts + 1;
            self.set(
                job,
                JobState::Leased {
                    worker,
                    attempt,
                    deadline,
                },
            );
            self.deadlines.insert((deadline, job));
            out.push(Lease {
                job,
                attempt,
                deadline,
            });
        }
        out
    }

    /// Extends the leases a worker still holds, and leases it the jobs it names that are ready (it is
    /// running them already); returns the new deadline and the jobs of `jobs` it must drop (finished,
    /// leased to another worker, parked, or never released).
    pub fn heartbeat(
        &mut self,
        worker: u64,
        now: Millis,
        jobs: &[JobKey],
    ) -> (Millis, Vec<JobKey>) {
        self.expire(now);
        let deadline = now + self.policy.lease_ms;
        let mut cancelled = Vec::new();
        for j in jobs {
            let old = match self.job_mut(*j) {
                Some(JobState::Leased {
                    worker: w,
                    deadline: d,
                    ..
                }) if *w == worker => Some(std::mem::replace(d, deadline)),
                _ => None,
            };
            match (old, self.job(*j)) {
                (Some(d), _) => {
                    self.deadlines.remove(&(d, *j));
                    self.deadlines.insert((deadline, *j));
                    self.changed_jobs.push(*j);
                }
                // A ready job the worker is still running (its lease expired, or was voided by a
                // restart of the coordinator): it adopts it rather than throwing the work away.
                (None, Some(&JobState::Ready { attempts })) => {
                    let (sc, r) = self.chains[j.chain as usize];
                    self.pop_ready(&(r, sc, j.speed, j.chain));
                    self.set(
                        *j,
                        JobState::Leased {
                            worker,
                            attempt: attempts + 1,
                            deadline,
                        },
                    );
                    self.deadlines.insert((deadline, *j));
                }
                _ => cancelled.push(*j),
            }
        }
        (deadline, cancelled)
    }

    /// Hands back jobs a worker leased and will not finish (it is shutting down): they are ready again at
    /// once (the next lease is a new attempt, but a release never parks a job). Returns how many were
    /// released.
    pub fn release(&mut self, worker: u64, jobs: &[JobKey]) -> usize {
        let mut n = 0;
        for &j in jobs {
            if let Some(&JobState::Leased {
                worker: w, attempt, ..
            }) = self.job(j)
            {
                if w == worker {
                    self.drop_deadline(j);
                    let (sc, r) = self.chains[j.chain as usize];
                    self.set(j, JobState::Ready { attempts: attempt });
                    self.push_ready((r, sc, j.speed, j.chain));
                    n += 1;
                }
            }
        }
        n
    }

    /// Returns expired leases to the queue (or parks them after `max_attempts`); the count returned.
    pub fn expire(&mut self, now: Millis) -> usize {
        let mut n = 0;
        while let Some(&(d, job)) = self.deadlines.first() {
            if d > now {
                break;
            }
            self.deadlines.pop_first();
            if let Some(JobState::Leased {
                attempt, deadline, ..
            }) = self.job(job)
            {
                if *deadline == d {
                    let attempt = *attempt;
                    self.requeue(job, attempt, "lease expired".into());
                    n += 1;
                }
            }
        }
        n
    }

    fn requeue(&mut self, job: JobKey, attempts: u32, error: String) {
        self.drop_deadline(job);
        if attempts >= self.policy.max_attempts {
            self.set(job, JobState::Failed { attempts, error });
        } else {
            let (sc, r) = self.chains[job.chain as usize];
            self.set(job, JobState::Ready { attempts });
            self.push_ready((r, sc, job.speed, job.chain));
        }
    }

    /// A worker reports a result (η_G) for a job it was leased (or whose lease expired).
    pub fn complete(&mut self, job: JobKey, eta_g: f64) -> ReportOutcome {
        let Some(st) = self.job(job) else {
            return ReportOutcome::Unknown;
        };
        match st {
            JobState::Done { .. } => return ReportOutcome::Duplicate,
            // Never released or leased: no worker can have computed it.
            JobState::Waiting | JobState::Skipped => return ReportOutcome::Unknown,
            _ => {}
        }
        if let JobState::Ready { .. } = st {
            let (sc, r) = self.chains[job.chain as usize];
            self.pop_ready(&(r, sc, job.speed, job.chain));
        }
        self.drop_deadline(job);
        self.set(job, JobState::Done { eta_g });
        self.advance_ladder(job.chain);
        ReportOutcome::Accepted
    }

    /// A worker reports a failure; retryable failures return to the queue until `max_attempts`.
    pub fn fail(&mut self, job: JobKey, attempt: u32, error: String, retryable: bool) {
        match self.job(job) {
            Some(JobState::Leased { attempt: a, .. }) if *a == attempt => {
                let attempts = if retryable {
                    attempt
                } else {
                    self.policy.max_attempts
                };
                self.requeue(job, attempts, error);
            }
            _ => {} // stale: the job moved on (re-leased, finished or parked)
        }
    }

    /// Puts parked failed jobs back in the queue with fresh attempts (`wvbi retry --failed`).
    pub fn retry_failed(&mut self) -> usize {
        let n = self.speeds.max(1) as usize;
        let failed: Vec<JobKey> = self
            .jobs
            .iter()
            .enumerate()
            .filter(|(_, s)| matches!(s, JobState::Failed { .. }))
            .map(|(i, _)| JobKey {
                chain: (i / n) as u32,
                speed: (i % n) as u16,
            })
            .collect();
        for k in &failed {
            self.requeue(*k, 0, String::new());
        }
        failed.len()
    }

    /// Releases the next rung after a safe result, stops the ladder at an accident, and records V_c.
    fn advance_ladder(&mut self, chain: u32) {
        let n = self.speeds;
        let eta = |s: &Self, sp: u16| match s.job(JobKey { chain, speed: sp }) {
            Some(JobState::Done { eta_g }) => Some(*eta_g),
            _ => None,
        };
        // Walk the ladder from the bottom while results are known.
        let mut first_accident = None;
        let mut all_known = true;
        for sp in 0..n {
            match eta(self, sp) {
                Some(e) if e >= 1.0 => {
                    first_accident = Some(sp);
                    break;
                }
                Some(_) => {}
                None => {
                    all_known = false;
                    if self.policy.stop_at_first_accident {
                        if let Some(JobState::Waiting) = self.job(JobKey { chain, speed: sp }) {
                            let (sc, r) = self.chains[chain as usize];
                            let k = JobKey { chain, speed: sp };
                            let attempts = self.restored_attempts.get(&k).copied().unwrap_or(0);
                            self.set(k, JobState::Ready { attempts });
                            self.push_ready((r, sc, sp, chain));
                        }
                    }
                    break;
                }
            }
        }
        if let Some(a) = first_accident {
            self.decide(chain, Some(CriticalSpeed::Found(a.checked_sub(1))));
            if self.policy.stop_at_first_accident {
                for sp in a + 1..n {
                    let k = JobKey { chain, speed: sp };
                    if let Some(JobState::Waiting) = self.job(k) {
                        self.set(k, JobState::Skipped);
                    }
                }
            }
        } else if all_known {
            self.decide(chain, Some(CriticalSpeed::Censored));
        } else {
            self.decide(chain, None);
        }
    }

    /// Records a chain's V_c (or that it is undecided), journalling a change.
    fn decide(&mut self, chain: u32, v: Option<CriticalSpeed>) {
        let old = match v {
            Some(v) => self.critical.insert(chain, v),
            None => self.critical.remove(&chain),
        };
        if old != v {
            self.changed_chains.push(chain);
        }
    }

    fn index(&self, k: JobKey) -> usize {
        k.chain as usize * self.speeds as usize + k.speed as usize
    }

    fn job(&self, k: JobKey) -> Option<&JobState> {
        if k.speed >= self.speeds {
            return None;
        }
        self.jobs.get(self.index(k))
    }

    fn job_mut(&mut self, k: JobKey) -> Option<&mut JobState> {
        if k.speed >= self.speeds {
            return None;
        }
        let i = self.index(k);
        self.jobs.get_mut(i)
    }

    /// Sets a job's state, keeping the counts and journalling the change.
    fn set(&mut self, job: JobKey, st: JobState) {
        let i = self.index(job);
        if i >= self.jobs.len() {
            self.counts[0] += i + 1 - self.jobs.len();
            self.jobs.resize(i + 1, JobState::Waiting);
        }
        self.counts[state_index(&st)] += 1;
        let old = std::mem::replace(&mut self.jobs[i], st);
        self.counts[state_index(&old)] -= 1;
        self.changed_jobs.push(job);
    }

    /// Adds jobs and chains to the journal (the shell puts back the changes of a restore that the store
    /// does not already hold).
    pub fn journal(
        &mut self,
        jobs: impl Iterator<Item = JobKey>,
        chains: impl Iterator<Item = u32>,
    ) {
        self.changed_jobs.extend(jobs);
        self.changed_chains.extend(chains);
    }

    /// The jobs and chains whose state changed since the last call, for the shell to persist (a job may
    /// appear more than once; its current [`Scheduler::state`] is what counts).
    pub fn drain_changes(&mut self) -> (Vec<JobKey>, Vec<u32>) {
        (
            std::mem::take(&mut self.changed_jobs),
            std::mem::take(&mut self.changed_chains),
        )
    }

    /// V_c of a chain once its ladder has decided it.
    pub fn critical_speed(&self, chain: u32) -> Option<CriticalSpeed> {
        self.critical.get(&chain).copied()
    }

    /// Jobs by state: (waiting, ready, leased, done, skipped, failed).
    pub fn counts(&self) -> [usize; 6] {
        self.counts
    }

    /// Whether nothing is left to run.
    pub fn finished(&self) -> bool {
        let [w, r, l, ..] = self.counts();
        w + r + l == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(stop: bool) -> Policy {
        Policy {
            stop_at_first_accident: stop,
            lease_ms: 1000,
            max_attempts: 3,
        }
    }

    fn none() -> HashSet<(u32, u64)> {
        HashSet::new()
    }

    #[test]
    fn ladder_releases_lazily_and_stops_at_the_first_accident() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 5);
        assert_eq!(s.counts(), [4, 1, 0, 0, 0, 0]);
        let etas = [0.2, 0.5, 1.3];
        for (i, e) in etas.iter().enumerate() {
            let l = s.lease(1, 0, 10, &none());
            assert_eq!(l.len(), 1, "only one rung is released at a time");
            assert_eq!(l[0].job.speed, i as u16);
            assert_eq!(s.complete(l[0].job, *e), ReportOutcome::Accepted);
        }
        // Accident at rung 2: V_c is rung 1, rungs 3 and 4 never run.
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Found(Some(1))));
        assert_eq!(s.counts(), [0, 0, 0, 3, 2, 0]);
        assert!(s.finished());
        assert!(s.lease(1, 0, 10, &none()).is_empty());
    }

    #[test]
    fn critical_speed_zero_and_censored() {
        let mut s = Scheduler::new(policy(true), vec![0, 0], vec![1, 1], 3);
        // Scenario 0 fails at the lowest speed; scenario 1 never fails.
        let l = s.lease(1, 0, 10, &none());
        assert_eq!(l.len(), 2);
        let c0 = s.chain(0, 0).unwrap();
        let c1 = s.chain(1, 0).unwrap();
        s.complete(
            JobKey {
                chain: c0,
                speed: 0,
            },
            1.5,
        );
        assert_eq!(s.critical_speed(c0), Some(CriticalSpeed::Found(None)));
        s.complete(
            JobKey {
                chain: c1,
                speed: 0,
            },
            0.1,
        );
        for sp in 1..3 {
            let l = s.lease(1, 0, 10, &none());
            assert_eq!(
                l,
                vec![Lease {
                    job: JobKey {
                        chain: c1,
                        speed: sp
                    },
                    attempt: 1,
                    deadline: 1000
                }]
            );
            s.complete(l[0].job, 0.1);
        }
        assert_eq!(s.critical_speed(c1), Some(CriticalSpeed::Censored));
        // Without early stopping every rung runs and V_c is still decided.
        let mut t = Scheduler::new(policy(false), vec![0], vec![1], 3);
        let l = t.lease(1, 0, 10, &none());
        assert_eq!(l.len(), 3);
        t.complete(l[2].job, 2.0);
        t.complete(l[0].job, 0.5);
        assert_eq!(t.critical_speed(0), None, "rung 1 is still unknown");
        t.complete(l[1].job, 0.9);
        assert_eq!(t.critical_speed(0), Some(CriticalSpeed::Found(Some(1))));
    }

    #[test]
    fn expired_leases_return_and_attempts_are_capped() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 2);
        let l = s.lease(7, 0, 1, &none());
        assert_eq!(l[0].attempt, 1);
        // Before the deadline nothing comes back; a heartbeat extends it.
        assert_eq!(s.expire(999), 0);
        assert_eq!(s.heartbeat(7, 500, &[l[0].job]), (1500, vec![]));
        // Another worker's heartbeat does not extend it: the job is not its own.
        assert_eq!(s.heartbeat(8, 600, &[l[0].job]), (1600, vec![l[0].job]));
        assert_eq!(s.expire(1200), 0);
        assert_eq!(s.expire(1500), 1);
        let l2 = s.lease(8, 1500, 1, &none());
        assert_eq!((l2[0].job, l2[0].attempt), (l[0].job, 2));
        // The first worker's late report is accepted: no result existed yet.
        assert_eq!(s.complete(l[0].job, 0.3), ReportOutcome::Accepted);
        // The second worker's report of the same job is a duplicate and changes nothing.
        assert_eq!(s.complete(l2[0].job, 9.9), ReportOutcome::Duplicate);
        assert_eq!(s.state(l[0].job), Some(&JobState::Done { eta_g: 0.3 }));
        // A job that keeps timing out is parked after three attempts.
        let next = JobKey { chain: 0, speed: 1 };
        for (i, t0) in [2000, 4000, 6000].into_iter().enumerate() {
            let l = s.lease(9, t0, 1, &none());
            assert_eq!((l[0].job, l[0].attempt), (next, i as u32 + 1));
        }
        assert_eq!(s.expire(10_000), 1);
        assert!(matches!(
            s.state(next),
            Some(JobState::Failed { attempts: 3, .. })
        ));
        assert!(s.lease(9, 10_000, 1, &none()).is_empty());
        assert_eq!(s.retry_failed(), 1);
        assert_eq!(s.lease(9, 10_000, 1, &none())[0].attempt, 1);
    }

    #[test]
    fn unreleased_rungs_cannot_be_reported() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 3);
        assert_eq!(
            s.complete(JobKey { chain: 0, speed: 2 }, 0.1),
            ReportOutcome::Unknown
        );
        assert_eq!(
            s.complete(JobKey { chain: 5, speed: 0 }, 0.1),
            ReportOutcome::Unknown
        );
        assert_eq!(
            s.state(JobKey { chain: 0, speed: 2 }),
            Some(&JobState::Waiting)
        );
    }

    #[test]
    fn failures_retry_or_park() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 1);
        let l = s.lease(1, 0, 1, &none());
        s.fail(l[0].job, 1, "worker lost its cache".into(), true);
        let l = s.lease(1, 0, 1, &none());
        assert_eq!(l[0].attempt, 2);
        // A stale failure report (old attempt) is ignored.
        s.fail(l[0].job, 1, "stale".into(), false);
        assert!(matches!(
            s.state(l[0].job),
            Some(JobState::Leased { attempt: 2, .. })
        ));
        s.fail(l[0].job, 2, "bad input".into(), false);
        assert_eq!(
            s.state(l[0].job),
            Some(&JobState::Failed {
                attempts: 3,
                error: "bad input".into()
            })
        );
    }

    #[test]
    fn early_records_of_every_scenario_first_and_affinity() {
        // Two scenarios (wind groups 0 and 1), three records each, one speed.
        let mut s = Scheduler::new(policy(false), vec![0, 1], vec![3, 3], 1);
        let l = s.lease(1, 0, 2, &none());
        let got: Vec<(u32, u64)> = l.iter().map(|x| s.chain_info(x.job.chain)).collect();
        assert_eq!(
            got,
            vec![(0, 0), (1, 0)],
            "record 0 of both scenarios before record 1 of either"
        );
        // A worker holding wind record (group 1, record 2) gets that job first.
        let held: HashSet<(u32, u64)> = [(1, 2)].into_iter().collect();
        let l = s.lease(2, 0, 1, &held);
        assert_eq!(s.chain_info(l[0].job.chain), (1, 2));
        assert_eq!(s.wind_record(l[0].job.chain), (1, 2));
    }

    #[test]
    fn quotas_grow_while_running() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 2);
        let l = s.lease(1, 0, 5, &none());
        assert_eq!(l.len(), 1);
        s.grow_quota(0, 3);
        s.grow_quota(0, 2); // never lowers
        assert_eq!(s.counts()[1], 2, "records 1 and 2 released");
        assert!(s.chain(0, 2).is_some() && s.chain(0, 3).is_none());
    }

    #[test]
    fn restore_resumes_ladders_and_journals_changes() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![2], 4);
        s.drain_changes();
        // Chain 0: rungs 0 and 1 safe, rung 2 leased when the coordinator died. Chain 1: accident at 0.
        for e in [0.2, 0.4] {
            let l = s.lease(1, 0, 1, &none());
            s.complete(l[0].job, e);
        }
        let l = s.lease(1, 0, 2, &none());
        assert_eq!(l.len(), 2);
        let c1 = s.chain(0, 1).unwrap();
        s.complete(
            JobKey {
                chain: c1,
                speed: 0,
            },
            1.2,
        );
        let (jobs, chains) = s.drain_changes();
        assert!(
            jobs.contains(&JobKey {
                chain: c1,
                speed: 3
            }),
            "skipped rungs are journalled"
        );
        assert_eq!(chains, vec![c1]);
        // What a store would hold: results, and the attempts of the lost lease.
        let known = vec![
            (JobKey { chain: 0, speed: 0 }, JobState::Done { eta_g: 0.2 }),
            (JobKey { chain: 0, speed: 1 }, JobState::Done { eta_g: 0.4 }),
            (
                JobKey { chain: 0, speed: 2 },
                JobState::Leased {
                    worker: 1,
                    attempt: 1,
                    deadline: 5,
                },
            ),
            (
                JobKey {
                    chain: c1,
                    speed: 0,
                },
                JobState::Done { eta_g: 1.2 },
            ),
        ];
        let chains = [s.chain_info(0), s.chain_info(c1)];
        let mut r = Scheduler::restore(policy(true), vec![0], 4, &chains, known);
        assert_eq!(r.counts(), [1, 1, 0, 3, 3, 0]);
        assert_eq!(r.critical_speed(c1), Some(CriticalSpeed::Found(None)));
        let l = r.lease(2, 100, 5, &none());
        assert_eq!(l.len(), 1);
        assert_eq!((l[0].job, l[0].attempt), (JobKey { chain: 0, speed: 2 }, 2));
        // Extending the ladder to five rungs re-opens a censored chain.
        let known = vec![
            (JobKey { chain: 0, speed: 0 }, JobState::Done { eta_g: 0.2 }),
            (JobKey { chain: 0, speed: 1 }, JobState::Done { eta_g: 0.4 }),
        ];
        let mut r = Scheduler::restore(policy(true), vec![0], 3, &chains[..1], known.clone());
        r.complete(JobKey { chain: 0, speed: 2 }, 0.5);
        assert_eq!(r.critical_speed(0), Some(CriticalSpeed::Censored));
        let mut known = known;
        known.push((JobKey { chain: 0, speed: 2 }, JobState::Done { eta_g: 0.5 }));
        let r = Scheduler::restore(policy(true), vec![0], 5, &chains[..1], known);
        assert_eq!(r.critical_speed(0), None);
        assert_eq!(
            r.state(JobKey { chain: 0, speed: 3 }),
            Some(&JobState::Ready { attempts: 0 })
        );
    }

    #[test]
    fn released_jobs_are_ready_at_once() {
        let mut s = Scheduler::new(policy(false), vec![0], vec![1], 2);
        let l = s.lease(1, 0, 2, &none());
        assert_eq!(s.release(2, &[l[0].job]), 0, "not worker 2's job");
        assert_eq!(s.release(1, &[l[0].job, l[1].job]), 2);
        assert_eq!(s.counts(), [0, 2, 0, 0, 0, 0]);
        let l2 = s.lease(3, 10, 2, &none());
        assert_eq!(l2.len(), 2);
        assert!(l2.iter().all(|x| x.attempt == 2));
        assert_eq!(s.expire(10_000), 2);
        assert_eq!(s.counts()[1], 2, "two attempts of three: still ready");
    }

    #[test]
    fn a_heartbeat_adopts_a_ready_job_its_worker_is_still_running() {
        let mut s = Scheduler::new(policy(false), vec![0], vec![1], 2);
        let l = s.lease(7, 0, 2, &none());
        assert_eq!(s.expire(1000), 2);
        // Worker 8 takes one of them; worker 7, still running both, keeps only the other.
        let taken = s.lease(8, 1000, 1, &none());
        assert_eq!(taken.len(), 1);
        let (deadline, cancelled) = s.heartbeat(7, 1100, &[l[0].job, l[1].job]);
        assert_eq!(deadline, 2100);
        assert_eq!(cancelled, vec![taken[0].job]);
        let kept = if taken[0].job == l[0].job {
            l[1].job
        } else {
            l[0].job
        };
        assert_eq!(
            s.state(kept),
            Some(&JobState::Leased {
                worker: 7,
                attempt: 2,
                deadline: 2100
            })
        );
        assert_eq!(s.counts(), [0, 0, 2, 0, 0, 0]);
        assert!(s.lease(9, 1100, 5, &none()).is_empty());
    }

    #[test]
    fn the_default_order_is_pinned() {
        // Three scenarios (wind groups 0, 1, 0), two records, two speeds, every rung released.
        let mut s = Scheduler::new(policy(false), vec![0, 1, 0], vec![2, 2, 2], 2);
        let order = |s: &Scheduler, l: &[Lease]| -> Vec<(u64, u32, u16)> {
            l.iter()
                .map(|x| {
                    let (sc, r) = s.chain_info(x.job.chain);
                    (r, sc, x.job.speed)
                })
                .collect()
        };
        // Affinity: the held record's jobs of its wind group, in (record, scenario, speed) order, capped.
        let held: HashSet<(u32, u64)> = [(0, 1)].into_iter().collect();
        let l = s.lease(1, 0, 3, &held);
        assert_eq!(order(&s, &l), vec![(1, 0, 0), (1, 0, 1), (1, 2, 0)]);
        // Fewer held jobs than asked for: the rest in plain order.
        let l = s.lease(2, 0, 4, &held);
        assert_eq!(
            order(&s, &l),
            vec![(1, 2, 1), (0, 0, 0), (0, 0, 1), (0, 1, 0)]
        );
        // Held records of a group that has no jobs, and of group 1: group 1's record first, then plain order.
        let held: HashSet<(u32, u64)> = [(5, 0), (1, 1)].into_iter().collect();
        let l = s.lease(3, 0, 3, &held);
        assert_eq!(order(&s, &l), vec![(1, 1, 0), (1, 1, 1), (0, 1, 1)]);
        let l = s.lease(4, 0, 10, &HashSet::new());
        assert_eq!(order(&s, &l), vec![(0, 2, 0), (0, 2, 1)]);
        assert_eq!(
            l.iter().map(|x| x.job).collect::<Vec<_>>(),
            vec![JobKey { chain: 4, speed: 0 }, JobKey { chain: 4, speed: 1 }]
        );
    }
}
