//! The campaign statistics of paper §4.1–4.3 (docs/physics.md §8) against known answers: bootstrap
//! widths of normal samples, the same bits on any thread count, fits, records needed, accident shares
//! with Wilson intervals and critical wind curves.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rand::RngCore;
use wvbi_core::seeds::{scenario_seed, stream};
use wvbi_core::stats::{
    accident_probabilities, admissible_gust, bootstrap, bootstrap_many, critical_wind_curve,
    fit_inverse_sqrt, fit_points, fit_power_law, records_needed, AdmissibleGust, BootstrapOptions,
    Ratios, RecordsRule, Rung, RungOutcome, Share,
};

/// `n` normal values of mean `mu` and standard deviation `sigma` (Box–Muller on a ChaCha stream).
fn normal_sample(seed: u64, n: usize, mu: f64, sigma: f64) -> Vec<f64> {
    const SCALE: f64 = 1.0 / (1u64 << 53) as f64;
    let mut rng = stream(seed, 0);
    let mut u = || ((rng.next_u64() >> 11) as f64 + 0.5) * SCALE;
    (0..n)
        .map(|_| {
            let (a, b) = (u(), u());
            mu + sigma * (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        })
        .collect()
}

/// Mean and population standard deviation (the bootstrap resamples the empirical distribution, whose
/// variance has the divisor n).
fn mean_sd_pop(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    (
        m,
        (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt(),
    )
}

#[test]
fn constant_sample_has_zero_width() {
    let c = bootstrap(&[87.5; 30], 3, &BootstrapOptions::default()).unwrap();
    assert_eq!(c.points.len(), 30);
    for p in &c.points {
        assert_eq!((p.mean, p.p2_5, p.p97_5, p.w95), (87.5, 87.5, 87.5, 0.0));
        assert_eq!(p.w95_normalised, Some(0.0));
    }
    // Zero widths have no logarithm: nothing to fit.
    assert!(fit_points(&c).is_empty());
}

#[test]
fn all_zero_sample_is_unsafe_at_every_speed() {
    let c = bootstrap(&[0.0; 12], 3, &BootstrapOptions::default()).unwrap();
    assert!(c.points.iter().all(|p| p.w95_normalised.is_none()));
    assert!(fit_points(&c).is_empty() && fit_power_law(&fit_points(&c)).is_none());
}

#[test]
fn mean_of_replicate_means_is_the_sample_mean() {
    let s = normal_sample(11, 100, 90.0, 12.0);
    let (m, sd) = mean_sd_pop(&s);
    let c = bootstrap(&s, 5, &BootstrapOptions::default()).unwrap();
    for p in &c.points {
        // The mean of B replicate means has standard error sd / √(N_r B); allow 5 of them.
        let tol = 5.0 * sd / ((p.n_r * 1000) as f64).sqrt();
        assert!((p.mean - m).abs() < tol, "N_r {}: {} vs {m}", p.n_r, p.mean);
    }
}

#[test]
fn normal_widths_follow_the_central_limit_theorem() {
    let s = normal_sample(21, 100, 90.0, 12.0);
    let (_, sd) = mean_sd_pop(&s);
    let c = bootstrap(
        &s,
        scenario_seed(1, 110.0, 4, 28.16, "vehicle1"),
        &Default::default(),
    )
    .unwrap();
    // Each W95 estimates 2 · 1.96 sd / √N_r from B = 1000 replicates: each percentile has standard
    // error √(p(1 − p)/B) / φ(1.96) = 0.0845 sd/√N_r, so W95 has about 0.12 sd/√N_r, 3.05 % of the
    // width. Single points (N_r ≥ 10, where the replicate means are close to normal) are allowed 4 of
    // those (12 %); the mean ratio over the 91 independent N_r = 10 … 100 (standard error 0.32 %) 1.5 %.
    let mut ratios = Vec::new();
    for p in c.points.iter().filter(|p| p.n_r >= 10) {
        let expected = 2.0 * 1.959964 * sd / (p.n_r as f64).sqrt();
        let r = p.w95 / expected;
        assert!((r - 1.0).abs() < 0.12, "N_r {}: ratio {r}", p.n_r);
        ratios.push(r);
    }
    let mean_ratio = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!((mean_ratio - 1.0).abs() < 0.015, "mean ratio {mean_ratio}");

    // Eq. 8 over N_r = 1 … 100: b ≈ −0.5 (standard error about 0.003 from the 3 % scatter).
    let pts = fit_points(&c);
    assert_eq!(pts.len(), 100);
    let f = fit_power_law(&pts).unwrap();
    assert!((f.b + 0.5).abs() < 0.03, "b = {}", f.b);
    assert!(f.r_squared.unwrap() > 0.98, "R² = {:?}", f.r_squared);
    // Eq. 9: a ≈ 2 · 1.96 sd / mean (Ŵ95 at N_r = 1), within the same 5 %.
    let g = fit_inverse_sqrt(&pts).unwrap();
    let a_expected = 2.0 * 1.959964 * sd / mean_sd_pop(&s).0;
    assert!((g.a / a_expected - 1.0).abs() < 0.05, "a = {}", g.a);
}

#[test]
fn same_seed_same_numbers_other_seed_other_numbers() {
    let s = normal_sample(31, 40, 80.0, 15.0);
    let o = BootstrapOptions {
        keep_replicates: true,
        ..Default::default()
    };
    let a = bootstrap(&s, 9, &o).unwrap();
    assert_eq!(a, bootstrap(&s, 9, &o).unwrap());
    let b = bootstrap(&s, 10, &o).unwrap();
    assert_ne!(a.points[19].replicate_means, b.points[19].replicate_means);
    assert_ne!(a.points[19].p97_5, b.points[19].p97_5);
    // Replicate means are kept in draw order, B of them; without the flag they are not.
    assert_eq!(a.points[0].replicate_means.as_ref().unwrap().len(), 1000);
    let plain = bootstrap(&s, 9, &Default::default()).unwrap();
    assert!(plain.points[0].replicate_means.is_none());
    assert_eq!(plain.points[5].w95, a.points[5].w95);
}

#[test]
fn each_record_count_is_independent_of_the_others() {
    let s = normal_sample(41, 50, 70.0, 10.0);
    let full = bootstrap(&s, 4, &Default::default()).unwrap();
    let part = bootstrap(
        &s,
        4,
        &BootstrapOptions {
            min_records: 17,
            max_records: Some(23),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(part.points.len(), 7);
    assert_eq!(part.points[..], full.points[16..23]);
}

#[test]
fn scenarios_at_once_equal_scenarios_one_by_one() {
    let samples: Vec<Vec<f64>> = (0..6)
        .map(|i| normal_sample(50 + i, 30, 75.0, 9.0))
        .collect();
    let scen: Vec<(u64, &[f64])> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            (
                scenario_seed(2, 90.0, 1, 20.0 + i as f64, "vehicle1"),
                &s[..],
            )
        })
        .collect();
    let all = bootstrap_many(&scen, &Default::default());
    for ((seed, s), c) in scen.iter().zip(all) {
        assert_eq!(
            c.unwrap(),
            bootstrap(s, *seed, &Default::default()).unwrap()
        );
    }
}

/// Every number of a curve as its bits (NaN payloads and the sign of zero included).
fn curve_bits(c: &wvbi_core::stats::BootstrapCurve) -> Vec<[u64; 6]> {
    c.points
        .iter()
        .map(|p| {
            [
                p.n_r as u64,
                p.mean.to_bits(),
                p.p2_5.to_bits(),
                p.p97_5.to_bits(),
                p.w95.to_bits(),
                p.w95_normalised.map_or(u64::MAX, f64::to_bits),
            ]
        })
        .collect()
}

#[test]
fn the_same_bits_on_one_thread_two_threads_and_sequentially() {
    // Spread, censored at the top, unsafe at every speed, a single record: scenarios of different
    // cost, so that the threads finish them in another order than they were given.
    let mut samples: Vec<Vec<f64>> = (0..9)
        .map(|i| {
            normal_sample(70 + i, 20 + 10 * i as usize, 90.0, 15.0)
                .into_iter()
                .map(|v| v.clamp(0.0, 128.75))
                .collect()
        })
        .collect();
    samples.push(vec![0.0; 25]);
    samples.push(vec![128.75; 10]);
    samples.push(vec![56.3]);
    let scen: Vec<(u64, &[f64])> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            (
                scenario_seed(20260101, 110.0, 4, 16.83 + i as f64, "vehicle2"),
                &s[..],
            )
        })
        .collect();
    let o = BootstrapOptions::default();
    let sequential: Vec<Vec<[u64; 6]>> = scen
        .iter()
        .map(|(seed, s)| curve_bits(&bootstrap(s, *seed, &o).unwrap()))
        .collect();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let many: Vec<Vec<[u64; 6]>> = pool
            .install(|| bootstrap_many(&scen, &o))
            .into_iter()
            .map(|c| curve_bits(&c.unwrap()))
            .collect();
        assert_eq!(many, sequential, "{threads} threads");
    }
}

