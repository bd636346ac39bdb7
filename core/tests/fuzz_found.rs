//! The cases the input fuzzing (`fuzz_inputs.rs`, docs/testing.md "Fuzzed inputs") found, kept as
//! plain tests: each failed before the fix it names (a panic, a process killed for want of memory, a
//! value no format allows accepted, or an error that named no key).

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use wvbi_core::modal::beam::BeamFile;
use wvbi_core::modal::mdyn;
use wvbi_core::road::RoadTable;
use wvbi_core::CampaignSources;

fn example(rel: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `examples/own-bridge/campaign.toml` and every file it names.
fn own_bridge() -> CampaignSources {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/own-bridge/campaign.toml");
    CampaignSources::load(&p).expect("the own-bridge example loads")
}

/// The five texts of the own-bridge MDyn folder, in the order of `mdyn::FILES`.
fn own_modes() -> Vec<String> {
    mdyn::FILES
        .iter()
        .map(|f| example(&format!("own-bridge/modes/{f}")))
        .collect()
}

fn parse_mdyn(t: &[String]) -> Result<wvbi_core::modal::ModalModel, wvbi_core::ModalError> {
    mdyn::parse(
        &mdyn::MdynTexts {
            nodes: &t[0],
            modal: &t[1],
            frequencies: &t[2],
            beams: &t[3],
            vehicle_beams: &t[4],
        },
        "modes",
    )
}

/// `simply_supported.nodes` had no upper bound: a huge node count made the reader allocate without
/// limit and abort the process ("memory allocation of … bytes failed").
#[test]
fn found_beam_nodes_without_upper_bound() {
    let text =
        example("validation/yang_yau_beam.toml").replace("nodes = 501", "nodes = 4294967296");
    let e = BeamFile::parse("beam.toml", &text).expect_err("4294967296 nodes");
    assert_eq!(
        e.to_string(),
        "beam.toml: key `simply_supported.nodes`: 4294967296 is out of range; allowed: 3 to 10001"
    );
    let text = example("validation/yang_yau_beam.toml").replace("modes = 5", "modes = 0");
    let e = BeamFile::parse("beam.toml", &text).expect_err("0 modes");
    assert_eq!(
        e.to_string(),
        "beam.toml: key `simply_supported.modes`: 0 is out of range; allowed: 1 to 500"
    );
}

/// A NaN x in a `deck.height` table passed the order check (NaN compares false): the first point's
/// made the deck height's interpolation index out of bounds (a panic in
/// `stats::interp_linear_table`), another point's was accepted.
#[test]
fn found_bridge_height_table_nan_panicked() {
    let src = own_bridge();
    for (point, k) in [("[0.0, 11.0]", 0), ("[20.0, 12.0]", 1)] {
        let nan = point.replace(point.split(',').next().unwrap(), "[nan");
        let text = src.bridge_text.replace(point, &nan);
        let e = wvbi_core::Bridge::parse("bridge.toml", &text).expect_err("NaN x");
        assert_eq!(
            e.to_string(),
            format!(
                "bridge.toml: key `deck.height.points[{k}]`: [NaN, {}] is not a point; allowed: \
                 finite numbers [x, z] in m",
                if k == 0 { 11 } else { 12 }
            )
        );
    }
    // An infinite height was accepted as it is above 0.5 m.
    let text = src.bridge_text.replace("[20.0, 12.0]", "[20.0, inf]");
    let e = wvbi_core::Bridge::parse("bridge.toml", &text).expect_err("infinite z");
    assert!(
        e.to_string()
            .starts_with("bridge.toml: key `deck.height.points[1]`"),
        "{e}"
    );
}

/// A NaN end of a `wind_nodes.deck` segment passed the contiguity checks and reached the same
/// interpolation (a panic).
#[test]
fn found_wind_segment_nan_panicked() {
    let src = own_bridge();
    let text = src.bridge_text.replace("to_m = 40.0", "to_m = nan");
    let e = wvbi_core::Bridge::parse("bridge.toml", &text).expect_err("NaN to_m");
    assert_eq!(
        e.to_string(),
        "bridge.toml: key `wind_nodes.deck[0].to_m`: NaN is not a position; allowed: a finite x in m, \
         from 0 to the deck length 40 m"
    );
}

/// `wind_nodes.deck[].intervals` had no upper bound: 4 294 967 295 intervals made the reader push as
/// many wind points (the process was killed for want of memory).
#[test]
fn found_wind_intervals_without_upper_bound() {
    let src = own_bridge();
    let text = src
        .bridge_text
        .replace("intervals = 8", "intervals = 4294967295");
    let e = wvbi_core::Bridge::parse("bridge.toml", &text).expect_err("too many intervals");
    assert_eq!(
        e.to_string(),
        "bridge.toml: key `wind_nodes.deck[0].intervals`: 4294967295 makes 4294967295 deck intervals \
         in all; allowed: at most 10000 in all"
    );
    // The reference bridge's 130 intervals still read.
    wvbi_core::Bridge::parse("orwell.toml", &example("orwell.toml")).expect("reference bridge");
}

/// An infinite `deck.height.ref_x_m` was accepted (the crest curve silently became flat).
#[test]
fn found_parabola_ref_x_infinite_accepted() {
    let text = example("orwell.toml").replace("ref_x_m = 1287.0", "ref_x_m = inf");
    let e = wvbi_core::Bridge::parse("orwell.toml", &text).expect_err("infinite ref_x_m");
    assert_eq!(
        e.to_string(),
        "orwell.toml: key `deck.height.ref_x_m`: inf is out of range; allowed: -10000 to 10000"
    );
}

/// A non-finite number in an MDyn file was read: a NaN or infinite node X became a girder node (the
/// order checks compare false), and a NaN shape value was refused without its line.
#[test]
fn found_mdyn_non_finite_numbers_accepted() {
    let mut t = own_modes();
    t[0] = t[0].replace("21 40.0 0.0 0.0", "21 inf 0.0 0.0");
    let e = parse_mdyn(&t).expect_err("infinite X");
    assert_eq!(
        e.to_string(),
        "NodeInformation.txt:22: column 2: `inf` is not a finite number"
    );
    let mut t = own_modes();
    let line = t[1].lines().nth(3).unwrap().to_string();
    let bad = line.replacen("6.909830056e-04", "nan", 1);
    assert_ne!(line, bad);
    t[1] = t[1].replacen(&line, &bad, 1);
    let e = parse_mdyn(&t).expect_err("NaN shape");
    assert_eq!(
        e.to_string(),
        "ModalInformation.txt:4: column 2: `nan` is not a finite number"
    );
}

/// A road profile table took NaN and infinite elevations and positions.
#[test]
fn found_road_table_non_finite_accepted() {
    let e = RoadTable::parse("road.csv", "x, z\n0, 0\n1, nan\n").expect_err("NaN z");
    assert_eq!(
        e.to_string(),
        "road.csv:3: `1, nan`: x and z must be finite numbers (m)"
    );
    let e = RoadTable::parse("road.csv", "0 0\n1 0\ninf 0\n").expect_err("infinite x");
    assert_eq!(
        e.to_string(),
        "road.csv:3: `inf 0`: x and z must be finite numbers (m)"
    );
}

/// An empty path key (`vehicles[].file = ""`, `solver.modal_model = ""`, …) was resolved to the
/// campaign's folder: `cannot read: Is a directory` naming the folder and no key, or, for the modal
/// folder, its files looked up at the file system's root (`/NodeInformation.txt: cannot read`).
#[test]
fn found_empty_path_keys_unclear() {
    let dir = std::env::temp_dir().join(format!("wvbi-empty-paths-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = own_bridge();
    std::fs::write(dir.join("bridge.toml"), &src.bridge_text).unwrap();
    let path = dir.join("campaign.toml");
    let shown = path.display().to_string();
    for (from, to, key) in [
        ("modal_model = \"modes\"", "modal_model = \"\"", "solver.modal_model"),
        ("file = \"../vehicles/vehicle1.toml\"", "file = \"\"", "vehicles[0].file"),
        (
            "file = \"../vehicles/vehicle1.toml\"",
            "file = \"../vehicles/vehicle1.toml\"\naero_table = \" \"",
            "vehicles[0].aero_table",
        ),
        ("[solver]\n", "[solver]\ndeck_coefficients = \"\"\n", "solver.deck_coefficients"),
        ("[road]\n", "[road]\ncoherence_table = \"\"\n", "road.coherence_table"),
        (
            "file = \"../vehicles/vehicle1.toml\"",
            "file = \"../vehicles/vehicle1.toml\"\nlane_aero_tables = [{ lane = 1, derive = \"\" }]",
            "vehicles[0].lane_aero_tables[0].derive",
        ),
    ] {
        let text = src.campaign_text.replace(from, to);
        assert_ne!(text, src.campaign_text);
        std::fs::write(&path, &text).unwrap();
        let e = CampaignSources::load(&path).expect_err(key).to_string();
        assert!(e.starts_with(&format!("{shown}: key `{key}`: is empty; give ")), "{e}");
        // Built from texts (a bundle) the same.
        let mut s = own_bridge();
        s.campaign_text = text;
        let e = s.build().expect_err(key).to_string();
        assert!(e.contains(&format!(": key `{key}`: is empty; give ")), "{e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
