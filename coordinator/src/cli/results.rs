//! `wvbi results` and `wvbi failed`: stored results, critical speeds and parked jobs as tables.

use std::path::PathBuf;

use anyhow::Result;
use wvbi_coordinator::store::{
    CampaignStore, CriticalRecord, FailedJob, Filter, Governing, ResultRecord, ScenarioKey,
    StoredMax,
};
use wvbi_core::solver::AssessWindow;

use super::db::{find_db, open, runtime};
use super::output::{emit, Cell, Format};

/// Stored results: η maxima per job, or with --vc the critical speed V_c per record.
///
/// A filter (--beta, --lane, --gust, --vehicle, --record, --solver-version) with a value the
/// campaign does not have is an error (exit status 1) that lists the values it has.
///
/// `eta_*` and `governing` are the reading the campaign assesses (`solver.assess`, named in the
/// `assess` column), the one V_c follows; CSV and JSON add both readings in full (`deck_*`: front
/// axle on the deck to rear axle off it; `crossing_*`: approach and run-out included), the table
/// their η_G.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("with_k").args(["cwc", "protocol"]).multiple(true)))]
pub struct ResultsArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Only this wind incidence angle β, degrees.
    #[arg(long)]
    pub beta: Option<f64>,
    /// Only this lane.
    #[arg(long)]
    pub lane: Option<u32>,
    /// Only this U_3s gust level, m/s.
    #[arg(long)]
    pub gust: Option<f64>,
    /// Only this vehicle (by its name in the campaign).
    #[arg(long)]
    pub vehicle: Option<String>,
    /// Only this record index.
    #[arg(long)]
    pub record: Option<u64>,
    /// Only results of this solver version; with --vc, the records whose every result is of it
    /// (without it, --vc lists every decided V_c, also one decided from results of several versions).
    #[arg(long)]
    pub solver_version: Option<String>,
    /// Only results sent by workers that registered with this credential: a name of `serve
    /// --tokens-file`, or `shared` for the campaign's token (η per job only).
    #[arg(long, value_name = "NAME", conflicts_with_all = ["vc", "stats", "cwc", "probabilities", "protocol"])]
    pub worker: Option<String>,
    /// V_c per (scenario, record) instead of η per job.
    #[arg(long, conflicts_with_all = ["stats", "cwc"])]
    pub vc: bool,
    /// Critical wind curves (paper §4.3, Figs 7, 11–12): per (β, lane, vehicle) and gust level, μ and σ
    /// (n − 1) of the decided V_c and the conservative μ − kσ.
    #[arg(long, conflicts_with = "stats")]
    pub cwc: bool,
    /// With --cwc: the admissible gust U_c (Fig. 13) for each --driving-mph instead, read off μ − kσ by
    /// linear interpolation over the gust levels, with the opposite-direction rows of the polar plot.
    #[arg(long, requires = "cwc")]
    pub uc: bool,
    /// With --cwc or --protocol: the k of μ − kσ.
    #[arg(long, default_value_t = wvbi_core::stats::DEFAULT_K, requires = "with_k")]
    pub k: f64,
    /// With --cwc --uc: driving speeds, mph, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [40.0, 70.0], requires = "uc")]
    pub driving_mph: Vec<f64>,
    /// The bootstrap of each scenario's V_c sample (paper Eq. 7, Table 2): mean, P2.5, P97.5, W95 and
    /// Ŵ95 at N_r = N, the fits of Eqs. 8–9 over N_r = 1…N and the records a target Ŵ95 needs; on the
    /// ladders decided so far (`records` says how many).
    #[arg(long)]
    pub stats: bool,
    /// With --stats: one row per scenario and N_r = 1…N (the curves of Figs 9–10).
    #[arg(long, requires = "stats")]
    pub curve: bool,
    /// With --stats: every replicate mean instead, one row per scenario, N_r and replicate (the scatter
    /// of Fig. 8; B rows per N_r, so narrow it with the filters or --n-r).
    #[arg(long, requires = "stats", conflicts_with = "curve")]
    pub replicate_means: bool,
    /// With --replicate-means: only this N_r.
    #[arg(long, requires = "replicate_means", value_parser = clap::value_parser!(u64).range(1..))]
    pub n_r: Option<u64>,
    /// With --stats: bootstrap resamples per N_r (B).
    #[arg(long, default_value_t = 1000, requires = "stats", value_parser = clap::value_parser!(u32).range(10..=100_000))]
    pub replicates: u32,
    /// With --stats: the Ŵ95 the records needed are computed for.
    #[arg(long, default_value_t = wvbi_core::stats::DEFAULT_TARGET_WIDTH, requires = "stats")]
    pub target_w95: f64,
    /// With --stats: the records-needed rule: `eq9` (N_test (Ŵ95,test / target)², what Eq. 9 implies)
    /// or `printed-eq10` (the paper's Eq. 10 as printed, without the square on the target).
    #[arg(long, default_value = "eq9", value_parser = ["eq9", "printed-eq10"], requires = "stats")]
    pub records_rule: String,
    /// Accident probabilities per scenario and driving speed (paper §4): for η_G, η_o, η_s and η_y the
    /// accidents, records and share with its Wilson 95 % interval, counting every rung of the ladders
    /// (a rung skipped above a first accident is an η_G accident and unknown for the single modes),
    /// and which mode governs the accidents run.
    #[arg(long, conflicts_with_all = ["vc", "stats", "cwc", "protocol"])]
    pub probabilities: bool,
    /// An operator's wind protocol table (CSV: driving_speed_mph,max_gust_m_s and optionally
    /// beta_min_deg,beta_max_deg) against the critical wind curves: per (β, lane, vehicle) and
    /// protocol row, U_c of μ − kσ at the row's driving speed and whether the protocol allows gusts
    /// the curve calls unsafe.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["vc", "stats", "cwc"])]
    pub protocol: Option<PathBuf>,
    /// Comma-separated values with a header line.
    #[arg(long, conflicts_with = "json")]
    pub csv: bool,
    /// A JSON array of objects.
    #[arg(long)]
    pub json: bool,
}

