//! The calls of the simulated workers and the coordinator's restarts, each checked against the
//! rules as it is answered.

use std::collections::{BTreeSet, HashMap};

use rand::Rng;
use wvbi_coordinator::scheduler::{AdaptiveStatus, JobState};
use wvbi_coordinator::store::{CampaignStore, Filter, StateKind};
use wvbi_proto::tonic::{Code, Request};
use wvbi_proto::v1 as pb;
use wvbi_proto::Coordinator as _;

use crate::model::End;
use crate::sim::{Expect, Sim};
use crate::{bump, coverage, err};

impl Sim {
    // -- calls ------------------------------------------------------------------------------------

    /// Registers worker `wi` under its instance id; the same instance must get the same id.
    pub async fn register(&mut self, wi: usize) -> Result<u64, String> {
        let instance = self.workers[wi].instance.clone();
        let r = self
            .svc()
            .register(Request::new(pb::RegisterRequest {
                worker_name: format!("sim-{wi}"),
                hostname: "sim".into(),
                threads: 1,
                cache_mb: 0,
                solver_version: wvbi_core::SOLVER_VERSION.into(),
                cpu_features: vec![],
                instance_id: instance.clone(),
            }))
            .await
            .map_err(err("register"))?
            .into_inner();
        let id = r.worker_id;
        match self.model.instances.get(&instance) {
            Some(&old) => ensure!(
                old == id,
                "instance {instance} registered again and got id {id}, not its id {old}"
            ),
            None => ensure!(
                self.model.ids.insert(id),
                "a new instance got id {id}, which another worker has"
            ),
        }
        self.model.instances.insert(instance, id);
        let w = &mut self.workers[wi];
        w.id = Some(id);
        w.registered = true;
        self.log(format!("register worker {wi} → w{id}"));
        Ok(id)
    }

    /// The worker's id, registering it first if the coordinator that runs now does not know it (as a
    /// worker does when a call is refused with NOT_FOUND: sometimes the refusal is tried first).
    pub async fn id_of(&mut self, wi: usize) -> Result<u64, String> {
        let w = &self.workers[wi];
        if w.registered {
            return Ok(w.id.unwrap());
        }
        if let Some(id) = w.id {
            if self.rng.random_bool(0.3) {
                let r = self
                    .svc()
                    .lease_jobs(Request::new(pb::LeaseRequest {
                        worker_id: id,
                        max_jobs: 1,
                        held_wind_records: vec![],
                    }))
                    .await;
                ensure!(
                    matches!(&r, Err(s) if s.code() == Code::NotFound),
                    "a lease for w{id}, not registered with this coordinator, gave {r:?}"
                );
            }
        }
        self.register(wi).await
    }

    /// Worker `wi` leases up to `max` jobs; each lease is checked against the rules.
    pub async fn lease(&mut self, wi: usize, max: u32) -> Result<Vec<pb::Job>, String> {
        let id = self.id_of(wi).await?;
        let held_wind_records: Vec<pb::WindRecordKey> = if self.rng.random_bool(0.5) {
            self.workers[wi]
                .held
                .values()
                .filter_map(|j| j.wind_record)
                .collect()
        } else {
            vec![]
        };
        let now = self.now();
        let r = self
            .svc()
            .lease_jobs(Request::new(pb::LeaseRequest {
                worker_id: id,
                max_jobs: max,
                held_wind_records,
            }))
            .await
            .map_err(err("lease"))?
            .into_inner();
        self.model.expire(now);
        let ids: Vec<u64> = r.jobs.iter().map(|j| j.job_id).collect();
        self.log(format!(
            "lease w{id} max {max}: {ids:?}{}",
            if r.campaign_complete {
                " (complete)"
            } else {
                ""
            }
        ));
        ensure!(
            r.jobs.len() <= max as usize,
            "{} jobs leased, max {max}",
            r.jobs.len()
        );
        let cap = self.shape.max_attempts;
        let adaptive: Vec<Option<AdaptiveStatus>> = {
            let f = self.shared.lock();
            ensure!(
                !r.campaign_complete || (r.jobs.is_empty() && f.sched.finished()),
                "a lease said the campaign is complete while it is not"
            );
            (0..self.released.len() as u32)
                .map(|sc| f.sched.adaptive_status(sc))
                .collect()
        };
        for job in &r.jobs {
            let j = job.job_id;
            let info = self.info(j).ok_or(format!("leased job {j} is unknown"))?;
            ensure!(
                (1..=cap).contains(&job.attempt),
                "job {j} leased under attempt {} (max {cap})",
                job.attempt
            );
            ensure!(
                r.lease_deadline_unix_ms == now + self.lease_ms,
                "lease deadline {} at {now}",
                r.lease_deadline_unix_ms
            );
            if let Some(h) = self.model.live_holder(j) {
                return Err(format!(
                    "job {j} leased to w{id} while w{h} holds it (lease until {})",
                    self.model.latest[&j].deadline
                ));
            }
            ensure!(
                !self.model.stored.contains_key(&j),
                "job {j} leased again after its result was stored"
            );
            if self.shape.stop_at_first_accident {
                for r in 0..info.rung {
                    let below = self.by_chain[info.chain as usize][r as usize];
                    let safe = self.model.stored.get(&below).is_some_and(|s| s.2 < 1.0);
                    ensure!(
                        safe,
                        "job {j} (rung {}) leased before rung {r} (job {below}) came back safe",
                        info.rung
                    );
                }
            }
            if let Some(a) = adaptive[info.scenario as usize] {
                ensure!(
                    info.record < a.released,
                    "job {j} of record {} leased, but scenario {} released {} records",
                    info.record,
                    info.scenario,
                    a.released
                );
            }
            self.model.grant(j, id, r.lease_deadline_unix_ms);
            self.workers[wi].held.insert(j, job.clone());
        }
        Ok(r.jobs)
    }

