//! Restore and journal: the scheduler rebuilt from what the store holds after a restart (or a campaign
//! extended with new speeds or records), and the journal of state changes the shell persists.

use super::{JobKey, JobState, Policy, Scheduler};

impl Scheduler {
    /// Rebuilds the state of a campaign from what the store holds: `chains[i]` is (scenario, record) of
    /// chain i, and `known` the jobs that have a result or were parked as failed, with the attempts of
    /// every other job that was ever leased (a job leased at the restart as `Leased`, with its holder).
    /// Everything else starts waiting, and every ladder is walked again, so that a campaign extended
    /// with new speeds or records resumes where it stands: leases of a previous run are void, without
    /// counting as an attempt (their holders' late reports are still accepted, and a holder may take
    /// its job back by a heartbeat), skipped rungs are re-derived, and V_c is recomputed.
    pub fn restore(
        policy: Policy,
        wind_group: Vec<u32>,
        speeds: u16,
        chains: &[(u32, u64)],
        known: impl IntoIterator<Item = (JobKey, JobState)>,
    ) -> Self {
        Self::restore_adaptive(policy, wind_group, speeds, chains, known, None)
    }

    /// [`Scheduler::restore`] of a campaign with an adaptive records design: every scenario's decided
    /// prefix is walked again, so the released records are those the running scheduler had released.
    pub fn restore_adaptive(
        policy: Policy,
        wind_group: Vec<u32>,
        speeds: u16,
        chains: &[(u32, u64)],
        known: impl IntoIterator<Item = (JobKey, JobState)>,
        plan: Option<super::AdaptivePlan>,
    ) -> Self {
        let n_sc = wind_group.len();
        let mut s = Scheduler::with_plan(policy, wind_group, vec![0; n_sc], speeds, plan);
        // Every job starts waiting, and is in the journal.
        let n_jobs = chains.len() * speeds as usize;
        s.jobs = vec![super::Packed::WAITING; n_jobs];
        s.counts.waiting += n_jobs;
        s.changed_all = true;
        for (i, &(sc, r)) in chains.iter().enumerate() {
            s.chains.push((sc, r));
            s.chain_of.insert((sc, r), i as u32);
            s.quota[sc as usize] = s.quota[sc as usize].max(r + 1);
        }
        let mut touched = Vec::new();
        for (k, st) in known {
            if (k.chain as usize) < chains.len() && k.speed < speeds {
                let st = match st {
                    JobState::Done { .. } | JobState::Failed { .. } => st,
                    JobState::Ready { attempts } => JobState::Ready { attempts },
                    // A lease of the previous run is void. It does not count as an attempt (the job
                    // did not fail; the coordinator stopped), and its holder may take it back.
                    JobState::Leased {
                        worker, attempt, ..
                    } => {
                        s.lease_ended(k, worker);
                        JobState::Ready {
                            attempts: attempt.saturating_sub(1),
                        }
                    }
                    JobState::Waiting | JobState::Skipped => JobState::Waiting,
                };
                // A record with a result or an attempt stays released (a voided lease is not an
                // attempt: counting it made the releases depend on the restarts).
                if !matches!(st, JobState::Waiting | JobState::Ready { attempts: 0 }) {
                    touched.push(chains[k.chain as usize]);
                }
                s.set(k, st);
            }
        }
        s.adaptive_restore_releases(&touched);
        if let Some(a) = s.adaptive.as_mut() {
            a.held_chains = chains
                .iter()
                .filter(|(sc, r)| *r >= a.scenarios[*sc as usize].released)
                .count();
        }
        for chain in 0..chains.len() as u32 {
            let (sc, r) = chains[chain as usize];
            let held = s.is_held(sc, r);
            for sp in 0..speeds {
                let k = JobKey { chain, speed: sp };
                // Without early stopping every open rung is ready; with it, the walk below releases one.
                let (attempts, ready) = match s.job(k) {
                    Some(JobState::Ready { attempts }) => (Some(attempts), true),
                    Some(JobState::Waiting) => (Some(0), false),
                    _ => (None, false),
                };
                if let Some(attempts) = attempts {
                    if held {
                        // Held back by the adaptive design: keep the attempts for its release.
                        s.set(k, JobState::Waiting);
                        if attempts > 0 {
                            s.restored_attempts.insert(k, attempts);
                        }
                    } else if !policy.stop_at_first_accident {
                        s.set(k, JobState::Ready { attempts });
                        s.push_ready(k);
                    } else if attempts > 0 || ready {
                        // Keep the attempt count, but let the ladder decide whether it is released.
                        s.set(k, JobState::Waiting);
                        if attempts > 0 {
                            s.restored_attempts.insert(k, attempts);
                        }
                    }
                }
            }
            s.advance_ladder(chain);
        }
        for sc in 0..n_sc as u32 {
            s.adaptive_step(sc);
        }
        s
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
        let mut jobs = std::mem::take(&mut self.changed_jobs);
        if std::mem::take(&mut self.changed_all) {
            let n = self.speeds as usize;
            jobs = (0..self.jobs.len())
                .map(|i| JobKey {
                    chain: (i / n) as u32,
                    speed: (i % n) as u16,
                })
                .collect();
        }
        (jobs, std::mem::take(&mut self.changed_chains))
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::testing::{none, policy};
    use crate::scheduler::*;

    #[test]
    fn a_voided_lease_keeps_no_held_record_released() {
        // Adaptive, pilot 2 of at most 4 records: record 3 was leased (attempt 1) when the
        // coordinator stopped. The restart voids the lease, which is not an attempt, so record 3 is
        // held again; and so it stays whatever the store kept of the voided lease (its holder while
        // the job is ready, nothing once a later restart left it waiting). Record 3 was released
        // after the first restart and held after the second, before.
        let plan = AdaptivePlan {
            rule: wvbi_core::config::AdaptiveRecords {
                pilot: 2,
                target_w95: 0.3,
                max: 4,
                rule: wvbi_core::stats::RecordsRule::Eq9,
            },
            speeds_kmh: vec![20.0, 40.0],
            seeds: vec![7],
            replicates: 100,
        };
        let chains: Vec<(u32, u64)> = (0..4).map(|r| (0, r)).collect();
        let k = JobKey { chain: 3, speed: 0 };
        let stored = [
            vec![(
                k,
                JobState::Leased {
                    worker: 4,
                    attempt: 1,
                    deadline: 9,
                },
            )],
            vec![(k, JobState::Ready { attempts: 0 })],
            vec![],
        ];
        for known in stored {
            let s = Scheduler::restore_adaptive(
                policy(true),
                vec![0],
                2,
                &chains,
                known.clone(),
                Some(plan.clone()),
            );
            assert_eq!(s.adaptive_status(0).unwrap().released, 2, "{known:?}");
            assert_eq!(s.state(k), Some(JobState::Waiting));
            assert_eq!(s.audit(), Ok(()));
        }
        // An attempt that counts keeps it released.
        let known = vec![(k, JobState::Ready { attempts: 1 })];
        let s = Scheduler::restore_adaptive(policy(true), vec![0], 2, &chains, known, Some(plan));
        assert_eq!(s.adaptive_status(0).unwrap().released, 4);
        assert_eq!(s.state(k), Some(JobState::Ready { attempts: 1 }));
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
        assert_eq!(
            r.counts(),
            StateCounts {
                waiting: 1,
                ready: 1,
                done: 3,
                skipped: 3,
                ..Default::default()
            }
        );
        assert_eq!(r.critical_speed(c1), Some(CriticalSpeed::Found(None)));
        let l = r.lease(2, 100, 5, &none());
        assert_eq!(l.len(), 1);
        // The lease the restart voided was not an attempt of the job: the next lease is attempt 1
        // again, and the voided lease's holder may still report it.
        assert_eq!((l[0].job, l[0].attempt), (JobKey { chain: 0, speed: 2 }, 1));
        assert!(r.may_report(l[0].job, 1) && r.may_report(l[0].job, 2));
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
            Some(JobState::Ready { attempts: 0 })
        );
    }
}