/// Jobs parked as failed, with their errors.
#[derive(clap::Args)]
pub struct FailedArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Comma-separated values with a header line.
    #[arg(long, conflicts_with = "json")]
    pub csv: bool,
    /// A JSON array of objects.
    #[arg(long)]
    pub json: bool,
}

/// The columns of a result row: the assessed reading where they always were, then both readings.
const RESULT_COLUMNS: [&str; 56] = [
    "job_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "record",
    "speed",
    "speed_unit",
    "speed_kmh",
    "eta_o",
    "eta_o_t_s",
    "eta_o_x_m",
    "eta_s",
    "eta_s_t_s",
    "eta_s_x_m",
    "eta_y",
    "eta_y_t_s",
    "eta_y_x_m",
    "eta_g",
    "eta_g_t_s",
    "eta_g_x_m",
    "governing",
    "steps",
    "attempt",
    "worker_id",
    "wall_time_ms",
    "solver_version",
    "wind_seed",
    "road_seed",
    "assess",
    "deck_eta_o",
    "deck_eta_o_t_s",
    "deck_eta_o_x_m",
    "deck_eta_s",
    "deck_eta_s_t_s",
    "deck_eta_s_x_m",
    "deck_eta_y",
    "deck_eta_y_t_s",
    "deck_eta_y_x_m",
    "deck_eta_g",
    "deck_eta_g_t_s",
    "deck_eta_g_x_m",
    "deck_governing",
    "crossing_eta_o",
    "crossing_eta_o_t_s",
    "crossing_eta_o_x_m",
    "crossing_eta_s",
    "crossing_eta_s_t_s",
    "crossing_eta_s_x_m",
    "crossing_eta_y",
    "crossing_eta_y_t_s",
    "crossing_eta_y_x_m",
    "crossing_eta_g",
    "crossing_eta_g_t_s",
    "crossing_eta_g_x_m",
    "crossing_governing",
];

