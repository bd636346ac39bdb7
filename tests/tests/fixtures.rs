//! Results pinned bit for bit: reshapings of the code must reproduce them exactly; a physics change
//! regenerates them in the same commit and says why (docs/contributing.md).
//!
//! `tests/fixtures/` holds, from solver version "2" (the accident ratios assessed over the deck by
//! default; regenerated with the same commands when a physics change moves them):
//! - `quick-results.csv`, `quick-vc.csv`: `wvbi run examples/quick.toml` then `wvbi results --csv` and
//!   `wvbi results --vc --csv`;
//! - `paper-summary.json`: `wvbi simulate --campaign examples/paper.toml --beta 110 --lane 4 --gust 28.16
//!   --vehicle vehicle1 --speed-mph 50 --record 0 --summary-json S.json` (regenerated when
//!   `examples/paper.toml` took Lane 4's table derived by `examples/aero/orwell-lanes.toml`: an input of
//!   the case changed, not the solver).
//!
//! Compared: every physics column (η values with their t, x and mode, V_c, steps, seeds); not the
//! attempt, worker or wall time. The CI test runs the quick campaign on its first records only (a
//! campaign's records are a prefix of a larger one's: seeds depend on values, not positions) and
//! matches rows by their key; `cargo test --release -p wvbi-tests --test fixtures -- --ignored` runs the
//! whole campaign.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::path::Path;

/// Columns that are not physics: they depend on which worker ran a job and when.
const NOT_PHYSICS: [&str; 4] = ["job_id", "attempt", "worker_id", "wall_time_ms"];

/// Rows of a CSV keyed by `key` columns, each with the remaining physics columns.
fn keyed(csv: &str, key: &[&str]) -> BTreeMap<String, BTreeMap<String, String>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("a header line").split(',').collect();
    for k in key {
        assert!(header.contains(k), "column {k} missing from {header:?}");
    }
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "row `{l}`");
            let get = |c: &str| cells[header.iter().position(|h| *h == c).unwrap_or(0)];
            let k = key.iter().map(|c| get(c)).collect::<Vec<_>>().join("|");
            let v = header
                .iter()
                .zip(&cells)
                .filter(|(h, _)| !NOT_PHYSICS.contains(h) && !key.contains(h))
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect();
            (k, v)
        })
        .collect()
}

const RESULT_KEY: [&str; 7] = [
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "record",
    "speed",
    "speed_unit",
];
const VC_KEY: [&str; 5] = ["beta_deg", "lane", "u3s_m_s", "vehicle", "record"];

fn fixture(name: &str) -> String {
    std::fs::read_to_string(common::root().join("tests/fixtures").join(name))
        .unwrap_or_else(|e| panic!("tests/fixtures/{name}: {e}"))
}

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Runs `examples/quick.toml` with `records` records (all of them when `None`) and checks every row
/// against the fixtures; with all records, also that no row is missing.
/// Runs the quick campaign in `dir` (with `records` as its `matrix.records` when given) and checks every
/// result and V_c against the fixtures; returns the database path.
fn quick_campaign_matches(dir: &Path, records: Option<&str>) -> String {
    let ex = common::root().join("examples");
    let mut text = std::fs::read_to_string(ex.join("quick.toml")).expect("examples/quick.toml");
    text = text
        .replace(
            "bridge = \"orwell.toml\"",
            &format!("bridge = \"{}\"", ex.join("orwell.toml").display()),
        )
        .replace(
            "file = \"vehicles/",
            &format!("file = \"{}/vehicles/", ex.display()),
        )
        .replace("\"aero/", &format!("\"{}/aero/", ex.display()));
    if let Some(r) = records {
        let (head, tail) = text.split_once("\nrecords = ").expect("matrix.records");
        let rest = tail.split_once('\n').map_or("", |x| x.1);
        text = format!("{head}\nrecords = {r}\n{rest}");
    }
    let campaign = dir.join("quick.toml");
    std::fs::write(&campaign, text).expect("write campaign");
    let db = dir.join("quick.wvbi.sqlite");
    let db_s = db.to_str().expect("utf-8 path");
    ok(&common::run_in(
        dir,
        &[
            "run",
            campaign.to_str().expect("utf-8 path"),
            "--db",
            db_s,
            "--quiet",
        ],
    ));
    for (args, name, key) in [
        (
            vec!["results", "--db", db_s, "--csv"],
            "quick-results.csv",
            &RESULT_KEY[..],
        ),
        (
            vec!["results", "--db", db_s, "--vc", "--csv"],
            "quick-vc.csv",
            &VC_KEY[..],
        ),
    ] {
        let got = keyed(&ok(&common::run_in(dir, &args)), key);
        let want = keyed(&fixture(name), key);
        assert!(!got.is_empty(), "{name}: no rows");
        for (k, row) in &got {
            let Some(w) = want.get(k) else {
                panic!("{name}: row {k} is not in the fixture")
            };
            assert_eq!(row, w, "{name}: row {k} differs from the fixture");
        }
        if records.is_none() {
            assert_eq!(got.len(), want.len(), "{name}: row count");
        }
    }
    stats_agree_with_the_critical_speeds(dir, db_s);
    db_s.to_string()
}

