//! The checks between a campaign's files (`wvbi_core::check`, run by `wvbi check`, `plan`, `run` and
//! `serve`): each rule with the text it reports.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use wvbi_core::check::{check, CheckReport, Severity};
use wvbi_core::modal::{beam, native};
use wvbi_core::CampaignSources;

/// A one-span bridge of `span` m with the given girders (`name y`), one lane on the first.
fn bridge(span: f64, girders: &[(&str, f64)]) -> String {
    let mut s = format!(
        "name = \"own\"\n[deck]\nspans_m = [{span}]\nbarrier_height_m = 1.0\n[deck.height]\n\
         kind = \"table\"\npoints = [[0.0, 10.0]]\n"
    );
    for (n, y) in girders {
        s += &format!("[[girders]]\nname = \"{n}\"\ny_m = {y}\nwidth_m = 10.0\n");
    }
    s += &format!(
        "[[lanes]]\nid = 1\ngirder = \"{}\"\noffset_m = 0.0\ndirection = \"eastbound\"\n\
         [wind_nodes]\ndeck = [ {{ from_m = 0.0, to_m = {span}, intervals = 6 }} ]\n\
         platform_offsets_m = [25, 50]\n",
        girders[0].0
    );
    s
}

fn campaign_text(extra: &str) -> String {
    format!(
        "name = \"own\"\nseed = 1\nbridge = \"own.toml\"\n[road]\napproach_m = 50.0\nrunout_m = 20.0\n\
         [solver]\n{extra}"
    )
}

/// A campaign on `bridge` with a simply supported beam of length `beam_l` as its native modal file.
fn sources(bridge: String, beam_l: f64, extra: &str) -> CampaignSources {
    let m = beam::simply_supported(beam_l, 1e10, 1e4, 3, 0.01, 11);
    CampaignSources {
        campaign_name: "own-campaign.toml".into(),
        campaign_text: campaign_text(&format!("modal_model = \"modes.json\"\n{extra}")),
        bridge_name: "own.toml".into(),
        bridge_text: bridge,
        tables: vec![("modes.json".into(), native::to_json(&m))],
    }
}

fn report(src: &CampaignSources) -> CheckReport {
    check(src, &src.build().expect("the campaign builds"))
}

fn messages(r: &CheckReport, s: Severity) -> Vec<String> {
    r.of(s).map(|f| f.message.clone()).collect()
}

#[test]
fn a_matching_modal_model_is_ok() {
    let r = report(&sources(bridge(60.0, &[("beam", 0.0)]), 60.0, ""));
    assert!(r.error_text().is_none(), "{:?}", r.findings);
    assert_eq!(r.of(Severity::Warning).count(), 0, "{:?}", r.findings);
}

#[test]
fn a_modal_model_shorter_than_the_bridge_names_both_files_and_lengths() {
    let r = report(&sources(bridge(60.0, &[("beam", 0.0)]), 40.0, ""));
    assert_eq!(
        messages(&r, Severity::Error),
        vec![
            "modal file modes.json: girder `beam` runs from x = 0 to 40 m (40 m long), but the deck of \
             the bridge file own.toml is 60 m long (deck.spans_m = [60]); the modal girders must run \
             from x = 0 to 60 m"
                .to_string()
        ]
    );
    // The simply supported beam also says where its supports are.
    assert_eq!(
        messages(&r, Severity::Warning),
        vec![
            "modal file modes.json: supports at x = 0, 40 m, but the piers of own.toml are at x = 0, \
             60 m (span names in reports follow the modal model's)"
                .to_string()
        ]
    );
}

#[test]
fn a_bridge_without_structure_or_modal_model_is_refused_by_name() {
    let src = CampaignSources {
        campaign_name: "own-campaign.toml".into(),
        campaign_text: campaign_text(""),
        bridge_name: "own.toml".into(),
        bridge_text: bridge(60.0, &[("beam", 0.0)]),
        tables: vec![],
    };
    let r = report(&src);
    let e = messages(&r, Severity::Error);
    assert_eq!(
        e[0],
        "own-campaign.toml: the bridge file own.toml has no [structure] section and the campaign \
         gives no solver.modal_model, so the reference (Orwell) bridge's structure would be used on \
         this geometry (haunches at P9 and P10, restraint at P8–P14); give solver.modal_model (a \
         native .json modal file or an MDyn/ABAQUS modal folder, relative to the campaign file) or a \
         [structure] section in own.toml"
    );
    // ... and what the reference structure then does on it is reported too (the run-time error).
    assert!(
        e.iter().any(|m| m.contains("structure.haunch.piers")),
        "{e:?}"
    );
}

