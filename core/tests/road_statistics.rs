//! Generated pavements against ISO 8608 and the two-track coherence (docs/physics.md §2).
//!
//! The checks use the whole synthesised period, whose DFT returns each harmonic's coefficient exactly.
//! Harmonic k of a track has power (a² + b² + 2ab cos Δ)/2 with Δ uniform, so averaged over M harmonics
//! the PSD estimate has relative standard deviation ≈ √(Σ 2a²b²)/Σ(a² + b²) (≤ 1/√(2M)); a co-coherence
//! over M harmonics has standard deviation ≈ (1 − γ²)/√M. Tests allow 4.5 standard deviations.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{paper_campaign, small_campaign};
use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;
use wvbi_core::config::Kernels;
use wvbi_core::road::profile::Track;
use wvbi_core::road::{RoadCoherence, RoadGenerator};
use wvbi_core::seeds::road_record_seed;

fn spectrum(x: &[f64]) -> Vec<Complex64> {
    let mut b: Vec<Complex64> = x.iter().map(|v| Complex64::new(*v, 0.0)).collect();
    FftPlanner::new().plan_fft_forward(b.len()).process(&mut b);
    let n = b.len() as f64;
    b.iter().map(|z| z * (2.0 / n)).collect() // harmonic coefficient c_k
}

#[test]
fn psd_follows_iso_8608_with_slope_minus_two() {
    let c = paper_campaign();
    let g = RoadGenerator::new(&c, Kernels::Native, 2.2);
    let (w, l) = g.full_period(road_record_seed(c.spec.seed, 0, 2.2));
    let dn = g.settings.dn;
    let (sw, sl) = (spectrum(&w), spectrum(&l));
    let mut pts = Vec::new();
    for (lo, hi) in [
        (0.005, 0.01),
        (0.02, 0.04),
        (0.08, 0.12),
        (0.3, 0.5),
        (1.0, 2.0),
        (4.0, 8.0),
        (12.0, 18.0),
    ] {
        let ks = (lo / dn).ceil() as usize..=(hi / dn).floor() as usize;
        let m = ks.clone().count() as f64;
        for s in [&sw, &sl] {
            // G(n) estimate per harmonic = |c_k|²/(2Δn); compare the band mean of estimate/target with 1.
            let ratio: f64 = ks
                .clone()
                .map(|k| {
                    s[k].norm_sqr()
                        / (2.0 * dn)
                        / wvbi_core::road::iso8608::displacement_psd(&g.settings, k as f64 * dn)
                })
                .sum::<f64>()
                / m;
            let sd = 1.0 / (2.0 * m).sqrt();
            assert!(
                (ratio - 1.0).abs() < 4.5 * sd,
                "band {lo}-{hi}: ratio {ratio:.4} (sd {sd:.4})"
            );
        }
        let mean_psd: f64 = ks
            .clone()
            .map(|k| sw[k].norm_sqr() / (2.0 * dn))
            .sum::<f64>()
            / m;
        let n_mid = ks.clone().map(|k| (k as f64 * dn).ln()).sum::<f64>() / m;
        pts.push((n_mid, mean_psd.ln(), 1.0 / (2.0 * m).sqrt()));
    }
    // Least-squares slope of ln G against ln n.
    let np = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / np,
        pts.iter().map(|p| p.1).sum::<f64>() / np,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / sxx;
    let sd = pts.iter().map(|p| p.2).fold(0.0, f64::max) / sxx.sqrt();
    assert!(
        (slope + 2.0).abs() < 4.5 * sd + 0.01,
        "slope {slope:.4} (sd {sd:.4})"
    );
}

