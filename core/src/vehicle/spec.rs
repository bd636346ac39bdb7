//! Vehicle files (TOML). Table 1 of the paper gives the two high-sided vehicles; stiffnesses in kN/m and
//! damping in kN·s/m as there.
//!
//! ```toml
//! name = "vehicle1"
//! [thirteen_dof]                 # or [quarter_car], or [moving_force]: exactly one
//! l1_m = 2.6
//! …
//! ```

use serde::{Deserialize, Serialize};

use super::VehicleModel;
use crate::config::check_range;
use crate::error::ConfigError;

/// g, m/s² **(choice, docs/physics.md §4)**.
pub const GRAVITY: f64 = 9.81;

/// A vehicle file as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicleFile {
    name: String,
    thirteen_dof: Option<ThirteenDofSpec>,
    quarter_car: Option<QuarterCarSpec>,
    moving_force: Option<MovingForceSpec>,
}

/// A validated vehicle file.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleFile {
    pub name: String,
    pub spec: VehicleSpec,
}

/// The kinds of vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleSpec {
    ThirteenDof(ThirteenDofSpec),
    QuarterCar(QuarterCarSpec),
    MovingForce(MovingForceSpec),
}

/// The 13-DOF high-sided vehicle of §3.4 (Table 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThirteenDofSpec {
    pub length_m: f64,
    /// Longitudinal distance from the centroid to the front wheels, L1.
    pub l1_m: f64,
    /// … to the rear wheels, L2.
    pub l2_m: f64,
    /// Vertical distance between the wheels (lateral springs) and the body centroid, h.
    pub h_m: f64,
    /// Half distance between the wheel lines, b.
    pub b_m: f64,
    pub body_mass_kg: f64,
    pub pitch_inertia_kg_m2: f64,
    pub roll_inertia_kg_m2: f64,
    pub yaw_inertia_kg_m2: f64,
    pub front_wheel_mass_kg: f64,
    pub rear_wheel_mass_kg: f64,
    pub upper_vertical_stiffness_kn_m: f64,
    pub upper_lateral_stiffness_kn_m: f64,
    pub upper_vertical_damping_front_kn_s_m: f64,
    pub upper_lateral_damping_front_kn_s_m: f64,
    pub upper_vertical_damping_rear_kn_s_m: f64,
    pub upper_lateral_damping_rear_kn_s_m: f64,
    pub lower_vertical_stiffness_kn_m: f64,
    pub lower_lateral_stiffness_kn_m: f64,
    pub lower_vertical_damping_kn_s_m: f64,
    pub lower_lateral_damping_kn_s_m: f64,
    /// Reference area A_f of Eq. 3, m².
    pub reference_area_m2: f64,
    /// Moment reference length h_v of Eq. 3, m; moments are taken about the body centroid **(choice:
    /// the paper defines h_v as the distance from the vehicle's to the deck's centroid)**.
    pub moment_reference_length_m: f64,
}

/// A quarter car: a sprung mass on a spring and dashpot, optionally on an unsprung (wheel) mass with a
/// tyre. Without an unsprung mass the suspension spring is the contact (Yang & Yau's sprung mass).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuarterCarSpec {
    pub sprung_mass_kg: f64,
    pub suspension_stiffness_kn_m: f64,
    #[serde(default)]
    pub suspension_damping_kn_s_m: f64,
    #[serde(default)]
    pub unsprung_mass_kg: f64,
    #[serde(default)]
    pub tyre_stiffness_kn_m: f64,
    #[serde(default)]
    pub tyre_damping_kn_s_m: f64,
}

/// A constant vertical force moving at the driving speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingForceSpec {
    /// Downward force, kN.
    pub force_kn: f64,
}

