//! The tables of `wvbi report`, each built once by the function of the `wvbi results` query that
//! prints it (so a table here and the query's CSV are the same rows), and what the index page says
//! about the campaign (its name, seed, solver versions, record counts and what is missing).

use std::path::Path;

use anyhow::Result;
use wvbi_coordinator::store::{now_ms, CampaignStore, Filter};
use wvbi_core::stats::RecordsRule;

use super::{CampaignInfo, Options};
use crate::cli::output::{render, Cell, Format};
use crate::cli::protocol::ProtocolRow;
use crate::cli::stats::{CwcOptions, StatsOptions};

/// One table of the report.
#[derive(Debug, Clone)]
pub struct Table {
    /// The file stem under `tables/`.
    pub name: &'static str,
    pub title: String,
    /// What it shows (the manifest's words).
    pub shows: String,
    /// The `wvbi results` query that prints the same rows.
    pub query: String,
    pub columns: Vec<&'static str>,
    pub rows: Vec<Vec<Cell>>,
}

impl Table {
    pub fn csv(&self) -> String {
        render(&self.columns, &self.rows, Format::Csv)
    }

    pub fn json(&self) -> String {
        render(&self.columns, &self.rows, Format::Json)
    }

    /// The index of column `name`.
    pub fn col(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| *c == name)
    }

    /// Column `name` of `row` as a number (`None`: null or not a number).
    pub fn num(&self, row: &[Cell], name: &str) -> Option<f64> {
        match row.get(self.col(name)?)? {
            Cell::Float(v) => Some(*v),
            Cell::Int(i) => Some(*i as f64),
            Cell::UInt(u) => Some(*u as f64),
            _ => None,
        }
    }

    /// Column `name` of `row` as text.
    pub fn text(&self, row: &[Cell], name: &str) -> String {
        match self.col(name).and_then(|i| row.get(i)) {
            Some(Cell::Text(s)) => s.clone(),
            Some(Cell::Null) | None => String::new(),
            Some(Cell::Float(v)) => v.to_string(),
            Some(Cell::Int(v)) => v.to_string(),
            Some(Cell::UInt(v)) => v.to_string(),
        }
    }
}

/// The N_r the bootstrap scatter shows (those up to the sample's size, and the size itself).
pub const SCATTER_N_R: [usize; 7] = [1, 2, 5, 10, 20, 50, 100];

