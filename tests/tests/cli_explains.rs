//! End-to-end: a command line that explains itself (issue 14). Every option of every `wvbi` command
//! and of `wvbi-worker` has a help text; completions, the manual page and the campaign schema are
//! generated from the definitions; `wvbi plan` writes its estimate in units people read and says what
//! cost it assumed; `wvbi results` filters that match nothing say so and list what exists (exit 1);
//! `wvbi run` off a terminal writes progress lines.
// Test code: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::{run, run_in, tiny_campaign, wvbi, wvbi_worker};

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "failed: {}\n{}",
        text(o),
        String::from_utf8_lossy(&o.stderr)
    );
    text(o)
}

/// Options and arguments of a clap help page listed with no text after them.
fn bare_entries(help: &str) -> Vec<String> {
    let mut bare = Vec::new();
    let mut in_list = false;
    let lines: Vec<&str> = help.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if *line == "Options:" || *line == "Arguments:" {
            in_list = true;
            continue;
        }
        if !line.starts_with(' ') {
            in_list = false;
            continue;
        }
        let t = line.trim_start();
        if in_list && (t.starts_with('-') || t.starts_with('<') || t.starts_with('[')) {
            // "--flag <V>  text": the entry and its text are separated by two spaces or more; in
            // clap's long format the text is on the next line, indented deeper.
            let same_line = t
                .split_once("  ")
                .is_some_and(|(_, h)| !h.trim().is_empty());
            let indent = line.len() - t.len();
            let next_line = lines.get(i + 1).is_some_and(|n| {
                let nt = n.trim_start();
                !nt.is_empty() && n.len() - nt.len() > indent
            });
            if !same_line && !next_line {
                bare.push(t.to_string());
            }
        }
    }
    bare
}

/// The subcommand names `wvbi <path> --help` lists.
fn subcommands(help: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_list = false;
    for line in help.lines() {
        if line == "Commands:" {
            in_list = true;
            continue;
        }
        if !line.starts_with(' ') {
            in_list = false;
        }
        if in_list {
            if let Some(name) = line.split_whitespace().next() {
                if name != "help" {
                    out.push(name.to_string());
                }
            }
        }
    }
    out
}

#[test]
fn every_option_of_every_command_has_help() {
    let mut bare = Vec::new();
    let mut todo = vec![Vec::<String>::new()];
    let mut seen = 0;
    while let Some(path) = todo.pop() {
        let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
        args.push("--help");
        let help = ok(&run(&args));
        for b in bare_entries(&help) {
            bare.push(format!("wvbi {} {b}", path.join(" ")));
        }
        for sub in subcommands(&help) {
            let mut p = path.clone();
            p.push(sub);
            todo.push(p);
        }
        seen += 1;
    }
    assert!(seen > 25, "only {seen} help pages walked");
    let worker = Command::new(wvbi_worker()).arg("--help").output().unwrap();
    for b in bare_entries(&ok(&worker)) {
        bare.push(format!("wvbi-worker {b}"));
    }
    assert!(
        bare.is_empty(),
        "entries with no help:\n{}",
        bare.join("\n")
    );
    // `run --workers` says what it is: the local worker's jobs at once, not the number of workers.
    let h = ok(&run(&["run", "--help"]));
    assert!(h.contains("Jobs the local worker runs at once"), "{h}");
    assert!(h.contains("--progress-every <SECONDS>"), "{h}");
}

#[test]
fn completions_man_page_and_schema_come_from_the_definitions() {
    for shell in ["bash", "zsh", "fish"] {
        let c = ok(&run(&["completions", shell]));
        for sub in [
            "plan",
            "run",
            "results",
            "report",
            "schema",
            "completions",
            "man",
        ] {
            assert!(c.contains(sub), "{shell} completions lack {sub}");
        }
    }
    let bad = run(&["completions", "tcsh"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("bash") && err.contains("fish"), "{err}");

    let man = ok(&run(&["man"]));
    // clap_mangen's roff starts by defining the quote string (.ie/.el), then the title header.
    let first = man
        .lines()
        .find(|l| !l.starts_with(".ie") && !l.starts_with(".el"))
        .unwrap();
    assert!(first.starts_with(".TH wvbi 1"), "{first}");
    assert!(man.contains("results"));
    let dir = tempfile::tempdir().unwrap();
    ok(&run(&["man", "--out", dir.path().to_str().unwrap()]));
    for page in [
        "wvbi.1",
        "wvbi-run.1",
        "wvbi-results.1",
        "wvbi-bench-campaign.1",
    ] {
        let t = std::fs::read_to_string(dir.path().join(page)).unwrap();
        assert!(t.contains(".TH"), "{page}");
    }

    let schema: serde_json::Value =
        serde_json::from_str(&ok(&run(&["schema", "campaign"]))).expect("JSON");
    assert_eq!(schema["type"], "object");
    for example in ["examples/quick.toml", "examples/paper.toml"] {
        let text = std::fs::read_to_string(common::root().join(example)).unwrap();
        let mut section: Option<String> = None;
        for line in text.lines() {
            let line = line.split('#').next().unwrap().trim();
            if line.starts_with('[') {
                let name = line.trim_matches(|c| c == '[' || c == ']').to_string();
                assert!(
                    schema["properties"].get(&name).is_some(),
                    "{example}: section [{name}] not in the schema"
                );
                section = Some(name);
            } else if let Some((key, _)) = line.split_once('=') {
                let key = key.trim();
                if key.contains(' ') || key.contains('{') {
                    continue;
                }
                let props = match &section {
                    None => &schema["properties"],
                    Some(s) if s == "vehicles" => &schema["properties"][s]["items"]["properties"],
                    Some(s) => &schema["properties"][s]["properties"],
                };
                assert!(
                    props.get(key).is_some(),
                    "{example}: {}{key} not in the schema",
                    section.as_ref().map_or(String::new(), |s| format!("{s}."))
                );
            }
        }
    }
}

#[test]
fn plan_writes_its_estimate_in_minutes_and_says_what_it_assumed() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(wvbi())
        .args(["plan", "examples/quick.toml", "--cores", "2"])
        .env("WVBI_COST_FILE", dir.path().join("none.json"))
        .current_dir(common::root())
        .output()
        .unwrap();
    let t = ok(&o);
    assert!(t.contains("estimated time on 2 cores: about "), "{t}");
    assert!(!t.contains("0.0 h"), "{t}");
    assert!(
        t.contains("assumed CPU per simulation:") && t.contains("the built-in reference"),
        "{t}"
    );
    let one = ok(&run(&["plan", "examples/quick.toml", "--cores", "1"]));
    assert!(one.contains("on 1 core:"), "{one}");
    // A stored measurement is used and named.
    let cost = dir.path().join("cost.json");
    std::fs::write(
        &cost,
        r#"{"cpu_s_per_simulation": 0.5, "campaign": "quick", "file": "examples/quick.toml",
            "records": 2, "threads": 2, "unix_s": 0}"#,
    )
    .unwrap();
    let o = Command::new(wvbi())
        .args(["plan", "examples/paper.toml", "--cores", "2"])
        .env("WVBI_COST_FILE", &cost)
        .current_dir(common::root())
        .output()
        .unwrap();
    let t = ok(&o);
    // 85 000 expected jobs × 0.5 s / 2 cores = 5.9 h.
    assert!(t.contains("about 5.9 h expected"), "{t}");
    assert!(
        t.contains("assumed CPU per simulation: 0.500 s, measured on this machine"),
        "{t}"
    );
}

