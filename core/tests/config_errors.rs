//! Invalid campaign and bridge files are refused with errors that name the file, the key and what is
//! allowed.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::SMALL_BRIDGE;
use wvbi_core::{Campaign, ConfigError};

fn campaign(text: &str) -> Result<Campaign, ConfigError> {
    Campaign::from_texts("bad.toml", text, "small.toml", SMALL_BRIDGE)
}

fn err_text(r: Result<Campaign, ConfigError>) -> String {
    r.expect_err("must be refused").to_string()
}

const HEAD: &str = "name = \"x\"\nseed = 1\nbridge = \"small.toml\"\n";

#[test]
fn unknown_key_is_named_with_the_allowed_keys() {
    let e = err_text(campaign(&format!("{HEAD}[wind]\nfmax_hz = 4.0\n")));
    assert!(e.starts_with("bad.toml:"), "{e}");
    assert!(e.contains("fmax_hz") && e.contains("f_max_hz"), "{e}");
}

#[test]
fn bad_enum_value_lists_the_variants() {
    let e = err_text(campaign(&format!("{HEAD}[road]\nclass = \"Z\"\n")));
    assert!(e.contains("class") || e.contains("Z"), "{e}");
    assert!(e.contains("`A`") && e.contains("`H`"), "{e}");
    let e = err_text(campaign(&format!("{HEAD}[wind]\nvariance = \"exact\"\n")));
    assert!(e.contains("discrete") && e.contains("nominal"), "{e}");
}

#[test]
fn lease_order_is_optional_and_a_wrong_one_lists_the_values() {
    use wvbi_core::config::matrix::LeaseOrder;
    let c = campaign(HEAD).expect("a campaign without the key");
    assert_eq!(c.spec.policy.lease_order, LeaseOrder::RecordsFirst);
    let c = campaign(&format!(
        "{HEAD}[policy]\nlease_order = \"records-first\"\n"
    ))
    .expect("the default, named");
    assert_eq!(c.spec.policy.lease_order, LeaseOrder::RecordsFirst);
    let e = err_text(campaign(&format!(
        "{HEAD}[policy]\nlease_order = \"scenarios-first\"\n"
    )));
    assert!(e.starts_with("bad.toml:"), "{e}");
    assert!(
        e.contains("scenarios-first") && e.contains("`records-first`"),
        "{e}"
    );
}

#[test]
fn assess_defaults_to_the_deck_and_a_wrong_one_names_the_key_and_values() {
    use wvbi_core::solver::AssessWindow;
    let c = campaign(HEAD).expect("a campaign without the key");
    assert_eq!(c.spec.solver.assess, AssessWindow::Deck);
    let c = campaign(&format!("{HEAD}[solver]\nassess = \"crossing\"\n")).expect("crossing");
    assert_eq!(c.spec.solver.assess, AssessWindow::Crossing);
    let e = err_text(campaign(&format!("{HEAD}[solver]\nassess = \"bridge\"\n")));
    assert!(e.starts_with("bad.toml:"), "{e}");
    assert!(
        e.contains("assess") && e.contains("`deck`") && e.contains("`crossing`"),
        "{e}"
    );
}

#[test]
fn out_of_range_values_name_key_and_range() {
    let e = err_text(campaign(&format!("{HEAD}[wind]\nf_max_hz = 80.0\n")));
    assert!(e.contains("wind.f_max_hz") && e.contains("allowed"), "{e}");
    let e = err_text(campaign(&format!("{HEAD}[road]\ndx_m = 0.05\n")));
    assert!(e.contains("road.dx_m"), "{e}");
    let e = err_text(campaign(&format!("{HEAD}[wind]\ndf_hz = 0.0013\n")));
    assert!(e.contains("wind.df_hz"), "{e}");
    let e = err_text(campaign(&format!("{HEAD}[road]\ncoherence = \"table\"\n")));
    assert!(e.contains("road.coherence_table"), "{e}");
}

#[test]
fn missing_required_key() {
    let e = err_text(campaign("name = \"x\"\nbridge = \"small.toml\"\n"));
    assert!(e.contains("seed"), "{e}");
}

