//! `wvbi schema campaign`: a JSON Schema (draft 2020-12) of the campaign file, for editors and
//! checkers (a TOML campaign is the same tree as JSON; taplo and Even Better TOML read such schemas).
//!
//! The schema is built here from the config types of `wvbi_core::config`: every section's keys and
//! their defaults come from serialising the section's `Default` (so a key added to a section with a
//! default appears by itself), the allowed values of the enumerated keys and the sections without
//! defaults (`[[vehicles]]`, `[matrix]`) are written out, and a test checks that every key the parser
//! writes for the example campaigns is in the schema and that every key of the schema is one the
//! parser knows.

use serde_json::{json, Map, Value};
use wvbi_core::config::matrix::PolicySpec;
use wvbi_core::config::solver::SolverSection;
use wvbi_core::config::{RoadSettings, WindSettings};

/// Allowed string values of the enumerated keys, by section and key.
const ENUMS: &[(&str, &str, &[&str])] = &[
    ("numerics", "kernels", &["native", "portable"]),
    ("wind", "variance", &["discrete", "nominal"]),
    ("road", "class", &["A", "B", "C", "D", "E", "F", "G", "H"]),
    ("road", "coherence", &["isotropic", "none", "full", "table"]),
    ("solver", "road_rate", &["step", "slope"]),
    ("solver", "skew_rule", &["cosine", "full"]),
    ("solver", "assess", &["deck", "crossing"]),
    ("policy", "lease_order", &["records-first"]),
];

/// Keys whose default is absent (null), with their type and meaning.
const OPTIONAL: &[(&str, &str, &str, &str)] = &[
    (
        "road",
        "gd_n0",
        "number",
        "Overrides the road class's G_d(n0), m³.",
    ),
    (
        "road",
        "coherence_table",
        "string",
        "CSV (n [cycles/m], γ) for coherence = \"table\", relative to the campaign file.",
    ),
    (
        "solver",
        "deck_coefficients",
        "string",
        "Deck coefficient CSV (alpha_deg, C_D, C_L, C_M); default: the shipped generic box-girder set.",
    ),
    (
        "solver",
        "modal_model",
        "string",
        "A native modal file (`wvbi bridge build` output) or an MDyn/ABAQUS modal folder instead of the bridge file's FE model, relative to the campaign file.",
    ),
    (
        "solver",
        "modal_girder",
        "string",
        "The bridge girder an MDyn/ABAQUS modal folder's one girder models (only with a folder; needed when the bridge file has several girders).",
    ),
];

/// One-line meanings of section keys (the rest are described in examples/paper.toml and docs/).
const DESCRIPTIONS: &[(&str, &str, &str)] = &[
    ("wind", "dt_s", "Time step of the wind records, s."),
    (
        "wind",
        "df_hz",
        "Frequency step Δf, Hz; the record repeats every 1/Δf s.",
    ),
    ("wind", "f_max_hz", "Band limit: no harmonics above it, Hz."),
    (
        "wind",
        "gust_factor",
        "Nominal U_3s / U_b turning a gust level into U_b.",
    ),
    (
        "wind",
        "symmetric_records",
        "β and 180° − β share wind records (paper §3.5).",
    ),
    (
        "road",
        "dx_m",
        "Grid spacing of the synthesised profile, m.",
    ),
    ("road", "approach_m", "Approach before the deck, m."),
    ("road", "runout_m", "Run-out after the deck, m."),
    ("solver", "dt_s", "Time step of the integration, s."),
    (
        "solver",
        "friction",
        "Tyre–pavement friction coefficient μ_c.",
    ),
    (
        "solver",
        "mode_cap_hz",
        "Modes above this frequency are dropped, Hz.",
    ),
    (
        "solver",
        "max_modes",
        "At most this many modes (lowest first).",
    ),
    (
        "solver",
        "tyre_patch_m",
        "Tyre contact patch the road is averaged over, m (0 = off).",
    ),
    (
        "policy",
        "stop_at_first_accident",
        "Run the next speed only after a safe one (the paper's procedure).",
    ),
    (
        "policy",
        "lease_s",
        "How long a worker holds a leased job before it returns to the queue, s.",
    ),
    (
        "policy",
        "max_attempts",
        "Attempts before a failing job is parked as failed.",
    ),
];

/// The JSON Schema of a value's type, from the value itself (a default).
fn schema_of_value(v: &Value) -> Value {
    match v {
        Value::Bool(_) => json!({ "type": "boolean" }),
        Value::Number(n) if n.is_u64() => json!({ "type": "integer", "minimum": 0 }),
        Value::Number(_) => json!({ "type": "number" }),
        Value::String(_) => json!({ "type": "string" }),
        Value::Array(a) => json!({
            "type": "array",
            "items": a.first().map_or(json!({}), schema_of_value),
            "minItems": a.len(),
            "maxItems": a.len(),
        }),
        Value::Object(_) | Value::Null => json!({}),
    }
}

