//! End-to-end: `wvbi report` on a small finished campaign writes every file its manifest lists, the
//! SVGs carry their titles and axis labels, the PNGs are PNGs of the drawn size, `index.html` shows
//! every figure and links only files that exist, the tables are the `wvbi results` queries' rows, the
//! same database gives the same bytes twice, and an unfinished campaign's report says what is missing.
// Test code: a failure is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use common::{run_in, tiny_campaign, wvbi};

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "wvbi failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).expect("utf-8")
}

/// Both lanes (one wind group), two gusts, one vehicle, a short ladder, `records` records.
fn matrix(records: u64) -> String {
    format!(
        "cases = [{{ lane = 1, beta_deg = [70] }}, {{ lane = 4, beta_deg = [110] }}]\n\
         gusts_m_s = [28.16, 34.13]\nvehicles = [\"vehicle1\"]\n\
         speeds = {{ from = 20, to = 80, step = 15, unit = \"mph\" }}\nrecords = {records}\n\n\
         [policy]\nstop_at_first_accident = true\nlease_s = 60\nmax_attempts = 3\n"
    )
}

fn report(dir: &Path, db: &str, out: &str) -> String {
    let protocol = common::root().join("examples/protocol-example.csv");
    ok(&run_in(
        dir,
        &[
            "report",
            "--db",
            db,
            "--out",
            out,
            "--protocol",
            protocol.to_str().unwrap(),
        ],
    ))
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// Width and height of a PNG from its IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// The `src` and `href` targets of a page.
fn links(html: &str) -> Vec<String> {
    let mut out = Vec::new();
    for key in ["src=\"", "href=\""] {
        for part in html.split(key).skip(1) {
            if let Some(end) = part.find('"') {
                out.push(part[..end].to_string());
            }
        }
    }
    out
}

fn check_folder(out: &Path) -> serde_json::Value {
    let m = manifest(out);
    let files = m["files"].as_array().expect("files");
    let figures: Vec<&serde_json::Value> = files.iter().filter(|f| f["kind"] == "figure").collect();
    assert!(!figures.is_empty(), "no figure written");
    for f in files {
        let path = out.join(f["path"].as_str().unwrap());
        assert!(path.is_file(), "{} listed but not written", path.display());
        assert!(
            !f["shows"].as_str().unwrap().is_empty(),
            "{} says nothing",
            path.display()
        );
    }
    for f in &figures {
        let rel = f["path"].as_str().unwrap();
        let bytes = std::fs::read(out.join(rel)).unwrap();
        if rel.ends_with(".svg") {
            let text = String::from_utf8(bytes).unwrap();
            assert!(text.contains("<svg"), "{rel}");
            assert!(text.contains("font-family=\"sans-serif\""), "{rel}");
            let want: &[&str] = if rel.contains("polar") {
                &["Admissible gust U_c", "Lane", "unsafe"]
            } else if rel.contains("cwc") {
                &[
                    "Critical wind curve",
                    "3-s gust U_3s (m/s)",
                    "critical driving speed V_c (km/h)",
                    "μ − 2σ",
                    "protocol",
                ]
            } else if rel.contains("bootstrap") {
                &[
                    "Bootstrap of V_c",
                    "records in the bootstrap sample N_r",
                    "(km/h)",
                ]
            } else if rel.contains("w95") {
                &["Ŵ95", "records N_r (log scale)", "Eq. 9"]
            } else {
                &[
                    "Accident probabilities",
                    "driving speed (km/h)",
                    "accident probability",
                ]
            };
            for w in want {
                assert!(text.contains(w), "{rel}: no `{w}`");
            }
        } else {
            let size = png_size(&bytes);
            let want = if rel.contains("probabilities") {
                (1200, 900)
            } else if rel.contains("polar") {
                (900, 680)
            } else {
                (900, 620)
            };
            assert_eq!(size, want, "{rel}");
        }
    }
    let index = std::fs::read_to_string(out.join("index.html")).unwrap();
    let targets = links(&index);
    for f in figures.iter().filter(|f| f["format"] == "svg") {
        let p = f["path"].as_str().unwrap();
        assert!(
            targets.iter().any(|t| t == p),
            "index.html does not show {p}"
        );
    }
    for t in &targets {
        assert!(!t.contains("://"), "index.html needs the network: {t}");
        assert!(
            out.join(t).is_file(),
            "index.html links {t}, which is not there"
        );
    }
    m
}

#[test]
fn report_of_a_finished_and_an_unfinished_campaign() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "report", &matrix(2));
    ok(&run_in(
        dir,
        &[
            "run",
            campaign.to_str().unwrap(),
            "--db",
            "r.wvbi.sqlite",
            "--quiet",
        ],
    ));
    let said = report(dir, "r.wvbi.sqlite", "rep");
    assert!(!said.contains("unfinished"), "{said}");
    let m = check_folder(&dir.join("rep"));
    assert_eq!(m["campaign"]["complete"], true);
    assert_eq!(m["campaign"]["name"], "report");
    for t in [
        "vc",
        "bootstrap",
        "table2",
        "records-needed",
        "replicate-means",
        "probabilities",
        "cwc",
        "uc",
        "protocol",
    ] {
        for ext in ["csv", "json"] {
            assert!(
                dir.join(format!("rep/tables/{t}.{ext}")).is_file(),
                "{t}.{ext}"
            );
        }
    }
    let index = std::fs::read_to_string(dir.join("rep/index.html")).unwrap();
    assert!(index.contains("campaign is finished"));
    assert!(index.contains(&m["campaign"]["seed"].to_string()));
    // The tables are the queries' rows.
    for (args, table) in [
        (
            vec!["results", "--db", "r.wvbi.sqlite", "--cwc", "--csv"],
            "cwc",
        ),
        (
            vec!["results", "--db", "r.wvbi.sqlite", "--stats", "--csv"],
            "table2",
        ),
        (
            vec![
                "results",
                "--db",
                "r.wvbi.sqlite",
                "--stats",
                "--curve",
                "--csv",
            ],
            "bootstrap",
        ),
        (
            vec!["results", "--db", "r.wvbi.sqlite", "--vc", "--csv"],
            "vc",
        ),
        (
            vec![
                "results",
                "--db",
                "r.wvbi.sqlite",
                "--probabilities",
                "--csv",
            ],
            "probabilities",
        ),
    ] {
        let want = ok(&run_in(dir, &args));
        let got = std::fs::read_to_string(dir.join(format!("rep/tables/{table}.csv"))).unwrap();
        assert_eq!(got, want, "{table}.csv is not `wvbi {}`", args.join(" "));
    }
    // The paper comparison reads the same tables: the mean V_c of β = 110°, Lane 4, U_3s = 28.16 m/s and
    // its band at N_r = 1 are the report's numbers.
    ok(&run_in(
        dir,
        &[
            "report",
            "--compare-paper",
            "cmp.md",
            "--db",
            "r.wvbi.sqlite",
            "--wall-s",
            "12",
        ],
    ));
    let md = std::fs::read_to_string(dir.join("cmp.md")).unwrap();
    let table = |name: &str| -> Vec<serde_json::Value> {
        let p = dir.join(format!("rep/tables/{name}.json"));
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let is_case =
        |r: &serde_json::Value| r["beta_deg"] == 110.0 && r["lane"] == 4 && r["u3s_m_s"] == 28.16;
    let t2 = table("table2");
    let row = t2.iter().find(|r| is_case(r)).expect("the scenario");
    let mean = row["mean_vc_kmh"].as_f64().unwrap();
    let line = md
        .lines()
        .find(|l| l.starts_with("| Mean V_c of all records, β = 110°"))
        .expect("the mean row");
    assert!(
        line.contains(&format!(
            "| ≈ 86 (inside 78–95 at 20 records) | {mean:.1} |"
        )),
        "{line}"
    );
    let boot = table("bootstrap");
    let b1 = boot
        .iter()
        .find(|r| is_case(r) && r["n_r"] == 1)
        .expect("N_r = 1");
    let band = format!(
        "{:.0}–{:.0} (W95 = {:.0})",
        b1["p2_5_kmh"].as_f64().unwrap(),
        b1["p97_5_kmh"].as_f64().unwrap(),
        b1["w95_kmh"].as_f64().unwrap()
    );
    let line = md
        .lines()
        .find(|l| l.starts_with("| 95 % band of the mean V_c at N_r = 1"))
        .unwrap();
    assert!(
        line.contains(&format!("| 64–111 (W95 = 47) | {band} |")),
        "{line}"
    );
    // The Figs 5–6 crossing ran: three ratios and a governing mode; the run's wall time is quoted.
    let line = md.lines().find(|l| l.starts_with("| Figs 5–6")).unwrap();
    let cell = line.split(" | ").nth(2).unwrap();
    assert!(cell.ends_with("governs"), "{line}");
    assert_eq!(cell.split(", ").count(), 3, "{cell}");
    assert!(md.contains("12 s wall time"), "{md}");
    assert!(md.contains("| 110 | 4 | 28.16 | 0.89 |"), "{md}");

    // The same database twice: the same bytes, figures included.
    report(dir, "r.wvbi.sqlite", "rep2");
    for f in m["files"].as_array().unwrap() {
        let p = f["path"].as_str().unwrap();
        assert_eq!(
            std::fs::read(dir.join("rep").join(p)).unwrap(),
            std::fs::read(dir.join("rep2").join(p)).unwrap(),
            "{p} differs between two reports of one database"
        );
    }

    // One more record per scenario, served to no worker: the campaign is unfinished.
    let bigger = tiny_campaign(dir, "report", &matrix(3));
    let mut child = Command::new(wvbi())
        .arg("serve")
        .arg(&bigger)
        .args([
            "--listen",
            "127.0.0.1:0",
            "--db",
            "r.wvbi.sqlite",
            "--token",
            "report-test-token-0123",
        ])
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("serve starts");
    let mut addr = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut addr)
        .unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    let said = report(dir, "r.wvbi.sqlite", "rep3");
    assert!(said.contains("unfinished"), "{said}");
    let m = check_folder(&dir.join("rep3"));
    assert_eq!(m["campaign"]["complete"], false);
    let missing = m["campaign"]["missing"].as_array().unwrap();
    assert!(
        missing
            .iter()
            .any(|l| l.as_str().unwrap().contains("2 of 3 records decided")),
        "{missing:?}"
    );
    let index = std::fs::read_to_string(dir.join("rep3/index.html")).unwrap();
    assert!(index.contains("campaign is unfinished"));
    assert!(index.contains("2 of 3 records decided"));
}