#[test]
fn bridge_errors_name_the_bridge_file() {
    let bad = SMALL_BRIDGE.replace(
        "to_m = 180.0, intervals = 12",
        "to_m = 170.0, intervals = 12",
    );
    let e = Campaign::from_texts("c.toml", HEAD, "small.toml", &bad)
        .expect_err("gap")
        .to_string();
    assert!(
        e.starts_with("small.toml:") && e.contains("wind_nodes"),
        "{e}"
    );
    let bad = SMALL_BRIDGE.replacen("girder = \"south\"", "girder = \"middle\"", 1);
    let e = Campaign::from_texts("c.toml", HEAD, "small.toml", &bad)
        .expect_err("girder")
        .to_string();
    assert!(
        e.contains("lanes[0].girder") && e.contains("south, north"),
        "{e}"
    );
    let bad = SMALL_BRIDGE.replace("kind = \"parabola\"", "kind = \"spline\"");
    let e = Campaign::from_texts("c.toml", HEAD, "small.toml", &bad)
        .expect_err("kind")
        .to_string();
    assert!(e.contains("parabola") && e.contains("table"), "{e}");
}

#[test]
fn paper_files_parse_with_the_paper_layout() {
    let c = common::paper_campaign();
    assert_eq!(c.bridge.deck_node_count(), 110);
    assert_eq!(c.bridge.wind_points.len(), 124);
    assert!((c.bridge.length - 1287.0).abs() < 1e-9);
    assert_eq!(c.bridge.pier_x.len(), 19);
    assert!((c.bridge.deck_height(1287.0) - 29.5).abs() < 1e-9);
    assert!((c.bridge.deck_height(614.0) - 48.1).abs() < 1e-9);
    let lowest = c
        .bridge
        .wind_points
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    assert!((lowest - 29.5).abs() < 1e-9);
    assert_eq!(c.spec.wind, wvbi_core::config::WindSettings::default());
    assert_eq!(c.spec.road, wvbi_core::config::RoadSettings::default());
}

fn with_table(extra: &str, table: &str, text: &str) -> Result<Campaign, ConfigError> {
    wvbi_core::CampaignSources {
        campaign_name: "c.toml".into(),
        campaign_text: format!("{HEAD}{extra}"),
        bridge_name: "small.toml".into(),
        bridge_text: SMALL_BRIDGE.into(),
        tables: vec![(table.into(), text.into())],
    }
    .build()
}

#[test]
fn table_errors_name_the_table_once_and_the_line() {
    let e = err_text(with_table(
        "[solver]\ndeck_coefficients = \"deck.csv\"\n",
        "deck.csv",
        "alpha_deg,C_D,C_L,C_M\n0,1,2,3\n1,2,3\n",
    ));
    assert_eq!(e, "deck.csv:3: expected 4 numbers, found `1,2,3`");
    let e = err_text(with_table(
        "[road]\ncoherence = \"table\"\ncoherence_table = \"coh.csv\"\n",
        "coh.csv",
        "n,gamma\n0.0,1.0\n0.5,0.4\n0.2,0.1\n",
    ));
    assert_eq!(e, "coh.csv:4: n must increase");
}

#[test]
fn modal_model_errors_name_the_file() {
    let c = with_table(
        "[solver]\nmodal_model = \"m.json\"\n",
        "m.json",
        "{\"format\": \"wvbi-modal-v1\", \"name\": \"x\", \"girders\": [], \"modes\": [], \"extra\": 1}",
    )
    .expect("the campaign itself is valid");
    let e = wvbi_core::job::campaign_modal_model(&c)
        .expect_err("unknown field")
        .to_string();
    assert!(
        e.starts_with("m.json:1: column ") && e.contains("extra"),
        "{e}"
    );
    let bridge = format!("{SMALL_BRIDGE}[structure.haunch]\npiers = [\"P9\"]\n");
    let c = Campaign::from_texts("c.toml", HEAD, "small.toml", &bridge).expect("valid campaign");
    let e = wvbi_core::job::campaign_modal_model(&c)
        .expect_err("unknown pier")
        .to_string();
    assert_eq!(
        e,
        "small.toml: structure.haunch.piers: unknown pier `P9`; allowed: P1 to P4"
    );
}