#[test]
fn modal_girder_names_that_do_not_match_are_reported_with_the_mapping() {
    // One modal girder, one bridge girder: the only mapping, said as ok.
    let r = report(&sources(bridge(60.0, &[("deck", 0.0)]), 60.0, ""));
    assert!(r.error_text().is_none());
    let f = r
        .findings
        .iter()
        .find(|f| f.item == "girders and lanes")
        .unwrap();
    assert_eq!(f.severity, Severity::Ok);
    assert_eq!(
        f.message,
        "lane 1 (girder `deck` of own.toml) → modal girder `beam`; the modal model has one girder \
         (`beam`), the bridge file one (`deck`): the names differ but the mapping is the only one \
         possible"
    );
    // Two bridge girders on a one-girder modal model: no mapping. Lane 1 is not in a matrix here, so a
    // warning (it cannot be simulated) ...
    let two = bridge(60.0, &[("south", -5.0), ("north", 5.0)]);
    let unmapped = "modal file modes.json has girders `beam` and own.toml has girders `south`, \
                    `north`: no modal girder is named like the bridge girder of lane 1. Mapping: lane \
                    1 (girder `south` of own.toml) → no modal girder";
    let r = report(&sources(two.clone(), 60.0, ""));
    assert_eq!(
        messages(&r, Severity::Warning),
        vec![format!(
            "{unmapped}; the matrix does not run it, but `wvbi simulate` would refuse it; name the \
             modal girders like the bridge file's if they are meant to run"
        )]
    );
    // ... and an error when the matrix runs it; the job itself refuses the lane too.
    let src = sources(
        two,
        60.0,
        &format!("[[vehicles]]\nname = \"v\"\nfile = \"v.toml\"\n{MATRIX}"),
    );
    let src = with_vehicle(src);
    let c = src.build().unwrap();
    assert_eq!(
        check(&src, &c).error_text().unwrap(),
        format!(
            "{unmapped}; the matrix runs it there, so name the modal girders like the bridge file's"
        )
    );
    let modal = wvbi_core::job::campaign_modal_model(&c).unwrap();
    assert_eq!(
        wvbi_core::job::lane_girder(&c, &modal, 1)
            .unwrap_err()
            .to_string(),
        "lane: 1 (on girder `south` of own.toml, which no modal girder is named like) is not \
         allowed; allowed: lanes on the modal girders `beam`"
    );
}

/// A one-lane matrix on lane 1 for the vehicle `v`.
const MATRIX: &str = "[matrix]\ncases = [ { lane = 1, beta_deg = [90] } ]\ngusts_m_s = [30.0]\n\
                      vehicles = [\"v\"]\nspeeds = { from = 20, to = 40, step = 20, unit = \"mph\" }\n\
                      records = 1\n";

/// The sources with vehicle 1 of the paper as `v.toml`.
fn with_vehicle(mut src: CampaignSources) -> CampaignSources {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let text = std::fs::read_to_string(root.join("vehicles/vehicle1.toml")).unwrap();
    src.tables.push(("v.toml".into(), text));
    src
}

/// The own-bridge example (an MDyn/ABAQUS folder on a one-girder bridge file), with `edit` applied
/// to its bridge file's text and `extra` added to its `[solver]` section.
fn own_bridge(edit: impl Fn(String) -> String, extra: &str) -> CampaignSources {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/own-bridge/campaign.toml");
    let mut src = CampaignSources::load(&path).unwrap();
    src.campaign_name = "examples/own-bridge/campaign.toml".into();
    src.bridge_name = "examples/own-bridge/bridge.toml".into();
    src.bridge_text = edit(src.bridge_text);
    src.campaign_text = src
        .campaign_text
        .replace("[solver]\n", &format!("[solver]\n{extra}"));
    src
}

/// A second girder `north` in the own-bridge file, lane 2 moved onto it.
fn two_girders(b: String) -> String {
    b.replace(
        "[[lanes]]\nid = 1",
        "[[girders]]\nname = \"north\"\ny_m = 8.0\nwidth_m = 10.0\n\n[[lanes]]\nid = 1",
    )
    .replace("id = 2\ngirder = \"deck\"", "id = 2\ngirder = \"north\"")
}

#[test]
fn an_mdyn_folder_is_the_girder_of_a_one_girder_bridge_file() {
    let src = own_bridge(|b| b, "");
    let c = src.build().unwrap();
    assert_eq!(c.modal_folder_girder(), "deck");
    let modal = wvbi_core::job::campaign_modal_model(&c).unwrap();
    assert_eq!(modal.girders.len(), 1);
    assert_eq!(modal.girders[0].name, "deck");
    let r = check(&src, &c);
    assert_eq!(r.of(Severity::Warning).count(), 0, "{:?}", r.findings);
    let f = r
        .findings
        .iter()
        .find(|f| f.item == "girders and lanes")
        .unwrap();
    assert_eq!(
        (f.severity, f.message.as_str()),
        (
            Severity::Ok,
            "lane 1 (girder `deck` of examples/own-bridge/bridge.toml) → modal girder `deck`; lane 2 \
             (girder `deck` of examples/own-bridge/bridge.toml) → modal girder `deck`; the folder's \
             one girder (its vehicle path) is the bridge file's only girder `deck`"
        )
    );
}

