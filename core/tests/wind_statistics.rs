//! Generated wind records against their targets (docs/physics.md §1, §9).
//!
//! Tolerances come from the record itself. A Veers record has deterministic amplitudes and random phases;
//! at point j the power of harmonic k is S_k |Σ_m L_jm e^{iθ_m}|², which for many contributing terms is
//! S_k times an Exp(1) variable. The record's variance Σ_k of those is therefore random with standard
//! deviation √(Σ_k S_k²) around Σ_k S_k, and the tests allow 4.5 such standard deviations (a false alarm
//! rate below 1e-5 per check). For Welch estimates with K segments (Hann, 50 % overlap) averaged over M
//! bins, the relative standard deviation is taken as √(2/(K M)) (adjacent Hann bins are correlated, hence
//! the factor 2), and that of a co-coherence γ̂ as (1 − γ²)/√(K M / 2).

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{fingerprint, small_campaign};
use wvbi_core::seeds::wind_record_seed;
use wvbi_core::stats::{band_mean, mean_variance, welch_cross, welch_psd};
use wvbi_core::wind::{reference_speed, Frame, WindField, WindGroup, WindModel};

fn model(beta: f64, extra: &str) -> (wvbi_core::Campaign, WindModel) {
    let c = small_campaign(extra);
    let u_b = reference_speed(&c.spec.wind, 28.16).unwrap();
    let m = WindModel::build(&c.spec.wind, c.spec.numerics.kernels, &c.bridge, beta, u_b).unwrap();
    (c, m)
}

fn as_f64(f: &WindField<f64>, c: usize, j: usize) -> Vec<f64> {
    f.series(c, j).to_vec()
}

#[test]
fn variance_matches_band_target_over_records() {
    let (_, m) = model(90.0, "");
    let records = 6;
    let fields: Vec<WindField<f64>> = (0..records)
        .map(|r| m.synthesize(r, Frame::Gp, false, None))
        .collect();
    let df = m.settings.df_hz;
    for c in 0..3 {
        for j in [0usize, 5, 13, m.n_points() - 1] {
            let target = m.band_variance(c, j);
            let s2: f64 = (1..=m.k_max)
                .map(|k| (m.target_psd(c, j, k as f64 * df) * df).powi(2))
                .sum();
            let rel_sd = s2.sqrt() / target / (records as f64).sqrt();
            let mean_var = fields
                .iter()
                .map(|f| mean_variance(f.series(c, j).iter().copied()).1)
                .sum::<f64>()
                / records as f64;
            let rel = mean_var / target - 1.0;
            assert!(
                rel.abs() < 4.5 * rel_sd,
                "c {c} j {j}: variance {mean_var} vs {target} (rel {rel:.4}, sd {rel_sd:.4})"
            );
            // The band holds most of the nominal variance: ≥ 85 % for u (f_max = 5 Hz, Δf = 0.001 Hz).
            let nominal = m.points[j].sigma[c].powi(2);
            assert!(
                target < nominal && target > [0.85, 0.85, 0.75][c] * nominal,
                "c {c}: band {target} nominal {nominal}"
            );
        }
    }
}

#[test]
fn nominal_variance_setting_restores_sigma() {
    let (_, m) = model(90.0, "[wind]\nvariance = \"nominal\"\n");
    for c in 0..3 {
        let p = &m.points[7];
        assert!((m.band_variance(c, 7) / p.sigma[c].powi(2) - 1.0).abs() < 1e-12);
    }
    // Point 0 is the first row of the Cholesky factor: its record holds its target variance exactly.
    let f: WindField<f64> = m.synthesize(3, Frame::Gp, false, None);
    for c in 0..3 {
        let v = mean_variance(f.series(c, 0).iter().copied()).1;
        assert!(
            (v / m.points[0].sigma[c].powi(2) - 1.0).abs() < 1e-9,
            "c {c}: {v}"
        );
    }
}

