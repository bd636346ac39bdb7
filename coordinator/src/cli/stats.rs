//! `wvbi results --stats`: the bootstrap of each scenario's V_c sample (paper §4.1, Eq. 7, Figs 8–10)
//! with the fits of Eqs. 8–9 (Table 2) and the records a target Ŵ95 needs (Eq. 9), from the critical
//! speeds decided so far (docs/physics.md §8). Nothing is simulated: the V_c sets are read from the
//! store, so the query works on an unfinished campaign and says how many decided ladders each row
//! rests on. A scenario's bootstrap curve is the one the coordinator stored when that curve's
//! fingerprint (sample, seed, B, method) is the one of the sample read now, and is computed otherwise;
//! both are the same numbers bit for bit.

use std::collections::{BTreeMap, HashMap};

use anyhow::Result;
use wvbi_coordinator::service::statistics::{bootstrap_seed, scenario_samples, ScenarioSample};
use wvbi_coordinator::store::{CriticalRecord, SampleFingerprint, ScenarioKey, ScenarioStatistics};
use wvbi_core::seeds::milli;
use wvbi_core::stats::{
    bootstrap, bootstrap_many, fit_inverse_sqrt, fit_points, fit_power_law, records_needed,
    AdmissibleGust, BootstrapCurve, BootstrapOptions, RecordsRule,
};

use super::output::Cell;

/// Options of the bootstrap query.
#[derive(Debug, Clone, Copy)]
pub struct StatsOptions {
    /// Resamples per N_r (B).
    pub replicates: usize,
    /// Target Ŵ95 for the records needed.
    pub target_w95: f64,
    pub rule: RecordsRule,
    /// One row per N_r instead of one per scenario.
    pub curve: bool,
}

/// The answer of the query: columns, rows, and where the curves came from.
pub struct StatsTable {
    pub columns: Vec<&'static str>,
    pub rows: Vec<Vec<Cell>>,
    pub sources: CurveSources,
}

/// How many scenarios' curves a query took from the store and how many it computed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CurveSources {
    pub stored: usize,
    pub computed: usize,
}

/// The scenario and how many decided records a row rests on.
const KEY_COLUMNS: [&str; 6] = [
    "scenario_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "records",
];

/// After the key, one row per scenario (Table 2's layout).
const SUMMARY_COLUMNS: [&str; 15] = [
    "censored",
    "zero",
    "mean_vc_kmh",
    "p2_5_kmh",
    "p97_5_kmh",
    "w95_kmh",
    "w95_normalised",
    "fit_a",
    "fit_b",
    "fit_r2",
    "eq9_a",
    "eq9_r2",
    "target_w95",
    "records_needed",
    "note",
];

/// After the key, one row per scenario and N_r (`--curve`).
const CURVE_COLUMNS: [&str; 6] = [
    "n_r",
    "mean_vc_kmh",
    "p2_5_kmh",
    "p97_5_kmh",
    "w95_kmh",
    "w95_normalised",
];

/// The columns of the query.
pub fn columns(curve: bool) -> Vec<&'static str> {
    let tail: &[&str] = if curve {
        &CURVE_COLUMNS
    } else {
        &SUMMARY_COLUMNS
    };
    KEY_COLUMNS.iter().chain(tail).copied().collect()
}

fn key_cells(k: &ScenarioKey, records: usize) -> Vec<Cell> {
    vec![
        Cell::Int(k.scenario_id),
        Cell::Float(k.beta_deg),
        Cell::Int(k.lane as i64),
        Cell::Float(k.u3s_m_s),
        Cell::Text(k.vehicle.clone()),
        Cell::UInt(records as u64),
    ]
}

/// The rows of the query: per scenario (or per scenario and N_r), from the decided critical speeds of
/// a campaign with seed `campaign_seed`, every curve computed now. Returns the columns and the rows.
pub fn stats_rows(
    records: &[CriticalRecord],
    campaign_seed: u64,
    o: StatsOptions,
) -> Result<(Vec<&'static str>, Vec<Vec<Cell>>)> {
    let t = stats_rows_using(records, campaign_seed, o, &[])?;
    Ok((t.columns, t.rows))
}

