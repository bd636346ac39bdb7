//! `wvbi results --protocol FILE`: an operator's wind protocol table against the critical wind curves
//! (paper §4.3, Figs 7, 11–13; docs/physics.md §8).
//!
//! The table (CSV) gives, per driving speed, the highest 3-s gust at which the protocol lets traffic
//! cross, optionally for a range of wind incidence angles β. Per (β, lane, vehicle) curve of the store
//! (μ − kσ of V_c over the gust levels, as `--cwc --uc` computes it, with the opposite-direction case of
//! the polar plot) and per protocol row that applies to its β, the admissible gust U_c at the row's
//! driving speed is read off the curve and compared with the row's gust: a protocol that allows gusts
//! above U_c allows gusts the curve calls unsafe.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use wvbi_coordinator::store::CriticalRecord;
use wvbi_core::stats::{
    admissible_gust, critical_wind_curve, opposite_direction_case, AdmissibleGust,
};

use super::output::Cell;

/// km/h per mph.
const KMH_PER_MPH: f64 = 1.609344;

/// |max gust − U_c| at or below this, m/s, is agreement.
pub const AGREES_M_S: f64 = 0.05;

/// The columns of the protocol table's header: two required, the β pair optional (both or neither).
const SPEED: &str = "driving_speed_mph";
const GUST: &str = "max_gust_m_s";
const BETA_MIN: &str = "beta_min_deg";
const BETA_MAX: &str = "beta_max_deg";

const BETA_ALLOWED: &str = "an angle from 0 to 360 degrees";

const ALLOWED_HEADER: &str =
    "driving_speed_mph,max_gust_m_s and optionally beta_min_deg,beta_max_deg (both or neither)";

/// One row of a protocol table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProtocolRow {
    /// Its line in the file (1 is the header).
    pub line: usize,
    pub driving_speed_mph: f64,
    /// The highest 3-s gust the protocol allows at that speed.
    pub max_gust_m_s: f64,
    /// The closed β range the row applies to; `None`: every β.
    pub beta_deg: Option<(f64, f64)>,
}

impl ProtocolRow {
    /// Whether the row applies to a wind at `beta` (closed range, 1e-6° tolerance).
    pub(super) fn applies(&self, beta: f64) -> bool {
        self.beta_deg
            .is_none_or(|(lo, hi)| beta >= lo - 1e-6 && beta <= hi + 1e-6)
    }
}

/// Reads a protocol table (see [`parse`]).
pub fn read(path: &Path) -> Result<Vec<ProtocolRow>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the protocol table", path.display()))?;
    parse(&text, path)
}

/// A cell as a finite number from 0 to `max`, or an error naming the file, line, column and what is
/// allowed.
fn number(
    cell: &str,
    path: &Path,
    line: usize,
    column: &str,
    max: f64,
    allowed: &str,
) -> Result<f64> {
    let at = || format!("{} line {line}, column {column}", path.display());
    let Ok(v) = cell.parse::<f64>() else {
        bail!("{}: `{cell}` is not a number; allowed: {allowed}", at())
    };
    if !v.is_finite() {
        bail!(
            "{}: `{cell}` is not a finite number; allowed: {allowed}",
            at()
        )
    }
    if v < 0.0 {
        bail!("{}: {v} is negative; allowed: {allowed}", at())
    }
    if v > max {
        bail!("{}: {v} is too large; allowed: {allowed}", at())
    }
    Ok(v)
}

