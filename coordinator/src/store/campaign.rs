//! The campaign rules every store shares: expanding a campaign's matrix into scenario and speed rows,
//! and comparing a stored campaign with a new one (only additions and policy changes are allowed; any
//! other change would alter results already computed).

use std::collections::BTreeMap;

use wvbi_core::config::matrix::{MatrixSpec, Records, SpeedUnit};
use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_core::seeds::milli;
use wvbi_core::wind::WindGroup;

use super::{ScenarioRow, SpeedRow, StoreError};

/// The name a store keeps for a ladder's unit.
pub(super) fn unit_name(m: &MatrixSpec) -> &'static str {
    match m.speeds.unit {
        SpeedUnit::Mph => "mph",
        SpeedUnit::Kmh => "kmh",
        SpeedUnit::MS => "m_s",
    }
}

/// An expanded matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Expanded {
    /// Scenarios in expansion order.
    pub scenarios: Vec<ScenarioRow>,
    /// The ladder, in the campaign's order (ascending).
    pub speeds: Vec<SpeedRow>,
    /// Records per scenario.
    pub records: u64,
    /// The ladder's unit.
    pub unit: &'static str,
}

fn refuse(c: &Campaign, reason: String) -> StoreError {
    StoreError::Campaign {
        campaign: c.spec.name.clone(),
        reason,
    }
}

/// The scenarios and speeds of a campaign's matrix, in expansion order.
pub fn expand(c: &Campaign) -> Result<Expanded, StoreError> {
    let Some(m) = &c.spec.matrix else {
        return Err(refuse(
            c,
            "the campaign has no [matrix]; `wvbi run` and `wvbi serve` need one".into(),
        ));
    };
    let mut out = Vec::new();
    for s in wvbi_core::plan::scenarios(c) {
        let g = WindGroup::of(s.beta_deg, &c.spec.wind);
        let v = c
            .vehicle(&s.vehicle)
            .map_err(|e| refuse(c, e.to_string()))?;
        out.push(ScenarioRow {
            beta_deg: s.beta_deg,
            lane: s.lane,
            u3s: s.u3s,
            wind_group_mdeg: milli(g.angle_deg),
            mirrored: g.mirrored,
            track_mm: milli(v.model.track_distance),
            vehicle: s.vehicle,
        });
    }
    use crate::scheduler::{MAX_RECORDS, MAX_SCENARIOS, MAX_SPEEDS};
    if out.len() >= MAX_SCENARIOS
        || m.speeds.values().len() >= MAX_SPEEDS
        || m.records.quota() >= MAX_RECORDS
    {
        return Err(refuse(
            c,
            format!(
                "[matrix] is too large: {} scenarios, {} speeds, {} records (allowed: fewer than {MAX_SCENARIOS}, \
                 {MAX_SPEEDS} and {MAX_RECORDS})",
                out.len(),
                m.speeds.values().len(),
                m.records.quota()
            ),
        ));
    }
    let speeds = m
        .speeds
        .values()
        .into_iter()
        .zip(m.speeds.values_m_s())
        .map(|(value, m_s)| SpeedRow {
            value,
            m_s,
            kmh: m_s * 3.6,
        })
        .collect();
    Ok(Expanded {
        scenarios: out,
        speeds,
        records: m.records.quota(),
        unit: unit_name(m),
    })
}

fn toml_diff(path: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<String>) {
    match (a, b) {
        (toml::Value::Table(x), toml::Value::Table(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => toml_diff(&p, u, v, out),
                    (Some(_), None) => out.push(format!("{p}: removed")),
                    (None, Some(_)) => out.push(format!("{p}: added")),
                    (None, None) => {}
                }
            }
        }
        _ if a != b => out.push(format!("{path}: {a} → {b}")),
        _ => {}
    }
}

fn parse_toml(name: &str, text: &str) -> Result<toml::Value, StoreError> {
    toml::from_str(text).map_err(|e| StoreError::Campaign {
        campaign: name.to_string(),
        reason: format!("not valid TOML: {e}"),
    })
}

fn parse_matrix(v: Option<toml::Value>, what: &str) -> Result<Option<MatrixSpec>, StoreError> {
    v.map(|v| {
        v.try_into::<MatrixSpec>()
            .map_err(|e| StoreError::Campaign {
                campaign: what.to_string(),
                reason: format!("[matrix]: {e}"),
            })
    })
    .transpose()
}

/// Vehicle entries by name.
fn named(v: &Option<toml::Value>) -> BTreeMap<String, toml::Value> {
    v.as_ref()
        .and_then(|v| v.as_array())
        .into_iter()
        .flatten()
        .filter_map(|e| {
            let name = e.get("name")?.as_str()?.to_string();
            Some((name, e.clone()))
        })
        .collect()
}

