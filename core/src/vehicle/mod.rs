//! Vehicles as data (paper §3.4, Table 1; docs/physics.md §4): a TOML file describes a 13-DOF high-sided
//! vehicle, a quarter car or a moving constant force; [`VehicleModel`] is the assembled linear model the
//! solver integrates (mass, damping and stiffness of the suspension, and the tyre contact channels).
//!
//! Vehicle axes (the *travel frame*): x_v forward along the direction of travel, y_v towards the leeward
//! side (north, since the mean wind always blows towards the north), z up. Westbound crossings are
//! simulated mirrored onto eastbound ones (docs/physics.md §0): the travel coordinate s runs from the start of
//! the deck in the direction of travel, and the mirror keeps y (north) and z, so the vehicle equations
//! are the same for both directions.

pub mod spec;
pub mod thirteen_dof;

pub use spec::{VehicleFile, VehicleSpec};

/// Which wheel track a contact runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackSide {
    Windward,
    Leeward,
}

/// Direction of a contact channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactDirection {
    /// Vertical, force positive in compression.
    Vertical,
    /// Lateral, force positive towards leeward.
    Lateral,
}

/// A tyre–road contact: a spring and dashpot between a vehicle DOF (or nothing, for a moving force) and
/// the road surface at a point that moves with the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// Wheel label (1–4 for the 13-DOF vehicle). The wheel line is `track`; the axle is the group of
    /// contacts at the same `x_offset` (accident ratios, Eq. 5).
    pub wheel: u32,
    pub direction: ContactDirection,
    /// The vehicle DOF the tyre is attached to (`None`: a force that moves with no dynamics).
    pub dof: Option<usize>,
    /// Position along the vehicle from its centroid, m (+ forward).
    pub x_offset: f64,
    /// Lateral position from the vehicle centreline, m (+ leeward).
    pub y_offset: f64,
    pub track: TrackSide,
    pub stiffness: f64,
    pub damping: f64,
    /// Static share of the vehicle's weight carried by this contact, N (0 for lateral contacts).
    pub static_force: f64,
}

/// Indices of the body DOFs that receive aerodynamic forces and moments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AeroDofs {
    pub heave: usize,
    pub sway: usize,
    pub roll: usize,
    pub pitch: usize,
    pub yaw: usize,
}

/// The assembled linear vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleModel {
    pub name: String,
    pub n_dof: usize,
    pub dof_names: Vec<&'static str>,
    /// Row-major n×n mass, damping and stiffness of the vehicle without its tyres.
    pub mass: Vec<f64>,
    pub damping: Vec<f64>,
    pub stiffness: Vec<f64>,
    pub contacts: Vec<Contact>,
    pub aero: Option<AeroDofs>,
    pub total_mass: f64,
    /// Distance between the wheel tracks (2b), m; 0 for single-track vehicles.
    pub track_distance: f64,
    /// Frontal reference area A_f and moment reference length h_v, for Eq. 3.
    pub reference_area: f64,
    pub moment_reference_length: f64,
}

impl VehicleModel {
    /// Vertical contacts, in wheel order.
    pub fn vertical_contacts(&self) -> impl Iterator<Item = (usize, &Contact)> {
        self.contacts
            .iter()
            .enumerate()
            .filter(|(_, c)| c.direction == ContactDirection::Vertical)
    }

    /// Whether the accident ratios of Eq. 5 are defined for the model: an aerodynamic body on two wheel
    /// lines, every axle with vertical contacts (see [`crate::solver::AccidentLayout`]).
    pub fn has_accident_ratios(&self) -> bool {
        crate::solver::AccidentLayout::of(self).is_some()
    }
}

impl VehicleModel {
    /// Contact forces (compression and leeward positive) of the vehicle at rest on a rigid, flat road
    /// under steady body loads, from K_total v = f with the tyres grounded.
    pub fn static_contact_forces(&self, loads: &crate::solver::AeroLoads) -> Vec<f64> {
        let n = self.n_dof;
        let mut k = self.stiffness.clone();
        for c in &self.contacts {
            if let Some(d) = c.dof {
                k[d * n + d] += c.stiffness;
            }
        }
        let mut f = vec![0.0; n];
        if let Some(a) = self.aero {
            f[a.sway] += loads.side;
            f[a.heave] += loads.lift;
            f[a.roll] -= loads.roll;
            f[a.pitch] -= loads.pitch;
            f[a.yaw] += loads.yaw;
        }
        if n > 0 && crate::solver::dense::cholesky(&mut k, n) {
            crate::solver::dense::cholesky_solve(&k, n, &mut f);
        }
        self.contacts
            .iter()
            .map(|c| {
                let u = c.dof.map_or(0.0, |d| f[d]);
                match c.direction {
                    ContactDirection::Vertical => c.static_force - c.stiffness * u,
                    ContactDirection::Lateral => c.stiffness * u,
                }
            })
            .collect()
    }
}
