//! Keeps the stored bootstrap curves of the scenarios' V_c samples (paper §4.1, Eq. 7; docs/physics.md
//! §8) current while a coordinator runs: every [`INTERVAL`], and once more when it stops, the decided
//! critical speeds are read from the store and grouped per scenario, and every scenario whose sample
//! fingerprint ([`SampleFingerprint`]: values, seed, B, method) differs from its stored curve's is
//! bootstrapped again — B = [`REPLICATES`], N_r = 1 … N, on blocking threads, never on the async ones —
//! and stored. The keeper reads only the store, never the service's state lock. A failed pass is
//! logged and tried again at the next one; it never stops the coordinator.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use wvbi_core::seeds::scenario_seed;
use wvbi_core::stats::{bootstrap_many, BootstrapOptions, StatsError};

use crate::store::{
    now_ms, CampaignStore, CriticalRecord, Filter, SampleFingerprint, ScenarioKey,
    ScenarioStatistics, StoreError,
};

/// Time between two passes.
pub const INTERVAL: Duration = Duration::from_secs(2);

/// Resamples per N_r of the stored curves: the paper's B, the default of `wvbi results --stats`.
pub const REPLICATES: usize = 1000;

/// Scenarios with more decided records than this get no stored curve (the query computes theirs): a
/// curve over N_r = 1…N costs B N² / 2 draws, about 1.5 s of one core at N = 1000, and the keeper must
/// not take a running campaign's cores (a `wvbi bench farm` campaign has 8500 records in one scenario).
pub const MAX_KEPT_RECORDS: usize = 1000;

/// After a pass that took t, the next one waits at least this many times t (and [`INTERVAL`]), so the
/// keeper takes at most about a tenth of a core.
pub const PACING: u32 = 10;

/// The decided V_c of one scenario, km/h, in record order.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSample {
    pub key: ScenarioKey,
    pub vc_kmh: Vec<f64>,
    /// Records censored at the top speed.
    pub censored: usize,
    /// Records with V_c = 0 (the lowest speed already fails).
    pub zeros: usize,
}

/// Groups decided critical speeds (as [`CampaignStore::critical_speeds`] returns them: by scenario and
/// record) per scenario, in scenario id order with the records' order kept.
pub fn scenario_samples(records: &[CriticalRecord]) -> Vec<ScenarioSample> {
    let mut by: BTreeMap<i64, ScenarioSample> = BTreeMap::new();
    for r in records {
        let s = by
            .entry(r.scenario.scenario_id)
            .or_insert_with(|| ScenarioSample {
                key: r.scenario.clone(),
                vc_kmh: Vec::new(),
                censored: 0,
                zeros: 0,
            });
        s.vc_kmh.push(r.value.kmh);
        s.censored += usize::from(r.value.censored);
        s.zeros += usize::from(r.value.kmh == 0.0);
    }
    by.into_values().collect()
}

/// The bootstrap seed of a scenario of a campaign with seed `campaign_seed`.
pub fn bootstrap_seed(campaign_seed: u64, k: &ScenarioKey) -> u64 {
    scenario_seed(campaign_seed, k.beta_deg, k.lane, k.u3s_m_s, &k.vehicle)
}

/// Why a pass failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StatisticsError {
    #[error("scenario statistics: {0}")]
    Store(#[from] StoreError),
    #[error("scenario statistics: bootstrap of scenario {scenario_id}: {source}")]
    Bootstrap {
        scenario_id: i64,
        #[source]
        source: StatsError,
    },
    #[error("scenario statistics: the bootstrap task failed: {0}")]
    Task(String),
}

/// What a pass did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refreshed {
    /// Scenarios with at least one decided V_c.
    pub scenarios: usize,
    /// Curves computed and stored by this pass.
    pub computed: usize,
    /// Curves removed (their scenario has no decided V_c any more).
    pub removed: usize,
}

