//! Statistics: the checks of generated records against their targets (Welch spectral estimates,
//! co-coherence, moments and table interpolation) and the reduction of a campaign's results of paper
//! §4.1–4.3 (bootstrap, fits, records needed, accident probabilities, critical wind curves;
//! docs/physics.md §8).

pub mod bootstrap;
pub mod cwc;
pub mod error;
pub mod fit;
pub mod probability;
pub mod report;
pub mod welch;

pub use bootstrap::{
    bootstrap, bootstrap_many, BootstrapCurve, BootstrapOptions, BootstrapPoint, PercentileMethod,
};
pub use cwc::{
    admissible_gust, critical_wind_curve, opposite_direction_case, AdmissibleGust,
    CriticalWindCurve, CwcPoint, DEFAULT_K,
};
pub use error::StatsError;
pub use fit::{
    fit_inverse_sqrt, fit_points, fit_power_law, records_needed, InverseSqrtFit, PowerLawFit,
    RecordsRule, DEFAULT_TARGET_WIDTH,
};
pub use probability::{
    accident_probabilities, share, wilson_interval, Interval, Ratios, Rung, RungOutcome, Share,
    SpeedProbabilities, Z_95,
};

pub use welch::{band_mean, welch_cross, welch_psd, CrossSpectrum};

/// Linear interpolation in a table of `[x, y]` points sorted by x; constant beyond the ends.
pub fn interp_linear_table(points: &[[f64; 2]], x: f64) -> f64 {
    match points {
        [] => f64::NAN,
        [p] => p[1],
        // A NaN x is below no point and above none: no segment to search.
        _ if x.is_nan() => f64::NAN,
        _ => {
            if x <= points[0][0] {
                return points[0][1];
            }
            let last = points[points.len() - 1];
            if x >= last[0] {
                return last[1];
            }
            let i = points.partition_point(|p| p[0] <= x) - 1;
            let (a, b) = (points[i], points[i + 1]);
            a[1] + (x - a[0]) / (b[0] - a[0]) * (b[1] - a[1])
        }
    }
}

/// Mean and (population) variance.
pub fn mean_variance(x: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let (mut n, mut s) = (0usize, 0.0);
    for v in x.clone() {
        n += 1;
        s += v;
    }
    let m = s / n as f64;
    let v = x.map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64;
    (m, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_interpolation() {
        let t = [[0.0, 1.0], [1.0, 3.0], [3.0, 4.0]];
        assert_eq!(interp_linear_table(&t, -1.0), 1.0);
        assert_eq!(interp_linear_table(&t, 0.5), 2.0);
        assert_eq!(interp_linear_table(&t, 2.0), 3.5);
        assert_eq!(interp_linear_table(&t, 9.0), 4.0);
    }
}
