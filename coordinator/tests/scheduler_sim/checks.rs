//! The invariants checked after every event, and what a finished run leaves.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use wvbi_coordinator::scheduler::{AdaptiveStatus, CriticalSpeed, JobState};
use wvbi_coordinator::store::{CampaignStore, CriticalRecord, Filter, StateKind};
use wvbi_core::seeds::milli;

use crate::campaign::stored_eta;
use crate::model::End;
use crate::reference::{reference_vc, Vc};
use crate::sim::Sim;
use crate::{bump, coverage, err};

impl Sim {
    // -- the invariants ---------------------------------------------------------------------------

    /// Checks every invariant against the store and the scheduler.
    pub async fn check(&mut self) -> Result<(), String> {
        let all = Filter::default();
        let results = self.store.results(&all).await.map_err(err("results"))?;
        let states = self
            .store
            .ladder_states(&all)
            .await
            .map_err(err("states"))?;
        let critical = self
            .store
            .critical_speeds(&all)
            .await
            .map_err(err("critical speeds"))?;
        let f = self.shared.lock();
        f.sched.audit().map_err(|e| format!("scheduler: {e}"))?;
        // Each job in one state, the same in the store and the scheduler; leased to the worker that
        // was told so, and to no other.
        ensure!(
            states.len() == self.jobs.len(),
            "{} jobs stored, {} loaded",
            states.len(),
            self.jobs.len()
        );
        for s in &states {
            let j = s.job_id;
            let st = f
                .key(j)
                .and_then(|k| f.sched.state(k))
                .ok_or(format!("job {j} unknown to the scheduler"))?;
            ensure!(
                st.kind() == s.state,
                "job {j} is {} in the store but {} in the scheduler",
                s.state,
                st.kind()
            );
            let told = self.model.latest.get(&j);
            match st {
                JobState::Leased {
                    worker, deadline, ..
                } => ensure!(
                    told.is_some_and(|g| g.end == End::Live
                        && g.worker == worker
                        && g.deadline == deadline),
                    "job {j} is leased to w{worker} until {deadline}; the workers were told {told:?}"
                ),
                other => ensure!(
                    told.is_none_or(|g| g.end != End::Live),
                    "job {j} is {}, but w{} was told it holds it until {}",
                    other.kind(),
                    told.map_or(0, |g| g.worker),
                    told.map_or(0, |g| g.deadline)
                ),
            }
        }
        // Results: each stored once, none lost, none but those the rules accepted, each the job's.
        let mut ids = BTreeSet::new();
        let mut etas: HashMap<(u32, u64), BTreeMap<i64, f64>> = HashMap::new();
        let mut kmh: HashMap<(u32, u64, i64), f64> = HashMap::new();
        for r in &results {
            let j = r.job_id;
            ensure!(ids.insert(j), "job {j} has two stored results");
            let eta = stored_eta(r);
            let info = self.info(j).ok_or(format!("result of unknown job {j}"))?;
            let want = self.model.stored.get(&j);
            ensure!(
                want == Some(&(r.result.worker_id, r.result.attempt, eta)),
                "job {j}: stored result (w{}, attempt {}, η_G {eta}) but the accepted one is {want:?}",
                r.result.worker_id,
                r.result.attempt
            );
            ensure!(
                eta == info.eta,
                "job {j}: stored η_G {eta} is not the job's {}: a worker that never ran it was believed",
                info.eta
            );
            ensure!(
                self.model
                    .ever
                    .get(&j)
                    .is_some_and(|e| e.contains(&r.result.worker_id)),
                "job {j}: stored result of w{}, which was never given the job",
                r.result.worker_id
            );
            match f.key(j).and_then(|k| f.sched.state(k)) {
                Some(JobState::Done { eta_g }) if eta_g == eta => {}
                other => return Err(format!("job {j} has a stored result but is {other:?}")),
            }
            let sc = (r.scenario.scenario_id - 1) as u32;
            etas.entry((sc, r.record))
                .or_default()
                .insert(milli(r.speed), eta);
            kmh.insert((sc, r.record, milli(r.speed)), r.speed_kmh);
        }
        if let Some((j, _)) = self.model.stored.iter().find(|(j, _)| !ids.contains(j)) {
            return Err(format!(
                "the result of job {j} was acknowledged but is lost"
            ));
        }
        // V_c: the store's and the scheduler's are those of the documented rule on the stored ladder.
        let ladder = &self.built().ladder;
        let stored_vc: HashMap<(u32, u64), &CriticalRecord> = critical
            .iter()
            .map(|c| (((c.scenario.scenario_id - 1) as u32, c.record), c))
            .collect();
        ensure!(
            stored_vc.len() == critical.len(),
            "two V_c rows for one chain"
        );
        for (c, ch) in f.loaded.chains.iter().enumerate() {
            let key = (ch.scenario, ch.record);
            let want = reference_vc(ladder, etas.get(&key));
            let got = stored_vc.get(&key).map(|r| r.value);
            let ok = match (want, got) {
                (Vc::Undecided, None) => true,
                (Vc::Censored { top }, Some(v)) => {
                    v.censored && v.speed == Some(top) && v.first_accident_kmh.is_none()
                }
                (Vc::Zero { first_accident }, Some(v)) => {
                    !v.censored
                        && v.speed == Some(0.0)
                        && v.kmh == 0.0
                        && v.first_accident_kmh
                            == kmh.get(&(key.0, key.1, milli(first_accident))).copied()
                }
                (
                    Vc::At {
                        speed,
                        first_accident,
                    },
                    Some(v),
                ) => {
                    !v.censored
                        && v.speed == Some(speed)
                        && v.kmh
                            == kmh
                                .get(&(key.0, key.1, milli(speed)))
                                .copied()
                                .unwrap_or(-1.0)
                        && v.first_accident_kmh
                            == kmh.get(&(key.0, key.1, milli(first_accident))).copied()
                }
                _ => false,
            };
            ensure!(
                ok,
                "chain {c} (scenario {}, record {}): the store's V_c {got:?}, the rule gives {want:?} \
                 from the ladder {:?}",
                key.0,
                key.1,
                etas.get(&key)
            );
            let mem = match f.sched.critical_speed(c as u32) {
                None => Vc::Undecided,
                Some(CriticalSpeed::Censored) => Vc::Censored {
                    top: *ladder.last().unwrap(),
                },
                Some(CriticalSpeed::Found(None)) => Vc::Zero {
                    first_accident: ladder[0],
                },
                Some(CriticalSpeed::Found(Some(r))) => Vc::At {
                    speed: ladder[r as usize],
                    first_accident: ladder[r as usize + 1],
                },
            };
            ensure!(
                mem == want,
                "chain {c}: the scheduler's V_c {mem:?}, the rule gives {want:?}"
            );
        }
        // Adaptive designs: released records only grow (within a campaign), results only of them.
        for sc in 0..self.released.len() {
            let Some(a) = f.sched.adaptive_status(sc as u32) else {
                continue;
            };
            ensure!(
                a.released >= self.released[sc],
                "scenario {sc} released {} records, earlier {}",
                a.released,
                self.released[sc]
            );
            if a.released > self.released[sc] && self.released[sc] > 0 {
                bump(&coverage().adaptive_growth, 1);
            }
            self.released[sc] = a.released;
        }
        for r in &results {
            let info = self.info(r.job_id).unwrap();
            if let Some(a) = f.sched.adaptive_status(info.scenario) {
                ensure!(
                    info.record < a.released,
                    "job {} of record {} has a result, but scenario {} released only {}",
                    r.job_id,
                    info.record,
                    info.scenario,
                    a.released
                );
            }
        }
        Ok(())
    }