/// `wvbi results --stats` on the same store: one row per scenario, resting on that scenario's decided
/// records, its mean V_c inside the range of its sample and its censored count that of `--vc`.
fn stats_agree_with_the_critical_speeds(dir: &Path, db: &str) {
    let table = |args: &[&str]| -> Vec<BTreeMap<String, String>> {
        let text = ok(&common::run_in(dir, args));
        let mut lines = text.lines();
        let header: Vec<String> = lines
            .next()
            .expect("a header")
            .split(',')
            .map(String::from)
            .collect();
        lines
            .map(|l| {
                header
                    .iter()
                    .cloned()
                    .zip(l.split(',').map(String::from))
                    .collect()
            })
            .collect()
    };
    let vc = table(&["results", "--db", db, "--vc", "--csv"]);
    let stats = table(&["results", "--db", db, "--stats", "--csv"]);
    let mut by: BTreeMap<String, Vec<(f64, bool)>> = BTreeMap::new();
    for r in &vc {
        by.entry(r["scenario_id"].clone())
            .or_default()
            .push((r["vc_kmh"].parse().unwrap(), r["censored"] == "1"));
    }
    assert_eq!(stats.len(), by.len(), "one --stats row per scenario");
    for r in &stats {
        let sample = &by[&r["scenario_id"]];
        assert_eq!(r["records"], sample.len().to_string());
        let censored = sample.iter().filter(|x| x.1).count();
        assert_eq!(r["censored"], censored.to_string());
        let mean: f64 = r["mean_vc_kmh"].parse().unwrap();
        let (lo, hi) = sample
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x.0), b.max(x.0))
            });
        assert!(mean >= lo - 1e-9 && mean <= hi + 1e-9, "{r:?}");
    }
    // The critical wind curves: μ and σ (n − 1) of each scenario's V_c, computed here from `--vc`.
    let cwc = table(&["results", "--db", db, "--cwc", "--csv"]);
    assert_eq!(cwc.len(), by.len(), "one --cwc row per scenario");
    for r in &cwc {
        let sample: Vec<f64> = vc
            .iter()
            .filter(|v| {
                ["beta_deg", "lane", "vehicle", "u3s_m_s"]
                    .iter()
                    .all(|c| v[*c] == r[*c])
            })
            .map(|v| v["vc_kmh"].parse().unwrap())
            .collect();
        let n = sample.len() as f64;
        let mean = sample.iter().sum::<f64>() / n;
        let sd = (sample.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let got = |c: &str| r[c].parse::<f64>().unwrap();
        assert!((got("mean_vc_kmh") - mean).abs() < 1e-9, "{r:?}");
        assert!((got("sd_vc_kmh") - sd).abs() < 1e-9, "{r:?}");
        assert!(
            (got("lower_vc_kmh") - (mean - 2.0 * sd)).abs() < 1e-9,
            "{r:?}"
        );
    }
    probabilities_agree_with_the_ladders(dir, db, &vc);
    protocol_agrees_with_the_admissible_gusts(dir, db);
}

type CsvRow = BTreeMap<String, String>;

/// The rows of a `--csv` query, by column name.
fn csv_rows(dir: &Path, args: &[&str]) -> Vec<CsvRow> {
    let text = ok(&common::run_in(dir, args));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "row `{l}`");
            header
                .iter()
                .zip(cells)
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

fn num(r: &CsvRow, c: &str) -> f64 {
    r[c].parse()
        .unwrap_or_else(|_| panic!("column {c} of {r:?} is not a number"))
}

