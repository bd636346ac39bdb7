//! What an honest result of a campaign job looks like: the rules the coordinator checks every reported
//! result against before it reaches a ladder (docs/farm.md, "Result rules").
//!
//! A worker that runs this solver on the job it was leased can only produce results that pass them, so
//! a result that breaks one comes from a broken or dishonest worker and is refused:
//!
//! 1. both readings (the whole crossing and the deck, [`crate::solver::observe::JobResult`]) carry all
//!    four maxima η_o, η_s, η_y, η_G (paper Eq. 5 and §2 step 3): a campaign's vehicles define them, and
//!    every crossing spans the deck;
//! 2. every number is finite; η_s, η_y ≥ 0 (they are ratios of magnitudes, Eq. 5b–c); |η| ≤
//!    [`ETA_BOUND`] (η_o = (F_l − F_w)/(F_l + F_w) of Eq. 5a reaches it only when the vehicle's total
//!    wheel load falls to a thousandth of its weight, far past any accident the ladder needs to see);
//! 3. `steps` is the number of states the solver computes for the lane's crossing at the job's speed
//!    ([`crate::job::CrossingSpan::steps`]), and each maximum's time lies in [0, (steps − 1)·Δt] and its
//!    position in the deck-x range the centroid sweeps;
//! 4. η_G is the largest of η_o, η_s, η_y (the first in that order on a tie), the very same maximum
//!    (value, time and position), and the governing mode names it;
//! 5. no deck maximum exceeds the whole crossing's (the deck's states are a subset of the crossing's).
//!
//! Choices the paper leaves open: the bound [`ETA_BOUND`] and the tolerances of rule 3 (a millionth of
//! a time step; a micrometre per kilometre of span) are this project's.

use std::collections::BTreeMap;

use crate::config::Campaign;
use crate::job::{crossing_span, CrossingSpan};
use crate::modal::ModalModel;
use crate::solver::{AccidentMode, Maxima, Maximum};

/// The largest |η| an honest result carries (rule 2).
pub const ETA_BOUND: f64 = 1.0e3;

/// Why a result was refused: a short reason (for counting) and a message naming the value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct ResultFault {
    /// One of `missing`, `not_finite`, `negative`, `out_of_bound`, `steps`, `time`, `position`,
    /// `governing`, `deck_above_crossing`, `lane`.
    pub reason: &'static str,
    pub message: String,
}

/// A number as a message shows it: plain, or in exponent form when very large or small.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-6..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn fault(reason: &'static str, message: String) -> ResultFault {
    ResultFault { reason, message }
}

/// A reported result in the solver's terms: both readings and the step count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reported {
    pub crossing: Maxima,
    pub deck: Maxima,
    pub steps: u64,
}

/// The rules of one campaign: the crossing span of each lane and the time step.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRules {
    spans: BTreeMap<u32, CrossingSpan>,
    dt_s: f64,
}

const NAMES: [&str; 4] = ["η_o", "η_s", "η_y", "η_G"];

impl ResultRules {
    /// The rules of campaign `c` on its modal model: every lane of the bridge that has a modal girder
    /// (a result of a job in another lane is refused: no worker can run it).
    pub fn of(c: &Campaign, modal: &ModalModel) -> Self {
        let mut spans = BTreeMap::new();
        for l in &c.bridge.lanes {
            if let Ok(span) = crossing_span(c, modal, l.id) {
                spans.insert(l.id, span);
            }
        }
        ResultRules {
            spans,
            dt_s: c.spec.solver.settings().dt_s,
        }
    }

