//! `wvbi results --probabilities`: the accident probabilities per scenario, driving speed and mode (the
//! paper's overturning, side-slipping and yawing probabilities, abstract and §4; docs/physics.md §8),
//! with Wilson 95 % intervals, from the ladders as the store holds them.
//!
//! Every job of a chain counts: a rung skipped above the chain's first accident is an η_G accident and
//! an unknown for the single modes, a rung not yet run is left out (`wvbi_core::stats::probability`).
//! Shares computed from `wvbi results --csv` alone would miss the skipped rungs, i.e. be conditioned on
//! surviving the lower rungs. Ratios are the reading the campaign assesses (`solver.assess`); a result
//! stored before the deck reading existed gives its whole-crossing reading, as the scheduler does.

use std::collections::{BTreeMap, HashMap, HashSet};

use anyhow::{bail, Result};
use wvbi_coordinator::store::{
    CriticalRecord, Governing, JobStateRecord, ResultRecord, ResultRow, ScenarioKey, StateKind,
    StoredMax,
};
use wvbi_core::seeds::milli;
use wvbi_core::solver::AssessWindow;
use wvbi_core::stats::{accident_probabilities, Ratios, Rung, RungOutcome, Share, Z_95};

use super::output::Cell;

/// The columns of `--probabilities` (CSV and JSON).
pub const COLUMNS: [&str; 36] = [
    "scenario_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "speed",
    "speed_unit",
    "speed_kmh",
    "ladders",
    "records",
    "eta_g_accidents",
    "eta_g_n",
    "eta_g_share",
    "eta_g_ci95_low",
    "eta_g_ci95_high",
    "eta_o_accidents",
    "eta_o_n",
    "eta_o_unknown",
    "eta_o_share",
    "eta_o_ci95_low",
    "eta_o_ci95_high",
    "eta_s_accidents",
    "eta_s_n",
    "eta_s_unknown",
    "eta_s_share",
    "eta_s_ci95_low",
    "eta_s_ci95_high",
    "eta_y_accidents",
    "eta_y_n",
    "eta_y_unknown",
    "eta_y_share",
    "eta_y_ci95_low",
    "eta_y_ci95_high",
    "governing_overturning",
    "governing_side_slip",
    "governing_yawing",
];

/// The columns the text table shows (the single modes share their n and unknown counts).
pub const TABLE_COLUMNS: [&str; 21] = [
    "scenario_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "speed",
    "speed_unit",
    "ladders",
    "records",
    "eta_g_accidents",
    "eta_g_share",
    "eta_g_ci95_low",
    "eta_g_ci95_high",
    "eta_o_n",
    "eta_o_unknown",
    "eta_o_accidents",
    "eta_s_accidents",
    "eta_y_accidents",
    "governing_overturning",
    "governing_side_slip",
    "governing_yawing",
];

/// One scenario's ladders as read from the store.
struct Scenario {
    key: ScenarioKey,
    /// Per record, its rungs.
    records: BTreeMap<u64, Vec<Rung>>,
    /// Per speed (milli of the ladder value): (value, unit, km/h).
    speeds: BTreeMap<i64, (f64, String, f64)>,
    /// Per speed: how many run rungs with η_G ≥ 1 each mode governs [overturning, side slip, yawing].
    governing: HashMap<i64, [u64; 3]>,
}

/// The maxima and governing mode of the reading `assess`; a result without a deck reading (stored
/// before it existed) gives its whole-crossing one, as `KnownJob::assessed_eta_g` does for V_c.
fn assessed(r: &ResultRow, assess: AssessWindow) -> (&[Option<StoredMax>; 4], Option<Governing>) {
    let (eta, governing) = r.assessed(assess);
    if eta[3].is_none() {
        (&r.eta, r.governing)
    } else {
        (eta, governing)
    }
}

