//! Coupled integration of bridge modes and vehicle DOFs (paper Eq. 2; PHYSICS.md §6–7).
//!
//! Unknowns x = [q (modal coordinates, unit modal mass); v (vehicle DOFs from static equilibrium)].
//! Bridge and vehicle are coupled only through the tyre contacts (no loss of contact): contact c is a
//! spring k_c and dashpot c_c on the relative displacement δ_c = v_w(c) − φ_c(t)·q − r_c(t), with φ_c the
//! bridge's displacement shape at the moving contact point (vertical: h + e α, e the offset from the
//! girder axis; lateral: p) and r_c the road irregularity (vertical only). Each contact also carries its
//! static share of the vehicle's weight onto the deck.
//!
//! **Monolithic coupling (choice).** Newmark average acceleration (β = ¼, γ = ½, settings) is applied to
//! the whole system, and the effective system is solved exactly at every step. Its bridge block is
//! diagonal plus the rank-n_c contact update, so it is eliminated with the Woodbury identity: the vehicle
//! DOFs are solved from an n_v × n_v system that includes the bridge's flexibility at the contacts, then
//! the modes follow — O(n_c² n_m + n_v³) per step instead of a dense (n_m + n_v)³ factorisation, with no
//! iteration and no allocation in the time loop.
//!
//! Accident ratios (Eq. 5), with F_Z,i the vertical and F_Y,i the lateral contact forces (compression and
//! leeward positive) of wheels 1–4 (1, 2 leeward; 1, 3 front):
//! η_o = (F_Z,L − F_Z,W)/(F_Z,L + F_Z,W), η_s = |f_S| / (μ_c (F_Z,F + F_Z,R)),
//! η_y = max over axles |F_Y,axle| / (μ_c F_Z,axle), η_G = max(η_o, η_s, η_y); the time maxima are
//! recorded with their time and the centroid's deck x.

// Index loops mirror the equations of the effective system.
#![allow(clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use super::dense::{cholesky, cholesky_solve};
use super::road::Road;
use crate::modal::ModalModel;
use crate::vehicle::{ContactDirection, VehicleModel};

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
}