/// Compares a stored campaign with a new one: `Ok(changes)` lists what the new one adds (records,
/// angles, gusts, vehicles, speeds, policy); any other difference is
/// [`StoreError::CampaignChanged`] listing them all.
pub fn compare(old: &CampaignSources, new: &CampaignSources) -> Result<Vec<String>, StoreError> {
    let mut refused = Vec::new();
    let mut a = parse_toml("stored campaign", &old.campaign_text)?;
    let mut b = parse_toml(&new.campaign_name, &new.campaign_text)?;
    let take = |v: &mut toml::Value, k: &str| v.as_table_mut().and_then(|t| t.remove(k));
    let (ma, mb) = (take(&mut a, "matrix"), take(&mut b, "matrix"));
    let (pa, pb) = (take(&mut a, "policy"), take(&mut b, "policy"));
    // Vehicles may be added; a stored one must stay exactly as it was.
    let (va, vb) = (take(&mut a, "vehicles"), take(&mut b, "vehicles"));
    let (na, nb) = (named(&va), named(&vb));
    let mut added = Vec::new();
    for (name, entry) in &na {
        match nb.get(name) {
            None => refused.push(format!("vehicles: {name} removed")),
            Some(e) => toml_diff(&format!("vehicles.{name}"), entry, e, &mut refused),
        }
    }
    for name in nb.keys().filter(|n| !na.contains_key(*n)) {
        added.push(format!("vehicle entry {name}"));
    }
    toml_diff("", &a, &b, &mut refused);
    let ba = parse_toml("stored bridge", &old.bridge_text)?;
    let bb = parse_toml(&new.bridge_name, &new.bridge_text)?;
    let mut bridge = Vec::new();
    toml_diff("", &ba, &bb, &mut bridge);
    refused.extend(bridge.into_iter().map(|d| format!("bridge file: {d}")));
    compare_tables(old, new, &mut refused);
    match (
        parse_matrix(ma, "stored campaign")?,
        parse_matrix(mb, &new.campaign_name)?,
    ) {
        (Some(x), Some(y)) => compare_matrices(&x, &y, &mut added, &mut refused),
        (None, None) => {}
        _ => refused.push("matrix: added or removed".into()),
    }
    if pa != pb {
        added.push("policy changed (it changes no result)".into());
    }
    if !refused.is_empty() {
        return Err(StoreError::CampaignChanged {
            campaign: new.campaign_name.clone(),
            changes: refused,
        });
    }
    Ok(added)
}

/// Files the campaign refers to: TOML files are compared by value (comments and layout do not matter),
/// others by text.
fn compare_tables(old: &CampaignSources, new: &CampaignSources, refused: &mut Vec<String>) {
    let ta: BTreeMap<&String, &String> = old.tables.iter().map(|(n, t)| (n, t)).collect();
    let tb: BTreeMap<&String, &String> = new.tables.iter().map(|(n, t)| (n, t)).collect();
    for (n, t) in &ta {
        let Some(u) = tb.get(n) else { continue };
        if u == t {
            continue;
        }
        let same = n.ends_with(".toml")
            && matches!(
                (toml::from_str::<toml::Value>(t), toml::from_str::<toml::Value>(u)),
                (Ok(x), Ok(y)) if x == y
            );
        if !same {
            refused.push(format!("file {n}: contents changed"));
        }
    }
}

fn has_case(m: &MatrixSpec, lane: u32, beta: f64) -> bool {
    m.cases
        .iter()
        .any(|c| c.lane == lane && c.beta_deg.iter().any(|&b| milli(b) == milli(beta)))
}

