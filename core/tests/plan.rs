//! The campaign matrix of the paper and its expansion (`wvbi plan`), and invalid matrices.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use wvbi_core::plan::{plan, scenarios};
use wvbi_core::CampaignSources;

#[test]
fn paper_matrix_expands_to_the_papers_counts() {
    let c = CampaignSources::embedded_paper().build().unwrap();
    let p = plan(&c);
    // 12 angle–lane pairs × 5 gusts × 2 vehicles.
    assert_eq!(p.scenarios, 120);
    assert_eq!(p.chains, 12_000);
    // 20–80 mph in 5 mph steps.
    assert_eq!(p.speeds, 13);
    assert_eq!(p.jobs_worst_case, 156_000);
    // 6 wind groups after the §3.5 symmetry × 5 gusts × 100 records (issue 2's 3,000 wind records).
    assert_eq!(p.wind_records, 3_000);
    // Two track separations (2.2 m and 2.0 m) × 100 records.
    assert_eq!(p.road_records, 200);
    assert!(p.jobs_expected > 80_000 && p.jobs_expected < 90_000);
    assert!(p.cpu_seconds_expected > 0.0 && p.cpu_seconds_expected < p.cpu_seconds_worst_case);
    let s = scenarios(&c);
    assert_eq!(
        (s[0].beta_deg, s[0].lane, s[0].u3s, s[0].vehicle.as_str()),
        (45.0, 1, 16.83, "vehicle1")
    );
}

fn with_matrix(replace: (&str, &str)) -> String {
    let mut src = CampaignSources::embedded_paper();
    assert!(
        src.campaign_text.contains(replace.0),
        "fixture text `{}` not found",
        replace.0
    );
    src.campaign_text = src.campaign_text.replace(replace.0, replace.1);
    src.build().expect_err("must be refused").to_string()
}

#[test]
fn invalid_matrices_are_refused_with_the_key() {
    let e = with_matrix((
        "vehicles = [\"vehicle1\", \"vehicle2\"]",
        "vehicles = [\"lorry\"]",
    ));
    assert!(
        e.contains("matrix.vehicles[0]") && e.contains("allowed: vehicle1, vehicle2"),
        "{e}"
    );
    let e = with_matrix(("{ lane = 4, beta_deg", "{ lane = 7, beta_deg"));
    assert!(
        e.contains("matrix.cases[1].lane") && e.contains("allowed: 1, 2, 3, 4"),
        "{e}"
    );
    let e = with_matrix(("from = 20, to = 80", "from = 80, to = 20"));
    assert!(e.contains("matrix.speeds.to"), "{e}");
    let e = with_matrix(("unit = \"mph\"", "unit = \"knots\""));
    assert!(e.contains("mph") && e.contains("kmh"), "{e}");
    let e = with_matrix(("[90, 100, 110, 120, 130, 135]", "[90, 100, 110, 110]"));
    assert!(e.contains("listed twice"), "{e}");
    let e = with_matrix(("records = 100", "records = 0"));
    assert!(e.contains("matrix.records"), "{e}");
    let e = with_matrix(("max_attempts = 3", "max_attempts = 0"));
    assert!(e.contains("policy.max_attempts"), "{e}");
}
