//! The cases the input fuzzing (`fuzz_inputs.rs`, docs/testing.md "Fuzzed inputs") found, kept as
//! plain tests: each failed before the fix it names (a panic, a process killed for want of memory, a
//! value no format allows accepted, or an error that named no key).

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use wvbi_core::modal::beam::BeamFile;

fn example(rel: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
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
