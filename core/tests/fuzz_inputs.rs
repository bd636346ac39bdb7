//! Property-based fuzzing of every input file wvbi reads (docs/testing.md, "Fuzzed inputs"): the
//! campaign file with its bridge file and the `wvbi check` step, the modal readers (MDyn/ABAQUS folder,
//! native JSON, simply supported beam), the deck and vehicle coefficient tables, the lane derivation
//! file, the road coherence and road profile tables, and the vehicle files.
//!
//! Each target starts from the real files of `examples/` and mutates them the way people and tools
//! break files (a number replaced by garbage, NaN, infinity, a huge or negative value; a line deleted,
//! duplicated or swapped; the text truncated; columns swapped; unknown keys; values of the wrong type),
//! and also feeds random text. Properties: the reader never panics, an error names the file it was
//! given (and the key or line where the format has one), and a value that cannot be a number of the
//! format (NaN, ±∞) is never accepted.
//!
//! Cases per target: a few hundred by default (CI); `PROPTEST_CASES=20000 cargo test --release -p
//! wvbi-core --test fuzz_inputs` for a long run.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::Config;
use wvbi_core::check::{check, Severity};
use wvbi_core::loads::{DeckCoefficients, LaneDerivation, VehicleCoefficients};
use wvbi_core::modal::beam::BeamFile;
use wvbi_core::modal::{mdyn, native};
use wvbi_core::road::RoadTable;
use wvbi_core::vehicle::VehicleFile;
use wvbi_core::{CampaignSources, ConfigError, ModalError};

// ------------------------------------------------------------------------------------------------
// Run settings

/// `default` cases, or `PROPTEST_CASES` when set (proptest reads it; an explicit count would override
/// it). Failures are not persisted to files: each one found is turned into a named unit test.
fn config(default: u32) -> Config {
    let mut c = Config::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = default;
    }
    c.failure_persistence = None;
    c
}

// ------------------------------------------------------------------------------------------------
// The real files

fn example(rel: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples")
        .join(rel);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// `examples/own-bridge/campaign.toml` and every file it names, read as `wvbi check` reads them.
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

const COHERENCE_TABLE: &str =
    "# n (cycles/m), gamma\nn, gamma\n0, 1\n0.05, 0.8\n0.2, 0.4\n1, 0.1\n5, 0\n";
const ROAD_TABLE: &str =
    "# a joint at 20 m\nx, z, z2\n0, 0, 0\n19.9, 0, 0.001\n20, 0.01, 0.012\n20.1, 0, 0\n40, 0, 0\n";

// ------------------------------------------------------------------------------------------------
// Mutations

/// Values a number of a file is replaced with: not numbers, not finite, out of any range, of another
/// type, or only almost numbers.
const GARBAGE: &[&str] = &[
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "infinity",
    "1e308",
    "-1e308",
    "1e400",
    "-1e400",
    "1e-320",
    "0",
    "-0",
    "0.0",
    "-1",
    "-1e-9",
    "1.5",
    "2",
    "7",
    "1000",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "99999999999999999999999",
    "0x10",
    "1_000",
    "1e",
    "..",
    "-",
    "\"12\"",
    "\"\"",
    "true",
    "[]",
    "[1, 2]",
    "{}",
    "1,2",
    "1 2",
    "",
    "١٢",
    "12abc",
    "\"table\"",
    "\"deck\"",
    "\"crossing\"",
    "\"modes\"",
    "\"modes/\"",
    "\"bridge.toml\"",
    "\".\"",
    "\"x\"",
];

/// Lines inserted into a file: unknown keys and sections, repeated sections, comments, junk.
const LINES: &[&str] = &[
    "zz_unknown = 1",
    "unknown_key = \"x\"",
    "[zz_section]",
    "[[zz_list]]",
    "[solver]",
    "[matrix]",
    "[[vehicles]]",
    "[[girders]]",
    "[[lanes]]",
    "name = \"again\"",
    "# a comment",
    "",
    "=",
    "[",
    "\"",
    "1, 2, 3",
    "nan, nan, nan, nan, nan, nan, nan",
    "0 0 0 0 0 0",
    "1",
    "{\"zz\": 1}",
    "\u{feff}",
    "\0",
    // Keys the formats have, with values that are allowed alone but may not fit the rest.
    "modal_girder = \"deck\"",
    "modal_girder = \"nope\"",
    "coherence = \"table\"",
    "coherence = \"full\"",
    "assess = \"crossing\"",
    "kernels = \"portable\"",
    "gd_n0 = 1e-3",
    "max_modes = 1",
    "mode_cap_hz = 0.01",
    "records = { pilot = 2, target_w95 = 0.15, max = 3 }",
    "records = 1000000",
    "aero_table = \"\"",
    "lane_aero_tables = [{ lane = 1 }]",
    "lane_aero_tables = [{ lane = 7, file = \"x.csv\" }]",
    "cases = [ { lane = 1, beta_deg = [10, 170] }, { lane = 2, beta_deg = [90] } ]",
    "speeds = { from = 1, to = 500, step = 0.001, unit = \"kmh\" }",
    "platform_offsets_m = []",
    "lanes = []",
];

/// One change to a text. Indices are taken modulo what the text has, so every mutation applies to
/// any text.
#[derive(Debug, Clone)]
enum Mutation {
    /// Replace the `which`-th number (outside comments and strings) with `with`.
    Number {
        which: usize,
        with: String,
    },
    /// Replace the `which`-th `key = value` value (the whole right-hand side) with `with`.
    Value {
        which: usize,
        with: String,
    },
    DeleteLine(usize),
    DuplicateLine(usize),
    SwapLines(usize, usize),
    InsertLine(usize, String),
    /// Swap two comma- or whitespace-separated columns of a line.
    SwapColumns {
        line: usize,
        a: usize,
        b: usize,
    },
    /// Cut the text at this fraction (per mille) of its length.
    Truncate(u16),
    /// Insert text at this fraction (per mille) of the length.
    Insert(u16, String),
}

/// Byte ranges of the number tokens of `text` outside `#` comments and `"…"` strings.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let (mut i, mut in_str, mut in_comment) = (0, false, false);
    while i < b.len() {
        let c = b[i];
        if c == b'\n' {
            in_comment = false;
            in_str = false;
        } else if in_comment {
        } else if c == b'"' {
            in_str = !in_str;
        } else if !in_str && c == b'#' {
            in_comment = true;
        } else if !in_str
            && (c.is_ascii_digit()
                || ((c == b'-' || c == b'+' || c == b'.')
                    && b.get(i + 1).is_some_and(u8::is_ascii_digit)))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'))
        {
            let start = i;
            while i < b.len()
                && (b[i].is_ascii_alphanumeric() || matches!(b[i], b'.' | b'-' | b'+' | b'_'))
            {
                i += 1;
            }
            out.push((start, i));
            continue;
        }
        i += 1;
    }
    out
}

