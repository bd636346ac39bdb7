//! The solver-version rule: results of two solvers are never silently mixed in one campaign.
//!
//! Every result records the solver version that computed it (`wvbi_core::SOLVER_VERSION`, bumped by
//! every change that can move a result's bits; docs/solver.md, "Solver version"). The coordinator
//! serves one version, its own:
//! - resuming a database whose stored results came from another version is refused
//!   ([`check_resume`]) unless the user accepts the change (`--accept-solver-change`); the new results
//!   then carry the new version, so that `wvbi results --solver-version` tells them apart;
//! - a worker of another version is refused at registration ([`check_worker`]);
//! - a result whose version is not the one its worker registered with is rejected
//!   ([`check_result`]): a worker that does so breaks the protocol.

use crate::store::VersionCount;

/// A result or a database of another solver version than the coordinator's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SolverVersionError {
    /// The database holds results of another solver version; resuming needs the user's consent.
    #[error(
        "this database holds {}; this coordinator's solver version is {}, and resuming would mix results \
         of different solvers in one campaign: give --accept-solver-change to continue anyway (new results \
         are marked with solver version {})",
        counts(&.0.stored), .0.coordinator, .0.coordinator
    )]
    StoredResults(SolverChange),
    /// A worker registered with another solver version than the coordinator's.
    #[error(
        "worker solver version {}, coordinator {}: results of different solvers must not be mixed in one \
         campaign; run a worker of solver version {}",
        shown(.worker), .coordinator, .coordinator
    )]
    Worker { worker: String, coordinator: String },
    /// A reported result carries another solver version than its worker registered with.
    #[error(
        "job {job_id}: a result of solver version {}, from a worker registered with solver version {}",
        shown(.result), shown(.registered)
    )]
    Result {
        job_id: u64,
        result: String,
        registered: String,
    },
}

/// A database whose stored results came (at least partly) from another solver version than the
/// coordinator's: what it holds and the coordinator's version.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SolverChange {
    /// The coordinator's solver version.
    pub coordinator: String,
    /// Stored results per solver version (the coordinator's own among them, if it has some).
    pub stored: Vec<VersionCount>,
}

impl std::fmt::Display for SolverChange {
    /// The warning of a resume the user accepted.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the database holds {}; continuing with solver version {} as --accept-solver-change asks: \
             new results are marked with it (`wvbi results --solver-version` selects them)",
            counts(&self.stored),
            self.coordinator
        )
    }
}

/// The most characters of a version a message shows: a worker's version is echoed in the refusal,
/// whose status message travels in a header.
const SHOWN_CHARS: usize = 64;

/// A version as messages show it: an empty one named as such, control characters escaped, a long
/// one cut after [`SHOWN_CHARS`] characters (with its length in bytes).
fn shown(v: &str) -> String {
    if v.is_empty() {
        return "(none)".into();
    }
    let head: String = v.chars().take(SHOWN_CHARS).collect();
    let head = head.escape_debug().to_string();
    if v.chars().count() > SHOWN_CHARS {
        format!("{head}… ({} bytes)", v.len())
    } else {
        head
    }
}

/// "5 results of solver version 0.9 and 2 of solver version 1".
fn counts(stored: &[VersionCount]) -> String {
    let parts: Vec<String> = stored
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let noun = match (i, c.results) {
                (0, 1) => "result of ",
                (0, _) => "results of ",
                _ => "of ",
            };
            format!(
                "{} {noun}solver version {}",
                c.results,
                shown(&c.solver_version)
            )
        })
        .collect();
    match parts.split_last() {
        None => "no results".into(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} and {last}", rest.join(", ")),
    }
}

/// Whether a coordinator of solver version `coordinator` may resume a database holding `stored`
/// results: `Ok(None)` when every stored result is of its version (or there is none), `Ok(Some(change))`
/// when another version is there and `accept` says to continue anyway (warn with it), the error
/// otherwise.
pub fn check_resume(
    stored: &[VersionCount],
    coordinator: &str,
    accept: bool,
) -> Result<Option<SolverChange>, SolverVersionError> {
    if stored.iter().all(|c| c.solver_version == coordinator) {
        return Ok(None);
    }
    let change = SolverChange {
        coordinator: coordinator.to_string(),
        stored: stored.to_vec(),
    };
    if accept {
        Ok(Some(change))
    } else {
        Err(SolverVersionError::StoredResults(change))
    }
}