    /// Checks a result of a job in `lane` at `speed_m_s` against the rules.
    pub fn check(&self, lane: u32, speed_m_s: f64, r: &Reported) -> Result<(), ResultFault> {
        let span = self
            .spans
            .get(&lane)
            .ok_or_else(|| fault("lane", format!("lane {lane} is not a lane of the bridge")))?;
        let n = span.steps(speed_m_s, self.dt_s);
        if r.steps != n as u64 {
            return Err(fault(
                "steps",
                format!(
                    "steps = {}; a crossing of lane {lane} at {speed_m_s} m/s has {n}",
                    r.steps
                ),
            ));
        }
        let t_max = (n - 1) as f64 * self.dt_s;
        let t_tol = 1e-6 * self.dt_s;
        let (a, b) = (span.deck_x(span.start_s), span.deck_x(span.end_s));
        let (x_lo, x_hi) = (a.min(b), a.max(b));
        let x_tol = 1e-9 * (x_hi - x_lo).abs().max(1.0);
        for (reading, m) in [("crossing", &r.crossing), ("deck", &r.deck)] {
            let etas = m.etas();
            for (name, e) in NAMES.iter().zip(etas) {
                let Some(e) = e else {
                    return Err(fault("missing", format!("{reading} {name} is missing")));
                };
                let what = format!("{reading} {name}");
                if !(e.value.is_finite() && e.time_s.is_finite() && e.x_m.is_finite()) {
                    return Err(fault(
                        "not_finite",
                        format!(
                            "{what} = {} at t = {} s, x = {} m: not finite",
                            num(e.value),
                            num(e.time_s),
                            num(e.x_m)
                        ),
                    ));
                }
                if e.value.abs() > ETA_BOUND {
                    return Err(fault(
                        "out_of_bound",
                        format!("{what} = {}: |η| must be at most {ETA_BOUND}", num(e.value)),
                    ));
                }
                if *name != "η_o" && e.value < 0.0 {
                    return Err(fault(
                        "negative",
                        format!("{what} = {}: must be ≥ 0", num(e.value)),
                    ));
                }
                if e.time_s < -t_tol || e.time_s > t_max + t_tol {
                    return Err(fault(
                        "time",
                        format!(
                            "{what} at t = {} s: the crossing runs from 0 to {t_max} s",
                            num(e.time_s)
                        ),
                    ));
                }
                if e.x_m < x_lo - x_tol || e.x_m > x_hi + x_tol {
                    return Err(fault(
                        "position",
                        format!(
                            "{what} at x = {} m: the crossing runs from x = {x_lo} to {x_hi} m",
                            num(e.x_m)
                        ),
                    ));
                }
            }
            let (g, mode) = governing(m);
            let same = |a: &Maximum, b: &Maximum| {
                a.value.to_bits() == b.value.to_bits()
                    && a.time_s.to_bits() == b.time_s.to_bits()
                    && a.x_m.to_bits() == b.x_m.to_bits()
            };
            if !m.eta_g.is_some_and(|x| same(&x, &g)) || m.governing != Some(mode) {
                return Err(fault(
                    "governing",
                    format!(
                        "{reading} η_G = {} ({:?}) is not the largest of η_o, η_s, η_y ({} from {mode:?})",
                        m.eta_g.map_or(f64::NAN, |x| x.value),
                        m.governing,
                        g.value
                    ),
                ));
            }
        }
        for (i, name) in NAMES.iter().enumerate() {
            let (d, c) = (r.deck.etas()[i], r.crossing.etas()[i]);
            if let (Some(d), Some(c)) = (d, c) {
                if d.value > c.value {
                    return Err(fault(
                        "deck_above_crossing",
                        format!(
                            "deck {name} = {} exceeds the whole crossing's {}",
                            d.value, c.value
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// A result that passes the rules without running anything (η = 0.5 everywhere, at t = 0 where the
    /// crossing starts): what the benchmark's no-op workers send, so that `wvbi bench farm` measures the
    /// checks too. `None` for a lane the bridge does not have.
    pub fn plausible(&self, lane: u32, speed_m_s: f64) -> Option<Reported> {
        self.answer(lane, speed_m_s, [0.5; 3], [0.5; 3])
    }

    /// A result with the given [η_o, η_s, η_y] over the whole crossing and over the deck, all at t = 0
    /// where the crossing starts, η_G and its mode formed as the solver forms them, and the crossing's
    /// step count: it passes the rules when the values do (finite, η_s, η_y ≥ 0, within the bound,
    /// deck ≤ crossing). For tests and the benchmark's no-op workers. `None` for a lane the bridge
    /// does not have.
    pub fn answer(
        &self,
        lane: u32,
        speed_m_s: f64,
        crossing: [f64; 3],
        deck: [f64; 3],
    ) -> Option<Reported> {
        let span = self.spans.get(&lane)?;
        let x_m = span.deck_x(span.start_s);
        let reading = |v: [f64; 3]| {
            let m = |value| {
                Some(Maximum {
                    value,
                    time_s: 0.0,
                    x_m,
                })
            };
            let mut r = Maxima {
                eta_o: m(v[0]),
                eta_s: m(v[1]),
                eta_y: m(v[2]),
                eta_g: None,
                governing: None,
            };
            let (g, mode) = governing(&r);
            (r.eta_g, r.governing) = (Some(g), Some(mode));
            r
        };
        Some(Reported {
            crossing: reading(crossing),
            deck: reading(deck),
            steps: span.steps(speed_m_s, self.dt_s) as u64,
        })
    }
}

/// η_G of a reading as the solver forms it: the largest of η_o, η_s, η_y, the first on a tie
/// (`solver::observe`).
fn governing(m: &Maxima) -> (Maximum, AccidentMode) {
    let mut best = (
        Maximum {
            value: f64::NEG_INFINITY,
            time_s: f64::NAN,
            x_m: f64::NAN,
        },
        AccidentMode::Overturning,
    );
    for (e, mode) in [
        (m.eta_o, AccidentMode::Overturning),
        (m.eta_s, AccidentMode::SideSlip),
        (m.eta_y, AccidentMode::Yawing),
    ] {
        if let Some(e) = e {
            if e.value > best.0.value {
                best = (e, mode);
            }
        }
    }
    best
}