/// Byte ranges of the right-hand sides of `key = value` lines (up to a trailing comment).
fn values(text: &str) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut off = 0;
    for line in text.split_inclusive('\n') {
        let body = line.trim_end_matches(['\n', '\r']);
        if let Some(eq) = body.find('=') {
            if !body.trim_start().starts_with('#') {
                let rest = &body[eq + 1..];
                let end = rest.find(" #").unwrap_or(rest.len());
                out.push((off + eq + 1, off + eq + 1 + end));
            }
        }
        off += line.len();
    }
    out
}

fn boundary(s: &str, per_mille: u16) -> usize {
    let mut i = s.len() * usize::from(per_mille.min(1000)) / 1000;
    while !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

fn apply(text: &str, m: &Mutation) -> String {
    let lines = || -> Vec<&str> { text.split('\n').collect() };
    let replace = |ranges: Vec<(usize, usize)>, which: usize, with: &str| {
        if ranges.is_empty() {
            return text.to_string();
        }
        let (a, b) = ranges[which % ranges.len()];
        format!("{}{with}{}", &text[..a], &text[b..])
    };
    match m {
        Mutation::Number { which, with } => replace(numbers(text), *which, with),
        Mutation::Value { which, with } => replace(values(text), *which, &format!(" {with}")),
        Mutation::DeleteLine(i) => {
            let mut l = lines();
            let i = i % l.len();
            l.remove(i);
            l.join("\n")
        }
        Mutation::DuplicateLine(i) => {
            let mut l = lines();
            let i = i % l.len();
            l.insert(i, l[i]);
            l.join("\n")
        }
        Mutation::SwapLines(i, j) => {
            let mut l = lines();
            let n = l.len();
            l.swap(i % n, j % n);
            l.join("\n")
        }
        Mutation::InsertLine(i, s) => {
            let mut l = lines();
            let i = i % (l.len() + 1);
            l.insert(i, s);
            l.join("\n")
        }
        Mutation::SwapColumns { line, a, b } => {
            let mut l: Vec<String> = lines().into_iter().map(str::to_string).collect();
            let i = line % l.len();
            let sep = if l[i].contains(',') { "," } else { " " };
            let mut cols: Vec<String> = l[i].split(sep).map(str::to_string).collect();
            let n = cols.len();
            cols.swap(a % n, b % n);
            l[i] = cols.join(sep);
            l.join("\n")
        }
        Mutation::Truncate(p) => text[..boundary(text, *p)].to_string(),
        Mutation::Insert(p, s) => {
            let i = boundary(text, *p);
            format!("{}{s}{}", &text[..i], &text[i..])
        }
    }
}

fn mutate(text: &str, ms: &[Mutation]) -> String {
    ms.iter().fold(text.to_string(), |t, m| apply(&t, m))
}

/// A value to put where a number was: garbage from the list, any f64 (NaN and infinities included)
/// or integer, or a random short string.
fn replacement() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => prop::sample::select(GARBAGE).prop_map(str::to_string),
        2 => any::<f64>().prop_map(|v| format!("{v:?}")),
        1 => any::<i64>().prop_map(|v| v.to_string()),
        1 => any::<u64>().prop_map(|v| v.to_string()),
        1 => "[ -~]{0,12}",
    ]
}