/// Whether a worker of solver version `worker` may work for a coordinator of version `coordinator`:
/// only the same version may.
pub fn check_worker(worker: &str, coordinator: &str) -> Result<(), SolverVersionError> {
    if worker == coordinator {
        Ok(())
    } else {
        Err(SolverVersionError::Worker {
            worker: worker.to_string(),
            coordinator: coordinator.to_string(),
        })
    }
}

/// Whether a result of job `job_id` with solver version `result` may be stored for a worker
/// registered with `registered`: only the same version may.
pub fn check_result(job_id: u64, result: &str, registered: &str) -> Result<(), SolverVersionError> {
    if result == registered {
        Ok(())
    } else {
        Err(SolverVersionError::Result {
            job_id,
            result: result.to_string(),
            registered: registered.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(v: &str, n: u64) -> VersionCount {
        VersionCount {
            solver_version: v.into(),
            results: n,
        }
    }

    #[test]
    fn a_database_of_the_same_version_or_without_results_resumes() {
        assert_eq!(check_resume(&[], "1", false), Ok(None));
        assert_eq!(check_resume(&[c("1", 40)], "1", false), Ok(None));
    }

    #[test]
    fn another_version_is_refused_with_both_versions_and_their_counts() {
        let stored = [c("0.9", 12), c("1", 3)];
        let e = check_resume(&stored, "1", false).expect_err("refused");
        assert_eq!(
            e.to_string(),
            "this database holds 12 results of solver version 0.9 and 3 of solver version 1; this \
             coordinator's solver version is 1, and resuming would mix results of different solvers in \
             one campaign: give --accept-solver-change to continue anyway (new results are marked with \
             solver version 1)"
        );
        let e = check_resume(&[c("0.9", 1)], "1", false).expect_err("refused");
        assert!(
            e.to_string()
                .starts_with("this database holds 1 result of solver version 0.9; "),
            "{e}"
        );
        let three = [c("0.8", 2), c("0.9", 5), c("1", 1)];
        let e = check_resume(&three, "2", false).expect_err("refused");
        assert!(
            e.to_string().contains(
                "2 results of solver version 0.8, 5 of solver version 0.9 and 1 of solver version 1; \
                 this coordinator's solver version is 2"
            ),
            "{e}"
        );
    }

    #[test]
    fn accepting_the_change_continues_with_a_warning() {
        let stored = [c("0.9", 12)];
        let change = check_resume(&stored, "1", true)
            .expect("accepted")
            .expect("a change");
        assert_eq!(change.coordinator, "1");
        assert_eq!(change.stored, stored);
        assert_eq!(
            change.to_string(),
            "the database holds 12 results of solver version 0.9; continuing with solver version 1 as \
             --accept-solver-change asks: new results are marked with it (`wvbi results \
             --solver-version` selects them)"
        );
        // Accepting is needed only when there is something to accept.
        assert_eq!(check_resume(&[c("1", 3)], "1", true), Ok(None));
    }

    #[test]
    fn workers_and_results_must_carry_the_coordinators_version() {
        assert_eq!(check_worker("1", "1"), Ok(()));
        let e = check_worker("0.9", "1").expect_err("refused");
        assert!(
            e.to_string()
                .starts_with("worker solver version 0.9, coordinator 1: "),
            "{e}"
        );
        let e = check_worker("", "1").expect_err("refused");
        assert!(
            e.to_string()
                .starts_with("worker solver version (none), coordinator 1: "),
            "{e}"
        );
        // A worker's oversized or unprintable version is not echoed whole (found by the request
        // fuzzing, coordinator/tests/fuzz_requests.rs: a 1 MiB version made a 1 MiB status message).
        let e = check_worker(&"\u{80}".repeat(1 << 19), "1")
            .expect_err("refused")
            .to_string();
        assert!(
            e.starts_with(&format!(
                "worker solver version {}… (1048576 bytes), coordinator 1: ",
                "\\u{80}".repeat(64)
            )),
            "{e}"
        );
        assert!(e.len() < 1000, "{} bytes", e.len());
        let e = check_result(4, &"9".repeat(100_000), "1")
            .expect_err("rejected")
            .to_string();
        assert!(e.len() < 400, "{e}");
        assert_eq!(check_result(4, "1", "1"), Ok(()));
        assert_eq!(
            check_result(4, "1+bench-noop", "1")
                .expect_err("rejected")
                .to_string(),
            "job 4: a result of solver version 1+bench-noop, from a worker registered with solver version 1"
        );
    }
}
