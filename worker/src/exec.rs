//! Running jobs: a campaign built from its sources, its modal model computed once, and the expensive
//! per-record inputs kept in bounded caches (docs/architecture.md, "Caching"):
//!
//! - wind models (coherence factors) per (wind group angle, gust): shared by every record;
//! - record inputs (the wind record in deck axes and its modal deck loads) per (case angle β, gust,
//!   record): shared by every speed and vehicle of the case; the wind record is synthesised once per
//!   wind group: a case whose twin (180° − β, the same record) is held takes the twin's record
//!   presented the other way, bit for bit the same as synthesising it;
//! - road records per (track separation, record): shared by every scenario.
//!
//! Concurrent jobs that need the same missing entry build it once: the others wait for it. Every input
//! is a pure function of the campaign and the job's keys, so a job gives the same numbers on any worker
//! and after any retry. The wind record of every job is generated with the samples the slowest speed of
//! the ladder needs ([`record_samples`]), never per job, so that a job's result does not depend on
//! which job built the record it uses.

use std::collections::HashMap;
use std::convert::Infallible;
use std::hash::Hash;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_core::job::{self, RecordInputs};
use wvbi_core::modal::ModalModel;
use wvbi_core::road::RoadProfile;
use wvbi_core::seeds::{milli, road_record_seed, wind_record_seed};
use wvbi_core::solver::JobResult;
use wvbi_core::wind::{WindGroup, WindModel};
use wvbi_core::InputError;

use crate::cache::{ByteSize, LruCache};
use crate::fault::Faults;
use crate::WorkerError;

impl ByteSize for RecordInputs {
    fn byte_size(&self) -> usize {
        self.wind.bytes()
            + self.deck.series.len() * 4
            + (self.deck.c_ae.len() + self.deck.k_ae.len()) * 8
    }
}

impl ByteSize for RoadProfile {
    fn byte_size(&self) -> usize {
        (self.windward.len() + self.leeward.len()) * 8
    }
}

impl ByteSize for WindModel {
    fn byte_size(&self) -> usize {
        // The coherence factors dominate; a model is small next to a record, so count it coarsely.
        self.points.len() * self.points.len() * 8 * 8 + 1
    }
}

/// A job as the worker runs it: the matrix cell, the record and the speed, with the seeds the
/// coordinator derived (checked against the worker's own derivation).
#[derive(Debug, Clone, PartialEq)]
pub struct WorkJob {
    pub scenario: job::Scenario,
    pub record: u64,
    /// Driving speed, m/s.
    pub speed_m_s: f64,
    pub wind_seed: u64,
    pub road_seed: u64,
}

/// Why a job did not run. Its text is what the worker reports to the coordinator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum JobError {
    /// The leased job carries no scenario.
    #[error("job {job_id}: no scenario")]
    NoScenario { job_id: u64 },
    /// The job does not fit the campaign (unknown vehicle or lane, gust out of the wind model's range).
    #[error(transparent)]
    Input(#[from] InputError),
    /// The seeds the coordinator derived differ from the worker's own derivation.
    #[error(
        "seed mismatch (wind {wind} vs {job_wind}, road {road} vs {job_road}): the worker's campaign differs from the coordinator's"
    )]
    SeedMismatch {
        wind: u64,
        job_wind: u64,
        road: u64,
        job_road: u64,
    },
    #[error("speed {speed_m_s} m/s: allowed 0 to 150 m/s")]
    Speed { speed_m_s: f64 },
    #[error("the solver panicked: {message}")]
    Panic { message: String },
    /// Made to fail by the test-only fault injection ([`crate::fault`]).
    #[error("fault injection: this job is made to fail ({var}={spec})", var = crate::fault::FAIL_JOBS_VAR)]
    Injected { spec: String },
}

impl JobError {
    /// Whether another attempt could succeed. A job is a pure function of the campaign and its keys,
    /// so every failure known today repeats on any worker and is not retryable.
    pub fn retryable(&self) -> bool {
        match self {
            JobError::NoScenario { .. }
            | JobError::Input(_)
            | JobError::SeedMismatch { .. }
            | JobError::Speed { .. }
            | JobError::Panic { .. } => false,
            // As a worker-local fault would be, so the attempt cap is what parks it.
            JobError::Injected { .. } => true,
        }
    }
}

/// The wind-record samples every job of a campaign uses: enough for the slowest speed of the ladder.
pub fn record_samples(c: &Campaign) -> usize {
    let slowest = c
        .spec
        .matrix
        .as_ref()
        .and_then(|m| m.speeds.values_m_s().into_iter().reduce(f64::min))
        .unwrap_or(1.0);
    job::samples_for(c, slowest)
}

/// A key of the record-input cache: (β millidegrees, U_3s mm/s, record).
pub type InputKey = (i64, i64, u64);

