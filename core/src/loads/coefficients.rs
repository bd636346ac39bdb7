//! Aerodynamic coefficient tables (CSV), interpolated linearly.
//!
//! - Deck: columns `alpha_deg, C_D, C_L, C_M` over the angle of attack (nose-up positive); derivatives
//!   per radian are the slope of the linear interpolant (the mean of the two adjacent segments at a
//!   table point).
//! - Vehicle: columns `psi_deg, C_D, C_S, C_L, C_Y, C_P, C_R` over the relative-wind yaw angle 0–180°.
//!
//! Lines starting with `#` are comments; the first non-comment line is the header and must name the
//! columns in that order. Errors name the file and line.

/// The shipped generic deck table (a documented substitute).
pub const GENERIC_DECK_CSV: &str = include_str!("../../../examples/aero/generic_box_girder.csv");
/// The shipped generic high-sided vehicle table (a documented substitute).
pub const GENERIC_VEHICLE_CSV: &str =
    include_str!("../../../examples/aero/generic_high_sided_vehicle.csv");

use crate::error::ConfigError;

fn parse_table(file: &str, text: &str, header: &[&str]) -> Result<Vec<Vec<f64>>, ConfigError> {
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut seen_header = false;
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = l.split(',').map(str::trim).collect();
        if !seen_header {
            if cols != header {
                return Err(ConfigError::line(
                    file,
                    i + 1,
                    format!("header `{l}`; expected `{}`", header.join(",")),
                ));
            }
            seen_header = true;
            continue;
        }
        let v: Result<Vec<f64>, _> = cols.iter().map(|c| c.parse::<f64>()).collect();
        match v {
            Ok(v) if v.len() == header.len() && v.iter().all(|x| x.is_finite()) => {
                if rows.last().is_some_and(|r| r[0] >= v[0]) {
                    return Err(ConfigError::line(
                        file,
                        i + 1,
                        format!("{} must increase", header[0]),
                    ));
                }
                rows.push(v);
            }
            _ => {
                return Err(ConfigError::line(
                    file,
                    i + 1,
                    format!("expected {} numbers, found `{l}`", header.len()),
                ))
            }
        }
    }
    if rows.len() < 2 {
        return Err(ConfigError::Parse {
            file: file.into(),
            message: "needs at least two rows".into(),
        });
    }
    Ok(rows)
}

/// Linear interpolation of column `c` and its slope per unit of column 0, constant beyond the ends.
fn interp(rows: &[Vec<f64>], c: usize, x: f64) -> (f64, f64) {
    let n = rows.len();
    if x <= rows[0][0] {
        return (rows[0][c], 0.0);
    }
    if x >= rows[n - 1][0] {
        return (rows[n - 1][c], 0.0);
    }
    let i = rows.partition_point(|r| r[0] <= x) - 1;
    let slope = |k: usize| (rows[k + 1][c] - rows[k][c]) / (rows[k + 1][0] - rows[k][0]);
    let value = rows[i][c] + slope(i) * (x - rows[i][0]);
    let d = if x == rows[i][0] && i > 0 {
        0.5 * (slope(i - 1) + slope(i))
    } else {
        slope(i)
    };
    (value, d)
}

/// Deck static coefficients over the angle of attack.
#[derive(Debug, Clone, PartialEq)]
pub struct DeckCoefficients {
    rows: Vec<Vec<f64>>,
}

/// C and dC/dα (per radian) at one angle of attack.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckCoefficientsAt {
    pub cd: f64,
    pub cl: f64,
    pub cm: f64,
    pub dcd: f64,
    pub dcl: f64,
    pub dcm: f64,
}

impl DeckCoefficients {
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        Ok(DeckCoefficients {
            rows: parse_table(file, text, &["alpha_deg", "C_D", "C_L", "C_M"])?,
        })
    }

    pub fn generic() -> Self {
        Self::parse("generic_box_girder.csv", GENERIC_DECK_CSV)
            .unwrap_or(DeckCoefficients { rows: Vec::new() })
    }

    /// Coefficients at angle of attack `alpha_deg`.
    pub fn at(&self, alpha_deg: f64) -> DeckCoefficientsAt {
        let per_rad = 180.0 / std::f64::consts::PI;
        let (cd, dcd) = interp(&self.rows, 1, alpha_deg);
        let (cl, dcl) = interp(&self.rows, 2, alpha_deg);
        let (cm, dcm) = interp(&self.rows, 3, alpha_deg);
        DeckCoefficientsAt {
            cd,
            cl,
            cm,
            dcd: dcd * per_rad,
            dcl: dcl * per_rad,
            dcm: dcm * per_rad,
        }
    }
}

/// Vehicle coefficients over the yaw angle of the relative wind.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleCoefficients {
    rows: Vec<Vec<f64>>,
}

/// (C_D, C_S, C_L, C_Y, C_P, C_R) at one yaw angle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleCoefficientsAt {
    pub cd: f64,
    pub cs: f64,
    pub cl: f64,
    pub cy: f64,
    pub cp: f64,
    pub cr: f64,
}

