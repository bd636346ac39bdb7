//! Adaptive records (`matrix.records = { pilot, target_w95, max }`, docs/physics.md §8.5): paper §4.1's
//! steps 1–3 run live. Every scenario runs its pilot; after the pilot, and again each time the scenario
//! gains a decided record, the records its V_c sample needs for Ŵ95 ≤ target are estimated from all its
//! records so far, and records are released up to that need, never beyond `max`.
//!
//! **Determinism.** The estimate after k records uses records 0..k only (the decided *prefix*), and it
//! is made at every k in turn, whatever the order in which results arrive. So which records a scenario
//! runs is a function of the V_c of its records alone: the same on any number of workers, after any
//! retry or restart (a restored scheduler walks the prefixes again and reaches the same releases), and
//! the records are always 0..n, a prefix of the fixed-N campaign's (same seeds), so the two compare row
//! for row. Records released on an earlier, larger estimate are kept and run: nothing computed is
//! dropped, and the final estimate is made on every released record.
//!
//! **The estimate** at k records is the bootstrap of Eq. 7 at N_r = k (B resamples, the scenario's
//! seed, stream k: exactly the N_r = N row `wvbi results --stats` gives for a sample of k records), and
//! the need is `records_needed(k, Ŵ95, target, rule)` (Eq. 9 by default). A scenario whose mean V_c is 0
//! after the pilot is unsafe at every speed and stops there; one whose Ŵ95 is 0 (every record gives the
//! same V_c) needs no more records.
//!
//! Records beyond a scenario's released count are *held*: their jobs wait and are never leased, and a
//! campaign is finished when nothing but held jobs is left.

use serde::Serialize;
use wvbi_core::config::AdaptiveRecords;
use wvbi_core::stats::{bootstrap, records_needed, BootstrapOptions};

use super::{CriticalSpeed, JobKey, JobState, Scheduler};

/// What the scheduler needs to run an adaptive design.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptivePlan {
    pub rule: AdaptiveRecords,
    /// V_c of each rung, km/h, ascending (what a decided chain's V_c is, as the store keeps it).
    pub speeds_kmh: Vec<f64>,
    /// Bootstrap seed of each scenario (`wvbi_core::seeds::scenario_seed`).
    pub seeds: Vec<u64>,
    /// Resamples of the estimate (B; 1000, like `wvbi results --stats`).
    pub replicates: usize,
}

/// Where an adaptive scenario stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AdaptiveStage {
    /// Its pilot is not decided yet.
    Pilot,
    /// More records are released than decided: it runs towards its need.
    Growing,
    /// Mean V_c 0 after the pilot: unsafe at every speed, stopped at the pilot.
    UnsafeAtEverySpeed,
    /// Ŵ95 was under the target after the pilot: stopped there.
    UnderTarget,
    /// Every released record is decided and the need is met.
    ReachedNeed,
    /// Its need is above `max`: run to `max`, flagged.
    CappedAtMax,
}

impl AdaptiveStage {
    /// The stage's name in the store and in `wvbi status`.
    pub fn as_str(self) -> &'static str {
        match self {
            AdaptiveStage::Pilot => "pilot",
            AdaptiveStage::Growing => "growing",
            AdaptiveStage::UnsafeAtEverySpeed => "unsafe_at_every_speed",
            AdaptiveStage::UnderTarget => "under_target",
            AdaptiveStage::ReachedNeed => "reached_need",
            AdaptiveStage::CappedAtMax => "capped_at_max",
        }
    }

    /// The stage of a stored name.
    pub fn parse(s: &str) -> Option<AdaptiveStage> {
        [
            AdaptiveStage::Pilot,
            AdaptiveStage::Growing,
            AdaptiveStage::UnsafeAtEverySpeed,
            AdaptiveStage::UnderTarget,
            AdaptiveStage::ReachedNeed,
            AdaptiveStage::CappedAtMax,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
    }

    /// Whether the scenario will release no more records (unless the design changes).
    pub fn settled(self) -> bool {
        !matches!(self, AdaptiveStage::Pilot | AdaptiveStage::Growing)
    }
}

