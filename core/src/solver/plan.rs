//! The plan of one crossing: everything about the effective Newmark system of paper Eq. 2 that does
//! not change from step to step, computed and factorised once (§3.5).
//!
//! - the solver ordering of the bridge modes and the girder's shape tables at the contacts;
//! - the diagonal modal damping and stiffness (structural plus the diagonal of the aeroelastic
//!   matrices) and the explicit off-diagonal aeroelastic coupling;
//! - the vehicle's effective matrix V̂ + E W Eᵀ condensed on its wheel DOFs (body block factorised,
//!   constant Schur complement precomputed);
//! - the groups of contacts that share bridge modes (the Woodbury blocks of the step);
//! - the probe rows and the Eq. 5 wheel layout.

// Index loops mirror the equations of the effective system.
#![allow(clippy::needless_range_loop)]

use std::ops::Range;

use super::accident::AccidentLayout;
use super::crossing::Crossing;
use super::dense::{cholesky, cholesky_solve};
use super::error::{Factorisation, SolverError};
use crate::modal::ModalModel;
use crate::vehicle::{ContactDirection, VehicleModel};

/// Solver ordering of the modes: those acting vertically at the contacts first, then those acting
/// laterally (modes acting both ways in between), then the rest, so that every contact row is a
/// contiguous slice.
pub(super) struct ModeOrder {
    /// Model index of solver index k.
    pub perm: Vec<usize>,
    pub vertical: Range<usize>,
    pub lateral: Range<usize>,
    /// Modes with any component on the girder; the others (e.g. the other girder's) are exactly
    /// decoupled from the vehicle and are not integrated.
    pub active: usize,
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
pub(super) struct ContactShapes {
    /// (h, α) per node over the vertical range.
    h: Vec<f64>,
    alpha: Vec<f64>,
    /// p per node over the lateral range.
    p: Vec<f64>,
    /// 1 / (x_{j+1} − x_j) per element, for the slope rows φ′ of the convective term.
    inv_dx: Vec<f64>,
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
        let x = &b.girders[girder].x;
        let inv_dx = x.windows(2).map(|w| 1.0 / (w[1] - w[0])).collect();
        ContactShapes {
            h,
            alpha,
            p,
            inv_dx,
            nvr,
            nlr,
        }
    }

    /// Vertical row (h + e α) at a located point into `out` (length nvr).
    #[inline]
    pub fn vertical(&self, node: usize, weight: f64, e: f64, out: &mut [f64]) {
        let n = self.nvr;
        let ((h0, h1), (a0, a1)) = (element(&self.h, n, node), element(&self.alpha, n, node));
        let w0 = 1.0 - weight;
        for k in 0..n {
            out[k] = w0 * (h0[k] + e * a0[k]) + weight * (h1[k] + e * a1[k]);
        }
    }

    /// d/dx of the vertical row (h + e α) in the element after `node` (the shapes are linear between
    /// nodes, so the slope is constant over an element).
    #[inline]
    pub fn vertical_slope(&self, node: usize, e: f64, out: &mut [f64]) {
        let n = self.nvr;
        let ((h0, h1), (a0, a1)) = (element(&self.h, n, node), element(&self.alpha, n, node));
        let k = self.inv_dx[node];
        for i in 0..n {
            out[i] = k * ((h1[i] - h0[i]) + e * (a1[i] - a0[i]));
        }
    }

    /// d/dx of the lateral row in the element after `node`.
    #[inline]
    pub fn lateral_slope(&self, node: usize, out: &mut [f64]) {
        let n = self.nlr;
        let (p0, p1) = element(&self.p, n, node);
        let k = self.inv_dx[node];
        for i in 0..n {
            out[i] = k * (p1[i] - p0[i]);
        }
    }

    #[inline]
    pub fn lateral(&self, node: usize, weight: f64, out: &mut [f64]) {
        let n = self.nlr;
        let (p0, p1) = element(&self.p, n, node);
        let w0 = 1.0 - weight;
        for k in 0..n {
            out[k] = w0 * p0[k] + weight * p1[k];
        }
    }
}