/// The keeper of the stored curves of one campaign's store.
pub struct StatisticsKeeper {
    store: Arc<dyn CampaignStore>,
    campaign_seed: u64,
    /// Fingerprints of the curves the store holds, by scenario id; read at the first pass.
    stored: Option<HashMap<i64, SampleFingerprint>>,
    /// The last failure logged, so that a lasting one is logged once.
    last_error: Option<String>,
}

impl StatisticsKeeper {
    /// A keeper of the curves in `store`, whose campaign has seed `campaign_seed`.
    pub fn new(store: Arc<dyn CampaignStore>, campaign_seed: u64) -> StatisticsKeeper {
        StatisticsKeeper {
            store,
            campaign_seed,
            stored: None,
            last_error: None,
        }
    }

    /// One pass: recomputes and stores the curve of every scenario whose decided sample differs from
    /// the one its stored curve was computed from, and removes curves of scenarios without one.
    pub async fn refresh(&mut self) -> Result<Refreshed, StatisticsError> {
        if self.stored.is_none() {
            let rows = self.store.statistics(&Filter::default()).await?;
            self.stored = Some(
                rows.into_iter()
                    .map(|s| (s.scenario_id, s.fingerprint))
                    .collect(),
            );
        }
        // Only the scenarios small enough to keep are read: a million-job campaign's one scenario of
        // 100,000 records took some 25 MB of the coordinator's memory at every pass.
        let records = self.store.critical_speeds_up_to(MAX_KEPT_RECORDS).await?;
        let samples = scenario_samples(&records);
        let stored = self.stored.get_or_insert_default();
        // Scenarios too large to keep are treated like those without a curve: theirs is removed.
        let samples: Vec<ScenarioSample> = samples
            .into_iter()
            .filter(|s| s.vc_kmh.len() <= MAX_KEPT_RECORDS)
            .collect();
        let present: HashSet<i64> = samples.iter().map(|s| s.key.scenario_id).collect();
        let remove: Vec<i64> = stored
            .keys()
            .filter(|id| !present.contains(id))
            .copied()
            .collect();
        let scenarios = samples.len();
        let stale: Vec<(i64, u64, Vec<f64>)> = samples
            .into_iter()
            .filter_map(|s| {
                let seed = bootstrap_seed(self.campaign_seed, &s.key);
                let fp = SampleFingerprint::of(&s.vc_kmh, seed, REPLICATES);
                (stored.get(&s.key.scenario_id) != Some(&fp)).then_some((
                    s.key.scenario_id,
                    seed,
                    s.vc_kmh,
                ))
            })
            .collect();
        if stale.is_empty() && remove.is_empty() {
            return Ok(Refreshed {
                scenarios,
                ..Default::default()
            });
        }
        let curves = tokio::task::spawn_blocking(move || compute(&stale))
            .await
            .map_err(|e| StatisticsError::Task(e.to_string()))??;
        self.store.commit_statistics(&curves, &remove).await?;
        let stored = self.stored.get_or_insert_default();
        for id in &remove {
            stored.remove(id);
        }
        for c in &curves {
            stored.insert(c.scenario_id, c.fingerprint.clone());
        }
        Ok(Refreshed {
            scenarios,
            computed: curves.len(),
            removed: remove.len(),
        })
    }

    /// A pass whose failure is logged, not returned.
    pub async fn pass(&mut self) {
        match self.refresh().await {
            Ok(r) => {
                self.last_error = None;
                if r.computed + r.removed > 0 {
                    tracing::debug!(
                        computed = r.computed,
                        removed = r.removed,
                        scenarios = r.scenarios,
                        "scenario statistics stored"
                    );
                }
            }
            Err(e) => {
                let e = e.to_string();
                if self.last_error.as_ref() != Some(&e) {
                    tracing::warn!("{e} (tried again in {} s)", INTERVAL.as_secs());
                }
                self.last_error = Some(e);
            }
        }
    }
}

