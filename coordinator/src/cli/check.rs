//! `wvbi check FILE`: a campaign checked as a whole before anything runs, without writing anything:
//! every file it names parses, then the rules between files ([`wvbi_core::check`]): the modal model
//! against the bridge geometry, a structure that would default to the reference bridge's, the
//! coefficient tables' angle ranges and the wind points. `plan`, `run` and `serve` run the same checks
//! through [`preflight`] and refuse a campaign with an error.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use wvbi_core::check::{CheckReport, Severity};
use wvbi_core::{Campaign, CampaignSources};

/// Check a campaign before it runs: every file it names parses, the modal model fits the bridge
/// geometry (length, girders, lanes), no structure silently defaults to the reference bridge's, the
/// coefficient tables cover their angles and the wind points cover the deck. Prints each item with
/// `ok`, `warning` or `error`; writes nothing. Exit status 0 when there is no error (warnings allowed),
/// 1 when there is one.
#[derive(clap::Args)]
pub struct CheckArgs {
    /// The campaign file (TOML, e.g. examples/quick.toml); the files it names are read relative to it.
    pub file: PathBuf,
}

/// Reads and builds a campaign (every file it names parsed and validated on its own).
pub fn load(file: &Path) -> Result<(CampaignSources, Campaign)> {
    let src = CampaignSources::load(file)?;
    let c = src.build()?;
    Ok((src, c))
}

/// The checks of `wvbi check` for `plan`, `run` and `serve`: warnings on stderr, errors refuse the
/// campaign (before any database is opened).
pub fn preflight(src: &CampaignSources, c: &Campaign) -> Result<()> {
    let report = wvbi_core::check::check(src, c);
    for w in report.of(Severity::Warning) {
        wvbi_worker::warning!("{}", w.message);
    }
    if let Some(errors) = report.error_text() {
        bail!(
            "{errors}\n(`wvbi check {}` lists every check)",
            src.campaign_name
        );
    }
    Ok(())
}

fn label(s: Severity) -> &'static str {
    match s {
        Severity::Ok => "ok",
        Severity::Warning => "warning",
        Severity::Error => "error",
    }
}

/// `wvbi check FILE`.
pub fn check(a: CheckArgs) -> Result<()> {
    let file = a.file.display().to_string();
    outln!("checking {file}");
    let (src, c) = load(&a.file)?;
    let b = &c.bridge;
    outln!(
        "  {:<8} campaign file {file}: campaign `{}`, seed {}",
        "ok",
        c.spec.name,
        c.spec.seed
    );
    outln!(
        "  {:<8} bridge file {}: `{}`, {} m, {} {}, {} {}, {} {}",
        "ok",
        src.bridge_name,
        b.spec.name,
        fmt(b.length),
        b.spec.deck.spans_m.len(),
        plural(b.spec.deck.spans_m.len(), "span", "spans"),
        b.spec.girders.len(),
        plural(b.spec.girders.len(), "girder", "girders"),
        b.lanes.len(),
        plural(b.lanes.len(), "lane", "lanes"),
    );
    for (name, _) in &src.tables {
        outln!("  {:<8} file {name}: parses", "ok");
    }
    match &c.spec.matrix {
        Some(_) => {
            let p = wvbi_core::plan::plan(&c);
            outln!(
                "  {:<8} matrix: {} {}, {} {}, {} per ladder",
                "ok",
                p.scenarios,
                plural(p.scenarios as usize, "scenario", "scenarios"),
                p.chains,
                plural(p.chains as usize, "ladder chain", "ladder chains"),
                super::progress::count(p.speeds as u64, "speed", "speeds")
            );
        }
        None => outln!(
            "  {:<8} matrix: none (single-case commands only; `run` needs a [matrix])",
            "warning"
        ),
    }
    let report = wvbi_core::check::check(&src, &c);
    print_report(&report);
    let errors = report.of(Severity::Error).count();
    let warnings = report.of(Severity::Warning).count() + usize::from(c.spec.matrix.is_none());
    if errors > 0 {
        bail!(
            "{file}: {errors} {} found; nothing runs until {} fixed",
            plural(errors, "problem", "problems"),
            if errors == 1 { "it is" } else { "they are" }
        );
    }
    outln!(
        "{file}: ok{}",
        if warnings > 0 {
            format!(" ({warnings} {})", plural(warnings, "warning", "warnings"))
        } else {
            String::new()
        }
    );
    Ok(())
}

fn print_report(r: &CheckReport) {
    for f in &r.findings {
        outln!("  {:<8} {}: {}", label(f.severity), f.item, f.message);
    }
}

fn plural<'a>(n: usize, one: &'a str, many: &'a str) -> &'a str {
    if n == 1 {
        one
    } else {
        many
    }
}

fn fmt(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}
