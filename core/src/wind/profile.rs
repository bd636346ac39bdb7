//! Mean-wind profile, turbulence intensities and the Kaimal spectrum (paper §3.2, Eq. 6; docs/physics.md §1).

use crate::config::WindSettings;

/// Component names in the order used everywhere: along-flow, across-flow, vertical.
pub const COMPONENTS: [&str; 3] = ["u", "v", "w"];

impl WindSettings {
    /// Mean along-flow speed at height z for the reference speed U_b (mean speed at the lowest deck
    /// point): U = k_r ln(z/z0) U_10, U_10 = (U_10/U_b) U_b.
    pub fn mean_speed(&self, z: f64, u_b: f64) -> f64 {
        self.terrain_factor * libm::log(z / self.roughness_length_m) * self.u10_over_ub * u_b
    }

    /// Turbulence intensity of component c at height z: I_u = 1/ln(z/z0), I_v, I_w by the ratios.
    pub fn intensity(&self, z: f64, c: usize) -> f64 {
        self.intensity_ratios[c] / libm::log(z / self.roughness_length_m)
    }

    /// One-sided Kaimal PSD of Eq. 6, G(f) = σ² A (L/U) / (1 + (B/A) A f L/U)^(5/3), in (m/s)²/Hz.
    pub fn kaimal_psd(&self, c: usize, f: f64, sigma: f64, mean_speed: f64) -> f64 {
        let a = self.kaimal_a[c];
        let lu = self.length_scales_m[c] / mean_speed;
        sigma * sigma * a * lu / libm::pow(1.0 + self.kaimal_b_over_a * a * f * lu, 5.0 / 3.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn profile_matches_paper_values() {
        let w = WindSettings::default();
        // I_u ≈ 0.15 along the deck (paper §3.2): at 29.5 m, 1/ln(590) = 0.1567.
        assert_relative_eq!(
            w.intensity(29.5, 0),
            1.0 / (590f64).ln(),
            max_relative = 1e-12
        );
        assert_relative_eq!(
            w.intensity(29.5, 1),
            0.75 / (590f64).ln(),
            max_relative = 1e-12
        );
        // U at P19 (29.5 m) = 0.19 ln(590) 0.82 U_b = 0.9938 U_b.
        assert_relative_eq!(
            w.mean_speed(29.5, 20.0),
            0.19 * (590f64).ln() * 0.82 * 20.0,
            max_relative = 1e-12
        );
    }

    #[test]
    fn kaimal_integrates_to_variance() {
        // With B/A = 1.5 the continuous spectrum integrates to σ²; integrate in log f by the trapezoid rule.
        let w = WindSettings::default();
        for c in 0..3 {
            let (sigma, u) = (2.0, 30.0);
            let (lo, hi, n) = (-8.0f64, 6.0f64, 200_000);
            let h = (hi - lo) / n as f64;
            let mut s = 0.0;
            for i in 0..=n {
                let f = 10f64.powf(lo + i as f64 * h);
                let wgt = if i == 0 || i == n { 0.5 } else { 1.0 };
                s += wgt * w.kaimal_psd(c, f, sigma, u) * f * std::f64::consts::LN_10 * h;
            }
            // The tail above 1e6 Hz holds 1.5 f G(f) ≈ 1e-4 of σ² for u; allow for it.
            assert_relative_eq!(s, sigma * sigma, max_relative = 2e-3);
        }
    }
}
