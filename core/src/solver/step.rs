//! One time step of the coupled system of paper Eq. 2 (§3.5) under Newmark's scheme: the explicit
//! state transition x(t) → x(t + Δt) of a planned [`CoupledSystem`], on buffers allocated once.
//!
//! A step locates the contacts on the deck, assembles the effective right-hand side (external forcing,
//! Newmark history terms, static wheel loads, road irregularity, the deck's convective velocity under
//! the contacts and the explicit off-diagonal aeroelastic coupling), eliminates the bridge block with the Woodbury identity per group of contacts
//! that share modes, solves the vehicle on its wheel DOFs with the bridge's flexibility at the contacts,
//! recovers the modes and updates velocities and accelerations. It then evaluates the contact forces
//! and the Eq. 5 ratios that observers see. Every factorisation that fails is an error, and so is a
//! contact force that is not finite.

// Index loops mirror the equations of the effective system.
#![allow(clippy::needless_range_loop)]

use super::accident::AccidentRatios;
use super::crossing::{AeroLoads, Crossing, Forcing};
use super::dense::{cholesky, cholesky_solve};
use super::error::{Factorisation, SolverError};
use super::observe::StepView;
use super::plan::Plan;
use crate::vehicle::ContactDirection;

#[inline]
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The response at the current step.
struct State {
    q: Vec<f64>,
    qd: Vec<f64>,
    qdd: Vec<f64>,
    v: Vec<f64>,
    vd: Vec<f64>,
    vdd: Vec<f64>,
    /// Index of the current state; `None` before the first [`CoupledSystem::step`].
    step: Option<usize>,
    t: f64,
    /// Travel coordinate of the centroid.
    s_cg: f64,
    aero: AeroLoads,
    ratios: Option<AccidentRatios>,
    /// The error of a failed step, returned again by any later call.
    failed: Option<SolverError>,
}

/// Buffers of one step (allocated once).
struct Work {
    /// phi[ci] holds the contact's row over its range (full length nm for simple indexing).
    phi: Vec<f64>,
    /// dphi[ci]: d/dx of the contact's row (filled only with `solver.convective`).
    dphi: Vec<f64>,
    dinv_phi: Vec<f64>,
    on_deck: Vec<bool>,
    road_r: Vec<f64>,
    road_rd: Vec<f64>,
    node_hint: Vec<usize>,
    rq: Vec<f64>,
    rv: Vec<f64>,
    fq: Vec<f64>,
    gmat: Vec<f64>,
    hg: Vec<f64>,
    col: Vec<f64>,
    g: Vec<f64>,
    par: Vec<f64>,
    y: Vec<f64>,
    upred: Vec<f64>,
    z: Vec<f64>,
    q_new: Vec<f64>,
    v_new: Vec<f64>,
    force: Vec<f64>,
    /// Factor of W⁻¹ + G per contact group.
    hfac: Vec<Vec<f64>>,
    group_active: Vec<bool>,
    yb: Vec<f64>,
    xw: Vec<f64>,
    cw: Vec<f64>,
}

impl Work {
    fn new(p: &Plan) -> Self {
        let (nm, nv, nc) = (p.nm, p.nv, p.nc);
        let (nb, nw) = (p.vehicle.body.len(), p.vehicle.wheel.len());
        Work {
            phi: vec![0.0; nc * nm],
            dphi: vec![0.0; nc * nm],
            dinv_phi: vec![0.0; nc * nm],
            on_deck: vec![false; nc],
            road_r: vec![0.0; nc],
            road_rd: vec![0.0; nc],
            node_hint: vec![usize::MAX; nc],
            rq: vec![0.0; nm],
            rv: vec![0.0; nv],
            fq: vec![0.0; p.nm_all],
            gmat: vec![0.0; nc * nc],
            hg: vec![0.0; nc * nc],
            col: vec![0.0; nc],
            g: vec![0.0; nc],
            par: vec![0.0; nc],
            y: vec![0.0; nm],
            upred: vec![0.0; nm],
            z: vec![0.0; nc],
            q_new: vec![0.0; nm],
            v_new: vec![0.0; nv],
            force: vec![0.0; nc],
            hfac: p
                .groups
                .iter()
                .map(|m| vec![0.0; m.len() * m.len()])
                .collect(),
            group_active: vec![false; p.groups.len()],
            yb: vec![0.0; nb],
            xw: vec![0.0; nw],
            cw: vec![0.0; nw * nw],
        }
    }
}