#[test]
fn road_rate_and_convective_are_settings_with_named_values() {
    use wvbi_core::solver::RoadRate;
    let c = campaign(HEAD).expect("defaults");
    assert_eq!(c.spec.solver.road_rate, RoadRate::Step);
    let c = campaign(&format!("{HEAD}[solver]\nroad_rate = \"slope\"\n")).expect("slope");
    assert_eq!(c.spec.solver.settings().road_rate, RoadRate::Slope);
    let e = err_text(campaign(&format!(
        "{HEAD}[solver]\nroad_rate = \"exact\"\n"
    )));
    assert!(e.starts_with("bad.toml:"), "{e}");
    assert!(e.contains("`step`") && e.contains("`slope`"), "{e}");
    let e = err_text(campaign(&format!("{HEAD}[solver]\nconvective = \"yes\"\n")));
    assert!(e.starts_with("bad.toml:") && e.contains("bool"), "{e}");
}

/// `examples/quick.toml` with its `matrix.records` line replaced.
fn quick_with_records(records: &str) -> Result<Campaign, ConfigError> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/quick.toml");
    let mut src = wvbi_core::config::CampaignSources::load(&path).unwrap();
    let (head, tail) = src.campaign_text.split_once("\nrecords = ").unwrap();
    let rest = tail.split_once('\n').map_or("", |x| x.1);
    src.campaign_text = format!("{head}\nrecords = {records}\n{rest}");
    src.build()
}

#[test]
fn records_are_a_number_or_an_adaptive_design_with_named_errors() {
    use wvbi_core::config::{AdaptiveRecords, Records};
    use wvbi_core::stats::RecordsRule;
    let m = |c: Campaign| c.spec.matrix.unwrap().records;
    assert_eq!(m(quick_with_records("12").unwrap()), Records::Fixed(12));
    let a = m(quick_with_records("{ pilot = 5, target_w95 = 0.15, max = 30 }").unwrap());
    assert_eq!(
        a,
        Records::Adaptive(AdaptiveRecords {
            pilot: 5,
            target_w95: 0.15,
            max: 30,
            rule: RecordsRule::Eq9
        })
    );
    assert_eq!(a.quota(), 30);
    let a = m(quick_with_records(
        "{ pilot = 5, target_w95 = 0.15, max = 30, rule = \"printed-eq10\" }",
    )
    .unwrap());
    assert_eq!(a.adaptive().unwrap().rule, RecordsRule::PrintedEq10);
    for (records, want) in [
        ("0", &["matrix.records", "allowed: 1 to 1000000"][..]),
        (
            "{ pilot = 1, target_w95 = 0.15, max = 30 }",
            &["matrix.records.pilot", "allowed: 2", "max = 30"],
        ),
        (
            "{ pilot = 40, target_w95 = 0.15, max = 30 }",
            &["matrix.records.pilot", "40"],
        ),
        (
            "{ pilot = 5, target_w95 = 0, max = 30 }",
            &["matrix.records.target_w95", "0.15"],
        ),
        (
            "{ pilot = 5, target_w95 = 0.15, max = 2000 }",
            &["matrix.records.max", "allowed: 2 to 1000"],
        ),
        (
            "{ pilot = 5, target = 0.15, max = 30 }",
            &["target", "target_w95"],
        ),
        (
            "{ pilot = 5, target_w95 = 0.15, max = 30, rule = \"eq10\" }",
            &["eq10", "`eq9`", "`printed-eq10`"],
        ),
        ("\"many\"", &["records", "pilot = 10"]),
    ] {
        let e = err_text(quick_with_records(records));
        assert!(e.contains("quick.toml"), "{records}: {e}");
        for w in want {
            assert!(e.contains(w), "{records}: `{w}` missing from {e}");
        }
    }
}