/// The rows of a node-major table at `node` and `node + 1` (the two ends of an element), `n` per node.
#[inline]
fn element(v: &[f64], n: usize, node: usize) -> (&[f64], &[f64]) {
    (
        &v[node * n..(node + 1) * n],
        &v[(node + 1) * n..(node + 2) * n],
    )
}

/// Newmark integration constants a0…a5 (Bathe's notation).
#[derive(Debug, Clone, Copy)]
pub(super) struct Newmark {
    pub dt: f64,
    pub gamma: f64,
    pub a0: f64,
    pub a1: f64,
    pub a2: f64,
    pub a3: f64,
    pub a4: f64,
    pub a5: f64,
}

impl Newmark {
    fn new(dt: f64, beta: f64, gamma: f64) -> Self {
        Newmark {
            dt,
            gamma,
            a0: 1.0 / (beta * dt * dt),
            a1: gamma / (beta * dt),
            a2: 1.0 / (beta * dt),
            a3: 1.0 / (2.0 * beta) - 1.0,
            a4: gamma / beta - 1.0,
            a5: dt * (gamma / (2.0 * beta) - 1.0),
        }
    }
}

/// The bridge block: diagonal modal damping and stiffness in solver order, the explicit off-diagonal
/// aeroelastic terms and the inverse of the effective diagonal.
pub(super) struct BridgeBlock {
    pub c_modal: Vec<f64>,
    pub k_modal: Vec<f64>,
    /// Off-diagonal aeroelastic terms (solver indices): (row, column, damping, stiffness).
    pub coupling: Vec<(usize, usize, f64, f64)>,
    /// 1 / (k + a1 c + a0).
    pub inv_d: Vec<f64>,
}

impl BridgeBlock {
    fn new(c: &Crossing, order: &ModeOrder, nm: usize, nw: &Newmark) -> Self {
        let b = c.bridge;
        let nm_all = b.n_modes();
        let perm = &order.perm;
        let omega: Vec<f64> = perm.iter().map(|&n| b.omega(n)).collect();
        let mut c_modal: Vec<f64> = (0..nm)
            .map(|k| 2.0 * b.modes[perm[k]].damping * omega[k])
            .collect();
        let mut k_modal: Vec<f64> = (0..nm).map(|k| omega[k] * omega[k]).collect();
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
                        (ae.stiffness[mi * nm_all + mi].abs()
                            * ae.stiffness[mj * nm_all + mj].abs())
                        .sqrt(),
                    )
                    .max(1e-12 * scale);
                    if i != j && cd.abs().max(kd.abs()) > ae.threshold * local {
                        coupling.push((i, j, cd, kd));
                    }
                }
            }
        }
        let d_eff: Vec<f64> = (0..nm)
            .map(|n| k_modal[n] + nw.a1 * c_modal[n] + nw.a0)
            .collect();
        let inv_d: Vec<f64> = d_eff.iter().map(|d| 1.0 / d).collect();
        BridgeBlock {
            c_modal,
            k_modal,
            coupling,
            inv_d,
        }
    }
}

/// The vehicle's effective matrix S = V̂ + E W Eᵀ condensed on the DOFs that carry contacts (the
/// wheels): the body block A is constant, so S = [A B; Bᵀ C − U] is solved through the Schur
/// complement C − U − Bᵀ A⁻¹ B, whose constant part is precomputed; only the wheel block changes from
/// step to step.
pub(super) struct VehicleBlock {
    /// Contact weights w_c = k_c + a1 c_c (0 for contacts without a DOF).
    pub w: Vec<f64>,
    /// S without the deck, row-major n_v × n_v.
    pub s0: Vec<f64>,
    /// Non-zero entries of the vehicle's mass and damping, for the Newmark right-hand side.
    pub mc_entries: Vec<(usize, usize, f64, f64)>,
    pub wheel: Vec<usize>,
    pub body: Vec<usize>,
    /// Position of a wheel DOF in `wheel`.
    pub pos_w: Vec<usize>,
    /// Cholesky factor of A.
    pub a_fac: Vec<f64>,
    /// A⁻¹B (row-major nb × nw).
    pub ainv_b: Vec<f64>,
    /// C − Bᵀ A⁻¹ B and its factor.
    pub c0p: Vec<f64>,
    pub c0p_factor: Vec<f64>,
    /// Factor of K_v + tyre stiffness, for the static equilibrium at t = 0.
    pub k_static: Vec<f64>,
}