/// Sizes of an integrated crossing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dimensions {
    /// States of the crossing, t = 0 included.
    pub steps: usize,
    /// DOFs integrated: the active modes and the vehicle's DOFs.
    pub dof: usize,
    /// Modes of the bridge model.
    pub modes: usize,
    /// Modes acting on the vehicle's girder (the others are exactly decoupled and skipped).
    pub active_modes: usize,
}

/// The coupled bridge–vehicle system of one crossing: planned once by [`CoupledSystem::new`], then
/// advanced by [`CoupledSystem::step`] with no allocation.
pub struct CoupledSystem<'a> {
    plan: Plan<'a>,
    state: State,
    work: Work,
}

impl<'a> CoupledSystem<'a> {
    /// Checks the crossing and plans it: mode ordering, shape tables, constant factorisations. Fails
    /// on inputs out of their domain and on constant matrices that are not positive definite.
    pub fn new(c: &'a Crossing<'a>) -> Result<Self, SolverError> {
        let plan = Plan::new(c)?;
        let (nm, nv) = (plan.nm, plan.nv);
        let state = State {
            q: vec![0.0; nm],
            qd: vec![0.0; nm],
            qdd: vec![0.0; nm],
            v: vec![0.0; nv],
            vd: vec![0.0; nv],
            vdd: vec![0.0; nv],
            step: None,
            t: 0.0,
            s_cg: c.start_s,
            aero: AeroLoads::default(),
            ratios: None,
            failed: None,
        };
        let work = Work::new(&plan);
        Ok(CoupledSystem { plan, state, work })
    }

