//! Stored bootstrap curves of the scenarios' V_c samples (paper §4.1, Eq. 7; docs/physics.md §8): the
//! rows of `scenario_statistics`, the fingerprint that says which sample, seed and method a curve was
//! computed from, and the byte layout of a curve. The coordinator keeps them current
//! (`service/statistics.rs`); `wvbi results --stats` uses a stored curve only when its fingerprint is
//! the one of the sample it reads, so a stale or foreign row can never change a printed number.

use sha2::{Digest, Sha256};
use wvbi_core::stats::bootstrap::METHOD_VERSION;
use wvbi_core::stats::{BootstrapCurve, BootstrapPoint, PercentileMethod};

use super::StoreError;

/// Layout version of a stored curve: per N_r = 1 … N, five little-endian binary64 values (mean, P2.5,
/// P97.5, W95, Ŵ95 with NaN for "undefined").
pub const CURVE_FORMAT: u32 = 1;

/// Bytes per N_r in a stored curve.
const POINT_BYTES: usize = 5 * 8;

/// What a stored curve was computed from; a curve serves a sample only if the fingerprints are equal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SampleFingerprint {
    /// Decided records in the sample (N).
    pub records: u64,
    /// SHA-256 (hex) of the sample's km/h values, 8-byte little-endian binary64 each, in record order.
    pub sample_sha256: String,
    /// Resamples per N_r (B).
    pub replicates: u32,
    /// The scenario's bootstrap seed ([`wvbi_core::seeds::scenario_seed`]).
    pub seed: u64,
    /// [`METHOD_VERSION`] of the build that computed it.
    pub method_version: u32,
    /// [`CURVE_FORMAT`] of the build that stored it.
    pub format_version: u32,
}

impl SampleFingerprint {
    /// The fingerprint of the bootstrap with `replicates` resamples per N_r = 1 … N of `vc_kmh` (km/h,
    /// in record order) with `seed`, as this build computes and stores it.
    pub fn of(vc_kmh: &[f64], seed: u64, replicates: usize) -> SampleFingerprint {
        SampleFingerprint {
            records: vc_kmh.len() as u64,
            sample_sha256: sample_sha256(vc_kmh),
            replicates: u32::try_from(replicates).unwrap_or(u32::MAX),
            seed,
            method_version: METHOD_VERSION,
            format_version: CURVE_FORMAT,
        }
    }
}