impl VehicleCoefficients {
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        let rows = parse_table(
            file,
            text,
            &["psi_deg", "C_D", "C_S", "C_L", "C_Y", "C_P", "C_R"],
        )?;
        if rows[0][0] > 0.0 || rows[rows.len() - 1][0] < 180.0 {
            return Err(ConfigError::Parse {
                file: file.into(),
                message: format!(
                    "psi_deg covers {} to {}; it must cover 0 to 180",
                    rows[0][0],
                    rows[rows.len() - 1][0]
                ),
            });
        }
        Ok(VehicleCoefficients { rows })
    }

    pub fn generic() -> Self {
        Self::parse("generic_high_sided_vehicle.csv", GENERIC_VEHICLE_CSV)
            .unwrap_or(VehicleCoefficients { rows: Vec::new() })
    }

    /// The table's angles ψ (degrees), increasing.
    pub fn angles(&self) -> Vec<f64> {
        self.rows.iter().map(|r| r[0]).collect()
    }

    /// A table from (ψ, coefficients) points with increasing ψ covering 0–180° (a derived table, see
    /// [`super::lanes`]).
    pub(crate) fn from_points(points: Vec<(f64, VehicleCoefficientsAt)>) -> Self {
        VehicleCoefficients {
            rows: points
                .into_iter()
                .map(|(p, c)| vec![p, c.cd, c.cs, c.cl, c.cy, c.cp, c.cr])
                .collect(),
        }
    }

    /// The table as CSV in the format [`VehicleCoefficients::parse`] reads, after `comment` (each of its
    /// lines written as a `#` line), for reading: ψ with up to 4 decimals, coefficients with 5 (a campaign
    /// uses its tables unrounded).
    pub fn to_csv(&self, comment: &str) -> String {
        let mut s = String::new();
        for l in comment.lines() {
            s.push_str("# ");
            s.push_str(l);
            s.push('\n');
        }
        s.push_str("psi_deg,C_D,C_S,C_L,C_Y,C_P,C_R\n");
        for r in &self.rows {
            let psi = format!("{:.4}", r[0]);
            let psi = psi.trim_end_matches('0').trim_end_matches('.');
            let cells: Vec<String> = std::iter::once(psi.to_string())
                .chain(r[1..].iter().map(|v| format!("{v:.5}")))
                .collect();
            s.push_str(&cells.join(","));
            s.push('\n');
        }
        s
    }

    #[inline]
    pub fn at(&self, psi_deg: f64) -> VehicleCoefficientsAt {
        let r = &self.rows;
        let n = r.len();
        let (i, t) = if psi_deg <= r[0][0] {
            (0, 0.0)
        } else if psi_deg >= r[n - 1][0] {
            (n - 2, 1.0)
        } else {
            let i = r.partition_point(|row| row[0] <= psi_deg) - 1;
            (i, (psi_deg - r[i][0]) / (r[i + 1][0] - r[i][0]))
        };
        let g = |c: usize| r[i][c] + t * (r[i + 1][c] - r[i][c]);
        VehicleCoefficientsAt {
            cd: g(1),
            cs: g(2),
            cl: g(3),
            cy: g(4),
            cp: g(5),
            cr: g(6),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_tables_parse_and_interpolate() {
        let d = DeckCoefficients::generic();
        let c = d.at(0.0);
        assert!((c.cd - 0.6).abs() < 1e-9 && (c.cl + 0.15).abs() < 1e-9);
        assert!(c.dcl > 3.0 && c.dcl < 4.0, "lift slope {}", c.dcl);
        let v = VehicleCoefficients::generic();
        assert!((v.at(90.0).cs - 4.0).abs() < 1e-9);
        let mid = v.at(92.5);
        assert!((mid.cs - 0.5 * (v.at(90.0).cs + v.at(95.0).cs)).abs() < 1e-12);
        assert!(VehicleCoefficients::parse(
            "x.csv",
            "psi_deg,C_D,C_S,C_L,C_Y,C_P,C_R\n0,1,1,1,1,1,1\n90,1,1,1,1,1,1\n"
        )
        .unwrap_err()
        .to_string()
        .contains("0 to 180"));
        let e = DeckCoefficients::parse("d.csv", "alpha_deg,C_D,C_L,C_M\n0,1,2,3\n1,2,x,4\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("d.csv:3:"), "{e}");
    }

    #[test]
    fn errors_name_the_file_once_and_the_line() {
        let e = DeckCoefficients::parse("d.csv", "# deck\nalpha_deg,C_D,C_L\n0,1,2\n")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "d.csv:2: header `alpha_deg,C_D,C_L`; expected `alpha_deg,C_D,C_L,C_M`"
        );
        let e = DeckCoefficients::parse("d.csv", "alpha_deg,C_D,C_L,C_M\n0,1,2,3\n1,2,3\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "d.csv:3: expected 4 numbers, found `1,2,3`");
        let e = DeckCoefficients::parse("d.csv", "alpha_deg,C_D,C_L,C_M\n0,1,2,3\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "d.csv: needs at least two rows");
    }
}
