//! `docs/formats.md` against the code, so that it cannot drift: the campaign keys it lists against
//! `wvbi schema campaign` (and the schema against the keys the campaign parser accepts), the columns
//! of `wvbi results --csv` and `--vc --csv` and of `wvbi simulate --out` against the headers the
//! binary writes.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeSet;

use common::{root, run};
use serde_json::Value;

fn text(o: &[u8]) -> String {
    String::from_utf8_lossy(o).to_string()
}

fn doc() -> String {
    std::fs::read_to_string(root().join("docs/formats.md")).unwrap()
}

/// The part of `doc` from the heading line starting with `heading` to the next heading of the same or
/// a higher level.
fn section<'a>(doc: &'a str, heading: &str) -> &'a str {
    let level = heading.chars().take_while(|&c| c == '#').count();
    let start = doc
        .find(&format!("\n{heading}"))
        .unwrap_or_else(|| panic!("docs/formats.md has no heading `{heading}`"));
    let body = &doc[start + 1..];
    let mut end = body.find('\n').map_or(body.len(), |i| i + 1);
    while end < body.len() {
        let line = body[end..].split('\n').next().unwrap_or("");
        let n = line.chars().take_while(|&c| c == '#').count();
        if n > 0 && n <= level && line[n..].starts_with(' ') {
            break;
        }
        end += line.len() + 1;
    }
    let end = end.min(body.len());
    &body[..end]
}

/// The names in backticks in the first cell of every table row of `s`, in order.
fn first_cells(s: &str) -> Vec<String> {
    let mut out = Vec::new();
    for l in s.lines().filter(|l| l.starts_with('|')) {
        let cell = l.split('|').nth(1).unwrap_or("");
        for (i, part) in cell.split('`').enumerate() {
            if i % 2 == 1 {
                out.push(part.to_string());
            }
        }
    }
    out
}

fn schema() -> Value {
    let o = run(&["schema", "campaign"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The keys a user writes, from the schema: sections are walked into (`wind.dt_s`), arrays of tables by
/// their items (`vehicles[].name`), and a key that is a value or a table (`matrix.records`) is listed
/// with the table's keys too.
fn schema_keys(s: &Value, prefix: &str, out: &mut Vec<String>) {
    let Some(props) = s["properties"].as_object() else {
        return;
    };
    for (k, v) in props {
        let p = format!("{prefix}{k}");
        if v.get("properties").is_some() {
            schema_keys(v, &format!("{p}."), out);
        } else if v["items"].get("properties").is_some() {
            schema_keys(&v["items"], &format!("{p}[]."), out);
        } else {
            out.push(p.clone());
            for alt in v["oneOf"].as_array().into_iter().flatten() {
                schema_keys(alt, &format!("{p}."), out);
            }
        }
    }
}

fn differences(doc: &BTreeSet<String>, code: &BTreeSet<String>, what: &str) -> Vec<String> {
    let mut d: Vec<String> = code
        .difference(doc)
        .map(|k| format!("{what} `{k}` is not in docs/formats.md"))
        .collect();
    d.extend(
        doc.difference(code)
            .map(|k| format!("docs/formats.md lists `{k}`, which is not a {what}")),
    );
    d
}

#[test]
fn every_campaign_key_of_the_schema_is_documented_and_every_documented_key_exists() {
    let doc = doc();
    let documented: BTreeSet<String> = first_cells(section(&doc, "## The campaign file"))
        .into_iter()
        .collect();
    let mut keys = Vec::new();
    schema_keys(&schema(), "", &mut keys);
    assert!(keys.len() > 70, "{keys:?}");
    assert!(keys.contains(&"matrix.records.pilot".to_string()));
    let code: BTreeSet<String> = keys.into_iter().collect();
    let d = differences(&documented, &code, "campaign key of `wvbi schema campaign`");
    assert!(d.is_empty(), "{}", d.join("\n"));
}

/// Where each table of the campaign file is, as (schema path, a campaign text with an unknown key
/// `zz_unknown` in that table). The parser's error then lists every key that table accepts.
fn unknown_key_campaigns() -> Vec<(Vec<&'static str>, String)> {
    let base = "name = \"t\"\nseed = 1\nbridge = \"b.toml\"\n";
    let vehicle = "[[vehicles]]\nname = \"v\"\nfile = \"v.toml\"\n";
    let matrix = |cases: &str, speeds: &str, records: &str, extra: &str| {
        format!(
            "[matrix]\ncases = [ {{ lane = 1, beta_deg = [90]{cases} }} ]\ngusts_m_s = [30.0]\n\
             vehicles = [\"v\"]\nspeeds = {{ from = 20, to = 40, step = 20, unit = \"mph\"{speeds} }}\n\
             records = {records}\n{extra}"
        )
    };
    let z = ", zz_unknown = 1";
    let mut v = vec![(vec![], format!("zz_unknown = 1\n{base}"))];
    for s in ["numerics", "wind", "road", "solver", "policy"] {
        v.push((vec![s], format!("{base}[{s}]\nzz_unknown = 1\n")));
    }
    v.push((
        vec!["vehicles", "[]"],
        format!("{base}{vehicle}zz_unknown = 1\n"),
    ));
    v.push((
        vec!["vehicles", "[]", "lane_aero_tables", "[]"],
        format!("{base}{vehicle}lane_aero_tables = [ {{ lane = 1{z} }} ]\n"),
    ));
    v.push((
        vec!["matrix"],
        format!("{base}{vehicle}{}", matrix("", "", "1", "zz_unknown = 1\n")),
    ));
    v.push((
        vec!["matrix", "cases", "[]"],
        format!("{base}{vehicle}{}", matrix(z, "", "1", "")),
    ));
    v.push((
        vec!["matrix", "speeds"],
        format!("{base}{vehicle}{}", matrix("", z, "1", "")),
    ));
    v.push((
        vec!["matrix", "records", "{}"],
        format!(
            "{base}{vehicle}{}",
            matrix(
                "",
                "",
                "{ pilot = 2, target_w95 = 0.1, max = 3, zz_unknown = 1 }",
                ""
            )
        ),
    ));
    v
}

/// The schema of the table at `path` (`[]`: an array's items; `{}`: the table alternative of a key
/// that is a value or a table).
fn at<'a>(schema: &'a Value, path: &[&str]) -> &'a Value {
    let mut s = schema;
    for p in path {
        s = match *p {
            "[]" => &s["items"],
            "{}" => s["oneOf"]
                .as_array()
                .and_then(|a| a.iter().find(|x| x.get("properties").is_some()))
                .unwrap(),
            k => &s["properties"][k],
        };
    }
    s
}

#[test]
fn the_schema_lists_exactly_the_keys_the_campaign_parser_accepts() {
    let schema = schema();
    let cases = unknown_key_campaigns();
    assert_eq!(cases.len(), 12);
    for (path, campaign) in cases {
        let e = wvbi_core::config::CampaignSpec::parse("t.toml", &campaign)
            .expect_err("an unknown key is refused")
            .to_string();
        let listed = e
            .split("unknown field `zz_unknown`, expected")
            .nth(1)
            .unwrap_or_else(|| panic!("{path:?}: not an unknown-field error: {e}"));
        let accepted: BTreeSet<String> = listed
            .split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_string)
            .collect();
        let in_schema: BTreeSet<String> = at(&schema, &path)["properties"]
            .as_object()
            .unwrap_or_else(|| panic!("{path:?}: no such table in the schema"))
            .keys()
            .cloned()
            .collect();
        assert_eq!(
            in_schema, accepted,
            "{path:?}: the schema's keys (left) and the parser's (right) differ"
        );
    }
}

