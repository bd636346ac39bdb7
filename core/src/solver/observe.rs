//! Observers of a crossing: what is kept of each state of the coupled system, outside the iteration.
//!
//! [`CoupledSystem::step`](super::CoupledSystem::step) hands every state to the observers as a
//! [`StepView`]; [`HistoryRecorder`] appends it to the time histories ([`History`]) and
//! [`AccidentMaxima`] keeps the time maxima of the accident ratios of paper Eq. 5 (§2 step 3) with their
//! time and the centroid's deck x, which make the [`JobResult`].
//!
//! **Assessment window (choice, `solver.assess`; docs/physics.md §7).** The maxima are kept twice in
//! one pass: over the [`DeckWindow`] — from the front axle entering the deck to the rear axle leaving
//! it, the crossing of the bridge that the paper assesses — and over the whole crossing, approach and
//! run-out included. A [`JobResult`] carries both readings; [`JobResult::assessed`] gives the one a
//! campaign's [`AssessWindow`] assesses (default: the deck).

use serde::{Deserialize, Serialize};

use super::accident::AccidentRatios;
use super::crossing::{AeroLoads, Crossing};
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

/// Over which states of a crossing the accident ratios are assessed (`solver.assess`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AssessWindow {
    /// From the vehicle's front axle entering the deck to its rear axle leaving it ([`DeckWindow`]):
    /// the crossing of the bridge (paper §2 step 3, §3.5).
    #[default]
    Deck,
    /// Every state: approach, deck and run-out.
    Crossing,
}

impl AssessWindow {
    /// The setting's name in the campaign file.
    pub fn as_str(self) -> &'static str {
        match self {
            AssessWindow::Deck => "deck",
            AssessWindow::Crossing => "crossing",
        }
    }
}

/// The states of a crossing on the deck: the centroid's travel coordinate s with the frontmost contact
/// on or past the deck's start (s + front ≥ 0) and the rearmost one not yet past its end
/// (s + rear ≤ deck length).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeckWindow {
    /// Largest and smallest contact x offset from the centroid (forward positive), m.
    pub front_m: f64,
    pub rear_m: f64,
    /// Length of the deck along the travel coordinate: the x extent of the vehicle's girder, m.
    pub deck_len_m: f64,
}

impl DeckWindow {
    /// The window of a crossing (empty when the vehicle has no contacts or the girder no nodes).
    pub fn of(c: &Crossing) -> DeckWindow {
        let offsets = c.vehicle.contacts.iter().map(|k| k.x_offset);
        let front_m = offsets.clone().fold(f64::NEG_INFINITY, f64::max);
        let rear_m = offsets.fold(f64::INFINITY, f64::min);
        let deck_len_m = c
            .bridge
            .girders
            .get(c.girder)
            .and_then(|g| Some(g.x.last()? - g.x.first()?))
            .unwrap_or(f64::NAN);
        DeckWindow {
            front_m,
            rear_m,
            deck_len_m,
        }
    }

    /// Whether the centroid at travel coordinate `s` (m) is in the window.
    pub fn contains(&self, s: f64) -> bool {
        s + self.front_m >= 0.0 && s + self.rear_m <= self.deck_len_m
    }

    /// The centroid's travel coordinates where the window opens and closes, m.
    pub fn s_range(&self) -> (f64, f64) {
        (-self.front_m, self.deck_len_m - self.rear_m)
    }
}

/// The accident-ratio maxima of one reading (one window of the crossing). `None`: Eq. 5 is not
/// defined for the vehicle (no aerodynamic body, or not two wheel lines; see [`super::accident`]), or,
/// for the deck reading, the vehicle never had a state in the [`DeckWindow`] (possible only in a
/// crossing that starts or ends on the deck, never in a campaign's).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Maxima {
    pub eta_o: Option<Maximum>,
    pub eta_s: Option<Maximum>,
    pub eta_y: Option<Maximum>,
    pub eta_g: Option<Maximum>,
    pub governing: Option<AccidentMode>,
}

impl Maxima {
    /// No reading.
    pub const NONE: Maxima = Maxima {
        eta_o: None,
        eta_s: None,
        eta_y: None,
        eta_g: None,
        governing: None,
    };

    /// [η_o, η_s, η_y, η_G].
    pub fn etas(&self) -> [Option<Maximum>; 4] {
        [self.eta_o, self.eta_s, self.eta_y, self.eta_g]
    }
}

/// What one simulation returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    /// Time maxima of the accident ratios over the [`DeckWindow`].
    pub deck: Maxima,
    /// Time maxima over every state of the crossing, approach and run-out included.
    pub crossing: Maxima,
    pub steps: usize,
    /// DOFs integrated: the active modes and the vehicle's DOFs.
    pub dof: usize,
    /// Modes of the bridge model.
    pub modes: usize,
    /// Modes acting on the vehicle's girder (the others are exactly decoupled and skipped).
    pub active_modes: usize,
}

impl JobResult {
    /// The reading a campaign assesses.
    pub fn assessed(&self, w: AssessWindow) -> &Maxima {
        match w {
            AssessWindow::Deck => &self.deck,
            AssessWindow::Crossing => &self.crossing,
        }
    }
}

/// Running maxima of η_o, η_s and η_y of one window.
#[derive(Debug, Clone, Copy)]
struct Running {
    eta_o: Maximum,
    eta_s: Maximum,
    eta_y: Maximum,
    /// States with ratios seen.
    states: usize,
}

impl Running {
    fn new() -> Self {
        Running {
            eta_o: Maximum::none(),
            eta_s: Maximum::none(),
            eta_y: Maximum::none(),
            states: 0,
        }
    }

    fn update(&mut self, r: &AccidentRatios, t: f64, x: f64) {
        self.eta_o.update(r.overturning, t, x);
        self.eta_s.update(r.side_slip, t, x);
        self.eta_y.update(r.yawing, t, x);
        self.states += 1;
    }

    /// η_G is the largest of the three, the first in the order η_o, η_s, η_y on a tie.
    fn maxima(&self, defined: bool) -> Maxima {
        if !defined {
            return Maxima::NONE;
        }
        let mut eg = Maximum::none();
        let mut governing = None;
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
        Maxima {
            eta_o: Some(self.eta_o),
            eta_s: Some(self.eta_s),
            eta_y: Some(self.eta_y),
            eta_g: Some(eg),
            governing,
        }
    }
}

/// Running time maxima of η_o, η_s and η_y (Eq. 5), and η_G from them, over the whole crossing and
/// over its [`DeckWindow`].
#[derive(Debug, Clone)]
pub struct AccidentMaxima {
    defined: bool,
    window: DeckWindow,
    crossing: Running,
    deck: Running,
}

impl AccidentMaxima {
    pub fn new(sys: &CoupledSystem) -> Self {
        AccidentMaxima {
            defined: sys.has_accident_ratios(),
            window: DeckWindow::of(sys.crossing()),
            crossing: Running::new(),
            deck: Running::new(),
        }
    }

    /// The window the deck reading is taken over.
    pub fn window(&self) -> DeckWindow {
        self.window
    }

    /// The job result: both readings and the crossing's sizes.
    pub fn result(&self, dims: Dimensions) -> JobResult {
        JobResult {
            deck: self.deck.maxima(self.defined && self.deck.states > 0),
            crossing: self.crossing.maxima(self.defined),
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
            self.crossing.update(&r, s.time_s, s.x_m);
            if self.window.contains(s.s_m) {
                self.deck.update(&r, s.time_s, s.x_m);
            }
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
