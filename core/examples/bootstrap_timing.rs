//! Times the bootstrap of paper §4.1 at the scale of a full campaign: 120 scenarios × 100 records,
//! B = 1000, N_r = 1 … 100, on one thread (docs/physics.md §8).
//!
//! `cargo run --release -p wvbi-core --example bootstrap_timing`

use std::time::Instant;

use wvbi_core::seeds::{scenario_seed, stream};
use wvbi_core::stats::{bootstrap, BootstrapOptions};

fn main() {
    use rand::RngCore;
    let mut rng = stream(1, 0);
    let samples: Vec<Vec<f64>> = (0..120)
        .map(|_| {
            (0..100)
                .map(|_| 60.0 + (rng.next_u32() % 60) as f64)
                .collect()
        })
        .collect();
    let options = BootstrapOptions::default();
    let start = Instant::now();
    let mut check = 0.0;
    for (i, s) in samples.iter().enumerate() {
        let seed = scenario_seed(7, 90.0, 1, 20.0 + i as f64, "vehicle1");
        match bootstrap(s, seed, &options) {
            Ok(c) => check += c.points.iter().map(|p| p.w95).sum::<f64>(),
            Err(e) => eprintln!("{e}"),
        }
    }
    let t = start.elapsed().as_secs_f64();
    println!(
        "120 scenarios × 100 records × B = 1000 × N_r = 1..=100: {t:.3} s (checksum {check:.6})"
    );
}