/// One adaptive scenario's state: its released records and the last estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AdaptiveStatus {
    /// Records released (0..released run; the rest are held).
    pub released: u64,
    /// Records of the decided prefix the last estimate used.
    pub evaluated: u64,
    /// Mean of the replicate means at N_r = evaluated, km/h (from the pilot on).
    pub mean_vc_kmh: Option<f64>,
    /// Ŵ95 at N_r = evaluated.
    pub w95_normalised: Option<f64>,
    /// Records the last estimate asked for (before the cap at `max`).
    pub need: Option<u64>,
    pub stage: AdaptiveStage,
}

/// The adaptive state of every scenario.
#[derive(Debug, Clone)]
pub(super) struct Adaptive {
    pub plan: AdaptivePlan,
    pub scenarios: Vec<AdaptiveStatus>,
    /// V_c (km/h) of each scenario's decided prefix.
    prefix: Vec<Vec<f64>>,
    /// Held chains (records at or beyond their scenario's released count).
    pub held_chains: usize,
    /// Scenarios whose status changed since the last drain.
    pub changed: Vec<u32>,
}

impl Adaptive {
    pub fn new(plan: AdaptivePlan, scenarios: usize) -> Adaptive {
        let first = AdaptiveStatus {
            released: plan.rule.pilot,
            evaluated: 0,
            mean_vc_kmh: None,
            w95_normalised: None,
            need: None,
            stage: AdaptiveStage::Pilot,
        };
        Adaptive {
            plan,
            scenarios: vec![first; scenarios],
            prefix: vec![Vec::new(); scenarios],
            held_chains: 0,
            changed: Vec::new(),
        }
    }

    /// V_c of a decided chain, km/h.
    fn vc_kmh(&self, c: CriticalSpeed) -> f64 {
        let sp = &self.plan.speeds_kmh;
        match c {
            CriticalSpeed::Found(Some(r)) => sp.get(r as usize).copied().unwrap_or(0.0),
            CriticalSpeed::Found(None) => 0.0,
            CriticalSpeed::Censored => sp.last().copied().unwrap_or(0.0),
        }
    }

    /// Estimates the need after `k` = the prefix's length and returns the new released count.
    fn estimate(&mut self, sc: usize) -> u64 {
        let rule = self.plan.rule;
        let sample = &self.prefix[sc];
        let k = sample.len();
        let st = &mut self.scenarios[sc];
        st.evaluated = k as u64;
        if (k as u64) < rule.pilot {
            st.stage = AdaptiveStage::Pilot;
            return st.released;
        }
        let options = BootstrapOptions {
            replicates: self.plan.replicates,
            min_records: k,
            max_records: Some(k),
            keep_replicates: false,
        };
        let point = bootstrap(sample, self.plan.seeds[sc], &options)
            .ok()
            .and_then(|c| c.points.into_iter().next());
        let Some(point) = point else {
            // A sample the bootstrap refuses (non-finite V_c) cannot be estimated: stop here.
            st.stage = AdaptiveStage::ReachedNeed;
            return st.released;
        };
        st.mean_vc_kmh = Some(point.mean);
        st.w95_normalised = point.w95_normalised;
        let need = match point.w95_normalised {
            // Mean 0 after the pilot: unsafe at every speed, no width to estimate from.
            None => {
                st.need = None;
                st.stage = AdaptiveStage::UnsafeAtEverySpeed;
                return st.released;
            }
            Some(w) => {
                records_needed(k, w, rule.target_w95, rule.rule).map_or(u64::MAX, |n| n as u64)
            }
        };
        st.need = Some(need);
        let released = st.released.max(need.min(rule.max));
        st.stage = if (k as u64) < released {
            AdaptiveStage::Growing
        } else if need > rule.max {
            AdaptiveStage::CappedAtMax
        } else if released == rule.pilot {
            AdaptiveStage::UnderTarget
        } else {
            AdaptiveStage::ReachedNeed
        };
        released
    }
}

impl Scheduler {
    /// Whether record `record` of scenario `sc` is held back by the adaptive design.
    pub(super) fn is_held(&self, sc: u32, record: u64) -> bool {
        self.adaptive
            .as_ref()
            .is_some_and(|a| record >= a.scenarios[sc as usize].released)
    }

