//! The campaign file's `[solver]` section and `[[vehicles]]` entries (paper §3.4–3.5; docs/physics.md §3–7).

use serde::{Deserialize, Serialize};

use crate::loads::deck::SkewRule;
use crate::solver::{AssessWindow, RoadRate, SolverSettings};

/// `[solver]`: integration, loads and the bridge's modal model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSection {
    /// Time step, s (paper: 0.01).
    pub dt_s: f64,
    pub newmark_beta: f64,
    pub newmark_gamma: f64,
    /// Tyre–pavement friction coefficient μ_c (paper: 0.7).
    pub friction: f64,
    /// How the road's rate enters the tyre dampers: "step" (the increment of the road the tyre sees
    /// over the time step, divided by Δt; default) or "slope" (slope × speed at the contact point)
    /// **(choice; see `solver::RoadRate` and docs/solver.md)**.
    pub road_rate: RoadRate,
    /// Include the convective term V·φ′(x)·q in the deck's velocity under a moving contact **(choice:
    /// true; see `solver::SolverSettings::convective`)**.
    pub convective: bool,
    /// Air density ρ, kg/m³ **(choice: 1.225)**.
    pub air_density_kg_m3: f64,
    /// How skew wind loads the deck: "cosine" (normal components, default) or "full".
    pub skew_rule: SkewRule,
    /// m₁ of the relative vertical velocity at the deck's aerodynamic centre, (B/2)·m₁ from the axis.
    pub m1: f64,
    /// Deck coefficient CSV (alpha_deg, C_D, C_L, C_M); default: the shipped generic box-girder set.
    pub deck_coefficients: Option<String>,
    /// A native modal file (`wvbi bridge build` output) or an MDyn/ABAQUS modal folder to use instead
    /// of the bridge file's FE model.
    pub modal_model: Option<String>,
    /// The bridge file's girder that the one girder (vehicle path) of an MDyn/ABAQUS modal folder
    /// models; the folder's girder takes its name. Needed only when the bridge file has more than one
    /// girder (with one, that girder is meant); only allowed with a modal folder.
    pub modal_girder: Option<String>,
    /// Modes above this frequency are dropped, Hz (paper: 5).
    pub mode_cap_hz: f64,
    /// At most this many modes (lowest first).
    pub max_modes: usize,
    /// Length of the tyre contact patch over which the road irregularity is averaged, m **(choice:
    /// 0.25 m; 0 disables; see `RoadProfile::contact_filtered`)**.
    pub tyre_patch_m: f64,
    /// Off-diagonal modal aeroelastic terms smaller than this fraction of the geometric mean of their
    /// diagonal terms are skipped (0 keeps all) **(choice: 0.1; see `solver::Aeroelastic`)**.
    pub aeroelastic_coupling_threshold: f64,
    /// Over which states the accident ratios are assessed (V_c follows it): "deck" (front axle on the
    /// deck to rear axle off it, default) or "crossing" (approach and run-out included)
    /// **(choice; see `solver::observe`)**. Every result keeps both readings.
    pub assess: AssessWindow,
}

impl Default for SolverSection {
    fn default() -> Self {
        let s = SolverSettings::default();
        SolverSection {
            dt_s: s.dt_s,
            newmark_beta: s.newmark_beta,
            newmark_gamma: s.newmark_gamma,
            friction: s.friction,
            road_rate: s.road_rate,
            convective: s.convective,
            air_density_kg_m3: 1.225,
            skew_rule: SkewRule::Cosine,
            m1: 0.5,
            deck_coefficients: None,
            modal_model: None,
            modal_girder: None,
            mode_cap_hz: 5.0,
            max_modes: 400,
            tyre_patch_m: 0.25,
            aeroelastic_coupling_threshold: 0.1,
            assess: AssessWindow::Deck,
        }
    }
}

impl SolverSection {
    pub fn settings(&self) -> SolverSettings {
        SolverSettings {
            dt_s: self.dt_s,
            newmark_beta: self.newmark_beta,
            newmark_gamma: self.newmark_gamma,
            friction: self.friction,
            road_rate: self.road_rate,
            convective: self.convective,
        }
    }
}

/// `[[vehicles]]`: a vehicle of the campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleEntry {
    pub name: String,
    /// Vehicle TOML file, relative to the campaign file.
    pub file: String,
    /// Aerodynamic coefficient CSV for every lane (psi_deg, C_D, C_S, C_L, C_Y, C_P, C_R); default: the
    /// shipped generic high-sided vehicle table (a labelled substitute).
    #[serde(default)]
    pub aero_table: Option<String>,
    /// Per-lane tables, which override `aero_table` on their lane (coefficients depend on the lane on a
    /// bridge, paper Fig. 2): `{ lane, file = "lane.csv" }` or `{ lane, derive = "lanes.toml" }`.
    #[serde(default)]
    pub lane_aero_tables: Vec<LaneTable>,
}

/// A lane's table: a measured CSV (`file`), or derived from the vehicle's off-bridge `aero_table` by
/// the named assumptions of a lane derivation file (`derive`, [`crate::loads::lanes`]). Exactly one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaneTable {
    pub lane: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derive: Option<String>,
}