impl VehicleBlock {
    fn new(veh: &VehicleModel, nw: &Newmark) -> Result<Self, SolverError> {
        let nv = veh.n_dof;
        let (a0, a1) = (nw.a0, nw.a1);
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
        if let Some((ci, _)) = veh
            .contacts
            .iter()
            .zip(&w)
            .enumerate()
            .find(|(_, (ct, &wc))| ct.dof.is_some() && (wc.is_nan() || wc <= 0.0))
        {
            return Err(SolverError::invalid(
                "contact stiffness + a1 damping",
                format!("{} (contact {ci})", w[ci]),
                "a contact on a vehicle dof needs a positive stiffness or damping",
            ));
        }
        let mut s0 = vec![0.0; nv * nv];
        for i in 0..nv * nv {
            s0[i] = veh.stiffness[i] + a0 * veh.mass[i] + a1 * veh.damping[i];
        }
        for (ci, ct) in veh.contacts.iter().enumerate() {
            if let Some(d) = ct.dof {
                s0[d * nv + d] += w[ci];
            }
        }
        let mc_entries: Vec<(usize, usize, f64, f64)> = (0..nv * nv)
            .filter(|&i| veh.mass[i] != 0.0 || veh.damping[i] != 0.0)
            .map(|i| (i / nv, i % nv, veh.mass[i], veh.damping[i]))
            .collect();
        let mut wheel: Vec<usize> = veh.contacts.iter().filter_map(|ct| ct.dof).collect();
        wheel.sort_unstable();
        wheel.dedup();
        let body: Vec<usize> = (0..nv)
            .filter(|d| wheel.binary_search(d).is_err())
            .collect();
        let mut pos_w = vec![usize::MAX; nv];
        for (k, &d) in wheel.iter().enumerate() {
            pos_w[d] = k;
        }
        let (a_fac, ainv_b, c0p, c0p_factor) = condense(&s0, nv, &body, &wheel)?;
        let mut k_static = veh.stiffness.clone();
        for ct in &veh.contacts {
            if let Some(d) = ct.dof {
                k_static[d * nv + d] += ct.stiffness;
            }
        }
        if nv > 0 && !cholesky(&mut k_static, nv) {
            return Err(SolverError::PlanNotPositiveDefinite {
                which: Factorisation::StaticEquilibrium,
            });
        }
        Ok(VehicleBlock {
            w,
            s0,
            mc_entries,
            wheel,
            body,
            pos_w,
            a_fac,
            ainv_b,
            c0p,
            c0p_factor,
            k_static,
        })
    }
}

/// Factor of A, A⁻¹B, C − Bᵀ A⁻¹ B and its factor, for S = [A B; Bᵀ C].
#[allow(clippy::type_complexity)]
fn condense(
    s0: &[f64],
    nv: usize,
    body: &[usize],
    wheel: &[usize],
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>), SolverError> {
    let (nb, nw) = (body.len(), wheel.len());
    let mut a_fac: Vec<f64> = body
        .iter()
        .flat_map(|&i| body.iter().map(move |&j| (i, j)))
        .map(|(i, j)| s0[i * nv + j])
        .collect();
    if !(nb == 0 || cholesky(&mut a_fac, nb)) {
        return Err(SolverError::PlanNotPositiveDefinite {
            which: Factorisation::VehicleBody,
        });
    }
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
    if !(nw == 0 || cholesky(&mut c0p_factor, nw)) {
        return Err(SolverError::PlanNotPositiveDefinite {
            which: Factorisation::WheelSchur,
        });
    }
    Ok((a_fac, ainv_b, c0p, c0p_factor))
}