/// The matrix may grow (cases, gusts, vehicles, speeds, records); nothing may go.
fn compare_matrices(
    x: &MatrixSpec,
    y: &MatrixSpec,
    added: &mut Vec<String>,
    refused: &mut Vec<String>,
) {
    for case in &x.cases {
        for &beta in &case.beta_deg {
            if !has_case(y, case.lane, beta) {
                refused.push(format!(
                    "matrix.cases: lane {} β = {beta}° removed",
                    case.lane
                ));
            }
        }
    }
    for case in &y.cases {
        for &beta in &case.beta_deg {
            if !has_case(x, case.lane, beta) {
                added.push(format!("lane {} β = {beta}°", case.lane));
            }
        }
    }
    for g in &x.gusts_m_s {
        if !y.gusts_m_s.iter().any(|h| milli(*h) == milli(*g)) {
            refused.push(format!("matrix.gusts_m_s: {g} removed"));
        }
    }
    for g in &y.gusts_m_s {
        if !x.gusts_m_s.iter().any(|h| milli(*h) == milli(*g)) {
            added.push(format!("gust U_3s = {g} m/s"));
        }
    }
    for v in &x.vehicles {
        if !y.vehicles.contains(v) {
            refused.push(format!("matrix.vehicles: {v} removed"));
        }
    }
    for v in &y.vehicles {
        if !x.vehicles.contains(v) {
            added.push(format!("vehicle {v}"));
        }
    }
    if x.speeds.unit != y.speeds.unit {
        refused.push(format!(
            "matrix.speeds.unit: {} → {}",
            unit_name(x),
            unit_name(y)
        ));
    } else {
        let ys: Vec<i64> = y.speeds.values().into_iter().map(milli).collect();
        let xs: Vec<i64> = x.speeds.values().into_iter().map(milli).collect();
        for v in x.speeds.values() {
            if !ys.contains(&milli(v)) {
                refused.push(format!("matrix.speeds: {v} {} removed", unit_name(x)));
            }
        }
        for v in y.speeds.values() {
            if !xs.contains(&milli(v)) {
                added.push(format!("speed {v} {}", unit_name(y)));
            }
        }
    }
    compare_records(&x.records, &y.records, added, refused);
}

