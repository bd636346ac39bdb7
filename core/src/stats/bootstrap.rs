//! Bootstrap of a scenario's critical-speed sample: paper §4.1, Eq. 7 and Figs. 8–10
//! (docs/physics.md §8).
//!
//! For every sample size N_r, B resamples of N_r values are drawn with replacement from the sample
//! V_c = [V_c,1 … V_c,N]; each resample's mean is a *replicate mean*. Per N_r the result holds the mean
//! of the replicate means, their 2.5th and 97.5th percentiles, W95 = P97.5 − P2.5 and the normalised
//! width Ŵ95 = W95 / mean (Eq. 7).
//!
//! **Percentiles** are those of linear interpolation between order statistics ("type 7" of Hyndman &
//! Fan, the default of R and NumPy): with the B replicate means sorted, x_(0) ≤ … ≤ x_(B−1), the
//! p-quantile is x_(j) + (h − j)(x_(j+1) − x_(j)) with h = (B − 1) p and j = ⌊h⌋.
//!
//! **Random numbers.** N_r's resamples come from ChaCha8 stream N_r under the key of the scenario seed
//! ([`crate::seeds::scenario_seed`], [`crate::seeds::stream`]), so each N_r is independent of which
//! other sizes are computed, in which order or on which thread. Indices are drawn with Lemire's
//! multiply-and-shift method on 32-bit words, with its rejection step, so they are exactly uniform.

use rand::{Rng, RngCore};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::error::{check_sample, StatsError};
use crate::seeds;

/// Version of the numbers [`bootstrap`] gives: bump it whenever a change makes the same sample, seed
/// and options give other bits (draws, index method, summation order, percentiles), so that curves
/// stored by an older build are recognised as stale and recomputed.
pub const METHOD_VERSION: u32 = 1;

/// How the percentiles of the replicate means are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum PercentileMethod {
    /// Linear interpolation between order statistics at h = (B − 1) p (Hyndman & Fan type 7).
    #[serde(rename = "linear-type7")]
    LinearType7,
}

/// Settings of a bootstrap (paper §4.1: B = 1000, N_r = 1 … N).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BootstrapOptions {
    /// Resamples per N_r (B).
    pub replicates: usize,
    /// Smallest N_r (at least 1).
    pub min_records: usize,
    /// Largest N_r; `None` is the sample size N. At most N.
    pub max_records: Option<usize>,
    /// Keep every replicate mean, in draw order, for a scatter figure (paper Fig. 8).
    pub keep_replicates: bool,
}

impl Default for BootstrapOptions {
    fn default() -> Self {
        BootstrapOptions {
            replicates: 1000,
            min_records: 1,
            max_records: None,
            keep_replicates: false,
        }
    }
}

/// The bootstrap at one sample size N_r.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BootstrapPoint {
    /// Resample size N_r.
    pub n_r: usize,
    /// Mean of the B replicate means (paper's V̄_c*).
    pub mean: f64,
    /// 2.5th percentile of the replicate means.
    pub p2_5: f64,
    /// 97.5th percentile of the replicate means.
    pub p97_5: f64,
    /// W95 = P97.5 − P2.5.
    pub w95: f64,
    /// Ŵ95 = W95 / mean (Eq. 7); `None` when the mean is 0, i.e. every record fails at the lowest speed
    /// ("unsafe at every speed").
    pub w95_normalised: Option<f64>,
    /// The B replicate means in draw order, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replicate_means: Option<Vec<f64>>,
}

/// The bootstrap of one scenario over a range of N_r (paper Figs. 9–10).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BootstrapCurve {
    /// The seed the resamples were drawn with.
    pub seed: u64,
    /// Sample size N.
    pub sample_size: usize,
    /// Resamples per N_r (B).
    pub replicates: usize,
    /// How the percentiles were computed.
    pub method: PercentileMethod,
    /// One point per N_r, ascending.
    pub points: Vec<BootstrapPoint>,
}

/// Bootstrap of `sample` for every N_r of `options` (paper Eq. 7).
pub fn bootstrap(
    sample: &[f64],
    seed: u64,
    options: &BootstrapOptions,
) -> Result<BootstrapCurve, StatsError> {
    check_sample("bootstrap", sample)?;
    let (lo, hi) = record_range(sample.len(), options)?;
    let key = seeds::rng_key(seed);
    let mut buffer = Vec::with_capacity(options.replicates);
    let points = (lo..=hi)
        .map(|n_r| {
            let mut rng = seeds::stream_from_key(&key, n_r as u64);
            bootstrap_point(sample, n_r, options, &mut rng, &mut buffer)
        })
        .collect();
    Ok(BootstrapCurve {
        seed,
        sample_size: sample.len(),
        replicates: options.replicates,
        method: PercentileMethod::LinearType7,
        points,
    })
}

/// Bootstraps of many scenarios, each `(seed, sample)`, in parallel; every curve is the one
/// [`bootstrap`] gives for that scenario alone.
pub fn bootstrap_many(
    scenarios: &[(u64, &[f64])],
    options: &BootstrapOptions,
) -> Vec<Result<BootstrapCurve, StatsError>> {
    scenarios
        .par_iter()
        .map(|(seed, sample)| bootstrap(sample, *seed, options))
        .collect()
}