/// Parses a protocol table: a header line with `driving_speed_mph` and `max_gust_m_s` and optionally
/// both `beta_min_deg` and `beta_max_deg` (any order), then one row per line (blank lines are
/// skipped; cells are trimmed, not quoted). A row whose two β cells are empty applies to every β.
/// Every error names `path`, the line and the column with what is allowed.
pub fn parse(text: &str, path: &Path) -> Result<Vec<ProtocolRow>> {
    let file = path.display();
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim()));
    let Some((_, head)) = lines.next().filter(|(_, l)| !l.is_empty()) else {
        bail!("{file} line 1: no header; allowed: {ALLOWED_HEADER}")
    };
    let header: Vec<&str> = head.split(',').map(str::trim).collect();
    let mut index = BTreeMap::new();
    for (i, name) in header.iter().enumerate() {
        if ![SPEED, GUST, BETA_MIN, BETA_MAX].contains(name) {
            bail!("{file} line 1: unknown column `{name}`; allowed: {ALLOWED_HEADER}")
        }
        if index.insert(*name, i).is_some() {
            bail!("{file} line 1: column `{name}` appears twice; allowed: {ALLOWED_HEADER}")
        }
    }
    for need in [SPEED, GUST] {
        if !index.contains_key(need) {
            bail!("{file} line 1: no column `{need}`; allowed: {ALLOWED_HEADER}")
        }
    }
    match (index.get(BETA_MIN), index.get(BETA_MAX)) {
        (Some(_), None) => bail!(
            "{file} line 1: column `{BETA_MIN}` without `{BETA_MAX}`; allowed: both or neither"
        ),
        (None, Some(_)) => bail!(
            "{file} line 1: column `{BETA_MAX}` without `{BETA_MIN}`; allowed: both or neither"
        ),
        _ => {}
    }
    let mut rows = Vec::new();
    for (line, l) in lines {
        if l.is_empty() {
            continue;
        }
        let cells: Vec<&str> = l.split(',').map(str::trim).collect();
        if cells.len() != header.len() {
            bail!(
                "{file} line {line}: {} cells; allowed: {} as in the header ({head})",
                cells.len(),
                header.len()
            )
        }
        let cell = |name: &str| index.get(name).map(|&i| cells[i]);
        let speed = number(
            cell(SPEED).unwrap_or_default(),
            path,
            line,
            SPEED,
            f64::INFINITY,
            "a driving speed ≥ 0, mph",
        )?;
        let gust = number(
            cell(GUST).unwrap_or_default(),
            path,
            line,
            GUST,
            f64::INFINITY,
            "a 3-s gust ≥ 0, m/s",
        )?;
        let beta = match (cell(BETA_MIN), cell(BETA_MAX)) {
            (Some(lo), Some(hi)) if !(lo.is_empty() && hi.is_empty()) => {
                for (name, v, other, w) in
                    [(BETA_MIN, lo, BETA_MAX, hi), (BETA_MAX, hi, BETA_MIN, lo)]
                {
                    if v.is_empty() {
                        bail!(
                            "{file} line {line}, column {name}: empty while {other} is {w}; \
                             allowed: both β cells empty (every β) or both angles"
                        )
                    }
                }
                let lo = number(lo, path, line, BETA_MIN, 360.0, BETA_ALLOWED)?;
                let hi = number(hi, path, line, BETA_MAX, 360.0, BETA_ALLOWED)?;
                if lo > hi {
                    bail!(
                        "{file} line {line}, columns {BETA_MIN} and {BETA_MAX}: {lo} > {hi}; \
                         allowed: {BETA_MIN} ≤ {BETA_MAX} (a range across 0° is two rows)"
                    )
                }
                Some((lo, hi))
            }
            _ => None,
        };
        rows.push(ProtocolRow {
            line,
            driving_speed_mph: speed,
            max_gust_m_s: gust,
            beta_deg: beta,
        });
    }
    if rows.is_empty() {
        bail!("{file}: no rows after the header; allowed: one row per driving speed (and β range)")
    }
    Ok(rows)
}

/// The columns of `--protocol`.
pub const COLUMNS: [&str; 17] = [
    "beta_deg",
    "lane",
    "vehicle",
    "from_beta_deg",
    "from_lane",
    "protocol_line",
    "driving_speed_mph",
    "driving_speed_kmh",
    "beta_min_deg",
    "beta_max_deg",
    "max_gust_m_s",
    "k",
    "u_c_m_s",
    "u_c_minus_max_gust_m_s",
    "verdict",
    "edge_gust_m_s",
    "records",
];

/// The verdict of one protocol row on one curve.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Verdict {
    /// max gust > U_c: the gusts in (U_c, max gust] are allowed but unsafe by the curve.
    AllowsUnsafe,
    /// max gust < U_c.
    Stricter,
    /// |max gust − U_c| ≤ [`AGREES_M_S`].
    Agrees,
    /// μ − kσ is below the driving speed already at the lowest gust level.
    UnsafeAtEveryGust,
    /// μ − kσ stays above the driving speed up to the highest gust level.
    SafeUpToHighestGust,
    /// No gust level with two decided records.
    NoCurve,
}

impl Verdict {
    fn as_str(self) -> &'static str {
        match self {
            Verdict::AllowsUnsafe => "protocol allows unsafe",
            Verdict::Stricter => "protocol stricter",
            Verdict::Agrees => "agrees",
            Verdict::UnsafeAtEveryGust => "unsafe at every gust level",
            Verdict::SafeUpToHighestGust => "safe up to the highest gust level",
            Verdict::NoCurve => "no curve",
        }
    }
}

