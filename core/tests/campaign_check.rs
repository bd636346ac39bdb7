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
        "lane 1 (girder `deck` of own.toml) → modal girder `beam` (fallback: girder 0); the modal \
         model has one girder (`beam`), the bridge file one (`deck`): the names differ but the \
         mapping is the only one possible"
    );
    // Two bridge girders on a one-girder modal model: a warning with the mapping.
    let r = report(&sources(
        bridge(60.0, &[("south", -5.0), ("north", 5.0)]),
        60.0,
        "",
    ));
    assert_eq!(
        messages(&r, Severity::Warning),
        vec![
            "modal file modes.json has girders `beam` and own.toml has girders `south`, `north`: no \
             modal girder is named like the bridge girder of lane 1, which therefore runs on modal \
             girder 0 (`beam`). Mapping: lane 1 (girder `south` of own.toml) → modal girder `beam` \
             (fallback: girder 0). Name the modal girders like the bridge file's if that is not what \
             you mean"
                .to_string()
        ]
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