/// SHA-256 (lower-case hex) of `values` as 8-byte little-endian binary64, in order.
pub fn sample_sha256(values: &[f64]) -> String {
    let mut h = Sha256::new();
    for v in values {
        h.update(v.to_bits().to_le_bytes());
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// One scenario's stored bootstrap curve.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioStatistics {
    pub scenario_id: i64,
    pub fingerprint: SampleFingerprint,
    /// N_r = 1 … N, ascending, without replicate means.
    pub points: Vec<BootstrapPoint>,
    /// When it was computed, ms since the Unix epoch.
    pub computed_ms: i64,
}

impl ScenarioStatistics {
    /// The stored form of `curve`, the bootstrap of `vc_kmh` over N_r = 1 … N; `None` when the curve is
    /// not that (another N_r range, another sample size, or replicate means kept).
    pub fn new(
        scenario_id: i64,
        vc_kmh: &[f64],
        curve: &BootstrapCurve,
        computed_ms: i64,
    ) -> Option<ScenarioStatistics> {
        let full = curve.sample_size == vc_kmh.len()
            && curve.points.len() == vc_kmh.len()
            && curve
                .points
                .iter()
                .enumerate()
                .all(|(i, p)| p.n_r == i + 1 && p.replicate_means.is_none());
        full.then(|| ScenarioStatistics {
            scenario_id,
            fingerprint: SampleFingerprint::of(vc_kmh, curve.seed, curve.replicates),
            points: curve.points.clone(),
            computed_ms,
        })
    }

    /// The curve as [`wvbi_core::stats::bootstrap`] gives it for the fingerprinted sample and seed.
    pub fn curve(&self) -> BootstrapCurve {
        BootstrapCurve {
            seed: self.fingerprint.seed,
            sample_size: self.fingerprint.records as usize,
            replicates: self.fingerprint.replicates as usize,
            method: PercentileMethod::LinearType7,
            points: self.points.clone(),
        }
    }

    /// The points in the stored layout ([`CURVE_FORMAT`]).
    pub fn encode_points(points: &[BootstrapPoint]) -> Vec<u8> {
        let mut out = Vec::with_capacity(points.len() * POINT_BYTES);
        for p in points {
            for v in [
                p.mean,
                p.p2_5,
                p.p97_5,
                p.w95,
                p.w95_normalised.unwrap_or(f64::NAN),
            ] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// The points of a stored curve of scenario `scenario_id` with `records` points (N_r = 1 … N).
    pub fn decode_points(
        scenario_id: i64,
        bytes: &[u8],
        records: u64,
    ) -> Result<Vec<BootstrapPoint>, StoreError> {
        if bytes.len() as u64 != records.saturating_mul(POINT_BYTES as u64) {
            return Err(StoreError::Corrupt(format!(
                "scenario_statistics of scenario {scenario_id}: a curve of {} bytes for {records} records \
                 (expected {} bytes)",
                bytes.len(),
                records.saturating_mul(POINT_BYTES as u64)
            )));
        }
        Ok(bytes
            .chunks_exact(POINT_BYTES)
            .enumerate()
            .map(|(i, c)| {
                let f = |k: usize| {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&c[8 * k..8 * k + 8]);
                    f64::from_le_bytes(b)
                };
                let w = f(4);
                BootstrapPoint {
                    n_r: i + 1,
                    mean: f(0),
                    p2_5: f(1),
                    p97_5: f(2),
                    w95: f(3),
                    w95_normalised: (!w.is_nan()).then_some(w),
                    replicate_means: None,
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;
    use wvbi_core::stats::{bootstrap, BootstrapOptions};

    #[test]
    fn a_curve_survives_its_bytes_bit_for_bit() {
        let vc = [0.0, 0.0, 80.4672, 96.56064, 128.7475, -0.0];
        let curve = bootstrap(&vc, 42, &BootstrapOptions::default()).unwrap();
        let s = ScenarioStatistics::new(3, &vc, &curve, 1).unwrap();
        let bytes = ScenarioStatistics::encode_points(&s.points);
        assert_eq!(bytes.len(), 6 * 40);
        let back = ScenarioStatistics::decode_points(3, &bytes, 6).unwrap();
        assert_eq!(ScenarioStatistics::encode_points(&back), bytes);
        for (a, b) in back.iter().zip(&curve.points) {
            assert_eq!(a.n_r, b.n_r);
            assert_eq!(a.mean.to_bits(), b.mean.to_bits());
            assert_eq!(
                a.w95_normalised.map(f64::to_bits),
                b.w95_normalised.map(f64::to_bits)
            );
        }
        assert!(ScenarioStatistics::decode_points(3, &bytes[1..], 6).is_err());
        // Only the full default curve has a stored form.
        let part = BootstrapOptions {
            max_records: Some(5),
            ..Default::default()
        };
        let part = bootstrap(&vc, 42, &part).unwrap();
        assert!(ScenarioStatistics::new(3, &vc, &part, 1).is_none());
    }

    #[test]
    fn fingerprints_follow_values_order_seed_and_replicates() {
        let a = SampleFingerprint::of(&[1.0, 2.0], 7, 1000);
        assert_eq!(a, SampleFingerprint::of(&[1.0, 2.0], 7, 1000));
        assert_ne!(a, SampleFingerprint::of(&[2.0, 1.0], 7, 1000));
        assert_ne!(a, SampleFingerprint::of(&[1.0, 2.0], 8, 1000));
        assert_ne!(a, SampleFingerprint::of(&[1.0, 2.0], 7, 999));
        assert_ne!(a, SampleFingerprint::of(&[1.0, 2.0, 3.0], 7, 1000));
        // Bits, not values: −0 is not +0.
        assert_ne!(sample_sha256(&[0.0]), sample_sha256(&[-0.0]));
        assert_eq!(a.sample_sha256.len(), 64);
    }
}