/// The verdict, U_c and the gust level an edge reading refers to.
fn verdict(reading: Option<AdmissibleGust>, max_gust: f64) -> (Verdict, Option<f64>, Option<f64>) {
    match reading {
        Some(AdmissibleGust::Crossing { u_c }) => {
            let v = if (max_gust - u_c).abs() <= AGREES_M_S {
                Verdict::Agrees
            } else if max_gust > u_c {
                Verdict::AllowsUnsafe
            } else {
                Verdict::Stricter
            };
            (v, Some(u_c), None)
        }
        Some(AdmissibleGust::UnsafeAtEveryGust { u3s }) => {
            (Verdict::UnsafeAtEveryGust, None, Some(u3s))
        }
        Some(AdmissibleGust::SafeUpToHighestGust { u3s }) => {
            (Verdict::SafeUpToHighestGust, None, Some(u3s))
        }
        _ => (Verdict::NoCurve, None, None),
    }
}

/// The rows of `--protocol`: per (β, lane, vehicle) curve of the decided critical speeds (μ − kσ over
/// the gust levels with two decided records or more), for the case itself and its opposite direction
/// on a bridge of `lanes` lanes, one row per protocol row that applies to the case's β, in file order.
pub fn protocol_rows(
    records: &[CriticalRecord],
    protocol: &[ProtocolRow],
    k: f64,
    lanes: u32,
) -> Result<Vec<Vec<Cell>>> {
    let mut rows = Vec::new();
    for ((_, lane, vehicle), levels) in super::stats::curves(records) {
        let beta = levels.values().next().map_or(f64::NAN, |l| l.0);
        let usable: Vec<(f64, &[f64])> = levels
            .values()
            .filter(|l| l.2.len() >= 2)
            .map(|l| (l.1, l.2.as_slice()))
            .collect();
        let curve = critical_wind_curve(&usable, k)?;
        let decided: usize = usable.iter().map(|l| l.1.len()).sum();
        let cases = std::iter::once((beta, lane)).chain(opposite_direction_case(beta, lane, lanes));
        for (b, l) in cases {
            for p in protocol.iter().filter(|p| p.applies(b)) {
                let kmh = p.driving_speed_mph * KMH_PER_MPH;
                let (v, u_c, edge) = verdict(admissible_gust(&curve, kmh), p.max_gust_m_s);
                rows.push(vec![
                    Cell::Float(b),
                    Cell::Int(l as i64),
                    Cell::Text(vehicle.clone()),
                    Cell::Float(beta),
                    Cell::Int(lane as i64),
                    Cell::UInt(p.line as u64),
                    Cell::Float(p.driving_speed_mph),
                    Cell::Float(kmh),
                    p.beta_deg.map(|r| r.0).into(),
                    p.beta_deg.map(|r| r.1).into(),
                    Cell::Float(p.max_gust_m_s),
                    Cell::Float(k),
                    u_c.into(),
                    u_c.map(|u| u - p.max_gust_m_s).into(),
                    Cell::Text(v.as_str().into()),
                    edge.into(),
                    Cell::UInt(decided as u64),
                ]);
            }
        }
    }
    Ok(rows)
}

