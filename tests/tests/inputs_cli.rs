//! End-to-end: the `wvbi inputs` commands on the shipped paper campaign, run as a real process.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;

use common::{root, run};

/// Parses a .npy header: (descr, shape, data offset).
fn npy_header(path: &Path) -> (String, Vec<usize>, usize) {
    let b = std::fs::read(path).expect("npy file");
    assert_eq!(&b[..6], b"\x93NUMPY");
    let len = u16::from_le_bytes([b[8], b[9]]) as usize;
    let h = std::str::from_utf8(&b[10..10 + len]).expect("ascii header");
    let descr = h
        .split("'descr': '")
        .nth(1)
        .and_then(|s| s.split('\'').next())
        .expect("descr")
        .to_string();
    assert!(h.contains("'fortran_order': False"));
    let shape_txt = h
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .expect("shape");
    let shape = shape_txt
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().expect("dim"))
        .collect();
    (descr, shape, 10 + len)
}

fn f32_row(path: &Path, offset: usize, row: usize, n: usize) -> Vec<f32> {
    let b = std::fs::read(path).expect("npy");
    let start = offset + row * n * 4;
    b[start..start + n * 4]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("json sidecar")).expect("valid json")
}

#[test]
fn wind_records_of_the_paper_cases() {
    let dir = tempfile::tempdir().unwrap();
    let out90 = dir.path().join("w90.npy");
    let out110 = dir.path().join("w110.npy");
    let out70 = dir.path().join("w70.npy");
    for (beta, lane, out, frame) in [
        ("90", "1", &out90, "gp"),
        ("110", "4", &out110, "deck"),
        ("70", "1", &out70, "deck"),
    ] {
        let o = run(&[
            "inputs",
            "wind",
            "--campaign",
            "examples/paper.toml",
            "--beta",
            beta,
            "--lane",
            lane,
            "--gust",
            "28.16",
            "--record",
            "0",
            "--frame",
            frame,
            "--dtype",
            "f32",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "β {beta}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let (descr, shape, off) = npy_header(&out110);
    assert_eq!(descr, "<f4");
    assert_eq!(shape, vec![3, 124, 100_000]);
    assert_eq!(
        std::fs::metadata(&out110).unwrap().len() as usize,
        off + 3 * 124 * 100_000 * 4
    );
    let m = json(&out110.with_extension("json"));
    for key in [
        "dt",
        "df",
        "f_max",
        "frame",
        "beta_deg",
        "lane",
        "u_b",
        "u_3s",
        "u_3s_measured",
        "gust_window_s",
        "campaign_seed",
        "record_seed",
        "variance",
        "spectrum",
        "coherence",
        "nodes",
    ] {
        assert!(m.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(m["dt"], 0.01);
    assert_eq!(m["frame"], "deck");
    assert_eq!(m["lane"], 4);
    assert_eq!(m["spectrum"]["B_over_A"], 1.5);
    assert_eq!(m["coherence"]["mean_speed"], "pair_mean");
    assert!((m["u_b"].as_f64().unwrap() - 28.16 / 1.25).abs() < 1e-9);
    let g = m["u_3s_measured"].as_f64().unwrap() / m["u_b"].as_f64().unwrap();
    assert!(g > 1.1 && g < 1.6, "gust factor {g}");
    let nodes = m["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 124);
    assert_eq!(nodes.iter().filter(|n| n["kind"] == "deck").count(), 110);
    assert_eq!(nodes[0]["sigma"].as_array().unwrap().len(), 3);

    // β = 70° in Lane 1 uses the records of β = 110° (paper §3.5), x-mirrored: same record seed, node j of
    // one is node N−1−j of the other, u^x negated, u^y equal.
    let m70 = json(&out70.with_extension("json"));
    assert_eq!(m70["record_seed"], m["record_seed"]);
    assert_eq!(m70["mirrored"], true);
    let n = 100_000;
    for j in [0usize, 40, 123] {
        let ux110 = f32_row(&out110, off, j, n);
        let ux70 = f32_row(&out70, off, 123 - j, n);
        assert!(
            ux110.iter().zip(&ux70).all(|(a, b)| *a == -*b),
            "u^x of node {j}"
        );
        let uy110 = f32_row(&out110, off, 124 + j, n);
        let uy70 = f32_row(&out70, off, 124 + 123 - j, n);
        assert_eq!(uy110, uy70, "u^y of node {j}");
    }

    // The crosswind record's along-flow σ at mid main span is near its target (one record: ±25 %).
    let m90 = json(&out90.with_extension("json"));
    let j = nodes
        .iter()
        .position(|p| (p["x_deck"].as_f64().unwrap() - 614.0).abs() < 1e-6)
        .expect("mid-span node");
    let u = f32_row(&out90, off, j, n);
    let mean = u.iter().map(|v| *v as f64).sum::<f64>() / n as f64;
    let sd = (u.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
    let target = m90["nodes"][j]["sigma"][0].as_f64().unwrap();
    assert!(
        mean.abs() < 0.5 && (sd / target - 1.0).abs() < 0.25,
        "σ_u {sd} vs {target}, mean {mean}"
    );
}

#[test]
fn road_records_and_determinism_across_threads() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.npy");
    let b = dir.path().join("b.npy");
    let c = dir.path().join("c.npy");
    let base = [
        "inputs",
        "road",
        "--campaign",
        "examples/paper.toml",
        "--record",
        "3",
    ];
    let o = run(&[
        &["--threads", "1"][..],
        &base,
        &["--out", a.to_str().unwrap()],
    ]
    .concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&[
        &["--threads", "2"][..],
        &base,
        &["--stats", "--out", b.to_str().unwrap()],
    ]
    .concat());
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("two-track coherence"));
    assert_eq!(
        std::fs::read(&a).unwrap(),
        std::fs::read(&b).unwrap(),
        "road record differs between thread counts"
    );
    let o = run(&[
        &base[..],
        &["--track-distance", "2.0", "--out", c.to_str().unwrap()],
    ]
    .concat());
    assert!(o.status.success());
    let (descr, shape, _) = npy_header(&a);
    assert_eq!(descr, "<f8");
    assert_eq!(shape[0], 2);
    let m = json(&a.with_extension("json"));
    assert!(m["length"].as_f64().unwrap() >= 1587.0);
    assert_eq!(m["dx"], 0.02);
    assert_eq!(m["class"], "A");
    assert_eq!(m["track_distance"], 2.2);
    assert_eq!(m["coherence"]["model"], "isotropic");
    for key in [
        "x0",
        "gd_n0",
        "n0",
        "waviness",
        "n_min",
        "n_max",
        "dn",
        "record_seed",
    ] {
        assert!(m.get(key).is_some(), "missing {key}");
    }
    let mc = json(&c.with_extension("json"));
    assert_ne!(
        mc["record_seed"], m["record_seed"],
        "track separation is part of the road key"
    );
}

#[test]
fn bad_campaign_is_refused_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(root().join("examples/paper.toml"))
        .unwrap()
        .replace("f_max_hz = 5.0", "f_max_hz = 500.0");
    std::fs::write(&bad, text).unwrap();
    std::fs::copy(
        root().join("examples/orwell.toml"),
        dir.path().join("orwell.toml"),
    )
    .unwrap();
    for f in [
        "vehicles/vehicle1.toml",
        "vehicles/vehicle2.toml",
        "aero/orwell-lanes.toml",
    ] {
        let to = dir.path().join(f);
        std::fs::create_dir_all(to.parent().unwrap()).unwrap();
        std::fs::copy(root().join("examples").join(f), to).unwrap();
    }
    let out = dir.path().join("x.npy");
    let o = run(&[
        "inputs",
        "road",
        "--campaign",
        bad.to_str().unwrap(),
        "--record",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("wind.f_max_hz") && err.contains("allowed"),
        "{err}"
    );
    let o = run(&[
        "inputs",
        "wind",
        "--campaign",
        "examples/paper.toml",
        "--beta",
        "90",
        "--lane",
        "9",
        "--gust",
        "28.16",
        "--record",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("allowed: 1, 2, 3, 4"));
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        names.len(),
        4,
        "only the input files (campaign, bridge, vehicles and aero folders) remain: {names:?}"
    );
}

#[test]
fn aero_prints_the_table_a_lane_gets() {
    let table = |args: &[&str]| -> Vec<Vec<f64>> {
        let o = run(args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8(o.stdout).unwrap();
        let mut lines = text.lines().filter(|l| !l.starts_with('#'));
        assert_eq!(lines.next(), Some("psi_deg,C_D,C_S,C_L,C_Y,C_P,C_R"));
        lines
            .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
            .collect()
    };
    let at = |t: &[Vec<f64>], psi: f64| t.iter().find(|r| r[0] == psi).unwrap().clone();
    let off = table(&["aero", "examples/paper.toml"]);
    let lee = table(&["aero", "examples/paper.toml", "--lane", "4"]);
    let win = table(&[
        "aero",
        "examples/paper.toml",
        "--vehicle",
        "vehicle2",
        "--lane",
        "1",
    ]);
    // ψ = 30°: skew headwind, the leeward gain 1.25 on C_S, C_Y, C_R; C_D, C_L, C_P unchanged.
    let (o, l) = (at(&off, 30.0), at(&lee, 30.0));
    for (c, f) in [
        (1, 1.0),
        (2, 1.25),
        (3, 1.0),
        (4, 1.25),
        (5, 1.0),
        (6, 1.25),
    ] {
        assert!(
            (l[c] - f * o[c]).abs() < 1e-5,
            "column {c}: {} vs {}",
            l[c],
            o[c]
        );
    }
    // ψ = 90°: crosswind, Lane 1 shielded (C_S × 0.7) with more roll (C_R × 1.2).
    let (o, w) = (at(&off, 90.0), at(&win, 90.0));
    assert!((w[2] - 0.7 * o[2]).abs() < 1e-5 && (w[6] - 1.2 * o[6]).abs() < 1e-5);
    // The regime angles are rows of the derived table.
    assert!(lee.iter().any(|r| r[0] == 35.0) && lee.iter().any(|r| r[0] == 65.0));
    let o = run(&["aero", "examples/paper.toml", "--lane", "9"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains('9') && e.contains("lane"), "{e}");
}