/// A line to insert: from the list, or random printable text.
fn line() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => prop::sample::select(LINES).prop_map(str::to_string),
        1 => "[ -~]{0,40}",
        1 => any::<String>().prop_map(|s| s.chars().take(40).collect()),
    ]
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let ix = 0..100_000usize;
    prop_oneof![
        8 => (ix.clone(), replacement()).prop_map(|(which, with)| Mutation::Number { which, with }),
        3 => (ix.clone(), replacement()).prop_map(|(which, with)| Mutation::Value { which, with }),
        2 => ix.clone().prop_map(Mutation::DeleteLine),
        2 => ix.clone().prop_map(Mutation::DuplicateLine),
        1 => (ix.clone(), ix.clone()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        2 => (ix.clone(), line()).prop_map(|(i, s)| Mutation::InsertLine(i, s)),
        1 => (ix.clone(), 0..8usize, 0..8usize)
            .prop_map(|(line, a, b)| Mutation::SwapColumns { line, a, b }),
        1 => (0..=1000u16).prop_map(Mutation::Truncate),
        1 => (0..=1000u16, line()).prop_map(|(p, s)| Mutation::Insert(p, s)),
    ]
}

/// One to three mutations (one mostly, so that an error can be traced to it).
fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop_oneof![
        3 => prop::collection::vec(mutation(), 1..=1),
        1 => prop::collection::vec(mutation(), 2..=3),
    ]
}

/// Random text: printable ASCII, any Unicode, or bytes read lossily.
fn random_text() -> impl Strategy<Value = String> {
    prop_oneof![
        "[ -~\n]{0,300}",
        any::<String>(),
        prop::collection::vec(any::<u8>(), 0..300)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ]
}

// ------------------------------------------------------------------------------------------------
// Properties of errors

/// The error names one of `files` (by its name as given) at the start of its message, and the part
/// after the file name is not empty.
fn names_a_file(e: &str, files: &[&str]) -> Result<(), TestCaseError> {
    let named = files
        .iter()
        .any(|f| e.starts_with(&format!("{f}:")) || e.starts_with(&format!("{f}/")));
    prop_assert!(named, "the error does not start with one of {files:?}: {e}");
    let rest = e.split_once(": ").map_or("", |(_, r)| r);
    prop_assert!(!rest.trim().is_empty(), "an error without a message: {e}");
    Ok(())
}

/// The lines of a text as an error may count them (the end of a text after its last newline is a
/// line of its own).
fn lines(text: &str) -> usize {
    text.split('\n').count()
}

/// A [`ConfigError`] names `file`, and its line or key, when it has one, exists.
fn config_error(e: &ConfigError, file: &str, text: &str) -> Result<(), TestCaseError> {
    names_a_file(&e.to_string(), &[file])?;
    match e {
        ConfigError::Line { line, .. } => {
            prop_assert!(
                *line >= 1 && *line <= lines(text),
                "line {line} of a {}-line file: {e}",
                lines(text)
            );
        }
        ConfigError::Invalid { key, .. } => prop_assert!(!key.trim().is_empty(), "no key: {e}"),
        _ => {}
    }
    Ok(())
}

