//! The ready index: every job that can be leased, kept ordered by (record, scenario, speed), so that the
//! jobs of one record are a contiguous range (affinity is a range scan) and the plain order is the
//! index's own. What to lease from it is a lease order's decision ([`super::order`]).
//!
//! It holds one entry per (record, scenario, block of 64 rungs) that has a ready job: the block's key,
//! packed in 64 bits in that order, and a bit per ready rung. A ladder of ten rungs, all ready, takes
//! one entry of 16 bytes instead of ten (a set of single jobs took about 18 bytes per ready job, most of
//! a million-job campaign's memory at its start).

use std::collections::BTreeMap;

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
    /// Packed in 64 bits, ordered like (record, scenario, speed).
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

    /// The key of the job's block of 64 rungs (packed with the block's first rung: the same order)
    /// and the job's bit in it.
    fn block(self) -> (u64, u64) {
        (self.pack() & !63, 1 << (self.speed & 63))
    }
}

/// The ready jobs of a block, in speed order.
fn block_jobs(key: u64, bits: u64) -> impl Iterator<Item = ReadyJob> {
    let mut rest = bits;
    std::iter::from_fn(move || {
        if rest == 0 {
            return None;
        }
        let b = rest.trailing_zeros() as u64;
        rest &= rest - 1;
        Some(ReadyJob::unpack(key | b))
    })
}

/// The ready jobs.
#[derive(Debug, Default)]
pub struct ReadyIndex {
    /// Block key → its ready rungs' bits (never 0).
    blocks: BTreeMap<u64, u64>,
    len: usize,
}

impl ReadyIndex {
    pub fn insert(&mut self, j: ReadyJob) {
        let (key, bit) = j.block();
        let bits = self.blocks.entry(key).or_insert(0);
        if *bits & bit == 0 {
            *bits |= bit;
            self.len += 1;
        }
    }

    /// Removes a job; whether it was ready.
    pub fn remove(&mut self, j: ReadyJob) -> bool {
        let (key, bit) = j.block();
        let Some(bits) = self.blocks.get_mut(&key) else {
            return false;
        };
        if *bits & bit == 0 {
            return false;
        }
        *bits &= !bit;
        if *bits == 0 {
            self.blocks.remove(&key);
        }
        self.len -= 1;
        true
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Every ready job, in (record, scenario, speed) order.
    pub fn iter(&self) -> impl Iterator<Item = ReadyJob> + '_ {
        self.blocks.iter().flat_map(|(&k, &b)| block_jobs(k, b))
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
            .flat_map(move |f| self.blocks.range(f..))
            .take_while(move |(&k, _)| k >> 32 == record)
            .flat_map(|(&k, &b)| block_jobs(k, b))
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
        ix.insert(jobs[1]);
        assert_eq!(ix.len(), 5, "already ready");
        assert!(ix.remove(jobs[1]) && !ix.remove(jobs[1]));
        assert_eq!(ix.of_record(0).collect::<Vec<_>>(), jobs[2..4]);
        // Rungs across blocks of 64 keep their order.
        let mut ix = ReadyIndex::default();
        for speed in [200, 3, 64, 63, 0, 127, 128] {
            ix.insert(ReadyJob {
                record: 2,
                scenario: 1,
                speed,
            });
        }
        let speeds: Vec<u16> = ix.iter().map(|j| j.speed).collect();
        assert_eq!(speeds, [0, 3, 63, 64, 127, 128, 200]);
        assert_eq!(ix.blocks.len(), 4);
    }
}
