//! The model: what the workers were told, and the rules of docs/farm.md that follow from it.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use wvbi_coordinator::store::StateKind;

/// How a job's latest lease, as the workers were told it, ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum End {
    /// Not ended: the worker holds it (until its deadline passes and an expiry runs).
    Live,
    /// Its deadline passed and an expiry ran: its holder may report late and take it back.
    Expired,
    /// A restart of the coordinator voided it: the same.
    Voided,
    /// Handed back, failed, or done: nobody may take it back.
    Released,
    Failed,
    Done,
    /// It ended by expiry or a restart, but a (later) restart no longer knows its holder.
    Forgotten,
}

/// A lease as its worker was told it.
#[derive(Debug, Clone, Copy)]
pub struct Grant {
    pub worker: u64,
    pub deadline: i64,
    pub end: End,
}

/// What the workers were told, across restarts of the coordinator.
#[derive(Default)]
pub struct Model {
    /// Per job: its latest lease as the workers were told it (a lease, or a heartbeat's adoption).
    pub latest: HashMap<u64, Grant>,
    /// Per job: the workers whose leases of it ended by expiry in this run of the coordinator (or,
    /// after a restart, its latest holder): they may report it late while it has no result.
    pub earlier: HashMap<u64, BTreeSet<u64>>,
    /// Per job: every worker ever given it.
    pub ever: HashMap<u64, BTreeSet<u64>>,
    /// The results that must be stored: job → (worker, attempt, η_G).
    pub stored: BTreeMap<u64, (u64, u32, f64)>,
    /// Worker id of each instance id registered.
    pub instances: HashMap<String, u64>,
    pub ids: BTreeSet<u64>,
}

impl Model {
    /// The worker holding `job` now, if any.
    pub fn live_holder(&self, job: u64) -> Option<u64> {
        self.latest
            .get(&job)
            .filter(|g| g.end == End::Live)
            .map(|g| g.worker)
    }

    /// Whether `worker` may take `job` back by a heartbeat (if it is ready): its latest lease was the
    /// worker's and ended by expiry or a restart.
    pub fn adoptable(&self, job: u64, worker: u64) -> bool {
        self.latest
            .get(&job)
            .is_some_and(|g| g.worker == worker && matches!(g.end, End::Expired | End::Voided))
    }

    /// Whether a result of `job` from `worker` must be accepted (if the job has none and its
    /// ladder released it): from its holder, or late from a worker whose lease of it expired.
    pub fn may_report(&self, job: u64, worker: u64) -> bool {
        self.live_holder(job) == Some(worker)
            || self.earlier.get(&job).is_some_and(|e| e.contains(&worker))
    }

    /// The coordinator ran its lease expiry at `now`.
    pub fn expire(&mut self, now: i64) {
        for (j, g) in self.latest.iter_mut() {
            if g.end == End::Live && g.deadline <= now {
                g.end = End::Expired;
                self.earlier.entry(*j).or_default().insert(g.worker);
            }
        }
    }

    /// `worker` was given `job` until `deadline` (a lease, or a heartbeat took it back).
    pub fn grant(&mut self, job: u64, worker: u64, deadline: i64) {
        self.latest.insert(
            job,
            Grant {
                worker,
                deadline,
                end: End::Live,
            },
        );
        self.ever.entry(job).or_default().insert(worker);
    }

    /// `job`'s latest lease ended so.
    pub fn end(&mut self, job: u64, end: End) {
        if let Some(g) = self.latest.get_mut(&job) {
            g.end = end;
        }
    }

    /// The coordinator restarted; `state` is each job's state when it stopped. Only each job's
    /// latest holder is known after it, and only if the job was leased or ready with that holder.
    pub fn restart(&mut self, state: &HashMap<u64, StateKind>) {
        self.earlier.clear();
        for (j, g) in self.latest.iter_mut() {
            let open = matches!(state.get(j), Some(StateKind::Leased | StateKind::Ready));
            match g.end {
                End::Live | End::Expired | End::Voided if open => {
                    if g.end == End::Live {
                        g.end = End::Voided;
                    }
                    self.earlier.entry(*j).or_default().insert(g.worker);
                }
                End::Live | End::Expired | End::Voided => g.end = End::Forgotten,
                _ => {}
            }
        }
    }
}