fn count(r: &CsvRow, c: &str) -> usize {
    r[c].parse()
        .unwrap_or_else(|_| panic!("column {c} of {r:?} is not a count"))
}

/// `wvbi results --probabilities` on the finished store: at every speed, the η_G accidents of a
/// scenario are exactly its records whose V_c (`--vc`) lies below that speed (a rung skipped above the
/// first accident counts), and the single modes count the accidents among the rungs `--csv` lists.
fn probabilities_agree_with_the_ladders(dir: &Path, db: &str, vc: &[CsvRow]) {
    let p = csv_rows(dir, &["results", "--db", db, "--probabilities", "--csv"]);
    let results = csv_rows(dir, &["results", "--db", db, "--csv"]);
    let speeds: std::collections::BTreeSet<String> =
        results.iter().map(|r| r["speed"].clone()).collect();
    let scenarios: std::collections::BTreeSet<&str> =
        vc.iter().map(|r| r["scenario_id"].as_str()).collect();
    assert_eq!(
        p.len(),
        scenarios.len() * speeds.len(),
        "one row per scenario and speed"
    );
    let same = |a: &CsvRow, b: &CsvRow, cols: &[&str]| cols.iter().all(|c| a[*c] == b[*c]);
    let mut skipped_rungs = 0;
    for r in &p {
        let speed_kmh = num(r, "speed_kmh");
        let sample: Vec<f64> = vc
            .iter()
            .filter(|v| v["scenario_id"] == r["scenario_id"])
            .map(|v| num(v, "vc_kmh"))
            .collect();
        let below = sample.iter().filter(|&&v| v < speed_kmh - 1e-9).count();
        assert_eq!(count(r, "eta_g_accidents"), below, "{r:?}");
        for c in ["ladders", "records", "eta_g_n"] {
            assert_eq!(count(r, c), sample.len(), "{c} of {r:?}");
        }
        let run: Vec<&CsvRow> = results
            .iter()
            .filter(|x| {
                same(
                    x,
                    r,
                    &[
                        "beta_deg",
                        "lane",
                        "u3s_m_s",
                        "vehicle",
                        "speed",
                        "speed_unit",
                    ],
                )
            })
            .collect();
        let unknown = sample.len() - run.len();
        skipped_rungs += unknown;
        for m in ["eta_o", "eta_s", "eta_y"] {
            let accidents = run.iter().filter(|x| num(x, m) >= 1.0).count();
            assert_eq!(
                count(r, &format!("{m}_accidents")),
                accidents,
                "{m} of {r:?}"
            );
            assert_eq!(count(r, &format!("{m}_n")), run.len(), "{m} of {r:?}");
            assert_eq!(count(r, &format!("{m}_unknown")), unknown, "{m} of {r:?}");
        }
        let governing: usize = ["overturning", "side_slip", "yawing"]
            .iter()
            .map(|g| count(r, &format!("governing_{g}")))
            .sum();
        let run_accidents = run.iter().filter(|x| num(x, "eta_g") >= 1.0).count();
        assert_eq!(governing, run_accidents, "{r:?}");
        assert_eq!(run_accidents + unknown, below, "{r:?}");
        let share = below as f64 / sample.len() as f64;
        assert!((num(r, "eta_g_share") - share).abs() < 1e-12, "{r:?}");
        let (lo, hi) = (num(r, "eta_g_ci95_low"), num(r, "eta_g_ci95_high"));
        assert!(
            lo <= share && share <= hi && lo >= 0.0 && hi <= 1.0,
            "{r:?}"
        );
    }
    assert!(
        skipped_rungs > 0,
        "the quick campaign skips rungs above first accidents"
    );
}

