//! The scheduler's vocabulary: jobs and their states, the state codes the store keeps (the one mapping
//! between [`JobState`] and the names `'waiting'`, `'ready'`, … in the database), the counts of jobs by
//! state, a chain's critical speed, the settings, and what a lease or a report returns.

use serde::{Deserialize, Serialize};

pub use wvbi_core::config::matrix::LeaseOrder;

/// Milliseconds since the Unix epoch (the scheduler never reads a clock).
pub type Millis = i64;

/// A job: index of its chain and of its speed on the ladder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobKey {
    pub chain: u32,
    pub speed: u16,
}

/// Where a job is.
#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    /// Not yet released (its ladder has not reached it).
    Waiting,
    Ready {
        attempts: u32,
    },
    Leased {
        worker: u64,
        attempt: u32,
        deadline: Millis,
    },
    Done {
        eta_g: f64,
    },
    /// The ladder stopped below this speed: it will never run.
    Skipped,
    Failed {
        attempts: u32,
        error: String,
    },
}

/// A job's state as the scheduler's table keeps it: a [`JobState`] in 16 bytes, with a lease's holder
/// and deadline, and a parked job's error, kept beside the table (few jobs have them at a time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Slot {
    Waiting,
    Ready { attempts: u32 },
    Leased { attempt: u32 },
    Done { eta_g: f64 },
    Skipped,
    Failed { attempts: u32 },
}

impl Slot {
    pub(super) fn kind(self) -> StateKind {
        match self {
            Slot::Waiting => StateKind::Waiting,
            Slot::Ready { .. } => StateKind::Ready,
            Slot::Leased { .. } => StateKind::Leased,
            Slot::Done { .. } => StateKind::Done,
            Slot::Skipped => StateKind::Skipped,
            Slot::Failed { .. } => StateKind::Failed,
        }
    }
}

/// The bits every packed state but a done job's η_G has on top: a NaN's (sign, exponent and the two
/// highest mantissa bits set), which no result has (the result rules refuse a NaN).
const NOT_ETA: u64 = 0xFFFF << 48;

/// A [`Slot`] in the 8 bytes the job table keeps per job: a done job is its η_G's bits, any other state
/// [`NOT_ETA`] with its kind's code in bits 32–39 and its attempt count below. A done job whose η_G has
/// the [`NOT_ETA`] bits all the same is [`Packed::DONE_ASIDE`], its η_G kept beside the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Packed(u64);

impl Packed {
    pub(super) const WAITING: Packed = Packed::code(StateKind::Waiting, 0);
    pub(super) const DONE_ASIDE: Packed = Packed::code(StateKind::Done, 0);

    const fn code(k: StateKind, n: u32) -> Packed {
        Packed(NOT_ETA | ((k.code() as u64) << 32) | n as u64)
    }

    /// The packed slot; `None` for a done job whose η_G must be kept aside.
    pub(super) fn pack(s: Slot) -> Option<Packed> {
        Some(match s {
            Slot::Done { eta_g } => {
                let b = eta_g.to_bits();
                return (b & NOT_ETA != NOT_ETA).then_some(Packed(b));
            }
            Slot::Waiting => Packed::WAITING,
            Slot::Ready { attempts } => Packed::code(StateKind::Ready, attempts),
            Slot::Leased { attempt } => Packed::code(StateKind::Leased, attempt),
            Slot::Skipped => Packed::code(StateKind::Skipped, 0),
            Slot::Failed { attempts } => Packed::code(StateKind::Failed, attempts),
        })
    }

    /// The slot; `None` for [`Packed::DONE_ASIDE`].
    pub(super) fn unpack(self) -> Option<Slot> {
        if self.0 & NOT_ETA != NOT_ETA {
            return Some(Slot::Done {
                eta_g: f64::from_bits(self.0),
            });
        }
        let n = self.0 as u32;
        Some(match self.kind() {
            StateKind::Waiting => Slot::Waiting,
            StateKind::Ready => Slot::Ready { attempts: n },
            StateKind::Leased => Slot::Leased { attempt: n },
            StateKind::Done => return None,
            StateKind::Skipped => Slot::Skipped,
            StateKind::Failed => Slot::Failed { attempts: n },
        })
    }

