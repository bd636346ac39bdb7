//! The store's typed records: what goes in (write sets, the campaign's rows) and what comes out (status,
//! results, critical speeds, failed jobs, a job to replay). Every store speaks these, whatever its tables.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};
use wvbi_core::config::CampaignSources;
use wvbi_core::solver::AssessWindow;

use super::StoreError;
pub use crate::scheduler::{StateCounts, StateKind};

/// What applying a campaign to a store did.
#[derive(Debug, Clone, PartialEq)]
pub enum Applied {
    Created,
    Unchanged,
    /// The campaign was extended; the list says how.
    Extended(Vec<String>),
}

/// A scenario as expanded from the campaign (one cell of the matrix).
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioRow {
    pub beta_deg: f64,
    pub lane: u32,
    pub u3s: f64,
    pub vehicle: String,
    /// The angle its wind records are generated for, millidegrees (β, or 180° − β when shared).
    pub wind_group_mdeg: i64,
    pub mirrored: bool,
    /// The vehicle's wheel-track distance, mm (keys its road records).
    pub track_mm: i64,
}

/// A rung of the speed ladder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedRow {
    /// In the ladder's unit.
    pub value: f64,
    pub m_s: f64,
    pub kmh: f64,
}

/// A stored scenario.
#[derive(Debug, Clone)]
pub struct StoredScenario {
    pub id: i64,
    pub row: ScenarioRow,
    /// The scenario's record quota.
    pub records: u64,
}

/// A ladder chain (scenario, record) with its seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainRow {
    /// Index into [`Loaded::scenarios`].
    pub scenario: u32,
    pub record: u64,
    pub wind_seed: u64,
    pub road_seed: u64,
}

/// A job whose state matters for a restart.
#[derive(Debug, Clone, PartialEq)]
pub struct KnownJob {
    pub id: u64,
    pub status: StateKind,
    pub attempts: u32,
    pub last_error: Option<String>,
    /// η_G of its result over the whole crossing, if it has one.
    pub eta_g: Option<f64>,
    /// η_G of its result over the deck, if it has one (none in results stored before the deck reading).
    pub deck_eta_g: Option<f64>,
    /// The governing mode of η_G over the whole crossing, and over the deck.
    pub governing: Option<Governing>,
    pub deck_governing: Option<Governing>,
    /// The worker of its lease when stored leased, or of its latest ended lease when stored ready.
    pub lease_owner: Option<u64>,
}

/// A stored worker that presented an instance id: the coordinator gives that instance its id again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KnownWorker {
    pub id: u64,
    pub instance_id: String,
    pub credential: String,
}

impl KnownJob {
    /// η_G of the reading `assess` (the campaign's `solver.assess`) for the scheduler. A result that
    /// has the whole crossing's η_G but no deck one was stored before the deck reading existed; it
    /// gives the whole crossing's, which is never below the deck's (a conservative V_c).
    pub fn assessed_eta_g(&self, assess: AssessWindow) -> Option<f64> {
        match assess {
            AssessWindow::Crossing => self.eta_g,
            AssessWindow::Deck => self.deck_eta_g.or(self.eta_g),
        }
    }

    /// The governing mode of the same reading as [`KnownJob::assessed_eta_g`].
    pub fn assessed_governing(&self, assess: AssessWindow) -> Option<Governing> {
        match assess {
            AssessWindow::Crossing => self.governing,
            AssessWindow::Deck if self.deck_eta_g.is_some() => self.deck_governing,
            AssessWindow::Deck => self.governing,
        }
    }
}

/// The campaign as the store holds it, for the scheduler and the service.
#[derive(Debug)]
pub struct Loaded {
    pub sources: CampaignSources,
    pub hash: String,
    /// Scenario rows by id − 1.
    pub scenarios: Vec<StoredScenario>,
    /// By chain id − 1.
    pub chains: Vec<ChainRow>,
    /// Speeds ascending: (speed id, row).
    pub speeds: Vec<(i64, SpeedRow)>,
    /// The ladder's unit (`mph`, `kmh` or `m_s`).
    pub unit: String,
    /// Per job id − 1: (chain index, rung).
    pub jobs: Vec<(u32, u16)>,
    /// Per job id − 1: the stored state.
    pub job_states: Vec<StateKind>,
    /// Stored V_c by chain index: (V_c m/s, censored, governing mode).
    pub critical: HashMap<u32, (f64, bool, Option<Governing>)>,
    /// Jobs whose state matters for a restart.
    pub known: Vec<KnownJob>,
    pub max_worker_id: u64,
    /// Workers with an instance id, by id.
    pub workers: Vec<KnownWorker>,
}