/// One lane pair, one gust, one vehicle, a three-rung ladder, `records` records.
fn matrix(records: u64) -> String {
    format!(
        "cases = [{{ lane = 1, beta_deg = [70] }}, {{ lane = 4, beta_deg = [110] }}]\n\
         gusts_m_s = [34.13]\nvehicles = [\"vehicle1\"]\n\
         speeds = {{ from = 40, to = 80, step = 20, unit = \"mph\" }}\nrecords = {records}\n\n\
         [policy]\nstop_at_first_accident = true\nlease_s = 60\nmax_attempts = 3\n"
    )
}

fn run_tiny(dir: &Path) -> (String, String) {
    let campaign = tiny_campaign(dir, "explain", &matrix(2));
    let o = run_in(
        dir,
        &[
            "run",
            campaign.to_str().unwrap(),
            "--db",
            "explain.wvbi.sqlite",
            "--progress-every",
            "1",
        ],
    );
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{stderr}");
    (text(&o), stderr)
}

#[test]
fn run_logs_progress_off_a_terminal_and_results_filters_that_match_nothing_fail() {
    let dir = tempfile::tempdir().unwrap();
    let (_, stderr) = run_tiny(dir.path());
    // stderr is a pipe here: no bar, and a closing progress line with the counts.
    let last = stderr
        .lines()
        .find(|l| l.starts_with("progress: done "))
        .unwrap_or_else(|| panic!("no closing progress line:\n{stderr}"));
    let counts = last
        .strip_prefix("progress: done ")
        .unwrap()
        .split(' ')
        .next()
        .unwrap();
    let (done, total) = counts.split_once('/').unwrap();
    assert_eq!(done, total, "{last}");
    assert!(done.parse::<u64>().unwrap() >= 4, "{last}");
    assert!(
        last.contains(" jobs in ") && last.contains(" jobs/s)"),
        "{last}"
    );
    // Any periodic line has the documented shape.
    for l in stderr
        .lines()
        .filter(|l| l.starts_with("progress: ") && !l.contains(" done "))
    {
        assert!(
            l.contains(" jobs (") && l.contains("ETA ") && l.contains(" failed"),
            "{l}"
        );
    }
    assert!(
        !stderr.contains('\r'),
        "a bar was drawn off a terminal:\n{stderr}"
    );

    let db = "explain.wvbi.sqlite";
    let cases: [(&[&str], &str); 7] = [
        (
            &["--beta", "90"],
            "no results match --beta 90; the campaign has β = 70, 110",
        ),
        (
            &["--gust", "28.2"],
            "no results match --gust 28.2; the campaign has U_3s = 34.13",
        ),
        (
            &["--lane", "2"],
            "no results match --lane 2; the campaign has lane 1, 4",
        ),
        (
            &["--vehicle", "lorry"],
            "no results match --vehicle lorry; the campaign has vehicle vehicle1",
        ),
        (
            &["--record", "5"],
            "no results match --record 5; the campaign has records 0 to 1",
        ),
        (
            &["--beta", "70", "--lane", "4"],
            "no scenario of the campaign has these values together",
        ),
        (
            &["--solver-version", "0"],
            "no results match --solver-version 0",
        ),
    ];
    for mode in [
        &[][..],
        &["--vc"],
        &["--stats"],
        &["--cwc"],
        &["--probabilities"],
    ] {
        for (filter, says) in &cases {
            let mut args = vec!["results", "--db", db];
            args.extend_from_slice(mode);
            args.extend_from_slice(filter);
            let o = run_in(dir.path(), &args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
            assert!(err.contains(says), "{args:?}: {err}");
            assert!(o.stdout.is_empty(), "{args:?} printed a table");
        }
    }
    // A filter that matches prints its rows.
    let rows = ok(&run_in(
        dir.path(),
        &["results", "--db", db, "--vc", "--csv", "--lane", "4"],
    ));
    assert_eq!(rows.lines().count(), 3, "{rows}");
}
