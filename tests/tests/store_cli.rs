//! End-to-end tests of how the commands treat the database file: readers never write (a file that is
//! not a campaign database is refused with its path and left as it was; a read-only directory works),
//! `run` and `serve` refuse another application's SQLite file, and a campaign fits a small disk and
//! resumes after the disk was full.
//!
//! The read-only directory and the small disk need mounts: as root (CI) a read-only bind mount and a
//! tmpfs; otherwise the read-only directory is `chmod 0555` (which stops an unprivileged user) and the
//! small-disk test is skipped with a message on stderr.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

use common::{ok, root, run_in, tiny_campaign, tiny_matrix};

/// Every file of a directory with its bytes and modification time.
fn snapshot(dir: &Path) -> BTreeMap<String, (Vec<u8>, SystemTime)> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| {
            let p = e.path();
            (
                e.file_name().to_string_lossy().into_owned(),
                (
                    std::fs::read(&p).unwrap(),
                    std::fs::metadata(&p).unwrap().modified().unwrap(),
                ),
            )
        })
        .collect()
}

fn names(s: &BTreeMap<String, (Vec<u8>, SystemTime)>) -> Vec<&String> {
    s.keys().collect()
}

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .map(|s| {
            s.lines()
                .any(|l| l.starts_with("Uid:") && l.split_whitespace().nth(1) == Some("0"))
        })
        .unwrap_or(false)
}

fn mount(args: &[&str]) -> bool {
    Command::new("mount")
        .args(args)
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Unmounts at drop (bounded: lazily, so that a failed test never leaves a busy mount behind).
struct Mounted(PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// The commands that only read a database, with `db` in place.
fn readers(db: &str, out: &str) -> Vec<Vec<String>> {
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    vec![
        v(&["status", "--db", db]),
        v(&["status", "--db", db, "--json"]),
        v(&["results", "--db", db]),
        v(&["results", "--db", db, "--vc", "--csv"]),
        v(&["failed", "--db", db]),
        v(&["backup", "--db", db, "--out", out]),
        v(&["simulate", "--db", db, "--job", "1"]),
    ]
}

#[test]
fn readers_and_coordinators_refuse_a_file_that_is_not_a_campaign_database_and_change_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(1));
    std::fs::write(dir.join("empty.db"), b"").unwrap();
    std::fs::write(dir.join("text.db"), b"a text file, not a database\n").unwrap();
    std::fs::copy(
        root().join("tests/fixtures/other-app.sqlite"),
        dir.join("other.db"),
    )
    .unwrap();
    std::fs::create_dir(dir.join("adir")).unwrap();
    // Modification times must be able to show a write.
    std::thread::sleep(Duration::from_millis(20));
    let before = snapshot(dir);
    let out = dir.join("copy.sqlite");
    for db in ["empty.db", "text.db", "other.db", "adir"] {
        for args in readers(db, out.to_str().unwrap()) {
            let o = run_in(dir, &args.iter().map(|s| s.as_str()).collect::<Vec<_>>());
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{args:?} succeeded on {db}");
            assert!(
                err.contains(&format!("{db}: not a wvbi campaign database")),
                "{args:?}: the error names the file: {err}"
            );
            assert_eq!(
                snapshot(dir),
                before,
                "{args:?} changed a file or left one behind"
            );
        }
    }
    // `run` and `serve` refuse what is not empty and not a campaign database, before any file exists.
    let c = campaign.to_str().unwrap();
    for db in ["text.db", "other.db", "adir"] {
        for args in [
            vec!["run", c, "--db", db, "--quiet"],
            vec![
                "serve",
                c,
                "--listen",
                "127.0.0.1:0",
                "--db",
                db,
                "--token",
                "a-token-of-16-bytes-or-more",
            ],
        ] {
            let o = run_in(dir, &args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{args:?} succeeded");
            assert!(
                err.contains(&format!("{db}: not a wvbi campaign database")),
                "{args:?}: {err}"
            );
            assert_eq!(snapshot(dir), before, "{args:?} changed or created a file");
        }
    }
    assert!(std::fs::read_dir(dir.join("adir"))
        .unwrap()
        .next()
        .is_none());
    // An empty file is where `run` may create its campaign.
    ok(&run_in(dir, &["run", c, "--db", "empty.db", "--quiet"]));
    assert!(std::fs::metadata(dir.join("empty.db")).unwrap().len() > 0);
    let st = ok(&run_in(dir, &["status", "--db", "empty.db", "--json"]));
    assert!(st.contains("\"complete\":true"), "{st}");
}

/// Makes `dir` read-only for this process: a read-only bind mount as root, else mode 0555. `None`
/// (with a message) when neither holds.
fn read_only(dir: &Path) -> Option<Option<Mounted>> {
    if is_root() {
        let d = dir.to_str().unwrap();
        if mount(&["--bind", d, d]) {
            let m = Mounted(dir.to_path_buf());
            if mount(&["-o", "remount,bind,ro", d]) {
                return Some(Some(m));
            }
        }
        eprintln!("skipped: running as root and cannot make a read-only bind mount");
        return None;
    }
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o555)).unwrap();
    Some(None)
}