    pub(super) fn kind(self) -> StateKind {
        if self.0 & NOT_ETA != NOT_ETA {
            return StateKind::Done;
        }
        let code = (self.0 >> 32) as u8;
        StateKind::ALL
            .into_iter()
            .find(|k| k.code() == code)
            .unwrap_or(StateKind::Done)
    }
}

impl JobState {
    /// The kind of state, without its data.
    pub fn kind(&self) -> StateKind {
        match self {
            JobState::Waiting => StateKind::Waiting,
            JobState::Ready { .. } => StateKind::Ready,
            JobState::Leased { .. } => StateKind::Leased,
            JobState::Done { .. } => StateKind::Done,
            JobState::Skipped => StateKind::Skipped,
            JobState::Failed { .. } => StateKind::Failed,
        }
    }

    /// The state's name in the store (`'waiting'`, `'ready'`, …).
    pub fn as_str(&self) -> &'static str {
        self.kind().as_str()
    }
}

/// The kind of a [`JobState`]: what the store's `state` column holds, by name, and what
/// [`StateCounts`] counts. Parsed from a name with `StateKind::try_from("done")`; the
/// discriminant is the small code the service keeps per job ([`StateKind::code`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum StateKind {
    Waiting = 0,
    Ready = 1,
    Leased = 2,
    Done = 3,
    Skipped = 4,
    Failed = 5,
}

impl StateKind {
    /// Every kind, in code order.
    pub const ALL: [StateKind; 6] = [
        StateKind::Waiting,
        StateKind::Ready,
        StateKind::Leased,
        StateKind::Done,
        StateKind::Skipped,
        StateKind::Failed,
    ];

    /// The name in the store.
    pub const fn as_str(self) -> &'static str {
        match self {
            StateKind::Waiting => "waiting",
            StateKind::Ready => "ready",
            StateKind::Leased => "leased",
            StateKind::Done => "done",
            StateKind::Skipped => "skipped",
            StateKind::Failed => "failed",
        }
    }

    /// The small code of the kind (its position in [`StateKind::ALL`]).
    pub const fn code(self) -> u8 {
        self as u8
    }
}

impl std::fmt::Display for StateKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A state name that is none of the store's.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownState(pub String);

impl std::fmt::Display for UnknownState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "unknown job state {:?} (expected one of waiting, ready, leased, done, skipped, failed)",
            self.0
        )
    }
}

impl std::error::Error for UnknownState {}

impl TryFrom<&str> for StateKind {
    type Error = UnknownState;

    fn try_from(s: &str) -> Result<Self, UnknownState> {
        StateKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| UnknownState(s.to_string()))
    }
}

/// Jobs by state.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StateCounts {
    pub waiting: usize,
    pub ready: usize,
    pub leased: usize,
    pub done: usize,
    pub skipped: usize,
    pub failed: usize,
}

impl StateCounts {
    /// Jobs that may still run: waiting, ready or leased.
    pub fn open(&self) -> usize {
        self.waiting + self.ready + self.leased
    }

    /// Every job.
    pub fn total(&self) -> usize {
        self.open() + self.done + self.skipped + self.failed
    }

    /// The count of one kind.
    pub fn get(&self, k: StateKind) -> usize {
        match k {
            StateKind::Waiting => self.waiting,
            StateKind::Ready => self.ready,
            StateKind::Leased => self.leased,
            StateKind::Done => self.done,
            StateKind::Skipped => self.skipped,
            StateKind::Failed => self.failed,
        }
    }

    /// Jobs finished one way or another: done or failed.
    pub fn finished(&self) -> usize {
        self.done + self.failed
    }

    /// Counts `n` more jobs of kind `k`.
    pub fn add(&mut self, k: StateKind, n: usize) {
        *self.get_mut(k) += n;
    }