/// A number that is not finite, written the ways TOML, CSV readers and JSON writers write it.
fn not_finite(s: &str) -> bool {
    matches!(
        s.trim().to_ascii_lowercase().trim_start_matches(['+', '-']),
        "nan" | "inf" | "infinity"
    )
}

/// Whether every number of a text is 0 or of a magnitude from 1e-100 to 1e100: then the slopes and
/// interpolated values of a table are finite (the tables bound no value: a coefficient of 1e308 reads,
/// and its slope overflows).
fn moderate(text: &str) -> bool {
    numbers(text).iter().all(|&(a, b)| {
        text[a..b]
            .parse::<f64>()
            .is_ok_and(|v| v == 0.0 || (1e-100..=1e100).contains(&v.abs()))
    })
}

/// The numbers of every mutation, when all of them are `Number` mutations to NaN or ±∞.
fn only_non_finite(ms: &[Mutation]) -> bool {
    ms.iter()
        .all(|m| matches!(m, Mutation::Number { with, .. } if not_finite(with)))
}

// ------------------------------------------------------------------------------------------------
// The campaign file, its bridge file and `wvbi check`

/// Campaigns built, of them checked clean, and refused, printed with `WVBI_FUZZ_STATS=1` (to see that
/// the mutations reach the check as well as the parser's refusals).
static BUILT: [std::sync::atomic::AtomicU64; 3] =
    [const { std::sync::atomic::AtomicU64::new(0) }; 3];

fn count(i: usize) {
    BUILT[i].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
}

/// Prints the counts after the other tests (run alone, after them: `--test-threads 1`).
#[test]
fn zz_print_stats() {
    if std::env::var_os("WVBI_FUZZ_STATS").is_some() {
        let v: Vec<u64> = BUILT
            .iter()
            .map(|a| a.load(std::sync::atomic::Ordering::Relaxed))
            .collect();
        eprintln!(
            "campaigns built {} (checked clean {}), refused {}",
            v[0], v[1], v[2]
        );
    }
}

/// Whether the campaign file names `file` (a table, or a file of its modal folder).
fn named_by_campaign(src: &CampaignSources, file: &str) -> bool {
    let Ok(spec) = wvbi_core::config::CampaignSpec::parse("c", &src.campaign_text) else {
        return false;
    };
    let mut named: Vec<&String> = spec.road.coherence_table.iter().collect();
    named.extend(&spec.solver.deck_coefficients);
    for v in &spec.vehicles {
        named.push(&v.file);
        named.extend(&v.aero_table);
        for t in &v.lane_aero_tables {
            named.extend(t.file.iter().chain(&t.derive));
        }
    }
    named.iter().any(|n| *n == file)
        || spec.solver.modal_model.as_ref().is_some_and(|m| {
            *m == file || file.starts_with(&format!("{}/", m.trim_end_matches('/')))
        })
}

/// Builds a campaign and, when it builds, checks it; every error names a file of the campaign, and
/// every error finding of the check is a non-empty message.
fn build_and_check(src: &CampaignSources) -> Result<bool, TestCaseError> {
    let mut files: Vec<&str> = vec![&src.campaign_name, &src.bridge_name];
    files.extend(src.tables.iter().map(|(n, _)| n.as_str()));
    match src.build() {
        Ok(c) => {
            count(0);
            let report = check(src, &c);
            for f in report.of(Severity::Error) {
                prop_assert!(!f.message.trim().is_empty(), "{f:?}");
                prop_assert!(!f.item.trim().is_empty(), "{f:?}");
            }
            // What a coordinator builds of a campaign that passed the check: the modal model its
            // workers use and the rules of their results.
            if report.error_text().is_none() {
                count(1);
                let m = wvbi_core::job::campaign_modal_model(&c).expect("checked modal model");
                let rules = wvbi_core::result_rules::ResultRules::of(&c, &m);
                for l in &c.bridge.lanes {
                    let _ = rules.plausible(l.id, 20.0);
                }
            }
            Ok(true)
        }
        // A file the mutated campaign names but the sources do not hold (through `load` it would be
        // read from disk): named as the campaign file writes it.
        Err(ConfigError::Io { file, message }) => {
            count(2);
            prop_assert!(
                named_by_campaign(src, &file) && !message.is_empty(),
                "{file}: {message}"
            );
            Ok(false)
        }
        Err(e) => {
            count(2);
            let text = e.to_string();
            names_a_file(&text, &files)?;
            // A table's line or the campaign's key exists.
            if let ConfigError::Line { file, line, .. } = &e {
                let t = if *file == src.campaign_name {
                    &src.campaign_text
                } else if *file == src.bridge_name {
                    &src.bridge_text
                } else {
                    &src.tables
                        .iter()
                        .find(|(n, _)| n == file)
                        .expect("a named table")
                        .1
                };
                prop_assert!(*line >= 1 && *line <= lines(t), "{text}");
            }
            Ok(false)
        }
    }
}

