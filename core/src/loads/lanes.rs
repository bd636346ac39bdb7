//! Lane coefficient tables derived from a vehicle's off-bridge table by named assumptions.
//!
//! On a bridge the vehicle's coefficients depend on its lane (paper §3.4, §4.2 and Fig. 2 b, c): the
//! deck edge and the parapets shield the windward lane at crosswind and tailwind relative angles, and
//! under skew headwinds the flow reattaches and channels along the leeward girder, so that the leeward
//! lane sees *larger* side forces and rolling moments than off the bridge. The paper's lane tables (its
//! ref. [41]) are not public; this module writes the paper's words as a small set of numbers, each named
//! in one TOML file (`examples/aero/orwell-lanes.toml`, docs/solver.md "Lane tables"):
//!
//! ```toml
//! [regime]                 # relative-wind yaw ψ of the crosswind/tailwind regime
//! onset_deg = 35.0         # below: the skew-headwind regime (weight w = 0)
//! full_deg = 65.0          # above: fully crosswind/tailwind (w = 1); linear in between
//! [windward]
//! lanes = [1]
//! side_shielding = 0.30    # C_S and C_Y × (1 − 0.30 w)
//! roll_gain = 0.20         # C_R × (1 + 0.20 w)
//! [leeward]
//! lanes = [4]
//! side_shielding = 0.15    # C_S, C_Y and C_R × (1 − 0.15 w) (1 + 0.25 (1 − w))
//! skew_gain = 0.25
//! ```
//!
//! Rules that are not numbers (docs/solver.md): the wind always comes from the windward side (the
//! campaign's β is limited to 10°–170°, so the lanes' roles never swap); C_D, C_L and C_P keep their
//! off-bridge values (the paper reports only side and rolling coefficients per lane); the yawing moment
//! C_Y follows the side force (its centre of pressure does not move); the derived table is sampled at
//! the off-bridge table's angles and at the two regime angles, and interpolated linearly like any table.

use serde::Deserialize;

use super::coefficients::{VehicleCoefficients, VehicleCoefficientsAt};
use crate::config::{check_range, parse_toml};
use crate::error::ConfigError;

/// The relative-yaw regime: the weight w(ψ) of the crosswind/tailwind regime.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Regime {
    /// ψ (degrees) where the crosswind/tailwind regime starts: w = 0 at and below.
    pub onset_deg: f64,
    /// ψ (degrees) where it is full: w = 1 at and above.
    pub full_deg: f64,
}

impl Regime {
    /// w(ψ): 0 at ψ ≤ onset, 1 at ψ ≥ full, linear in between.
    pub fn weight(&self, psi_deg: f64) -> f64 {
        ((psi_deg - self.onset_deg) / (self.full_deg - self.onset_deg)).clamp(0.0, 1.0)
    }
}

/// The windward lanes' assumptions.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Windward {
    pub lanes: Vec<u32>,
    /// Share of the side force (and of the yawing moment) the deck edge and the windward parapet take
    /// away in the crosswind/tailwind regime.
    pub side_shielding: f64,
    /// Relative increase of the rolling moment in the crosswind/tailwind regime (the paper's "large
    /// rolling aerodynamic coefficients … in the windward lane for β = 90°").
    pub roll_gain: f64,
}

/// The leeward lanes' assumptions.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Leeward {
    pub lanes: Vec<u32>,
    /// Share of the side force, yawing and rolling moments the deck takes away in the
    /// crosswind/tailwind regime.
    pub side_shielding: f64,
    /// Relative increase of the side force, yawing and rolling moments in the skew-headwind regime
    /// (flow reattachment and channelling along the leeward girder, paper §4.2–4.3).
    pub skew_gain: f64,
}

/// A lane derivation file: the named assumptions that turn an off-bridge table into lane tables.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneDerivation {
    pub regime: Regime,
    pub windward: Windward,
    pub leeward: Leeward,
}

