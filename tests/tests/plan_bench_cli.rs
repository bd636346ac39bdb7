//! End-to-end: `wvbi plan` and the benchmark commands' JSON (keys and counts; timings are printed by
//! the benchmarks, never asserted).

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::run;

fn json(args: &[&str]) -> serde_json::Value {
    let o = run(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

#[test]
fn plan_of_the_paper_campaign() {
    let p = json(&["plan", "examples/paper.toml", "--json"]);
    assert_eq!(p["scenarios"], 120);
    assert_eq!(p["jobs_worst_case"], 156_000);
    assert_eq!(p["wind_records"], 3_000);
    let o = run(&["plan", "examples/paper.toml"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("estimated time on"));
}

#[test]
fn benchmarks_report_their_figures() {
    let b = json(&["bench", "inputs", "--records", "1", "--json"]);
    for k in [
        "wind_first_record_s",
        "wind_next_record_s",
        "road_pair_s",
        "record_bytes",
        "peak_rss_mb",
    ] {
        assert!(
            b[k].as_f64().is_some_and(|v| v > 0.0),
            "bench inputs: {k} = {}",
            b[k]
        );
    }
    assert_eq!(b["points"], 124);
    let s = json(&["bench", "simulate", "--repeats", "1", "--json"]);
    for k in [
        "ms_per_simulation_50mph",
        "ms_per_simulation_20mph",
        "steps_per_s",
    ] {
        assert!(
            s[k].as_f64().is_some_and(|v| v > 0.0),
            "bench simulate: {k} = {}",
            s[k]
        );
    }
    assert_eq!(s["steps_50mph"], 7101);
    assert_eq!(s["steps_20mph"], 17751);
    assert_eq!(s["modes"], 74);
    assert!(s["eta_g_50mph"]
        .as_f64()
        .is_some_and(|v| v > 0.1 && v < 5.0));
    // `bench stats` itself fails unless the stored, computed and in-memory tables are the same.
    let t = json(&["bench", "stats", "--repeats", "1", "--json"]);
    for k in [
        "tables_one_thread_s",
        "results_stats_stored_ms",
        "results_stats_computed_ms",
    ] {
        assert!(
            t[k].as_f64().is_some_and(|v| v > 0.0),
            "bench stats: {k} = {}",
            t[k]
        );
    }
    assert_eq!(
        (&t["scenarios"], &t["records"], &t["replicates"]),
        (&120.into(), &100.into(), &1000.into())
    );
    assert_eq!(t["results_stats_stored_curves"], 120);
    assert_eq!(t["store_jobs"], 156_000);
}

#[test]
fn bench_campaign_reports_its_split_and_builds_each_wind_record_once() {
    // The measured cost goes to a file of this test, not the user's ~/.cache/wvbi/cost.json.
    let dir = tempfile::tempdir().unwrap();
    let cost = dir.path().join("cost.json");
    let o = std::process::Command::new(common::wvbi())
        .args([
            "bench",
            "campaign",
            "examples/quick.toml",
            "--records",
            "1",
            "--workers",
            "1",
            "--json",
        ])
        .env("WVBI_COST_FILE", &cost)
        .current_dir(common::root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    // `wvbi plan` prices its estimate with the stored figure and says so.
    let stored: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cost).unwrap()).unwrap();
    assert!(stored["cpu_s_per_simulation"]
        .as_f64()
        .is_some_and(|v| v > 0.0));
    assert_eq!(stored["campaign"], "quick");
    assert_eq!(b["cost_file"], cost.to_str().unwrap());
    let p = std::process::Command::new(common::wvbi())
        .args(["plan", "examples/quick.toml"])
        .env("WVBI_COST_FILE", &cost)
        .current_dir(common::root())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&p.stdout);
    assert!(
        text.contains("measured on this machine by `wvbi bench campaign examples/quick.toml`"),
        "{text}"
    );
    for k in [
        "wall_s",
        "simulations",
        "cpu_ms_per_simulation",
        "split",
        "record_builds",
        "records_distinct",
        "worker_peak_rss_mb",
        "extrapolated_full_wall_s",
    ] {
        assert!(b.get(k).is_some(), "{k} missing from {b}");
    }
    for k in [
        "wind_model_build",
        "record_generation",
        "deck_loads",
        "road",
        "time_stepping",
        "parallel_helpers",
        "coordinator_store_and_other",
    ] {
        assert!(b["split"][k].is_number(), "split.{k} missing from {b}");
    }
    // Every crossing of the quick campaign (1587 m at 20–80 mph, Δt = 0.01 s) has between 4438 (80 mph)
    // and 17751 (20 mph) states; the step counter sums them.
    let (steps, sims) = (
        b["steps"].as_u64().unwrap(),
        b["simulations"].as_u64().unwrap(),
    );
    assert!(
        (4438 * sims..=17751 * sims).contains(&steps),
        "{steps} steps for {sims} simulations"
    );
    assert_eq!(
        b["mean_steps_per_simulation"].as_f64().unwrap(),
        steps as f64 / sims as f64
    );
    // The wind models' build is counted once, the rest of the run twelve times (12 records of 1).
    let (wall, once) = (
        b["wall_s"].as_f64().unwrap(),
        b["extrapolation_once_per_worker_wall_s"].as_f64().unwrap(),
    );
    assert!(once > 0.0 && once < wall, "{once} of {wall}");
    let full = b["extrapolated_full_wall_s"].as_f64().unwrap();
    assert!(
        (full - (once + (wall - once) * 12.0)).abs() < 1e-9 * full,
        "{b}"
    );
    // Quick: Lane 1 at 70° and Lane 4 at 110° share one wind group; 3 gusts, 1 record: 3 distinct
    // records, each synthesised once and presented once the other way; deck loads per case angle.
    assert_eq!(b["records_distinct"], 3);
    assert_eq!(b["record_builds"], 3);
    assert_eq!(b["records_reoriented"], 3);
    assert_eq!(b["deck_load_builds"], 6);
    assert_eq!(b["records"], 1);
    assert_eq!(b["full_records"], 12);
    assert!(b["simulations"].as_u64().unwrap() > 12);
}