#[test]
fn welch_psd_matches_kaimal_at_several_frequencies() {
    let (_, m) = model(90.0, "");
    let f: WindField<f64> = m.synthesize(1, Frame::Gp, false, None);
    let seg = 1 << 14;
    for c in 0..3 {
        for j in [2usize, 12] {
            let (freqs, psd, k) = welch_psd(&as_f64(&f, c, j), f.dt, seg);
            for f0 in [0.05, 0.2, 1.0, 3.0] {
                let (lo, hi) = (f0 * 0.85, f0 * 1.15);
                let (est, nb) = band_mean(&freqs, &psd, lo, hi);
                let target_vals: Vec<f64> = freqs
                    .iter()
                    .filter(|x| **x >= lo && **x <= hi)
                    .map(|x| m.target_psd(c, j, *x))
                    .collect();
                let target = target_vals.iter().sum::<f64>() / target_vals.len() as f64;
                let rel_sd = (2.0 / (k * nb) as f64).sqrt();
                let rel = est / target - 1.0;
                assert!(
                    rel.abs() < 4.5 * rel_sd,
                    "c {c} j {j} f {f0}: {est:.4e} vs {target:.4e} ({rel:.3}, sd {rel_sd:.3})"
                );
            }
        }
    }
}

#[test]
fn co_coherence_matches_davenport_at_several_separations() {
    let (_, m) = model(90.0, "");
    let seg = 1 << 14;
    // Deck points 2, then 2 + s for s = 1, 2, 4 (separations of 15, 30 and 60 m in the main span region).
    let fields: Vec<WindField<f64>> = (0..2)
        .map(|r| m.synthesize(10 + r, Frame::Gp, false, None))
        .collect();
    for c in 0..3 {
        for (j, mm) in [(4usize, 5usize), (4, 6), (4, 8), (10, 14)] {
            for (lo, hi) in [(0.02, 0.06), (0.06, 0.15), (0.15, 0.3)] {
                let (mut est_sum, mut target_sum) = (0.0, 0.0);
                let mut dof = 0.0;
                for f in &fields {
                    let cs = welch_cross(&as_f64(f, c, j), &as_f64(f, c, mm), f.dt, seg);
                    let (g, nb) = cs.co_coherence(lo, hi);
                    est_sum += g;
                    dof += (cs.segments * nb) as f64 / 2.0;
                    // The estimator weights bins by their power: weight the target alike.
                    let (mut num, mut den) = (0.0, 0.0);
                    for (i, &fr) in cs.freqs.iter().enumerate() {
                        if fr >= lo && fr <= hi {
                            let w = (m.target_psd(c, j, fr) * m.target_psd(c, mm, fr)).sqrt();
                            num += w * m.target_coherence(c, j, mm, fr);
                            den += w;
                            let _ = i;
                        }
                    }
                    target_sum += num / den;
                }
                let (est, target) = (
                    est_sum / fields.len() as f64,
                    target_sum / fields.len() as f64,
                );
                let sd = (1.0 - target * target) / dof.sqrt();
                assert!(
                    (est - target).abs() < 4.5 * sd + 0.005,
                    "c {c} pair ({j},{mm}) band {lo}-{hi}: {est:.3} vs {target:.3} (sd {sd:.3})"
                );
            }
        }
    }
}

#[test]
fn crosswind_has_no_delays_and_gp_equals_structural_plane() {
    let (c, m) = model(90.0, "");
    for (p, w) in m.points.iter().zip(&c.bridge.wind_points) {
        assert_eq!(p.x_gp, w.x);
        assert_eq!(p.delay_s, 0.0);
        assert_eq!(p.along_m, 0.0);
    }
    // GP and deck frames coincide up to the axis names: (û, v̂) = (u^y, u^x).
    let g: WindField<f64> = m.synthesize(2, Frame::Gp, false, Some(2000));
    let d: WindField<f64> = m.synthesize(2, Frame::Deck, false, Some(2000));
    assert_eq!(g.series(0, 5), d.series(1, 5));
    assert_eq!(g.series(1, 5), d.series(0, 5));
    assert_eq!(g.series(2, 5), d.series(2, 5));
}