#[test]
fn records_needed_on_hand_made_pilots() {
    // Pilot of 10 records with Ŵ95 = 0.3, target 0.15: Eq. 9 gives 10 · 2² = 40; the printed Eq. 10
    // 10 · 0.09 / 0.15 = 6, raised to the pilot's 10.
    assert_eq!(records_needed(10, 0.3, 0.15, RecordsRule::Eq9).unwrap(), 40);
    assert_eq!(
        records_needed(10, 0.3, 0.15, RecordsRule::PrintedEq10).unwrap(),
        10
    );
    // 5 records at 0.5: Eq. 9 5 · (10/3)² = 55.6 → 56; printed 5 · 0.25 / 0.15 = 8.33 → 9.
    assert_eq!(records_needed(5, 0.5, 0.15, RecordsRule::Eq9).unwrap(), 56);
    assert_eq!(
        records_needed(5, 0.5, 0.15, RecordsRule::PrintedEq10).unwrap(),
        9
    );
    // Table 2's a = 3.25 (β = 90°, Lane 1, 34.13 m/s): Ŵ95 = 3.25/√5 at 5 records; Eq. 9 needs
    // (3.25 / 0.15)² = 469.4 → 470, the printed form 5 · 3.25² / 5 / 0.15 = 70.4 → 71.
    let w5 = 3.25 / 5f64.sqrt();
    assert_eq!(records_needed(5, w5, 0.15, RecordsRule::Eq9).unwrap(), 470);
    assert_eq!(
        records_needed(5, w5, 0.15, RecordsRule::PrintedEq10).unwrap(),
        71
    );
    // Already narrow enough: the pilot.
    assert_eq!(records_needed(20, 0.1, 0.15, RecordsRule::Eq9).unwrap(), 20);
    assert_eq!(RecordsRule::default(), RecordsRule::Eq9);
    assert!(records_needed(0, 0.3, 0.15, RecordsRule::Eq9).is_err());
    assert!(records_needed(10, 0.3, 0.0, RecordsRule::Eq9).is_err());
}

