//! Observers of a crossing: what is kept of each state of the coupled system, outside the iteration.
//!
//! [`CoupledSystem::step`](super::CoupledSystem::step) hands every state to the observers as a
//! [`StepView`]; [`HistoryRecorder`] appends it to the time histories ([`History`]) and
//! [`AccidentMaxima`] keeps the time maxima of the accident ratios of paper Eq. 5 (§2 step 3) with their
//! time and the centroid's deck x, which make the [`JobResult`].

use serde::{Deserialize, Serialize};

use super::accident::AccidentRatios;
use super::crossing::AeroLoads;
use super::step::{dot, CoupledSystem, Dimensions};
use crate::vehicle::ContactDirection;

/// One state of the crossing as observers see it.
#[derive(Debug, Clone, Copy)]
pub struct StepView<'s> {
    pub step: usize,
    pub time_s: f64,
    /// Travel coordinate and deck x of the vehicle centroid, m.
    pub s_m: f64,
    pub x_m: f64,
    /// Aerodynamic loads on the vehicle at this step.
    pub aero: AeroLoads,
    /// One force per contact of the vehicle, in its order (compression and leeward positive), N.
    pub contact_forces: &'s [f64],
    /// The accident ratios, when defined for the vehicle.
    pub ratios: Option<AccidentRatios>,
    /// Vehicle DOFs from static equilibrium, in the vehicle's order.
    pub vehicle_dofs: &'s [f64],
    /// Modal coordinates of the integrated modes, in solver order.
    pub(super) modes: &'s [f64],
    pub(super) probe_rows: &'s [f64],
}

impl StepView<'_> {
    /// Vertical (at the lane centre) and lateral deck displacement at probe `p` of the crossing, m.
    pub fn probe(&self, p: usize) -> (f64, f64) {
        let nm = self.modes.len();
        let row = &self.probe_rows[p * 2 * nm..(p + 1) * 2 * nm];
        (dot(&row[..nm], self.modes), dot(&row[nm..], self.modes))
    }
}

/// Sees every state of a crossing, in order.
pub trait Observer {
    fn observe(&mut self, s: &StepView);
}

/// A time maximum and where it happened.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Maximum {
    pub value: f64,
    pub time_s: f64,
    /// Deck x of the vehicle centroid, m.
    pub x_m: f64,
}

impl Maximum {
    fn none() -> Self {
        Maximum {
            value: f64::NEG_INFINITY,
            time_s: f64::NAN,
            x_m: f64::NAN,
        }
    }
    fn update(&mut self, v: f64, t: f64, x: f64) {
        if v > self.value {
            *self = Maximum {
                value: v,
                time_s: t,
                x_m: x,
            };
        }
    }
}

/// The accident mode that governs η_G.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AccidentMode {
    Overturning,
    SideSlip,
    Yawing,
}

/// What one simulation returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// Time maxima of the accident ratios; `None` for vehicles for which Eq. 5 is not defined (no
    /// aerodynamic body, or not two wheel lines; see [`super::accident`]).
    pub eta_o: Option<Maximum>,
    pub eta_s: Option<Maximum>,
    pub eta_y: Option<Maximum>,
    pub eta_g: Option<Maximum>,
    pub governing: Option<AccidentMode>,
    pub steps: usize,
    /// DOFs integrated: the active modes and the vehicle's DOFs.
    pub dof: usize,
    /// Modes of the bridge model.
    pub modes: usize,
    /// Modes acting on the vehicle's girder (the others are exactly decoupled and skipped).
    pub active_modes: usize,
}

/// Running time maxima of η_o, η_s and η_y (Eq. 5), and η_G from them.
#[derive(Debug, Clone)]
pub struct AccidentMaxima {
    defined: bool,
    eta_o: Maximum,
    eta_s: Maximum,
    eta_y: Maximum,
}

impl AccidentMaxima {
    pub fn new(sys: &CoupledSystem) -> Self {
        AccidentMaxima {
            defined: sys.has_accident_ratios(),
            eta_o: Maximum::none(),
            eta_s: Maximum::none(),
            eta_y: Maximum::none(),
        }
    }