    /// Worker `wi` heartbeats what it holds (with `forge`, also jobs it may never have held).
    pub async fn heartbeat(&mut self, wi: usize, forge: bool) -> Result<(), String> {
        let id = self.id_of(wi).await?;
        let mut names: BTreeSet<u64> = self.workers[wi].held.keys().copied().collect();
        if forge {
            // Jobs it may never have held (and one that does not exist).
            for _ in 0..self.rng.random_range(1..=2) {
                names.insert(self.rng.random_range(1..=self.jobs.len() as u64));
            }
            if self.rng.random_bool(0.2) {
                names.insert(self.jobs.len() as u64 + 5);
            }
        }
        let now = self.now();
        let r = self
            .svc()
            .heartbeat(Request::new(pb::HeartbeatRequest {
                worker_id: id,
                job_ids: names.iter().copied().collect(),
            }))
            .await
            .map_err(err("heartbeat"))?
            .into_inner();
        self.model.expire(now);
        let cancelled: BTreeSet<u64> = r.cancelled_job_ids.iter().copied().collect();
        self.log(format!(
            "heartbeat w{id} {names:?}: cancelled {cancelled:?}"
        ));
        ensure!(
            r.lease_deadline_unix_ms == now + self.lease_ms,
            "heartbeat deadline {} at {now}",
            r.lease_deadline_unix_ms
        );
        let mut adopted = Vec::new();
        {
            let f = self.shared.lock();
            for &j in &names {
                let Some(k) = f.key(j) else {
                    ensure!(cancelled.contains(&j), "unknown job {j} not cancelled");
                    continue;
                };
                let st = f.sched.state(k);
                let mine = self.model.live_holder(j) == Some(id);
                let adoptable = self.model.adoptable(j, id);
                if cancelled.contains(&j) {
                    ensure!(
                        !mine,
                        "heartbeat of w{id} cancelled job {j}, which it holds"
                    );
                    ensure!(
                        !(adoptable && matches!(st, Some(JobState::Ready { .. }))),
                        "heartbeat of w{id} did not take back job {j}, ready, whose latest lease \
                         was its own and ended by expiry or a restart"
                    );
                } else {
                    ensure!(
                        mine || adoptable,
                        "heartbeat of w{id} took job {j}, which it does not hold and whose latest \
                         lease was not its own that ended by expiry or a restart (latest: {:?})",
                        self.model.latest.get(&j)
                    );
                    match st {
                        Some(JobState::Leased {
                            worker, deadline, ..
                        }) if worker == id && deadline == r.lease_deadline_unix_ms => {}
                        other => {
                            return Err(format!(
                                "heartbeat of w{id} kept job {j}, which is {other:?}"
                            ))
                        }
                    }
                    if !mine {
                        adopted.push((j, f.job_message(k, 1)));
                    }
                }
            }
        }
        bump(&coverage().adoptions, adopted.len() as u64);
        for &j in &names {
            if cancelled.contains(&j) {
                self.workers[wi].held.remove(&j);
            } else {
                self.model.grant(j, id, r.lease_deadline_unix_ms);
            }
        }
        for (j, msg) in adopted {
            self.workers[wi].held.entry(j).or_insert(msg);
        }
        Ok(())
    }