/// The four ratios of a reading; `None` when one is missing (a vehicle model without ratios).
fn ratios(eta: &[Option<StoredMax>; 4]) -> Option<Ratios> {
    Some(Ratios {
        overturning: eta[0]?.value,
        side_slip: eta[1]?.value,
        yaw: eta[2]?.value,
        global: eta[3]?.value,
    })
}

fn share_cells(s: &Share, unknown: bool) -> Vec<Cell> {
    let mut cells = vec![Cell::UInt(s.accidents as u64), Cell::UInt(s.n as u64)];
    if unknown {
        cells.push(Cell::UInt(s.unknown as u64));
    }
    cells.extend([
        s.share.into(),
        s.wilson95.map(|w| w.low).into(),
        s.wilson95.map(|w| w.high).into(),
    ]);
    cells
}

/// The rows of `--probabilities`: one per scenario and driving speed, from every job's state
/// (`states`), the stored results (`results`, of every solver version) and the decided ladders
/// (`decided`, filtered as the query is), with the ratios of reading `assess`. With `solver_version`,
/// a chain with a result of another version is left out (the rule of `--vc`).
pub fn probability_rows(
    states: &[JobStateRecord],
    results: &[ResultRecord],
    decided: &[CriticalRecord],
    assess: AssessWindow,
    solver_version: Option<&str>,
) -> Result<Vec<Vec<Cell>>> {
    let by_job: HashMap<u64, &ResultRecord> = results.iter().map(|r| (r.job_id, r)).collect();
    let mixed: HashSet<(i64, u64)> = solver_version.map_or_else(HashSet::new, |v| {
        results
            .iter()
            .filter(|r| r.result.solver_version != v)
            .map(|r| (r.scenario.scenario_id, r.record))
            .collect()
    });
    let mut ladders: HashMap<i64, u64> = HashMap::new();
    for d in decided {
        *ladders.entry(d.scenario.scenario_id).or_default() += 1;
    }
    let mut scenarios: BTreeMap<i64, Scenario> = BTreeMap::new();
    for j in states {
        let id = j.scenario.scenario_id;
        if mixed.contains(&(id, j.record)) {
            continue;
        }
        let s = scenarios.entry(id).or_insert_with(|| Scenario {
            key: j.scenario.clone(),
            records: BTreeMap::new(),
            speeds: BTreeMap::new(),
            governing: HashMap::new(),
        });
        let at = milli(j.speed);
        s.speeds
            .entry(at)
            .or_insert_with(|| (j.speed, j.speed_unit.clone(), j.speed_kmh));
        let outcome = match j.state {
            StateKind::Done => {
                let Some(r) = by_job.get(&j.job_id) else {
                    bail!("job {} is done but has no stored result", j.job_id)
                };
                let (eta, governing) = assessed(&r.result, assess);
                match ratios(eta) {
                    Some(x) => {
                        if x.global >= 1.0 {
                            let g = s.governing.entry(at).or_default();
                            match governing {
                                Some(Governing::Overturning) => g[0] += 1,
                                Some(Governing::SideSlip) => g[1] += 1,
                                Some(Governing::Yawing) => g[2] += 1,
                                None => {}
                            }
                        }
                        RungOutcome::Run(x)
                    }
                    None => RungOutcome::NotRun,
                }
            }
            StateKind::Skipped => RungOutcome::Skipped,
            _ => RungOutcome::NotRun,
        };
        s.records.entry(j.record).or_default().push(Rung {
            speed: j.speed,
            outcome,
        });
    }
    let mut rows = Vec::new();
    for (id, s) in &scenarios {
        let records: Vec<Vec<Rung>> = s.records.values().cloned().collect();
        for p in accident_probabilities(&records) {
            let at = milli(p.speed);
            let Some((value, unit, kmh)) = s.speeds.get(&at) else {
                continue;
            };
            let k = &s.key;
            let mut row = vec![
                Cell::Int(k.scenario_id),
                Cell::Float(k.beta_deg),
                Cell::Int(k.lane as i64),
                Cell::Float(k.u3s_m_s),
                Cell::Text(k.vehicle.clone()),
                Cell::Float(*value),
                Cell::Text(unit.clone()),
                Cell::Float(*kmh),
                Cell::UInt(ladders.get(id).copied().unwrap_or(0)),
                Cell::UInt(p.global.n as u64),
            ];
            row.extend(share_cells(&p.global, false));
            for m in [&p.overturning, &p.side_slip, &p.yaw] {
                row.extend(share_cells(m, true));
            }
            let g = s.governing.get(&at).copied().unwrap_or_default();
            row.extend(g.map(Cell::UInt));
            rows.push(row);
        }
    }
    Ok(rows)
}