/// The N_r range of `options` for a sample of `n` values.
fn record_range(n: usize, options: &BootstrapOptions) -> Result<(usize, usize), StatsError> {
    let hi = options.max_records.unwrap_or(n);
    if options.replicates < 2 {
        return Err(invalid(format!(
            "replicates must be at least 2, got {}",
            options.replicates
        )));
    }
    if options.min_records < 1 || options.min_records > hi || hi > n {
        return Err(invalid(format!(
            "record range {}..={hi} must lie within 1..={n}",
            options.min_records
        )));
    }
    if n > u32::MAX as usize {
        return Err(invalid(format!("sample of {n} values is too large")));
    }
    Ok((options.min_records, hi))
}

fn invalid(message: String) -> StatsError {
    StatsError::Invalid {
        what: "bootstrap",
        message,
    }
}

/// The bootstrap at one N_r, with `rng` the stream of that N_r; `buffer` is reused across calls.
fn bootstrap_point(
    sample: &[f64],
    n_r: usize,
    options: &BootstrapOptions,
    rng: &mut ChaCha8Rng,
    buffer: &mut Vec<f64>,
) -> BootstrapPoint {
    replicate_means(sample, n_r, options.replicates, rng, buffer);
    let mean = buffer.iter().sum::<f64>() / buffer.len() as f64;
    let kept = options.keep_replicates.then(|| buffer.clone());
    let p2_5 = percentile_type7(buffer, 0.025);
    let p97_5 = percentile_type7(buffer, 0.975);
    let w95 = p97_5 - p2_5;
    BootstrapPoint {
        n_r,
        mean,
        p2_5,
        p97_5,
        w95,
        w95_normalised: (mean != 0.0).then(|| w95 / mean),
        replicate_means: kept,
    }
}

/// Fills `out` with `replicates` means of `n_r` values drawn with replacement from `sample`.
///
/// Each replicate takes n_r 32-bit words from the stream in one block fill (then one more word per
/// rare rejection of [`bounded_index`]).
fn replicate_means(
    sample: &[f64],
    n_r: usize,
    replicates: usize,
    rng: &mut ChaCha8Rng,
    out: &mut Vec<f64>,
) {
    out.clear();
    let n = sample.len() as u32;
    let size = n_r as f64;
    let mut words = vec![0u32; n_r];
    for _ in 0..replicates {
        rng.fill(&mut words[..]);
        let sum: f64 = words
            .iter()
            .map(|&w| sample[bounded_index(w, rng, n)])
            .sum();
        out.push(sum / size);
    }
}

/// A uniform index in 0..n (n ≥ 1) from the word `w`, by Lemire's method ("Fast random integer
/// generation in an interval", 2019): exact, with a division and further words from `rng` only in the
/// rare rejection branch.
#[inline]
fn bounded_index(w: u32, rng: &mut ChaCha8Rng, n: u32) -> usize {
    let mut m = u64::from(w) * u64::from(n);
    if (m as u32) < n {
        let threshold = n.wrapping_neg() % n;
        while (m as u32) < threshold {
            m = u64::from(rng.next_u32()) * u64::from(n);
        }
    }
    (m >> 32) as usize
}

/// The p-quantile of `values` (non-empty) by linear interpolation between order statistics (type 7);
/// reorders `values` (selection, not a full sort).
pub fn percentile_type7(values: &mut [f64], p: f64) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = (n - 1) as f64 * p.clamp(0.0, 1.0);
    let j = (h.floor() as usize).min(n - 1);
    let frac = h - j as f64;
    let (_, at, right) = values.select_nth_unstable_by(j, f64::total_cmp);
    let low = *at;
    if frac == 0.0 || right.is_empty() {
        return low;
    }
    let high = right.iter().copied().fold(f64::INFINITY, f64::min);
    low + frac * (high - low)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type7_matches_hand_values() {
        // Sorted 1..=5: h = 4 p. p = 0.025 → h = 0.1 → 1.1; p = 0.975 → h = 3.9 → 4.9.
        let mut v = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert!((percentile_type7(&mut v, 0.025) - 1.1).abs() < 1e-12);
        assert!((percentile_type7(&mut v, 0.975) - 4.9).abs() < 1e-12);
        assert_eq!(percentile_type7(&mut v, 0.5), 3.0);
        assert_eq!(percentile_type7(&mut v, 0.0), 1.0);
        assert_eq!(percentile_type7(&mut v, 1.0), 5.0);
    }

    #[test]
    fn indices_are_in_range_and_uniform() {
        let mut rng = seeds::stream(1, 0);
        let mut counts = [0usize; 7];
        let draws = 70_000;
        for _ in 0..draws {
            let w = rng.next_u32();
            counts[bounded_index(w, &mut rng, 7)] += 1;
        }
        // Each count is binomial(70 000, 1/7): σ ≈ 92.6; allow 5σ.
        for c in counts {
            assert!((c as f64 - 10_000.0).abs() < 5.0 * 92.6, "{counts:?}");
        }
    }

    #[test]
    fn rejects_bad_ranges() {
        let s = [1.0, 2.0, 3.0];
        let too_far = BootstrapOptions {
            max_records: Some(4),
            ..Default::default()
        };
        assert!(bootstrap(&s, 1, &too_far).is_err());
        assert!(bootstrap(&[], 1, &BootstrapOptions::default()).is_err());
        assert!(bootstrap(&[1.0, f64::NAN], 1, &BootstrapOptions::default()).is_err());
    }
}
