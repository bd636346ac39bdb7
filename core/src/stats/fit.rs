//! Fits of the normalised bootstrap width against the number of records, in log space: paper Eq. 8
//! (free power law) and Eq. 9 (the paper's model Ŵ95 = a / √N_r, Table 2); and the number of records
//! needed for a target width (paper §4.1, steps 1–3 and Eq. 10). docs/physics.md §8.
//!
//! Logarithms are natural; a, b and R² do not depend on the base. R² is that of the fit in log space,
//! 1 − SS_res / SS_tot with SS_tot about the mean of log Ŵ95.

use serde::Serialize;

use super::bootstrap::BootstrapCurve;
use super::error::StatsError;

/// Eq. 8 fitted: log Ŵ95 = log a + b log N_r.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PowerLawFit {
    pub a: f64,
    pub b: f64,
    /// `None` when every log Ŵ95 is the same (SS_tot = 0).
    pub r_squared: Option<f64>,
    /// Points used.
    pub points: usize,
}

/// Eq. 9 fitted: Ŵ95 = a / √N_r, the slope fixed at −0.5 (paper Table 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InverseSqrtFit {
    pub a: f64,
    /// 1 − SS_res / SS_tot of the fixed-slope line; it can be negative when the data's slope is far
    /// from −0.5. `None` when SS_tot = 0.
    pub r_squared: Option<f64>,
    pub points: usize,
}

/// The (N_r, Ŵ95) points a fit uses: every N_r of the curve whose Ŵ95 is defined and positive. Points
/// with Ŵ95 `None` (mean 0: unsafe at every speed) or 0 (all replicate means equal) have no logarithm
/// and are skipped. N_r = 1 is included: its replicate means are the sample values themselves, so its
/// W95 is the spread of the sample, not 0.
pub fn fit_points(curve: &BootstrapCurve) -> Vec<(f64, f64)> {
    curve
        .points
        .iter()
        .filter_map(|p| match p.w95_normalised {
            Some(w) if w > 0.0 && w.is_finite() => Some((p.n_r as f64, w)),
            _ => None,
        })
        .collect()
}

/// Eq. 8 by least squares in log space over `points` (N_r, Ŵ95), all positive; `None` with fewer than
/// two distinct N_r.
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<PowerLawFit> {
    let (x, y) = logs(points)?;
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|v| (v - mx) * (v - mx)).sum();
    if x.len() < 2 || sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = x.iter().zip(&y).map(|(u, v)| (u - mx) * (v - my)).sum();
    let b = sxy / sxx;
    let log_a = my - b * mx;
    Some(PowerLawFit {
        a: log_a.exp(),
        b,
        r_squared: r_squared(&x, &y, log_a, b),
        points: x.len(),
    })
}

/// Eq. 9 by least squares in log space with the slope fixed at −0.5: log a is the mean of
/// log Ŵ95 + 0.5 log N_r. `None` without points.
pub fn fit_inverse_sqrt(points: &[(f64, f64)]) -> Option<InverseSqrtFit> {
    let (x, y) = logs(points)?;
    let n = x.len() as f64;
    let log_a = x.iter().zip(&y).map(|(u, v)| v + 0.5 * u).sum::<f64>() / n;
    Some(InverseSqrtFit {
        a: log_a.exp(),
        r_squared: r_squared(&x, &y, log_a, -0.5),
        points: x.len(),
    })
}

/// The logarithms of the points; `None` if empty or any value is not positive and finite.
fn logs(points: &[(f64, f64)]) -> Option<(Vec<f64>, Vec<f64>)> {
    if points.is_empty() {
        return None;
    }
    let ok = |v: f64| v > 0.0 && v.is_finite();
    if !points.iter().all(|&(x, y)| ok(x) && ok(y)) {
        return None;
    }
    Some(points.iter().map(|&(x, y)| (x.ln(), y.ln())).unzip())
}

/// R² of the line y = c + b x.
fn r_squared(x: &[f64], y: &[f64], c: f64, b: f64) -> Option<f64> {
    let my = y.iter().sum::<f64>() / y.len() as f64;
    let ss_tot: f64 = y.iter().map(|v| (v - my) * (v - my)).sum();
    let ss_res: f64 = x
        .iter()
        .zip(y)
        .map(|(u, v)| (v - c - b * u) * (v - c - b * u))
        .sum();
    (ss_tot > 0.0).then(|| 1.0 - ss_res / ss_tot)
}