    pub(super) fn get_mut(&mut self, k: StateKind) -> &mut usize {
        match k {
            StateKind::Waiting => &mut self.waiting,
            StateKind::Ready => &mut self.ready,
            StateKind::Leased => &mut self.leased,
            StateKind::Done => &mut self.done,
            StateKind::Skipped => &mut self.skipped,
            StateKind::Failed => &mut self.failed,
        }
    }
}

/// A chain's critical speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CriticalSpeed {
    /// Highest safe speed (index into the ladder) below the first accident; `None` when the lowest speed
    /// already fails (V_c = 0).
    Found(Option<u16>),
    /// No speed failed: V_c is the top speed, censored.
    Censored,
}

/// Scheduler settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Policy {
    pub stop_at_first_accident: bool,
    pub lease_ms: Millis,
    pub max_attempts: u32,
    /// Which ready jobs are leased first (`policy.lease_order` of the campaign file).
    pub lease_order: LeaseOrder,
}

/// A lease handed to a worker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lease {
    pub job: JobKey,
    pub attempt: u32,
    pub deadline: Millis,
}

/// What happened to a report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReportOutcome {
    Accepted,
    /// The job already had a result; this one is ignored.
    Duplicate,
    /// The job is not part of the campaign.
    Unknown,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_names_round_trip_in_code_order() {
        let names: Vec<&str> = StateKind::ALL.iter().map(|k| k.as_str()).collect();
        assert_eq!(
            names,
            ["waiting", "ready", "leased", "done", "skipped", "failed"]
        );
        for (i, k) in StateKind::ALL.into_iter().enumerate() {
            assert_eq!(k.code() as usize, i);
            assert_eq!(StateKind::try_from(k.as_str()), Ok(k));
        }
        assert_eq!(
            StateKind::try_from("running"),
            Err(UnknownState("running".into()))
        );
        assert_eq!(JobState::Done { eta_g: 0.5 }.as_str(), "done");
        assert_eq!(JobState::Ready { attempts: 1 }.kind(), StateKind::Ready);
        assert_eq!(std::mem::size_of::<Packed>(), 8);
    }

    #[test]
    fn packed_slots_round_trip() {
        let odd = f64::from_bits(NOT_ETA | 5);
        for s in [
            Slot::Waiting,
            Slot::Ready { attempts: 0 },
            Slot::Ready { attempts: u32::MAX },
            Slot::Leased { attempt: 3 },
            Slot::Skipped,
            Slot::Failed { attempts: 2 },
            Slot::Done { eta_g: 0.0 },
            Slot::Done { eta_g: -0.0 },
            Slot::Done { eta_g: 1.25 },
            Slot::Done {
                eta_g: f64::INFINITY,
            },
            Slot::Done {
                eta_g: f64::NEG_INFINITY,
            },
            Slot::Done { eta_g: f64::NAN },
        ] {
            let p = Packed::pack(s).unwrap();
            assert_eq!(p.kind(), s.kind());
            // Bit for bit (a NaN too).
            assert_eq!(format!("{:?}", p.unpack()), format!("{:?}", Some(s)));
            if let (Slot::Done { eta_g }, Some(Slot::Done { eta_g: back })) = (s, p.unpack()) {
                assert_eq!(eta_g.to_bits(), back.to_bits());
            }
        }
        assert_eq!(Packed::pack(Slot::Done { eta_g: odd }), None);
        assert_eq!(Packed::DONE_ASIDE.unpack(), None);
        assert_eq!(Packed::DONE_ASIDE.kind(), StateKind::Done);
    }

    #[test]
    fn counts_add_up() {
        let c = StateCounts {
            waiting: 1,
            ready: 2,
            leased: 3,
            done: 4,
            skipped: 5,
            failed: 6,
        };
        assert_eq!((c.open(), c.total()), (6, 21));
        let by_kind: Vec<usize> = StateKind::ALL.iter().map(|k| c.get(*k)).collect();
        assert_eq!(by_kind, [1, 2, 3, 4, 5, 6]);
        assert_eq!(
            serde_json::to_value(c).ok(),
            Some(
                serde_json::json!({"waiting": 1, "ready": 2, "leased": 3, "done": 4,
                                    "skipped": 5, "failed": 6})
            )
        );
    }
}