    /// The next state: the first call evaluates the initial state (step 0, t = 0: the vehicle in
    /// static equilibrium on the road, the bridge at rest or at the given static state), each later
    /// call advances one Δt. `None` once the crossing has ended. After an error the system stays
    /// failed and returns the same error.
    pub fn step(&mut self, forcing: &dyn Forcing) -> Result<Option<StepView<'_>>, SolverError> {
        if let Some(e) = &self.state.failed {
            return Err(e.clone());
        }
        let next = self.state.step.map_or(0, |k| k + 1);
        if next >= self.plan.n_steps {
            return Ok(None);
        }
        let done = if next == 0 {
            self.initial_state(forcing)
        } else {
            self.advance(next, forcing)
        };
        if let Err(e) = done {
            self.state.failed = Some(e.clone());
            return Err(e);
        }
        self.state.step = Some(next);
        Ok(Some(self.view_of(next)))
    }

    /// The current state, once [`CoupledSystem::step`] has produced one.
    pub fn view(&self) -> Option<StepView<'_>> {
        self.state.step.map(|k| self.view_of(k))
    }

    fn view_of(&self, step: usize) -> StepView<'_> {
        let (p, st) = (&self.plan, &self.state);
        StepView {
            step,
            time_s: st.t,
            s_m: st.s_cg,
            x_m: p.deck_x(st.s_cg),
            aero: st.aero,
            contact_forces: &self.work.force,
            ratios: st.ratios,
            vehicle_dofs: &st.v,
            modes: &st.q,
            probe_rows: &p.probe_rows,
        }
    }

    /// Whether every state of the crossing has been produced.
    pub fn is_finished(&self) -> bool {
        self.state.step.is_some_and(|k| k + 1 >= self.plan.n_steps)
    }

    pub fn dimensions(&self) -> Dimensions {
        let p = &self.plan;
        Dimensions {
            steps: p.n_steps,
            dof: p.nm + p.nv,
            modes: p.nm_all,
            active_modes: p.nm,
        }
    }

    /// Whether the accident ratios of Eq. 5 are defined for the vehicle (see [`super::accident`]).
    pub fn has_accident_ratios(&self) -> bool {
        self.plan.layout.is_some()
    }

    pub fn crossing(&self) -> &Crossing<'a> {
        self.plan.c
    }

    /// Step 0.
    fn initial_state(&mut self, forcing: &dyn Forcing) -> Result<(), SolverError> {
        let (p, st, w) = (&self.plan, &mut self.state, &mut self.work);
        let (c, veh, nm, nv) = (p.c, p.c.vehicle, p.nm, p.nv);
        let s_cg0 = locate(p, 0.0, w);
        if nv > 0 {
            // K_static v = Σ k_c r_c e_w(c).
            for (ci, ct) in veh.contacts.iter().enumerate() {
                if let Some(d) = ct.dof {
                    st.v[d] += ct.stiffness * w.road_r[ci];
                }
            }
            cholesky_solve(&p.vehicle.k_static, nv, &mut st.v);
        }
        let perm = &p.order.perm;
        if let Some(q0) = c.initial_modes {
            for k in 0..nm {
                st.q[k] = q0[perm[k]];
            }
        }
        w.fq.fill(0.0);
        forcing.bridge(0, 0.0, &mut w.fq);
        for k in 0..nm {
            st.qdd[k] = w.fq[perm[k]] - p.bridge.k_modal[k] * st.q[k];
        }
        for (ci, ct) in veh.contacts.iter().enumerate() {
            for k in p.range[ci].clone() {
                st.qdd[k] -= ct.static_force * w.phi[ci * nm + k];
            }
        }
        for &(i, j, _, kd) in &p.bridge.coupling {
            st.qdd[i] -= kd * st.q[j];
        }
        let aero0 = if veh.aero.is_some() {
            forcing.vehicle(0, 0.0, s_cg0)
        } else {
            AeroLoads::default()
        };
        self.settle(0, 0.0, s_cg0, aero0)
    }

    /// Steps 1, 2, …
    fn advance(&mut self, step: usize, forcing: &dyn Forcing) -> Result<(), SolverError> {
        let t = step as f64 * self.plan.newmark.dt;
        let (p, st, w) = (&self.plan, &mut self.state, &mut self.work);
        let s_cg = locate(p, t, w);
        let aero = assemble_rhs(p, st, w, forcing, step, t, s_cg);
        let any_on_deck = eliminate_bridge(p, w, step, t)?;
        solve_vehicle(p, w, any_on_deck, step, t)?;
        solve_modes(p, w);
        newmark_update(p, st, w);
        self.settle(step, t, s_cg, aero)
    }

    /// Contact forces and accident ratios of the new state.
    fn settle(
        &mut self,
        step: usize,
        t: f64,
        s_cg: f64,
        aero: AeroLoads,
    ) -> Result<(), SolverError> {
        let (p, st, w) = (&self.plan, &mut self.state, &mut self.work);
        contact_forces(p, st, w);
        if let Some(ci) = w.force.iter().position(|f| !f.is_finite()) {
            return Err(SolverError::NonFinite {
                contact: ci,
                step,
                time_s: t,
            });
        }
        st.t = t;
        st.s_cg = s_cg;
        st.aero = aero;
        st.ratios = p
            .layout
            .as_ref()
            .map(|l| l.ratios(&w.force, aero.side, p.c.settings.friction));
        Ok(())
    }
}

