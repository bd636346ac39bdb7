//! The ladder of a chain and its critical speed (docs/physics.md §7). A result climbs the ladder: with
//! `stop_at_first_accident` the next speed of a chain is released only after the previous one came
//! back safe (η_G < 1) and the chain ends at its first accident, its higher rungs skipped; otherwise
//! every speed is released at once. V_c of a chain is the highest safe speed below its first accident,
//! 0 if the lowest speed already fails, and the top speed flagged *censored* if none fails; it is
//! undecided while a rung below the first accident has no result. A result is stored once: reports for
//! a finished job are duplicates, reports for a rung never released are unknown, a late report from an
//! expired lease is accepted if the job has no result yet, and nothing regresses a finished job.

use super::{CriticalSpeed, JobKey, JobState, ReportOutcome, Scheduler};

impl Scheduler {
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
            self.pop_ready(job);
        }
        self.drop_deadline(job);
        self.ended.remove(&job);
        self.set(job, JobState::Done { eta_g });
        self.advance_ladder(job.chain);
        if self.adaptive.is_some() && self.critical.contains_key(&job.chain) {
            let sc = self.chains[job.chain as usize].0;
            self.adaptive_step(sc);
        }
        ReportOutcome::Accepted
    }

    /// The results of `jobs` were superseded (`wvbi retry --from-worker`, docs/farm.md): each of them
    /// runs again as a new job (its attempts start from 0), and its chain's ladder reopens from its
    /// lowest superseded rung. With early stopping, higher rungs that were skipped wait again (the
    /// superseded result may have been a false accident) and the lowest unknown rung is released;
    /// results of other workers stay, since a result depends only on its job. V_c is undecided until
    /// the ladder is decided anew. Jobs that are not done are left alone. Returns the chains reopened,
    /// ascending.
    pub fn supersede(&mut self, jobs: &[JobKey]) -> Vec<u32> {
        let mut lowest: std::collections::BTreeMap<u32, u16> = Default::default();
        for &k in jobs {
            if !matches!(self.job(k), Some(JobState::Done { .. })) {
                continue;
            }
            self.restored_attempts.remove(&k);
            self.ended.remove(&k);
            if self.policy.stop_at_first_accident {
                self.set(k, JobState::Waiting);
            } else {
                self.set(k, JobState::Ready { attempts: 0 });
                self.push_ready(k);
            }
            let r = lowest.entry(k.chain).or_insert(k.speed);
            *r = (*r).min(k.speed);
        }
        for (&chain, &from) in &lowest {
            if self.policy.stop_at_first_accident {
                for sp in from + 1..self.speeds {
                    let k = JobKey { chain, speed: sp };
                    if let Some(JobState::Skipped) = self.job(k) {
                        self.set(k, JobState::Waiting);
                    }
                }
            }
            let (sc, record) = self.chains[chain as usize];
            self.adaptive_forget(sc, record);
            self.advance_ladder(chain);
        }
        lowest.into_keys().collect()
    }

    /// Releases the next rung after a safe result, stops the ladder at an accident, and records V_c.
    pub(super) fn advance_ladder(&mut self, chain: u32) {
        let n = self.speeds;
        let eta = |s: &Self, sp: u16| match s.job(JobKey { chain, speed: sp }) {
            Some(JobState::Done { eta_g }) => Some(eta_g),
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
                    let (sc, r) = self.chains[chain as usize];
                    if self.policy.stop_at_first_accident && !self.is_held(sc, r) {
                        if let Some(JobState::Waiting) = self.job(JobKey { chain, speed: sp }) {
                            let k = JobKey { chain, speed: sp };
                            let attempts = self.restored_attempts.remove(&k).unwrap_or(0);
                            self.set(k, JobState::Ready { attempts });
                            self.push_ready(k);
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
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testing::{none, policy};
    use crate::scheduler::*;

    #[test]
    fn ladder_releases_lazily_and_stops_at_the_first_accident() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 5);
        assert_eq!(
            s.counts(),
            StateCounts {
                waiting: 4,
                ready: 1,
                ..Default::default()
            }
        );
        let etas = [0.2, 0.5, 1.3];
        for (i, e) in etas.iter().enumerate() {
            let l = s.lease(1, 0, 10, &none());
            assert_eq!(l.len(), 1, "only one rung is released at a time");
            assert_eq!(l[0].job.speed, i as u16);
            assert_eq!(s.complete(l[0].job, *e), ReportOutcome::Accepted);
        }
        // Accident at rung 2: V_c is rung 1, rungs 3 and 4 never run.
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Found(Some(1))));
        assert_eq!(
            s.counts(),
            StateCounts {
                done: 3,
                skipped: 2,
                ..Default::default()
            }
        );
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

    /// Runs chain 0's ladder with the given η_G per rung (one rung per lease, early stopping).
    fn climb(s: &mut Scheduler, etas: &[f64]) {
        for e in etas {
            let l = s.lease(1, 0, 10, &none());
            assert_eq!(l.len(), 1);
            assert_eq!(s.complete(l[0].job, *e), ReportOutcome::Accepted);
        }
    }

    fn state(s: &Scheduler, speed: u16) -> StateKind {
        s.state(JobKey { chain: 0, speed }).unwrap().kind()
    }

    #[test]
    fn a_superseded_safe_result_reopens_its_ladder_from_that_rung() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 5);
        climb(&mut s, &[0.2, 0.5, 1.3]);
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Found(Some(1))));
        // Rung 1's result was false: it runs again, rungs 3 and 4 wait, rung 2's result stays.
        assert_eq!(s.supersede(&[JobKey { chain: 0, speed: 1 }]), vec![0]);
        assert_eq!(s.critical_speed(0), None);
        let kinds: Vec<StateKind> = (0..5).map(|sp| state(&s, sp)).collect();
        use StateKind::*;
        assert_eq!(kinds, [Done, Ready, Done, Waiting, Waiting]);
        assert!(!s.finished());
        // Run again, rung 1 is the first accident: V_c drops to rung 0, the rungs above are skipped.
        let l = s.lease(1, 0, 10, &none());
        assert_eq!(l.len(), 1);
        assert_eq!(
            (l[0].job.speed, l[0].attempt),
            (1, 1),
            "a new job: attempt 1"
        );
        s.complete(l[0].job, 1.1);
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Found(Some(0))));
        let kinds: Vec<StateKind> = (0..5).map(|sp| state(&s, sp)).collect();
        assert_eq!(kinds, [Done, Done, Done, Skipped, Skipped]);
        assert!(s.finished());
    }

    #[test]
    fn a_superseded_accident_lets_the_ladder_climb_past_it() {
        let mut s = Scheduler::new(policy(true), vec![0], vec![1], 4);
        climb(&mut s, &[0.2, 1.5]);
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Found(Some(0))));
        // Superseding rung 0 too reopens from rung 0: only rung 0 is released.
        let jobs = [JobKey { chain: 0, speed: 1 }, JobKey { chain: 0, speed: 0 }];
        assert_eq!(s.supersede(&jobs), vec![0]);
        use StateKind::*;
        let kinds: Vec<StateKind> = (0..4).map(|sp| state(&s, sp)).collect();
        assert_eq!(kinds, [Ready, Waiting, Waiting, Waiting]);
        climb(&mut s, &[0.2, 0.3, 0.4, 0.5]);
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Censored));
        // A job that is not done is left alone.
        assert!(s.supersede(&[JobKey { chain: 0, speed: 7 }]).is_empty());
    }

    #[test]
    fn without_early_stopping_superseded_jobs_are_ready_again() {
        let mut s = Scheduler::new(policy(false), vec![0], vec![1], 3);
        let l = s.lease(1, 0, 10, &none());
        for (j, e) in l.iter().zip([0.1, 0.9, 1.2]) {
            s.complete(j.job, e);
        }
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Found(Some(1))));
        s.supersede(&[JobKey { chain: 0, speed: 2 }]);
        assert_eq!(
            s.state(JobKey { chain: 0, speed: 2 }),
            Some(JobState::Ready { attempts: 0 })
        );
        assert_eq!(s.critical_speed(0), None);
        let l = s.lease(1, 0, 10, &none());
        assert_eq!(l.len(), 1);
        s.complete(l[0].job, 0.4);
        assert_eq!(s.critical_speed(0), Some(CriticalSpeed::Censored));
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
            Some(JobState::Waiting)
        );
    }
}