proptest! {
    #![proptest_config(config(1000))]

    /// The own-bridge campaign (an MDyn folder, one vehicle file) with its campaign file mutated,
    /// built and checked.
    #[test]
    fn campaign_file_mutated(ms in mutations()) {
        let mut src = own_bridge();
        src.campaign_text = mutate(&src.campaign_text, &ms);
        let built = build_and_check(&src)?;
        prop_assert!(!(built && only_non_finite(&ms)), "a non-finite number was accepted: {ms:?}");
    }

    /// The paper's campaign file (every key written out) mutated, built (the check of the paper
    /// campaign builds the reference bridge's FE model: too slow to fuzz).
    #[test]
    fn paper_campaign_file_mutated(ms in mutations()) {
        let mut src = CampaignSources::embedded_paper();
        src.campaign_text = mutate(&src.campaign_text, &ms);
        let mut files: Vec<&str> = vec![&src.campaign_name, &src.bridge_name];
        files.extend(src.tables.iter().map(|(n, _)| n.as_str()));
        match src.build() {
            Ok(_) => prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}"),
            Err(ConfigError::Io { file, .. }) => prop_assert!(named_by_campaign(&src, &file), "{file}"),
            Err(e) => names_a_file(&e.to_string(), &files)?,
        }
    }

    /// The own-bridge bridge file mutated, built and checked.
    #[test]
    fn bridge_file_mutated(ms in mutations()) {
        let mut src = own_bridge();
        src.bridge_text = mutate(&src.bridge_text, &ms);
        let built = build_and_check(&src)?;
        prop_assert!(!(built && only_non_finite(&ms)), "a non-finite number was accepted: {ms:?}");
    }

    /// The reference bridge file (`examples/orwell.toml`, with `[structure]`) mutated and parsed.
    #[test]
    fn reference_bridge_file_mutated(ms in mutations()) {
        let text = mutate(&example("orwell.toml"), &ms);
        match wvbi_core::Bridge::parse("orwell.toml", &text) {
            // `[structure]` is checked when the FE model is built (`wvbi check`), against the bridge.
            Ok(b) => match b.spec.structure.as_ref().map(|s| s.validate(&b)) {
                Some(Err(e)) => {
                    let e = e.to_string();
                    prop_assert!(e.starts_with("structure."), "{e}");
                }
                _ => prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}"),
            },
            Err(e) => config_error(&e, "orwell.toml", &text)?,
        }
    }

    /// A file of the own-bridge MDyn folder mutated, through the campaign (build and check).
    #[test]
    fn campaign_modal_folder_mutated(file in 0..5usize, ms in mutations()) {
        let mut src = own_bridge();
        let name = format!("modes/{}", mdyn::FILES[file]);
        let t = src.tables.iter_mut().find(|(n, _)| *n == name).expect("folder file");
        t.1 = mutate(&t.1, &ms);
        build_and_check(&src)?;
    }

    /// The campaign's vehicle file mutated, through the campaign.
    #[test]
    fn campaign_vehicle_file_mutated(ms in mutations()) {
        let mut src = own_bridge();
        let t = src.tables.iter_mut().find(|(n, _)| n.ends_with("vehicle1.toml")).expect("vehicle");
        t.1 = mutate(&t.1, &ms);
        let built = build_and_check(&src)?;
        prop_assert!(!(built && only_non_finite(&ms)), "a non-finite number was accepted: {ms:?}");
    }

    /// A road coherence table (`road.coherence = "table"`) mutated, through the campaign.
    #[test]
    fn road_coherence_table_mutated(ms in mutations()) {
        let mut src = own_bridge();
        src.campaign_text = src.campaign_text.replace(
            "[road]\n",
            "[road]\ncoherence = \"table\"\ncoherence_table = \"coherence.csv\"\n",
        );
        src.tables.push(("coherence.csv".into(), mutate(COHERENCE_TABLE, &ms)));
        let built = build_and_check(&src)?;
        prop_assert!(!(built && only_non_finite(&ms)), "a non-finite number was accepted: {ms:?}");
    }

    /// Deck and vehicle tables and a lane derivation named by the campaign, mutated.
    #[test]
    fn campaign_tables_mutated(which in 0..3usize, ms in mutations()) {
        let mut src = own_bridge();
        src.campaign_text = src.campaign_text
            .replace("[solver]\n", "[solver]\ndeck_coefficients = \"deck.csv\"\n")
            .replace(
                "file = \"../vehicles/vehicle1.toml\"",
                "file = \"../vehicles/vehicle1.toml\"\naero_table = \"vehicle.csv\"\n\
                 lane_aero_tables = [{ lane = 1, derive = \"lanes.toml\" }, { lane = 2, file = \"vehicle.csv\" }]",
            );
        let mut texts = [
            example("aero/generic_box_girder.csv"),
            example("aero/generic_high_sided_vehicle.csv"),
            example("aero/orwell-lanes.toml").replace("lanes = [4]", "lanes = [2]"),
        ];
        prop_assert!(src.build().is_err()); // the tables are not provided yet
        texts[which] = mutate(&texts[which], &ms);
        for (n, t) in ["deck.csv", "vehicle.csv", "lanes.toml"].iter().zip(texts) {
            src.tables.push(((*n).into(), t));
        }
        let built = build_and_check(&src)?;
        prop_assert!(!(built && only_non_finite(&ms)), "a non-finite number was accepted: {ms:?}");
    }

    /// The own-bridge campaign on a native modal file (its folder as `wvbi bridge build` writes it),
    /// the file mutated, through the campaign: the check puts the modal girders, supports and modes
    /// against the bridge file.
    #[test]
    fn campaign_native_modal_file_mutated(
        ms in mutations(),
        json_number in proptest::option::of((0..100_000usize, prop::sample::select(JSON_GARBAGE))),
    ) {
        let mut src = own_bridge();
        src.campaign_text = src.campaign_text.replace("modal_model = \"modes\"", "modal_model = \"modes.json\"");
        src.tables.retain(|(n, _)| !n.starts_with("modes/"));
        let mut m = parse_mdyn(&own_modes()).expect("own-bridge modes");
        m.girders[0].name = "deck".into();
        m.supports = vec![0.0, 40.0];
        let mut text = native::to_json(&m);
        if let Some((i, with)) = json_number {
            text = apply(&text, &Mutation::Number { which: i, with: with.into() });
        }
        src.tables.push(("modes.json".into(), mutate(&text, &ms)));
        build_and_check(&src)?;
    }

    /// Random campaign and bridge texts.
    #[test]
    fn campaign_random_text(campaign in random_text(), bridge in random_text()) {
        let mut src = own_bridge();
        src.campaign_text = campaign;
        build_and_check(&src)?;
        let mut src = own_bridge();
        src.bridge_text = bridge;
        build_and_check(&src)?;
    }
}