/// Geometry and road of the contacts at time t: fills the rows, on_deck and the road; returns the
/// centroid's travel coordinate.
fn locate(p: &Plan, t: f64, w: &mut Work) -> f64 {
    let (c, b, nm) = (p.c, p.c.bridge, p.nm);
    let Work {
        phi,
        dphi,
        on_deck,
        road_r,
        road_rd,
        node_hint,
        ..
    } = w;
    let s_cg = c.start_s + c.speed * t;
    let settings = &c.settings;
    for (ci, ct) in c.vehicle.contacts.iter().enumerate() {
        let sc = s_cg + ct.x_offset;
        let r = p.range[ci].clone();
        let row = &mut phi[ci * nm + r.start..ci * nm + r.end];
        let drow = &mut dphi[ci * nm + r.start..ci * nm + r.end];
        let hint = node_hint[ci];
        match b.locate_from(c.girder, p.deck_x(sc), (hint != usize::MAX).then_some(hint)) {
            Some(at) => {
                node_hint[ci] = at.node;
                on_deck[ci] = true;
                let e = c.lane_offset + ct.y_offset;
                match ct.direction {
                    ContactDirection::Vertical => {
                        p.shapes.vertical(at.node, at.weight, e, row);
                        if settings.convective {
                            p.shapes.vertical_slope(at.node, e, drow);
                        }
                    }
                    ContactDirection::Lateral => {
                        p.shapes.lateral(at.node, at.weight, row);
                        if settings.convective {
                            p.shapes.lateral_slope(at.node, drow);
                        }
                    }
                }
            }
            None => {
                if on_deck[ci] {
                    row.fill(0.0);
                    drow.fill(0.0);
                }
                on_deck[ci] = false;
            }
        }
        if ct.direction == ContactDirection::Vertical {
            let (rr, rd) =
                c.road
                    .excitation(ct.track, sc, c.speed, settings.dt_s, settings.road_rate);
            road_r[ci] = rr;
            road_rd[ci] = rd;
        }
    }
    s_cg
}

/// The effective right-hand side (r_q, r_v) of the step; returns the vehicle's aerodynamic loads.
fn assemble_rhs(
    p: &Plan,
    st: &State,
    w: &mut Work,
    forcing: &dyn Forcing,
    step: usize,
    t: f64,
    s_cg: f64,
) -> AeroLoads {
    let (veh, nm) = (p.c.vehicle, p.nm);
    let nw = p.newmark;
    let (a0, a1, a2, a3, a4, a5, dt) = (nw.a0, nw.a1, nw.a2, nw.a3, nw.a4, nw.a5, nw.dt);
    let (q, qd, qdd, v, vd, vdd) = (&st.q, &st.qd, &st.qdd, &st.v, &st.vd, &st.vdd);
    let (perm, c_modal) = (&p.order.perm, &p.bridge.c_modal);
    let Work {
        phi,
        dphi,
        on_deck,
        road_r,
        road_rd,
        rq,
        rv,
        fq,
        upred,
        ..
    } = w;
    let convective = p.c.settings.convective;
    let v_x = p.deck_direction() * p.c.speed;
    fq.fill(0.0);
    forcing.bridge(step, t, fq);
    for k in 0..nm {
        upred[k] = a1 * q[k] + a4 * qd[k] + a5 * qdd[k];
        rq[k] = fq[perm[k]] + (a0 * q[k] + a2 * qd[k] + a3 * qdd[k]) + c_modal[k] * upred[k];
    }
    for &(i, j, cd, kd) in &p.bridge.coupling {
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
    for &(i, j, m, cv) in &p.vehicle.mc_entries {
        rv[i] += m * (a0 * v[j] + a2 * vd[j] + a3 * vdd[j])
            + cv * (a1 * v[j] + a4 * vd[j] + a5 * vdd[j]);
    }
    for (ci, ct) in veh.contacts.iter().enumerate() {
        let r = p.range[ci].clone();
        let row = &phi[ci * nm + r.start..ci * nm + r.end];
        if on_deck[ci] && ct.static_force != 0.0 {
            for (k, ph) in r.clone().zip(row) {
                rq[k] -= ct.static_force * ph;
            }
        }
        let Some(d) = ct.dof else { continue };
        let mut pred = a1 * v[d] + a4 * vd[d] + a5 * vdd[d];
        if on_deck[ci] {
            pred -= dot(row, &upred[r.clone()]);
        }
        // The deck's convective velocity V φ′ q under the contact, with the predictor of q.
        let conv = if convective && on_deck[ci] {
            let drow = &dphi[ci * nm + r.start..ci * nm + r.end];
            let (dq, dqd, dqdd) = (
                dot(drow, &q[r.clone()]),
                dot(drow, &qd[r.clone()]),
                dot(drow, &qdd[r.clone()]),
            );
            v_x * (dq + dt * dqd + 0.5 * dt * dt * dqdd)
        } else {
            0.0
        };
        let r_eff = match ct.direction {
            ContactDirection::Vertical => {
                ct.stiffness * road_r[ci] + ct.damping * (road_rd[ci] + conv)
            }
            ContactDirection::Lateral => ct.damping * conv,
        };
        // C_contact (a1 x + a4 ẋ + a5 ẍ) = c a (aᵀ …) and the road's k r + c ṙ along a = [−φ; e_w].
        let f = ct.damping * pred + r_eff;
        rv[d] += f;
        if on_deck[ci] {
            for (k, ph) in r.zip(row) {
                rq[k] -= f * ph;
            }
        }
    }
    aero
}

/// Woodbury elimination of the bridge block A = D + P W Pᵀ, per group of contacts that share modes
/// (contacts in different groups have G = 0 between them). Returns whether any contact is on the deck.
fn eliminate_bridge(p: &Plan, w: &mut Work, step: usize, t: f64) -> Result<bool, SolverError> {
    let (nm, nc, inv_d, range) = (p.nm, p.nc, &p.bridge.inv_d, &p.range);
    let Work {
        phi,
        dinv_phi,
        on_deck,
        rq,
        gmat,
        hg,
        col,
        g,
        par,
        hfac,
        group_active,
        ..
    } = w;
    for ci in 0..nc {
        if on_deck[ci] {
            for k in range[ci].clone() {
                dinv_phi[ci * nm + k] = phi[ci * nm + k] * inv_d[k];
            }
        }
    }
    let mut any_on_deck = false;
    for (gi, members) in p.groups.iter().enumerate() {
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
            hf[a * k + a] += 1.0 / p.vehicle.w[i];
        }
        // H = (W⁻¹ + G)⁻¹. With G H = I − W⁻¹H, the vehicle's share of the bridge flexibility is
        // W (G − G H G) W = H G W and the load it sees is W (g − G H g) = H g.
        if !cholesky(hf, k) {
            return Err(SolverError::NotPositiveDefinite {
                which: Factorisation::ContactGroup { group: gi },
                step,
                time_s: t,
            });
        }
        for &j in members {
            for (a, &i) in members.iter().enumerate() {
                col[a] = gmat[i * nc + j];
            }
            cholesky_solve(hf, k, &mut col[..k]);
            for (a, &i) in members.iter().enumerate() {
                hg[i * nc + j] = col[a];
            }
        }
        for (a, &i) in members.iter().enumerate() {
            col[a] = g[i];
        }
        cholesky_solve(hf, k, &mut col[..k]);
        for (a, &i) in members.iter().enumerate() {
            par[i] = col[a];
        }
    }
    Ok(any_on_deck)
}

