//! The 3-s gust (paper §3.2; docs/physics.md §1): U_3s = min over deck points of the largest moving average
//! (over `gust_averaging_s`, 3 s) of the along-flow speed U_j + û_j, taken over t ∈ [0, gust_window_s).
//! The paper's U_3s/U_b ≈ 1.25 depends on that window; wvbi reports the measured ratio with the window
//! used and never adjusts U_b per record.

/// Largest mean of `window` consecutive samples (windows lie entirely inside the series).
pub fn max_moving_average(samples: impl Iterator<Item = f64>, window: usize) -> f64 {
    let v: Vec<f64> = samples.collect();
    if window == 0 || v.len() < window {
        return f64::NAN;
    }
    // Running sum, re-summed every 4096 steps to keep rounding from drifting.
    let mut sum: f64 = v[..window].iter().sum();
    let mut best = sum;
    for i in window..v.len() {
        if (i - window) % 4096 == 4095 {
            sum = v[i + 1 - window..=i].iter().sum();
        } else {
            sum += v[i] - v[i - window];
        }
        best = best.max(sum);
    }
    best / window as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moving_average_of_known_series() {
        let v = [0.0, 1.0, 5.0, 1.0, 0.0, 3.0, 3.0, 3.0];
        assert_eq!(max_moving_average(v.iter().copied(), 3), 3.0);
        assert_eq!(max_moving_average(v.iter().copied(), 1), 5.0);
        assert!(max_moving_average(v.iter().copied(), 9).is_nan());
        let long: Vec<f64> = (0..20_000).map(|i| ((i % 7) as f64) * 0.1).collect();
        let brute = (0..=long.len() - 300)
            .map(|i| long[i..i + 300].iter().sum::<f64>() / 300.0)
            .fold(f64::MIN, f64::max);
        assert!((max_moving_average(long.iter().copied(), 300) - brute).abs() < 1e-12);
    }
}