fn run(o: f64, s: f64, y: f64) -> RungOutcome {
    RungOutcome::Run(Ratios {
        overturning: o,
        side_slip: s,
        yaw: y,
        global: o.max(s).max(y),
    })
}

fn rung(speed: f64, outcome: RungOutcome) -> Rung {
    Rung { speed, outcome }
}

fn counts(s: &Share) -> (usize, usize, usize) {
    (s.accidents, s.n, s.unknown)
}

#[test]
fn accident_shares_count_skipped_and_unrun_rungs() {
    use RungOutcome::{NotRun, Skipped};
    let records = vec![
        // A: overturns at 25, 30 skipped.
        vec![
            rung(20.0, run(0.5, 0.5, 0.5)),
            rung(25.0, run(1.2, 0.3, 0.9)),
            rung(30.0, Skipped),
        ],
        // B: side-slips at 30 (rungs in any order).
        vec![
            rung(30.0, run(0.4, 1.1, 0.4)),
            rung(20.0, run(0.5, 0.5, 0.5)),
            rung(25.0, run(0.6, 0.6, 0.6)),
        ],
        // C: yaws at 20 exactly at the limit (η = 1 is an accident), the rest skipped.
        vec![
            rung(20.0, run(0.2, 0.3, 1.0)),
            rung(25.0, Skipped),
            rung(30.0, Skipped),
        ],
        // D: unfinished, only 20 known.
        vec![
            rung(20.0, run(0.5, 0.5, 0.5)),
            rung(25.0, NotRun),
            rung(30.0, NotRun),
        ],
    ];
    let p = accident_probabilities(&records);
    assert_eq!(
        p.iter().map(|s| s.speed).collect::<Vec<_>>(),
        [20.0, 25.0, 30.0]
    );
    // (accidents, n, unknown) for η_G, η_o, η_s, η_y.
    let all = |s: &wvbi_core::stats::SpeedProbabilities| {
        [
            counts(&s.global),
            counts(&s.overturning),
            counts(&s.side_slip),
            counts(&s.yaw),
        ]
    };
    assert_eq!(all(&p[0]), [(1, 4, 0), (0, 4, 0), (0, 4, 0), (1, 4, 0)]);
    assert_eq!(all(&p[1]), [(2, 3, 0), (1, 2, 1), (0, 2, 1), (0, 2, 1)]);
    assert_eq!(all(&p[2]), [(3, 3, 0), (0, 1, 2), (1, 1, 2), (0, 1, 2)]);
    assert_eq!(p[1].global.share, Some(2.0 / 3.0));
    // Wilson 95 % of 2 of 3 by hand: p̂ = 2/3, z² = 3.841458881296, d = 1 + z²/3 = 2.280486293765,
    // centre = (2/3 + z²/6) / d = 0.5730838, half = z/d · √(p̂(1 − p̂)/3 + z²/36) = 0.3654242.
    let w = p[1].global.wilson95.unwrap();
    assert!(
        (w.low - 0.207_659_598_808).abs() < 1e-9 && (w.high - 0.938_508_055_979).abs() < 1e-9,
        "{w:?}"
    );
    // 3 of 3: the upper end is 1.
    assert_eq!(p[2].global.wilson95.unwrap().high, 1.0);
}