/// The columns the text table shows (the rest are in CSV and JSON).
const RESULT_TABLE_COLUMNS: [&str; 19] = [
    "job_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "record",
    "speed",
    "speed_unit",
    "eta_o",
    "eta_s",
    "eta_y",
    "eta_g",
    "eta_g_x_m",
    "governing",
    "assess",
    "deck_eta_g",
    "crossing_eta_g",
    "steps",
    "solver_version",
];

/// The V_c set of each scenario: V_c per record in km/h, m/s and the ladder's unit (`vc_speed` in
/// `speed_unit`), whether it is censored, the first speed that failed and the mode that failed there.
pub(super) const VC_COLUMNS: [&str; 13] = [
    "scenario_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "record",
    "vc_kmh",
    "vc_m_s",
    "censored",
    "first_accident_kmh",
    "vc_speed",
    "speed_unit",
    "governing",
];

const FAILED_COLUMNS: [&str; 10] = [
    "job_id",
    "beta_deg",
    "lane",
    "u3s_m_s",
    "vehicle",
    "record",
    "speed",
    "speed_unit",
    "attempts",
    "error",
];

fn scenario_cells(s: &ScenarioKey) -> [Cell; 4] {
    [
        Cell::Float(s.beta_deg),
        Cell::Int(s.lane as i64),
        Cell::Float(s.u3s_m_s),
        Cell::Text(s.vehicle.clone()),
    ]
}

fn max_cells(m: &Option<StoredMax>) -> [Cell; 3] {
    [
        m.map(|m| m.value).into(),
        m.map(|m| m.t_s).into(),
        m.map(|m| m.x_m).into(),
    ]
}

fn mode_cell(g: Option<Governing>) -> Cell {
    g.map_or(Cell::Null, |g| Cell::Text(g.as_str().into()))
}

fn reading_cells(eta: &[Option<StoredMax>; 4], governing: Option<Governing>) -> Vec<Cell> {
    let mut cells: Vec<Cell> = eta.iter().flat_map(max_cells).collect();
    cells.push(mode_cell(governing));
    cells
}

fn result_row(r: &ResultRecord, assess: AssessWindow) -> Vec<Cell> {
    let x = &r.result;
    let mut row = vec![Cell::Int(r.job_id as i64)];
    row.extend(scenario_cells(&r.scenario));
    row.extend([
        Cell::Int(r.record as i64),
        Cell::Float(r.speed),
        Cell::Text(r.speed_unit.clone()),
        Cell::Float(r.speed_kmh),
    ]);
    let (eta, governing) = x.assessed(assess);
    row.extend(reading_cells(eta, governing));
    row.extend([
        Cell::Int(x.steps as i64),
        Cell::Int(x.attempt as i64),
        Cell::Int(x.worker_id as i64),
        Cell::Int(x.wall_time_ms as i64),
        Cell::Text(x.solver_version.clone()),
        Cell::UInt(x.wind_seed),
        Cell::UInt(x.road_seed),
        Cell::Text(assess.as_str().into()),
    ]);
    row.extend(reading_cells(&x.deck_eta, x.deck_governing));
    row.extend(reading_cells(&x.eta, x.governing));
    row
}