    /// After the campaign finished: every chain is decided unless one of its rungs is parked as
    /// failed, and the store says so too.
    pub async fn finished_checks(&mut self) -> Result<(), String> {
        let counts = self.store.state_counts().await.map_err(err("counts"))?;
        ensure!(
            counts.ready == 0 && counts.leased == 0,
            "finished with jobs ready or leased: {counts:?}"
        );
        bump(&coverage().parked, counts.failed as u64);
        let states = self
            .store
            .ladder_states(&Filter::default())
            .await
            .map_err(err("states"))?;
        let state: HashMap<u64, StateKind> = states.iter().map(|s| (s.job_id, s.state)).collect();
        let f = self.shared.lock();
        for (c, ch) in f.loaded.chains.iter().enumerate() {
            if f.sched.critical_speed(c as u32).is_some() {
                continue;
            }
            let held = f
                .sched
                .adaptive_status(ch.scenario)
                .is_some_and(|a| ch.record >= a.released);
            let parked = self.by_chain[c]
                .iter()
                .any(|j| state.get(j) == Some(&StateKind::Failed));
            ensure!(
                held || parked,
                "chain {c} is undecided at the end, though no rung of it is parked"
            );
        }
        Ok(())
    }

    /// What a run leaves: each job's result, each chain's V_c, each scenario's adaptive state.
    pub async fn outcome(&self) -> Result<Outcome, String> {
        let results = self
            .store
            .results(&Filter::default())
            .await
            .map_err(err("results"))?;
        let critical = self
            .store
            .critical_speeds(&Filter::default())
            .await
            .map_err(err("critical"))?;
        let f = self.shared.lock();
        Ok(Outcome {
            results: results.iter().map(|r| (r.job_id, stored_eta(r))).collect(),
            critical: critical
                .iter()
                .map(|c| {
                    (
                        c.scenario.scenario_id,
                        c.record,
                        c.value.speed,
                        c.value.censored,
                    )
                })
                .collect(),
            adaptive: (0..self.released.len() as u32)
                .map(|sc| f.sched.adaptive_status(sc))
                .collect(),
        })
    }
}

/// What a run computed: results, V_c of every chain, adaptive states.
#[derive(Debug, PartialEq)]
pub struct Outcome {
    pub results: Vec<(u64, f64)>,
    pub critical: Vec<(i64, u64, Option<f64>, bool)>,
    pub adaptive: Vec<Option<AdaptiveStatus>>,
}