impl Default for SolverSettings {
    fn default() -> Self {
        SolverSettings {
            dt_s: 0.01,
            newmark_beta: 0.25,
            newmark_gamma: 0.5,
            friction: 0.7,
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
    /// Time maxima of the accident ratios; `None` for vehicles without four wheels and aerodynamics.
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

/// Solver ordering of the modes: those acting vertically at the contacts first, then those acting
/// laterally (modes acting both ways in between), then the rest, so that every contact row is a
/// contiguous slice.
struct ModeOrder {
    /// Model index of solver index k.
    perm: Vec<usize>,
    vertical: std::ops::Range<usize>,
    lateral: std::ops::Range<usize>,
    /// Modes with any component on the girder; the others (e.g. the other girder's) are exactly
    /// decoupled from the vehicle and are not integrated.
    active: usize,
}

impl ModeOrder {
    fn new(b: &ModalModel, girder: usize) -> Self {
        let v = b.active_modes(girder, &[1, 2]);
        let l = b.active_modes(girder, &[0]);
        let both: Vec<usize> = v
            .iter()
            .copied()
            .filter(|n| l.binary_search(n).is_ok())
            .collect();
        let v_only: Vec<usize> = v
            .iter()
            .copied()
            .filter(|n| both.binary_search(n).is_err())
            .collect();
        let l_only: Vec<usize> = l
            .iter()
            .copied()
            .filter(|n| both.binary_search(n).is_err())
            .collect();
        let mut perm: Vec<usize> = v_only.iter().chain(&both).chain(&l_only).copied().collect();
        perm.extend(
            (0..b.n_modes()).filter(|n| v.binary_search(n).is_err() && l.binary_search(n).is_err()),
        );
        let (a, bb, cc) = (v_only.len(), both.len(), l_only.len());
        ModeOrder {
            perm,
            vertical: 0..a + bb,
            lateral: a..a + bb + cc,
            active: a + bb + cc,
        }
    }
}

/// Shape tables of one girder in solver order, node-major, for fast contact rows.
struct ContactShapes {
    /// (h, α) per node over the vertical range.
    h: Vec<f64>,
    alpha: Vec<f64>,
    /// p per node over the lateral range.
    p: Vec<f64>,
    nvr: usize,
    nlr: usize,
}

impl ContactShapes {
    fn new(b: &ModalModel, girder: usize, order: &ModeOrder) -> Self {
        let nn = b.girders[girder].x.len();
        let sh = &b.shapes[girder];
        let at = |n: usize, j: usize, comp: usize| sh[(n * nn + j) * 3 + comp];
        let (nvr, nlr) = (order.vertical.len(), order.lateral.len());
        let (mut h, mut alpha, mut p) = (
            Vec::with_capacity(nn * nvr),
            Vec::with_capacity(nn * nvr),
            Vec::with_capacity(nn * nlr),
        );
        for j in 0..nn {
            for k in order.vertical.clone() {
                h.push(at(order.perm[k], j, 1));
                alpha.push(at(order.perm[k], j, 2));
            }
            for k in order.lateral.clone() {
                p.push(at(order.perm[k], j, 0));
            }
        }
        ContactShapes {
            h,
            alpha,
            p,
            nvr,
            nlr,
        }
    }

    /// Vertical row (h + e α) at a located point into `out` (length nvr).
    #[inline]
    fn vertical(&self, node: usize, weight: f64, e: f64, out: &mut [f64]) {
        let n = self.nvr;
        let (h0, h1) = (
            &self.h[node * n..(node + 1) * n],
            &self.h[(node + 1) * n..(node + 2) * n],
        );
        let (a0, a1) = (
            &self.alpha[node * n..(node + 1) * n],
            &self.alpha[(node + 1) * n..(node + 2) * n],
        );
        let w0 = 1.0 - weight;
        for k in 0..n {
            out[k] = w0 * (h0[k] + e * a0[k]) + weight * (h1[k] + e * a1[k]);
        }
    }

    #[inline]
    fn lateral(&self, node: usize, weight: f64, out: &mut [f64]) {
        let n = self.nlr;
        let (p0, p1) = (
            &self.p[node * n..(node + 1) * n],
            &self.p[(node + 1) * n..(node + 2) * n],
        );
        let w0 = 1.0 - weight;
        for k in 0..n {
            out[k] = w0 * p0[k] + weight * p1[k];
        }
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Runs one crossing. `history` receives the time histories when given.
pub fn simulate(
    c: &Crossing,
    forcing: &dyn Forcing,
    mut history: Option<&mut History>,
) -> JobResult {
    let b = c.bridge;
    let veh = c.vehicle;
    let s = c.settings;
    let (nm_all, nv, nc) = (b.n_modes(), veh.n_dof, veh.contacts.len());
    let dt = s.dt_s;
    let (beta, gamma) = (s.newmark_beta, s.newmark_gamma);
    let a0 = 1.0 / (beta * dt * dt);
    let a1 = gamma / (beta * dt);
    let a2 = 1.0 / (beta * dt);
    let a3 = 1.0 / (2.0 * beta) - 1.0;
    let a4 = gamma / beta - 1.0;
    let a5 = dt * (gamma / (2.0 * beta) - 1.0);

    let gx = &b.girders[c.girder].x;
    let (x_first, x_last) = (gx[0], gx[gx.len() - 1]);
    let deck_x = |sv: f64| {
        if c.westbound {
            x_last - sv
        } else {
            x_first + sv
        }
    };

    // Modes in solver order; every modal array below is in that order.
    let order = ModeOrder::new(b, c.girder);
    // Only the modes acting on the vehicle's girder are integrated: a mode whose shapes vanish there
    // (the other girder's) is neither loaded by the vehicle nor coupled to these modes, aeroelastically
    // or otherwise, so it cannot change anything the vehicle feels.
    let nm = order.active;
    let perm = &order.perm;
    let shapes = ContactShapes::new(b, c.girder, &order);
    let omega: Vec<f64> = perm.iter().map(|&n| b.omega(n)).collect();
    let mut c_modal: Vec<f64> = (0..nm)
        .map(|k| 2.0 * b.modes[perm[k]].damping * omega[k])
        .collect();
    let mut k_modal: Vec<f64> = (0..nm).map(|k| omega[k] * omega[k]).collect();
    // Off-diagonal aeroelastic terms (solver indices): (row, column, damping, stiffness).
    let mut coupling: Vec<(usize, usize, f64, f64)> = Vec::new();
    if let Some(ae) = c.aeroelastic {
        let scale = (0..nm_all)
            .map(|n| {
                ae.damping[n * nm_all + n]
                    .abs()
                    .max(ae.stiffness[n * nm_all + n].abs())
            })
            .fold(0.0, f64::max);
        for i in 0..nm {
            let mi = perm[i];
            c_modal[i] += ae.damping[mi * nm_all + mi];
            k_modal[i] += ae.stiffness[mi * nm_all + mi];
            for j in 0..nm {
                let mj = perm[j];
                let (cd, kd) = (ae.damping[mi * nm_all + mj], ae.stiffness[mi * nm_all + mj]);
                // Relative to the geometric mean of the two diagonal terms.
                let local = (ae.damping[mi * nm_all + mi].abs()
                    * ae.damping[mj * nm_all + mj].abs())
                .sqrt()
                .max(
                    (ae.stiffness[mi * nm_all + mi].abs() * ae.stiffness[mj * nm_all + mj].abs())
                        .sqrt(),
                )
                .max(1e-12 * scale);
                if i != j && cd.abs().max(kd.abs()) > ae.threshold * local {
                    coupling.push((i, j, cd, kd));
                }
            }
        }
    }
    let d_eff: Vec<f64> = (0..nm).map(|n| k_modal[n] + a1 * c_modal[n] + a0).collect();
    let inv_d: Vec<f64> = d_eff.iter().map(|d| 1.0 / d).collect();

    // Vehicle effective matrix without the deck: V̂ + E W Eᵀ.
    let w: Vec<f64> = veh
        .contacts
        .iter()
        .map(|ct| {
            if ct.dof.is_some() {
                ct.stiffness + a1 * ct.damping
            } else {
                0.0
            }
        })
        .collect();
    let mut s0 = vec![0.0; nv * nv];
    for i in 0..nv * nv {
        s0[i] = veh.stiffness[i] + a0 * veh.mass[i] + a1 * veh.damping[i];
    }
    for (ci, ct) in veh.contacts.iter().enumerate() {
        if let Some(d) = ct.dof {
            s0[d * nv + d] += w[ci];
        }
    }
    // Non-zero entries of the vehicle's mass and damping, for the Newmark right-hand side.
    let mc_entries: Vec<(usize, usize, f64, f64)> = (0..nv * nv)
        .filter(|&i| veh.mass[i] != 0.0 || veh.damping[i] != 0.0)
        .map(|i| (i / nv, i % nv, veh.mass[i], veh.damping[i]))
        .collect();

    // Each contact's slice of the solver modes.
    let range: Vec<std::ops::Range<usize>> = veh
        .contacts
        .iter()
        .map(|ct| match ct.direction {
            ContactDirection::Vertical => order.vertical.clone(),
            ContactDirection::Lateral => order.lateral.clone(),
        })
        .collect();

    // Contacts with a DOF, grouped by shared modes (connected components of overlapping ranges).
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for ci in (0..nc).filter(|&ci| veh.contacts[ci].dof.is_some()) {
        let overlaps =
            |cj: &usize| range[ci].start.max(range[*cj].start) < range[ci].end.min(range[*cj].end);
        let hits: Vec<usize> = (0..groups.len())
            .filter(|&gi| groups[gi].iter().any(overlaps))
            .collect();
        let mut merged = vec![ci];
        for &gi in hits.iter().rev() {
            merged.extend(groups.remove(gi));
        }
        merged.sort_unstable();
        groups.push(merged);
    }
    let mut hfac: Vec<Vec<f64>> = groups
        .iter()
        .map(|m| vec![0.0; m.len() * m.len()])
        .collect();
    let mut group_active = vec![false; groups.len()];
    // The vehicle system is condensed on the DOFs that carry contacts (the wheels): the body block A is
    // constant, so S = [A B; Bᵀ C − U] is solved through the Schur complement C − U − Bᵀ A⁻¹ B, whose
    // constant part is precomputed; only the wheel block changes from step to step.
    let mut wheel: Vec<usize> = veh.contacts.iter().filter_map(|ct| ct.dof).collect();
    wheel.sort_unstable();
    wheel.dedup();
    let body: Vec<usize> = (0..nv)
        .filter(|d| wheel.binary_search(d).is_err())
        .collect();
    let (nb, nw) = (body.len(), wheel.len());
    let mut pos_w = vec![usize::MAX; nv];
    for (k, &d) in wheel.iter().enumerate() {
        pos_w[d] = k;
    }
    let mut a_fac: Vec<f64> = body
        .iter()
        .flat_map(|&i| body.iter().map(move |&j| (i, j)))
        .map(|(i, j)| s0[i * nv + j])
        .collect();
    let a_ok = nb == 0 || cholesky(&mut a_fac, nb);
    debug_assert!(a_ok, "vehicle body matrix is positive definite");
    // A⁻¹B, column by column (row-major nb × nw).
    let mut ainv_b = vec![0.0; nb * nw];
    let mut colb = vec![0.0; nb];
    for (k, &dw) in wheel.iter().enumerate() {
        for (a, &db) in body.iter().enumerate() {
            colb[a] = s0[db * nv + dw];
        }
        if nb > 0 {
            cholesky_solve(&a_fac, nb, &mut colb);
        }
        for a in 0..nb {
            ainv_b[a * nw + k] = colb[a];
        }
    }
    let mut c0p = vec![0.0; nw * nw];
    for (i, &di) in wheel.iter().enumerate() {
        for (j, &dj) in wheel.iter().enumerate() {
            let mut v0 = s0[di * nv + dj];
            for (a, &db) in body.iter().enumerate() {
                v0 -= s0[db * nv + di] * ainv_b[a * nw + j];
            }
            c0p[i * nw + j] = v0;
        }
    }
    let mut c0p_factor = c0p.clone();
    let c_ok = nw == 0 || cholesky(&mut c0p_factor, nw);
    debug_assert!(c_ok, "vehicle wheel matrix is positive definite");
    let (mut yb, mut xw, mut cw) = (vec![0.0; nb], vec![0.0; nw], vec![0.0; nw * nw]);

    // State and workspace (allocated once).
    let (mut q, mut qd, mut qdd) = (vec![0.0; nm], vec![0.0; nm], vec![0.0; nm]);
    let (mut v, mut vd, mut vdd) = (vec![0.0; nv], vec![0.0; nv], vec![0.0; nv]);
    // phi[ci] holds the contact's row over its range (full length nm for simple indexing).
    let mut phi = vec![0.0; nc * nm];
    let mut dinv_phi = vec![0.0; nc * nm];
    let mut on_deck = vec![false; nc];
    let mut road_r = vec![0.0; nc];
    let mut road_rd = vec![0.0; nc];
    let (mut rq, mut rv) = (vec![0.0; nm], vec![0.0; nv]);
    let mut fq = vec![0.0; nm_all];
    let mut gmat = vec![0.0; nc * nc];
    let mut hg = vec![0.0; nc * nc];
    let mut col = vec![0.0; nc];
    let mut g = vec![0.0; nc];
    let mut par = vec![0.0; nc];
    let mut y = vec![0.0; nm];
    let mut upred = vec![0.0; nm];
    let mut z = vec![0.0; nc];
    let (mut q_new, mut v_new) = (vec![0.0; nm], vec![0.0; nv]);
    let mut force = vec![0.0; nc];
    // Probe rows in solver order: vertical at the lane centre and lateral, full length.
    let mut probe_rows = vec![0.0; c.probes.len() * 2 * nm];
    let lane_at = |sv: f64| b.locate(c.girder, deck_x(sv));
    let mut tmp = vec![0.0; nm_all];
    for (p, &sp) in c.probes.iter().enumerate() {
        if let Some(at) = lane_at(sp) {
            b.vertical_row(at, c.lane_offset, &mut tmp);
            for k in 0..nm {
                probe_rows[p * 2 * nm + k] = tmp[perm[k]];
            }
            b.lateral_row(at, &mut tmp);
            for k in 0..nm {
                probe_rows[p * 2 * nm + nm + k] = tmp[perm[k]];
            }
        }
    }

    let four_wheel = veh.has_accident_ratios();
    if let Some(h) = history.as_deref_mut() {
        h.columns = vec!["t".into(), "x_vehicle".into()];
        if four_wheel {
            h.columns.extend((1..=4).map(|i| format!("fz_{i}")));
            h.columns.extend((1..=4).map(|i| format!("fy_{i}")));
            h.columns
                .extend(["eta_o", "eta_s", "eta_y", "eta_g"].map(String::from));
        } else {
            h.columns.push("fz_1".into());
            if nv > 0 {
                h.columns.push("z_v".into());
            }
        }
        for &p in c.probes {
            h.columns.push(format!("uz_at_{}", fmt_probe(p)));
            h.columns.push(format!("uy_at_{}", fmt_probe(p)));
        }
        h.values.clear();
    }

    let n_steps = ((c.end_s - c.start_s) / (c.speed * dt)).floor().max(0.0) as usize + 1;
    let (mut eo, mut es, mut ey) = (Maximum::none(), Maximum::none(), Maximum::none());
    let mu = s.friction;

    // Geometry and road of the contacts at time t: fills the rows, on_deck and the road.
    let mut node_hint = vec![usize::MAX; nc];
    let locate = |t: f64,
                  phi: &mut [f64],
                  on_deck: &mut [bool],
                  road_r: &mut [f64],
                  road_rd: &mut [f64],
                  node_hint: &mut [usize]| {
        let s_cg = c.start_s + c.speed * t;
        for (ci, ct) in veh.contacts.iter().enumerate() {
            let sc = s_cg + ct.x_offset;
            let r = range[ci].clone();
            let row = &mut phi[ci * nm + r.start..ci * nm + r.end];
            let hint = node_hint[ci];
            match b.locate_from(c.girder, deck_x(sc), (hint != usize::MAX).then_some(hint)) {
                Some(at) => {
                    node_hint[ci] = at.node;
                    on_deck[ci] = true;
                    match ct.direction {
                        ContactDirection::Vertical => {
                            shapes.vertical(at.node, at.weight, c.lane_offset + ct.y_offset, row)
                        }
                        ContactDirection::Lateral => shapes.lateral(at.node, at.weight, row),
                    }
                }
                None => {
                    if on_deck[ci] {
                        row.fill(0.0);
                    }
                    on_deck[ci] = false;
                }
            }
            if ct.direction == ContactDirection::Vertical {
                let (rr, slope) = c.road.at(ct.track, sc);
                road_r[ci] = rr;
                road_rd[ci] = slope * c.speed;
            }
        }
        s_cg
    };

    // Initial state: the vehicle in static equilibrium on the road at t = 0, the bridge at rest (or at
    // the given static state).
    let s_cg0 = locate(
        0.0,
        &mut phi,
        &mut on_deck,
        &mut road_r,
        &mut road_rd,
        &mut node_hint,
    );
    if nv > 0 {
        let mut k0 = veh.stiffness.clone();
        let mut f0 = vec![0.0; nv];
        for (ci, ct) in veh.contacts.iter().enumerate() {
            if let Some(d) = ct.dof {
                k0[d * nv + d] += ct.stiffness;
                f0[d] += ct.stiffness * road_r[ci];
            }
        }
        if cholesky(&mut k0, nv) {
            cholesky_solve(&k0, nv, &mut f0);
            v.copy_from_slice(&f0);
        }
    }
    if let Some(q0) = c.initial_modes {
        for k in 0..nm {
            q[k] = q0[perm[k]];
        }
    }
    fq.fill(0.0);
    forcing.bridge(0, 0.0, &mut fq);
    for k in 0..nm {
        qdd[k] = fq[perm[k]] - k_modal[k] * q[k];
    }
    for (ci, ct) in veh.contacts.iter().enumerate() {
        for k in range[ci].clone() {
            qdd[k] -= ct.static_force * phi[ci * nm + k];
        }
    }
    for &(i, j, _, kd) in &coupling {
        qdd[i] -= kd * q[j];
    }

    // Contact forces and accident ratios of the current state; appends a history row.
    let mut record = |t: f64,
                      s_cg: f64,
                      aero: AeroLoads,
                      q: &[f64],
                      qd: &[f64],
                      v: &[f64],
                      vd: &[f64],
                      phi: &[f64],
                      road_r: &[f64],
                      road_rd: &[f64],
                      force: &mut [f64],
                      history: Option<&mut History>| {
        for (ci, ct) in veh.contacts.iter().enumerate() {
            let r = range[ci].clone();
            let row = &phi[ci * nm + r.start..ci * nm + r.end];
            let (ud, udd) = (dot(row, &q[r.clone()]), dot(row, &qd[r]));
            let (uw, uwd) = ct.dof.map_or((0.0, 0.0), |d| (v[d], vd[d]));
            force[ci] = match ct.direction {
                ContactDirection::Vertical => {
                    ct.static_force
                        + ct.stiffness * (road_r[ci] + ud - uw)
                        + ct.damping * (road_rd[ci] + udd - uwd)
                }
                ContactDirection::Lateral => ct.stiffness * (uw - ud) + ct.damping * (uwd - udd),
            };
        }
        let x = deck_x(s_cg);
        let mut etas = [f64::NAN; 4];
        if four_wheel {
            let (fz, fy) = (&force[..4], &force[4..8]);
            let (zl, zw) = (fz[0] + fz[1], fz[2] + fz[3]);
            let eta_o = (zl - zw) / (zl + zw);
            let eta_s = aero.side.abs() / (mu * (zl + zw));
            let front = (fy[0] + fy[2]).abs() / (mu * (fz[0] + fz[2]));
            let rear = (fy[1] + fy[3]).abs() / (mu * (fz[1] + fz[3]));
            let eta_y = front.max(rear);
            eo.update(eta_o, t, x);
            es.update(eta_s, t, x);
            ey.update(eta_y, t, x);
            etas = [eta_o, eta_s, eta_y, eta_o.max(eta_s).max(eta_y)];
        }
        if let Some(h) = history {
            h.values.push(t);
            h.values.push(x);
            if four_wheel {
                h.values.extend_from_slice(&force[..8]);
                h.values.extend_from_slice(&etas);
            } else {
                h.values.push(force[0]);
                if nv > 0 {
                    h.values.push(v[0]);
                }
            }
            for p in 0..c.probes.len() {
                h.values
                    .push(dot(&probe_rows[p * 2 * nm..p * 2 * nm + nm], q));
                h.values
                    .push(dot(&probe_rows[p * 2 * nm + nm..(p + 1) * 2 * nm], q));
            }
        }
    };
    let aero0 = if veh.aero.is_some() {
        forcing.vehicle(0, 0.0, s_cg0)
    } else {
        AeroLoads::default()
    };
    record(
        0.0,
        s_cg0,
        aero0,
        &q,
        &qd,
        &v,
        &vd,
        &phi,
        &road_r,
        &road_rd,
        &mut force,
        history.as_deref_mut(),
    );

    for step in 1..n_steps {
        let t = step as f64 * dt;
        let s_cg = locate(
            t,
            &mut phi,
            &mut on_deck,
            &mut road_r,
            &mut road_rd,
            &mut node_hint,
        );
        // Right-hand side.
        fq.fill(0.0);
        forcing.bridge(step, t, &mut fq);
        for k in 0..nm {
            upred[k] = a1 * q[k] + a4 * qd[k] + a5 * qdd[k];
            rq[k] = fq[perm[k]] + (a0 * q[k] + a2 * qd[k] + a3 * qdd[k]) + c_modal[k] * upred[k];
        }
        for &(i, j, cd, kd) in &coupling {
            let (qp, qdp) = (
                q[j] + dt * qd[j] + 0.5 * dt * dt * qdd[j],
                qd[j] + dt * qdd[j],
            );
            rq[i] -= cd * qdp + kd * qp;
        }
        rv.fill(0.0);
        let aero = if veh.aero.is_some() {
            forcing.vehicle(step, t, s_cg)
        } else {
            AeroLoads::default()
        };
        if let Some(ad) = veh.aero {
            rv[ad.sway] += aero.side;
            rv[ad.heave] += aero.lift;
            rv[ad.roll] -= aero.roll;
            rv[ad.pitch] -= aero.pitch;
            rv[ad.yaw] += aero.yaw;
        }
        for &(i, j, m, cv) in &mc_entries {
            rv[i] += m * (a0 * v[j] + a2 * vd[j] + a3 * vdd[j])
                + cv * (a1 * v[j] + a4 * vd[j] + a5 * vdd[j]);
        }
        for (ci, ct) in veh.contacts.iter().enumerate() {
            let r = range[ci].clone();
            let row = &phi[ci * nm + r.start..ci * nm + r.end];
            if on_deck[ci] && ct.static_force != 0.0 {
                for (k, p) in r.clone().zip(row) {
                    rq[k] -= ct.static_force * p;
                }
            }
            let Some(d) = ct.dof else { continue };
            let mut pred = a1 * v[d] + a4 * vd[d] + a5 * vdd[d];
            if on_deck[ci] {
                pred -= dot(row, &upred[r.clone()]);
            }
            let r_eff = match ct.direction {
                ContactDirection::Vertical => ct.stiffness * road_r[ci] + ct.damping * road_rd[ci],
                ContactDirection::Lateral => 0.0,
            };
            // C_contact (a1 x + a4 ẋ + a5 ẍ) = c a (aᵀ …) and the road's k r + c ṙ along a = [−φ; e_w].
            let f = ct.damping * pred + r_eff;
            rv[d] += f;
            if on_deck[ci] {
                for (k, p) in r.zip(row) {
                    rq[k] -= f * p;
                }
            }
        }
        // Woodbury elimination of the bridge block A = D + P W Pᵀ, per group of contacts that share
        // modes (contacts in different groups have G = 0 between them).
        for ci in 0..nc {
            if on_deck[ci] {
                for k in range[ci].clone() {
                    dinv_phi[ci * nm + k] = phi[ci * nm + k] * inv_d[k];
                }
            }
        }
        let mut any_on_deck = false;
        for (gi, members) in groups.iter().enumerate() {
            group_active[gi] = members.iter().any(|&ci| on_deck[ci]);
            if !group_active[gi] {
                continue;
            }
            any_on_deck = true;
            let k = members.len();
            let hf = &mut hfac[gi];
            for (a, &i) in members.iter().enumerate() {
                let ri = range[i].clone();
                g[i] = if on_deck[i] {
                    dot(
                        &dinv_phi[i * nm + ri.start..i * nm + ri.end],
                        &rq[ri.clone()],
                    )
                } else {
                    0.0
                };
                for (bb, &j) in members.iter().enumerate().take(a + 1) {
                    let rj = range[j].clone();
                    let (lo, hi) = (ri.start.max(rj.start), ri.end.min(rj.end));
                    let gij = if on_deck[i] && on_deck[j] && lo < hi {
                        dot(
                            &phi[i * nm + lo..i * nm + hi],
                            &dinv_phi[j * nm + lo..j * nm + hi],
                        )
                    } else {
                        0.0
                    };
                    gmat[i * nc + j] = gij;
                    gmat[j * nc + i] = gij;
                    hf[a * k + bb] = gij;
                    hf[bb * k + a] = gij;
                }
                hf[a * k + a] += 1.0 / w[i];
            }
            // H = (W⁻¹ + G)⁻¹. With G H = I − W⁻¹H, the vehicle's share of the bridge flexibility is
            // W (G − G H G) W = H G W and the load it sees is W (g − G H g) = H g.
            let ok = cholesky(hf, k);
            debug_assert!(ok, "contact matrix is positive definite");
            for (bb, &j) in members.iter().enumerate() {
                for (a, &i) in members.iter().enumerate() {
                    col[a] = gmat[i * nc + j];
                }
                cholesky_solve(hf, k, &mut col[..k]);
                for (a, &i) in members.iter().enumerate() {
                    hg[i * nc + j] = col[a];
                }
                let _ = bb;
            }
            for (a, &i) in members.iter().enumerate() {
                col[a] = g[i];
            }
            cholesky_solve(hf, k, &mut col[..k]);
            for (a, &i) in members.iter().enumerate() {
                par[i] = col[a];
            }
        }
        // Vehicle system, condensed on the wheel DOFs.
        if nv > 0 {
            for (k, &d) in body.iter().enumerate() {
                yb[k] = rv[d];
            }
            if nb > 0 {
                cholesky_solve(&a_fac, nb, &mut yb);
            }
            for (k, &d) in wheel.iter().enumerate() {
                let mut r = rv[d];
                for a in 0..nb {
                    r -= s0[body[a] * nv + d] * yb[a];
                }
                xw[k] = r;
            }
            if any_on_deck {
                cw.copy_from_slice(&c0p);
                for (gi, members) in groups.iter().enumerate() {
                    if !group_active[gi] {
                        continue;
                    }
                    for &ci in members {
                        let Some(di) = veh.contacts[ci].dof else {
                            continue;
                        };
                        xw[pos_w[di]] += par[ci];
                        for &cj in members {
                            let Some(dj) = veh.contacts[cj].dof else {
                                continue;
                            };
                            cw[pos_w[di] * nw + pos_w[dj]] -= hg[ci * nc + cj] * w[cj];
                        }
                    }
                }
                let ok = cholesky(&mut cw, nw);
                debug_assert!(ok, "vehicle effective matrix is positive definite");
                cholesky_solve(&cw, nw, &mut xw);
            } else {
                cholesky_solve(&c0p_factor, nw, &mut xw);
            }
            for (k, &d) in wheel.iter().enumerate() {
                v_new[d] = xw[k];
            }
            for (a, &d) in body.iter().enumerate() {
                let mut x = yb[a];
                for k in 0..nw {
                    x -= ainv_b[a * nw + k] * xw[k];
                }
                v_new[d] = x;
            }
        }
        // Modes: q = A⁻¹ (r_q + P W Eᵀ v).
        y.copy_from_slice(&rq);
        for (ci, ct) in veh.contacts.iter().enumerate() {
            if let (Some(d), true) = (ct.dof, on_deck[ci]) {
                let f = w[ci] * v_new[d];
                for k in range[ci].clone() {
                    y[k] += f * phi[ci * nm + k];
                }
            }
        }
        for k in 0..nm {
            q_new[k] = y[k] * inv_d[k];
        }
        for (gi, members) in groups.iter().enumerate() {
            if !group_active[gi] {
                continue;
            }
            let k = members.len();
            for (a, &ci) in members.iter().enumerate() {
                let r = range[ci].clone();
                z[a] = if on_deck[ci] {
                    dot(&dinv_phi[ci * nm + r.start..ci * nm + r.end], &y[r])
                } else {
                    0.0
                };
            }
            cholesky_solve(&hfac[gi], k, &mut z[..k]);
            for (a, &ci) in members.iter().enumerate() {
                if on_deck[ci] {
                    for kk in range[ci].clone() {
                        q_new[kk] -= dinv_phi[ci * nm + kk] * z[a];
                    }
                }
            }
        }
        // Newmark update.
        for k in 0..nm {
            let acc = a0 * (q_new[k] - q[k]) - a2 * qd[k] - a3 * qdd[k];
            qd[k] += dt * ((1.0 - gamma) * qdd[k] + gamma * acc);
            qdd[k] = acc;
            q[k] = q_new[k];
        }
        for i in 0..nv {
            let acc = a0 * (v_new[i] - v[i]) - a2 * vd[i] - a3 * vdd[i];
            vd[i] += dt * ((1.0 - gamma) * vdd[i] + gamma * acc);
            vdd[i] = acc;
            v[i] = v_new[i];
        }
        record(
            t,
            s_cg,
            aero,
            &q,
            &qd,
            &v,
            &vd,
            &phi,
            &road_r,
            &road_rd,
            &mut force,
            history.as_deref_mut(),
        );
    }

    let mut eg = Maximum::none();
    let mut governing = None;
    if four_wheel {
        for (m, mode) in [
            (eo, AccidentMode::Overturning),
            (es, AccidentMode::SideSlip),
            (ey, AccidentMode::Yawing),
        ] {
            if m.value > eg.value {
                eg = m;
                governing = Some(mode);
            }
        }
    }
    let some = |m: Maximum| four_wheel.then_some(m);
    JobResult {
        eta_o: some(eo),
        eta_s: some(es),
        eta_y: some(ey),
        eta_g: some(eg),
        governing,
        steps: n_steps,
        dof: nm + nv,
        modes: nm_all,
        active_modes: nm,
    }
}