    /// Reports results (`eta` per job, or the job's own) and failures from worker `wi`, and checks
    /// the answer against what the rules say of each.
    pub async fn report(
        &mut self,
        wi: usize,
        results: Vec<pb::JobResult>,
        failures: Vec<pb::JobFailure>,
        what: &str,
    ) -> Result<(), String> {
        let id = self.id_of(wi).await?;
        let (expect, fail_ok) = {
            let f = self.shared.lock();
            let mut done = BTreeSet::new();
            let mut expect = Vec::new();
            for x in &results {
                let j = x.job_id;
                let e = match f.key(j).and_then(|k| f.sched.state(k)) {
                    None => Expect::Refused,
                    Some(_) if self.model.stored.contains_key(&j) || done.contains(&j) => {
                        Expect::Duplicate
                    }
                    Some(JobState::Waiting | JobState::Skipped) => {
                        let chain = self.info(j).map(|i| i.chain);
                        let other = results.iter().any(|y| {
                            y.job_id != j && self.info(y.job_id).map(|i| i.chain) == chain
                        });
                        if other {
                            Expect::Either
                        } else {
                            Expect::Refused
                        }
                    }
                    Some(_) if self.model.may_report(j, id) => {
                        done.insert(j);
                        Expect::Accepted
                    }
                    Some(_) => Expect::Refused,
                };
                expect.push(e);
            }
            let fail_ok: Vec<bool> = failures
                .iter()
                .map(|x| {
                    f.key(x.job_id)
                        .is_some_and(|k| f.sched.holds(k, id, x.attempt))
                })
                .collect();
            (expect, fail_ok)
        };
        let late: Vec<bool> = results
            .iter()
            .map(|x| self.model.live_holder(x.job_id) != Some(id))
            .collect();
        let r = self
            .svc()
            .report_results(Request::new(pb::ReportRequest {
                worker_id: id,
                results: results.clone(),
                failures: failures.clone(),
            }))
            .await
            .map_err(err("report"))?
            .into_inner();
        self.log(format!(
            "{what} w{id}: results {:?} failures {:?} → accepted {}, duplicates {}, refused {:?}",
            results
                .iter()
                .zip(&expect)
                .map(|(x, e)| (x.job_id, x.deck_eta_g.map(|m| m.value), *e))
                .collect::<Vec<_>>(),
            failures
                .iter()
                .map(|x| (x.job_id, x.attempt, x.retryable))
                .collect::<Vec<_>>(),
            r.accepted,
            r.duplicates,
            r.rejected_job_ids
        ));
        // Which of the uncertain ones were taken: the store says.
        let either: BTreeSet<u64> = if expect.contains(&Expect::Either) {
            let stored = self
                .store
                .results(&Filter::default())
                .await
                .map_err(err("results"))?;
            stored
                .iter()
                .filter(|s| s.result.worker_id == id && !self.model.stored.contains_key(&s.job_id))
                .map(|s| s.job_id)
                .collect()
        } else {
            BTreeSet::new()
        };
        let mut accepted = 0;
        let mut duplicates = 0;
        let mut refused = Vec::new();
        for ((x, e), late) in results.iter().zip(&expect).zip(&late) {
            let take = match e {
                Expect::Accepted => true,
                Expect::Either => either.contains(&x.job_id),
                Expect::Duplicate => {
                    duplicates += 1;
                    false
                }
                Expect::Refused => {
                    refused.push(x.job_id);
                    false
                }
            };
            if *e == Expect::Either && !take {
                refused.push(x.job_id);
            }
            if take {
                accepted += 1;
                let eta = x.deck_eta_g.map_or(f64::NAN, |m| m.value);
                self.model.stored.insert(x.job_id, (id, x.attempt, eta));
                self.model.end(x.job_id, End::Done);
                self.model.earlier.remove(&x.job_id);
                if *late {
                    bump(&coverage().late_accepted, 1);
                }
            }
        }
        for (x, ok) in failures.iter().zip(&fail_ok) {
            if *ok {
                accepted += 1;
                self.model.end(x.job_id, End::Failed);
            } else {
                refused.push(x.job_id);
            }
        }
        bump(&coverage().duplicates, duplicates);
        bump(&coverage().refused, refused.len() as u64);
        let mut got = r.rejected_job_ids.clone();
        got.sort_unstable();
        refused.sort_unstable();
        ensure!(
            (r.accepted, r.duplicates, &got) == (accepted, duplicates as u32, &refused),
            "{what} from w{id}: accepted {}, duplicates {}, refused {:?}; the rules say accepted \
             {accepted}, duplicates {duplicates}, refused {refused:?} (expected per result: {:?})",
            r.accepted,
            r.duplicates,
            r.rejected_job_ids,
            expect
        );
        let w = &mut self.workers[wi];
        for x in &results {
            if let Some(job) = w.held.remove(&x.job_id) {
                w.reported.push(job);
            }
        }
        for x in &failures {
            w.held.remove(&x.job_id);
        }
        Ok(())
    }