/// [`stats_rows`], taking a scenario's curve from `stored` when its fingerprint is the one of the
/// scenario's sample with these options, and computing the others (in parallel on the global thread
/// pool; the numbers do not depend on it). Also says how many came from where.
pub fn stats_rows_using(
    records: &[CriticalRecord],
    campaign_seed: u64,
    o: StatsOptions,
    stored: &[ScenarioStatistics],
) -> Result<StatsTable> {
    let samples = scenario_samples(records);
    let stored: HashMap<i64, &ScenarioStatistics> =
        stored.iter().map(|s| (s.scenario_id, s)).collect();
    let seeds: Vec<u64> = samples
        .iter()
        .map(|s| bootstrap_seed(campaign_seed, &s.key))
        .collect();
    let mut curves: Vec<Option<BootstrapCurve>> = samples
        .iter()
        .zip(&seeds)
        .map(|(s, &seed)| {
            let st = stored.get(&s.key.scenario_id)?;
            (st.fingerprint == SampleFingerprint::of(&s.vc_kmh, seed, o.replicates))
                .then(|| st.curve())
        })
        .collect();
    let missing: Vec<usize> = (0..samples.len())
        .filter(|&i| curves[i].is_none())
        .collect();
    let jobs: Vec<(u64, &[f64])> = missing
        .iter()
        .map(|&i| (seeds[i], &samples[i].vc_kmh[..]))
        .collect();
    let options = BootstrapOptions {
        replicates: o.replicates,
        ..Default::default()
    };
    for (&i, c) in missing.iter().zip(bootstrap_many(&jobs, &options)) {
        curves[i] = Some(c?);
    }
    let sources = CurveSources {
        stored: samples.len() - missing.len(),
        computed: missing.len(),
    };
    let mut rows = Vec::new();
    for (s, curve) in samples.iter().zip(curves.into_iter().flatten()) {
        let k = &s.key;
        if o.curve {
            for p in &curve.points {
                let mut row = key_cells(k, s.vc_kmh.len());
                row.extend([
                    Cell::UInt(p.n_r as u64),
                    Cell::Float(p.mean),
                    Cell::Float(p.p2_5),
                    Cell::Float(p.p97_5),
                    Cell::Float(p.w95),
                    p.w95_normalised.into(),
                ]);
                rows.push(row);
            }
        } else {
            rows.push(summary_row(s, &curve, o)?);
        }
    }
    Ok(StatsTable {
        columns: columns(o.curve),
        rows,
        sources,
    })
}

fn summary_row(s: &ScenarioSample, curve: &BootstrapCurve, o: StatsOptions) -> Result<Vec<Cell>> {
    let mut row = key_cells(&s.key, s.vc_kmh.len());
    row.extend([Cell::UInt(s.censored as u64), Cell::UInt(s.zeros as u64)]);
    let Some(last) = curve.points.last() else {
        row.extend(std::iter::repeat_n(Cell::Null, 11));
        row.push(Cell::Text("no decided records".into()));
        return Ok(row);
    };
    row.extend([
        Cell::Float(last.mean),
        Cell::Float(last.p2_5),
        Cell::Float(last.p97_5),
        Cell::Float(last.w95),
        last.w95_normalised.into(),
    ]);
    let points = fit_points(curve);
    let free = fit_power_law(&points);
    let eq9 = fit_inverse_sqrt(&points);
    row.extend([
        free.map(|f| f.a).into(),
        free.map(|f| f.b).into(),
        free.and_then(|f| f.r_squared).into(),
        eq9.map(|f| f.a).into(),
        eq9.and_then(|f| f.r_squared).into(),
        Cell::Float(o.target_w95),
    ]);
    let (needed, note) = match last.w95_normalised {
        None => (
            Cell::Null,
            "unsafe at every speed (mean V_c 0): left out of the fits",
        ),
        Some(0.0) => (
            Cell::UInt(s.vc_kmh.len() as u64),
            "every record gives the same V_c",
        ),
        Some(w) => (
            Cell::UInt(records_needed(s.vc_kmh.len(), w, o.target_w95, o.rule)? as u64),
            "",
        ),
    };
    row.push(needed);
    row.push(Cell::Text(note.into()));
    Ok(row)
}