/// One job's new state.
#[derive(Debug, Clone, PartialEq)]
pub struct JobUpdate {
    pub id: u64,
    pub status: StateKind,
    /// `None`: keep the stored count.
    pub attempts: Option<u32>,
    pub owner: Option<u64>,
    pub deadline_ms: Option<i64>,
    /// `None`: keep the stored error.
    pub error: Option<String>,
}

/// A stored η maximum: its value, the time (s from the start of the simulation) and the vehicle's deck x
/// (m) where it happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StoredMax {
    pub value: f64,
    pub t_s: f64,
    pub x_m: f64,
}

/// The accident mode that governs η_G.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Governing {
    Overturning,
    SideSlip,
    Yawing,
}

impl Governing {
    /// The name the store keeps.
    pub fn as_str(self) -> &'static str {
        match self {
            Governing::Overturning => "overturning",
            Governing::SideSlip => "side_slip",
            Governing::Yawing => "yawing",
        }
    }

    /// The mode of a stored name.
    pub fn parse(s: &str) -> Result<Self, StoreError> {
        match s {
            "overturning" => Ok(Governing::Overturning),
            "side_slip" => Ok(Governing::SideSlip),
            "yawing" => Ok(Governing::Yawing),
            other => Err(StoreError::Corrupt(format!(
                "unknown governing mode `{other}`"
            ))),
        }
    }
}

/// One result, for the store. `eta` is [η_o, η_s, η_y, η_G] over the whole crossing (approach, deck
/// and run-out) with `governing` its mode; `deck_eta` and `deck_governing` the same over the deck
/// (front axle on to rear axle off; docs/physics.md §7).
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    pub job_id: u64,
    pub attempt: u32,
    pub eta: [Option<StoredMax>; 4],
    pub governing: Option<Governing>,
    pub deck_eta: [Option<StoredMax>; 4],
    pub deck_governing: Option<Governing>,
    pub steps: u64,
    pub solver_version: String,
    pub worker_id: u64,
    pub wall_time_ms: u64,
    pub wind_seed: u64,
    pub road_seed: u64,
}

impl ResultRow {
    /// The maxima [η_o, η_s, η_y, η_G] and governing mode of the reading `assess`.
    pub fn assessed(&self, assess: AssessWindow) -> (&[Option<StoredMax>; 4], Option<Governing>) {
        match assess {
            AssessWindow::Deck => (&self.deck_eta, self.deck_governing),
            AssessWindow::Crossing => (&self.eta, self.governing),
        }
    }
}

/// A decided V_c of a chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CriticalValue {
    pub m_s: f64,
    pub kmh: f64,
    /// In the ladder's own unit (mph for the paper's ladder); `None` in rows the store cannot say.
    pub speed: Option<f64>,
    /// No speed of the ladder failed: V_c is the top speed, a lower bound.
    pub censored: bool,
    /// The lowest speed that failed, km/h.
    pub first_accident_kmh: Option<f64>,
    /// The mode of η_G at the first accident (the reading the campaign assesses); `None` when
    /// censored, or not yet known for a row decided before the store kept it.
    pub governing: Option<Governing>,
}

/// One adaptive scenario's state as the store keeps it (docs/physics.md §8.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaptiveRow {
    pub scenario_id: i64,
    /// Records released: 0..released run, the rest are held.
    pub released: u64,
    /// Records of the decided prefix the last estimate used.
    pub evaluated: u64,
    /// Mean V_c at N_r = evaluated (the bootstrap's mean of replicate means), km/h.
    pub mean_vc_kmh: Option<f64>,
    /// Ŵ95 at N_r = evaluated.
    pub w95_normalised: Option<f64>,
    /// Records the last estimate asked for (before the cap at `max_records`).
    pub need: Option<u64>,
    pub target_w95: f64,
    pub max_records: u64,
    /// pilot, growing, unsafe_at_every_speed, under_target, reached_need or capped_at_max.
    pub stage: String,
}

