//! Leases and their expiry: which worker holds which job until when, and what happens when a lease
//! ends without a result. A lease runs to its deadline (kept in a deadline index, so that expiry costs
//! O(expired) instead of a scan of every job); a heartbeat extends it, or adopts a ready job its worker
//! is still running; a release hands it back at once; an expired lease or a retryable failure returns
//! the job to the queue with its attempt count, and after `max_attempts` attempts it is parked as failed
//! with its last error (after an expiry, with the error a worker last reported for it, if any). Which ready jobs a lease takes is the lease order's choice ([`super::order`]).

use std::collections::HashSet;

use super::order::{pick_order, LeaseView};
use super::{EndedLeases, JobKey, JobState, Lease, Millis, Scheduler, Slot};

/// The error of a job whose lease expired.
const LEASE_EXPIRED: &str = "lease expired";

impl Scheduler {
    /// Leases up to `max` ready jobs to `worker`, in the campaign's lease order (by default those on
    /// wind records it holds first).
    pub fn lease(
        &mut self,
        worker: u64,
        now: Millis,
        max: usize,
        held: &HashSet<(u32, u64)>,
    ) -> Vec<Lease> {
        self.expire(now);
        let view = LeaseView {
            ready: &self.ready,
            wind_group: &self.wind_group,
        };
        let picked = pick_order(self.policy.lease_order).pick(&view, held, max);
        let deadline = now + self.policy.lease_ms;
        let mut out = Vec::with_capacity(picked.len());
        for p in picked {
            self.ready.remove(p);
            let Some(chain) = self.chain(p.scenario, p.record) else {
                continue;
            };
            let job = JobKey {
                chain,
                speed: p.speed,
            };
            let attempts = match self.slot(job) {
                Some(Slot::Ready { attempts }) => attempts,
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
            self.not_adoptable(job);
            out.push(Lease {
                job,
                attempt,
                deadline,
            });
        }
        out
    }

    /// Extends the leases a worker still holds, and leases it again the jobs it names that are ready and
    /// whose latest lease was its own and ended by expiry or a restart (it is running them still);
    /// returns the new deadline and the jobs of `jobs` it must drop (finished, leased to another
    /// worker, parked, released, never leased to it, or never released by its ladder).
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
            let old = match (self.slot(*j), self.leases.get_mut(j)) {
                (Some(Slot::Leased { .. }), Some((w, d))) if *w == worker => {
                    Some(std::mem::replace(d, deadline))
                }
                _ => None,
            };
            match (old, self.job(*j)) {
                (Some(d), _) => {
                    self.deadlines.remove(&(d, *j));
                    self.deadlines.insert((deadline, *j));
                    self.changed_jobs.push(*j);
                }
                // A ready job the worker is still running (its lease expired, or was voided by a
                // restart of the coordinator): it adopts it rather than throwing the work away. Only
                // the holder of the job's latest lease may: a job it never held is refused.
                (None, Some(JobState::Ready { attempts }))
                    if self.adoptable(*j) == Some(worker) =>
                {
                    self.pop_ready(*j);
                    self.set(
                        *j,
                        JobState::Leased {
                            worker,
                            attempt: attempts + 1,
                            deadline,
                        },
                    );
                    self.deadlines.insert((deadline, *j));
                    self.not_adoptable(*j);
                }
                _ => cancelled.push(*j),
            }
        }
        (deadline, cancelled)
    }

    /// Hands back jobs a worker leased and will not finish (it is shutting down): they are ready again at
    /// once (the next lease is a new attempt, but a release never parks a job, so a release of the
    /// last attempt does not count: no lease passes `max_attempts`). Returns how many were released.
    pub fn release(&mut self, worker: u64, jobs: &[JobKey]) -> usize {
        let mut n = 0;
        for &j in jobs {
            if let Some(JobState::Leased {
                worker: w, attempt, ..
            }) = self.job(j)
            {
                if w == worker {
                    self.not_adoptable(j);
                    self.drop_deadline(j);
                    let last = self.policy.max_attempts.saturating_sub(1);
                    self.set(
                        j,
                        JobState::Ready {
                            attempts: attempt.min(last),
                        },
                    );
                    self.push_ready(j);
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
                worker,
                attempt,
                deadline,
            }) = self.job(job)
            {
                if deadline == d {
                    self.lease_ended(job, worker);
                    self.requeue(job, attempt, LEASE_EXPIRED.into());
                    n += 1;
                    self.expired += 1;
                }
            }
        }
        n
    }

    /// Returns a job to the queue with `attempts` attempts, or parks it as failed with `error` after
    /// `max_attempts`.
    fn requeue(&mut self, job: JobKey, attempts: u32, error: String) {
        self.drop_deadline(job);
        if attempts >= self.policy.max_attempts {
            let error = match self.reported_errors.remove(&job) {
                Some(e) if error == LEASE_EXPIRED => {
                    format!("{LEASE_EXPIRED}; an earlier attempt failed: {e}")
                }
                _ => error,
            };
            self.set(job, JobState::Failed { attempts, error });
        } else {
            self.set(job, JobState::Ready { attempts });
            self.push_ready(job);
        }
    }

    /// Whether `worker` holds the lease of `job` under `attempt` (the failures it reports count only
    /// then).
    pub fn holds(&self, job: JobKey, worker: u64, attempt: u32) -> bool {
        matches!(self.job(job), Some(JobState::Leased { worker: w, attempt: a, .. }) if w == worker && a == attempt)
    }

    /// Whether a result of `job` from `worker` may be taken: from the job's current lease holder, or
    /// late from a worker whose earlier lease of it ended without a result ([`EndedLeases`]). A job
    /// with a result takes none (a later report is a duplicate either way).
    pub fn may_report(&self, job: JobKey, worker: u64) -> bool {
        match self.job(job) {
            Some(JobState::Leased { worker: w, .. }) if w == worker => true,
            _ => self
                .ended
                .get(&job)
                .is_some_and(|e| e.earlier.contains(&worker)),
        }
    }

    /// The worker that may adopt `job` by a heartbeat (the holder of its latest lease, which ended by
    /// expiry or a restart), if any.
    pub fn adoptable(&self, job: JobKey) -> Option<u64> {
        self.ended.get(&job).and_then(|e| e.adoptable)
    }

    /// Who held the ended leases of `job`.
    pub fn ended_leases(&self, job: JobKey) -> Option<&EndedLeases> {
        self.ended.get(&job)
    }

    /// Records that `worker`'s lease of `job` ended without a result (expiry, or a restart of the
    /// coordinator: [`Scheduler::restore`] and the shell's restore of expired leases).
    pub fn lease_ended(&mut self, job: JobKey, worker: u64) {
        let e = self.ended.entry(job).or_default();
        if !e.earlier.contains(&worker) {
            e.earlier.push(worker);
        }
        e.adoptable = Some(worker);
    }

    /// The job's latest lease is no longer one its holder may take back (a new lease, a release or a
    /// failure report).
    fn not_adoptable(&mut self, job: JobKey) {
        if let Some(e) = self.ended.get_mut(&job) {
            e.adoptable = None;
        }
    }

    /// A worker reports a failure; retryable failures return to the queue until `max_attempts`. Only
    /// the lease holder's failure of its attempt counts ([`Scheduler::holds`]).
    pub fn fail(&mut self, job: JobKey, worker: u64, attempt: u32, error: String, retryable: bool) {
        match self.job(job) {
            Some(JobState::Leased {
                worker: w,
                attempt: a,
                ..
            }) if a == attempt && w == worker => {
                self.not_adoptable(job);
                let attempts = if retryable {
                    self.reported_errors.insert(job, error.clone());
                    attempt
                } else {
                    self.policy.max_attempts
                };
                self.requeue(job, attempts, error);
            }
            _ => {} // stale: the job moved on (re-leased, finished or parked)
        }
    }

    /// Puts parked failed jobs back in the queue with fresh attempts (`wvbi retry --failed`). With
    /// `stop_at_first_accident` their ladders decide when: at once, unless an extension added speeds
    /// below one since it was parked (it waits for them to come back safe, and is skipped above an
    /// accident), as for any rung.
    pub fn retry_failed(&mut self) -> usize {
        let n = self.speeds.max(1) as usize;
        let failed: Vec<JobKey> = self
            .jobs
            .iter()
            .enumerate()
            .filter(|(_, s)| s.kind() == super::StateKind::Failed)
            .map(|(i, _)| JobKey {
                chain: (i / n) as u32,
                speed: (i % n) as u16,
            })
            .collect();
        for k in &failed {
            if self.policy.stop_at_first_accident {
                self.restored_attempts.remove(k);
                self.set(*k, JobState::Waiting);
            } else {
                self.requeue(*k, 0, String::new());
            }
        }
        if self.policy.stop_at_first_accident {
            let chains: std::collections::BTreeSet<u32> = failed.iter().map(|k| k.chain).collect();
            for chain in chains {
                self.advance_ladder(chain);
            }
        }
        failed.len()
    }

    /// Removes a job's lease deadline, if it has one.
    pub(super) fn drop_deadline(&mut self, job: JobKey) {
        if let Some(JobState::Leased { deadline, .. }) = self.job(job) {
            self.deadlines.remove(&(deadline, job));
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testing::{none, policy};
    use crate::scheduler::*;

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
        assert_eq!(s.state(l[0].job), Some(JobState::Done { eta_g: 0.3 }));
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
        // Every expiry is counted, also those a lease found (at 4000 and 6000).
        assert_eq!(s.leases_expired(), 4);
        assert!(s.lease(9, 10_000, 1, &none()).is_empty());
        assert_eq!(s.retry_failed(), 1);
        assert_eq!(s.lease(9, 10_000, 1, &none())[0].attempt, 1);
    }

    #[test]
    fn a_job_parked_by_an_expiry_keeps_the_error_reported_before() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 1);
        let job = JobKey { chain: 0, speed: 0 };
        let l = s.lease(1, 0, 1, &none());
        s.fail(job, 1, l[0].attempt, "boom".into(), true);
        let l = s.lease(2, 10, 1, &none());
        assert_eq!(l[0].attempt, 2);
        s.fail(job, 2, 2, "boom again".into(), true);
        let l = s.lease(1, 20, 1, &none());
        assert_eq!(l[0].attempt, 3);
        assert_eq!(s.expire(20 + 60_000), 1);
        assert_eq!(
            s.state(job),
            Some(JobState::Failed {
                attempts: 3,
                error: "lease expired; an earlier attempt failed: boom again".into()
            })
        );
        // Without a reported error, an expiry says only that.
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 1);
        for t in [0, 100_000, 200_000] {
            s.lease(1, t, 1, &none());
            assert_eq!(s.expire(t + 60_000), 1);
        }
        assert_eq!(
            s.state(job),
            Some(JobState::Failed {
                attempts: 3,
                error: "lease expired".into()
            })
        );
    }

    #[test]
    fn failures_retry_or_park() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 1);
        let l = s.lease(1, 0, 1, &none());
        s.fail(l[0].job, 1, 1, "worker lost its cache".into(), true);
        let l = s.lease(1, 0, 1, &none());
        assert_eq!(l[0].attempt, 2);
        // A stale failure report (old attempt) is ignored.
        s.fail(l[0].job, 1, 1, "stale".into(), false);
        // Nor does another worker's failure of the current attempt.
        s.fail(l[0].job, 2, 2, "not mine".into(), false);
        assert!(matches!(
            s.state(l[0].job),
            Some(JobState::Leased { attempt: 2, .. })
        ));
        s.fail(l[0].job, 1, 2, "bad input".into(), false);
        assert_eq!(
            s.state(l[0].job),
            Some(JobState::Failed {
                attempts: 3,
                error: "bad input".into()
            })
        );
    }

    #[test]
    fn released_jobs_are_ready_at_once() {
        let mut s = Scheduler::new(policy(false), vec![0], vec![1], 2);
        let l = s.lease(1, 0, 2, &none());
        assert_eq!(s.release(2, &[l[0].job]), 0, "not worker 2's job");
        assert_eq!(s.release(1, &[l[0].job, l[1].job]), 2);
        assert_eq!(
            s.counts(),
            StateCounts {
                ready: 2,
                ..Default::default()
            }
        );
        let l2 = s.lease(3, 10, 2, &none());
        assert_eq!(l2.len(), 2);
        assert!(l2.iter().all(|x| x.attempt == 2));
        assert_eq!(s.expire(10_000), 2);
        assert_eq!(s.counts().ready, 2, "two attempts of three: still ready");
    }

    #[test]
    fn releases_never_pass_the_attempt_cap() {
        // Each release counts as an attempt, but never parks the job: the release of its last attempt
        // does not count (the next lease was attempt 4 of 3, before, and its expiry parked the job
        // with 4 attempts).
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 1);
        let mut seen = Vec::new();
        for _ in 0..5 {
            let l = s.lease(1, 0, 1, &none());
            seen.push(l[0].attempt);
            assert_eq!(s.release(1, &[l[0].job]), 1);
        }
        assert_eq!(seen, [1, 2, 3, 3, 3]);
        let l = s.lease(1, 0, 1, &none());
        assert_eq!(s.expire(l[0].deadline), 1);
        assert!(matches!(
            s.state(l[0].job),
            Some(JobState::Failed { attempts: 3, .. })
        ));
    }

    #[test]
    fn a_retried_rung_waits_for_the_rungs_an_extension_added_below_it() {
        // Rung 1 (30 mph) was parked; the campaign came back with 10 and 20 mph below it (rungs 0
        // and 1 now; 30 mph is rung 2). A retry releases it only once they came back safe (it was
        // ready at once, before, and ran before them).
        let known = [(
            JobKey { chain: 0, speed: 2 },
            JobState::Failed {
                attempts: 3,
                error: "diverged".into(),
            },
        )];
        let mut s = Scheduler::restore(policy(true), vec![0], 4, &[(0, 0)], known);
        assert_eq!(s.retry_failed(), 1);
        assert_eq!(
            s.state(JobKey { chain: 0, speed: 2 }),
            Some(JobState::Waiting)
        );
        assert_eq!(s.audit(), Ok(()));
        for (rung, eta) in [(0, 0.2), (1, 0.4)] {
            let l = s.lease(1, 0, 5, &none());
            assert_eq!(l.iter().map(|l| l.job.speed).collect::<Vec<_>>(), [rung]);
            s.complete(l[0].job, eta);
        }
        let l = s.lease(1, 0, 5, &none());
        assert_eq!((l[0].job.speed, l[0].attempt), (2, 1));
        // Above an accident, a retried rung is skipped.
        let known = [
            (JobKey { chain: 0, speed: 0 }, JobState::Done { eta_g: 1.5 }),
            (
                JobKey { chain: 0, speed: 2 },
                JobState::Failed {
                    attempts: 3,
                    error: "diverged".into(),
                },
            ),
        ];
        let mut s = Scheduler::restore(policy(true), vec![0], 4, &[(0, 0)], known);
        assert_eq!(s.retry_failed(), 1);
        assert_eq!(
            s.state(JobKey { chain: 0, speed: 2 }),
            Some(JobState::Skipped)
        );
        assert!(s.finished());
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
            Some(JobState::Leased {
                worker: 7,
                attempt: 2,
                deadline: 2100
            })
        );
        assert_eq!(
            s.counts(),
            StateCounts {
                leased: 2,
                ..Default::default()
            }
        );
        assert!(s.lease(9, 1100, 5, &none()).is_empty());
    }

    #[test]
    fn only_the_latest_holder_adopts_and_only_holders_report() {
        let mut s = Scheduler::new(policy(false), vec![0], vec![1], 2);
        let (a, b) = (JobKey { chain: 0, speed: 0 }, JobKey { chain: 0, speed: 1 });
        // A heartbeat naming ready jobs never leased to the worker adopts nothing.
        assert_eq!(s.heartbeat(5, 0, &[a, b]).1, vec![a, b]);
        assert_eq!(s.counts().ready, 2);
        assert!(!s.may_report(a, 5), "never leased to worker 5");
        // Worker 7 leases both; its lease of `a` expires, then worker 8 leases `a`.
        let l = s.lease(7, 0, 2, &none());
        assert_eq!(l.len(), 2);
        assert!(s.may_report(a, 7) && !s.may_report(a, 8));
        assert_eq!(s.heartbeat(7, 900, &[b]).1, vec![]);
        assert_eq!(s.expire(1000), 1);
        assert_eq!(s.adoptable(a), Some(7));
        let l8 = s.lease(8, 1000, 1, &none());
        assert_eq!((l8[0].job, l8[0].attempt), (a, 2));
        assert_eq!(s.adoptable(a), None);
        // 8 is the holder; 7 may still report late (its lease ended without a result), 9 may not.
        assert!(s.may_report(a, 8) && s.may_report(a, 7) && !s.may_report(a, 9));
        // 8's lease expires: only 8, the latest holder, may take it back.
        assert_eq!(s.expire(3000), 2);
        assert_eq!(s.heartbeat(7, 3000, &[a]).1, vec![a]);
        assert_eq!(s.heartbeat(8, 3000, &[a]).1, vec![]);
        assert_eq!(
            s.state(a),
            Some(JobState::Leased {
                worker: 8,
                attempt: 3,
                deadline: 4000
            })
        );
        // A job its worker released cannot be adopted back; a failure report ends adoption too.
        let lb = s.lease(9, 3000, 1, &none());
        assert_eq!(lb[0].job, b);
        assert_eq!(s.release(9, &[b]), 1);
        assert_eq!(s.heartbeat(9, 3100, &[b]).1, vec![b]);
        // A result clears the record of ended leases.
        assert_eq!(s.complete(a, 0.5), ReportOutcome::Accepted);
        assert_eq!(s.ended_leases(a), None);
    }

    #[test]
    fn a_restart_voids_leases_without_counting_an_attempt_and_the_holder_takes_them_back() {
        let known = [(
            JobKey { chain: 0, speed: 0 },
            JobState::Leased {
                worker: 4,
                attempt: 3,
                deadline: 77,
            },
        )];
        let mut s = Scheduler::restore(policy(false), vec![0], 1, &[(0, 0)], known);
        let k = JobKey { chain: 0, speed: 0 };
        assert_eq!(s.state(k), Some(JobState::Ready { attempts: 2 }));
        assert_eq!(s.adoptable(k), Some(4));
        assert!(s.may_report(k, 4) && !s.may_report(k, 5));
        // Its holder takes it back under the same attempt number: attempts never pass max_attempts.
        assert_eq!(s.heartbeat(4, 10, &[k]).1, vec![]);
        assert_eq!(
            s.state(k),
            Some(JobState::Leased {
                worker: 4,
                attempt: 3,
                deadline: 1010
            })
        );
    }
}