/// The schema of a section with defaults: every key of `defaults`, typed by its default value.
fn section(name: &str, about: &str, defaults: Value) -> Value {
    let mut props = Map::new();
    if let Value::Object(keys) = defaults {
        for (k, d) in keys {
            let mut s = match OPTIONAL.iter().find(|o| o.0 == name && o.1 == k) {
                Some(o) => json!({ "type": o.2, "description": o.3 }),
                None => schema_of_value(&d),
            };
            if let Some(e) = ENUMS.iter().find(|e| e.0 == name && e.1 == k) {
                s = json!({ "type": "string", "enum": e.2 });
            }
            if let Some(d) = DESCRIPTIONS.iter().find(|e| e.0 == name && e.1 == k) {
                s["description"] = json!(d.2);
            }
            if !d.is_null() {
                s["default"] = d;
            }
            props.insert(k, s);
        }
    }
    json!({
        "type": "object",
        "description": about,
        "additionalProperties": false,
        "properties": props,
    })
}

fn to_value<T: serde::Serialize>(t: &T) -> Value {
    serde_json::to_value(t).unwrap_or(Value::Null)
}

/// The campaign file's JSON Schema.
pub fn campaign() -> Value {
    let vehicles = json!({
        "type": "array",
        "description": "[[vehicles]]: the campaign's vehicles.",
        "items": {
            "type": "object",
            "additionalProperties": false,
            "required": ["name", "file"],
            "properties": {
                "name": { "type": "string", "description": "The vehicle's name in [matrix] vehicles and in the results." },
                "file": { "type": "string", "description": "Vehicle TOML file, relative to the campaign file." },
                "aero_table": { "type": "string", "description": "Aerodynamic coefficient CSV for every lane (psi_deg, C_D, C_S, C_L, C_Y, C_P, C_R); default: the shipped generic high-sided table (a labelled substitute)." },
                "lane_aero_tables": {
                    "type": "array",
                    "description": "Per-lane tables overriding aero_table on their lane: { lane, file } or { lane, derive }.",
                    "items": {
                        "type": "object",
                        "additionalProperties": false,
                        "required": ["lane"],
                        "properties": {
                            "lane": { "type": "integer", "minimum": 1 },
                            "file": { "type": "string", "description": "A measured lane CSV." },
                            "derive": { "type": "string", "description": "A lane derivation file (docs/inputs.md)." }
                        },
                        "oneOf": [ { "required": ["file"] }, { "required": ["derive"] } ]
                    }
                }
            }
        }
    });
    let matrix = json!({
        "type": "object",
        "description": "The campaign matrix (paper §3.5): which wind angles on which lanes, gust levels, vehicles, the speed ladder and the records.",
        "additionalProperties": false,
        "required": ["cases", "gusts_m_s", "vehicles", "speeds", "records"],
        "properties": {
            "cases": {
                "type": "array",
                "description": "Wind angles simulated on each lane.",
                "items": {
                    "type": "object",
                    "additionalProperties": false,
                    "required": ["lane", "beta_deg"],
                    "properties": {
                        "lane": { "type": "integer", "minimum": 1, "description": "A lane of the bridge file." },
                        "beta_deg": { "description": "Wind incidence angles β, degrees (90 = crosswind).", "type": "array", "items": { "type": "number" }, "minItems": 1 }
                    }
                }
            },
            "gusts_m_s": { "description": "Nominal 3-s gust levels U_3s, m/s.", "type": "array", "items": { "type": "number" }, "minItems": 1 },
            "vehicles": { "type": "array", "items": { "type": "string" }, "minItems": 1, "description": "Names from [[vehicles]]." },
            "speeds": {
                "type": "object",
                "description": "The driving-speed ladder from, from + step, …, to (inclusive).",
                "additionalProperties": false,
                "required": ["from", "to", "step", "unit"],
                "properties": {
                    "from": { "type": "number" },
                    "to": { "type": "number" },
                    "step": { "type": "number", "exclusiveMinimum": 0 },
                    "unit": { "type": "string", "enum": ["mph", "kmh", "m_s"] }
                }
            },
            "records": {
                "description": "Records per scenario: a number, or an adaptive design { pilot, target_w95, max [, rule] } (docs/physics.md §8.5).",
                "oneOf": [
                    { "type": "integer", "minimum": 1, "maximum": 1_000_000 },
                    {
                        "type": "object",
                        "additionalProperties": false,
                        "required": ["pilot", "target_w95", "max"],
                        "properties": {
                            "pilot": { "type": "integer", "minimum": 2, "description": "Records every scenario runs first." },
                            "target_w95": { "type": "number", "exclusiveMinimum": 0, "description": "The normalised 95 % width Ŵ95 a scenario is run to (the paper's 0.15)." },
                            "max": { "type": "integer", "minimum": 2, "description": "Records a scenario never goes beyond." },
                            "rule": { "type": "string", "enum": ["eq9", "printed-eq10"], "default": "eq9" }
                        }
                    }
                ]
            }
        }
    });
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://example.invalid/wvbi/campaign.schema.json",
        "title": "wvbi campaign file",
        "description": "A wind–vehicle–bridge interaction campaign (TOML). Every section but [matrix] \
            has the paper's values as defaults; examples/paper.toml writes them all out. Generated by \
            `wvbi schema campaign`.",
        "type": "object",
        "additionalProperties": false,
        "required": ["name", "seed", "bridge"],
        "properties": {
            "name": { "type": "string", "description": "Campaign name; the default database is <name>.wvbi.sqlite in the current directory." },
            "seed": { "type": "integer", "minimum": 0, "description": "Campaign seed: every stochastic record is a pure function of it and of the record's key values." },
            "bridge": { "type": "string", "description": "The bridge geometry file, relative to the campaign file." },
            "numerics": section("numerics", "How numbers are computed, not what: \"native\" FFT kernels (run-time SIMD) or \"portable\" (the same bits on every CPU).", to_value(&wvbi_core::config::Numerics::default())),
            "wind": section("wind", "Turbulent wind parameters (paper §3.2; docs/physics.md §1).", to_value(&WindSettings::default())),
            "road": section("road", "Pavement parameters (paper §3.3; docs/physics.md §2).", to_value(&RoadSettings::default())),
            "solver": section("solver", "Integration, loads and the bridge's modal model (paper §3.4–3.5; docs/solver.md).", to_value(&SolverSection::default())),
            "vehicles": vehicles,
            "matrix": matrix,
            "policy": section("policy", "How the farm runs the matrix.", to_value(&PolicySpec::default())),
        },
    })
}