/// How the numbers were computed, for people reading a table.
pub fn method_line(assess: AssessWindow) -> String {
    format!(
        "probabilities: an accident is a ratio ≥ 1 in the `{}` reading (solver.assess); η_G counts a \
         rung skipped above a chain's first accident as an accident (n = records known at the speed); \
         η_o, η_s, η_y are over the rungs run, the skipped ones are unknown (`*_unknown`); rungs not \
         yet run are left out; intervals: Wilson 95 % score (z = {Z_95}); ladders: decided ladders of \
         the scenario; governing_*: the mode of each run rung with η_G ≥ 1",
        assess.as_str()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use wvbi_coordinator::store::CriticalValue;

    fn key() -> ScenarioKey {
        ScenarioKey {
            scenario_id: 3,
            beta_deg: 110.0,
            lane: 4,
            u3s_m_s: 28.16,
            vehicle: "vehicle1".into(),
        }
    }

    fn max(value: f64) -> Option<StoredMax> {
        Some(StoredMax {
            value,
            t_s: 1.0,
            x_m: 2.0,
        })
    }

    /// A job of record `record` at rung `rung` (20, 30, 40 mph) in `state`.
    fn state(record: u64, rung: u64, state: StateKind) -> JobStateRecord {
        let speed = 20.0 + 10.0 * rung as f64;
        JobStateRecord {
            job_id: record * 3 + rung + 1,
            scenario: key(),
            record,
            speed,
            speed_unit: "mph".into(),
            speed_kmh: speed * 1.609344,
            state,
        }
    }

    /// A result with deck ratios [η_o, η_s, η_y] (η_G their maximum) and a whole-crossing reading
    /// that is always an overturning accident, so that reading the wrong one shows.
    fn result(of: &JobStateRecord, deck: [f64; 3], version: &str) -> ResultRecord {
        let g = deck[0].max(deck[1]).max(deck[2]);
        let mode = [
            Governing::Overturning,
            Governing::SideSlip,
            Governing::Yawing,
        ][deck.iter().position(|&v| v == g).unwrap_or(0)];
        ResultRecord {
            job_id: of.job_id,
            scenario: of.scenario.clone(),
            record: of.record,
            speed: of.speed,
            speed_unit: of.speed_unit.clone(),
            speed_kmh: of.speed_kmh,
            result: ResultRow {
                job_id: of.job_id,
                attempt: 1,
                eta: [max(5.0), max(0.1), max(0.1), max(5.0)],
                governing: Some(Governing::Overturning),
                deck_eta: [max(deck[0]), max(deck[1]), max(deck[2]), max(g)],
                deck_governing: Some(mode),
                steps: 1,
                solver_version: version.into(),
                worker_id: 1,
                wall_time_ms: 1,
                wind_seed: 0,
                road_seed: 0,
            },
        }
    }

    fn decided(record: u64) -> CriticalRecord {
        CriticalRecord {
            scenario: key(),
            record,
            value: CriticalValue {
                m_s: 0.0,
                kmh: 0.0,
                speed: None,
                censored: false,
                first_accident_kmh: None,
                governing: None,
            },
        }
    }

    fn at(row: &[Cell], name: &str) -> Cell {
        row[COLUMNS.iter().position(|c| *c == name).unwrap()].clone()
    }

    fn float(c: Cell) -> f64 {
        match c {
            Cell::Float(v) => v,
            other => panic!("not a float: {other:?}"),
        }
    }

    /// Four records on a 20-30-40 mph ladder stopped at the first accident:
    /// - record 0: safe, safe, safe (censored);
    /// - record 1: a side-slip accident at 20 mph, then 30 and 40 skipped (V_c = 0);
    /// - record 2: safe, a yawing accident at 30, 40 skipped;
    /// - record 3: safe at 20, 30 leased (not run yet), 40 waiting.
    fn ladders() -> (Vec<JobStateRecord>, Vec<ResultRecord>, Vec<CriticalRecord>) {
        use StateKind::*;
        let safe = [0.5, 0.6, 0.7];
        let plan: [(u64, [StateKind; 3]); 4] = [
            (0, [Done, Done, Done]),
            (1, [Done, Skipped, Skipped]),
            (2, [Done, Done, Skipped]),
            (3, [Done, Leased, Waiting]),
        ];
        let mut states = Vec::new();
        let mut results = Vec::new();
        for (record, kinds) in plan {
            for (rung, kind) in kinds.into_iter().enumerate() {
                let s = state(record, rung as u64, kind);
                if kind == Done {
                    let deck = match (record, rung) {
                        (1, 0) => [0.4, 1.2, 0.9],
                        (2, 1) => [0.3, 0.8, 1.05],
                        _ => safe,
                    };
                    results.push(result(&s, deck, "1"));
                }
                states.push(s);
            }
        }
        (states, results, (0..3).map(decided).collect())
    }

    #[test]
    fn skipped_rungs_are_accidents_for_eta_g_and_unknown_for_the_single_modes() {
        let (states, results, decided) = ladders();
        let rows = probability_rows(&states, &results, &decided, AssessWindow::Deck, None).unwrap();
        assert_eq!(rows.len(), 3);
        for r in &rows {
            assert_eq!(r.len(), COLUMNS.len());
            assert_eq!(at(r, "ladders"), Cell::UInt(3));
            assert_eq!(at(r, "speed_unit"), Cell::Text("mph".into()));
        }
        let u = Cell::UInt;
        // 20 mph: four records run, one side-slip accident.
        let r = &rows[0];
        assert_eq!(at(r, "speed"), Cell::Float(20.0));
        assert_eq!(float(at(r, "speed_kmh")), 20.0 * 1.609344);
        assert_eq!(
            (at(r, "records"), at(r, "eta_g_accidents"), at(r, "eta_g_n")),
            (u(4), u(1), u(4))
        );
        assert_eq!(
            (
                at(r, "eta_s_accidents"),
                at(r, "eta_s_n"),
                at(r, "eta_s_unknown")
            ),
            (u(1), u(4), u(0))
        );
        assert_eq!(at(r, "eta_o_accidents"), u(0));
        assert_eq!(at(r, "governing_side_slip"), u(1));
        assert_eq!(float(at(r, "eta_g_share")), 0.25);
        // Wilson 95 % of 1 in 4: (0.045587, 0.699358).
        let (lo, hi) = (
            float(at(r, "eta_g_ci95_low")),
            float(at(r, "eta_g_ci95_high")),
        );
        assert!((lo - 0.045_587).abs() < 1e-6 && (hi - 0.699_358).abs() < 1e-6);
        // 30 mph: records 0 and 2 run (2 a yawing accident), record 1 skipped (an η_G accident and
        // an unknown for each single mode), record 3 not run yet (left out).
        let r = &rows[1];
        assert_eq!(
            (at(r, "records"), at(r, "eta_g_accidents"), at(r, "eta_g_n")),
            (u(3), u(2), u(3))
        );
        for m in ["eta_o", "eta_s", "eta_y"] {
            assert_eq!(at(r, &format!("{m}_n")), u(2), "{m}");
            assert_eq!(at(r, &format!("{m}_unknown")), u(1), "{m}");
        }
        assert_eq!(
            (at(r, "eta_y_accidents"), at(r, "eta_s_accidents")),
            (u(1), u(0))
        );
        assert_eq!(
            (
                at(r, "governing_yawing"),
                at(r, "governing_side_slip"),
                at(r, "governing_overturning")
            ),
            (u(1), u(0), u(0)),
            "the skipped rung has no governing mode"
        );
        // Wilson 95 % of 2 in 3 by hand: p̂ = 2/3, z² = 3.841459, d = 1 + z²/3 = 2.280486,
        // centre = (2/3 + z²/6) / d = 0.573084, half = z/d √(2/27 + z²/36) = 0.365424.
        let (lo, hi) = (
            float(at(r, "eta_g_ci95_low")),
            float(at(r, "eta_g_ci95_high")),
        );
        let z2 = Z_95 * Z_95;
        let d = 1.0 + z2 / 3.0;
        let centre = (2.0 / 3.0 + z2 / 6.0) / d;
        let half = Z_95 / d * (2.0 / 27.0 + z2 / 36.0f64).sqrt();
        assert!((lo - (centre - half)).abs() < 1e-12, "{lo}");
        assert!((hi - (centre + half)).abs() < 1e-12, "{hi}");
        assert!((lo - 0.207_659).abs() < 1e-5 && (hi - 0.938_508).abs() < 1e-5);
        // Yawing, 1 in 2: p̂ = 1/2, the interval is symmetric about 1/2.
        let (ylo, yhi) = (
            float(at(r, "eta_y_ci95_low")),
            float(at(r, "eta_y_ci95_high")),
        );
        assert!((ylo + yhi - 1.0).abs() < 1e-12 && (ylo - 0.094_531).abs() < 1e-5);
        // 40 mph: record 0 run and safe, records 1 and 2 skipped, record 3 waiting.
        let r = &rows[2];
        assert_eq!(
            (at(r, "records"), at(r, "eta_g_accidents"), at(r, "eta_o_n")),
            (u(3), u(2), u(1))
        );
        assert_eq!(at(r, "eta_o_unknown"), u(2));
        assert_eq!(at(r, "eta_o_share"), Cell::Float(0.0));
        assert_eq!(at(r, "eta_o_ci95_low"), Cell::Float(0.0));
        // What the shares of `wvbi results --csv` alone would give at 40 mph: 0 accidents in 1.
    }

    #[test]
    fn the_assessed_reading_counts_and_a_version_leaves_mixed_chains_out() {
        let (states, mut results, decided) = ladders();
        // Over the whole crossing every run rung is an overturning accident.
        let rows =
            probability_rows(&states, &results, &decided, AssessWindow::Crossing, None).unwrap();
        assert_eq!(at(&rows[0], "eta_g_accidents"), Cell::UInt(4));
        assert_eq!(at(&rows[0], "governing_overturning"), Cell::UInt(4));
        // Record 2's 30 mph result of another version: with --solver-version 1, record 2 is out.
        let i = results
            .iter()
            .position(|r| r.record == 2 && r.speed == 30.0)
            .unwrap();
        results[i].result.solver_version = "0.9".into();
        let rows =
            probability_rows(&states, &results, &decided, AssessWindow::Deck, Some("1")).unwrap();
        assert_eq!(at(&rows[0], "records"), Cell::UInt(3));
        assert_eq!(at(&rows[1], "eta_g_accidents"), Cell::UInt(1));
        // A result stored before the deck reading existed is read over the whole crossing.
        results[0].result.deck_eta = [None; 4];
        let rows = probability_rows(&states, &results, &decided, AssessWindow::Deck, None).unwrap();
        assert_eq!(at(&rows[0], "eta_o_accidents"), Cell::UInt(1));
        // A done job without its result is an error, not a silent gap.
        let err = probability_rows(&states, &results[1..], &decided, AssessWindow::Deck, None)
            .unwrap_err();
        assert_eq!(err.to_string(), "job 1 is done but has no stored result");
    }
}
