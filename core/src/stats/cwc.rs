//! Critical wind curves (paper §4.1–4.3, Figs. 7, 11–12) and the admissible gust U_c for a driving
//! speed (Fig. 13), with the symmetric wind directions of the bridge (docs/physics.md §0, §8).
//!
//! Per (β, lane, vehicle), over the gust levels U_3s: the mean μ of the V_c sample, its *sample*
//! standard deviation σ (divisor n − 1; the paper does not say which) and the conservative curve
//! μ − kσ (k = 2 in the paper, §4.3).

use serde::Serialize;

use super::error::{check_sample, StatsError};

/// The paper's k of the conservative curve μ − kσ (§4.3).
pub const DEFAULT_K: f64 = 2.0;

/// The critical-speed statistics at one gust level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CwcPoint {
    /// Gust level U_3s.
    pub u3s: f64,
    /// Records.
    pub n: usize,
    /// Mean μ of V_c.
    pub mean: f64,
    /// Sample standard deviation σ of V_c (divisor n − 1).
    pub std_dev: f64,
    /// μ − kσ.
    pub lower: f64,
}

/// A critical wind curve: one point per gust level, ascending in U_3s.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CriticalWindCurve {
    /// The k of μ − kσ.
    pub k: f64,
    pub points: Vec<CwcPoint>,
}

/// The critical wind curve from `(U_3s, V_c sample)` per gust level (any order; at least two records
/// each, distinct gust levels), with the conservative curve μ − kσ.
pub fn critical_wind_curve(
    levels: &[(f64, &[f64])],
    k: f64,
) -> Result<CriticalWindCurve, StatsError> {
    let mut points = levels
        .iter()
        .map(|&(u3s, sample)| cwc_point(u3s, sample, k))
        .collect::<Result<Vec<_>, _>>()?;
    points.sort_by(|a, b| a.u3s.total_cmp(&b.u3s));
    if points.windows(2).any(|w| w[0].u3s == w[1].u3s) {
        return Err(invalid("a gust level appears twice".into()));
    }
    Ok(CriticalWindCurve { k, points })
}

fn invalid(message: String) -> StatsError {
    StatsError::Invalid {
        what: "critical wind curve",
        message,
    }
}

/// μ, σ (n − 1) and μ − kσ of one gust level's sample.
fn cwc_point(u3s: f64, sample: &[f64], k: f64) -> Result<CwcPoint, StatsError> {
    check_sample("critical wind curve", sample)?;
    if !u3s.is_finite() || !k.is_finite() {
        return Err(invalid(format!("gust {u3s} or k {k} is not finite")));
    }
    if sample.len() < 2 {
        return Err(invalid(format!(
            "gust {u3s}: a standard deviation needs at least 2 records, got {}",
            sample.len()
        )));
    }
    let n = sample.len() as f64;
    let mean = sample.iter().sum::<f64>() / n;
    let std_dev = (sample.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    Ok(CwcPoint {
        u3s,
        n: sample.len(),
        mean,
        std_dev,
        lower: mean - k * std_dev,
    })
}

/// The admissible gust for a driving speed (paper Fig. 13).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum AdmissibleGust {
    /// The μ − kσ curve falls to the driving speed at gust `u_c`, interpolated linearly between two
    /// tabulated levels (or at a tabulated level).
    Crossing { u_c: f64 },
    /// μ − kσ is already below the driving speed at the lowest tabulated gust `u3s`: accidents are
    /// expected at every tabulated gust; U_c lies below the table and is not extrapolated.
    UnsafeAtEveryGust { u3s: f64 },
    /// μ − kσ stays above the driving speed up to the highest tabulated gust `u3s`: U_c lies above the
    /// table and is not extrapolated.
    SafeUpToHighestGust { u3s: f64 },
}

/// U_c for `driving_speed` (same unit as V_c): the lowest gust at which the μ − kσ curve comes down to
/// the driving speed, scanning the gust levels upwards and interpolating linearly between the two levels
/// where it first goes from above the speed to at or below it (paper §4.3). A curve that is not
/// monotonic is read at its first such crossing, the conservative reading. `None` for an empty curve.
pub fn admissible_gust(curve: &CriticalWindCurve, driving_speed: f64) -> Option<AdmissibleGust> {
    let first = curve.points.first()?;
    if first.lower < driving_speed {
        return Some(AdmissibleGust::UnsafeAtEveryGust { u3s: first.u3s });
    }
    if first.lower == driving_speed {
        return Some(AdmissibleGust::Crossing { u_c: first.u3s });
    }
    for w in curve.points.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b.lower <= driving_speed {
            let t = (a.lower - driving_speed) / (a.lower - b.lower);
            return Some(AdmissibleGust::Crossing {
                u_c: a.u3s + t * (b.u3s - a.u3s),
            });
        }
    }
    curve
        .points
        .last()
        .map(|p| AdmissibleGust::SafeUpToHighestGust { u3s: p.u3s })
}

/// The case a polar plot shows at the opposite direction (paper §4.3, Fig. 13): turning the bridge
/// half a turn about its vertical axis swaps the girders and the driving directions, so lane `lane` of
/// `lanes` under a wind at β is lane `lanes + 1 − lane` under a wind at β + 180° (mod 360°). The paper's
/// north-westerlies β = 290°–315° on Lane 1 are thus its 110°–135° on Lane 4 (docs/physics.md §0; the
/// deck is taken as symmetric end to end, as for the mirror pairs). Applying it twice gives the case
/// back. `None` when `lane` is not in 1..=`lanes`.
pub fn opposite_direction_case(beta_deg: f64, lane: u32, lanes: u32) -> Option<(f64, u32)> {
    if lane == 0 || lane > lanes {
        return None;
    }
    Some(((beta_deg + 180.0).rem_euclid(360.0), lanes + 1 - lane))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opposite_directions() {
        assert_eq!(opposite_direction_case(110.0, 4, 4), Some((290.0, 1)));
        assert_eq!(opposite_direction_case(135.0, 4, 4), Some((315.0, 1)));
        assert_eq!(opposite_direction_case(290.0, 1, 4), Some((110.0, 4)));
        assert_eq!(opposite_direction_case(90.0, 2, 4), Some((270.0, 3)));
        assert_eq!(opposite_direction_case(90.0, 5, 4), None);
        assert_eq!(opposite_direction_case(90.0, 0, 4), None);
    }

    #[test]
    fn sample_standard_deviation() {
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, Σ(x − μ)² = 32, σ = √(32/7) (n − 1).
        let s = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        let c = critical_wind_curve(&[(20.0, &s)], 2.0).unwrap();
        let p = c.points[0];
        assert_eq!(p.mean, 5.0);
        assert!((p.std_dev - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert!((p.lower - (5.0 - 2.0 * (32.0f64 / 7.0).sqrt())).abs() < 1e-12);
        assert!(critical_wind_curve(&[(20.0, &s[..1])], 2.0).is_err());
    }
}
