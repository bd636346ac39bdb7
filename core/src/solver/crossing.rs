//! What one crossing integrates (paper Eq. 2, §3.5): the bridge's modal model, the vehicle, the road,
//! the external forcing (buffeting on the deck, Eq. 3 loads on the vehicle), the self-excited deck
//! forces and the integration settings, and the checks that they can be integrated.

use serde::{Deserialize, Serialize};

use super::error::SolverError;
use super::road::{Road, RoadRate};
use crate::modal::ModalModel;
use crate::vehicle::VehicleModel;

/// Integration settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverSettings {
    /// Time step, s (paper: 0.01).
    pub dt_s: f64,
    pub newmark_beta: f64,
    pub newmark_gamma: f64,
    /// Tyre–pavement friction coefficient μ_c of Eq. 5 (paper: 0.7).
    pub friction: f64,
    /// How the road's rate enters the tyre dampers **(choice: [`RoadRate::Step`], the increment over
    /// the step; the paper is silent)**.
    pub road_rate: RoadRate,
    /// Whether the deck's velocity under a moving contact includes the convective term V·φ′(x)·q of
    /// d/dt[φ(x(t)) q(t)] = φ q̇ + V φ′ q **(choice: true, the exact kinematics; the paper is silent)**.
    /// The term is applied with the second-order Newmark predictor of the step (q + Δt q̇ + ½Δt² q̈),
    /// like the off-diagonal aeroelastic coupling, so that the effective system stays symmetric.
    pub convective: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            dt_s: 0.01,
            newmark_beta: 0.25,
            newmark_gamma: 0.5,
            friction: 0.7,
            road_rate: RoadRate::Step,
            convective: true,
        }
    }
}

/// Aerodynamic loads on the vehicle body (Eq. 3), in the travel frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AeroLoads {
    /// Side force, N, + towards leeward.
    pub side: f64,
    /// Lift, N, + up.
    pub lift: f64,
    /// Rolling moment about the centroid, N·m, + rolling the body towards leeward.
    pub roll: f64,
    /// Pitching moment, N·m, + nose up.
    pub pitch: f64,
    /// Yawing moment, N·m, + nose towards leeward.
    pub yaw: f64,
}

/// External forcing that does not depend on the response: modal wind forces on the bridge and the
/// aerodynamic loads on the vehicle.
pub trait Forcing {
    /// Adds the modal forces on the bridge at step `step` (time t) to `out`.
    fn bridge(&self, _step: usize, _t: f64, _out: &mut [f64]) {}
    /// Loads on the vehicle with its centroid at travel coordinate s.
    fn vehicle(&self, _step: usize, _t: f64, _s: f64) -> AeroLoads {
        AeroLoads::default()
    }
}

/// No wind.
pub struct NoForcing;
impl Forcing for NoForcing {}

/// The number of states a crossing from travel coordinate `start_s` to `end_s` (m) at `speed` (m/s)
/// with time step `dt` (s) has: the state at t = 0 and one per step while the centroid has not passed
/// `end_s`, i.e. ⌊(end_s − start_s) / (speed·Δt)⌋ + 1.
pub fn step_count(start_s: f64, end_s: f64, speed: f64, dt: f64) -> usize {
    ((end_s - start_s) / (speed * dt)).floor().max(0.0) as usize + 1
}

/// One crossing of one vehicle.
pub struct Crossing<'a> {
    pub bridge: &'a ModalModel,
    pub girder: usize,
    /// Lane centre offset from the girder axis, m (+ north).
    pub lane_offset: f64,
    /// Westbound crossings run mirrored: travel coordinate s = x_end − x.
    pub westbound: bool,
    pub vehicle: &'a VehicleModel,
    /// Driving speed, m/s.
    pub speed: f64,
    /// Centroid travel coordinate at t = 0 and where the crossing ends, m (s = 0 at the deck's start).
    pub start_s: f64,
    pub end_s: f64,
    pub road: Road<'a>,
    /// Travel coordinates of deck probes whose displacement is recorded in the history.
    pub probes: &'a [f64],
    pub settings: SolverSettings,
    /// Self-excited deck forces as modal aerodynamic damping and stiffness.
    pub aeroelastic: Option<Aeroelastic<'a>>,
    /// Initial modal displacement (the static equilibrium under the mean wind), default zero.
    pub initial_modes: Option<&'a [f64]>,
}

/// Modal aerodynamic damping and stiffness matrices (row-major n_m × n_m): the force on mode n is
/// −Σ_m (C_nm q̇_m + K_nm q_m).
///
/// **Choice:** the diagonal enters the implicit Newmark system; the off-diagonal coupling, which is
/// small, is applied explicitly with the second-order Newmark predictor of the current step
/// (q + Δt q̇ + ½Δt² q̈), so that the bridge block stays diagonal. Off-diagonal entries smaller than
/// `threshold` times the geometric mean of their two diagonal terms are skipped (`solver.
/// aeroelastic_coupling_threshold`, default 0.1; 0 keeps all). On the paper case, keeping all 2,664
/// off-diagonal entries instead of none changes η_G by 1e-5 (relative) and costs 2× the run time.
#[derive(Debug, Clone, Copy)]
pub struct Aeroelastic<'a> {
    pub damping: &'a [f64],
    pub stiffness: &'a [f64],
    pub threshold: f64,
}