/// Contacts with a DOF, grouped by shared modes (connected components of overlapping ranges).
fn contact_groups(veh: &VehicleModel, range: &[Range<usize>]) -> Vec<Vec<usize>> {
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for ci in (0..veh.contacts.len()).filter(|&ci| veh.contacts[ci].dof.is_some()) {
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
    groups
}

/// Everything constant over the crossing.
pub(super) struct Plan<'a> {
    pub c: &'a Crossing<'a>,
    /// Modes of the model, active (integrated) modes, vehicle DOFs, contacts.
    pub nm_all: usize,
    pub nm: usize,
    pub nv: usize,
    pub nc: usize,
    pub newmark: Newmark,
    pub n_steps: usize,
    /// First and last node x of the girder.
    pub x_first: f64,
    pub x_last: f64,
    pub order: ModeOrder,
    pub shapes: ContactShapes,
    pub bridge: BridgeBlock,
    pub vehicle: VehicleBlock,
    /// Each contact's slice of the solver modes.
    pub range: Vec<Range<usize>>,
    pub groups: Vec<Vec<usize>>,
    /// Probe rows in solver order: vertical at the lane centre and lateral, full length nm each.
    pub probe_rows: Vec<f64>,
    pub layout: Option<AccidentLayout>,
}

impl<'a> Plan<'a> {
    pub fn new(c: &'a Crossing<'a>) -> Result<Self, SolverError> {
        c.check()?;
        let b = c.bridge;
        let veh = c.vehicle;
        let s = c.settings;
        let newmark = Newmark::new(s.dt_s, s.newmark_beta, s.newmark_gamma);
        let gx = &b.girders[c.girder].x;
        let order = ModeOrder::new(b, c.girder);
        // Only the modes acting on the vehicle's girder are integrated: a mode whose shapes vanish
        // there (the other girder's) is neither loaded by the vehicle nor coupled to these modes,
        // aeroelastically or otherwise, so it cannot change anything the vehicle feels.
        let nm = order.active;
        let shapes = ContactShapes::new(b, c.girder, &order);
        let bridge = BridgeBlock::new(c, &order, nm, &newmark);
        let vehicle = VehicleBlock::new(veh, &newmark)?;
        let range: Vec<Range<usize>> = veh
            .contacts
            .iter()
            .map(|ct| match ct.direction {
                ContactDirection::Vertical => order.vertical.clone(),
                ContactDirection::Lateral => order.lateral.clone(),
            })
            .collect();
        let groups = contact_groups(veh, &range);
        let n_steps = super::crossing::step_count(c.start_s, c.end_s, c.speed, newmark.dt);
        let mut plan = Plan {
            c,
            nm_all: b.n_modes(),
            nm,
            nv: veh.n_dof,
            nc: veh.contacts.len(),
            newmark,
            n_steps,
            x_first: gx[0],
            x_last: gx[gx.len() - 1],
            order,
            shapes,
            bridge,
            vehicle,
            range,
            groups,
            probe_rows: Vec::new(),
            layout: AccidentLayout::of(veh),
        };
        plan.probe_rows = plan.probe_rows();
        Ok(plan)
    }

    /// dx/ds: +1 eastbound, −1 westbound (the crossing runs mirrored).
    #[inline]
    pub fn deck_direction(&self) -> f64 {
        if self.c.westbound {
            -1.0
        } else {
            1.0
        }
    }

    /// Deck x of travel coordinate s.
    #[inline]
    pub fn deck_x(&self, sv: f64) -> f64 {
        if self.c.westbound {
            self.x_last - sv
        } else {
            self.x_first + sv
        }
    }

    fn probe_rows(&self) -> Vec<f64> {
        let (b, c, nm, perm) = (self.c.bridge, self.c, self.nm, &self.order.perm);
        let mut probe_rows = vec![0.0; c.probes.len() * 2 * nm];
        let mut tmp = vec![0.0; self.nm_all];
        for (p, &sp) in c.probes.iter().enumerate() {
            if let Some(at) = b.locate(c.girder, self.deck_x(sp)) {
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
        probe_rows
    }
}