// ------------------------------------------------------------------------------------------------
// Modal readers

/// An MDyn error names one of the folder's files (by its name in the folder) and, for a line, a
/// line of that file.
fn mdyn_error(e: &ModalError, texts: &[String]) -> Result<(), TestCaseError> {
    names_a_file(&e.to_string(), &mdyn::FILES)?;
    if let ModalError::Line { file, line, .. } = e {
        let i = mdyn::FILES
            .iter()
            .position(|f| f == file)
            .expect("a folder file");
        prop_assert!(*line >= 1 && *line <= lines(&texts[i]), "{e}");
    }
    Ok(())
}

fn parse_mdyn(t: &[String]) -> Result<wvbi_core::modal::ModalModel, ModalError> {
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

/// The native JSON files fuzzed: the own-bridge folder and the Yang–Yau beam as `wvbi bridge build`
/// writes them.
fn native_examples() -> Vec<String> {
    let folder = parse_mdyn(&own_modes()).expect("own-bridge modes");
    let beam = BeamFile::parse(
        "yang_yau_beam.toml",
        &example("validation/yang_yau_beam.toml"),
    )
    .expect("beam");
    vec![native::to_json(&folder), native::to_json(&beam)]
}

/// JSON spellings of values that do not fit a modal file.
const JSON_GARBAGE: &[&str] = &[
    "NaN",
    "Infinity",
    "-Infinity",
    "1e400",
    "-1e400",
    "1e308",
    "-1",
    "0",
    "null",
    "true",
    "\"1\"",
    "[]",
    "{}",
    "[0, 0]",
    "[[0, 0, 0]]",
    "18446744073709551616",
    "-0",
    "1e-400",
];

proptest! {
    #![proptest_config(config(1000))]

    /// One file of an MDyn folder mutated.
    #[test]
    fn mdyn_file_mutated(file in 0..5usize, ms in mutations()) {
        let mut t = own_modes();
        t[file] = mutate(&t[file], &ms);
        match parse_mdyn(&t) {
            Ok(m) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                prop_assert!(m.validate().is_ok());
                prop_assert!(m.girders[0].x.iter().all(|x| x.is_finite()) && m.girders[0].y.is_finite());
            }
            Err(e) => mdyn_error(&e, &t)?,
        }
    }

    /// Random text in one file of an MDyn folder.
    #[test]
    fn mdyn_random_text(file in 0..5usize, text in random_text()) {
        let mut t = own_modes();
        t[file] = text;
        if let Err(e) = parse_mdyn(&t) {
            mdyn_error(&e, &t)?;
        }
    }

    /// A native modal file mutated: its numbers replaced by JSON garbage, lines and keys changed.
    #[test]
    fn native_json_mutated(
        which in 0..2usize,
        ms in mutations(),
        json_number in proptest::option::of((0..100_000usize, prop::sample::select(JSON_GARBAGE))),
    ) {
        let mut text = native_examples()[which].clone();
        if let Some((i, with)) = json_number {
            text = apply(&text, &Mutation::Number { which: i, with: with.into() });
        }
        let text = mutate(&text, &ms);
        match native::from_json("modes.json", &text) {
            Ok(m) => prop_assert!(m.validate().is_ok()),
            Err(e) => {
                names_a_file(&e.to_string(), &["modes.json"])?;
                if let ModalError::Line { line, .. } = &e {
                    prop_assert!(*line >= 1 && *line <= lines(&text), "{e}");
                }
            }
        }
    }

    /// Random native modal files.
    #[test]
    fn native_json_random_text(text in random_text()) {
        if let Err(e) = native::from_json("modes.json", &text) {
            names_a_file(&e.to_string(), &["modes.json"])?;
        }
    }

    /// A simply supported beam file mutated.
    #[test]
    fn beam_file_mutated(ms in mutations()) {
        let text = mutate(&example("validation/yang_yau_beam.toml"), &ms);
        match BeamFile::parse("beam.toml", &text) {
            Ok(m) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                prop_assert!(m.validate().is_ok(), "{:?}", m.validate());
            }
            Err(e) => config_error(&e, "beam.toml", &text)?,
        }
    }
}