/// `wvbi schema campaign`.
pub fn print_campaign() -> anyhow::Result<()> {
    outln!("{}", serde_json::to_string_pretty(&campaign())?);
    Ok(())
}

#[cfg(test)]
mod tests {
    // Test code: a failure is a test failure.
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    /// Every key path of `v` (objects; arrays by their items), as `a.b[].c`.
    fn paths(v: &Value, at: &str, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    let p = if at.is_empty() {
                        k.clone()
                    } else {
                        format!("{at}.{k}")
                    };
                    out.push(p.clone());
                    paths(x, &p, out);
                }
            }
            Value::Array(a) => {
                for x in a {
                    paths(x, &format!("{at}[]"), out);
                }
            }
            _ => {}
        }
    }

    /// Whether the schema has the key path `p`.
    fn has(schema: &Value, p: &str) -> bool {
        let mut s = schema;
        for part in p.split('.') {
            let (key, arrays) = part.split_at(part.find('[').unwrap_or(part.len()));
            let Some(next) = s["properties"].get(key).or_else(|| {
                s["oneOf"]
                    .as_array()
                    .and_then(|alts| alts.iter().find_map(|a| a["properties"].get(key)))
            }) else {
                return false;
            };
            s = next;
            for _ in 0..arrays.matches("[]").count() {
                s = &s["items"];
            }
        }
        true
    }

    #[test]
    fn every_key_the_parser_writes_for_the_examples_is_in_the_schema() {
        let schema = campaign();
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
        for f in [
            "paper.toml",
            "quick.toml",
            "quick-adaptive.toml",
            "paper-subset.toml",
        ] {
            let text = std::fs::read_to_string(root.join(f)).unwrap();
            let spec = wvbi_core::config::CampaignSpec::parse(f, &text).unwrap();
            let mut ps = Vec::new();
            paths(&serde_json::to_value(&spec).unwrap(), "", &mut ps);
            for p in ps {
                assert!(has(&schema, &p), "{f}: key {p} is not in the schema");
            }
        }
    }

    #[test]
    fn every_key_of_the_sections_with_defaults_is_accepted_by_the_parser() {
        let schema = campaign();
        for name in ["numerics", "wind", "road", "solver", "policy"] {
            for (k, s) in schema["properties"][name]["properties"]
                .as_object()
                .unwrap()
            {
                // A value of the key's type (or its first allowed value) must parse.
                let value = match (&s["enum"], &s["default"]) {
                    (Value::Array(e), _) => toml_value(&e[0]),
                    (_, d) if !d.is_null() => toml_value(d),
                    _ if s["type"] == "number" => "1.0".into(),
                    _ => "\"x.csv\"".into(),
                };
                let text = format!(
                    "name = \"t\"\nseed = 1\nbridge = \"b.toml\"\n[{name}]\n{k} = {value}\n"
                );
                wvbi_core::config::CampaignSpec::parse("t.toml", &text)
                    .unwrap_or_else(|e| panic!("[{name}] {k} = {value}: {e}"));
            }
        }
    }

    fn toml_value(v: &Value) -> String {
        match v {
            Value::Array(a) => format!(
                "[{}]",
                a.iter().map(toml_value).collect::<Vec<_>>().join(", ")
            ),
            Value::Number(n) if n.is_f64() => format!("{:?}", n.as_f64().unwrap()),
            other => other.to_string(),
        }
    }
}
