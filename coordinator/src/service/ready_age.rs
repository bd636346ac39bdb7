//! Since when the job that has been ready longest is ready (the `queue_age_s` gauge), in 4 bytes per
//! job: each ready job holds the number of its *epoch*, the run of jobs that became ready at one time,
//! and the epochs are a queue of (time, jobs still ready in it), oldest first.
//!
//! This replaced a time per job and a queue entry per change (24 bytes per job and more): the answer is
//! the same, the time of the first epoch that still has a ready job, as the old queue's first entry
//! whose job was still ready since that time (under a clock that never goes back; after a step back of
//! the system clock either answer is the time of an early entry, not the least one).

use std::collections::VecDeque;

use crate::scheduler::Millis;

/// A job that is not ready.
const NOT_READY: u32 = u32::MAX;

/// The ready-since epochs of the jobs of a campaign, by job index (`chain * speeds + rung`).
#[derive(Debug, Default)]
pub(super) struct ReadyAge {
    /// The epoch of each job, `NOT_READY` for a job that is not ready.
    epoch_of: Vec<u32>,
    /// (time, ready jobs) of the epochs `first`, `first + 1`, …
    epochs: VecDeque<(Millis, u32)>,
    first: u32,
}

impl ReadyAge {
    /// `jobs` jobs, none ready.
    pub fn new(jobs: usize) -> Self {
        ReadyAge {
            epoch_of: vec![NOT_READY; jobs],
            epochs: VecDeque::new(),
            first: 0,
        }
    }

    /// Notes whether job `i` is ready after a change at `now`: a job that becomes ready is ready since
    /// `now`; one that stays ready keeps its time.
    pub fn track(&mut self, i: usize, ready: bool, now: Millis) {
        let Some(&e) = self.epoch_of.get(i) else {
            return;
        };
        match (ready, e == NOT_READY) {
            (true, true) => {
                let e = self.epoch_at(now);
                self.epoch_of[i] = e;
                self.epochs[(e - self.first) as usize].1 += 1;
            }
            (false, false) => {
                self.epoch_of[i] = NOT_READY;
                self.epochs[(e - self.first) as usize].1 -= 1;
            }
            _ => {}
        }
    }

    /// The epoch of jobs that become ready at `now`: the newest one if it has that time, else a new one.
    fn epoch_at(&mut self, now: Millis) -> u32 {
        if let Some(&(t, _)) = self.epochs.back() {
            if t == now {
                return self.first + self.epochs.len() as u32 - 1;
            }
        }
        // Epochs without ready jobs stay in the queue until they reach its front; keep them from piling
        // up behind a job that stays ready for long, and the numbers below `NOT_READY`.
        if self.epochs.len() > 2 * self.epoch_of.len() + 64
            || self.first as u64 + self.epochs.len() as u64 + 1 >= NOT_READY as u64
        {
            self.compact();
        }
        self.epochs.push_back((now, 0));
        self.first + self.epochs.len() as u32 - 1
    }

    /// Drops the epochs without ready jobs and numbers the others from 0.
    fn compact(&mut self) {
        let mut new_number = Vec::with_capacity(self.epochs.len());
        let mut n = 0u32;
        for &(_, count) in &self.epochs {
            new_number.push(n);
            n += u32::from(count > 0);
        }
        for e in self.epoch_of.iter_mut().filter(|e| **e != NOT_READY) {
            *e = new_number[(*e - self.first) as usize];
        }
        self.epochs.retain(|&(_, count)| count > 0);
        self.first = 0;
    }

    /// Since when the job that has been ready longest is ready (`None`: no job is ready).
    pub fn oldest(&mut self) -> Option<Millis> {
        while let Some(&(t, count)) = self.epochs.front() {
            if count > 0 {
                return Some(t);
            }
            self.epochs.pop_front();
            self.first += 1;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_oldest_epoch_with_a_ready_job_answers() {
        let mut a = ReadyAge::new(4);
        assert_eq!(a.oldest(), None);
        a.track(0, true, 10);
        a.track(1, true, 10);
        a.track(2, true, 20);
        a.track(1, true, 30); // stays ready: keeps 10
        assert_eq!(a.oldest(), Some(10));
        a.track(0, false, 40);
        assert_eq!(a.oldest(), Some(10), "job 1 is still ready since 10");
        a.track(1, false, 40);
        assert_eq!(a.oldest(), Some(20));
        a.track(1, true, 50);
        a.track(2, false, 60);
        assert_eq!(a.oldest(), Some(50));
        a.track(1, false, 60);
        a.track(9, true, 60); // beyond the campaign: ignored
        assert_eq!(a.oldest(), None);
    }

    #[test]
    fn compaction_keeps_every_answer() {
        // Job 0 stays ready while job 1 comes and goes: the dead epochs behind job 0 are dropped.
        let mut a = ReadyAge::new(2);
        a.track(0, true, 1);
        for t in 2..1000 {
            a.track(1, true, t);
            a.track(1, false, t);
            assert!(a.epochs.len() <= 2 * 2 + 64 + 1);
        }
        a.track(1, true, 1000);
        assert_eq!(a.oldest(), Some(1));
        a.track(0, false, 1001);
        assert_eq!(a.oldest(), Some(1000));
        // Numbers near the end of the range start again from 0.
        a.first = NOT_READY - 3;
        a.epoch_of[1] = NOT_READY - 3;
        a.epochs.truncate(1);
        for t in 1001..1010 {
            a.track(0, true, t);
            a.track(0, false, t);
        }
        assert!(a.first < 10);
        assert_eq!(a.oldest(), Some(1000));
        a.track(1, false, 1010);
        assert_eq!(a.oldest(), None);
    }
}
