//! End-to-end: `wvbi check` on the shipped campaigns and on broken variants, and `plan`/`run`/`serve`
//! refusing what it refuses before any database (or token) file is written; the own-bridge example checked and
//! run to the end.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::{Path, PathBuf};

use common::{listing, root, run, run_in};

fn text(o: &[u8]) -> String {
    String::from_utf8_lossy(o).to_string()
}

/// A scratch folder with copies of examples/ (so that relative paths resolve as in the shipped files).
fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wvbi-check-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&root().join("examples"), &d);
    d
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// `wvbi serve FILE` in `dir` on a loopback port with a token, its output in files outside `dir`; a
/// bounded wait (a serve that does not refuse would run until the campaign is done): killed after
/// 120 s, which fails the test.
fn serve_in(dir: &Path, file: &str) -> std::process::Output {
    let logs = tempfile::tempdir().unwrap();
    let (out, err) = (logs.path().join("stdout"), logs.path().join("stderr"));
    let mut child = std::process::Command::new(common::wvbi())
        .args([
            "serve",
            file,
            "--listen",
            "127.0.0.1:0",
            "--token",
            "check-cli-test-token",
        ])
        .current_dir(dir)
        .stdin(std::process::Stdio::null())
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .expect("wvbi serve starts");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "wvbi serve {file} did not refuse the campaign (still running after 120 s); stderr: {}",
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    std::process::Output {
        status,
        stdout: std::fs::read(&out).unwrap(),
        stderr: std::fs::read(&err).unwrap(),
    }
}

#[test]
fn the_shipped_campaigns_check_ok() {
    for f in [
        "examples/quick.toml",
        "examples/paper.toml",
        "examples/own-bridge/campaign.toml",
    ] {
        let o = run(&["check", f]);
        let out = text(&o.stdout);
        assert!(o.status.success(), "{f}: {out}{}", text(&o.stderr));
        assert!(out.starts_with(&format!("checking {f}\n")), "{out}");
        assert!(out.ends_with(&format!("{f}: ok\n")), "{out}");
        assert!(!out.contains("  error"), "{out}");
    }
}

