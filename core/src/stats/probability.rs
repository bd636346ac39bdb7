//! Accident probabilities per driving speed and mode (the paper's overturning, side-slipping and yawing
//! probabilities, abstract and §4; docs/physics.md §7–§8), with Wilson 95 % score intervals.
//!
//! Input: per record of one scenario, its ladder of speeds, each rung either run (the ratios η_o, η_s,
//! η_y, η_G of paper Eq. 5), skipped (not run because a lower rung of that chain was already an
//! accident, `policy.stop_at_first_accident`) or not yet run (an unfinished campaign). Per speed:
//!
//! - η_G: a skipped rung counts as an accident (the vehicle already failed at a lower speed, so it fails
//!   at this one in the ladder's reading of V_c); n is the number of records known there (run or
//!   skipped);
//! - each single mode (η_o, η_s, η_y): accidents among the records where the rung was run, n = those
//!   records; skipped rungs are counted as *unknown* (which mode would have failed is not known);
//! - rungs not yet run are left out entirely.
//!
//! An accident is a ratio ≥ 1 (docs/physics.md §7).

use std::collections::BTreeMap;

use serde::Serialize;

use crate::seeds::milli;

/// The standard normal quantile of 97.5 %, for 95 % intervals.
pub const Z_95: f64 = 1.959964;

/// The accident ratios of one run (paper Eq. 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ratios {
    pub overturning: f64,
    pub side_slip: f64,
    pub yaw: f64,
    pub global: f64,
}

/// What is known of one rung of a record's ladder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum RungOutcome {
    /// The rung was run.
    Run(Ratios),
    /// Not run: a lower rung of the chain was already an accident.
    Skipped,
    /// Not run yet (unfinished campaign): left out.
    NotRun,
}

/// One rung: a driving speed (any unit; rungs of equal speed to 1e-3 are the same rung) and its outcome.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rung {
    pub speed: f64,
    pub outcome: RungOutcome,
}

/// A closed interval [low, high].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub low: f64,
    pub high: f64,
}

/// Accidents among n records, their share and its Wilson 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Share {
    pub accidents: usize,
    pub n: usize,
    /// Records whose outcome in this mode is unknown (skipped rungs; always 0 for η_G).
    pub unknown: usize,
    /// accidents / n; `None` when n = 0.
    pub share: Option<f64>,
    /// Wilson 95 % score interval; `None` when n = 0.
    pub wilson95: Option<Interval>,
}

/// The accident shares of one scenario at one speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpeedProbabilities {
    pub speed: f64,
    pub global: Share,
    pub overturning: Share,
    pub side_slip: Share,
    pub yaw: Share,
}

/// The Wilson score interval of k successes in n trials at normal quantile z (Wilson 1927):
/// (p̂ + z²/2n ± z √(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n), p̂ = k/n; exactly 0 at k = 0 and 1 at k = n.
/// `None` when n = 0.
pub fn wilson_interval(k: usize, n: usize, z: f64) -> Option<Interval> {
    if n == 0 {
        return None;
    }
    let (k, n) = (k.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = z * z;
    let d = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / d;
    let half = z / d * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At k = 0 and k = n the ends are exactly 0 and 1; rounding would leave ±1e-17.
    Some(Interval {
        low: if k == 0.0 {
            0.0
        } else {
            (centre - half).max(0.0)
        },
        high: if k == n {
            1.0
        } else {
            (centre + half).min(1.0)
        },
    })
}

/// A share with its Wilson 95 % interval.
pub fn share(accidents: usize, n: usize, unknown: usize) -> Share {
    Share {
        accidents,
        n,
        unknown,
        share: (n > 0).then(|| accidents as f64 / n as f64),
        wilson95: wilson_interval(accidents, n, Z_95),
    }
}

/// Counts of one mode at one speed.
#[derive(Default, Clone, Copy)]
struct Count {
    accidents: usize,
    n: usize,
    unknown: usize,
}

/// Counts of all modes at one speed.
#[derive(Default, Clone, Copy)]
struct SpeedCount {
    speed: f64,
    modes: [Count; 4],
}

/// Accident shares per speed, ascending, of one scenario from the ladders of its records (one slice of
/// rungs per record; see the module notes for how skipped and unrun rungs count).
pub fn accident_probabilities(records: &[Vec<Rung>]) -> Vec<SpeedProbabilities> {
    let mut by_speed: BTreeMap<i64, SpeedCount> = BTreeMap::new();
    for rung in records.iter().flatten() {
        let entry = by_speed.entry(milli(rung.speed)).or_insert(SpeedCount {
            speed: rung.speed,
            ..Default::default()
        });
        count_rung(&mut entry.modes, rung.outcome);
    }
    by_speed
        .into_values()
        .map(|c| {
            let s = |m: Count| share(m.accidents, m.n, m.unknown);
            SpeedProbabilities {
                speed: c.speed,
                global: s(c.modes[0]),
                overturning: s(c.modes[1]),
                side_slip: s(c.modes[2]),
                yaw: s(c.modes[3]),
            }
        })
        .collect()
}

/// Adds one rung to the counts [η_G, η_o, η_s, η_y].
fn count_rung(modes: &mut [Count; 4], outcome: RungOutcome) {
    match outcome {
        RungOutcome::Run(r) => {
            for (m, v) in modes
                .iter_mut()
                .zip([r.global, r.overturning, r.side_slip, r.yaw])
            {
                m.n += 1;
                m.accidents += usize::from(v >= 1.0);
            }
        }
        RungOutcome::Skipped => {
            modes[0].n += 1;
            modes[0].accidents += 1;
            for m in &mut modes[1..] {
                m.unknown += 1;
            }
        }
        RungOutcome::NotRun => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_by_hand() {
        // 3 of 10, z = 1.959964: p̂ = 0.3, z² = 3.841459, d = 1.3841459, centre = 0.3555066,
        // half = 0.2477153 (the closed form evaluated by hand in double precision).
        let w = wilson_interval(3, 10, Z_95).unwrap();
        assert!((w.low - 0.107_791_266_556_394).abs() < 1e-9, "{w:?}");
        assert!((w.high - 0.603_221_854_654_029).abs() < 1e-9, "{w:?}");
        let w0 = wilson_interval(0, 5, Z_95).unwrap();
        assert_eq!(w0.low, 0.0);
        assert!((w0.high - 0.434_482_468_659_393).abs() < 1e-9);
        let w5 = wilson_interval(5, 5, Z_95).unwrap();
        assert!((w5.low - 0.565_517_531_340_607).abs() < 1e-9 && w5.high == 1.0);
        assert!(wilson_interval(0, 0, Z_95).is_none());
    }
}
