//! Shared fixtures: a small bridge (so that statistical tests run in seconds) and the paper's files.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]
#![allow(dead_code)]

use wvbi_core::Campaign;

pub const SMALL_BRIDGE: &str = r#"
name = "small"
[deck]
spans_m = [60, 120, 60]
barrier_height_m = 1.7
[deck.height]
kind = "parabola"
crest_x_m = 120.0
crest_z_m = 40.0
ref_x_m = 240.0
ref_z_m = 30.0
[[girders]]
name = "south"
y_m = -7.0
width_m = 12.0
[[girders]]
name = "north"
y_m = 7.0
width_m = 12.0
[[lanes]]
id = 1
girder = "south"
offset_m = -2.0
direction = "westbound"
[[lanes]]
id = 4
girder = "north"
offset_m = 2.0
direction = "eastbound"
[wind_nodes]
deck = [ { from_m = 0.0, to_m = 60.0, intervals = 4 }, { from_m = 60.0, to_m = 180.0, intervals = 12 }, { from_m = 180.0, to_m = 240.0, intervals = 4 } ]
platform_offsets_m = [30, 60]
"#;

pub fn small_campaign(extra: &str) -> Campaign {
    let text = format!("name = \"small\"\nseed = 11\nbridge = \"small.toml\"\n{extra}");
    Campaign::from_texts("small-campaign.toml", &text, "small.toml", SMALL_BRIDGE)
        .expect("valid test campaign")
}

pub fn paper_campaign() -> Campaign {
    wvbi_core::CampaignSources::embedded_paper()
        .build()
        .expect("paper campaign parses")
}

/// FNV-1a over the bits of a slice: a stable fingerprint for determinism tests.
pub fn fingerprint<T: Copy + Into<f64>>(data: &[T]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in data {
        for b in (*v).into().to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x100_0000_01b3);
        }
    }
    h
}