/// `wvbi results --protocol examples/protocol-example.csv`: one row per critical wind curve case (the
/// cases of `--cwc --uc`) and protocol row that applies to its β, with the U_c `--cwc --uc` reads at
/// that driving speed and a verdict that follows from it.
fn protocol_agrees_with_the_admissible_gusts(dir: &Path, db: &str) {
    let example = common::root().join("examples/protocol-example.csv");
    let example_s = example.to_str().expect("utf-8 path");
    let protocol = csv_rows(
        dir,
        &["results", "--db", db, "--protocol", example_s, "--csv"],
    );
    let table = std::fs::read_to_string(&example).expect("examples/protocol-example.csv");
    let mut lines = table.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let rows: Vec<CsvRow> = lines
        .map(|l| {
            header
                .iter()
                .zip(l.split(','))
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect();
    let mut mph: Vec<&str> = rows
        .iter()
        .map(|r| r["driving_speed_mph"].as_str())
        .collect();
    mph.sort();
    mph.dedup();
    let uc = csv_rows(
        dir,
        &[
            "results",
            "--db",
            db,
            "--cwc",
            "--uc",
            "--driving-mph",
            &mph.join(","),
            "--csv",
        ],
    );
    let case = ["beta_deg", "lane", "vehicle", "from_beta_deg", "from_lane"];
    let applies = |p: &CsvRow, beta: f64| {
        p.get("beta_min_deg").is_none_or(|b| b.is_empty())
            || (num(p, "beta_min_deg") <= beta && beta <= num(p, "beta_max_deg"))
    };
    let mut want = 0;
    for u in uc.iter().filter(|u| {
        (num(u, "driving_speed_kmh") - num(&rows[0], "driving_speed_mph") * 1.609344).abs() < 1e-9
    }) {
        want += rows
            .iter()
            .filter(|p| applies(p, num(u, "beta_deg")))
            .count();
    }
    assert_eq!(
        protocol.len(),
        want,
        "one row per case and applicable protocol row"
    );
    let mut verdicts = std::collections::BTreeSet::new();
    for r in &protocol {
        let p = &rows[count(r, "protocol_line") - 2];
        assert!(applies(p, num(r, "beta_deg")), "{r:?}");
        assert_eq!(num(r, "max_gust_m_s"), num(p, "max_gust_m_s"));
        let kmh = num(p, "driving_speed_mph") * 1.609344;
        let u = uc
            .iter()
            .find(|u| {
                case.iter().all(|c| u[*c] == r[*c])
                    && (num(u, "driving_speed_kmh") - kmh).abs() < 1e-9
            })
            .unwrap_or_else(|| panic!("no --cwc --uc row for {r:?}"));
        assert_eq!(r["records"], u["records"], "{r:?}");
        let verdict = r["verdict"].as_str();
        verdicts.insert(verdict.to_string());
        match u["reading"].as_str() {
            "interpolated" => {
                let u_c = num(u, "u_c_m_s");
                assert!((num(r, "u_c_m_s") - u_c).abs() < 1e-12, "{r:?}");
                let gust = num(p, "max_gust_m_s");
                let expected = if (gust - u_c).abs() <= 0.05 {
                    "agrees"
                } else if gust > u_c {
                    "protocol allows unsafe"
                } else {
                    "protocol stricter"
                };
                assert_eq!(verdict, expected, "{r:?}");
            }
            reading if reading.starts_with("below") => {
                assert_eq!(verdict, "unsafe at every gust level", "{r:?}");
                assert_eq!(r["edge_gust_m_s"], u["u_c_m_s"], "{r:?}");
            }
            reading if reading.starts_with("above") => {
                assert_eq!(verdict, "safe up to the highest gust level", "{r:?}");
                assert_eq!(r["edge_gust_m_s"], u["u_c_m_s"], "{r:?}");
            }
            _ => assert_eq!(verdict, "no curve", "{r:?}"),
        }
    }
    assert!(!verdicts.is_empty(), "no protocol rows");
}

#[test]
fn quick_campaign_reproduces_the_fixtures_on_its_first_records() {
    let dir = tempfile::tempdir().expect("temp dir");
    quick_campaign_matches(dir.path(), Some("2"));
}

/// The released records of an adaptive scenario whose records' V_c are `vc` (km/h, record order), by the
/// rule of docs/physics.md §8.5 computed here from the bootstrap and Eq. 9: estimate after every decided
/// prefix from the pilot on, release up to the need (never beyond `max`), stop when every released
/// record is decided and asks for no more, or at the pilot if the mean V_c is 0.
fn adaptive_released(vc: &[f64], seed: u64, pilot: usize, target: f64, max: usize) -> usize {
    let mut released = pilot;
    let mut k = pilot;
    while k <= released {
        let o = wvbi_core::stats::BootstrapOptions {
            min_records: k,
            max_records: Some(k),
            ..Default::default()
        };
        let p = &wvbi_core::stats::bootstrap(&vc[..k], seed, &o)
            .expect("bootstrap")
            .points[0];
        let Some(w) = p.w95_normalised else {
            break; // mean 0 after the pilot: unsafe at every speed
        };
        let need = wvbi_core::stats::records_needed(k, w, target, Default::default())
            .expect("records needed");
        released = released.max(need.min(max));
        if k == released {
            break;
        }
        k += 1;
    }
    released
}

/// An adaptive quick campaign: its records are a prefix of the fixed-N campaign's (every row equals the
/// fixture's), and each scenario stops exactly where the rule, applied by hand to the fixture's V_c,
/// says.
#[test]
fn adaptive_quick_campaign_stops_each_scenario_at_its_need() {
    let (pilot, target, max) = (3usize, 0.25, 8usize);
    let dir = tempfile::tempdir().expect("temp dir");
    let records = format!("{{ pilot = {pilot}, target_w95 = {target}, max = {max} }}");
    let db = quick_campaign_matches(dir.path(), Some(&records));
    let status: serde_json::Value = serde_json::from_str(&ok(&common::run_in(
        dir.path(),
        &["status", "--db", &db, "--json"],
    )))
    .expect("status JSON");
    assert_eq!(status["complete"], true);
    let fixture_vc = fixture("quick-vc.csv");
    let mut lines = fixture_vc.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |c: &str| header.iter().position(|h| *h == c).expect(c);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let mut stages = BTreeMap::new();
    for sc in status["scenarios"].as_array().expect("scenarios") {
        let key = |r: &Vec<&str>| {
            r[col("beta_deg")].parse::<f64>().ok() == sc["beta_deg"].as_f64()
                && r[col("lane")].parse::<u64>().ok() == sc["lane"].as_u64()
                && r[col("u3s_m_s")].parse::<f64>().ok() == sc["u3s_m_s"].as_f64()
                && r[col("vehicle")] == sc["vehicle"].as_str().expect("vehicle")
        };
        let mut mine: Vec<(u64, f64)> = rows
            .iter()
            .filter(|r| key(r))
            .map(|r| {
                (
                    r[col("record")].parse().expect("record"),
                    r[col("vc_kmh")].parse().expect("vc_kmh"),
                )
            })
            .collect();
        mine.sort_by_key(|x| x.0);
        let vc: Vec<f64> = mine.iter().map(|x| x.1).collect();
        let seed = wvbi_core::seeds::scenario_seed(
            20260101,
            sc["beta_deg"].as_f64().expect("β"),
            sc["lane"].as_u64().expect("lane") as u32,
            sc["u3s_m_s"].as_f64().expect("gust"),
            sc["vehicle"].as_str().expect("vehicle"),
        );
        let want = adaptive_released(&vc, seed, pilot, target, max);
        let a = &sc["adaptive"];
        assert_eq!(a["released"].as_u64(), Some(want as u64), "{sc}");
        assert_eq!(sc["records_decided"].as_u64(), Some(want as u64), "{sc}");
        *stages
            .entry(a["stage"].as_str().expect("stage").to_string())
            .or_insert(0) += 1;
    }
    // The quick campaign's scenarios cover the rule's outcomes.
    for stage in ["unsafe_at_every_speed", "under_target", "capped_at_max"] {
        assert!(
            stages.contains_key(stage),
            "{stage} missing from {stages:?}"
        );
    }
}

#[test]
#[ignore = "the whole quick campaign (about a minute on two cores); run with --ignored"]
fn quick_campaign_reproduces_the_fixtures() {
    let dir = tempfile::tempdir().expect("temp dir");
    quick_campaign_matches(dir.path(), None);
}

#[test]
fn paper_case_summary_reproduces_the_fixture() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("S.json");
    ok(&common::run(&[
        "simulate",
        "--campaign",
        "examples/paper.toml",
        "--beta",
        "110",
        "--lane",
        "4",
        "--gust",
        "28.16",
        "--vehicle",
        "vehicle1",
        "--speed-mph",
        "50",
        "--record",
        "0",
        "--summary-json",
        out.to_str().expect("utf-8 path"),
    ]));
    let parse = |t: &str| -> serde_json::Value { serde_json::from_str(t).expect("JSON") };
    let mut got = parse(&std::fs::read_to_string(&out).expect("summary written"));
    let mut want = parse(&fixture("paper-summary.json"));
    for v in [&mut got, &mut want] {
        v.as_object_mut().expect("an object").remove("wall_time_s");
    }
    // serde_json prints floats as shortest round-trip decimals, so equal values mean equal bits.
    assert_eq!(
        got, want,
        "the paper case's summary differs from the fixture"
    );
}