    /// Worker `wi` hands back `names`: only its own leases are released.
    pub async fn release(&mut self, wi: usize, names: Vec<u64>) -> Result<(), String> {
        let id = self.id_of(wi).await?;
        let mine: Vec<u64> = {
            let f = self.shared.lock();
            names
                .iter()
                .copied()
                .collect::<BTreeSet<u64>>()
                .into_iter()
                .filter(|j| {
                    matches!(f.key(*j).and_then(|k| f.sched.state(k)),
                        Some(JobState::Leased { worker, .. }) if worker == id)
                })
                .collect()
        };
        let r = self
            .svc()
            .release_jobs(Request::new(pb::ReleaseRequest {
                worker_id: id,
                job_ids: names.clone(),
            }))
            .await
            .map_err(err("release"))?
            .into_inner();
        self.log(format!("release w{id} {names:?}: {}", r.released));
        ensure!(
            r.released as usize == mine.len(),
            "released {} of {names:?}; w{id} held {mine:?}",
            r.released
        );
        for j in mine {
            self.model.end(j, End::Released);
        }
        for j in names {
            self.workers[wi].held.remove(&j);
        }
        Ok(())
    }

    /// The coordinator's periodic lease expiry.
    pub async fn tick(&mut self) -> Result<(), String> {
        let now = self.now();
        self.shared.tick().await.map_err(err("tick"))?;
        self.model.expire(now);
        self.log("tick".into());
        Ok(())
    }

    /// Stops the coordinator and starts a new one on the same store (with the extended campaign:
    /// the campaign grows), as a crash and `wvbi serve` again would.
    pub async fn restart(&mut self, extend: bool) -> Result<(), String> {
        let (state, adaptive) = {
            let f = self.shared.lock();
            let state: HashMap<u64, StateKind> = (1..=self.jobs.len() as u64)
                .filter_map(|j| Some((j, f.sched.state(f.key(j)?)?.kind())))
                .collect();
            let adaptive: Vec<Option<AdaptiveStatus>> = (0..self.released.len() as u32)
                .map(|sc| f.sched.adaptive_status(sc))
                .collect();
            (state, adaptive)
        };
        if extend {
            self.extended = true;
        }
        self.shared = Self::coordinator(&self.store, self.built(), &self.clock, extend).await?;
        self.model.restart(&state);
        for w in &mut self.workers {
            w.registered = false;
        }
        self.index_jobs()?;
        self.log(format!(
            "{} ({} jobs)",
            if extend { "extension" } else { "restart" },
            self.jobs.len()
        ));
        if extend || std::mem::take(&mut self.retried_after_extension) {
            bump(&coverage().extensions, extend as u64);
            bump(&coverage().restarts, !extend as u64);
            // The design's released records are re-derived from the new ladder; start again.
            self.released.iter_mut().for_each(|r| *r = 0);
        } else {
            bump(&coverage().restarts, 1);
            let f = self.shared.lock();
            for (sc, before) in adaptive.iter().enumerate() {
                let after = f.sched.adaptive_status(sc as u32);
                ensure!(
                    after == *before,
                    "scenario {sc}'s adaptive state changed across a restart: {before:?} → {after:?}"
                );
            }
        }
        Ok(())
    }
}