/// [`method_line`] with where the curves came from.
pub fn method_line_with(o: StatsOptions, sources: CurveSources) -> String {
    format!(
        "{}; curves of scenarios: {} read from the coordinator's stored statistics, {} computed now",
        method_line(o),
        sources.stored,
        sources.computed
    )
}

/// The columns of `--stats --replicate-means`.
pub const REPLICATE_COLUMNS: [&str; 9] = [
    "scenario_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "records",
    "n_r",
    "replicate",
    "replicate_mean_kmh",
];

/// Every replicate mean of every scenario's bootstrap, for the scatter of paper Fig. 8: one row per
/// scenario, N_r (all of 1…N, or only `n_r`) and replicate, in draw order. The same draws as `--stats`
/// (the scenario's seed, stream N_r), so their mean is the `--stats --curve` row's `mean_vc_kmh`.
pub fn replicate_rows(
    records: &[CriticalRecord],
    campaign_seed: u64,
    replicates: usize,
    n_r: Option<usize>,
) -> Result<Vec<Vec<Cell>>> {
    let mut rows = Vec::new();
    for s in scenario_samples(records) {
        let n = s.vc_kmh.len();
        let (lo, hi) = match n_r {
            Some(k) if k > n => continue,
            Some(k) => (k, Some(k)),
            None => (1, None),
        };
        let options = BootstrapOptions {
            replicates,
            min_records: lo,
            max_records: hi,
            keep_replicates: true,
        };
        let curve = bootstrap(&s.vc_kmh, bootstrap_seed(campaign_seed, &s.key), &options)?;
        for p in &curve.points {
            for (i, m) in p.replicate_means.iter().flatten().enumerate() {
                let mut row = key_cells(&s.key, n);
                row.extend([
                    Cell::UInt(p.n_r as u64),
                    Cell::UInt(i as u64),
                    Cell::Float(*m),
                ]);
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// How the numbers were computed, for people reading a table.
pub fn method_line(o: StatsOptions) -> String {
    format!(
        "bootstrap: B = {} resamples of size N_r with replacement per N_r = 1…N, percentiles by linear \
         interpolation between order statistics (type 7), seeded from the campaign seed and the \
         scenario; fits in log space over N_r with Ŵ95 > 0 (fit: Ŵ95 = a N_r^b, Eq. 8; eq9: a/√N_r); \
         records needed for Ŵ95 = {} by {}",
        o.replicates,
        o.target_w95,
        match o.rule {
            RecordsRule::Eq9 => "N_test (Ŵ95,test / target)² (Eq. 9)",
            _ => "the printed Eq. 10",
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use wvbi_coordinator::store::CriticalValue;

    fn record(id: i64, record: u64, kmh: f64, censored: bool) -> CriticalRecord {
        CriticalRecord {
            scenario: ScenarioKey {
                scenario_id: id,
                beta_deg: 110.0,
                lane: 4,
                u3s_m_s: 28.16,
                vehicle: "vehicle1".into(),
            },
            record,
            value: CriticalValue {
                m_s: kmh / 3.6,
                kmh,
                speed: None,
                censored,
                first_accident_kmh: None,
                governing: None,
            },
        }
    }

    fn options() -> StatsOptions {
        StatsOptions {
            replicates: 1000,
            target_w95: 0.15,
            rule: RecordsRule::Eq9,
            curve: false,
        }
    }

    fn col(row: &[Cell], name: &str) -> Cell {
        row[columns(false).iter().position(|c| *c == name).unwrap()].clone()
    }

    fn float(c: Cell) -> f64 {
        match c {
            Cell::Float(v) => v,
            other => panic!("not a float: {other:?}"),
        }
    }

    #[test]
    fn replicate_means_are_the_draws_of_the_curve() {
        let vc: Vec<CriticalRecord> = [40.0, 60.0, 80.0, 100.0, 100.0]
            .iter()
            .enumerate()
            .map(|(r, &v)| record(3, r as u64, v, false))
            .collect();
        let rows = replicate_rows(&vc, 7, 200, None).unwrap();
        assert_eq!(rows.len(), 5 * 200, "B rows per N_r = 1…5");
        let curve = StatsOptions {
            curve: true,
            replicates: 200,
            ..options()
        };
        let (columns, curve_rows) = stats_rows(&vc, 7, curve).unwrap();
        let mean_col = columns.iter().position(|c| *c == "mean_vc_kmh").unwrap();
        for (i, n_r) in (1..=5u64).enumerate() {
            let of_n: Vec<f64> = rows
                .iter()
                .filter(|r| r[6] == Cell::UInt(n_r))
                .map(|r| float(r[8].clone()))
                .collect();
            assert_eq!(of_n.len(), 200);
            // Every replicate mean is a mean of N_r sample values; their average is the curve's mean.
            assert!(of_n.iter().all(|m| (40.0..=100.0).contains(m)));
            let avg = of_n.iter().sum::<f64>() / 200.0;
            let want = float(curve_rows[i][mean_col].clone());
            assert!((avg - want).abs() < 1e-9, "N_r {n_r}: {avg} vs {want}");
        }
        // At N_r = 1 the replicate means are sample values.
        assert!(rows[..200]
            .iter()
            .all(|r| [40.0, 60.0, 80.0, 100.0].contains(&float(r[8].clone()))));
        assert_eq!(replicate_rows(&vc, 7, 200, Some(3)).unwrap().len(), 200);
        assert!(replicate_rows(&vc, 7, 200, Some(6)).unwrap().is_empty());
    }

    #[test]
    fn one_row_per_scenario_with_its_counts_and_notes() {
        let mut vc: Vec<CriticalRecord> = (0..4).map(|r| record(1, r, 128.75, true)).collect();
        vc.extend((0..3).map(|r| record(2, r, 0.0, false)));
        vc.extend(
            [40.0, 60.0, 80.0, 100.0]
                .iter()
                .enumerate()
                .map(|(r, &v)| record(3, r as u64, v, false)),
        );
        let (columns, rows) = stats_rows(&vc, 7, options()).unwrap();
        assert_eq!(columns.len(), 21);
        assert_eq!(rows.len(), 3);
        // Every record censored at the top speed: zero width, no more records needed.
        let r = &rows[0];
        assert_eq!(col(r, "records"), Cell::UInt(4));
        assert_eq!(col(r, "censored"), Cell::UInt(4));
        assert_eq!(float(col(r, "w95_kmh")), 0.0);
        assert_eq!(col(r, "records_needed"), Cell::UInt(4));
        // Mean 0: unsafe at every speed, no Ŵ95, no fit, no records needed.
        let r = &rows[1];
        assert_eq!(col(r, "zero"), Cell::UInt(3));
        assert_eq!(col(r, "w95_normalised"), Cell::Null);
        assert_eq!(col(r, "fit_b"), Cell::Null);
        assert_eq!(col(r, "records_needed"), Cell::Null);
        assert!(matches!(col(r, "note"), Cell::Text(t) if t.starts_with("unsafe at every speed")));
        // 40, 60, 80, 100 km/h: the mean of 1000 replicate means of size 4 is within 5 standard
        // errors (σ/√4/√1000 = 0.35 km/h) of 70; the percentiles lie inside the sample's range.
        let r = &rows[2];
        let mean = float(col(r, "mean_vc_kmh"));
        assert!((mean - 70.0).abs() < 5.0 * 0.354, "{mean}");
        let (lo, hi) = (float(col(r, "p2_5_kmh")), float(col(r, "p97_5_kmh")));
        assert!(
            (40.0..70.0).contains(&lo) && (70.0..=100.0).contains(&hi),
            "{lo} {hi}"
        );
        let w = float(col(r, "w95_normalised"));
        assert!((float(col(r, "w95_kmh")) / mean - w).abs() < 1e-12);
        // Records needed by Eq. 9 from this pilot of 4.
        let needed = (4.0 * (w / 0.15) * (w / 0.15)).ceil() as u64;
        assert_eq!(col(r, "records_needed"), Cell::UInt(needed));
        // The same seed gives the same table; the curve layout has one row per N_r.
        assert_eq!(stats_rows(&vc, 7, options()).unwrap().1, rows);
        let curve = StatsOptions {
            curve: true,
            ..options()
        };
        let (columns, rows) = stats_rows(&vc, 7, curve).unwrap();
        assert_eq!(columns.len(), 12);
        assert_eq!(rows.len(), 4 + 3 + 4);
    }

    /// Cells compared by their bits (a float's sign of zero and NaN payload included).
    fn bits(rows: &[Vec<Cell>]) -> Vec<Vec<String>> {
        rows.iter()
            .map(|r| {
                r.iter()
                    .map(|c| match c {
                        Cell::Float(v) => format!("f{:016x}", v.to_bits()),
                        other => format!("{other:?}"),
                    })
                    .collect()
            })
            .collect()
    }

    /// The curves a coordinator stores for `vc`, through their stored bytes.
    fn stored_curves(vc: &[CriticalRecord], campaign_seed: u64) -> Vec<ScenarioStatistics> {
        scenario_samples(vc)
            .iter()
            .map(|s| {
                let seed = bootstrap_seed(campaign_seed, &s.key);
                let c = wvbi_core::stats::bootstrap(&s.vc_kmh, seed, &Default::default()).unwrap();
                let mut st = ScenarioStatistics::new(s.key.scenario_id, &s.vc_kmh, &c, 1).unwrap();
                let bytes = ScenarioStatistics::encode_points(&st.points);
                st.points = ScenarioStatistics::decode_points(
                    st.scenario_id,
                    &bytes,
                    st.fingerprint.records,
                )
                .unwrap();
                st
            })
            .collect()
    }

    #[test]
    fn stored_curves_give_the_rows_computed_now_bit_for_bit() {
        // Censored at the top, zeros among spread values, all zero, a constant sample.
        let mut vc: Vec<CriticalRecord> = [128.75, 0.0, 56.3, 128.75, 88.5, 0.0, 72.42]
            .iter()
            .enumerate()
            .map(|(r, &v)| record(1, r as u64, v, v == 128.75))
            .collect();
        vc.extend((0..3).map(|r| record(2, r, 0.0, false)));
        vc.extend((0..5).map(|r| record(3, r, 96.56, false)));
        let stored = stored_curves(&vc, 7);
        for curve in [false, true] {
            let o = StatsOptions { curve, ..options() };
            let (c0, now) = stats_rows(&vc, 7, o).unwrap();
            let t = stats_rows_using(&vc, 7, o, &stored).unwrap();
            assert_eq!(c0, t.columns);
            assert_eq!(bits(&now), bits(&t.rows));
            assert_eq!(
                t.sources,
                CurveSources {
                    stored: 3,
                    computed: 0
                }
            );
        }
        // A stored curve of another sample, seed or B is not used, and changes nothing.
        let mut more = vc.clone();
        more.push(record(3, 5, 104.6, false));
        let (_, now) = stats_rows(&more, 7, options()).unwrap();
        let mixed = stats_rows_using(&more, 7, options(), &stored).unwrap();
        assert_eq!(bits(&now), bits(&mixed.rows));
        assert_eq!((mixed.sources.stored, mixed.sources.computed), (2, 1));
        let other_seed = stats_rows_using(&vc, 8, options(), &stored).unwrap();
        assert_eq!(other_seed.sources.computed, 3);
        let b500 = StatsOptions {
            replicates: 500,
            ..options()
        };
        let (_, now) = stats_rows(&vc, 7, b500).unwrap();
        let other_b = stats_rows_using(&vc, 7, b500, &stored).unwrap();
        assert_eq!(bits(&now), bits(&other_b.rows));
        assert_eq!(other_b.sources.computed, 3);
    }
}

/// `--cwc` options: the k of μ − kσ, and with `uc` the driving speeds (km/h) U_c is read for.
#[derive(Debug, Clone)]
pub struct CwcOptions {
    pub k: f64,
    pub uc: bool,
    pub driving_kmh: Vec<f64>,
    /// Lanes of the bridge, for the opposite-direction rows of the polar data.
    pub lanes: u32,
}

const CWC_COLUMNS: [&str; 10] = [
    "beta_deg",
    "lane",
    "vehicle",
    "u3s_m_s",
    "records",
    "mean_vc_kmh",
    "sd_vc_kmh",
    "k",
    "lower_vc_kmh",
    "note",
];

const UC_COLUMNS: [&str; 9] = [
    "beta_deg",
    "lane",
    "vehicle",
    "from_beta_deg",
    "from_lane",
    "driving_speed_kmh",
    "u_c_m_s",
    "reading",
    "records",
];

/// (β, lane, vehicle) → gust level → (β, U_3s, decided V_c km/h).
pub(super) type Curves = BTreeMap<(i64, u32, String), BTreeMap<i64, (f64, f64, Vec<f64>)>>;

/// The decided critical speeds grouped into critical wind curves (shared by `--cwc` and `--protocol`).
pub(super) fn curves(records: &[CriticalRecord]) -> Curves {
    let mut by: Curves = BTreeMap::new();
    for r in records {
        let k = &r.scenario;
        by.entry((milli(k.beta_deg), k.lane, k.vehicle.clone()))
            .or_default()
            .entry(milli(k.u3s_m_s))
            .or_insert_with(|| (k.beta_deg, k.u3s_m_s, Vec::new()))
            .2
            .push(r.value.kmh);
    }
    by
}

/// Critical wind curves (paper §4.3, Figs 7, 11–12) per (β, lane, vehicle) over the gust levels, or
/// with `uc` the admissible gust U_c for each driving speed (Fig. 13), with the opposite-direction
/// rows of the polar plot. A gust level with fewer than two decided records has no σ and is left
/// out (its row says so).
pub fn cwc_rows(
    records: &[CriticalRecord],
    o: &CwcOptions,
) -> Result<(Vec<&'static str>, Vec<Vec<Cell>>)> {
    let mut rows = Vec::new();
    for ((_, lane, vehicle), levels) in curves(records) {
        let beta = levels.values().next().map_or(f64::NAN, |l| l.0);
        let usable: Vec<(f64, &[f64])> = levels
            .values()
            .filter(|l| l.2.len() >= 2)
            .map(|l| (l.1, l.2.as_slice()))
            .collect();
        let curve = wvbi_core::stats::critical_wind_curve(&usable, o.k)?;
        if !o.uc {
            for (_, u3s, sample) in levels.values() {
                let p = curve.points.iter().find(|p| p.u3s == *u3s);
                rows.push(vec![
                    Cell::Float(beta),
                    Cell::Int(lane as i64),
                    Cell::Text(vehicle.clone()),
                    Cell::Float(*u3s),
                    Cell::UInt(sample.len() as u64),
                    p.map(|p| p.mean).into(),
                    p.map(|p| p.std_dev).into(),
                    Cell::Float(o.k),
                    p.map(|p| p.lower).into(),
                    Cell::Text(if p.is_some() {
                        String::new()
                    } else {
                        "fewer than 2 decided records: no σ".into()
                    }),
                ]);
            }
            continue;
        }
        let records: usize = usable.iter().map(|l| l.1.len()).sum();
        let mirror = wvbi_core::stats::opposite_direction_case(beta, lane, o.lanes);
        for &v in &o.driving_kmh {
            let (u_c, reading) = match wvbi_core::stats::admissible_gust(&curve, v) {
                Some(AdmissibleGust::Crossing { u_c }) => (Cell::Float(u_c), "interpolated"),
                Some(AdmissibleGust::UnsafeAtEveryGust { u3s }) => (
                    Cell::Float(u3s),
                    "below the lowest gust level (unsafe at every level)",
                ),
                Some(AdmissibleGust::SafeUpToHighestGust { u3s }) => (
                    Cell::Float(u3s),
                    "above the highest gust level (safe at every level)",
                ),
                _ => (Cell::Null, "no gust level with 2 decided records"),
            };
            let cases = std::iter::once((beta, lane)).chain(mirror);
            for (b, l) in cases {
                rows.push(vec![
                    Cell::Float(b),
                    Cell::Int(l as i64),
                    Cell::Text(vehicle.clone()),
                    Cell::Float(beta),
                    Cell::Int(lane as i64),
                    Cell::Float(v),
                    u_c.clone(),
                    Cell::Text(reading.into()),
                    Cell::UInt(records as u64),
                ]);
            }
        }
    }
    let columns: &[&'static str] = if o.uc { &UC_COLUMNS } else { &CWC_COLUMNS };
    Ok((columns.to_vec(), rows))
}

#[cfg(test)]
mod cwc_tests {
    use super::*;
    use wvbi_coordinator::store::CriticalValue;

    fn record(beta: f64, lane: u32, u3s: f64, kmh: f64) -> CriticalRecord {
        CriticalRecord {
            scenario: ScenarioKey {
                scenario_id: milli(u3s),
                beta_deg: beta,
                lane,
                u3s_m_s: u3s,
                vehicle: "vehicle1".into(),
            },
            record: 0,
            value: CriticalValue {
                m_s: kmh / 3.6,
                kmh,
                speed: None,
                censored: false,
                first_accident_kmh: None,
                governing: None,
            },
        }
    }

    #[test]
    fn curve_and_admissible_gust_on_a_hand_made_table() {
        // Gust 20: V_c 100, 120 (μ 110, σ 14.142, μ − 2σ 81.716); gust 30: 60, 80 (μ 70, μ − 2σ
        // 41.716); gust 40: only one record (no σ).
        let vc = vec![
            record(110.0, 4, 20.0, 100.0),
            record(110.0, 4, 20.0, 120.0),
            record(110.0, 4, 30.0, 60.0),
            record(110.0, 4, 30.0, 80.0),
            record(110.0, 4, 40.0, 10.0),
        ];
        let mut o = CwcOptions {
            k: 2.0,
            uc: false,
            driving_kmh: vec![64.3738, 100.0, 30.0],
            lanes: 4,
        };
        let (columns, rows) = cwc_rows(&vc, &o).unwrap();
        let at = |row: &Vec<Cell>, name: &str| {
            row[columns.iter().position(|c| *c == name).unwrap()].clone()
        };
        assert_eq!(rows.len(), 3);
        assert_eq!(at(&rows[0], "mean_vc_kmh"), Cell::Float(110.0));
        let lower = 110.0 - 2.0 * 200f64.sqrt();
        assert!(
            matches!(at(&rows[0], "lower_vc_kmh"), Cell::Float(v) if (v - lower).abs() < 1e-12)
        );
        assert_eq!(at(&rows[2], "lower_vc_kmh"), Cell::Null);
        o.uc = true;
        let (columns, rows) = cwc_rows(&vc, &o).unwrap();
        let at = |row: &Vec<Cell>, name: &str| {
            row[columns.iter().position(|c| *c == name).unwrap()].clone()
        };
        // Two rows per speed: the case and its opposite direction (290°, Lane 1).
        assert_eq!(rows.len(), 6);
        assert_eq!(at(&rows[1], "beta_deg"), Cell::Float(290.0));
        assert_eq!(at(&rows[1], "lane"), Cell::Int(1));
        // 64.3738 km/h (40 mph): between 81.716 at 20 and 41.716 at 30 m/s.
        let want = 20.0 + (lower - 64.3738) / 40.0 * 10.0;
        assert!(matches!(at(&rows[0], "u_c_m_s"), Cell::Float(v) if (v - want).abs() < 1e-9));
        assert!(matches!(at(&rows[2], "reading"), Cell::Text(t) if t.starts_with("below")));
        assert!(matches!(at(&rows[4], "reading"), Cell::Text(t) if t.starts_with("above")));
    }
}
