//! `wvbi run` and `wvbi serve` on a database whose results came from another solver version: refused
//! with both versions and their counts, nothing written; continued with `--accept-solver-change`, the
//! new results marked with this build's version; `wvbi results --solver-version` and `wvbi status`
//! tell them apart. The database is made by a real run of a two-job campaign, whose results are then
//! relabelled as another version's.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sqlx::{Connection, SqliteConnection};
use wvbi_core::SOLVER_VERSION;

fn wvbi(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wvbi"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("wvbi runs")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "command failed ({:?}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The examples' quick campaign reduced to Lane 4 at 110°, one gust, vehicle 1, two speeds and
/// `records` records, written into `dir` with absolute paths to the example files.
fn campaign(dir: &Path, records: u64) -> PathBuf {
    let ex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let text = std::fs::read_to_string(ex.join("quick.toml")).unwrap();
    let head = text
        .split("[matrix]")
        .next()
        .unwrap()
        .replace("name = \"quick\"", "name = \"sv\"")
        .replace(
            "bridge = \"orwell.toml\"",
            &format!("bridge = \"{}\"", ex.join("orwell.toml").display()),
        )
        .replace(
            "file = \"vehicles/",
            &format!("file = \"{}/vehicles/", ex.display()),
        );
    let path = dir.join("sv.toml");
    std::fs::write(
        &path,
        format!(
            "{head}[matrix]\ncases = [{{ lane = 4, beta_deg = [110] }}]\ngusts_m_s = [28.16]\n\
             vehicles = [\"vehicle1\"]\nspeeds = {{ from = 20, to = 30, step = 10, unit = \"mph\" }}\n\
             records = {records}\n\n[policy]\nstop_at_first_accident = true\nlease_s = 20\nmax_attempts = 3\n"
        ),
    )
    .unwrap();
    path
}

/// Runs SQL statements on the database; returns the first column of the last one's first row.
fn sql(db: &Path, statements: &[&str]) -> i64 {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let url = format!("sqlite://{}", db.display());
        let mut c = SqliteConnection::connect(&url).await.unwrap();
        let mut last = 0;
        for s in statements {
            last = sqlx::query_scalar::<_, i64>(s)
                .fetch_optional(&mut c)
                .await
                .unwrap()
                .unwrap_or(0);
        }
        c.close().await.unwrap();
        last
    })
}

fn json(out: &Output) -> Vec<serde_json::Value> {
    serde_json::from_str::<serde_json::Value>(&ok(out))
        .unwrap()
        .as_array()
        .unwrap()
        .clone()
}

#[test]
fn run_and_serve_refuse_another_solver_version_unless_accepted() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let db = dir.join("a.sqlite");
    let c = campaign(dir, 1);
    let c = c.to_str().unwrap();
    ok(&wvbi(
        dir,
        &["run", c, "--db", "a.sqlite", "--workers", "1", "--quiet"],
    ));
    let old = sql(
        &db,
        &[
            "UPDATE results SET solver_version = '0.9'",
            "SELECT count(*) FROM results",
        ],
    );
    assert!(old > 0);
    let before = ok(&wvbi(dir, &["results", "--db", "a.sqlite", "--csv"]));

    // An extended campaign on it: both commands refuse, naming both versions, before writing.
    campaign(dir, 2);
    let expected = format!(
        "this database holds {old} results of solver version 0.9; this coordinator's solver version is \
         {SOLVER_VERSION}, and resuming would mix results of different solvers in one campaign: give \
         --accept-solver-change to continue anyway"
    );
    let run = wvbi(dir, &["run", c, "--db", "a.sqlite", "--quiet"]);
    let serve = wvbi(
        dir,
        &[
            "serve",
            c,
            "--db",
            "a.sqlite",
            "--listen",
            "127.0.0.1:0",
            "--token",
            "solver-version-test-token",
        ],
    );
    for out in [&run, &serve] {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains(&expected), "{err}");
        assert!(out.stdout.is_empty(), "serve prints no address");
    }
    assert_eq!(
        sql(
            &db,
            &["SELECT (SELECT count(*) FROM campaign_specs) * 100 + (SELECT count(*) FROM chains)"]
        ),
        101,
        "the extension was not applied"
    );
    assert_eq!(
        ok(&wvbi(dir, &["results", "--db", "a.sqlite", "--csv"])),
        before
    );

    // With the flag: a warning, the campaign continues, the new results carry this build's version.
    let out = wvbi(
        dir,
        &[
            "run",
            c,
            "--db",
            "a.sqlite",
            "--quiet",
            "--accept-solver-change",
        ],
    );
    ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "warning: a.sqlite: the database holds {old} results of solver version 0.9; continuing with \
             solver version {SOLVER_VERSION}"
        )),
        "{err}"
    );
    assert!(err.contains("campaign complete"), "{err}");
    let all = json(&wvbi(dir, &["results", "--db", "a.sqlite", "--json"]));
    let new = json(&wvbi(
        dir,
        &[
            "results",
            "--db",
            "a.sqlite",
            "--json",
            "--solver-version",
            SOLVER_VERSION,
        ],
    ));
    let old_rows = json(&wvbi(
        dir,
        &[
            "results",
            "--db",
            "a.sqlite",
            "--json",
            "--solver-version",
            "0.9",
        ],
    ));
    assert_eq!(old_rows.len() as i64, old);
    assert!(!new.is_empty());
    assert_eq!(all.len(), old_rows.len() + new.len());
    assert!(old_rows.iter().all(|r| r["record"] == 0));
    assert!(new
        .iter()
        .all(|r| r["record"] == 1 && r["solver_version"] == SOLVER_VERSION));
    // V_c: every record, or those whose every result is of one version.
    let vc = |v: Option<&str>| {
        let mut args = vec!["results", "--db", "a.sqlite", "--vc", "--json"];
        if let Some(v) = v {
            args.extend(["--solver-version", v]);
        }
        json(&wvbi(dir, &args))
            .iter()
            .map(|r| r["record"].as_i64().unwrap())
            .collect::<Vec<_>>()
    };
    assert_eq!(vc(None), [0, 1]);
    assert_eq!(vc(Some("0.9")), [0]);
    assert_eq!(vc(Some(SOLVER_VERSION)), [1]);
    // The status shows the versions.
    let text = ok(&wvbi(dir, &["status", "--db", "a.sqlite"]));
    assert!(
        text.contains(&format!(
            "solver versions: 0.9: {old} results, {SOLVER_VERSION}: {} results",
            new.len()
        )),
        "{text}"
    );
    let st: serde_json::Value =
        serde_json::from_str(&ok(&wvbi(dir, &["status", "--db", "a.sqlite", "--json"]))).unwrap();
    assert_eq!(st["solver_versions"][0]["solver_version"], "0.9");
    assert_eq!(st["solver_versions"][1]["results"], new.len());

    // A mixed database needs the flag at every resume; `serve` takes it too.
    let out = wvbi(dir, &["run", c, "--db", "a.sqlite", "--quiet"]);
    assert_eq!(out.status.code(), Some(1));
    let out = ok(&wvbi(
        dir,
        &[
            "serve",
            c,
            "--db",
            "a.sqlite",
            "--listen",
            "127.0.0.1:0",
            "--token",
            "solver-version-test-token",
            "--linger",
            "0",
            "--accept-solver-change",
        ],
    ));
    assert!(out.starts_with("127.0.0.1:"), "{out}");
}