impl VehicleFile {
    /// Parses and validates a vehicle file.
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        let raw: RawVehicleFile = crate::config::parse_toml(file, text)?;
        let mut kinds = Vec::new();
        if let Some(s) = raw.thirteen_dof {
            kinds.push(VehicleSpec::ThirteenDof(s));
        }
        if let Some(s) = raw.quarter_car {
            kinds.push(VehicleSpec::QuarterCar(s));
        }
        if let Some(s) = raw.moving_force {
            kinds.push(VehicleSpec::MovingForce(s));
        }
        if kinds.len() != 1 {
            return Err(ConfigError::invalid(
                file,
                "vehicle kind",
                format!("found {} kind tables; exactly one of [thirteen_dof], [quarter_car], [moving_force] is allowed", kinds.len()),
            ));
        }
        let v = VehicleFile {
            name: raw.name,
            spec: kinds.remove(0),
        };
        v.validate(file)?;
        Ok(v)
    }

    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        match &self.spec {
            VehicleSpec::ThirteenDof(s) => {
                let pos = [
                    ("length_m", s.length_m),
                    ("l1_m", s.l1_m),
                    ("l2_m", s.l2_m),
                    ("b_m", s.b_m),
                    ("body_mass_kg", s.body_mass_kg),
                    ("pitch_inertia_kg_m2", s.pitch_inertia_kg_m2),
                    ("roll_inertia_kg_m2", s.roll_inertia_kg_m2),
                    ("yaw_inertia_kg_m2", s.yaw_inertia_kg_m2),
                    ("front_wheel_mass_kg", s.front_wheel_mass_kg),
                    ("rear_wheel_mass_kg", s.rear_wheel_mass_kg),
                    (
                        "upper_vertical_stiffness_kn_m",
                        s.upper_vertical_stiffness_kn_m,
                    ),
                    (
                        "upper_lateral_stiffness_kn_m",
                        s.upper_lateral_stiffness_kn_m,
                    ),
                    (
                        "lower_vertical_stiffness_kn_m",
                        s.lower_vertical_stiffness_kn_m,
                    ),
                    (
                        "lower_lateral_stiffness_kn_m",
                        s.lower_lateral_stiffness_kn_m,
                    ),
                    ("reference_area_m2", s.reference_area_m2),
                ];
                for (k, v) in pos {
                    check_range(file, k, v, 1e-9, 1e9)?;
                }
                let nonneg = [
                    ("h_m", s.h_m),
                    (
                        "upper_vertical_damping_front_kn_s_m",
                        s.upper_vertical_damping_front_kn_s_m,
                    ),
                    (
                        "upper_lateral_damping_front_kn_s_m",
                        s.upper_lateral_damping_front_kn_s_m,
                    ),
                    (
                        "upper_vertical_damping_rear_kn_s_m",
                        s.upper_vertical_damping_rear_kn_s_m,
                    ),
                    (
                        "upper_lateral_damping_rear_kn_s_m",
                        s.upper_lateral_damping_rear_kn_s_m,
                    ),
                    (
                        "lower_vertical_damping_kn_s_m",
                        s.lower_vertical_damping_kn_s_m,
                    ),
                    (
                        "lower_lateral_damping_kn_s_m",
                        s.lower_lateral_damping_kn_s_m,
                    ),
                    ("moment_reference_length_m", s.moment_reference_length_m),
                ];
                for (k, v) in nonneg {
                    check_range(file, k, v, 0.0, 1e9)?;
                }
            }
            VehicleSpec::QuarterCar(s) => {
                check_range(file, "sprung_mass_kg", s.sprung_mass_kg, 1e-9, 1e9)?;
                check_range(
                    file,
                    "suspension_stiffness_kn_m",
                    s.suspension_stiffness_kn_m,
                    1e-9,
                    1e9,
                )?;
                check_range(
                    file,
                    "suspension_damping_kn_s_m",
                    s.suspension_damping_kn_s_m,
                    0.0,
                    1e9,
                )?;
                check_range(file, "unsprung_mass_kg", s.unsprung_mass_kg, 0.0, 1e9)?;
                if s.unsprung_mass_kg > 0.0 {
                    check_range(
                        file,
                        "tyre_stiffness_kn_m",
                        s.tyre_stiffness_kn_m,
                        1e-9,
                        1e9,
                    )?;
                }
                check_range(file, "tyre_damping_kn_s_m", s.tyre_damping_kn_s_m, 0.0, 1e9)?;
            }
            VehicleSpec::MovingForce(s) => check_range(file, "force_kn", s.force_kn, 0.0, 1e9)?,
        }
        Ok(())
    }

    /// Assembles the linear model.
    pub fn model(&self) -> VehicleModel {
        match &self.spec {
            VehicleSpec::ThirteenDof(s) => super::thirteen_dof::assemble(&self.name, s),
            VehicleSpec::QuarterCar(s) => quarter_car(&self.name, s),
            VehicleSpec::MovingForce(s) => moving_force(&self.name, s),
        }
    }
}

fn quarter_car(name: &str, s: &QuarterCarSpec) -> VehicleModel {
    use super::{Contact, ContactDirection, TrackSide};
    let (ks, cs) = (
        s.suspension_stiffness_kn_m * 1e3,
        s.suspension_damping_kn_s_m * 1e3,
    );
    let total = s.sprung_mass_kg + s.unsprung_mass_kg;
    let contact = |dof, k, c| Contact {
        wheel: 1,
        direction: ContactDirection::Vertical,
        dof: Some(dof),
        x_offset: 0.0,
        y_offset: 0.0,
        track: TrackSide::Windward,
        stiffness: k,
        damping: c,
        static_force: total * GRAVITY,
    };
    if s.unsprung_mass_kg > 0.0 {
        VehicleModel {
            name: name.into(),
            n_dof: 2,
            dof_names: vec!["z_v", "z_w"],
            mass: vec![s.sprung_mass_kg, 0.0, 0.0, s.unsprung_mass_kg],
            damping: vec![cs, -cs, -cs, cs],
            stiffness: vec![ks, -ks, -ks, ks],
            contacts: vec![contact(
                1,
                s.tyre_stiffness_kn_m * 1e3,
                s.tyre_damping_kn_s_m * 1e3,
            )],
            aero: None,
            total_mass: total,
            track_distance: 0.0,
            reference_area: 0.0,
            moment_reference_length: 0.0,
        }
    } else {
        VehicleModel {
            name: name.into(),
            n_dof: 1,
            dof_names: vec!["z_v"],
            mass: vec![s.sprung_mass_kg],
            damping: vec![0.0],
            stiffness: vec![0.0],
            contacts: vec![contact(0, ks, cs)],
            aero: None,
            total_mass: total,
            track_distance: 0.0,
            reference_area: 0.0,
            moment_reference_length: 0.0,
        }
    }
}

fn moving_force(name: &str, s: &MovingForceSpec) -> VehicleModel {
    use super::{Contact, ContactDirection, TrackSide};
    VehicleModel {
        name: name.into(),
        n_dof: 0,
        dof_names: Vec::new(),
        mass: Vec::new(),
        damping: Vec::new(),
        stiffness: Vec::new(),
        contacts: vec![Contact {
            wheel: 1,
            direction: ContactDirection::Vertical,
            dof: None,
            x_offset: 0.0,
            y_offset: 0.0,
            track: TrackSide::Windward,
            stiffness: 0.0,
            damping: 0.0,
            static_force: s.force_kn * 1e3,
        }],
        aero: None,
        total_mass: s.force_kn * 1e3 / GRAVITY,
        track_distance: 0.0,
        reference_area: 0.0,
        moment_reference_length: 0.0,
    }
}