/// Each broken campaign: (file name, what replaces what in quick.toml, the error).
#[test]
fn broken_campaigns_are_refused_by_check_plan_and_run_and_nothing_is_written() {
    let d = scratch("broken");
    let quick = std::fs::read_to_string(d.join("quick.toml")).unwrap();
    let cases = [
        (
            "dup.toml",
            (
                "vehicles = [\"vehicle1\", \"vehicle2\"]",
                "vehicles = [\"vehicle1\", \"vehicle1\"]",
            ),
            "error: dup.toml: key `matrix.vehicles[1]`: `vehicle1` is listed twice (also \
             matrix.vehicles[0]); list each vehicle once (allowed: vehicle1, vehicle2)\n",
        ),
        (
            "modes0.toml",
            ("max_modes = 400", "max_modes = 0"),
            "error: modes0.toml: key `solver.max_modes`: 0 keeps no mode (the bridge would not \
             move); allowed: 1 or more (default 400)\n",
        ),
        (
            "nobridge.toml",
            ("bridge = \"orwell.toml\"", "bridge = \"\""),
            "error: nobridge.toml: key `bridge`: is empty; give the bridge geometry file, a path \
             relative to the campaign file (e.g. bridge = \"orwell.toml\")\n",
        ),
    ];
    for (name, (from, to), err) in cases {
        assert!(quick.contains(from), "{from}");
        std::fs::write(d.join(name), quick.replace(from, to)).unwrap();
        let before = listing(&d);
        let o = run_in(&d, &["check", name]);
        assert_eq!(o.status.code(), Some(1), "{name}");
        assert_eq!(text(&o.stderr), err, "{name}");
        for cmd in [&["plan", name][..], &["run", name, "--quiet"][..]] {
            let o = run_in(&d, cmd);
            assert_eq!(o.status.code(), Some(1), "{cmd:?}");
            assert_eq!(text(&o.stderr), err, "{cmd:?}");
        }
        // serve refuses it the same way, before it binds or writes a database or token file.
        let o = serve_in(&d, name);
        assert_eq!(o.status.code(), Some(1), "serve {name}");
        assert_eq!(text(&o.stderr), err, "serve {name}");
        assert_eq!(text(&o.stdout), "", "serve {name}: no address line");
        assert_eq!(listing(&d), before, "{name}: a file was left behind");
    }
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_modal_model_shorter_than_the_bridge_is_refused_before_a_database_exists() {
    let d = scratch("short");
    let own = d.join("own-bridge");
    // A 60 m bridge file for the 40 m modal folder.
    let bridge = std::fs::read_to_string(own.join("bridge.toml"))
        .unwrap()
        .replace("spans_m = [40]", "spans_m = [60]")
        .replace("to_m = 40.0, intervals = 8", "to_m = 60.0, intervals = 12");
    std::fs::write(own.join("bridge60.toml"), bridge).unwrap();
    let campaign = std::fs::read_to_string(own.join("campaign.toml"))
        .unwrap()
        .replace("bridge = \"bridge.toml\"", "bridge = \"bridge60.toml\"");
    std::fs::write(own.join("long.toml"), campaign).unwrap();
    let before = listing(&own);
    let msg = "modal folder modes: girder `deck` runs from x = 0 to 40 m (40 m long), but the deck \
               of the bridge file bridge60.toml is 60 m long (deck.spans_m = [60]); the modal girders \
               must run from x = 0 to 60 m";
    let o = run_in(&own, &["check", "long.toml"]);
    assert_eq!(o.status.code(), Some(1));
    let out = text(&o.stdout);
    assert!(
        out.contains(&format!("  error    modal model length: {msg}\n")),
        "{out}"
    );
    assert_eq!(
        text(&o.stderr),
        "error: long.toml: 1 problem found; nothing runs until it is fixed\n"
    );
    for cmd in [
        &["plan", "long.toml"][..],
        &["run", "long.toml", "--quiet"][..],
    ] {
        let o = run_in(&own, cmd);
        assert_eq!(o.status.code(), Some(1), "{cmd:?}");
        assert_eq!(
            text(&o.stderr),
            format!("error: {msg}\n(`wvbi check long.toml` lists every check)\n"),
            "{cmd:?}"
        );
    }
    let o = serve_in(&own, "long.toml");
    assert_eq!(o.status.code(), Some(1), "serve");
    assert_eq!(
        text(&o.stderr),
        format!("error: {msg}\n(`wvbi check long.toml` lists every check)\n"),
        "serve"
    );
    assert_eq!(text(&o.stdout), "", "serve: no address line");
    assert_eq!(listing(&own), before, "a file was left behind");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn an_own_geometry_without_structure_or_modal_model_is_refused_by_name() {
    let d = scratch("structure");
    let own = d.join("own-bridge");
    let campaign = std::fs::read_to_string(own.join("campaign.toml"))
        .unwrap()
        .replace("modal_model = \"modes\"", "");
    std::fs::write(own.join("nomodes.toml"), campaign).unwrap();
    let o = run_in(&own, &["check", "nomodes.toml"]);
    assert_eq!(o.status.code(), Some(1));
    let out = text(&o.stdout);
    assert!(
        out.contains(
            "  error    modal model source: nomodes.toml: the bridge file bridge.toml has no \
             [structure] section and the campaign gives no solver.modal_model, so the reference \
             (Orwell) bridge's structure would be used on this geometry"
        ),
        "{out}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_own_bridge_example_runs_to_decided_critical_speeds() {
    let d = scratch("own-run");
    let db = d.join("own.wvbi.sqlite");
    let db_s = db.to_str().unwrap();
    let o = common::run_own_bridge(db_s);
    let err = text(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("0 failed"), "{err}");
    assert!(
        err.contains("V_c decided for 3 of 3 (scenario, record) ladders"),
        "{err}"
    );
    let o = run(&["results", "--db", db_s, "--vc"]);
    assert!(o.status.success());
    let out = text(&o.stdout);
    assert!(out.contains("(3 rows)"), "{out}");
    std::fs::remove_dir_all(&d).unwrap();
}