/// A lane's role in a derivation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneRole {
    Windward,
    Leeward,
}

/// The factors on the off-bridge coefficients at one ψ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneFactors {
    /// On C_S and C_Y.
    pub side: f64,
    /// On C_R.
    pub roll: f64,
}

impl LaneDerivation {
    /// Parses and checks a derivation file; errors name the file and the key with its allowed values.
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        let d: LaneDerivation = parse_toml(file, text)?;
        check_range(file, "regime.onset_deg", d.regime.onset_deg, 0.0, 179.0)?;
        check_range(file, "regime.full_deg", d.regime.full_deg, 1.0, 180.0)?;
        if d.regime.full_deg <= d.regime.onset_deg {
            return Err(ConfigError::invalid(
                file,
                "regime.full_deg",
                format!(
                    "{} must be above regime.onset_deg ({})",
                    d.regime.full_deg, d.regime.onset_deg
                ),
            ));
        }
        check_range(
            file,
            "windward.side_shielding",
            d.windward.side_shielding,
            0.0,
            1.0,
        )?;
        check_range(file, "windward.roll_gain", d.windward.roll_gain, 0.0, 5.0)?;
        check_range(
            file,
            "leeward.side_shielding",
            d.leeward.side_shielding,
            0.0,
            1.0,
        )?;
        check_range(file, "leeward.skew_gain", d.leeward.skew_gain, 0.0, 5.0)?;
        if let Some(l) = d
            .windward
            .lanes
            .iter()
            .find(|l| d.leeward.lanes.contains(l))
        {
            return Err(ConfigError::invalid(
                file,
                "leeward.lanes",
                format!("lane {l} is also a windward lane; a lane has one role"),
            ));
        }
        Ok(d)
    }

    /// The role of `lane`, if the file names it.
    pub fn role(&self, lane: u32) -> Option<LaneRole> {
        if self.windward.lanes.contains(&lane) {
            Some(LaneRole::Windward)
        } else if self.leeward.lanes.contains(&lane) {
            Some(LaneRole::Leeward)
        } else {
            None
        }
    }

    /// The factors of a role at ψ (degrees).
    pub fn factors(&self, role: LaneRole, psi_deg: f64) -> LaneFactors {
        let w = self.regime.weight(psi_deg);
        match role {
            LaneRole::Windward => LaneFactors {
                side: 1.0 - self.windward.side_shielding * w,
                roll: 1.0 + self.windward.roll_gain * w,
            },
            LaneRole::Leeward => {
                let f = (1.0 - self.leeward.side_shielding * w)
                    * (1.0 + self.leeward.skew_gain * (1.0 - w));
                LaneFactors { side: f, roll: f }
            }
        }
    }

    /// The table of `lane` derived from the off-bridge table `base`; `file` names the derivation file in
    /// errors.
    pub fn derive(
        &self,
        file: &str,
        base: &VehicleCoefficients,
        lane: u32,
    ) -> Result<VehicleCoefficients, ConfigError> {
        let Some(role) = self.role(lane) else {
            let mut lanes: Vec<u32> = self.windward.lanes.clone();
            lanes.extend(&self.leeward.lanes);
            lanes.sort_unstable();
            return Err(ConfigError::Parse {
                file: file.to_string(),
                message: format!(
                    "lane {lane} is neither in windward.lanes nor in leeward.lanes; lanes named: {}",
                    lanes
                        .iter()
                        .map(u32::to_string)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        };
        let mut psi = base.angles();
        psi.extend([self.regime.onset_deg, self.regime.full_deg]);
        psi.sort_by(f64::total_cmp);
        psi.dedup();
        let rows = psi
            .iter()
            .map(|&p| {
                let c = base.at(p);
                let f = self.factors(role, p);
                let d = VehicleCoefficientsAt {
                    cs: c.cs * f.side,
                    cy: c.cy * f.side,
                    cr: c.cr * f.roll,
                    ..c
                };
                (p, d)
            })
            .collect();
        Ok(VehicleCoefficients::from_points(rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "[regime]\nonset_deg = 35.0\nfull_deg = 65.0\n\
        [windward]\nlanes = [1]\nside_shielding = 0.30\nroll_gain = 0.20\n\
        [leeward]\nlanes = [4]\nside_shielding = 0.15\nskew_gain = 0.25\n";

    #[test]
    fn factors_follow_the_named_numbers() {
        let d = LaneDerivation::parse("l.toml", FILE).unwrap();
        // Skew-headwind regime (w = 0): windward unchanged, leeward +25 %.
        let w = d.factors(LaneRole::Windward, 20.0);
        assert_eq!((w.side, w.roll), (1.0, 1.0));
        let l = d.factors(LaneRole::Leeward, 20.0);
        assert!((l.side - 1.25).abs() < 1e-15 && (l.roll - 1.25).abs() < 1e-15);
        // Full crosswind regime (w = 1): windward −30 % side, +20 % roll; leeward −15 %.
        let w = d.factors(LaneRole::Windward, 90.0);
        assert!((w.side - 0.70).abs() < 1e-15 && (w.roll - 1.20).abs() < 1e-15);
        let l = d.factors(LaneRole::Leeward, 90.0);
        assert!((l.side - 0.85).abs() < 1e-15);
        // Half-way (ψ = 50°, w = ½): leeward (1 − 0.075)(1 + 0.125) = 1.040625.
        let l = d.factors(LaneRole::Leeward, 50.0);
        assert!((l.side - 1.040625).abs() < 1e-12, "{}", l.side);
    }

    #[test]
    fn derived_tables_scale_side_yaw_and_roll_only() {
        let d = LaneDerivation::parse("l.toml", FILE).unwrap();
        let base = VehicleCoefficients::generic();
        let lee = d.derive("l.toml", &base, 4).unwrap();
        let win = d.derive("l.toml", &base, 1).unwrap();
        for psi in [0.0, 12.5, 35.0, 50.0, 65.0, 90.0, 135.0, 180.0] {
            let (b, l, w) = (base.at(psi), lee.at(psi), win.at(psi));
            assert_eq!((l.cd, l.cl, l.cp), (b.cd, b.cl, b.cp), "ψ = {psi}");
            assert_eq!((w.cd, w.cl, w.cp), (b.cd, b.cl, b.cp), "ψ = {psi}");
        }
        // At a table angle the derived value is the product exactly.
        let (b, l) = (base.at(30.0), lee.at(30.0));
        assert!((l.cs - 1.25 * b.cs).abs() < 1e-12 && (l.cr - 1.25 * b.cr).abs() < 1e-12);
        let (b, w) = (base.at(90.0), win.at(90.0));
        assert!((w.cs - 0.7 * 4.0).abs() < 1e-12 && (w.cr - 1.2 * b.cr).abs() < 1e-12);
        // The regime angles are table points.
        assert!(lee.angles().contains(&35.0) && lee.angles().contains(&65.0));
    }

    #[test]
    fn bad_files_name_the_key_and_the_allowed_values() {
        let e = LaneDerivation::parse("l.toml", &FILE.replace("0.30", "1.5"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("windward.side_shielding") && e.contains("allowed: 0 to 1"),
            "{e}"
        );
        let e = LaneDerivation::parse("l.toml", &FILE.replace("65.0", "30.0"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("regime.full_deg") && e.contains("above"), "{e}");
        let e = LaneDerivation::parse("l.toml", &FILE.replace("lanes = [4]", "lanes = [1]"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("one role"), "{e}");
        let d = LaneDerivation::parse("l.toml", FILE).unwrap();
        let e = d
            .derive("l.toml", &VehicleCoefficients::generic(), 2)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "l.toml: lane 2 is neither in windward.lanes nor in leeward.lanes; lanes named: 1, 4"
        );
    }
}