#[test]
fn skew_delay_appears_as_cross_spectrum_phase() {
    let (_, m) = model(110.0, "");
    let f: WindField<f64> = m.synthesize(4, Frame::Gp, false, None);
    let (j, mm) = (4usize, 10usize);
    let dtau = m.points[j].delay_s - m.points[mm].delay_s;
    assert!(
        dtau.abs() > 0.5,
        "test needs a real delay difference, got {dtau}"
    );
    let cs = welch_cross(&as_f64(&f, 0, j), &as_f64(&f, 0, mm), f.dt, 1 << 14);
    for (lo, hi) in [(0.02, 0.04), (0.04, 0.07)] {
        let phase = cs.phase(lo, hi);
        let fc = 0.5 * (lo + hi);
        let expect = -2.0 * std::f64::consts::PI * fc * dtau;
        let gamma = m.target_coherence(0, j, mm, fc);
        let nb = cs.freqs.iter().filter(|x| **x >= lo && **x <= hi).count();
        let sd = ((1.0 - gamma * gamma) / (cs.segments * nb) as f64).sqrt() / gamma;
        // The band's own spread of phase (2π Δf τ across the band) adds up to a quarter of its width.
        let spread = std::f64::consts::PI * (hi - lo) * dtau.abs() * 0.5;
        assert!(
            (phase - expect).abs() < 4.5 * sd + spread,
            "band {lo}-{hi}: phase {phase:.3} vs {expect:.3}"
        );
    }
}

#[test]
fn mirrored_record_is_the_supplementary_record_reflected() {
    let (c, m110) = model(110.0, "");
    let g = WindGroup::of(70.0, &c.spec.wind);
    assert_eq!(
        g,
        WindGroup {
            angle_deg: 110.0,
            mirrored: true
        }
    );
    assert_eq!(
        WindGroup::of(110.0, &c.spec.wind),
        WindGroup {
            angle_deg: 110.0,
            mirrored: false
        }
    );
    let seed = wind_record_seed(c.spec.seed, g.angle_deg, 28.16, 0);
    let direct: WindField<f64> = m110.synthesize(seed, Frame::Deck, false, Some(3000));
    let mirror: WindField<f64> = m110.synthesize(seed, Frame::Deck, true, Some(3000));
    assert_eq!(mirror.beta_deg, 70.0);
    let n = direct.n_points;
    for j in [0usize, 3, n - 1] {
        let back = n - 1 - j;
        assert!(
            (mirror.points[back].x_deck - (c.bridge.length - direct.points[j].x_deck)).abs() < 1e-9
        );
        let neg: Vec<f64> = direct.series(0, j).iter().map(|v| -v).collect();
        assert_eq!(mirror.series(0, back), &neg[..]);
        assert_eq!(mirror.series(1, back), direct.series(1, j));
        assert_eq!(mirror.series(2, back), direct.series(2, j));
    }
    // Sorted by x after mirroring.
    assert!(mirror.points.windows(2).all(|w| w[0].x_deck < w[1].x_deck));
}

/// A record presented the other way by `reorient` is the one `synthesize` gives, bit for bit: the
/// worker builds a wind group's record once and serves both of its cases from it.
#[test]
fn reoriented_record_is_the_synthesised_one_bit_for_bit() {
    let (c, m) = model(110.0, "");
    let seed = wind_record_seed(c.spec.seed, 110.0, 28.16, 3);
    fn same<T: wvbi_core::wind::Sample + PartialEq + std::fmt::Debug>(
        a: &WindField<T>,
        b: &WindField<T>,
    ) {
        assert_eq!(a.data.len(), b.data.len());
        assert!(
            a.data
                .iter()
                .zip(&b.data)
                .all(|(x, y)| x.to_f64().to_bits() == y.to_f64().to_bits()),
            "data differ"
        );
        assert_eq!(a.u3s_measured.to_bits(), b.u3s_measured.to_bits());
        assert_eq!(
            (a.beta_deg, a.generated_beta_deg, a.mirrored, a.n_steps),
            (b.beta_deg, b.generated_beta_deg, b.mirrored, b.n_steps)
        );
        for (p, q) in a.points.iter().zip(&b.points) {
            assert_eq!(
                (p.x_gp.to_bits(), p.x_deck.to_bits(), p.model_index),
                (q.x_gp.to_bits(), q.x_deck.to_bits(), q.model_index)
            );
        }
    }
    for frame in [Frame::Deck, Frame::Gp] {
        let plain: WindField<f32> = m.synthesize(seed, frame, false, Some(2500));
        let mirrored: WindField<f32> = m.synthesize(seed, frame, true, Some(2500));
        same(&m.reorient(&plain, true), &mirrored);
        same(&m.reorient(&mirrored, false), &plain);
        same(&m.reorient(&plain, false), &plain);
        let plain: WindField<f64> = m.synthesize(seed, frame, false, Some(2500));
        let mirrored: WindField<f64> = m.synthesize(seed, frame, true, Some(2500));
        same(&m.reorient(&plain, true), &mirrored);
        same(&m.reorient(&mirrored, false), &plain);
    }
}