#[test]
fn two_track_coherence_is_gamma_not_its_root() {
    let c = paper_campaign();
    let d = 2.2;
    let g = RoadGenerator::new(&c, Kernels::Native, d);
    let coh = RoadCoherence::Isotropic;
    let (w, l) = g.full_period(road_record_seed(c.spec.seed, 3, d));
    let (sw, sl) = (spectrum(&w), spectrum(&l));
    let dn = g.settings.dn;
    for (lo, hi) in [
        (0.005, 0.01),
        (0.02, 0.03),
        (0.05, 0.06),
        (0.1, 0.12),
        (0.2, 0.25),
    ] {
        let ks: Vec<usize> = ((lo / dn).ceil() as usize..=(hi / dn).floor() as usize).collect();
        let (mut sxy, mut sxx, mut syy, mut tw, mut gw, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for &k in &ks {
            sxy += (sw[k] * sl[k].conj()).re;
            sxx += sw[k].norm_sqr();
            syy += sl[k].norm_sqr();
            let gk = wvbi_core::road::iso8608::displacement_psd(&g.settings, k as f64 * dn);
            tw += gk * coh.gamma(k as f64 * dn, d);
            gw += gk;
            g2 += gk * gk;
        }
        let est = sxy / (sxx * syy).sqrt();
        let target = tw / gw;
        // The band sums weight harmonics by their power: the effective count is (Σ G)²/Σ G².
        let m_eff = gw * gw / g2;
        let sd = (1.0 - target * target) / m_eff.sqrt();
        assert!(
            (est - target).abs() < 4.5 * sd + 1e-3,
            "band {lo}-{hi}: {est:.4} vs γ {target:.4} (√γ would be {:.4})",
            target.sqrt()
        );
    }
}

#[test]
fn full_and_none_coherence_models() {
    let full = small_campaign("[road]\ncoherence = \"full\"\n");
    let g = RoadGenerator::new(&full, Kernels::Native, 2.0);
    let p = g.generate(5);
    // Identical up to the rounding of the real and imaginary halves of the shared FFT.
    let max = p
        .windward
        .iter()
        .zip(&p.leeward)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(max < 1e-15, "full coherence: tracks differ by {max}");
    let none = small_campaign("[road]\ncoherence = \"none\"\n");
    let g = RoadGenerator::new(&none, Kernels::Native, 2.0);
    let (w, l) = g.full_period(5);
    let (sw, sl) = (spectrum(&w), spectrum(&l));
    let ks = 100..2000usize; // 0.01–0.2 cycles/m
    let (mut sxy, mut sxx, mut syy, mut gw, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in ks {
        sxy += (sw[k] * sl[k].conj()).re;
        sxx += sw[k].norm_sqr();
        syy += sl[k].norm_sqr();
        let gk = wvbi_core::road::iso8608::displacement_psd(&g.settings, k as f64 * g.settings.dn);
        gw += gk;
        g2 += gk * gk;
    }
    // Power-weighted sums: effective count (Σ G)²/Σ G².
    let est = sxy / (sxx * syy).sqrt();
    assert!(
        est.abs() < 4.5 / (gw * gw / g2).sqrt(),
        "independent tracks: co-coherence {est}"
    );
}

#[test]
fn variance_and_length_and_interpolation() {
    let c = paper_campaign();
    let g = RoadGenerator::new(&c, Kernels::Native, 2.2);
    let seed = road_record_seed(c.spec.seed, 1, 2.2);
    let (w, _) = g.full_period(seed);
    let var = w.iter().map(|v| v * v).sum::<f64>() / w.len() as f64;
    let target = g.band_variance();
    // Class A with n ≥ 6.3e-4: σ ≈ 1 cm, dominated by the longest waves, so the sample variance over one
    // period is itself variable; bound it by 4.5 sd from the harmonics' powers.
    let dn = g.settings.dn;
    let s2: f64 = (g.k_min..=g.k_max)
        .map(|k| {
            (wvbi_core::road::iso8608::displacement_psd(&g.settings, k as f64 * dn) * dn).powi(2)
        })
        .sum();
    assert!(
        (var - target).abs() < 4.5 * s2.sqrt(),
        "variance {var:.3e} vs {target:.3e}"
    );
    let p = g.generate(seed);
    assert!(p.length() >= 250.0 + 1287.0 + 50.0);
    assert_eq!(&p.windward[..], &w[..p.windward.len()]);
    // Linear interpolation between grid points; exact at grid points.
    assert_eq!(p.elevation(Track::Windward, 10.0 * p.dx), p.windward[10]);
    let mid = p.elevation(Track::Leeward, 10.5 * p.dx);
    assert!((mid - 0.5 * (p.leeward[10] + p.leeward[11])).abs() < 1e-15);
    assert!(
        (p.slope(Track::Leeward, 10.5 * p.dx) - (p.leeward[11] - p.leeward[10]) / p.dx).abs()
            < 1e-12
    );
}

#[test]
fn road_records_are_deterministic_and_keyed_by_separation() {
    let c = paper_campaign();
    let a = RoadGenerator::new(&c, Kernels::Native, 2.2).generate(road_record_seed(
        c.spec.seed,
        2,
        2.2,
    ));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap();
    let b = pool.install(|| {
        RoadGenerator::new(&c, Kernels::Native, 2.2).generate(road_record_seed(c.spec.seed, 2, 2.2))
    });
    assert_eq!(a, b);
    let other = road_record_seed(c.spec.seed, 2, 2.0);
    assert_ne!(other, a.record_seed);
    let p = RoadGenerator::new(&c, Kernels::Portable, 2.2).generate(a.record_seed);
    let max = p
        .windward
        .iter()
        .zip(&a.windward)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(max < 1e-12, "portable vs native {max}");
}