    /// The adaptive state of scenario `sc`, if the campaign is adaptive.
    pub fn adaptive_status(&self, sc: u32) -> Option<AdaptiveStatus> {
        self.adaptive
            .as_ref()
            .and_then(|a| a.scenarios.get(sc as usize).copied())
    }

    /// Jobs held back by the adaptive design (counted as waiting; never leased).
    pub fn held_jobs(&self) -> usize {
        self.adaptive
            .as_ref()
            .map_or(0, |a| a.held_chains * self.speeds as usize)
    }

    /// Scenarios whose adaptive state changed since the last call.
    pub fn drain_adaptive(&mut self) -> Vec<u32> {
        let Some(a) = self.adaptive.as_mut() else {
            return Vec::new();
        };
        let mut v = std::mem::take(&mut a.changed);
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Walks scenario `sc`'s decided prefix from where the last estimate stopped, estimating the need
    /// at every new length, and releases the records the estimates ask for.
    pub(super) fn adaptive_step(&mut self, sc: u32) {
        let Some(mut a) = self.adaptive.take() else {
            return;
        };
        let s = sc as usize;
        let before = a.scenarios[s];
        loop {
            let k = a.prefix[s].len() as u64;
            if k >= a.scenarios[s].released {
                break;
            }
            let decided = self
                .chain_of
                .get(&(sc, k))
                .and_then(|c| self.critical.get(c))
                .copied();
            let Some(vc) = decided else { break };
            let v = a.vc_kmh(vc);
            a.prefix[s].push(v);
            let released = a.estimate(s);
            let st = &mut a.scenarios[s];
            if released > st.released {
                let quota = self.quota[s];
                let from = st.released;
                st.released = released;
                // Release the chains that exist (the store holds `max` per scenario).
                for r in from..released.min(quota) {
                    if let Some(&chain) = self.chain_of.get(&(sc, r)) {
                        a.held_chains -= 1;
                        self.release_chain(chain);
                    }
                }
            }
        }
        if a.scenarios[s] != before {
            a.changed.push(sc);
        }
        self.adaptive = Some(a);
    }

    /// Record `record` of scenario `sc` lost its V_c (its results were superseded): the decided prefix
    /// the estimates use ends before it, until it is decided again. Records already released stay
    /// released.
    pub(super) fn adaptive_forget(&mut self, sc: u32, record: u64) {
        let Some(a) = self.adaptive.as_mut() else {
            return;
        };
        if let Some(p) = a.prefix.get_mut(sc as usize) {
            if (record as usize) < p.len() {
                p.truncate(record as usize);
            }
        }
    }

    /// Releases a held chain: its lowest rung, or every rung without early stopping.
    fn release_chain(&mut self, chain: u32) {
        for sp in 0..self.speeds {
            if sp > 0 && self.policy.stop_at_first_accident {
                break;
            }
            let k = JobKey { chain, speed: sp };
            if let Some(JobState::Waiting) = self.job(k) {
                let attempts = self.restored_attempts.remove(&k).unwrap_or(0);
                self.set(k, JobState::Ready { attempts });
                self.push_ready(k);
            }
        }
    }

    /// Starts the adaptive state of a restored scheduler: every scenario releases its pilot, and at
    /// least every record that already has a result or an attempt (a design changed to need fewer keeps
    /// what ran).
    pub(super) fn adaptive_restore_releases(&mut self, touched: &[(u32, u64)]) {
        let Some(a) = self.adaptive.as_mut() else {
            return;
        };
        for &(sc, r) in touched {
            let st = &mut a.scenarios[sc as usize];
            st.released = st.released.max(r + 1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scheduler::testing::{none, policy};
    use crate::scheduler::*;
    use wvbi_core::stats::RecordsRule;

    /// A ladder of 4 rungs at 20, 40, 60, 80 km/h.
    fn plan(pilot: u64, target: f64, max: u64, scenarios: usize) -> AdaptivePlan {
        AdaptivePlan {
            rule: AdaptiveRecords {
                pilot,
                target_w95: target,
                max,
                rule: RecordsRule::Eq9,
            },
            speeds_kmh: vec![20.0, 40.0, 60.0, 80.0],
            seeds: (0..scenarios as u64).map(|s| 1000 + s).collect(),
            replicates: 1000,
        }
    }

    /// Runs every leased job with η_G from `eta(scenario, record, rung)` until nothing is left.
    fn run(s: &mut Scheduler, eta: impl Fn(u32, u64, u16) -> f64) -> usize {
        let mut ran = 0;
        for _ in 0..100_000 {
            let l = s.lease(1, 0, 3, &none());
            if l.is_empty() {
                break;
            }
            for x in l {
                let (sc, r) = s.chain_info(x.job.chain);
                s.complete(x.job, eta(sc, r, x.job.speed));
                ran += 1;
            }
        }
        ran
    }

    /// η_G of a chain whose first accident is at `first` (4: none).
    fn first_accident_at(first: u16, rung: u16) -> f64 {
        if rung >= first {
            1.5
        } else {
            0.5
        }
    }

    /// The need an estimate gives, computed by hand from the bootstrap at N_r = k.
    fn need_by_hand(sample: &[f64], seed: u64, target: f64) -> (f64, u64) {
        let k = sample.len();
        let o = BootstrapOptions {
            replicates: 1000,
            min_records: k,
            max_records: Some(k),
            keep_replicates: false,
        };
        let p = &bootstrap(sample, seed, &o).unwrap().points[0];
        let w = p.w95_normalised.unwrap();
        // Never below the records already run.
        (
            w,
            ((k as f64 * (w / target) * (w / target)).ceil() as u64).max(k as u64),
        )
    }

    #[test]
    fn each_scenario_stops_at_its_computed_need() {
        // Scenario 0: V_c alternates 20/60 km/h (wide): grows beyond its pilot of 4. Scenario 1: every
        // record censored at 80 (zero width): stops at the pilot. Scenario 2: fails at the lowest
        // speed: unsafe at every speed.
        let mut s = Scheduler::new_adaptive(
            policy(true),
            vec![0, 1, 2],
            vec![30; 3],
            4,
            plan(4, 0.5, 30, 3),
        );
        let first = |sc: u32, r: u64| match sc {
            0 => {
                if r.is_multiple_of(2) {
                    1
                } else {
                    3
                }
            }
            1 => 4,
            _ => 0,
        };
        run(&mut s, |sc, r, rung| first_accident_at(first(sc, r), rung));
        assert!(s.finished());
        let st: Vec<AdaptiveStatus> = (0..3).map(|sc| s.adaptive_status(sc).unwrap()).collect();
        assert_eq!(st[1].stage, AdaptiveStage::UnderTarget);
        assert_eq!((st[1].released, st[1].w95_normalised), (4, Some(0.0)));
        assert_eq!(st[2].stage, AdaptiveStage::UnsafeAtEverySpeed);
        assert_eq!((st[2].released, st[2].mean_vc_kmh), (4, Some(0.0)));
        // Scenario 0 ends at the first prefix length n whose own estimate asks for ≤ n records, with
        // every earlier estimate asking for less than n (the releases only grow).
        let sample: Vec<f64> = (0..30)
            .map(|r: u64| if r.is_multiple_of(2) { 20.0 } else { 60.0 })
            .collect();
        let mut released = 4;
        let mut k = 4;
        while k <= released {
            let (_, need) = need_by_hand(&sample[..k as usize], 1000, 0.5);
            released = released.max(need.min(30));
            if k == released {
                break;
            }
            k += 1;
        }
        assert!(released > 4, "the wide scenario grows beyond its pilot");
        assert_eq!(st[0].released, released);
        assert_eq!(st[0].evaluated, released);
        assert_eq!(st[0].stage, AdaptiveStage::ReachedNeed);
        let (w, need) = need_by_hand(&sample[..released as usize], 1000, 0.5);
        assert_eq!(st[0].w95_normalised, Some(w));
        assert_eq!(st[0].need, Some(need), "{:?} w {w}", st[0]);
        // Held records never run: the chains beyond each scenario's released count are untouched.
        for sc in 0..3u32 {
            for r in 0..30u64 {
                let c = s.chain(sc, r).unwrap();
                let st0 = s.state(JobKey { chain: c, speed: 0 }).unwrap();
                let held = r >= st[sc as usize].released;
                assert_eq!(matches!(st0, JobState::Waiting), held, "{sc} {r}");
            }
        }
        assert_eq!(
            s.held_jobs(),
            (0..3)
                .map(|i| (30 - st[i].released) as usize * 4)
                .sum::<usize>()
        );
        // The same wide scenario with a tiny target: run to max and flagged.
        let mut c =
            Scheduler::new_adaptive(policy(true), vec![0], vec![30], 4, plan(4, 0.01, 30, 1));
        let ran = run(&mut c, |_, r, rung| first_accident_at(first(0, r), rung));
        let st = c.adaptive_status(0).unwrap();
        assert_eq!(
            (st.stage, st.released, st.evaluated),
            (AdaptiveStage::CappedAtMax, 30, 30)
        );
        assert!(st.need.unwrap() > 30);
        // Even records fail at rung 1 (2 jobs), odd ones at rung 3 (4 jobs).
        assert_eq!(ran, 15 * 2 + 15 * 4);
        assert_eq!(c.held_jobs(), 0);
    }

    #[test]
    fn the_releases_do_not_depend_on_the_order_of_results_or_a_restart() {
        let first = |r: u64| [1u16, 3, 2, 0, 4][(r % 5) as usize];
        // In order, one job at a time.
        let mut a =
            Scheduler::new_adaptive(policy(true), vec![0], vec![40], 4, plan(3, 0.3, 40, 1));
        run(&mut a, |_, r, rung| first_accident_at(first(r), rung));
        // Many leases at once, completed newest first.
        let mut b =
            Scheduler::new_adaptive(policy(true), vec![0], vec![40], 4, plan(3, 0.3, 40, 1));
        for _ in 0..10_000 {
            let mut l = b.lease(1, 0, 64, &none());
            if l.is_empty() {
                break;
            }
            l.reverse();
            for x in l {
                let (_, r) = b.chain_info(x.job.chain);
                b.complete(x.job, first_accident_at(first(r), x.job.speed));
            }
        }
        assert_eq!(a.adaptive_status(0), b.adaptive_status(0));
        assert!(a.adaptive_status(0).unwrap().released > 3);
        // A restart from what a store would hold at the end gives the same state and nothing to run.
        let chains: Vec<(u32, u64)> = (0..40).map(|r| (0, r)).collect();
        let known: Vec<(JobKey, JobState)> = (0..40u32)
            .flat_map(|c| {
                (0..4u16).map(move |sp| JobKey {
                    chain: c,
                    speed: sp,
                })
            })
            .filter_map(|k| match a.state(k) {
                Some(JobState::Done { eta_g }) => Some((k, JobState::Done { eta_g })),
                _ => None,
            })
            .collect();
        let r = Scheduler::restore_adaptive(
            policy(true),
            vec![0],
            4,
            &chains,
            known.clone(),
            Some(plan(3, 0.3, 40, 1)),
        );
        assert_eq!(r.adaptive_status(0), a.adaptive_status(0));
        assert!(r.finished());
        // A restart half way (only the pilot decided) resumes and ends in the same place.
        let pilot: Vec<(JobKey, JobState)> =
            known.iter().filter(|(k, _)| k.chain < 3).cloned().collect();
        let mut h = Scheduler::restore_adaptive(
            policy(true),
            vec![0],
            4,
            &chains,
            pilot,
            Some(plan(3, 0.3, 40, 1)),
        );
        assert!(!h.finished());
        run(&mut h, |_, r, rung| first_accident_at(first(r), rung));
        assert_eq!(h.adaptive_status(0), a.adaptive_status(0));
        // A larger target after the fact keeps every record that ran.
        let r = Scheduler::restore_adaptive(
            policy(true),
            vec![0],
            4,
            &chains,
            known,
            Some(plan(3, 0.9, 40, 1)),
        );
        assert_eq!(
            r.adaptive_status(0).unwrap().released,
            a.adaptive_status(0).unwrap().released
        );
    }
}