/// Reads the store and builds every table, with the campaign's description.
pub async fn gather(
    store: &dyn CampaignStore,
    db: &Path,
    o: &Options,
    protocol: Option<&[ProtocolRow]>,
) -> Result<(CampaignInfo, Vec<Table>)> {
    let Some(campaign) = crate::cli::results::stored_campaign(store).await? else {
        anyhow::bail!("{}: no campaign stored", db.display())
    };
    let filter = Filter::default();
    let status = store.status(now_ms()).await?;
    let vc = store.critical_speeds(&filter).await?;
    let unit = campaign.spec.matrix.as_ref().map_or(String::new(), |m| {
        serde_json::to_value(m.speeds.unit)
            .ok()
            .and_then(|v| v.as_str().map(String::from))
            .unwrap_or_default()
    });
    let mut tables = Vec::new();
    tables.push(Table {
        name: "vc",
        title: "V_c sets".into(),
        shows:
            "the critical driving speed V_c of every decided (scenario, record): the sample each \
                statistic rests on"
                .into(),
        query: "wvbi results --vc".into(),
        columns: crate::cli::results::VC_COLUMNS.to_vec(),
        rows: vc
            .iter()
            .map(|r| crate::cli::results::vc_row(r, &unit))
            .collect(),
    });
    let stats = |curve| StatsOptions {
        replicates: o.replicates,
        target_w95: o.target_w95,
        rule: RecordsRule::Eq9,
        curve,
    };
    let summary = crate::cli::results::stats_answer(store, db, &filter, stats(false)).await?;
    let curve = crate::cli::results::stats_answer(store, db, &filter, stats(true)).await?;
    tables.push(Table {
        name: "bootstrap",
        title: "Bootstrap per N_r".into(),
        shows: format!(
            "per scenario and N_r = 1…N: the mean, 2.5 and 97.5 percentiles of B = {} bootstrap \
             replicate means of V_c, W95 and Ŵ95 (paper Eq. 7, Figs 9–10)",
            o.replicates
        ),
        query: format!("wvbi results --stats --curve --replicates {}", o.replicates),
        columns: curve.columns,
        rows: curve.rows,
    });
    let (rn_columns, rn_rows) = crate::cli::results::select(
        &summary.columns,
        summary.rows.clone(),
        &[
            "scenario_id",
            "beta_deg",
            "lane",
            "u3s_m_s",
            "vehicle",
            "records",
            "w95_normalised",
            "eq9_a",
            "target_w95",
            "records_needed",
            "note",
        ],
    );
    tables.push(Table {
        name: "table2",
        title: "Table 2: bootstrap at N_r = N and the fits of Eqs. 8–9".into(),
        shows: "per scenario: mean V_c, P2.5, P97.5, W95 and Ŵ95 at N_r = N, the free fit Ŵ95 = a N_r^b \
                (Eq. 8) and a/√N_r (Eq. 9) with R², and the records needed (Table 2's layout)"
            .into(),
        query: format!(
            "wvbi results --stats --replicates {} --target-w95 {}",
            o.replicates, o.target_w95
        ),
        columns: summary.columns,
        rows: summary.rows,
    });
    tables.push(Table {
        name: "records-needed",
        title: "Records needed".into(),
        shows: format!(
            "per scenario: the records needed for Ŵ95 = {} by Eq. 9 (N (Ŵ95 / target)²) from the \
             decided records",
            o.target_w95
        ),
        query: format!("wvbi results --stats --target-w95 {}", o.target_w95),
        columns: rn_columns,
        rows: rn_rows,
    });
    let mut scatter = Vec::new();
    let mut n_rs: Vec<usize> = SCATTER_N_R.to_vec();
    let mut sizes: std::collections::BTreeMap<i64, usize> = Default::default();
    for r in &vc {
        *sizes.entry(r.scenario.scenario_id).or_default() += 1;
    }
    let n_max = sizes.values().copied().max().unwrap_or(0);
    n_rs.push(n_max);
    n_rs.sort_unstable();
    n_rs.dedup();
    for n in n_rs.into_iter().filter(|&n| n >= 1) {
        let rows =
            crate::cli::stats::replicate_rows(&vc, campaign.spec.seed, o.replicates, Some(n))?;
        scatter.extend(rows);
    }
    // The first replicates of each (scenario, N_r), in draw order; then sorted by scenario and N_r.
    let rep_col = 7;
    scatter.retain(
        |r| matches!(r.get(rep_col), Some(Cell::UInt(i)) if (*i as usize) < o.scatter_replicates),
    );
    scatter.sort_by(|a, b| {
        let key = |r: &Vec<Cell>| match (&r[0], &r[6], &r[7]) {
            (Cell::Int(s), Cell::UInt(n), Cell::UInt(i)) => (*s, *n, *i),
            _ => (0, 0, 0),
        };
        key(a).cmp(&key(b))
    });
    tables.push(Table {
        name: "replicate-means",
        title: "Bootstrap replicate means (scatter)".into(),
        shows: format!(
            "the first {} of the B = {} replicate means of V_c per scenario at N_r in {{1, 2, 5, 10, 20, \
             50, 100, N}} up to N (paper Fig. 8), the draws of the bootstrap table",
            o.scatter_replicates, o.replicates
        ),
        query: format!(
            "wvbi results --stats --replicate-means --n-r N_R --replicates {}",
            o.replicates
        ),
        columns: crate::cli::stats::REPLICATE_COLUMNS.to_vec(),
        rows: scatter,
    });
    let assess = crate::cli::results::assess_of(store).await?;
    let states = store.ladder_states(&filter).await?;
    let results = store.results(&filter).await?;
    let prob = crate::cli::probabilities::probability_rows(&states, &results, &vc, assess, None)?;
    tables.push(Table {
        name: "probabilities",
        title: "Accident probabilities".into(),
        shows: "per scenario and driving speed: the share of records with an accident by η_G, η_o, η_s \
                and η_y with Wilson 95 % intervals, counting skipped rungs as η_G accidents"
            .into(),
        query: "wvbi results --probabilities".into(),
        columns: crate::cli::probabilities::COLUMNS.to_vec(),
        rows: prob,
    });
    let lanes = campaign.bridge.spec.lanes.len() as u32;
    let cwc_o = CwcOptions {
        k: o.k,
        uc: false,
        driving_kmh: o.speeds_mph.iter().map(|v| v * 1.609344).collect(),
        lanes,
    };
    let (cwc_columns, cwc_rows) = crate::cli::stats::cwc_rows(&vc, &cwc_o)?;
    tables.push(Table {
        name: "cwc",
        title: "Critical wind curves".into(),
        shows: format!(
            "per (β, lane, vehicle) and gust level: μ and σ (n − 1) of the decided V_c and μ − {}σ \
             (paper Figs 7, 11, 12)",
            o.k
        ),
        query: format!("wvbi results --cwc --k {}", o.k),
        columns: cwc_columns,
        rows: cwc_rows,
    });
    let uc_o = CwcOptions { uc: true, ..cwc_o };
    let (uc_columns, uc_rows) = crate::cli::stats::cwc_rows(&vc, &uc_o)?;
    let speeds = o
        .speeds_mph
        .iter()
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    tables.push(Table {
        name: "uc",
        title: "Admissible gust U_c(β)".into(),
        shows: format!(
            "per (β, lane, vehicle) and driving speed ({speeds} mph): the admissible 3-s gust U_c read \
             off μ − {}σ, with the opposite-direction rows (paper Fig. 13)",
            o.k
        ),
        query: format!("wvbi results --cwc --uc --k {} --driving-mph {speeds}", o.k),
        columns: uc_columns,
        rows: uc_rows,
    });
    if let Some(p) = protocol {
        let rows = crate::cli::protocol::protocol_rows(&vc, p, o.k, lanes)?;
        tables.push(Table {
            name: "protocol",
            title: "Protocol comparison".into(),
            shows: format!(
                "per (β, lane, vehicle) and protocol row: U_c of μ − {}σ at the row's driving speed \
                 against the protocol's highest gust, and the verdict",
                o.k
            ),
            query: format!("wvbi results --protocol FILE --k {}", o.k),
            columns: crate::cli::protocol::COLUMNS.to_vec(),
            rows,
        });
    }
    let info = campaign_info(&campaign, &status, &vc);
    Ok((info, tables))
}