/// A chain's V_c, for the store (`value: None`: undecided again, after an extension).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CriticalRow {
    pub chain_id: u64,
    pub value: Option<CriticalValue>,
}

/// A registered worker.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerRow {
    pub id: u64,
    pub name: String,
    pub hostname: String,
    pub threads: u32,
    pub cache_mb: u64,
    pub solver_version: String,
    pub cpu_features: String,
    /// The instance id the worker presented (`None`: it presented none). A row with the id of a stored
    /// worker is that worker registering again: its row is updated, `registered_ms` kept.
    pub instance_id: Option<String>,
    /// The name of the credential it registered with (`shared` for the campaign's shared token).
    pub credential: String,
}

/// A worker was seen at `at_ms` and added `results` results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorkerSeen {
    pub id: u64,
    pub at_ms: i64,
    pub results: u64,
}

/// A result to move from `results` into the audit table `superseded_results` (`wvbi retry
/// --from-worker`): kept there, never deleted, and no longer the job's result.
#[derive(Debug, Clone, PartialEq)]
pub struct SupersededResult {
    pub job_id: u64,
    /// The request that superseded it.
    pub request_id: i64,
    /// The credential its worker registered with.
    pub credential: String,
}

/// Writes that go into one transaction.
#[derive(Debug, Default, Clone)]
pub struct WriteSet {
    /// Results superseded, moved to the audit table before this set's results are written.
    pub superseded: Vec<SupersededResult>,
    pub jobs: Vec<JobUpdate>,
    pub results: Vec<ResultRow>,
    pub critical: Vec<CriticalRow>,
    /// Adaptive scenarios whose state changed.
    pub adaptive: Vec<AdaptiveRow>,
    pub workers: Vec<WorkerRow>,
    pub seen: Vec<WorkerSeen>,
    /// Requests handled: (id, outcome).
    pub requests_done: Vec<(i64, String)>,
}

impl WriteSet {
    pub fn is_empty(&self) -> bool {
        self.superseded.is_empty()
            && self.jobs.is_empty()
            && self.results.is_empty()
            && self.critical.is_empty()
            && self.adaptive.is_empty()
            && self.workers.is_empty()
            && self.seen.is_empty()
            && self.requests_done.is_empty()
    }
}

/// A request another process left for the coordinator.
#[derive(Debug, Clone, PartialEq)]
pub struct StoreRequest {
    pub id: i64,
    pub kind: RequestKind,
}

/// What a request asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum RequestKind {
    /// Put every failed job back in the queue (`wvbi retry --failed`).
    RetryFailed,
    /// Supersede every stored result sent under this credential and run those jobs again (`wvbi retry
    /// --from-worker NAME`).
    SupersedeCredential(String),
    /// A kind this build does not know (written by a newer wvbi).
    Unknown(String),
}

impl RequestKind {
    /// The name in the store's `requests.kind`.
    pub fn as_str(&self) -> &str {
        match self {
            RequestKind::RetryFailed => "retry_failed",
            RequestKind::SupersedeCredential(_) => "supersede_credential",
            RequestKind::Unknown(s) => s,
        }
    }

    /// The request's argument (`requests.argument`), if its kind has one.
    pub fn argument(&self) -> Option<&str> {
        match self {
            RequestKind::SupersedeCredential(c) => Some(c),
            _ => None,
        }
    }

    /// The request stored as `kind` with `argument`.
    pub fn parse(kind: &str, argument: Option<&str>) -> RequestKind {
        match (kind, argument) {
            ("retry_failed", _) => RequestKind::RetryFailed,
            ("supersede_credential", Some(c)) => RequestKind::SupersedeCredential(c.to_string()),
            (other, _) => RequestKind::Unknown(other.to_string()),
        }
    }
}

/// A recorded request to supersede a credential's results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SupersedeRequest {
    pub id: i64,
    /// Stored results sent under the credential when it was made.
    pub results: u64,
}

