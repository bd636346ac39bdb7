//! The random events of the first phase, and the honest workers of the second.

use rand::Rng;
use wvbi_coordinator::store::CampaignStore;
use wvbi_proto::v1 as pb;

use crate::campaign::{result_of, FORGED_ETA};
use crate::err;
use crate::sim::Sim;

impl Sim {
    // -- the phases -------------------------------------------------------------------------------

    /// A worker at random (none when all are lost).
    pub fn pick_worker(&mut self) -> Option<usize> {
        (!self.workers.is_empty()).then(|| self.rng.random_range(0..self.workers.len()))
    }

    /// Up to `max` of the jobs worker `wi` holds, at random.
    pub fn pick_held(&mut self, wi: usize, max: usize) -> Vec<pb::Job> {
        let held: Vec<pb::Job> = self.workers[wi].held.values().cloned().collect();
        let n = self.rng.random_range(0..=max.min(held.len()));
        let mut out = Vec::new();
        for _ in 0..n {
            let j = held[self.rng.random_range(0..held.len())].clone();
            if !out.iter().any(|x: &pb::Job| x.job_id == j.job_id) {
                out.push(j);
            }
        }
        out
    }

    /// η_G a worker reports for a job: the job's, if the worker was ever given it (it ran it);
    /// otherwise a forged value.
    pub fn eta_from(&self, job: u64, worker: Option<u64>) -> f64 {
        match (self.info(job), worker) {
            (Some(i), Some(w)) if self.model.ever.get(&job).is_some_and(|e| e.contains(&w)) => {
                i.eta
            }
            _ => FORGED_ETA,
        }
    }

    /// Worker `wi` reports results of `jobs`, each with its job's η_G.
    pub async fn report_held(
        &mut self,
        wi: usize,
        jobs: Vec<pb::Job>,
        what: &str,
    ) -> Result<(), String> {
        let results = jobs
            .iter()
            .map(|j| result_of(j, self.info(j.job_id).map_or(FORGED_ETA, |i| i.eta)))
            .collect();
        self.report(wi, results, vec![], what).await
    }

    /// One event of the random phase.
    pub async fn random_event(&mut self) -> Result<(), String> {
        let roll = self.rng.random_range(0..100);
        let Some(wi) = self.pick_worker() else {
            self.add_worker();
            return Ok(());
        };
        match roll {
            0..18 => {
                let n = self.rng.random_range(1..=4);
                self.lease(wi, n).await?;
            }
            18..30 => {
                let forge = self.rng.random_bool(0.3);
                self.heartbeat(wi, forge).await?;
            }
            30..46 => {
                let jobs = self.pick_held(wi, 3);
                if !jobs.is_empty() {
                    self.report_held(wi, jobs, "report").await?;
                }
            }
            46..50 => {
                let w = &self.workers[wi];
                if !w.reported.is_empty() {
                    let job = w.reported[self.rng.random_range(0..w.reported.len())].clone();
                    self.report_held(wi, vec![job], "duplicate").await?;
                }
            }
            50..53 => {
                // A job another worker holds.
                let others: Vec<pb::Job> = self
                    .workers
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != wi)
                    .flat_map(|(_, w)| w.held.values().cloned())
                    .collect();
                if !others.is_empty() {
                    let job = others[self.rng.random_range(0..others.len())].clone();
                    let eta = self.eta_from(job.job_id, self.workers[wi].id);
                    self.report(wi, vec![result_of(&job, eta)], vec![], "wrong worker")
                        .await?;
                }
            }
            53..56 => {
                let j = self.rng.random_range(1..=self.jobs.len() as u64);
                if let Some(job) = self.job_message(j) {
                    let eta = self.eta_from(j, self.workers[wi].id);
                    self.report(wi, vec![result_of(&job, eta)], vec![], "any job")
                        .await?;
                }
            }
            56..60 => {
                let jobs = self.pick_held(wi, 2);
                let failures = jobs
                    .iter()
                    .map(|j| pb::JobFailure {
                        job_id: j.job_id,
                        attempt: if self.rng.random_bool(0.9) {
                            j.attempt
                        } else {
                            j.attempt.saturating_sub(1)
                        },
                        error: "simulated failure".into(),
                        retryable: self.rng.random_bool(0.7),
                    })
                    .collect::<Vec<_>>();
                if !failures.is_empty() {
                    self.report(wi, vec![], failures, "failure").await?;
                }
            }
            60..63 => {
                let mut names: Vec<u64> = self.pick_held(wi, 3).iter().map(|j| j.job_id).collect();
                if self.rng.random_bool(0.3) {
                    names.push(self.rng.random_range(1..=self.jobs.len() as u64));
                }
                if !names.is_empty() {
                    self.release(wi, names).await?;
                }
            }
            63..75 => {
                let ms = self.rng.random_range(1..=300);
                self.advance(ms);
            }
            75..80 => {
                let ms = self.lease_ms + self.rng.random_range(0..=1500);
                self.advance(ms);
            }
            80..84 => self.tick().await?,
            84..86 => self.restart(false).await?,
            86..87 => {
                let extend = !self.extended && self.rng.random_bool(0.7);
                self.restart(extend).await?;
            }
            87..89 => {
                // The worker process dies: what it ran is lost; its identity is never seen again.
                let w = self.workers.remove(wi);
                self.log(format!("worker {wi} (w{:?}) lost", w.id));
            }
            89..91 => {
                if self.workers.len() < 4 {
                    self.add_worker();
                }
            }
            91..94 => {
                self.register(wi).await?;
            }
            94..95 => {
                let r = self
                    .store
                    .request_retry_failed()
                    .await
                    .map_err(err("retry request"))?;
                self.shared
                    .handle_requests()
                    .await
                    .map_err(err("requests"))?;
                self.log(format!("retry --failed: {r:?}"));
                if r.is_some() && self.extended {
                    self.retried_after_extension = true;
                }
            }
            _ => {
                let jobs = self.lease(wi, 2).await?;
                self.check().await?;
                if !jobs.is_empty() {
                    self.report_held(wi, jobs, "report").await?;
                }
            }
        }
        Ok(())
    }

    /// Honest workers, no faults: every step lets leases expire, then each worker heartbeats,
    /// reports what it holds, leases and reports at once. The campaign must finish within one step
    /// per job (and a few more).
    pub async fn honest(&mut self) -> Result<usize, String> {
        if self.workers.is_empty() {
            self.add_worker();
        }
        let bound = self.jobs.len() + 3;
        for step in 0..bound {
            if self.shared.lock().sched.finished() {
                let jobs = self.lease(0, 4).await?;
                self.check().await?;
                ensure!(jobs.is_empty(), "jobs leased after the campaign finished");
                return Ok(step);
            }
            self.advance(self.lease_ms + 1);
            self.tick().await?;
            self.check().await?;
            for wi in 0..self.workers.len() {
                if !self.workers[wi].held.is_empty() {
                    self.heartbeat(wi, false).await?;
                    self.check().await?;
                    let jobs: Vec<pb::Job> = self.workers[wi].held.values().cloned().collect();
                    if !jobs.is_empty() {
                        self.report_held(wi, jobs, "report").await?;
                        self.check().await?;
                    }
                }
                let jobs = self.lease(wi, 4).await?;
                self.check().await?;
                if !jobs.is_empty() {
                    self.report_held(wi, jobs, "report").await?;
                    self.check().await?;
                }
            }
        }
        let counts = self.shared.counts();
        Err(format!(
            "the campaign did not finish in {bound} steps of honest workers: {counts:?}, {} held",
            self.shared.held_jobs()
        ))
    }
}