/// What the executors of this process built and ran, and the CPU time of the threads that ran each
/// part (a part that runs in parallel inside, like a record's synthesis, counts only the CPU of the
/// thread that asked for it; its helpers' CPU is not in any part: `wvbi bench campaign` counts the
/// threads of the rayon pool apart). Read by `wvbi bench campaign`.
pub struct ExecStats {
    pub wind_models: AtomicU64,
    pub wind_model_ns: AtomicU64,
    /// Wind records synthesised (one per wind group, gust and record when the cache holds them).
    pub records_synthesized: AtomicU64,
    pub synthesis_ns: AtomicU64,
    /// Wind records taken from the other case of their wind group, presented the other way.
    pub records_reoriented: AtomicU64,
    pub reorient_ns: AtomicU64,
    /// Modal deck loads projected (one per case angle, gust and record).
    pub deck_loads: AtomicU64,
    pub deck_loads_ns: AtomicU64,
    pub roads: AtomicU64,
    pub road_ns: AtomicU64,
    pub jobs: AtomicU64,
    pub solve_ns: AtomicU64,
    /// Solver steps of the jobs that ran to a result (the states of their crossings).
    pub steps: AtomicU64,
}

/// The counters of this process.
pub static STATS: ExecStats = ExecStats {
    wind_models: AtomicU64::new(0),
    wind_model_ns: AtomicU64::new(0),
    records_synthesized: AtomicU64::new(0),
    synthesis_ns: AtomicU64::new(0),
    records_reoriented: AtomicU64::new(0),
    reorient_ns: AtomicU64::new(0),
    deck_loads: AtomicU64::new(0),
    deck_loads_ns: AtomicU64::new(0),
    roads: AtomicU64::new(0),
    road_ns: AtomicU64::new(0),
    jobs: AtomicU64::new(0),
    solve_ns: AtomicU64::new(0),
    steps: AtomicU64::new(0),
};

/// The CPU time this thread has run, ns (Linux: the first field of /proc/thread-self/schedstat; 0
/// where it cannot be read).
pub fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

/// Runs `f`, adding one to `count` and the CPU time of this thread inside it to `ns`.
fn timed<R>(count: &AtomicU64, ns: &AtomicU64, f: impl FnOnce() -> R) -> R {
    let t = thread_cpu_ns();
    let r = f();
    ns.fetch_add(thread_cpu_ns().saturating_sub(t), Ordering::Relaxed);
    count.fetch_add(1, Ordering::Relaxed);
    r
}

/// A value being built (or its build error), shared by every thread waiting for it.
type Building<V, E> = Arc<OnceLock<Result<Arc<V>, E>>>;

/// Builds every value once even when many threads want it at the same time.
struct OnceCache<K, V, E> {
    lru: Mutex<LruCache<K, V>>,
    building: Mutex<HashMap<K, Building<V, E>>>,
}

impl<K: Hash + Eq + Clone, V: ByteSize, E: Clone> OnceCache<K, V, E> {
    fn new(bytes: usize) -> Self {
        OnceCache {
            lru: Mutex::new(LruCache::new(bytes)),
            building: Mutex::new(HashMap::new()),
        }
    }

    fn get(&self, key: &K, build: impl FnOnce() -> Result<V, E>) -> Result<Arc<V>, E> {
        if let Some(v) = lock(&self.lru).get(key) {
            return Ok(v);
        }
        let cell = lock(&self.building)
            .entry(key.clone())
            .or_insert_with(|| Arc::new(OnceLock::new()))
            .clone();
        let v = cell
            .get_or_init(|| {
                if let Some(v) = lock(&self.lru).get(key) {
                    return Ok(v);
                }
                let v = build()?;
                Ok(lock(&self.lru).insert(key.clone(), v))
            })
            .clone();
        lock(&self.building).remove(key);
        v
    }

    fn keys(&self) -> Vec<K> {
        lock(&self.lru).keys().cloned().collect()
    }

    /// Bytes the cached values take (evicted ones still in use included).
    fn used_bytes(&self) -> usize {
        lock(&self.lru).used_bytes()
    }