/// The vehicle system, condensed on the wheel DOFs: v_new.
fn solve_vehicle(
    p: &Plan,
    w: &mut Work,
    any_on_deck: bool,
    step: usize,
    t: f64,
) -> Result<(), SolverError> {
    let (nv, nc, veh, vb) = (p.nv, p.nc, p.c.vehicle, &p.vehicle);
    if nv == 0 {
        return Ok(());
    }
    let (body, wheel, pos_w, s0) = (&vb.body, &vb.wheel, &vb.pos_w, &vb.s0);
    let (nb, nw) = (body.len(), wheel.len());
    let Work {
        rv,
        yb,
        xw,
        cw,
        par,
        hg,
        group_active,
        v_new,
        ..
    } = w;
    for (k, &d) in body.iter().enumerate() {
        yb[k] = rv[d];
    }
    if nb > 0 {
        cholesky_solve(&vb.a_fac, nb, yb);
    }
    for (k, &d) in wheel.iter().enumerate() {
        let mut r = rv[d];
        for a in 0..nb {
            r -= s0[body[a] * nv + d] * yb[a];
        }
        xw[k] = r;
    }
    if any_on_deck {
        cw.copy_from_slice(&vb.c0p);
        for (gi, members) in p.groups.iter().enumerate() {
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
                    cw[pos_w[di] * nw + pos_w[dj]] -= hg[ci * nc + cj] * vb.w[cj];
                }
            }
        }
        if !cholesky(cw, nw) {
            return Err(SolverError::NotPositiveDefinite {
                which: Factorisation::VehicleEffective,
                step,
                time_s: t,
            });
        }
        cholesky_solve(cw, nw, xw);
    } else {
        cholesky_solve(&vb.c0p_factor, nw, xw);
    }
    for (k, &d) in wheel.iter().enumerate() {
        v_new[d] = xw[k];
    }
    for (a, &d) in body.iter().enumerate() {
        let mut x = yb[a];
        for k in 0..nw {
            x -= vb.ainv_b[a * nw + k] * xw[k];
        }
        v_new[d] = x;
    }
    Ok(())
}