#[test]
fn readers_work_in_a_read_only_directory_and_leave_nothing_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let work = tmp.path().join("work");
    let ro = tmp.path().join("ro");
    std::fs::create_dir_all(&work).unwrap();
    std::fs::create_dir_all(&ro).unwrap();
    let campaign = tiny_campaign(&work, "tiny", &tiny_matrix(1));
    ok(&run_in(
        &work,
        &[
            "run",
            campaign.to_str().unwrap(),
            "--db",
            "../ro/t.sqlite",
            "--quiet",
        ],
    ));
    std::fs::remove_file(ro.join("t.sqlite.lock")).unwrap();
    // The same database as an older wvbi left it: in WAL mode, without its log (header bytes 18 and
    // 19), which a reader must open as it is.
    let mut bytes = std::fs::read(ro.join("t.sqlite")).unwrap();
    bytes[18] = 2;
    bytes[19] = 2;
    std::fs::write(ro.join("wal.sqlite"), &bytes).unwrap();
    let expected = ok(&run_in(
        &work,
        &["results", "--db", "../ro/t.sqlite", "--csv"],
    ));
    assert_eq!(
        names(&snapshot(&ro)),
        ["t.sqlite", "wal.sqlite"],
        "a reader left files behind"
    );
    let Some(_mount) = read_only(&ro) else { return };
    let before = snapshot(&ro);
    for db in ["../ro/t.sqlite", "../ro/wal.sqlite"] {
        let out = work.join(format!("copy-{}", db.len()));
        for args in readers(db, out.to_str().unwrap()) {
            let a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
            ok(&run_in(&work, &a));
        }
        assert_eq!(
            ok(&run_in(&work, &["results", "--db", db, "--csv"])),
            expected
        );
        assert_eq!(
            ok(&run_in(
                &work,
                &["results", "--db", out.to_str().unwrap(), "--csv"]
            )),
            expected,
            "the backup holds the same results"
        );
    }
    assert_eq!(snapshot(&ro), before, "a reader changed the directory");
}

/// Rows of `wvbi results --csv` by job, without the columns that say who ran it, in which attempt
/// and how long it took.
fn rows(csv: &str) -> BTreeMap<String, String> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let id = header.iter().position(|h| *h == "job_id").unwrap();
    let skip: Vec<usize> = ["attempt", "worker_id", "wall_time_ms"]
        .iter()
        .map(|c| header.iter().position(|h| h == c).unwrap())
        .collect();
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let v: Vec<&str> = (0..f.len())
                .filter(|i| !skip.contains(i))
                .map(|i| f[i])
                .collect();
            (f[id].to_string(), v.join(","))
        })
        .collect()
}

#[test]
fn a_campaign_fits_a_small_disk_and_resumes_after_the_disk_was_full() {
    if !is_root() {
        eprintln!("skipped: mounting a 2 MB tmpfs needs root");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // 2 scenarios × 12 records × 7 speeds, every rung run: 168 jobs, a database of about 150 KB.
    let matrix = tiny_matrix(12).replace(
        "stop_at_first_accident = true",
        "stop_at_first_accident = false",
    );
    let campaign = tiny_campaign(dir, "small", &matrix);
    let c = campaign.to_str().unwrap();
    ok(&run_in(
        dir,
        &["run", c, "--db", "ref.sqlite", "--workers", "2", "--quiet"],
    ));
    let reference = rows(&ok(&run_in(
        dir,
        &["results", "--db", "ref.sqlite", "--csv"],
    )));
    assert_eq!(reference.len(), 168);

    let disk = dir.join("disk");
    std::fs::create_dir(&disk).unwrap();
    let d = disk.to_str().unwrap();
    if !mount(&["-t", "tmpfs", "-o", "size=2m", "tmpfs", d]) {
        eprintln!("skipped: cannot mount a tmpfs here");
        return;
    }
    let _mount = Mounted(disk.clone());
    let db = disk.join("s.sqlite");
    let dbs = db.to_str().unwrap();

    // The whole campaign on a 2 MB disk (the write-ahead log used to fill it at 16 MiB a checkpoint).
    let o = run_in(dir, &["run", c, "--db", dbs, "--workers", "2", "--quiet"]);
    ok(&o);
    let got = rows(&ok(&run_in(dir, &["results", "--db", dbs, "--csv"])));
    assert_eq!(
        got.values().collect::<Vec<_>>(),
        reference.values().collect::<Vec<_>>()
    );
    for f in ["s.sqlite", "s.sqlite.lock"] {
        std::fs::remove_file(disk.join(f)).unwrap();
    }

    // Now the disk fills up mid-campaign: the coordinator stops, saying where and how much room it
    // needs; once space is freed, a restart finishes with every committed result kept.
    let mut child = Command::new(common::wvbi())
        .args(["run", c, "--db", dbs, "--workers", "2", "--quiet"])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let done = || -> i64 {
        let o = run_in(dir, &["status", "--db", dbs, "--json"]);
        serde_json::from_slice::<serde_json::Value>(&o.stdout)
            .map(|v| v["jobs"]["done"].as_i64().unwrap_or(0))
            .unwrap_or(0)
    };
    let t0 = Instant::now();
    while done() < 10 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(100));
    }
    let ballast = disk.join("ballast");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&ballast).unwrap();
        let block = vec![0u8; 16 << 10];
        while f.write_all(&block).is_ok() {}
        let _ = f.sync_all();
    }
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("run did not stop on a full disk within 120 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!status.success(), "run cannot finish on a full disk: {err}");
    assert!(
        err.contains(&format!("{}: the disk is full", dbs))
            && err.contains(&format!("{d} needs at least")),
        "the error says where and how much room it needs: {err}"
    );
    let at_full = rows(&ok(&run_in(dir, &["results", "--db", dbs, "--csv"])));
    assert!(
        at_full.len() >= 10 && at_full.len() < 168,
        "{} results at the stop",
        at_full.len()
    );
    std::fs::remove_file(&ballast).unwrap();
    ok(&run_in(
        dir,
        &["run", c, "--db", dbs, "--workers", "2", "--quiet"],
    ));
    let got = rows(&ok(&run_in(dir, &["results", "--db", dbs, "--csv"])));
    for (job, row) in &at_full {
        assert_eq!(got.get(job), Some(row), "job {job}: kept as committed");
    }
    assert_eq!(got, reference, "the same bits as the run on a large disk");
}