#[test]
fn lane_tables_are_derived_by_the_named_assumptions_or_refused_with_the_key() {
    use wvbi_core::CampaignSources;
    let src = CampaignSources::embedded_paper();
    let c = src.build().expect("the paper campaign");
    let v = c.vehicle("vehicle1").unwrap();
    let (base, lee, win, inner) = (
        v.aero.at(30.0),
        v.aero_for(4).at(30.0),
        v.aero_for(1).at(90.0),
        v.aero_for(2).at(30.0),
    );
    // ψ = 30° is in the skew-headwind regime: Lane 4 gets the leeward gain 1.25 on C_S, C_Y, C_R.
    assert!(
        (lee.cs - 1.25 * base.cs).abs() < 1e-12,
        "{} {}",
        lee.cs,
        base.cs
    );
    assert!((lee.cr - 1.25 * base.cr).abs() < 1e-12);
    assert_eq!(lee.cd, base.cd);
    // ψ = 90° is crosswind: Lane 1 loses 30 % of its side force and gains 20 % of rolling moment.
    let b90 = v.aero.at(90.0);
    assert!((win.cs - 0.7 * b90.cs).abs() < 1e-12 && (win.cr - 1.2 * b90.cr).abs() < 1e-12);
    // Lane 2 has no lane table: the off-bridge one.
    assert_eq!(inner, base);

    let with = |from: &str, to: &str| {
        let mut s = src.clone();
        assert!(s.campaign_text.contains(from), "{from}");
        s.campaign_text = s.campaign_text.replacen(from, to, 1);
        s.build().expect_err("must be refused").to_string()
    };
    let e = with(
        "{ lane = 4, derive = \"aero/orwell-lanes.toml\" }",
        "{ lane = 4, derive = \"aero/orwell-lanes.toml\", file = \"x.csv\" }",
    );
    assert!(
        e.contains("vehicles[0].lane_aero_tables[1]") && e.contains("either `file`"),
        "{e}"
    );
    let e = with(
        "{ lane = 4, derive = \"aero/orwell-lanes.toml\" }",
        "{ lane = 3, derive = \"aero/orwell-lanes.toml\" }",
    );
    assert_eq!(
        e,
        "aero/orwell-lanes.toml: lane 3 is neither in windward.lanes nor in leeward.lanes; lanes \
         named: 1, 4"
    );
}

#[test]
fn an_empty_bridge_key_is_named_with_the_campaign_file() {
    let e = err_text(campaign("name = \"x\"\nseed = 1\nbridge = \"\"\n"));
    assert_eq!(
        e,
        "bad.toml: key `bridge`: is empty; give the bridge geometry file, a path relative to the \
         campaign file (e.g. bridge = \"orwell.toml\")"
    );
    // From disk too, before any file is read (it used to say `: cannot read`).
    let dir = std::env::temp_dir().join(format!("wvbi-empty-bridge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("c.toml");
    std::fs::write(&file, "name = \"x\"\nseed = 1\nbridge = \"\"\n").unwrap();
    let e = wvbi_core::CampaignSources::load(&file)
        .expect_err("refused")
        .to_string();
    assert_eq!(
        e,
        format!(
            "{}: key `bridge`: is empty; give the bridge geometry file, a path relative to the \
             campaign file (e.g. bridge = \"orwell.toml\")",
            file.display()
        )
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn max_modes_zero_is_refused_with_the_allowed_values() {
    let e = err_text(campaign(&format!("{HEAD}[solver]\nmax_modes = 0\n")));
    assert_eq!(
        e,
        "bad.toml: key `solver.max_modes`: 0 keeps no mode (the bridge would not move); allowed: 1 \
         or more (default 400)"
    );
}

#[test]
fn a_vehicle_listed_twice_in_the_matrix_is_named_by_its_index() {
    let e = err_text(quick_with_matrix_vehicles(
        "[\"vehicle1\", \"vehicle2\", \"vehicle1\"]",
    ));
    assert_eq!(
        e,
        "examples/quick.toml: key `matrix.vehicles[2]`: `vehicle1` is listed twice (also \
         matrix.vehicles[0]); list each vehicle once (allowed: vehicle1, vehicle2)"
    );
}

fn quick_with_matrix_vehicles(list: &str) -> Result<Campaign, ConfigError> {
    let text = include_str!("../../examples/quick.toml").replace(
        "vehicles = [\"vehicle1\", \"vehicle2\"]",
        &format!("vehicles = {list}"),
    );
    let mut src = wvbi_core::CampaignSources::embedded_paper();
    src.campaign_name = "examples/quick.toml".into();
    src.campaign_text = text;
    src.build()
}