/// A recorded retry request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryRequest {
    pub id: i64,
    /// Failed jobs when it was made.
    pub failed: u64,
}

/// Which scenarios, records and solver versions a query covers (`None`: all).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Filter {
    pub beta: Option<f64>,
    pub lane: Option<u32>,
    pub gust: Option<f64>,
    pub vehicle: Option<String>,
    pub record: Option<u64>,
    /// Results of this solver version only; for critical speeds, the chains whose every stored
    /// result is of this version.
    pub solver_version: Option<String>,
    /// Results sent by workers that registered with this credential (`shared`: the campaign's token;
    /// otherwise a name of `serve --tokens-file`). Only the result listing ([`CampaignStore::results`])
    /// applies it.
    pub credential: Option<String>,
}

impl Filter {
    /// Whether a scenario and record pass the filter (floats match within 1e-6).
    pub fn matches(&self, s: &ScenarioRow, record: u64) -> bool {
        self.beta.is_none_or(|b| (s.beta_deg - b).abs() < 1e-6)
            && self.lane.is_none_or(|l| s.lane == l)
            && self.gust.is_none_or(|g| (s.u3s - g).abs() < 1e-6)
            && self.vehicle.as_ref().is_none_or(|v| &s.vehicle == v)
            && self.record.is_none_or(|r| record == r)
    }

    /// Whether a result sent under credential `c` (`None`: its worker is not stored) passes.
    pub fn matches_credential(&self, c: Option<&str>) -> bool {
        self.credential.as_deref().is_none_or(|x| Some(x) == c)
    }

    /// Whether a result of solver version `v` passes the filter.
    pub fn matches_version(&self, v: &str) -> bool {
        self.solver_version.as_deref().is_none_or(|x| x == v)
    }
}

/// How many stored results one solver version computed.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct VersionCount {
    pub solver_version: String,
    pub results: u64,
}

/// The scenario fields every query row carries.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScenarioKey {
    pub scenario_id: i64,
    pub beta_deg: f64,
    pub lane: u32,
    pub u3s_m_s: f64,
    pub vehicle: String,
}

impl ScenarioKey {
    /// The key of scenario `scenario_id` with row `s`.
    pub fn new(scenario_id: i64, s: &ScenarioRow) -> ScenarioKey {
        ScenarioKey {
            scenario_id,
            beta_deg: s.beta_deg,
            lane: s.lane,
            u3s_m_s: s.u3s,
            vehicle: s.vehicle.clone(),
        }
    }
}

/// One stored result with its scenario, record and speed.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRecord {
    pub job_id: u64,
    pub scenario: ScenarioKey,
    pub record: u64,
    /// In the ladder's unit.
    pub speed: f64,
    pub speed_unit: String,
    pub speed_kmh: f64,
    pub result: ResultRow,
}

/// One decided V_c with its scenario and record.
#[derive(Debug, Clone, PartialEq)]
pub struct CriticalRecord {
    pub scenario: ScenarioKey,
    pub record: u64,
    pub value: CriticalValue,
}

/// A job parked as failed.
#[derive(Debug, Clone, PartialEq)]
pub struct FailedJob {
    pub job_id: u64,
    pub scenario: ScenarioKey,
    pub record: u64,
    pub speed: f64,
    pub speed_unit: String,
    pub attempts: u32,
    pub error: Option<String>,
}

/// A job with what it takes to run it again.
#[derive(Debug, Clone)]
pub struct ReplayJob {
    pub sources: CampaignSources,
    pub scenario: ScenarioRow,
    pub record: u64,
    pub speed_m_s: f64,
    pub wind_seed: u64,
    pub road_seed: u64,
    /// Its stored maxima [η_o, η_s, η_y, η_G] over the whole crossing, when it has a result.
    pub stored: Option<[Option<StoredMax>; 4]>,
    /// The same over the deck.
    pub stored_deck: Option<[Option<StoredMax>; 4]>,
}

/// Ladder chains and how many have a decided V_c.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Decided {
    pub chains: u64,
    pub decided: u64,
}

