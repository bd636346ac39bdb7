//! End-to-end: `wvbi bridge build|info` and both forms of `wvbi simulate`, run as real processes.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::run;

fn csv(path: &std::path::Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).expect("csv");
    let mut lines = text.lines();
    let header: Vec<String> = lines
        .next()
        .expect("header")
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|v| v.parse::<f64>().expect("number"))
                .collect()
        })
        .collect();
    (header, rows)
}

fn col(header: &[String], rows: &[Vec<f64>], name: &str) -> Vec<f64> {
    let i = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"));
    rows.iter().map(|r| r[i]).collect()
}

#[test]
fn beam_validation_form_and_bridge_commands() {
    let dir = tempfile::tempdir().unwrap();
    let modes = dir.path().join("beam.json");
    let o = run(&[
        "bridge",
        "build",
        "examples/validation/yang_yau_beam.toml",
        "--out",
        modes.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["bridge", "info", modes.to_str().unwrap()]);
    let info = String::from_utf8_lossy(&o.stdout);
    assert!(
        info.contains("5 modes") && info.contains("4.7779"),
        "{info}"
    );
    let hist = dir.path().join("h.csv");
    let summary = dir.path().join("s.json");
    let o = run(&[
        "simulate",
        "--bridge",
        modes.to_str().unwrap(),
        "--vehicle",
        "examples/vehicles/sprung_mass.toml",
        "--speed-kmh",
        "100",
        "--dt",
        "0.0005",
        "--probe-x",
        "12.5",
        "--out",
        hist.to_str().unwrap(),
        "--summary-json",
        summary.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (h, rows) = csv(&hist);
    assert_eq!(
        h,
        ["t", "x_vehicle", "fz_1", "z_v", "uz_at_12.5", "uy_at_12.5"]
    );
    // 25 m at 100 km/h in steps of 0.5 ms.
    assert_eq!(
        rows.len(),
        (25.0 / (100.0 / 3.6) / 0.0005f64 + 1e-9).floor() as usize + 1
    );
    let uz = col(&h, &rows, "uz_at_12.5");
    let max = uz.iter().fold(0.0f64, |a, v| a.max(-v));
    // The independent RK4 reference of core/tests/solver_validation.rs gives 2.40826 mm.
    assert!((max / 2.40826e-3 - 1.0).abs() < 0.01, "midspan {max}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert!((s["maxima"]["uz_at_12.5"]["abs"].as_f64().unwrap() - max).abs() < 1e-12);
    assert!(s["eta_g"].is_null(), "no accident ratios for a single mass");
    // The same with the beam TOML directly and a tabulated road.
    let road = dir.path().join("road.csv");
    std::fs::write(&road, "x,z\n-10,0\n5,0\n5.5,0.01\n6,0\n40,0\n").unwrap();
    let on_road = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--bridge",
            "examples/validation/yang_yau_beam.toml",
            "--vehicle",
            "examples/vehicles/sprung_mass.toml",
            "--speed-kmh",
            "100",
            "--road",
            road.to_str().unwrap(),
            "--out",
            hist.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let o = on_road(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The tyre patch (default 0.25 m) rounds the 1 m bump off; point contact sees its full height.
    let peak_force = |patch: &str| {
        let o = on_road(&["--tyre-patch-m", patch]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (h, rows) = csv(&hist);
        col(&h, &rows, "fz_1").iter().fold(0.0f64, |a, &v| a.max(v))
    };
    let (patched, point) = (peak_force("0.25"), peak_force("0"));
    assert!(
        point > patched * 1.005,
        "point {point} vs patched {patched}"
    );
    let o = on_road(&["--tyre-patch-m", "-1"]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("--tyre-patch-m -1") && e.contains("allowed 0"),
        "{e}"
    );
    std::fs::write(&road, "x,z\n0,0\n1,zz\n").unwrap();
    let o = on_road(&[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("road.csv:3:"));
}

#[test]
fn paper_case_campaign_form() {
    let dir = tempfile::tempdir().unwrap();
    let hist = dir.path().join("h.csv");
    let summary = dir.path().join("s.json");
    let o = run(&[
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
        "--probe-x",
        "614",
        "--out",
        hist.to_str().unwrap(),
        "--summary-json",
        summary.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (h, rows) = csv(&hist);
    let expect: Vec<&str> = vec![
        "t",
        "x_vehicle",
        "fz_1",
        "fz_2",
        "fz_3",
        "fz_4",
        "fy_1",
        "fy_2",
        "fy_3",
        "fy_4",
        "eta_o",
        "eta_s",
        "eta_y",
        "eta_g",
        "uz_at_614",
        "uy_at_614",
    ];
    assert_eq!(h, expect);
    // 250 + 1287 + 50 m at 50 mph, Δt = 0.01 s.
    assert_eq!(rows.len(), 7101);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let eg = col(&h, &rows, "eta_g").into_iter().fold(f64::MIN, f64::max);
    assert!((s["eta_g"]["value"].as_f64().unwrap() - eg).abs() < 1e-12);
    assert!(eg > 0.3 && eg < 3.0, "η_G {eg}");
    // Eastbound: x runs from −250 to 1337 m; static wheel loads at the start.
    let x = col(&h, &rows, "x_vehicle");
    assert_eq!(x[0], -250.0);
    let fz1 = col(&h, &rows, "fz_1");
    assert!((fz1[0] / 19.62e3 - 1.0).abs() < 0.05, "{}", fz1[0]);
    // The deck at mid main span moves downwind under the mean wind (+y, north).
    let uy = col(&h, &rows, "uy_at_614");
    assert!(uy[0] > 0.0);
    let o = run(&[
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
        "lorry",
        "--speed-mph",
        "50",
        "--record",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("allowed: vehicle1, vehicle2"));
}

/// Width and height of a PNG from its IHDR chunk.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

#[test]
fn plot_of_one_crossing() {
    let dir = tempfile::tempdir().unwrap();
    let sim = |plot: &std::path::Path| {
        run(&[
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
            "--plot",
            plot.to_str().unwrap(),
        ])
    };
    let svg = dir.path().join("crossing.svg");
    let o = sim(&svg);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    for want in [
        "β = 110°, lane 4, U_3s = 28.16 m/s, vehicle1, 80.5 km/h (50.0 mph), record 0",
        "vehicle position along the deck x (m)",
        "vertical reaction F_z (kN)",
        "accident ratio η (-)",
        "F_z front leeward (wheel 1)",
        "η = 1: limit of safety",
    ] {
        assert!(text.contains(want), "the SVG lacks `{want}`");
    }
    // Deterministic: the same crossing gives the same bytes.
    let again = dir.path().join("again.svg");
    assert!(sim(&again).status.success());
    assert_eq!(std::fs::read(&again).unwrap(), text.as_bytes());
    let png = dir.path().join("crossing.png");
    let o = sim(&png);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(png_size(&std::fs::read(&png).unwrap()), (1400, 1000));
    // Any other extension is refused before anything is simulated.
    let bad = dir.path().join("crossing.pdf");
    let o = sim(&bad);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--plot") && e.contains(".svg or .png"), "{e}");
    assert!(
        String::from_utf8_lossy(&o.stdout).is_empty(),
        "simulated anyway"
    );
    assert!(!bad.exists());
}
