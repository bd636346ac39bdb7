//! Progress of `wvbi run`: the expected number of jobs (refined as ladders decide), the recent rate and
//! the ETA, shown as an indicatif bar on a terminal and as a log line every `--progress-every` seconds
//! off one (batch jobs, nohup, CI), and durations written for people (`wvbi plan` uses them too).

use std::collections::VecDeque;
use std::time::Instant;

use wvbi_coordinator::store::StateCounts;

/// A duration for people: seconds under a minute, minutes under an hour, hours above.
pub fn duration(seconds: f64) -> String {
    if !seconds.is_finite() || seconds < 0.0 {
        return "unknown".into();
    }
    if seconds < 59.5 {
        format!("{} s", seconds.round().max(1.0) as u64)
    } else if seconds < 3570.0 {
        format!("{} min", (seconds / 60.0).round() as u64)
    } else if seconds < 36_000.0 {
        format!("{:.1} h", seconds / 3600.0)
    } else {
        format!("{} h", (seconds / 3600.0).round() as u64)
    }
}

/// `n` and the noun, singular for one (`1 job`, `2 jobs`); `plural` is the noun with its plural ending.
pub fn count(n: u64, singular: &str, plural: &str) -> String {
    format!("{n} {}", if n == 1 { singular } else { plural })
}

/// How many jobs the campaign will run: those finished, leased or ready, and of the rungs still
/// waiting the share expected to run. That share starts at what `wvbi plan` expects of the waiting
/// rungs (the paper's share of the worst case when ladders stop at the first accident) and moves
/// towards what this campaign's ladders have done so far: of the rungs that left the waiting state
/// since the start, how many were released to run rather than skipped above an accident.
pub struct Expected {
    /// The planned share of the waiting rungs (every rung but the first of each chain) that runs.
    prior: f64,
    /// Weight of the prior, in rungs (the number of chains, at least 20).
    weight: f64,
    committed0: usize,
    skipped0: usize,
}

impl Expected {
    /// From the plan's counts and the job counts at the start of this run.
    pub fn new(plan: &wvbi_core::plan::Plan, start: StateCounts) -> Expected {
        let chains = plan.chains as f64;
        let worst = plan.jobs_worst_case as f64;
        let expected = plan.jobs_expected as f64;
        let prior = if worst > chains {
            ((expected - chains) / (worst - chains)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        Expected {
            prior,
            // As strong as one rung per chain: the first rungs released are the low, mostly safe
            // speeds, so what the ladders have done only counts once many have been resolved.
            weight: chains.max(20.0),
            committed0: committed(start),
            skipped0: start.skipped,
        }
    }

    /// The expected total of jobs that run (finished ones included), given the counts now and the
    /// jobs an adaptive design holds back (not work to do unless released).
    pub fn total(&self, c: StateCounts, held: usize) -> u64 {
        let released = committed(c).saturating_sub(self.committed0) as f64;
        let skipped = c.skipped.saturating_sub(self.skipped0) as f64;
        let share = (self.prior * self.weight + released) / (self.weight + released + skipped);
        let waiting = c.waiting.saturating_sub(held) as f64;
        committed(c) as u64 + (waiting * share).round() as u64
    }
}

/// Jobs finished, leased or ready: they have run or will.
fn committed(c: StateCounts) -> usize {
    c.finished() + c.ready + c.leased
}

/// The rate of the last minute or so, from samples of the finished count.
pub struct Rate {
    samples: VecDeque<(Instant, usize)>,
    window_s: f64,
}

impl Rate {
    pub fn new(now: Instant, finished: usize) -> Rate {
        let mut samples = VecDeque::new();
        samples.push_back((now, finished));
        Rate {
            samples,
            window_s: 60.0,
        }
    }

    /// Records the finished count at `now`; returns jobs/s over the window (None before any time).
    pub fn update(&mut self, now: Instant, finished: usize) -> Option<f64> {
        self.samples.push_back((now, finished));
        while self.samples.len() > 2
            && self
                .samples
                .get(1)
                .is_some_and(|s| now.duration_since(s.0).as_secs_f64() >= self.window_s)
        {
            self.samples.pop_front();
        }
        let (t0, n0) = *self.samples.front()?;
        let dt = now.duration_since(t0).as_secs_f64();
        (dt > 0.0).then(|| finished.saturating_sub(n0) as f64 / dt)
    }
}

/// One progress line for a log: `progress: 120/410 jobs (29 %), 1.52 jobs/s, ETA 3 min, 0 failed`.
pub fn log_line(done: u64, total: u64, rate: Option<f64>, failed: usize) -> String {
    let total = total.max(done);
    let pct = if total == 0 {
        100.0
    } else {
        100.0 * done as f64 / total as f64
    };
    let (rate, eta) = match rate {
        Some(r) if r > 0.0 => (
            format!("{r:.2} jobs/s"),
            duration((total - done) as f64 / r),
        ),
        _ => ("rate not known yet".into(), "unknown".into()),
    };
    format!(
        "progress: {done}/{total} jobs ({pct:.0} %), {rate}, ETA {eta}, {}",
        count(failed as u64, "failed", "failed")
    )
}

#[cfg(test)]
mod tests {
    // Test code: a failure is a test failure.
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    #[test]
    fn durations_read_as_people_write_them() {
        assert_eq!(duration(12.3), "12 s");
        assert_eq!(duration(0.2), "1 s");
        assert_eq!(duration(130.0), "2 min");
        assert_eq!(duration(59.0 * 60.0), "59 min");
        assert_eq!(duration(2.5 * 3600.0), "2.5 h");
        assert_eq!(duration(50.0 * 3600.0), "50 h");
        assert_eq!(duration(f64::NAN), "unknown");
    }

    #[test]
    fn counts_agree_in_number() {
        assert_eq!(count(1, "thread", "threads"), "1 thread");
        assert_eq!(count(2, "thread", "threads"), "2 threads");
        assert_eq!(count(0, "girder", "girders"), "0 girders");
    }

    #[test]
    fn expected_starts_at_the_plan_and_follows_the_ladders() {
        let plan = wvbi_core::plan::Plan {
            scenarios: 1,
            chains: 10,
            speeds: 11,
            jobs_worst_case: 110,
            jobs_expected: 60,
            wind_records: 1,
            road_records: 1,
            cpu_seconds_worst_case: 0.0,
            cpu_seconds_expected: 0.0,
        };
        let start = StateCounts {
            waiting: 100,
            ready: 10,
            ..StateCounts::default()
        };
        let e = Expected::new(&plan, start);
        assert_eq!(e.total(start, 0), 60);
        // Every ladder stopped at its first rung: the waiting ones are all skipped.
        let stopped = StateCounts {
            done: 10,
            skipped: 100,
            ..StateCounts::default()
        };
        assert_eq!(e.total(stopped, 0), 10);
        // Adaptive holds on waiting rungs do not count.
        assert_eq!(e.total(start, 100), 10);
    }

    #[test]
    fn log_lines_have_done_total_rate_and_eta() {
        assert_eq!(
            log_line(30, 120, Some(1.5), 0),
            "progress: 30/120 jobs (25 %), 1.50 jobs/s, ETA 1 min, 0 failed"
        );
        assert_eq!(
            log_line(0, 10, None, 1),
            "progress: 0/10 jobs (0 %), rate not known yet, ETA unknown, 1 failed"
        );
    }
}