/// Modes: q = A⁻¹ (r_q + P W Eᵀ v), A⁻¹ by Woodbury with the group factors.
fn solve_modes(p: &Plan, w: &mut Work) {
    let (nm, veh, range, inv_d) = (p.nm, p.c.vehicle, &p.range, &p.bridge.inv_d);
    let Work {
        phi,
        dinv_phi,
        on_deck,
        rq,
        y,
        z,
        q_new,
        v_new,
        hfac,
        group_active,
        ..
    } = w;
    y.copy_from_slice(rq);
    for (ci, ct) in veh.contacts.iter().enumerate() {
        if let (Some(d), true) = (ct.dof, on_deck[ci]) {
            let f = p.vehicle.w[ci] * v_new[d];
            for k in range[ci].clone() {
                y[k] += f * phi[ci * nm + k];
            }
        }
    }
    for k in 0..nm {
        q_new[k] = y[k] * inv_d[k];
    }
    for (gi, members) in p.groups.iter().enumerate() {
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
}

/// Newmark update of velocities and accelerations.
fn newmark_update(p: &Plan, st: &mut State, w: &Work) {
    let nw = p.newmark;
    let (a0, a2, a3, dt, gamma) = (nw.a0, nw.a2, nw.a3, nw.dt, nw.gamma);
    for k in 0..p.nm {
        let acc = a0 * (w.q_new[k] - st.q[k]) - a2 * st.qd[k] - a3 * st.qdd[k];
        st.qd[k] += dt * ((1.0 - gamma) * st.qdd[k] + gamma * acc);
        st.qdd[k] = acc;
        st.q[k] = w.q_new[k];
    }
    for i in 0..p.nv {
        let acc = a0 * (w.v_new[i] - st.v[i]) - a2 * st.vd[i] - a3 * st.vdd[i];
        st.vd[i] += dt * ((1.0 - gamma) * st.vdd[i] + gamma * acc);
        st.vdd[i] = acc;
        st.v[i] = w.v_new[i];
    }
}

/// Contact forces of the current state (compression and leeward positive).
fn contact_forces(p: &Plan, st: &State, w: &mut Work) {
    let nm = p.nm;
    let (q, qd, v, vd) = (&st.q, &st.qd, &st.v, &st.vd);
    let convective = p.c.settings.convective;
    let v_x = p.deck_direction() * p.c.speed;
    for (ci, ct) in p.c.vehicle.contacts.iter().enumerate() {
        let r = p.range[ci].clone();
        let row = &w.phi[ci * nm + r.start..ci * nm + r.end];
        let (ud, mut udd) = (dot(row, &q[r.clone()]), dot(row, &qd[r.clone()]));
        if convective && w.on_deck[ci] {
            udd += v_x * dot(&w.dphi[ci * nm + r.start..ci * nm + r.end], &q[r]);
        }
        let (uw, uwd) = ct.dof.map_or((0.0, 0.0), |d| (v[d], vd[d]));
        w.force[ci] = match ct.direction {
            ContactDirection::Vertical => {
                ct.static_force
                    + ct.stiffness * (w.road_r[ci] + ud - uw)
                    + ct.damping * (w.road_rd[ci] + udd - uwd)
            }
            ContactDirection::Lateral => ct.stiffness * (uw - ud) + ct.damping * (uwd - udd),
        };
    }
}