/// Progress of one scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioStatus {
    pub id: i64,
    pub beta_deg: f64,
    pub lane: u32,
    pub u3s_m_s: f64,
    pub vehicle: String,
    pub records: u64,
    pub records_decided: u64,
    pub jobs_done: u64,
    pub jobs_open: u64,
    pub jobs_failed: u64,
    /// The adaptive design's state of the scenario, if the campaign is adaptive.
    pub adaptive: Option<AdaptiveRow>,
    /// Jobs of records the adaptive design holds back (counted in `jobs_open`; they do not run).
    pub jobs_held: u64,
}

/// A registered worker, as `status` shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorkerStatus {
    pub id: u64,
    pub name: String,
    pub hostname: String,
    pub threads: u32,
    pub solver_version: String,
    /// The credential it registered with (`shared`: the campaign's token).
    pub credential: String,
    pub last_seen_s_ago: f64,
    pub results: u64,
}

/// Where a campaign stands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub campaign: String,
    pub hash: String,
    /// No job is waiting, ready or leased, but those an adaptive design holds back.
    pub complete: bool,
    /// Jobs an adaptive design holds back (counted as waiting; they do not run).
    pub jobs_held: u64,
    pub jobs: StateCounts,
    pub results_per_s_last_minute: f64,
    /// Open jobs over the recent rate; open jobs include rungs a ladder may yet skip, so this is an
    /// upper bound. `None` without results in the last minute.
    pub eta_s: Option<f64>,
    pub scenarios: Vec<ScenarioStatus>,
    pub workers: Vec<WorkerStatus>,
    /// Stored results per solver version, by version (more than one: the campaign mixes solvers).
    pub solver_versions: Vec<VersionCount>,
    /// Results superseded by `wvbi retry --from-worker`, kept in the audit table.
    pub superseded_results: u64,
}

impl Status {
    /// A status from its parts; `complete` and the ETA follow from the counts and the rate.
    pub fn new(
        campaign: String,
        hash: String,
        jobs: StateCounts,
        results_per_s_last_minute: f64,
        scenarios: Vec<ScenarioStatus>,
        workers: Vec<WorkerStatus>,
        solver_versions: Vec<VersionCount>,
    ) -> Status {
        let held: u64 = scenarios.iter().map(|s| s.jobs_held).sum();
        let open = jobs.open() - (held as usize).min(jobs.open());
        Status {
            campaign,
            hash,
            complete: open == 0,
            jobs_held: held,
            jobs,
            results_per_s_last_minute,
            eta_s: (results_per_s_last_minute > 0.0)
                .then(|| open as f64 / results_per_s_last_minute),
            scenarios,
            workers,
            solver_versions,
            superseded_results: 0,
        }
    }
}

/// The state of one job of a ladder with its scenario, record and speed ([`CampaignStore::ladder_states`]).
///
/// [`CampaignStore::ladder_states`]: super::CampaignStore::ladder_states
#[derive(Debug, Clone, PartialEq)]
pub struct JobStateRecord {
    pub job_id: u64,
    pub scenario: ScenarioKey,
    pub record: u64,
    /// In the ladder's unit.
    pub speed: f64,
    pub speed_unit: String,
    pub speed_kmh: f64,
    pub state: StateKind,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_without_a_deck_reading_is_assessed_on_the_whole_crossing() {
        let mut k = KnownJob {
            id: 1,
            status: StateKind::Done,
            attempts: 1,
            last_error: None,
            eta_g: Some(1.2),
            deck_eta_g: Some(0.9),
            governing: Some(Governing::Yawing),
            deck_governing: Some(Governing::Overturning),
            lease_owner: None,
        };
        assert_eq!(k.assessed_eta_g(AssessWindow::Deck), Some(0.9));
        assert_eq!(k.assessed_eta_g(AssessWindow::Crossing), Some(1.2));
        assert_eq!(
            k.assessed_governing(AssessWindow::Deck),
            Some(Governing::Overturning)
        );
        k.deck_eta_g = None;
        assert_eq!(k.assessed_eta_g(AssessWindow::Deck), Some(1.2));
        assert_eq!(
            k.assessed_governing(AssessWindow::Deck),
            Some(Governing::Yawing)
        );
    }
}
