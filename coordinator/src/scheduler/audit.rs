//! A check of the scheduler's own bookkeeping, for tests: the indexes it keeps beside the job table
//! (ready index, lease deadlines, counts by state, held chains) must say what the job table says. A
//! simulation of the farm (`coordinator/tests/scheduler_sim/`) runs it after every event.

use std::collections::BTreeSet;

use super::{JobKey, JobState, Scheduler, StateCounts};

impl Scheduler {
    /// Checks that the scheduler's indexes agree with its job table: every job in the ready index is
    /// ready (so no leased or finished job can be handed out again), every ready job is in it and
    /// none is of a record the adaptive design holds back, every leased job has exactly its deadline
    /// in the deadline index and nothing else is there, no attempt count exceeds `max_attempts`, and
    /// the counts by state and of held chains are those of the table. The first disagreement found,
    /// described.
    #[doc(hidden)]
    pub fn audit(&self) -> Result<(), String> {
        let n = self.speeds as usize;
        let mut counts = StateCounts::default();
        let mut ready = BTreeSet::new();
        let mut deadlines = BTreeSet::new();
        let cap = self.policy.max_attempts;
        for i in 0..self.jobs.len() {
            let k = JobKey {
                chain: (i / n.max(1)) as u32,
                speed: (i % n.max(1)) as u16,
            };
            let st = &self.job(k).unwrap_or(JobState::Waiting);
            counts.add(st.kind(), 1);
            let (sc, r) = self.chains[k.chain as usize];
            match st {
                JobState::Ready { attempts } => {
                    if *attempts >= cap {
                        return Err(format!(
                            "job {k:?} is ready after {attempts} attempts (max {cap})"
                        ));
                    }
                    if self.is_held(sc, r) {
                        return Err(format!(
                            "job {k:?} is ready, but its record is held back by the adaptive design"
                        ));
                    }
                    ready.insert(self.ready_job(k));
                }
                JobState::Leased {
                    attempt, deadline, ..
                } => {
                    if *attempt > cap || *attempt == 0 {
                        return Err(format!(
                            "job {k:?} is leased under attempt {attempt} (max {cap})"
                        ));
                    }
                    deadlines.insert((*deadline, k));
                }
                JobState::Failed { attempts, .. } if *attempts > cap => {
                    return Err(format!(
                        "job {k:?} is parked after {attempts} attempts (max {cap})"
                    ));
                }
                _ => {}
            }
        }
        if counts != self.counts {
            return Err(format!(
                "counts by state {:?}, the job table has {counts:?}",
                self.counts
            ));
        }
        let indexed: BTreeSet<_> = self.ready.iter().collect();
        if let Some(j) = indexed.difference(&ready).next() {
            let st = self.chain(j.scenario, j.record).and_then(|chain| {
                self.job(JobKey {
                    chain,
                    speed: j.speed,
                })
            });
            return Err(format!("the ready index holds {j:?}, whose job is {st:?}"));
        }
        if let Some(j) = ready.difference(&indexed).next() {
            return Err(format!("ready job {j:?} is missing from the ready index"));
        }
        if let Some(d) = self.deadlines.symmetric_difference(&deadlines).next() {
            return Err(format!(
                "lease deadline {d:?}: the deadline index and the leased jobs disagree"
            ));
        }
        self.audit_ladders()?;
        if let Some(a) = &self.adaptive {
            let held = self
                .chains
                .iter()
                .filter(|(sc, r)| *r >= a.scenarios[*sc as usize].released)
                .count();
            if held != a.held_chains {
                return Err(format!(
                    "{} chains counted as held back, {held} are",
                    a.held_chains
                ));
            }
        }
        Ok(())
    }

    /// The ladders: a held chain waits whole; without early stopping nothing of a released chain
    /// waits; with it, a chain is safe up to its lowest rung without a safe result, which is open,
    /// parked or the first accident (never waiting: nothing would release it), and above that rung
    /// nothing is ready or leased, nor, above an accident, waiting.
    fn audit_ladders(&self) -> Result<(), String> {
        for (chain, &(sc, r)) in self.chains.iter().enumerate() {
            let states: Vec<JobState> = (0..self.speeds)
                .map(|speed| {
                    let k = JobKey {
                        chain: chain as u32,
                        speed,
                    };
                    self.job(k).unwrap_or(JobState::Waiting)
                })
                .collect();
            let st = |sp: u16| &states[sp as usize];
            let find = |f: &dyn Fn(&JobState) -> bool| (0..self.speeds).find(|sp| f(st(*sp)));
            if self.is_held(sc, r) {
                if let Some(sp) = find(&|j| !matches!(j, JobState::Waiting)) {
                    return Err(format!(
                        "chain {chain} is held back, but its rung {sp} is {:?}",
                        st(sp)
                    ));
                }
                continue;
            }
            if !self.policy.stop_at_first_accident {
                if let Some(sp) = find(&|j| matches!(j, JobState::Waiting | JobState::Skipped)) {
                    return Err(format!(
                        "chain {chain}: rung {sp} is {:?} without early stopping",
                        st(sp)
                    ));
                }
                continue;
            }
            let Some(low) = find(&|j| !matches!(j, JobState::Done { eta_g } if *eta_g < 1.0))
            else {
                continue;
            };
            if matches!(st(low), JobState::Waiting | JobState::Skipped) {
                return Err(format!(
                    "chain {chain}: its lowest rung without a safe result, {low}, is {:?}",
                    st(low)
                ));
            }
            let accident = matches!(st(low), JobState::Done { .. });
            for up in low + 1..self.speeds {
                match st(up) {
                    JobState::Ready { .. } | JobState::Leased { .. } => {
                        return Err(format!(
                            "chain {chain}: rung {up} is {:?} above rung {low}, which is {:?}",
                            st(up),
                            st(low)
                        ))
                    }
                    JobState::Waiting if accident => {
                        return Err(format!(
                            "chain {chain}: rung {up} waits above the first accident, rung {low}"
                        ))
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
}