/// How the records needed for a target width are computed from a pilot (paper §4.1, step 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecordsRule {
    /// N_r = N_test (Ŵ95,test / Ŵ95,target)², what Eq. 9 implies (Ŵ95 ∝ 1/√N_r). The default.
    #[default]
    Eq9,
    /// The paper's Eq. 10 as printed, N_r = N_r^test (Ŵ95|_{N_r^test})² / Ŵ95^target, without the square
    /// on the target; offered for comparison with the paper.
    PrintedEq10,
}

/// The paper's target width, Ŵ95^target = 0.15 (paper §4.1).
pub const DEFAULT_TARGET_WIDTH: f64 = 0.15;

/// Records needed to reach the width `target` from a pilot of `n_test` records whose bootstrap gave
/// Ŵ95 = `w_test` at N_r = n_test (paper §4.1, steps 1–3), by `rule`; rounded up and never below
/// `n_test`. A value within 1e-9 (relative) of an integer counts as that integer, so that rounding
/// error in the division does not add a record.
pub fn records_needed(
    n_test: usize,
    w_test: f64,
    target: f64,
    rule: RecordsRule,
) -> Result<usize, StatsError> {
    let bad = |message: String| StatsError::Invalid {
        what: "records needed",
        message,
    };
    if n_test == 0 {
        return Err(bad("the pilot has no records".into()));
    }
    if !(w_test.is_finite() && w_test >= 0.0) {
        return Err(bad(format!(
            "pilot width {w_test} is not a finite value ≥ 0"
        )));
    }
    if !(target.is_finite() && target > 0.0) {
        return Err(bad(format!(
            "target width {target} is not a finite value > 0"
        )));
    }
    let n = n_test as f64;
    let raw = match rule {
        RecordsRule::Eq9 => n * (w_test / target).powi(2),
        RecordsRule::PrintedEq10 => n * w_test * w_test / target,
    };
    let nearest = raw.round();
    let up = if (raw - nearest).abs() <= 1e-9 * nearest.max(1.0) {
        nearest
    } else {
        raw.ceil()
    };
    if up >= usize::MAX as f64 {
        return Err(bad(format!("{raw} records do not fit an integer")));
    }
    Ok((up as usize).max(n_test))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_power_law_is_recovered() {
        let pts: Vec<(f64, f64)> = (1..=50)
            .map(|n| (n as f64, 0.8 * (n as f64).powf(-0.5)))
            .collect();
        let f = fit_power_law(&pts).unwrap();
        assert!((f.a - 0.8).abs() < 1e-12 && (f.b + 0.5).abs() < 1e-12);
        assert!((f.r_squared.unwrap() - 1.0).abs() < 1e-12);
        let g = fit_inverse_sqrt(&pts).unwrap();
        assert!((g.a - 0.8).abs() < 1e-12);
        assert!((g.r_squared.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(g.points, 50);
    }

    #[test]
    fn hand_fit_of_two_points() {
        // (1, 1) and (4, 0.25): slope ln(0.25)/ln 4 = −1, a = 1. Fixed slope −0.5:
        // log a = mean(0 + 0, ln 0.25 + 0.5 ln 4) = mean(0, −ln 2) = −ln 2 / 2 → a = 1/√2.
        let pts = [(1.0, 1.0), (4.0, 0.25)];
        let f = fit_power_law(&pts).unwrap();
        assert!((f.b + 1.0).abs() < 1e-12 && (f.a - 1.0).abs() < 1e-12);
        let g = fit_inverse_sqrt(&pts).unwrap();
        assert!((g.a - 0.5f64.sqrt()).abs() < 1e-12);
        // Residuals ±ln 2 / 2, SS_res = ln²2 / 2; SS_tot = 2 (ln 4 / 2)² = 2 ln²2 → R² = 0.75.
        assert!((g.r_squared.unwrap() - 0.75).abs() < 1e-12);
        assert!(fit_power_law(&pts[..1]).is_none());
        assert!(fit_inverse_sqrt(&[]).is_none());
    }
}