#[test]
fn critical_wind_curve_and_admissible_gust_on_a_hand_made_table() {
    // Three records per gust, μ − 1, μ, μ + 1: σ = 1 (divisor n − 1), μ − 2σ = μ − 2.
    let level = |mu: f64| vec![mu - 1.0, mu, mu + 1.0];
    let (a, b, c, d) = (level(110.0), level(130.0), level(50.0), level(80.0));
    // Given out of order: the curve is sorted by gust.
    let curve = critical_wind_curve(
        &[
            (25.0, &a[..]),
            (20.0, &b[..]),
            (35.0, &c[..]),
            (30.0, &d[..]),
        ],
        2.0,
    )
    .unwrap();
    let lower: Vec<(f64, f64)> = curve.points.iter().map(|p| (p.u3s, p.lower)).collect();
    assert_eq!(
        lower,
        [(20.0, 128.0), (25.0, 108.0), (30.0, 78.0), (35.0, 48.0)]
    );
    assert!(curve.points.iter().all(|p| p.std_dev == 1.0 && p.n == 3));
    // 100 lies between 108 (25 m/s) and 78 (30 m/s): U_c = 25 + 5 · 8/30 = 26.333….
    match admissible_gust(&curve, 100.0).unwrap() {
        AdmissibleGust::Crossing { u_c } => assert!((u_c - 26.333_333_333_333).abs() < 1e-9),
        other => panic!("{other:?}"),
    }
    // 60 between 78 (30) and 48 (35): 30 + 5 · 18/30 = 33.
    assert_eq!(
        admissible_gust(&curve, 60.0),
        Some(AdmissibleGust::Crossing { u_c: 33.0 })
    );
    // At a tabulated level, and at the ends of the table.
    assert_eq!(
        admissible_gust(&curve, 108.0),
        Some(AdmissibleGust::Crossing { u_c: 25.0 })
    );
    assert_eq!(
        admissible_gust(&curve, 128.0),
        Some(AdmissibleGust::Crossing { u_c: 20.0 })
    );
    assert_eq!(
        admissible_gust(&curve, 130.0),
        Some(AdmissibleGust::UnsafeAtEveryGust { u3s: 20.0 })
    );
    assert_eq!(
        admissible_gust(&curve, 40.0),
        Some(AdmissibleGust::SafeUpToHighestGust { u3s: 35.0 })
    );
    // A repeated gust level is an error.
    assert!(critical_wind_curve(&[(25.0, &a[..]), (25.0, &b[..])], 2.0).is_err());
}