fn finite(what: &'static str, v: f64) -> Result<(), SolverError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SolverError::invalid(what, v, "must be finite"))
    }
}

fn positive(what: &'static str, v: f64) -> Result<(), SolverError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(SolverError::invalid(what, v, "must be positive and finite"))
    }
}

fn all_finite(what: &'static str, v: &[f64]) -> Result<(), SolverError> {
    match v.iter().find(|x| !x.is_finite()) {
        None => Ok(()),
        Some(x) => Err(SolverError::invalid(what, x, "every entry must be finite")),
    }
}

fn length(what: &'static str, got: usize, expected: usize) -> Result<(), SolverError> {
    if got == expected {
        Ok(())
    } else {
        Err(SolverError::invalid(
            what,
            format!("{got} entries"),
            "does not match the model's size",
        ))
    }
}

impl Crossing<'_> {
    /// Checks everything the integration indexes or divides by, so that the time loop cannot panic
    /// and a NaN does not enter it from the inputs (cold path, once per crossing).
    pub fn check(&self) -> Result<(), SolverError> {
        let s = &self.settings;
        positive("solver.dt_s", s.dt_s)?;
        positive("solver.newmark_beta", s.newmark_beta)?;
        finite("solver.newmark_gamma", s.newmark_gamma)?;
        positive("solver.friction", s.friction)?;
        positive("crossing speed", self.speed)?;
        finite("crossing start_s", self.start_s)?;
        finite("crossing end_s", self.end_s)?;
        finite("lane offset", self.lane_offset)?;
        all_finite("probe positions", self.probes)?;
        self.check_bridge()?;
        self.check_vehicle()?;
        if let Road::Table {
            s,
            windward,
            leeward,
            patch_m,
        } = self.road
        {
            length("road table windward", windward.len(), s.len())?;
            length("road table leeward", leeward.len(), s.len())?;
            all_finite("road table s", s)?;
            all_finite("road table windward", windward)?;
            all_finite("road table leeward", leeward)?;
            if s.windows(2).any(|w| w[1] <= w[0]) {
                return Err(SolverError::invalid(
                    "road table s",
                    "not increasing",
                    "must increase strictly",
                ));
            }
            if !(patch_m.is_finite() && patch_m >= 0.0) {
                return Err(SolverError::invalid(
                    "tyre patch",
                    patch_m,
                    "must be zero (point contact) or a positive length",
                ));
            }
        }
        Ok(())
    }

    fn check_bridge(&self) -> Result<(), SolverError> {
        let b = self.bridge;
        let nm = b.n_modes();
        if self.girder >= b.girders.len() || self.girder >= b.shapes.len() {
            return Err(SolverError::invalid(
                "girder index",
                self.girder,
                "the modal model has no such girder",
            ));
        }
        let nn = b.girders[self.girder].x.len();
        if nn < 2 {
            return Err(SolverError::invalid(
                "girder nodes",
                nn,
                "a girder needs at least two nodes",
            ));
        }
        all_finite("girder node x", &b.girders[self.girder].x)?;
        length("girder shapes", b.shapes[self.girder].len(), nm * nn * 3)?;
        all_finite("girder shapes", &b.shapes[self.girder])?;
        for m in &b.modes {
            finite("mode frequency", m.frequency_hz)?;
            finite("mode damping", m.damping)?;
        }
        if let Some(q0) = self.initial_modes {
            length("initial modes", q0.len(), nm)?;
            all_finite("initial modes", q0)?;
        }
        if let Some(ae) = self.aeroelastic {
            length("aeroelastic damping", ae.damping.len(), nm * nm)?;
            length("aeroelastic stiffness", ae.stiffness.len(), nm * nm)?;
            all_finite("aeroelastic damping", ae.damping)?;
            all_finite("aeroelastic stiffness", ae.stiffness)?;
            finite("aeroelastic coupling threshold", ae.threshold)?;
        }
        Ok(())
    }

    fn check_vehicle(&self) -> Result<(), SolverError> {
        let v = self.vehicle;
        let n = v.n_dof;
        for (what, m) in [
            ("vehicle mass", &v.mass),
            ("vehicle damping", &v.damping),
            ("vehicle stiffness", &v.stiffness),
        ] {
            length(what, m.len(), n * n)?;
            all_finite(what, m)?;
        }
        if v.contacts.is_empty() {
            return Err(SolverError::invalid(
                "vehicle contacts",
                0,
                "a vehicle needs at least one contact",
            ));
        }
        for ct in &v.contacts {
            finite("contact x offset", ct.x_offset)?;
            finite("contact y offset", ct.y_offset)?;
            finite("contact stiffness", ct.stiffness)?;
            finite("contact damping", ct.damping)?;
            finite("contact static force", ct.static_force)?;
            if let Some(d) = ct.dof {
                if d >= n {
                    return Err(SolverError::invalid(
                        "contact dof",
                        d,
                        "the vehicle has no such dof",
                    ));
                }
            }
        }
        if let Some(a) = v.aero {
            if [a.heave, a.sway, a.roll, a.pitch, a.yaw]
                .iter()
                .any(|&d| d >= n)
            {
                return Err(SolverError::invalid(
                    "aerodynamic dofs",
                    format!("{a:?}"),
                    "the vehicle has no such dof",
                ));
            }
        }
        Ok(())
    }
}
