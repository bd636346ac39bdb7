//! The default lease order, `records-first`: ready jobs go lowest record index first, then scenario,
//! then speed, so that early records of every scenario complete first and partial results mean
//! something; a worker that holds wind records is offered the jobs on those records (of scenarios of
//! the same wind group) first, and the rest of its batch in plain order.

use std::collections::HashSet;

use super::{LeaseView, PickOrder};
use crate::scheduler::ready::ReadyJob;

/// Records first, with affinity to the worker's held wind records.
#[derive(Debug, Clone, Copy, Default)]
pub struct RecordsFirst;

impl PickOrder for RecordsFirst {
    fn pick(&self, view: &LeaseView<'_>, held: &HashSet<(u32, u64)>, max: usize) -> Vec<ReadyJob> {
        let ready = view.ready;
        let mut picked: Vec<ReadyJob> = Vec::with_capacity(max.min(ready.len()));
        if !held.is_empty() {
            // Ready jobs of a record are contiguous in the index (it is ordered by record first); those
            // of the held wind group are picked out of that range.
            let mut candidates: Vec<ReadyJob> = Vec::new();
            for &(g, r) in held {
                candidates.extend(
                    ready
                        .of_record(r)
                        .filter(|j| view.wind_group[j.scenario as usize] == g)
                        .take(max),
                );
            }
            candidates.sort_unstable();
            picked.extend(candidates.into_iter().take(max));
        }
        if picked.is_empty() {
            picked.extend(ready.iter().take(max));
        } else if picked.len() < max {
            let chosen: HashSet<ReadyJob> = picked.iter().copied().collect();
            let more: Vec<ReadyJob> = ready
                .iter()
                .filter(|j| !chosen.contains(j))
                .take(max - picked.len())
                .collect();
            picked.extend(more);
        }
        picked
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashSet;

    use crate::scheduler::testing::{none, policy};
    use crate::scheduler::*;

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