    /// The value for `key` if the cache holds it (never builds).
    fn peek(&self, key: &K) -> Option<Arc<V>> {
        lock(&self.lru).get(key)
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Everything a worker needs to run the jobs of one campaign.
pub struct Executor {
    pub campaign: Campaign,
    pub modal: ModalModel,
    pub samples: usize,
    models: OnceCache<(i64, i64), WindModel, InputError>,
    inputs: OnceCache<InputKey, RecordInputs, InputError>,
    roads: OnceCache<(i64, u64), RoadProfile, Infallible>,
    faults: Faults,
}

impl Executor {
    /// Builds the campaign and its modal model; `cache_bytes` bounds the record caches.
    pub fn new(sources: &CampaignSources, cache_bytes: usize) -> Result<Self, WorkerError> {
        let campaign = sources.build()?;
        let modal = job::campaign_modal_model(&campaign)?;
        let samples = record_samples(&campaign);
        let faults = Faults::from_env().map_err(WorkerError::Faults)?;
        if faults.any() {
            tracing::warn!(
                "fault injection is on ({}={}): matching jobs fail on purpose",
                crate::fault::FAIL_JOBS_VAR,
                faults.spec()
            );
        }
        Ok(Executor {
            faults,
            samples,
            models: OnceCache::new(usize::MAX / 4),
            inputs: OnceCache::new(cache_bytes * 7 / 8),
            roads: OnceCache::new(cache_bytes / 8),
            campaign,
            modal,
        })
    }

    /// Bytes the record inputs take (wind records and their deck loads, those in use by running
    /// jobs included): at most 7/8 of the `cache_bytes` given to [`Executor::new`] (the rest bounds the
    /// road records), unless every held record is in use.
    pub fn held_input_bytes(&self) -> usize {
        self.inputs.used_bytes()
    }

    /// The wind records (group angle millidegrees, U_3s mm/s, record) the worker holds inputs of.
    pub fn held_wind_records(&self) -> Vec<(i64, i64, u64)> {
        let w = &self.campaign.spec.wind;
        let mut v: Vec<(i64, i64, u64)> = self
            .inputs
            .keys()
            .into_iter()
            .map(|(beta, u, r)| {
                (
                    milli(WindGroup::of(beta as f64 / 1000.0, w).angle_deg),
                    u,
                    r,
                )
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    fn record_inputs(
        &self,
        sc: &job::Scenario,
        record: u64,
    ) -> Result<Arc<RecordInputs>, InputError> {
        let c = &self.campaign;
        let g = WindGroup::of(sc.beta_deg, &c.spec.wind);
        let key = (milli(sc.beta_deg), milli(sc.u3s), record);
        self.inputs.get(&key, || {
            let model = self.models.get(&(milli(g.angle_deg), milli(sc.u3s)), || {
                timed(&STATS.wind_models, &STATS.wind_model_ns, || {
                    job::wind_model(c, sc.beta_deg, sc.u3s)
                })
            })?;
            let seed = wind_record_seed(c.spec.seed, g.angle_deg, sc.u3s, record);
            // The other case of the wind group (180° − β) shares this record: when the cache holds
            // its inputs, present its record for β (bit for bit the synthesised one) instead of
            // synthesising it again.
            let twin_beta = 180.0 - sc.beta_deg;
            let twin = (milli(twin_beta), key.1, record);
            let shared =
                twin.0 != key.0 && WindGroup::of(twin_beta, &c.spec.wind).angle_deg == g.angle_deg;
            let held = shared.then(|| self.inputs.peek(&twin)).flatten();
            let wind = match held {
                Some(t) => timed(&STATS.records_reoriented, &STATS.reorient_ns, || {
                    model.reorient(&t.wind, g.mirrored)
                }),
                None => timed(&STATS.records_synthesized, &STATS.synthesis_ns, || {
                    model.synthesize(
                        seed,
                        wvbi_core::wind::Frame::Deck,
                        g.mirrored,
                        Some(self.samples),
                    )
                }),
            };
            // Only the modes the campaign's lanes at β integrate are projected (bit for bit the
            // values of a full projection; the others are never read).
            let modes = job::case_modes(c, &self.modal, sc.beta_deg);
            Ok(timed(&STATS.deck_loads, &STATS.deck_loads_ns, || {
                job::inputs_from_wind(
                    c,
                    &model,
                    &self.modal,
                    wind,
                    sc.beta_deg,
                    self.samples,
                    seed,
                    &modes,
                )
            }))
        })
    }

    fn road(&self, track: f64, record: u64) -> Arc<RoadProfile> {
        let c = &self.campaign;
        let Ok(road) = self.roads.get(&(milli(track), record), || {
            Ok(timed(&STATS.roads, &STATS.road_ns, || {
                job::road_record(c, c.spec.numerics.kernels, track, record)
            }))
        });
        road
    }

    /// Runs one job.
    pub fn run(&self, j: &WorkJob) -> Result<JobResult, JobError> {
        self.run_with_history(j, &[], None)
    }

    /// Runs one job, with its time histories when `history` is given (`wvbi simulate --db --job`);
    /// `probes` are deck x positions for the history.
    pub fn run_with_history(
        &self,
        j: &WorkJob,
        probes: &[f64],
        history: Option<&mut wvbi_core::solver::History>,
    ) -> Result<JobResult, JobError> {
        let c = &self.campaign;
        let sc = &j.scenario;
        let veh = c.vehicle(&sc.vehicle)?;
        c.bridge.lane(sc.lane)?;
        let g = WindGroup::of(sc.beta_deg, &c.spec.wind);
        let ws = wind_record_seed(c.spec.seed, g.angle_deg, sc.u3s, j.record);
        let rs = road_record_seed(c.spec.seed, j.record, veh.model.track_distance);
        if ws != j.wind_seed || rs != j.road_seed {
            return Err(JobError::SeedMismatch {
                wind: ws,
                job_wind: j.wind_seed,
                road: rs,
                job_road: j.road_seed,
            });
        }
        if !(j.speed_m_s > 0.0 && j.speed_m_s < 150.0) {
            return Err(JobError::Speed {
                speed_m_s: j.speed_m_s,
            });
        }
        if self.faults.fails(sc, j.record, j.speed_m_s) {
            return Err(JobError::Injected {
                spec: self.faults.spec().to_string(),
            });
        }
        let inputs = self.record_inputs(sc, j.record)?;
        let road = self.road(veh.model.track_distance, j.record);
        let job = job::Job {
            scenario: sc.clone(),
            record: j.record,
            speed: j.speed_m_s,
        };
        let result = timed(&STATS.jobs, &STATS.solve_ns, || {
            job::simulate(c, &self.modal, &job, &inputs, &road, probes, history)
        })?;
        STATS
            .steps
            .fetch_add(result.steps as u64, Ordering::Relaxed);
        Ok(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_job(c: &Campaign, record: u64) -> WorkJob {
        let scenario = job::Scenario {
            beta_deg: 110.0,
            lane: 4,
            u3s: 28.16,
            vehicle: "vehicle1".into(),
        };
        let g = WindGroup::of(scenario.beta_deg, &c.spec.wind);
        let track = c
            .vehicle("vehicle1")
            .map_or(0.0, |v| v.model.track_distance);
        WorkJob {
            wind_seed: wind_record_seed(c.spec.seed, g.angle_deg, scenario.u3s, record),
            road_seed: road_record_seed(c.spec.seed, record, track),
            scenario,
            record,
            speed_m_s: 80.0 * 0.447_04,
        }
    }

    /// The cache bound holds across records: a worker given room for two and a half records' inputs
    /// keeps at most two, and results do not depend on what it had to rebuild.
    #[test]
    fn record_inputs_stay_within_the_cache_bound() {
        let src = CampaignSources::embedded_paper();
        let big = Executor::new(&src, 1 << 34).expect("executor");
        let first = big.run(&paper_job(&big.campaign, 0)).expect("job");
        let one = big.held_input_bytes();
        assert!(one > 1 << 20, "one record's inputs: {one} bytes");
        let cache_bytes = one * 5 / 2 * 8 / 7;
        let small = Executor::new(&src, cache_bytes).expect("executor");
        for record in [0, 1, 2, 3, 0] {
            let r = small.run(&paper_job(&small.campaign, record)).expect("job");
            assert!(
                small.held_input_bytes() <= cache_bytes * 7 / 8,
                "record {record}: {} bytes held, bound {}",
                small.held_input_bytes(),
                cache_bytes * 7 / 8
            );
            assert!(small.held_wind_records().len() <= 2);
            if record == 0 {
                // Record 0 again after it was evicted: rebuilt, the same result bit for bit.
                assert_eq!(format!("{r:?}"), format!("{first:?}"));
            }
        }
        assert_eq!(
            small
                .held_wind_records()
                .iter()
                .map(|k| k.2)
                .collect::<Vec<_>>(),
            vec![0, 3],
            "the two most recent records are held"
        );
    }

    /// The texts the coordinator receives are those the worker reported before the errors were typed.
    #[test]
    fn job_errors_keep_their_reported_text_and_are_not_retryable() {
        let cases = [
            (
                JobError::NoScenario { job_id: 7 },
                "job 7: no scenario".to_string(),
            ),
            (
                JobError::Speed { speed_m_s: 200.0 },
                "speed 200 m/s: allowed 0 to 150 m/s".into(),
            ),
            (
                JobError::SeedMismatch {
                    wind: 1,
                    job_wind: 2,
                    road: 3,
                    job_road: 4,
                },
                "seed mismatch (wind 1 vs 2, road 3 vs 4): the worker's campaign differs from the \
                 coordinator's"
                    .into(),
            ),
            (
                JobError::Panic {
                    message: "index out of bounds".into(),
                },
                "the solver panicked: index out of bounds".into(),
            ),
        ];
        for (e, text) in cases {
            assert_eq!(e.to_string(), text);
            assert!(!e.retryable(), "{e}");
        }
        let input = InputError::OutOfRange {
            what: "lane",
            value: "9".into(),
            allowed: "1, 4".into(),
        };
        let e = JobError::from(input.clone());
        assert_eq!(e.to_string(), input.to_string());
        assert!(!e.retryable());
    }
}
