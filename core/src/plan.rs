//! Expanding a campaign's matrix into scenarios, ladder chains and jobs, and what that will cost
//! (`wvbi plan`; docs/architecture.md).
//!
//! A scenario is (β, lane, gust, vehicle); a chain is (scenario, record) with its speed ladder; a job is
//! one simulation (chain, speed). Wind records are shared by every lane, vehicle and speed of their wind
//! group (paper §3.5) and road records by every scenario whose vehicle has the same track separation.

use std::collections::BTreeSet;

use crate::config::Campaign;
use crate::job::{path_length, Scenario};
use crate::seeds::milli;
use crate::wind::WindGroup;

/// Costs per unit measured with `wvbi bench` on this project's reference machine (one core of a 2-core
/// x86-64 VM): a 74-mode paper simulation step and one wind record with its deck loads.
pub const REFERENCE_SECONDS_PER_STEP: f64 = 2.3e-6;
pub const REFERENCE_SECONDS_PER_WIND_RECORD: f64 = 0.55;

/// The share of the worst-case jobs that the paper's own matrix ran with its ladders stopped at the first
/// accident (≈ 85,000 of 156,000), used as the "expected" figure before anything has run.
pub const PAPER_STOPPED_LADDER_SHARE: f64 = 85_000.0 / 156_000.0;

/// What a campaign amounts to.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Plan {
    pub scenarios: usize,
    pub chains: u64,
    pub speeds: usize,
    pub jobs_worst_case: u64,
    /// Expected jobs: all of them without early stopping; with it, the paper's share of the worst case.
    pub jobs_expected: u64,
    pub wind_records: u64,
    pub road_records: u64,
    /// Estimated CPU time, s: jobs × steps × seconds per step + wind records × seconds per record.
    pub cpu_seconds_worst_case: f64,
    pub cpu_seconds_expected: f64,
}

/// The scenarios of a campaign's matrix, in file order.
pub fn scenarios(c: &Campaign) -> Vec<Scenario> {
    let Some(m) = &c.spec.matrix else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for case in &m.cases {
        for &beta in &case.beta_deg {
            for &u3s in &m.gusts_m_s {
                for v in &m.vehicles {
                    out.push(Scenario {
                        beta_deg: beta,
                        lane: case.lane,
                        u3s,
                        vehicle: v.clone(),
                    });
                }
            }
        }
    }
    out
}

/// Expands and prices the matrix.
pub fn plan(c: &Campaign) -> Plan {
    let Some(m) = &c.spec.matrix else {
        return Plan {
            scenarios: 0,
            chains: 0,
            speeds: 0,
            jobs_worst_case: 0,
            jobs_expected: 0,
            wind_records: 0,
            road_records: 0,
            cpu_seconds_worst_case: 0.0,
            cpu_seconds_expected: 0.0,
        };
    };
    let sc = scenarios(c);
    let speeds = m.speeds.values_m_s();
    let chains = sc.len() as u64 * m.records.quota();
    let worst = chains * speeds.len() as u64;
    let expected = if c.spec.policy.stop_at_first_accident {
        (worst as f64 * PAPER_STOPPED_LADDER_SHARE).round() as u64
    } else {
        worst
    };
    let groups: BTreeSet<(i64, i64)> = sc
        .iter()
        .map(|s| {
            (
                milli(WindGroup::of(s.beta_deg, &c.spec.wind).angle_deg),
                milli(s.u3s),
            )
        })
        .collect();
    let tracks: BTreeSet<i64> = sc
        .iter()
        .filter_map(|s| c.vehicle(&s.vehicle).ok())
        .map(|v| milli(v.model.track_distance))
        .collect();
    let wind_records = groups.len() as u64 * m.records.quota();
    let road_records = tracks.len() as u64 * m.records.quota();
    let dt = c.spec.solver.dt_s;
    let steps_per_ladder: f64 = speeds.iter().map(|v| path_length(c) / (v * dt)).sum();
    let mean_steps = steps_per_ladder / speeds.len().max(1) as f64;
    let wind_s = wind_records as f64 * REFERENCE_SECONDS_PER_WIND_RECORD;
    Plan {
        scenarios: sc.len(),
        chains,
        speeds: speeds.len(),
        jobs_worst_case: worst,
        jobs_expected: expected,
        wind_records,
        road_records,
        cpu_seconds_worst_case: worst as f64 * mean_steps * REFERENCE_SECONDS_PER_STEP + wind_s,
        cpu_seconds_expected: expected as f64 * mean_steps * REFERENCE_SECONDS_PER_STEP + wind_s,
    }
}
