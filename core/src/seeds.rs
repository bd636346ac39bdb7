//! Counter-based seeds (docs/physics.md, seeds).
//!
//! Every stochastic record is a pure function of the campaign seed, what it is, and the *values* that
//! identify it — never of list positions, so that adding a gust level or reordering the campaign file
//! changes no existing record:
//!
//! - wind record: (group angle in millidegrees, nominal U_3s in mm/s, record index);
//! - road record: (record index, track separation in mm).
//!
//! Values are rounded to those integer units before hashing, so 28.16 and 28.160000001 are the same key.
//! The 64-bit `record_seed` is the first 8 bytes (little endian) of
//! SHA-256(`"wvbi/v1/" kind "/"` ‖ campaign seed ‖ key integers), all integers as 8-byte little endian.
//! A record's random numbers come from ChaCha8 keyed with SHA-256(`"wvbi/v1/rng"` ‖ record_seed), one
//! ChaCha stream per independent block (e.g. per wind component and frequency), so that blocks can be
//! generated in any order or in parallel and give the same numbers.

use rand::RngCore;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

/// What a seed is for; part of the hashed key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeedKind {
    Wind,
    Road,
    /// The bootstrap of a scenario's V_c sample (paper Eq. 7, docs/physics.md §8).
    Bootstrap,
}

impl SeedKind {
    fn tag(self) -> &'static str {
        match self {
            SeedKind::Wind => "wind",
            SeedKind::Road => "road",
            SeedKind::Bootstrap => "bootstrap",
        }
    }
}

/// Rounds a value to integer thousandths (millidegrees, mm/s, mm).
pub fn milli(value: f64) -> i64 {
    (value * 1000.0).round() as i64
}

/// The 64-bit seed of a record.
pub fn record_seed(campaign_seed: u64, kind: SeedKind, key: &[i64]) -> u64 {
    let mut h = Sha256::new();
    h.update(b"wvbi/v1/");
    h.update(kind.tag().as_bytes());
    h.update(b"/");
    h.update(campaign_seed.to_le_bytes());
    for k in key {
        h.update(k.to_le_bytes());
    }
    let d = h.finalize();
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[..8]);
    u64::from_le_bytes(b)
}

/// Seed of wind record `record` of the wind group with angle `group_angle_deg` at gust level `u3s`.
pub fn wind_record_seed(campaign_seed: u64, group_angle_deg: f64, u3s: f64, record: u64) -> u64 {
    record_seed(
        campaign_seed,
        SeedKind::Wind,
        &[milli(group_angle_deg), milli(u3s), record as i64],
    )
}

/// Seed of road record `record` for tracks `track_distance` metres apart.
pub fn road_record_seed(campaign_seed: u64, record: u64, track_distance: f64) -> u64 {
    record_seed(
        campaign_seed,
        SeedKind::Road,
        &[record as i64, milli(track_distance)],
    )
}

/// Seed of the bootstrap of scenario (β, lane, U_3s, vehicle) (docs/physics.md §8).
///
/// SHA-256(`"wvbi/v1/bootstrap/"` ‖ campaign seed ‖ β in millidegrees ‖ lane ‖ U_3s in mm/s ‖ byte length
/// of the vehicle name ‖ its UTF-8 bytes), first 8 bytes little endian, integers as 8-byte little endian:
/// the same rounding of values to keys as the records', and the name is length-prefixed so that no two
/// keys share their bytes.
pub fn scenario_seed(campaign_seed: u64, beta_deg: f64, lane: u32, u3s: f64, vehicle: &str) -> u64 {
    let mut h = Sha256::new();
    h.update(b"wvbi/v1/");
    h.update(SeedKind::Bootstrap.tag().as_bytes());
    h.update(b"/");
    h.update(campaign_seed.to_le_bytes());
    for k in [
        milli(beta_deg),
        i64::from(lane),
        milli(u3s),
        vehicle.len() as i64,
    ] {
        h.update(k.to_le_bytes());
    }
    h.update(vehicle.as_bytes());
    let d = h.finalize();
    let mut b = [0u8; 8];
    b.copy_from_slice(&d[..8]);
    u64::from_le_bytes(b)
}