/// Records may be added: a fixed number may grow, an adaptive design's `max` may grow, and its pilot,
/// target and rule may change (records already run are kept); a design may turn from fixed to adaptive
/// or back if the store's quota does not shrink.
fn compare_records(x: &Records, y: &Records, added: &mut Vec<String>, refused: &mut Vec<String>) {
    let (qx, qy) = (x.quota(), y.quota());
    let field = if y.adaptive().is_some() {
        "matrix.records.max"
    } else {
        "matrix.records"
    };
    if qy < qx {
        refused.push(format!(
            "{field}: {qx} → {qy} (records can only be added; the store holds {qx} per scenario)"
        ));
    } else if qy > qx {
        added.push(format!("records {qx} → {qy}"));
    }
    match (x.adaptive(), y.adaptive()) {
        (None, None) => {}
        (Some(a), Some(b)) => {
            let mut what = Vec::new();
            if a.pilot != b.pilot {
                what.push(format!("pilot {} → {}", a.pilot, b.pilot));
            }
            if a.target_w95.to_bits() != b.target_w95.to_bits() {
                what.push(format!("target Ŵ95 {} → {}", a.target_w95, b.target_w95));
            }
            if a.rule != b.rule {
                let name =
                    |r| serde_json::to_value(r).map_or_else(|_| String::new(), |v| v.to_string());
                what.push(format!("rule {} → {}", name(a.rule), name(b.rule)));
            }
            if !what.is_empty() {
                added.push(format!(
                    "adaptive records: {} (records already run are kept)",
                    what.join(", ")
                ));
            }
        }
        (None, Some(b)) => added.push(format!(
            "records made adaptive (pilot {}, target Ŵ95 {}, max {})",
            b.pilot, b.target_w95, b.max
        )),
        (Some(_), None) => added.push(format!("records made fixed ({qy})")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wvbi_core::config::CampaignSources;

    fn paper() -> CampaignSources {
        CampaignSources::embedded_paper()
    }

    #[test]
    fn same_contents_from_another_directory_hash_alike() {
        let a = paper();
        let mut b = paper();
        b.campaign_name = "/elsewhere/paper.toml".into();
        b.bridge_name = "/elsewhere/orwell.toml".into();
        assert_eq!(a.content_hash(), b.content_hash());
        b.campaign_text.push_str("\n# a comment\n");
        assert_ne!(a.content_hash(), b.content_hash());
        // A comment changes the hash but not the campaign: comparing finds nothing to refuse.
        assert_eq!(compare(&a, &b).unwrap(), Vec::<String>::new());
    }

    #[test]
    fn adaptive_records_may_grow_and_change_target_but_never_shrink() {
        let with = |records: &str| {
            let mut c = paper();
            c.campaign_text = c
                .campaign_text
                .replace("records = 100", &format!("records = {records}"));
            c
        };
        let a = with("{ pilot = 10, target_w95 = 0.15, max = 100 }");
        assert_eq!(compare(&a, &a).unwrap(), Vec::<String>::new());
        // A larger max adds records; another target or pilot is allowed and said.
        let added = compare(&a, &with("{ pilot = 10, target_w95 = 0.15, max = 150 }")).unwrap();
        assert_eq!(added, ["records 100 → 150"]);
        let added = compare(&a, &with("{ pilot = 12, target_w95 = 0.1, max = 100 }")).unwrap();
        assert!(
            added.len() == 1 && added[0].contains("target Ŵ95 0.15 → 0.1"),
            "{added:?}"
        );
        // Fixed to adaptive and back, with the quota kept.
        let added = compare(&paper(), &a).unwrap();
        assert!(added[0].starts_with("records made adaptive"), "{added:?}");
        let added = compare(&a, &with("100")).unwrap();
        assert_eq!(added, ["records made fixed (100)"]);
        // A smaller max would drop records the store holds.
        let err = compare(&a, &with("{ pilot = 10, target_w95 = 0.15, max = 50 }"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("matrix.records.max: 100 → 50"), "{err}");
        let err = compare(&a, &with("30")).unwrap_err().to_string();
        assert!(err.contains("matrix.records: 100 → 30"), "{err}");
    }

    #[test]
    fn additions_extend_and_other_changes_are_listed() {
        let old = paper();
        let mut new = paper();
        new.campaign_text = new
            .campaign_text
            .replace("records = 100", "records = 120")
            .replace(
                "gusts_m_s = [16.83, 22.21, 28.16, 34.13, 39.27]",
                "gusts_m_s = [16.83, 22.21, 28.16, 34.13, 39.27, 45.0]",
            )
            .replace(
                "[matrix]",
                "[[vehicles]]\nname = \"vehicle3\"\nfile = \"vehicles/vehicle1.toml\"\n\n[matrix]",
            );
        let added = compare(&old, &new).unwrap();
        assert!(
            added.contains(&"records 100 → 120".to_string()),
            "{added:?}"
        );
        assert!(
            added.contains(&"gust U_3s = 45 m/s".to_string()),
            "{added:?}"
        );
        assert!(
            added.contains(&"vehicle entry vehicle3".to_string()),
            "{added:?}"
        );

        let mut bad = paper();
        bad.campaign_text = bad
            .campaign_text
            .replace("seed = 20260101", "seed = 1")
            .replace("records = 100", "records = 50")
            .replace(
                "vehicles = [\"vehicle1\", \"vehicle2\"]",
                "vehicles = [\"vehicle1\"]",
            );
        bad.bridge_text = format!("surveyed = 2026\n{}", bad.bridge_text);
        let err = compare(&old, &bad).unwrap_err().to_string();
        assert!(err.contains("seed: 20260101 → 1"), "{err}");
        assert!(err.contains("matrix.records: 100 → 50"), "{err}");
        assert!(err.contains("matrix.vehicles: vehicle2 removed"), "{err}");
        assert!(err.contains("bridge file: surveyed: added"), "{err}");
        // A changed table file is named.
        let mut t = paper();
        t.tables[0].1.push_str("\n# changed\n");
        let mut t2 = t.clone();
        t2.tables[0].1 = t2.tables[0].1.replace("# changed", "mass_kg_extra = 1");
        let err = compare(&t, &t2).unwrap_err().to_string();
        assert!(
            err.contains(&format!("file {}: contents changed", t.tables[0].0)),
            "{err}"
        );
    }

    #[test]
    fn a_lease_order_is_a_policy_change() {
        let old = paper();
        let mut new = paper();
        new.campaign_text = new.campaign_text.replacen(
            "max_attempts = 3",
            "max_attempts = 3\nlease_order = \"records-first\"",
            1,
        );
        assert_ne!(new.campaign_text, old.campaign_text);
        assert_eq!(
            compare(&old, &new).unwrap(),
            vec!["policy changed (it changes no result)".to_string()]
        );
        // Naming the default changes nothing the scheduler sees.
        assert_eq!(
            new.build().unwrap().spec.policy,
            old.build().unwrap().spec.policy
        );
    }

    #[test]
    fn a_changed_assessment_window_is_refused() {
        use wvbi_core::solver::AssessWindow;
        let old = paper();
        assert_eq!(old.build().unwrap().spec.solver.assess, AssessWindow::Deck);
        let mut new = paper();
        new.campaign_text =
            new.campaign_text
                .replacen("assess = \"deck\"", "assess = \"crossing\"", 1);
        assert_eq!(
            new.build().unwrap().spec.solver.assess,
            AssessWindow::Crossing
        );
        let err = compare(&old, &new).unwrap_err().to_string();
        assert!(
            err.contains("solver.assess: \"deck\" → \"crossing\""),
            "{err}"
        );
        // Stored without the key (the default), then named: refused like any other [solver] key.
        let mut bare = paper();
        bare.campaign_text = bare.campaign_text.replacen("assess = \"deck\"", "", 1);
        let err = compare(&bare, &new).unwrap_err().to_string();
        assert!(err.contains("solver.assess: added"), "{err}");
    }
}
