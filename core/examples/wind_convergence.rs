//! Convergence study of the wind synthesis choices (docs/inputs.md): band limit f_max and the density of
//! the coherence anchors, on the paper's bridge at β = 110°, U_3s = 28.16 m/s, record 0.
//!
//! Run: `cargo run --release -p wvbi-core --example wind_convergence`
//!
//! Harmonics keep their random phases when f_max or the anchors change (one ChaCha stream per component
//! and frequency), so differences between rows are due to the setting alone. For each setting it prints
//! the band's share of the nominal variance at mid main span, the measured U_3s, and the RMS difference
//! from the finest setting over the first 180 s (the slowest crossing) relative to σ.

// A study script, not library code: a failure ends it with the message.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use wvbi_core::wind::{reference_speed, Frame, WindField, WindModel};

fn main() {
    let base = wvbi_core::CampaignSources::embedded_paper()
        .build()
        .expect("paper campaign");
    let u_b = reference_speed(&base.spec.wind, 28.16).expect("gust");
    let n_keep = 18_000;
    let mid = base
        .bridge
        .wind_points
        .iter()
        .position(|p| (p.x - 614.0).abs() < 1e-6)
        .expect("mid-span node");
    let run = |f_max: f64, anchors: u32| {
        let mut w = base.spec.wind.clone();
        w.f_max_hz = f_max;
        w.anchors_per_decade = anchors;
        let m = WindModel::build(&w, base.spec.numerics.kernels, &base.bridge, 110.0, u_b)
            .expect("model");
        let f: WindField<f64> = m.synthesize(12345, Frame::Gp, false, Some(n_keep));
        let share: Vec<f64> = (0..3)
            .map(|c| m.band_variance(c, mid) / m.points[mid].sigma[c].powi(2))
            .collect();
        (m, f, share)
    };
    let (ref_m, reference, _) = run(20.0, 96);
    let rms = |a: &WindField<f64>, c: usize| {
        let (x, y) = (a.series(c, mid), reference.series(c, mid));
        (x.iter().zip(y).map(|(p, q)| (p - q).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
            / ref_m.points[mid].sigma[c]
    };
    println!(
        "{:>8} {:>8} | {:>7} {:>7} {:>7} | {:>8} | {:>9} {:>9} {:>9}",
        "f_max", "anchors", "var_u", "var_v", "var_w", "U_3s", "drms_u", "drms_v", "drms_w"
    );
    for (f_max, anchors) in [
        (2.5, 24),
        (5.0, 12),
        (5.0, 24),
        (5.0, 48),
        (10.0, 24),
        (20.0, 24),
        (20.0, 96),
    ] {
        let (_, f, share) = run(f_max, anchors);
        println!(
            "{f_max:>8} {anchors:>8} | {:>7.4} {:>7.4} {:>7.4} | {:>8.3} | {:>9.2e} {:>9.2e} {:>9.2e}",
            share[0], share[1], share[2], f.u3s_measured, rms(&f, 0), rms(&f, 1), rms(&f, 2)
        );
    }
}