fn campaign_info(
    campaign: &wvbi_core::Campaign,
    status: &wvbi_coordinator::store::Status,
    vc: &[wvbi_coordinator::store::CriticalRecord],
) -> CampaignInfo {
    let planned: u64 = status.scenarios.iter().map(|s| s.records).sum();
    let decided: u64 = status.scenarios.iter().map(|s| s.records_decided).sum();
    let mut per: Vec<u64> = status.scenarios.iter().map(|s| s.records).collect();
    per.sort_unstable();
    per.dedup();
    let j = &status.jobs;
    let mut missing = Vec::new();
    if !status.complete {
        missing.push(format!(
            "{} of {} jobs still open (waiting, ready or leased)",
            j.open() - (status.jobs_held as usize).min(j.open()),
            j.total()
        ));
    }
    if j.failed > 0 {
        missing.push(format!(
            "{} jobs parked as failed (`wvbi failed`, `wvbi retry`)",
            j.failed
        ));
    }
    let short: Vec<String> = status
        .scenarios
        .iter()
        .filter(|s| s.records_decided < s.records)
        .map(|s| {
            format!(
                "β {}° lane {} U_3s {} m/s {}: {} of {} records decided",
                s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, s.records_decided, s.records
            )
        })
        .collect();
    if !short.is_empty() {
        missing.push(format!(
            "{} of {} scenarios not fully decided",
            short.len(),
            status.scenarios.len()
        ));
        missing.extend(short);
    }
    let _ = vc;
    CampaignInfo {
        name: campaign.spec.name.clone(),
        seed: campaign.spec.seed,
        hash: status.hash.clone(),
        solver_versions: status
            .solver_versions
            .iter()
            .map(|v| (v.solver_version.clone(), v.results))
            .collect(),
        scenarios: status.scenarios.len(),
        records_per_scenario: per,
        records_planned: planned,
        records_decided: decided,
        jobs_total: j.total(),
        jobs_done: j.done,
        jobs_skipped: j.skipped,
        jobs_open: j.open(),
        jobs_failed: j.failed,
        jobs_held: status.jobs_held,
        complete: status.complete && j.failed == 0 && decided >= planned,
        missing,
    }
}