/// The `names` columns of `columns` and `rows`.
pub(super) fn select(
    columns: &[&'static str],
    rows: Vec<Vec<Cell>>,
    names: &[&'static str],
) -> (Vec<&'static str>, Vec<Vec<Cell>>) {
    let at: Vec<usize> = names
        .iter()
        .filter_map(|n| columns.iter().position(|c| c == n))
        .collect();
    let rows = rows
        .into_iter()
        .map(|r| at.iter().map(|&i| r[i].clone()).collect())
        .collect();
    (at.iter().map(|&i| columns[i]).collect(), rows)
}

/// The window the campaign in `store` assesses (the default when it holds none yet).
pub(super) async fn assess_of(store: &dyn CampaignStore) -> Result<AssessWindow> {
    Ok(stored_campaign(store)
        .await?
        .map_or(AssessWindow::default(), |c| c.spec.solver.assess))
}

/// The campaign the store holds (its latest version), built from its stored files.
pub(super) async fn stored_campaign(
    store: &dyn CampaignStore,
) -> Result<Option<wvbi_core::Campaign>> {
    Ok(match store.latest_spec().await? {
        Some((_, sources)) => Some(sources.build()?),
        None => None,
    })
}

/// `wvbi results --stats` on the open store of `db`: the decided V_c and the stored curves the filter
/// covers, and the rows built from them.
pub async fn stats_answer(
    store: &dyn CampaignStore,
    db: &std::path::Path,
    filter: &Filter,
    options: super::stats::StatsOptions,
) -> Result<super::stats::StatsTable> {
    let Some(campaign) = stored_campaign(store).await? else {
        anyhow::bail!("{}: no campaign stored", db.display())
    };
    let vc = store.critical_speeds(filter).await?;
    let stored = store.statistics(filter).await?;
    super::stats::stats_rows_using(&vc, campaign.spec.seed, options, &stored)
}

pub(super) fn vc_row(r: &CriticalRecord, unit: &str) -> Vec<Cell> {
    let mut row = vec![Cell::Int(r.scenario.scenario_id)];
    row.extend(scenario_cells(&r.scenario));
    row.extend([
        Cell::Int(r.record as i64),
        Cell::Float(r.value.kmh),
        Cell::Float(r.value.m_s),
        Cell::Int(r.value.censored as i64),
        r.value.first_accident_kmh.into(),
        r.value.speed.into(),
        Cell::Text(unit.to_string()),
        r.value
            .governing
            .map_or(Cell::Null, |g| Cell::Text(g.as_str().into())),
    ]);
    row
}

fn failed_row(f: &FailedJob) -> Vec<Cell> {
    let mut row = vec![Cell::Int(f.job_id as i64)];
    row.extend(scenario_cells(&f.scenario));
    row.extend([
        Cell::Int(f.record as i64),
        Cell::Float(f.speed),
        Cell::Text(f.speed_unit.clone()),
        Cell::Int(f.attempts as i64),
        f.error.clone().map_or(Cell::Null, Cell::Text),
    ]);
    row
}

/// `wvbi results`.
pub fn results(a: ResultsArgs) -> Result<()> {
    let db = find_db(a.db)?;
    let filter = Filter {
        beta: a.beta,
        lane: a.lane,
        gust: a.gust,
        vehicle: a.vehicle,
        record: a.record,
        solver_version: a.solver_version,
        credential: a.worker,
    };
    let format = Format::of(a.csv, a.json);
    // A bad protocol table is refused before anything is read or written.
    let protocol = a
        .protocol
        .as_deref()
        .map(super::protocol::read)
        .transpose()?;
    runtime()?.block_on(async move {
        let store = open(&db).await?;
        if let Err(e) = check_filter(&store, &filter).await {
            store.close().await;
            return Err(e);
        }
        if a.probabilities {
            let assess = assess_of(&store).await?;
            let states = store.ladder_states(&filter).await?;
            let all_versions = Filter {
                solver_version: None,
                ..filter.clone()
            };
            let results = store.results(&all_versions).await?;
            let decided = store.critical_speeds(&filter).await?;
            let rows = super::probabilities::probability_rows(
                &states,
                &results,
                &decided,
                assess,
                filter.solver_version.as_deref(),
            )?;
            let columns = &super::probabilities::COLUMNS;
            if format == Format::Table {
                let table = super::probabilities::TABLE_COLUMNS;
                let (columns, rows) = select(columns, rows, &table);
                emit(&columns, &rows, format);
                eprintln!("{}", super::probabilities::method_line(assess));
            } else {
                emit(columns, &rows, format);
            }
            store.close().await;
            return Ok(());
        }
        if a.stats {
            anyhow::ensure!(
                a.target_w95.is_finite() && a.target_w95 > 0.0,
                "--target-w95 {}: allowed a positive number (the paper's is 0.15)",
                a.target_w95
            );
            let options = super::stats::StatsOptions {
                replicates: a.replicates as usize,
                target_w95: a.target_w95,
                rule: if a.records_rule == "printed-eq10" {
                    wvbi_core::stats::RecordsRule::PrintedEq10
                } else {
                    wvbi_core::stats::RecordsRule::Eq9
                },
                curve: a.curve,
            };
            if a.replicate_means {
                let Some(campaign) = stored_campaign(&store).await? else {
                    anyhow::bail!("{}: no campaign stored", db.display())
                };
                let vc = store.critical_speeds(&filter).await?;
                let rows = super::stats::replicate_rows(
                    &vc,
                    campaign.spec.seed,
                    options.replicates,
                    a.n_r.map(|n| n as usize),
                )?;
                emit(&super::stats::REPLICATE_COLUMNS, &rows, format);
                store.close().await;
                return Ok(());
            }
            let answer = stats_answer(&store, &db, &filter, options).await?;
            emit(&answer.columns, &answer.rows, format);
            if format == Format::Table {
                eprintln!(
                    "{}",
                    super::stats::method_line_with(options, answer.sources)
                );
            }
            store.close().await;
            return Ok(());
        }
        if a.cwc || protocol.is_some() {
            anyhow::ensure!(
                a.k.is_finite() && a.k >= 0.0,
                "--k {}: allowed a number ≥ 0 (the paper's is 2)",
                a.k
            );
            let Some(campaign) = stored_campaign(&store).await? else {
                anyhow::bail!("{}: no campaign stored", db.display())
            };
            let lanes = campaign.bridge.spec.lanes.len() as u32;
            if let Some(protocol) = &protocol {
                let vc = store.critical_speeds(&filter).await?;
                let rows = super::protocol::protocol_rows(&vc, protocol, a.k, lanes)?;
                emit(&super::protocol::COLUMNS, &rows, format);
                if format == Format::Table {
                    eprintln!("{}", super::protocol::method_line(a.k));
                }
                store.close().await;
                return Ok(());
            }
            let options = super::stats::CwcOptions {
                k: a.k,
                uc: a.uc,
                driving_kmh: a.driving_mph.iter().map(|v| v * 1.609344).collect(),
                lanes,
            };
            let vc = store.critical_speeds(&filter).await?;
            let (columns, rows) = super::stats::cwc_rows(&vc, &options)?;
            emit(&columns, &rows, format);
            store.close().await;
            return Ok(());
        }
        if a.vc {
            let unit = match stored_campaign(&store).await? {
                Some(c) => c.spec.matrix.as_ref().map_or(String::new(), |m| {
                    serde_json::to_value(m.speeds.unit)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default()
                }),
                None => String::new(),
            };
            let rows: Vec<Vec<Cell>> = store
                .critical_speeds(&filter)
                .await?
                .iter()
                .map(|r| vc_row(r, &unit))
                .collect();
            emit(&VC_COLUMNS, &rows, format);
        } else {
            let assess = assess_of(&store).await?;
            let rows: Vec<Vec<Cell>> = store
                .results(&filter)
                .await?
                .iter()
                .map(|r| result_row(r, assess))
                .collect();
            if let (Some(c), true) = (&filter.credential, rows.is_empty()) {
                store.close().await;
                anyhow::bail!(
                    "no results match --worker {c}: no stored result was sent under credential                      `{c}` (`shared` is the campaign's token; other names come from serve                      --tokens-file)"
                );
            }
            if format == Format::Table {
                let (columns, rows) = select(&RESULT_COLUMNS, rows, &RESULT_TABLE_COLUMNS);
                emit(&columns, &rows, format);
            } else {
                emit(&RESULT_COLUMNS, &rows, format);
            }
        }
        store.close().await;
        Ok(())
    })
}

/// A value list for people: `70, 110` (floats shortest, as written in the campaign file).
fn values<T: std::fmt::Display>(v: &[T]) -> String {
    v.iter()
        .map(|x| x.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// Refuses a filter that matches nothing the campaign has (a value of --beta, --lane, --gust,
/// --vehicle, --record or --solver-version it does not have, or a combination of values no scenario
/// has), naming the filter and the values that exist, rather than printing an empty table: every
/// results mode (η, --vc, --stats, --cwc, --probabilities, --protocol) calls it first.
pub(super) async fn check_filter(store: &dyn CampaignStore, filter: &Filter) -> Result<()> {
    let given = filter.beta.is_some()
        || filter.lane.is_some()
        || filter.gust.is_some()
        || filter.vehicle.is_some()
        || filter.record.is_some();
    if given {
        let Some(campaign) = stored_campaign(store).await? else {
            return Ok(());
        };
        let scenarios = wvbi_core::plan::scenarios(&campaign);
        let quota = campaign
            .spec
            .matrix
            .as_ref()
            .map_or(0, |m| m.records.quota());
        let close = |a: f64, b: f64| (a - b).abs() < 1e-6;
        fn distinct<T: PartialEq + Clone>(it: impl Iterator<Item = T>) -> Vec<T> {
            let mut out: Vec<T> = Vec::new();
            for x in it {
                if !out.contains(&x) {
                    out.push(x);
                }
            }
            out
        }
        if let Some(b) = filter.beta {
            let mut have = distinct(scenarios.iter().map(|s| s.beta_deg));
            have.sort_by(f64::total_cmp);
            anyhow::ensure!(
                have.iter().any(|&h| close(h, b)),
                "no results match --beta {b}; the campaign has β = {} (degrees)",
                values(&have)
            );
        }
        if let Some(l) = filter.lane {
            let mut have = distinct(scenarios.iter().map(|s| s.lane));
            have.sort_unstable();
            anyhow::ensure!(
                have.contains(&l),
                "no results match --lane {l}; the campaign has lane {}",
                values(&have)
            );
        }
        if let Some(g) = filter.gust {
            let mut have = distinct(scenarios.iter().map(|s| s.u3s));
            have.sort_by(f64::total_cmp);
            anyhow::ensure!(
                have.iter().any(|&h| close(h, g)),
                "no results match --gust {g}; the campaign has U_3s = {} (m/s)",
                values(&have)
            );
        }
        if let Some(v) = &filter.vehicle {
            let have = distinct(scenarios.iter().map(|s| s.vehicle.clone()));
            anyhow::ensure!(
                have.contains(v),
                "no results match --vehicle {v}; the campaign has vehicle {}",
                values(&have)
            );
        }
        if let Some(r) = filter.record {
            anyhow::ensure!(
                r < quota,
                "no results match --record {r}; the campaign has records 0 to {}",
                quota.saturating_sub(1)
            );
        }
        let any = scenarios.iter().any(|s| {
            filter.beta.is_none_or(|b| close(s.beta_deg, b))
                && filter.lane.is_none_or(|l| s.lane == l)
                && filter.gust.is_none_or(|g| close(s.u3s, g))
                && filter.vehicle.as_ref().is_none_or(|v| &s.vehicle == v)
        });
        if !any {
            let cases = campaign.spec.matrix.as_ref().map_or(String::new(), |m| {
                m.cases
                    .iter()
                    .map(|c| format!("lane {}: β = {}", c.lane, values(&c.beta_deg)))
                    .collect::<Vec<_>>()
                    .join("; ")
            });
            anyhow::bail!(
                "no results match{}{}: no scenario of the campaign has these values together; its \
                 cases are {cases}",
                filter
                    .beta
                    .map_or(String::new(), |b| format!(" --beta {b}")),
                filter
                    .lane
                    .map_or(String::new(), |l| format!(" --lane {l}")),
            );
        }
    }
    if let Some(v) = &filter.solver_version {
        let have: Vec<String> = store
            .solver_versions()
            .await?
            .into_iter()
            .map(|c| c.solver_version)
            .collect();
        anyhow::ensure!(
            have.contains(v),
            "no results match --solver-version {v}; the campaign's results are of solver version {}",
            if have.is_empty() {
                "none yet (nothing has run)".to_string()
            } else {
                values(&have)
            }
        );
    }
    Ok(())
}

/// `wvbi failed`.
pub fn failed(a: FailedArgs) -> Result<()> {
    let db = find_db(a.db)?;
    runtime()?.block_on(async move {
        let store = open(&db).await?;
        let rows: Vec<Vec<Cell>> = store.failed().await?.iter().map(failed_row).collect();
        emit(&FAILED_COLUMNS, &rows, Format::of(a.csv, a.json));
        store.close().await;
        Ok(())
    })
}
