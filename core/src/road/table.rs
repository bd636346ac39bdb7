//! A tabulated road: a measured or designed profile (an expansion joint, a pothole, a survey) given as
//! rows `x, z [, z of the second track]` in metres, for the validation form of `wvbi simulate`.

use crate::ConfigError;

/// A road table: deck x (strictly increasing) and the elevation of each wheel track, m.
#[derive(Debug, Clone, PartialEq)]
pub struct RoadTable {
    pub x: Vec<f64>,
    pub windward: Vec<f64>,
    /// The second track; the first track's values when the file has two columns.
    pub leeward: Vec<f64>,
}

impl RoadTable {
    /// Parses a road table from the text of `file`. Separators are commas or white space; blank lines
    /// and lines starting with `#` are skipped; a first line that is not numbers is a header.
    pub fn parse(file: &str, text: &str) -> Result<RoadTable, ConfigError> {
        let (mut x, mut w, mut l) = (Vec::new(), Vec::new(), Vec::new());
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|s| !s.is_empty())
                .collect();
            let nums: Result<Vec<f64>, _> = cols.iter().map(|c| c.parse::<f64>()).collect();
            match nums {
                Ok(v) if v.iter().any(|v| !v.is_finite()) => {
                    return Err(ConfigError::line(
                        file,
                        i + 1,
                        format!("`{line}`: x and z must be finite numbers (m)"),
                    ))
                }
                Ok(v) if v.len() == 2 || v.len() == 3 => {
                    if x.last().is_some_and(|&p: &f64| v[0] <= p) {
                        return Err(ConfigError::line(file, i + 1, "x must increase"));
                    }
                    x.push(v[0]);
                    w.push(v[1]);
                    l.push(*v.get(2).unwrap_or(&v[1]));
                }
                Err(_) if x.is_empty() => {} // header
                _ => {
                    return Err(ConfigError::line(
                        file,
                        i + 1,
                        format!(
                        "expected 2 or 3 numbers (x, z [, z of the second track]), found `{line}`"
                    ),
                    ))
                }
            }
        }
        if x.len() < 2 {
            return Err(ConfigError::Parse {
                file: file.to_string(),
                message: "a road file needs at least two rows".into(),
            });
        }
        Ok(RoadTable {
            x,
            windward: w,
            leeward: l,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_two_and_three_columns_and_names_bad_lines() {
        let t = RoadTable::parse("r.csv", "x,z\n0,0\n1, -0.01\n").unwrap();
        assert_eq!(t.leeward, t.windward);
        assert_eq!(t.x, [0.0, 1.0]);
        let t = RoadTable::parse("r.csv", "# joint\n0 0 0.1\n2 0.02 0.3\n").unwrap();
        assert_eq!(t.leeward, [0.1, 0.3]);
        let e = RoadTable::parse("r.csv", "0,0\n0,1\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "r.csv:2: x must increase");
        let e = RoadTable::parse("r.csv", "0,0\n1,2,3,4\n")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("r.csv:2: expected 2 or 3 numbers"), "{e}");
        assert!(RoadTable::parse("r.csv", "0,0\n").is_err());
    }
}