/// The ChaCha key of a record's random numbers.
pub fn rng_key(record_seed: u64) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(b"wvbi/v1/rng");
    h.update(record_seed.to_le_bytes());
    h.finalize().into()
}

/// Stream `stream` under a record's key (see [`rng_key`]).
pub fn stream_from_key(key: &[u8; 32], stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::from_seed(*key);
    rng.set_stream(stream);
    rng
}

/// The random-number stream `stream` of a record.
pub fn stream(record_seed: u64, stream: u64) -> ChaCha8Rng {
    stream_from_key(&rng_key(record_seed), stream)
}

/// A uniformly distributed point on the unit circle, (cos θ, sin θ) with θ uniform in [0, 2π).
///
/// Drawn by rejection from the square and normalised with `sqrt`, which is correctly rounded in IEEE 754:
/// no trigonometric function, so the same bits on every CPU.
#[inline]
pub fn unit_phasor(rng: &mut ChaCha8Rng) -> (f64, f64) {
    const SCALE: f64 = 1.0 / (1u64 << 53) as f64;
    loop {
        let x = ((rng.next_u64() >> 11) as f64 * SCALE) * 2.0 - 1.0;
        let y = ((rng.next_u64() >> 11) as f64 * SCALE) * 2.0 - 1.0;
        let r2 = x * x + y * y;
        if r2 <= 1.0 && r2 > 1e-12 {
            let r = r2.sqrt();
            return (x / r, y / r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_values_not_positions() {
        let a = wind_record_seed(7, 110.0, 28.16, 3);
        assert_eq!(a, wind_record_seed(7, 110.000_000_1, 28.160_000_1, 3));
        assert_ne!(a, wind_record_seed(7, 110.0, 28.16, 4));
        assert_ne!(a, wind_record_seed(7, 100.0, 28.16, 3));
        assert_ne!(a, wind_record_seed(8, 110.0, 28.16, 3));
        assert_ne!(road_record_seed(7, 3, 2.2), road_record_seed(7, 3, 2.0));
        let s = scenario_seed(7, 110.0, 4, 28.16, "vehicle1");
        assert_eq!(
            s,
            scenario_seed(7, 110.000_000_1, 4, 28.160_000_1, "vehicle1")
        );
        assert_ne!(s, scenario_seed(7, 110.0, 1, 28.16, "vehicle1"));
        assert_ne!(s, scenario_seed(7, 110.0, 4, 28.16, "vehicle2"));
        assert_ne!(s, scenario_seed(8, 110.0, 4, 28.16, "vehicle1"));
        assert_ne!(s, scenario_seed(7, 110.0, 4, 34.13, "vehicle1"));
        // Kinds are separated even for colliding integers.
        assert_ne!(
            record_seed(1, SeedKind::Wind, &[1, 2]),
            record_seed(1, SeedKind::Road, &[1, 2])
        );
    }

    #[test]
    fn phasors_are_unit_and_uniform() {
        let mut rng = stream(42, 0);
        let n = 200_000;
        let (mut sc, mut ss, mut s2) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let (c, s) = unit_phasor(&mut rng);
            assert!((c * c + s * s - 1.0).abs() < 1e-14);
            sc += c;
            ss += s;
            s2 += c * c - s * s; // E[cos 2θ] = 0
        }
        // Each mean has standard deviation √(1/2n) ≈ 0.0016; allow 5σ.
        let tol = 5.0 * (0.5 / n as f64).sqrt();
        assert!(
            (sc / n as f64).abs() < tol
                && (ss / n as f64).abs() < tol
                && (s2 / n as f64).abs() < tol
        );
    }

    #[test]
    fn streams_are_independent_and_repeatable() {
        let a: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(5, 1), |r, _| Some(r.next_u64()))
            .collect();
        let b: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(5, 1), |r, _| Some(r.next_u64()))
            .collect();
        let c: Vec<u64> = (0..4)
            .map(|_| 0)
            .scan(stream(5, 2), |r, _| Some(r.next_u64()))
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