// ------------------------------------------------------------------------------------------------
// Coefficient tables, lane derivations, road tables, vehicle files

proptest! {
    #![proptest_config(config(1000))]

    /// The deck coefficient table mutated; a table that reads gives finite coefficients everywhere.
    #[test]
    fn deck_table_mutated(ms in mutations(), alpha in -90.0..90.0f64) {
        let text = mutate(&example("aero/generic_box_girder.csv"), &ms);
        match DeckCoefficients::parse("deck.csv", &text) {
            Ok(t) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                let c = t.at(alpha);
                prop_assert!(!moderate(&text) || [c.cd, c.cl, c.cm, c.dcd, c.dcl, c.dcm].iter().all(|v| v.is_finite()), "{c:?}");
            }
            Err(e) => config_error(&e, "deck.csv", &text)?,
        }
    }

    /// The vehicle coefficient table mutated.
    #[test]
    fn vehicle_table_mutated(ms in mutations(), psi in -10.0..370.0f64) {
        let text = mutate(&example("aero/generic_high_sided_vehicle.csv"), &ms);
        match VehicleCoefficients::parse("vehicle.csv", &text) {
            Ok(t) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                let c = t.at(psi);
                prop_assert!(!moderate(&text) || [c.cd, c.cs, c.cl, c.cy, c.cp, c.cr].iter().all(|v| v.is_finite()), "{c:?}");
            }
            Err(e) => config_error(&e, "vehicle.csv", &text)?,
        }
    }

    /// Random coefficient tables.
    #[test]
    fn coefficient_tables_random_text(text in random_text()) {
        if let Err(e) = DeckCoefficients::parse("deck.csv", &text) {
            config_error(&e, "deck.csv", &text)?;
        }
        if let Err(e) = VehicleCoefficients::parse("vehicle.csv", &text) {
            config_error(&e, "vehicle.csv", &text)?;
        }
    }

    /// The lane derivation file mutated, then used on the generic vehicle table for lanes 0 to 5.
    #[test]
    fn lane_derivation_mutated(ms in mutations()) {
        let text = mutate(&example("aero/orwell-lanes.toml"), &ms);
        match LaneDerivation::parse("lanes.toml", &text) {
            Ok(d) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                let base = VehicleCoefficients::generic();
                for lane in 0..=5 {
                    match d.derive("lanes.toml", &base, lane) {
                        Ok(t) => {
                            let c = t.at(90.0);
                            prop_assert!(c.cs.is_finite() && c.cr.is_finite());
                        }
                        Err(e) => config_error(&e, "lanes.toml", &text)?,
                    }
                }
            }
            Err(e) => config_error(&e, "lanes.toml", &text)?,
        }
    }

    /// Random lane derivation files.
    #[test]
    fn lane_derivation_random_text(text in random_text()) {
        if let Err(e) = LaneDerivation::parse("lanes.toml", &text) {
            config_error(&e, "lanes.toml", &text)?;
        }
    }

    /// The road profile table of `wvbi simulate --road` mutated; a table that reads is finite.
    #[test]
    fn road_table_mutated(ms in mutations()) {
        let text = mutate(ROAD_TABLE, &ms);
        match RoadTable::parse("road.csv", &text) {
            Ok(t) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                prop_assert!(t.x.iter().chain(&t.windward).chain(&t.leeward).all(|v| v.is_finite()), "{t:?}");
            }
            Err(e) => config_error(&e, "road.csv", &text)?,
        }
    }

    /// Random road profile tables.
    #[test]
    fn road_table_random_text(text in random_text()) {
        match RoadTable::parse("road.csv", &text) {
            Ok(t) => prop_assert!(t.x.iter().chain(&t.windward).chain(&t.leeward).all(|v| v.is_finite()), "{t:?}"),
            Err(e) => config_error(&e, "road.csv", &text)?,
        }
    }

    /// The three example vehicle kinds mutated; a file that reads assembles its model.
    #[test]
    fn vehicle_file_mutated(which in 0..3usize, ms in mutations()) {
        let base = ["vehicles/vehicle1.toml", "vehicles/sprung_mass.toml", "vehicles/moving_force.toml"][which];
        let text = mutate(&example(base), &ms);
        match VehicleFile::parse("vehicle.toml", &text) {
            Ok(v) => {
                prop_assert!(!only_non_finite(&ms), "a non-finite number was accepted: {ms:?}");
                let _ = v.model();
            }
            Err(e) => config_error(&e, "vehicle.toml", &text)?,
        }
    }

    /// Random vehicle files.
    #[test]
    fn vehicle_file_random_text(text in random_text()) {
        if let Err(e) = VehicleFile::parse("vehicle.toml", &text) {
            config_error(&e, "vehicle.toml", &text)?;
        }
    }
}