/// How the verdicts were reached, for people reading a table.
pub fn method_line(k: f64) -> String {
    format!(
        "protocol: U_c read off μ − {k}σ of the decided V_c (σ with n − 1; gust levels with 2 decided \
         records or more) by linear interpolation at the row's driving speed (mph × {KMH_PER_MPH}), not \
         extrapolated beyond the gust levels; `agrees` within {AGREES_M_S} m/s; rows for the opposite \
         direction (β + 180°, lane n + 1 − k) come from the same curve"
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use wvbi_coordinator::store::{CriticalValue, ScenarioKey};
    use wvbi_core::seeds::milli;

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

    fn path() -> &'static Path {
        Path::new("ops/protocol.csv")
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

    #[test]
    fn parses_a_table_with_and_without_beta_ranges() {
        let t = "driving_speed_mph,max_gust_m_s\n40,26.8\n\n70 , 22.4\r\n";
        let rows = parse(t, path()).unwrap();
        assert_eq!(
            rows,
            [
                ProtocolRow {
                    line: 2,
                    driving_speed_mph: 40.0,
                    max_gust_m_s: 26.8,
                    beta_deg: None
                },
                ProtocolRow {
                    line: 4,
                    driving_speed_mph: 70.0,
                    max_gust_m_s: 22.4,
                    beta_deg: None
                },
            ]
        );
        let t = "\u{feff}beta_max_deg,driving_speed_mph,beta_min_deg,max_gust_m_s\n140,40,100,24.6\n,70,,22.4\n";
        let rows = parse(t, path()).unwrap();
        assert_eq!(rows[0].beta_deg, Some((100.0, 140.0)));
        assert_eq!(
            (rows[0].driving_speed_mph, rows[0].max_gust_m_s),
            (40.0, 24.6)
        );
        assert_eq!(rows[1].beta_deg, None);
        assert!(rows[0].applies(100.0) && rows[0].applies(140.0) && !rows[0].applies(140.01));
        assert!(rows[1].applies(290.0));
    }

    #[test]
    fn bad_tables_name_the_file_line_column_and_what_is_allowed() {
        let err = |t: &str| parse(t, path()).unwrap_err().to_string();
        assert_eq!(
            err(""),
            "ops/protocol.csv line 1: no header; allowed: driving_speed_mph,max_gust_m_s and \
             optionally beta_min_deg,beta_max_deg (both or neither)"
        );
        assert_eq!(
            err("speed_mph,max_gust_m_s\n40,20\n"),
            "ops/protocol.csv line 1: unknown column `speed_mph`; allowed: driving_speed_mph,\
             max_gust_m_s and optionally beta_min_deg,beta_max_deg (both or neither)"
        );
        assert!(err("driving_speed_mph\n40\n")
            .starts_with("ops/protocol.csv line 1: no column `max_gust_m_s`; allowed: "));
        assert!(err("driving_speed_mph,max_gust_m_s,driving_speed_mph\n")
            .starts_with("ops/protocol.csv line 1: column `driving_speed_mph` appears twice"));
        assert_eq!(
            err("driving_speed_mph,max_gust_m_s,beta_min_deg\n40,20,100\n"),
            "ops/protocol.csv line 1: column `beta_min_deg` without `beta_max_deg`; allowed: both \
             or neither"
        );
        assert_eq!(
            err("driving_speed_mph,max_gust_m_s\n40,20\n50,abc\n"),
            "ops/protocol.csv line 3, column max_gust_m_s: `abc` is not a number; allowed: a 3-s \
             gust ≥ 0, m/s"
        );
        assert_eq!(
            err("driving_speed_mph,max_gust_m_s\n-5,20\n"),
            "ops/protocol.csv line 2, column driving_speed_mph: -5 is negative; allowed: a driving \
             speed ≥ 0, mph"
        );
        assert!(err("driving_speed_mph,max_gust_m_s\nNaN,20\n").starts_with(
            "ops/protocol.csv line 2, column driving_speed_mph: `NaN` is not a finite"
        ));
        assert_eq!(
            err("driving_speed_mph,max_gust_m_s\n40,20,3\n"),
            "ops/protocol.csv line 2: 3 cells; allowed: 2 as in the header \
             (driving_speed_mph,max_gust_m_s)"
        );
        let beta = "driving_speed_mph,max_gust_m_s,beta_min_deg,beta_max_deg\n";
        assert_eq!(
            err(&format!("{beta}40,20,140,100\n")),
            "ops/protocol.csv line 2, columns beta_min_deg and beta_max_deg: 140 > 100; allowed: \
             beta_min_deg ≤ beta_max_deg (a range across 0° is two rows)"
        );
        assert_eq!(
            err(&format!("{beta}40,20,,100\n")),
            "ops/protocol.csv line 2, column beta_min_deg: empty while beta_max_deg is 100; \
             allowed: both β cells empty (every β) or both angles"
        );
        assert_eq!(
            err(&format!("{beta}40,20,100,400\n")),
            "ops/protocol.csv line 2, column beta_max_deg: 400 is too large; allowed: an angle \
             from 0 to 360 degrees"
        );
        assert_eq!(
            err(beta),
            "ops/protocol.csv: no rows after the header; allowed: one row per driving speed (and \
             β range)"
        );
        let missing = read(Path::new("/nonexistent/protocol.csv")).unwrap_err();
        assert!(format!("{missing:#}")
            .starts_with("/nonexistent/protocol.csv: cannot read the protocol table: "));
    }

    #[test]
    fn verdicts_on_a_hand_made_curve() {
        // Gust 20: V_c 100, 120 km/h (μ − 2σ = 110 − 2√200 = 81.716); gust 30: 60, 80 (41.716).
        let vc = vec![
            record(110.0, 4, 20.0, 100.0),
            record(110.0, 4, 20.0, 120.0),
            record(110.0, 4, 30.0, 60.0),
            record(110.0, 4, 30.0, 80.0),
            // A curve with no gust level of two records.
            record(90.0, 1, 20.0, 50.0),
        ];
        let lower20 = 110.0 - 2.0 * 200f64.sqrt();
        let lower30 = 70.0 - 2.0 * 200f64.sqrt();
        // U_c at 40 mph (64.37376 km/h): 20 + (81.716 − 64.374)/40 × 10 = 24.336 m/s.
        let u40 = 20.0 + (lower20 - 40.0 * KMH_PER_MPH) / (lower20 - lower30) * 10.0;
        assert!((u40 - 24.3355).abs() < 1e-4, "{u40}");
        let row = |line, mph, gust, beta| ProtocolRow {
            line,
            driving_speed_mph: mph,
            max_gust_m_s: gust,
            beta_deg: beta,
        };
        let protocol = [
            row(2, 40.0, 26.0, None),                       // allows (24.34, 26] m/s
            row(3, 40.0, 22.0, Some((100.0, 140.0))),       // stricter; 110° only
            row(4, 40.0, u40 + 0.04, Some((280.0, 300.0))), // agrees; 290° only
            row(5, 60.0, 20.0, None), // 96.56 km/h > 81.72: unsafe at every level
            row(6, 20.0, 20.0, None), // 32.19 km/h < 41.72: safe up to 30 m/s
        ];
        let rows = protocol_rows(&vc, &protocol, 2.0, 4).unwrap();
        let summary: Vec<(f64, i64, u64, String)> = rows
            .iter()
            .map(|r| {
                let Cell::Text(v) = at(r, "verdict") else {
                    panic!()
                };
                let Cell::UInt(line) = at(r, "protocol_line") else {
                    panic!()
                };
                let Cell::Int(lane) = at(r, "lane") else {
                    panic!()
                };
                (float(at(r, "beta_deg")), lane, line, v)
            })
            .collect();
        let s = |b, l, line, v: &str| (b, l, line, v.to_string());
        assert_eq!(
            summary,
            [
                // 90°, Lane 1 and its opposite 270°, Lane 4: no curve for every general row.
                s(90.0, 1, 2, "no curve"),
                s(90.0, 1, 5, "no curve"),
                s(90.0, 1, 6, "no curve"),
                s(270.0, 4, 2, "no curve"),
                s(270.0, 4, 5, "no curve"),
                s(270.0, 4, 6, "no curve"),
                s(110.0, 4, 2, "protocol allows unsafe"),
                s(110.0, 4, 3, "protocol stricter"),
                s(110.0, 4, 5, "unsafe at every gust level"),
                s(110.0, 4, 6, "safe up to the highest gust level"),
                s(290.0, 1, 2, "protocol allows unsafe"),
                s(290.0, 1, 4, "agrees"),
                s(290.0, 1, 5, "unsafe at every gust level"),
                s(290.0, 1, 6, "safe up to the highest gust level"),
            ]
        );
        let r = &rows[6];
        assert!((float(at(r, "u_c_m_s")) - u40).abs() < 1e-12);
        assert!((float(at(r, "u_c_minus_max_gust_m_s")) - (u40 - 26.0)).abs() < 1e-12);
        assert_eq!(at(r, "records"), Cell::UInt(4));
        assert_eq!(at(r, "edge_gust_m_s"), Cell::Null);
        assert_eq!(
            (at(r, "beta_min_deg"), at(r, "from_lane")),
            (Cell::Null, Cell::Int(4))
        );
        let r = &rows[7];
        assert!((float(at(r, "u_c_minus_max_gust_m_s")) - (u40 - 22.0)).abs() < 1e-12);
        assert_eq!(at(r, "beta_max_deg"), Cell::Float(140.0));
        assert_eq!(at(&rows[8], "edge_gust_m_s"), Cell::Float(20.0));
        assert_eq!(at(&rows[8], "u_c_m_s"), Cell::Null);
        assert_eq!(at(&rows[9], "edge_gust_m_s"), Cell::Float(30.0));
        assert_eq!(
            (at(&rows[11], "from_beta_deg"), at(&rows[11], "from_lane")),
            (Cell::Float(110.0), Cell::Int(4))
        );
        assert_eq!(at(&rows[0], "records"), Cell::UInt(0));
        // Just outside the agreement band is a verdict again.
        let edge = [
            row(2, 40.0, u40 + 0.06, None),
            row(3, 40.0, u40 - 0.06, None),
        ];
        let rows = protocol_rows(&vc[..4], &edge, 2.0, 4).unwrap();
        let verdicts: Vec<Cell> = rows.iter().map(|r| at(r, "verdict")).collect();
        let t = |v: &str| Cell::Text(v.into());
        assert_eq!(
            verdicts,
            [
                t("protocol allows unsafe"),
                t("protocol stricter"),
                t("protocol allows unsafe"),
                t("protocol stricter")
            ]
        );
    }
}