#[test]
fn an_mdyn_folder_on_several_girders_needs_solver_modal_girder() {
    let bf = "examples/own-bridge/bridge.toml";
    let cf = "examples/own-bridge/campaign.toml";
    let e = own_bridge(two_girders, "").build().unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{cf}: key `solver.modal_girder`: is needed: the MDyn/ABAQUS modal folder modes models one \
             girder (its vehicle path) and the bridge file {bf} has 2 girders; name the one it models \
             (allowed: `deck`, `north`)"
        )
    );
    let e = own_bridge(two_girders, "modal_girder = \"west\"\n")
        .build()
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "{cf}: key `solver.modal_girder`: `west` is not a girder of the bridge file {bf}; \
             allowed: `deck`, `north`"
        )
    );
    // Named: the folder is girder `north`, which carries lane 2 of the matrix; lane 1 (on `deck`,
    // not in the matrix) has no modal girder: a warning.
    let src = own_bridge(two_girders, "modal_girder = \"north\"\n");
    let c = src.build().unwrap();
    let modal = wvbi_core::job::campaign_modal_model(&c).unwrap();
    assert_eq!(modal.girders[0].name, "north");
    assert_eq!(wvbi_core::job::lane_girder(&c, &modal, 2).unwrap(), 0);
    let r = check(&src, &c);
    assert!(r.error_text().is_none(), "{:?}", r.findings);
    let w = messages(&r, Severity::Warning);
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(
        w[0].ends_with(
            "lane 2 (girder `north` of examples/own-bridge/bridge.toml) → modal girder `north`; the \
             matrix does not run it, but `wvbi simulate` would refuse it; set solver.modal_girder to \
             the bridge girder the folder models if they are meant to run"
        ),
        "{w:?}"
    );
    // A native modal file with solver.modal_girder: refused (the file names its girders).
    let e = sources(
        bridge(60.0, &[("beam", 0.0)]),
        60.0,
        "modal_girder = \"beam\"\n",
    )
    .build()
    .unwrap_err()
    .to_string();
    assert_eq!(
        e,
        "own-campaign.toml: key `solver.modal_girder`: is only for an MDyn/ABAQUS modal folder as \
         solver.modal_model; a native modal file and the bridge file's FE model name their girders \
         themselves (leave the key out)"
    );
}

#[test]
fn a_mode_cap_below_every_mode_is_an_error() {
    let r = report(&sources(
        bridge(60.0, &[("beam", 0.0)]),
        60.0,
        "mode_cap_hz = 0.01\n",
    ));
    let e = messages(&r, Severity::Error);
    assert_eq!(e.len(), 1, "{e:?}");
    assert!(
        e[0].starts_with(
            "modal file modes.json: none of its 3 modes is at or below solver.mode_cap_hz = 0.01 Hz"
        ),
        "{e:?}"
    );
}

#[test]
fn a_deck_table_that_does_not_straddle_zero_is_refused() {
    let mut src = sources(
        bridge(60.0, &[("beam", 0.0)]),
        60.0,
        "deck_coefficients = \"deck.csv\"\n",
    );
    src.tables.push((
        "deck.csv".into(),
        "alpha_deg,C_D,C_L,C_M\n0,1,0.1,0.01\n5,1.1,0.3,0.02\n".into(),
    ));
    assert_eq!(
        report(&src).error_text().unwrap(),
        "deck.csv: alpha_deg covers 0 to 5°; the deck loads read C and dC/dα at α = 0°, so the table \
         needs rows on both sides of 0 (allowed: first alpha_deg < 0 < last alpha_deg)"
    );
}

#[test]
fn platform_points_short_of_the_approach_are_a_warning() {
    let mut src = sources(bridge(60.0, &[("beam", 0.0)]), 60.0, "");
    src.campaign_text = src
        .campaign_text
        .replace("approach_m = 50.0", "approach_m = 80.0");
    assert_eq!(
        messages(&report(&src), Severity::Warning),
        vec![
            "the farthest approach-platform point of own.toml is 50 m beyond the abutments \
             (wind_nodes.platform_offsets_m), but the vehicle drives road.approach_m = 80 m before the \
             deck and road.runout_m = 20 m after it; beyond 50 m it sees the wind of that point"
                .to_string()
        ]
    );
}

#[test]
fn the_example_campaigns_pass() {
    for f in ["quick.toml", "paper.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../examples")
            .join(f);
        let src = CampaignSources::load(&path).unwrap();
        let r = report(&src);
        assert!(r.error_text().is_none(), "{f}: {:?}", r.findings);
        assert_eq!(r.of(Severity::Warning).count(), 0, "{f}: {:?}", r.findings);
    }
}