    /// The job result: the maxima (η_G the largest of the three, the first in the order η_o, η_s, η_y
    /// on a tie) and the crossing's sizes.
    pub fn result(&self, dims: Dimensions) -> JobResult {
        let mut eg = Maximum::none();
        let mut governing = None;
        if self.defined {
            for (m, mode) in [
                (self.eta_o, AccidentMode::Overturning),
                (self.eta_s, AccidentMode::SideSlip),
                (self.eta_y, AccidentMode::Yawing),
            ] {
                if m.value > eg.value {
                    eg = m;
                    governing = Some(mode);
                }
            }
        }
        let some = |m: Maximum| self.defined.then_some(m);
        JobResult {
            eta_o: some(self.eta_o),
            eta_s: some(self.eta_s),
            eta_y: some(self.eta_y),
            eta_g: some(eg),
            governing,
            steps: dims.steps,
            dof: dims.dof,
            modes: dims.modes,
            active_modes: dims.active_modes,
        }
    }
}

impl Observer for AccidentMaxima {
    fn observe(&mut self, s: &StepView) {
        if let Some(r) = s.ratios {
            self.eta_o.update(r.overturning, s.time_s, s.x_m);
            self.eta_s.update(r.side_slip, s.time_s, s.x_m);
            self.eta_y.update(r.yawing, s.time_s, s.x_m);
        }
    }
}

/// Time histories: named columns, one row per step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct History {
    pub columns: Vec<String>,
    /// Row-major values.
    pub values: Vec<f64>,
}

impl History {
    pub fn rows(&self) -> usize {
        if self.columns.is_empty() {
            0
        } else {
            self.values.len() / self.columns.len()
        }
    }

    /// Column by name.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(
            self.values
                .iter()
                .skip(i)
                .step_by(self.columns.len())
                .copied()
                .collect(),
        )
    }
}

fn fmt_probe(x: f64) -> String {
    let s = format!("{x}");
    s.trim_end_matches(".0").to_string()
}

/// Appends every state to a [`History`]: t, x_vehicle; with accident ratios the contact forces
/// (fz_i / fy_i by wheel, in contact order) and eta_o, eta_s, eta_y, eta_g; otherwise fz_1 and, with
/// vehicle DOFs, z_v (the first DOF); then uz_at_s, uy_at_s per probe.
pub struct HistoryRecorder<'h> {
    history: &'h mut History,
    ratios: bool,
    has_dofs: bool,
    probes: usize,
}

impl<'h> HistoryRecorder<'h> {
    /// Sets the columns (the values are cleared and room is made for every row).
    pub fn new(sys: &CoupledSystem, history: &'h mut History) -> Self {
        let c = sys.crossing();
        let ratios = sys.has_accident_ratios();
        let has_dofs = c.vehicle.n_dof > 0;
        let h = &mut *history;
        h.columns = vec!["t".into(), "x_vehicle".into()];
        if ratios {
            h.columns
                .extend(c.vehicle.contacts.iter().map(|ct| match ct.direction {
                    ContactDirection::Vertical => format!("fz_{}", ct.wheel),
                    ContactDirection::Lateral => format!("fy_{}", ct.wheel),
                }));
            h.columns
                .extend(["eta_o", "eta_s", "eta_y", "eta_g"].map(String::from));
        } else {
            h.columns.push("fz_1".into());
            if has_dofs {
                h.columns.push("z_v".into());
            }
        }
        for &p in c.probes {
            h.columns.push(format!("uz_at_{}", fmt_probe(p)));
            h.columns.push(format!("uy_at_{}", fmt_probe(p)));
        }
        h.values.clear();
        let room = sys.dimensions().steps.saturating_mul(h.columns.len());
        // Only a hint: growing on demand gives the same values.
        let _ = h.values.try_reserve_exact(room);
        HistoryRecorder {
            history,
            ratios,
            has_dofs,
            probes: c.probes.len(),
        }
    }
}

impl Observer for HistoryRecorder<'_> {
    fn observe(&mut self, s: &StepView) {
        let h = &mut self.history.values;
        h.push(s.time_s);
        h.push(s.x_m);
        match (self.ratios, s.ratios) {
            (true, Some(r)) => {
                h.extend_from_slice(s.contact_forces);
                h.extend_from_slice(&[r.overturning, r.side_slip, r.yawing, r.global]);
            }
            (true, None) => {
                h.extend_from_slice(s.contact_forces);
                h.extend_from_slice(&[f64::NAN; 4]);
            }
            (false, _) => {
                h.push(s.contact_forces[0]);
                if self.has_dofs {
                    h.push(s.vehicle_dofs[0]);
                }
            }
        }
        for p in 0..self.probes {
            let (uz, uy) = s.probe(p);
            h.push(uz);
            h.push(uy);
        }
    }
}