// ------------------------------------------------------------------------------------------------
// From disk: the readers that take a path

proptest! {
    #![proptest_config(config(100))]

    /// The own-bridge folder written to disk with a mutated campaign file and a mutated modal file,
    /// read with `CampaignSources::load` (as `wvbi check` does) and with `modal::load`.
    #[test]
    fn from_disk_mutated(file in 0..5usize, campaign in mutations(), modal in mutations()) {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let src = own_bridge();
        std::fs::create_dir_all(d.join("modes")).unwrap();
        std::fs::create_dir_all(d.join("vehicles")).unwrap();
        std::fs::write(d.join("bridge.toml"), &src.bridge_text).unwrap();
        let mut modes = own_modes();
        modes[file] = mutate(&modes[file], &modal);
        for (f, t) in mdyn::FILES.iter().zip(&modes) {
            std::fs::write(d.join("modes").join(f), t).unwrap();
        }
        std::fs::write(d.join("vehicles/vehicle1.toml"), example("vehicles/vehicle1.toml")).unwrap();
        let text = mutate(&src.campaign_text, &campaign).replace("../vehicles/", "vehicles/");
        let path = d.join("campaign.toml");
        std::fs::write(&path, text).unwrap();
        let shown = path.display().to_string();
        match CampaignSources::load(&path) {
            Ok(s) => { build_and_check(&s)?; }
            Err(e) => {
                let e = e.to_string();
                prop_assert!(e.starts_with(&shown) || e.starts_with(&d.display().to_string()), "{e}");
            }
        }
        let folder = d.join("modes");
        if let Err(e) = wvbi_core::modal::load(&folder) {
            let e = e.to_string();
            prop_assert!(e.starts_with(&format!("{}/", folder.display())), "{e}");
            names_a_file(e.strip_prefix(&format!("{}/", folder.display())).unwrap(), &mdyn::FILES)?;
        }
    }
}