/// The default bootstrap of each `(scenario id, seed, sample)`, in stored form.
fn compute(stale: &[(i64, u64, Vec<f64>)]) -> Result<Vec<ScenarioStatistics>, StatisticsError> {
    let options = BootstrapOptions {
        replicates: REPLICATES,
        ..Default::default()
    };
    let jobs: Vec<(u64, &[f64])> = stale.iter().map(|(_, seed, s)| (*seed, &s[..])).collect();
    let now = now_ms();
    bootstrap_many(&jobs, &options)
        .into_iter()
        .zip(stale)
        .map(|(curve, (scenario_id, _, sample))| {
            let curve = curve.map_err(|source| StatisticsError::Bootstrap {
                scenario_id: *scenario_id,
                source,
            })?;
            ScenarioStatistics::new(*scenario_id, sample, &curve, now).ok_or_else(|| {
                StatisticsError::Task(format!(
                    "the curve of scenario {scenario_id} does not cover N_r = 1…N"
                ))
            })
        })
        .collect()
}

/// Runs a pass every [`INTERVAL`] (the first at once) until `stop` changes; returns the keeper for
/// [`last_pass`].
pub(super) fn spawn(
    mut keeper: StatisticsKeeper,
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<StatisticsKeeper> {
    tokio::spawn(async move {
        loop {
            let started = std::time::Instant::now();
            keeper.pass().await;
            let wait = INTERVAL.max(started.elapsed() * PACING);
            tokio::select! {
                _ = tokio::time::sleep(wait) => {}
                _ = stop.changed() => break,
            }
        }
        keeper
    })
}

/// The pass of a stopping coordinator: once the periodic task has ended and every write set queued
/// so far is committed, so that the curves are those of the final samples.
pub(super) async fn last_pass(task: tokio::task::JoinHandle<StatisticsKeeper>) {
    let mut keeper = match task.await {
        Ok(k) => k,
        Err(e) => {
            tracing::warn!("scenario statistics: the periodic task failed: {e}");
            return;
        }
    };
    if let Err(e) = keeper.store.sync().await {
        tracing::warn!("scenario statistics: not updated at the stop: {e}");
        return;
    }
    keeper.pass().await;
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;
    use crate::store::{CriticalRow, CriticalValue, SqliteStore, WriteSet};
    use wvbi_core::stats::bootstrap;
    use wvbi_core::CampaignSources;

    /// The paper campaign with two scenarios (Lane 1 at 70°, Lane 4 at 110°), one gust, three speeds
    /// and five records.
    fn sources() -> CampaignSources {
        let mut src = CampaignSources::embedded_paper();
        let head = src
            .campaign_text
            .split("[matrix]")
            .next()
            .unwrap()
            .to_string();
        src.campaign_text = format!(
            "{head}[matrix]\ncases = [{{ lane = 1, beta_deg = [70] }}, {{ lane = 4, beta_deg = [110] }}]\n\
             gusts_m_s = [28.16]\nvehicles = [\"vehicle1\"]\n\
             speeds = {{ from = 20, to = 40, step = 10, unit = \"mph\" }}\nrecords = 5\n"
        );
        src
    }

    fn value(kmh: f64, censored: bool) -> Option<CriticalValue> {
        Some(CriticalValue {
            m_s: kmh / 3.6,
            kmh,
            speed: None,
            censored,
            first_accident_kmh: None,
            governing: None,
        })
    }

    /// Chain ids (from 1) of scenario `scenario` (from 1), by record.
    async fn chains(s: &dyn CampaignStore, scenario: u32) -> Vec<u64> {
        let l = s.load().await.unwrap();
        (0..l.chains.len())
            .filter(|&i| l.chains[i].scenario == scenario - 1)
            .map(|i| i as u64 + 1)
            .collect()
    }

    async fn decide(s: &dyn CampaignStore, rows: Vec<(u64, Option<CriticalValue>)>) {
        let critical = rows
            .into_iter()
            .map(|(chain_id, value)| CriticalRow { chain_id, value })
            .collect();
        s.commit(WriteSet {
            critical,
            ..Default::default()
        })
        .await
        .unwrap();
    }

    /// The stored curves equal, bit for bit, the bootstrap computed now from the store's samples.
    async fn stored_equal_on_demand(s: &dyn CampaignStore, seed: u64) {
        let samples = scenario_samples(&s.critical_speeds(&Filter::default()).await.unwrap());
        let stored = s.statistics(&Filter::default()).await.unwrap();
        assert_eq!(stored.len(), samples.len());
        for (st, sa) in stored.iter().zip(&samples) {
            let bseed = bootstrap_seed(seed, &sa.key);
            let now = bootstrap(&sa.vc_kmh, bseed, &BootstrapOptions::default()).unwrap();
            assert_eq!(st.scenario_id, sa.key.scenario_id);
            assert_eq!(
                st.fingerprint,
                SampleFingerprint::of(&sa.vc_kmh, bseed, 1000)
            );
            assert_eq!(
                ScenarioStatistics::encode_points(&st.points),
                ScenarioStatistics::encode_points(&now.points)
            );
            assert_eq!(st.curve(), now);
        }
    }

    #[tokio::test]
    async fn curves_follow_the_samples_and_survive_a_restart() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("t.wvbi.sqlite");
        let src = sources();
        let campaign = src.build().unwrap();
        let seed = campaign.spec.seed;
        let store: Arc<dyn CampaignStore> =
            Arc::new(SqliteStore::open_coordinator(&db).await.unwrap());
        store.apply_campaign(&src, &campaign).await.unwrap();
        let (one, two) = (chains(&*store, 1).await, chains(&*store, 2).await);
        // Scenario 1: censored at the top, zero and spread values; scenario 2: unsafe at every speed.
        decide(
            &*store,
            vec![
                (one[0], value(64.37376, true)),
                (one[1], value(0.0, false)),
                (one[2], value(48.28032, false)),
                (one[3], value(64.37376, true)),
                (two[0], value(0.0, false)),
                (two[1], value(0.0, false)),
            ],
        )
        .await;
        let mut keeper = StatisticsKeeper::new(store.clone(), seed);
        let r = keeper.refresh().await.unwrap();
        assert_eq!((r.scenarios, r.computed, r.removed), (2, 2, 0));
        stored_equal_on_demand(&*store, seed).await;
        assert_eq!(keeper.refresh().await.unwrap().computed, 0);
        store.close().await;
        drop(store);

        // A restarted coordinator reads the fingerprints back and recomputes nothing unchanged.
        let store: Arc<dyn CampaignStore> =
            Arc::new(SqliteStore::open_coordinator(&db).await.unwrap());
        let mut keeper = StatisticsKeeper::new(store.clone(), seed);
        assert_eq!(keeper.refresh().await.unwrap().computed, 0);
        // One more decided record: only its scenario is recomputed.
        decide(&*store, vec![(two[2], value(32.18688, false))]).await;
        let before = store.statistics(&Filter::default()).await.unwrap();
        let r = keeper.refresh().await.unwrap();
        assert_eq!((r.computed, r.removed), (1, 0));
        let after = store.statistics(&Filter::default()).await.unwrap();
        assert_eq!(after[0], before[0]);
        assert_eq!(after[1].fingerprint.records, 3);
        stored_equal_on_demand(&*store, seed).await;
        // A scenario whose every V_c is undecided again loses its curve.
        decide(&*store, two.iter().map(|&c| (c, None)).collect()).await;
        let r = keeper.refresh().await.unwrap();
        assert_eq!((r.scenarios, r.computed, r.removed), (1, 0, 1));
        assert_eq!(store.statistics(&Filter::default()).await.unwrap().len(), 1);
        store.close().await;
    }
}
