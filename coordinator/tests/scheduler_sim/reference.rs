//! The test's own V_c: the documented rule applied to a chain's stored ladder.

use std::collections::BTreeMap;

use wvbi_core::seeds::milli;

/// A chain's critical speed as the documented rule gives it from its stored ladder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Vc {
    /// A rung below the first accident (or every rung, if none failed) has no result.
    Undecided,
    /// The lowest speed already fails (η_G ≥ 1): V_c = 0; the first accident is the lowest speed.
    Zero { first_accident: f64 },
    /// The highest safe speed below the first accident.
    At { speed: f64, first_accident: f64 },
    /// No speed fails: V_c is the top speed, censored.
    Censored { top: f64 },
}

/// Walks the ladder from its lowest speed: the first speed with η_G ≥ 1 is the first accident and
/// V_c the speed below it; a rung without a result before any accident leaves V_c undecided.
pub fn reference_vc(ladder: &[f64], etas: Option<&BTreeMap<i64, f64>>) -> Vc {
    for (i, v) in ladder.iter().enumerate() {
        match etas.and_then(|m| m.get(&milli(*v))) {
            None => return Vc::Undecided,
            Some(e) if *e >= 1.0 => {
                return match i {
                    0 => Vc::Zero { first_accident: *v },
                    _ => Vc::At {
                        speed: ladder[i - 1],
                        first_accident: *v,
                    },
                }
            }
            Some(_) => {}
        }
    }
    match ladder.last() {
        Some(top) => Vc::Censored { top: *top },
        None => Vc::Undecided,
    }
}