#[test]
fn records_are_bit_identical_across_runs_and_thread_counts() {
    for kernels in ["native", "portable"] {
        let (_, m) = model(100.0, &format!("[numerics]\nkernels = \"{kernels}\"\n"));
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let f: WindField<f64> = m.synthesize(77, Frame::Deck, false, None);
                (fingerprint(&f.data), f.u3s_measured.to_bits())
            })
        };
        let one = run(1);
        assert_eq!(one, run(1), "{kernels}: two single-thread runs differ");
        assert_eq!(one, run(4), "{kernels}: 1 vs 4 threads differ");
        assert_eq!(one, run(3), "{kernels}: 1 vs 3 threads differ");
    }
}

#[test]
fn portable_and_native_kernels_agree_to_rounding() {
    let (_, a) = model(100.0, "[numerics]\nkernels = \"native\"\n");
    let (_, b) = model(100.0, "[numerics]\nkernels = \"portable\"\n");
    let fa: WindField<f64> = a.synthesize(5, Frame::Deck, false, Some(5000));
    let fb: WindField<f64> = b.synthesize(5, Frame::Deck, false, Some(5000));
    let max = fa
        .data
        .iter()
        .zip(&fb.data)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(max < 1e-9, "native and portable differ by {max}");
}

#[test]
fn gust_factor_is_measured_and_plausible() {
    let (c, m) = model(90.0, "");
    let f: WindField<f32> = m.synthesize(8, Frame::Gp, false, Some(10));
    let ratio = f.u3s_measured / m.u_b;
    // A 3-s gust over 10 minutes with I_u ≈ 0.16: a peak factor of about 2.5–3.5 σ above the mean.
    assert!(ratio > 1.15 && ratio < 1.6, "U_3s/U_b = {ratio}");
    assert_eq!(c.spec.wind.gust_window_s, 600.0);
    // Keeping fewer samples does not change the gust, which is measured on the whole window.
    let g: WindField<f32> = m.synthesize(8, Frame::Gp, false, None);
    assert_eq!(f.u3s_measured, g.u3s_measured);
}

#[test]
fn anchor_interpolation_has_converged() {
    // Doubling the anchor density changes the record by a tiny fraction of σ (same phases).
    let (_, a) = model(110.0, "[wind]\nanchors_per_decade = 24\n");
    let (_, b) = model(110.0, "[wind]\nanchors_per_decade = 96\n");
    let fa: WindField<f64> = a.synthesize(9, Frame::Gp, false, Some(20_000));
    let fb: WindField<f64> = b.synthesize(9, Frame::Gp, false, Some(20_000));
    for c in 0..3 {
        let j = 12;
        let d: Vec<f64> = fa
            .series(c, j)
            .iter()
            .zip(fb.series(c, j))
            .map(|(x, y)| x - y)
            .collect();
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        let sigma = a.points[j].sigma[c];
        assert!(
            rms < 0.01 * sigma,
            "component {c}: rms difference {rms} vs σ {sigma}"
        );
    }
}