/// The header line of a CSV output.
fn header(out: &str) -> Vec<String> {
    out.lines()
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect()
}

#[test]
fn the_results_columns_are_the_documented_ones_in_order() {
    let d = tempfile::tempdir().unwrap();
    let db = d.path().join("own.wvbi.sqlite");
    let db = db.to_str().unwrap();
    let o = common::run_own_bridge(db);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let doc = doc();
    for (args, heading) in [
        (
            &["results", "--db", db, "--csv"][..],
            "### `wvbi results --csv`",
        ),
        (
            &["results", "--db", db, "--vc", "--csv"][..],
            "### `wvbi results --vc`",
        ),
    ] {
        let o = run(args);
        assert!(o.status.success(), "{}", text(&o.stderr));
        let written = header(&text(&o.stdout));
        assert!(written.len() > 10, "{written:?}");
        assert_eq!(
            first_cells(section(&doc, heading)),
            written,
            "{heading}: docs/formats.md (left) and {args:?} (right)"
        );
    }
}

#[test]
fn the_simulate_out_columns_are_the_documented_ones_in_order() {
    let d = tempfile::tempdir().unwrap();
    let mut written: Vec<String> = Vec::new();
    // A 13-DOF vehicle (accident ratios) and a quarter car (none), each with one probe.
    for vehicle in ["vehicle1", "sprung_mass"] {
        let out = d.path().join(format!("{vehicle}.csv"));
        let o = run(&[
            "simulate",
            "--bridge",
            "examples/own-bridge/modes",
            "--vehicle",
            &format!("examples/vehicles/{vehicle}.toml"),
            "--speed-kmh",
            "80",
            "--probe-x",
            "20",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{vehicle}: {}", text(&o.stderr));
        for c in header(&std::fs::read_to_string(&out).unwrap()) {
            let c = c.replace("_at_20", "_at_X");
            if !written.contains(&c) {
                written.push(c);
            }
        }
    }
    assert!(written.contains(&"fy_4".to_string()), "{written:?}");
    assert!(written.contains(&"z_v".to_string()), "{written:?}");
    assert_eq!(
        first_cells(section(&doc(), "### `wvbi simulate --out`")),
        written,
        "docs/formats.md (left) and the headers of `wvbi simulate --out` (right)"
    );
}
