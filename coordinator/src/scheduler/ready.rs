//! The ready index: every job that can be leased, packed in 64 bits and kept ordered by (record,
//! scenario, speed), so that the jobs of one record are a contiguous range (affinity is a range scan) and
//! the plain order is the index's own. What to lease from it is a lease order's decision
//! ([`super::order`]).

use std::collections::BTreeSet;

use super::{JobKey, Scheduler};

/// Limits of the packed ready index: records < 2^32, scenarios < 2^20, speeds < 2^12 per ladder.
pub const MAX_SCENARIOS: usize = 1 << 20;
pub const MAX_SPEEDS: usize = 1 << 12;
pub const MAX_RECORDS: u64 = 1 << 32;

/// A ready job, ordered like (record, scenario, speed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ReadyJob {
    pub record: u64,
    pub scenario: u32,
    pub speed: u16,
}

impl ReadyJob {
    /// Packed in 64 bits, ordered like (record, scenario, speed): 8 bytes per ready job.
    fn pack(self) -> u64 {
        (self.record << 32) | ((self.scenario as u64) << 12) | self.speed as u64
    }

    fn unpack(k: u64) -> Self {
        ReadyJob {
            record: k >> 32,
            scenario: ((k >> 12) & 0xF_FFFF) as u32,
            speed: (k & 0xFFF) as u16,
        }
    }
}

/// The ready jobs.
#[derive(Debug, Default)]
pub struct ReadyIndex {
    set: BTreeSet<u64>,
}

impl ReadyIndex {
    pub fn insert(&mut self, j: ReadyJob) {
        self.set.insert(j.pack());
    }

    /// Removes a job; whether it was ready.
    pub fn remove(&mut self, j: ReadyJob) -> bool {
        self.set.remove(&j.pack())
    }

    pub fn len(&self) -> usize {
        self.set.len()
    }

    pub fn is_empty(&self) -> bool {
        self.set.is_empty()
    }

    /// Every ready job, in (record, scenario, speed) order.
    pub fn iter(&self) -> impl Iterator<Item = ReadyJob> + '_ {
        self.set.iter().map(|k| ReadyJob::unpack(*k))
    }

    /// The ready jobs of one record (of every scenario), in (scenario, speed) order; none for a record
    /// beyond [`MAX_RECORDS`] (a worker may name any).
    pub fn of_record(&self, record: u64) -> impl Iterator<Item = ReadyJob> + '_ {
        let from = (record < MAX_RECORDS).then(|| {
            ReadyJob {
                record,
                scenario: 0,
                speed: 0,
            }
            .pack()
        });
        from.into_iter()
            .flat_map(move |f| self.set.range(f..))
            .map(|k| ReadyJob::unpack(*k))
            .take_while(move |j| j.record == record)
    }
}

impl Scheduler {
    /// The ready-index entry of a job.
    pub(super) fn ready_job(&self, job: JobKey) -> ReadyJob {
        let (scenario, record) = self.chains[job.chain as usize];
        ReadyJob {
            record,
            scenario,
            speed: job.speed,
        }
    }

    /// Adds a job to the ready index (its state is set by the caller).
    pub(super) fn push_ready(&mut self, job: JobKey) {
        let j = self.ready_job(job);
        self.ready.insert(j);
    }

    /// Removes a job from the ready index.
    pub(super) fn pop_ready(&mut self, job: JobKey) {
        let j = self.ready_job(job);
        self.ready.remove(j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packing_keeps_the_order_and_records_are_ranges() {
        let jobs = [
            (0, 0, 0),
            (0, 0, 4095),
            (0, 1, 0),
            (0, (MAX_SCENARIOS - 1) as u32, 7),
            (1, 0, 0),
            (MAX_RECORDS - 1, 3, 2),
        ]
        .map(|(record, scenario, speed)| ReadyJob {
            record,
            scenario,
            speed,
        });
        let mut ix = ReadyIndex::default();
        for j in jobs.iter().rev() {
            ix.insert(*j);
            assert_eq!(ReadyJob::unpack(j.pack()), *j);
        }
        assert_eq!(ix.iter().collect::<Vec<_>>(), jobs);
        assert_eq!(ix.of_record(0).count(), 4);
        assert_eq!(ix.of_record(MAX_RECORDS - 1).collect::<Vec<_>>(), [jobs[5]]);
        assert_eq!(ix.of_record(MAX_RECORDS).count(), 0);
        assert!(ix.remove(jobs[0]) && !ix.remove(jobs[0]));
        assert_eq!(ix.len(), 5);
    }
}
