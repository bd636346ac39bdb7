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
    pub dof: usize,
    pub modes: usize,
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

/// Runs one crossing. `history` receives the time histories when given.
pub fn simulate(
    c: &Crossing,
    forcing: &dyn Forcing,
    mut history: Option<&mut History>,
) -> JobResult {
    let b = c.bridge;
    let veh = c.vehicle;
    let s = c.settings;
    let (nm, nv, nc) = (b.n_modes(), veh.n_dof, veh.contacts.len());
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

    // Bridge: unit modal mass, modal damping and stiffness.
    let omega: Vec<f64> = (0..nm).map(|n| b.omega(n)).collect();
    let c_modal: Vec<f64> = (0..nm)
        .map(|n| 2.0 * b.modes[n].damping * omega[n])
        .collect();
    let d_eff: Vec<f64> = (0..nm)
        .map(|n| omega[n] * omega[n] + a1 * c_modal[n] + a0)
        .collect();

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

    // State and workspace (allocated once).
    let (mut q, mut qd, mut qdd) = (vec![0.0; nm], vec![0.0; nm], vec![0.0; nm]);
    let (mut v, mut vd, mut vdd) = (vec![0.0; nv], vec![0.0; nv], vec![0.0; nv]);
    let mut phi = vec![0.0; nc * nm];
    let mut dinv_phi = vec![0.0; nc * nm];
    let mut on_deck = vec![false; nc];
    let mut road_r = vec![0.0; nc];
    let mut road_rd = vec![0.0; nc];
    let (mut rq, mut rv) = (vec![0.0; nm], vec![0.0; nv]);
    let mut fq = vec![0.0; nm];
    let mut gmat = vec![0.0; nc * nc];
    let mut hfac = vec![0.0; nc * nc];
    let mut qmat = vec![0.0; nc * nc];
    let mut hg = vec![0.0; nc * nc];
    let mut col = vec![0.0; nc];
    let mut g = vec![0.0; nc];
    let mut par = vec![0.0; nc];
    let mut smat = vec![0.0; nv * nv];
    let mut y = vec![0.0; nm];
    let mut z = vec![0.0; nc];
    let (mut q_new, mut v_new) = (vec![0.0; nm], vec![0.0; nv]);
    let mut force = vec![0.0; nc];
    let mut probe_rows = vec![0.0; c.probes.len() * 2 * nm];
    let lane_at = |sv: f64| b.locate(c.girder, deck_x(sv));
    for (p, &sp) in c.probes.iter().enumerate() {
        if let Some(at) = lane_at(sp) {
            b.vertical_row(
                at,
                c.lane_offset,
                &mut probe_rows[p * 2 * nm..p * 2 * nm + nm],
            );
            b.lateral_row(at, &mut probe_rows[p * 2 * nm + nm..(p + 1) * 2 * nm]);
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

    // Geometry and road of step n: fills phi, on_deck, road_r, road_rd.
    let locate =
        |t: f64, phi: &mut [f64], on_deck: &mut [bool], road_r: &mut [f64], road_rd: &mut [f64]| {
            let s_cg = c.start_s + c.speed * t;
            for (ci, ct) in veh.contacts.iter().enumerate() {
                let sc = s_cg + ct.x_offset;
                let row = &mut phi[ci * nm..(ci + 1) * nm];
                match lane_at(sc) {
                    Some(at) => {
                        on_deck[ci] = true;
                        match ct.direction {
                            ContactDirection::Vertical => {
                                b.vertical_row(at, c.lane_offset + ct.y_offset, row)
                            }
                            ContactDirection::Lateral => b.lateral_row(at, row),
                        }
                    }
                    None => {
                        on_deck[ci] = false;
                        row.fill(0.0);
                    }
                }
                if ct.direction == ContactDirection::Vertical {
                    let (r, slope) = c.road.at(ct.track, sc);
                    road_r[ci] = r;
                    road_rd[ci] = slope * c.speed;
                } else {
                    road_r[ci] = 0.0;
                    road_rd[ci] = 0.0;
                }
            }
            s_cg
        };

    // Initial state: the vehicle in static equilibrium on the road at t = 0, the bridge at rest.
    let s_cg0 = locate(0.0, &mut phi, &mut on_deck, &mut road_r, &mut road_rd);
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
    fq.fill(0.0);
    forcing.bridge(0, 0.0, &mut fq);
    for n in 0..nm {
        let mut f = fq[n];
        for (ci, ct) in veh.contacts.iter().enumerate() {
            f -= ct.static_force * phi[ci * nm + n];
        }
        qdd[n] = f;
    }

    let mut record = |step: usize,
                      t: f64,
                      s_cg: f64,
                      q: &[f64],
                      qd: &[f64],
                      v: &[f64],
                      vd: &[f64],
                      phi: &[f64],
                      road_r: &[f64],
                      road_rd: &[f64],
                      force: &mut [f64],
                      history: Option<&mut History>| {
        let _ = step;
        for (ci, ct) in veh.contacts.iter().enumerate() {
            let row = &phi[ci * nm..(ci + 1) * nm];
            let (ud, udd) = row
                .iter()
                .zip(q)
                .zip(qd)
                .fold((0.0, 0.0), |(a, b2), ((p, x), xd)| (a + p * x, b2 + p * xd));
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
            let aero = forcing.vehicle(step, t, s_cg);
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
                let rz = &probe_rows[p * 2 * nm..p * 2 * nm + nm];
                let ry = &probe_rows[p * 2 * nm + nm..(p + 1) * 2 * nm];
                h.values.push(rz.iter().zip(q).map(|(a, b2)| a * b2).sum());
                h.values.push(ry.iter().zip(q).map(|(a, b2)| a * b2).sum());
            }
        }
    };
    record(
        0,
        0.0,
        s_cg0,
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
        let s_cg = locate(t, &mut phi, &mut on_deck, &mut road_r, &mut road_rd);
        // Right-hand side.
        fq.fill(0.0);
        forcing.bridge(step, t, &mut fq);
        for n in 0..nm {
            rq[n] = fq[n]
                + (a0 * q[n] + a2 * qd[n] + a3 * qdd[n])
                + c_modal[n] * (a1 * q[n] + a4 * qd[n] + a5 * qdd[n]);
        }
        rv.fill(0.0);
        if let Some(ad) = veh.aero {
            let l = forcing.vehicle(step, t, s_cg);
            rv[ad.sway] += l.side;
            rv[ad.heave] += l.lift;
            rv[ad.roll] -= l.roll;
            rv[ad.pitch] -= l.pitch;
            rv[ad.yaw] += l.yaw;
        }
        for i in 0..nv {
            let mut acc = 0.0;
            for j in 0..nv {
                let (m, cv) = (veh.mass[i * nv + j], veh.damping[i * nv + j]);
                acc += m * (a0 * v[j] + a2 * vd[j] + a3 * vdd[j])
                    + cv * (a1 * v[j] + a4 * vd[j] + a5 * vdd[j]);
            }
            rv[i] += acc;
        }
        for (ci, ct) in veh.contacts.iter().enumerate() {
            let row = &phi[ci * nm..(ci + 1) * nm];
            for n in 0..nm {
                rq[n] -= ct.static_force * row[n];
            }
            let Some(d) = ct.dof else { continue };
            let mut pred = a1 * v[d] + a4 * vd[d] + a5 * vdd[d];
            if on_deck[ci] {
                for n in 0..nm {
                    pred -= row[n] * (a1 * q[n] + a4 * qd[n] + a5 * qdd[n]);
                }
            }
            let r_eff = match ct.direction {
                ContactDirection::Vertical => ct.stiffness * road_r[ci] + ct.damping * road_rd[ci],
                ContactDirection::Lateral => 0.0,
            };
            // C_contact (a1 x + a4 ẋ + a5 ẍ) = c a (aᵀ …) and the road's k r + c ṙ along a = [−φ; e_w].
            let f = ct.damping * pred + r_eff;
            rv[d] += f;
            if on_deck[ci] {
                for n in 0..nm {
                    rq[n] -= f * row[n];
                }
            }
        }
        // Woodbury elimination of the bridge block A = D + P W Pᵀ.
        for ci in 0..nc {
            for n in 0..nm {
                dinv_phi[ci * nm + n] = phi[ci * nm + n] / d_eff[n];
            }
        }
        for i in 0..nc {
            g[i] = dinv_phi[i * nm..(i + 1) * nm]
                .iter()
                .zip(&rq)
                .map(|(a, b2)| a * b2)
                .sum();
            for j in 0..=i {
                let gij: f64 = if on_deck[i] && on_deck[j] {
                    phi[i * nm..(i + 1) * nm]
                        .iter()
                        .zip(&dinv_phi[j * nm..(j + 1) * nm])
                        .map(|(a, b2)| a * b2)
                        .sum()
                } else {
                    0.0
                };
                gmat[i * nc + j] = gij;
                gmat[j * nc + i] = gij;
            }
        }
        // H = (W⁻¹ + G)⁻¹ over the contacts with a DOF (others have w = 0 and no coupling).
        for i in 0..nc {
            for j in 0..nc {
                let active = w[i] > 0.0 && w[j] > 0.0;
                hfac[i * nc + j] = if active { gmat[i * nc + j] } else { 0.0 };
            }
            hfac[i * nc + i] += if w[i] > 0.0 { 1.0 / w[i] } else { 1.0 };
        }
        let ok = cholesky(&mut hfac, nc);
        debug_assert!(ok, "contact matrix is positive definite");
        // HG (columns of G through H), Q = G − G H G, P̃ᵀA⁻¹r = g − G H g.
        for j in 0..nc {
            for i in 0..nc {
                col[i] = if w[i] > 0.0 { gmat[i * nc + j] } else { 0.0 };
            }
            cholesky_solve(&hfac, nc, &mut col);
            for i in 0..nc {
                hg[i * nc + j] = col[i];
            }
        }
        for i in 0..nc {
            for j in 0..nc {
                let mut acc = 0.0;
                for k in 0..nc {
                    if w[k] > 0.0 {
                        acc += gmat[i * nc + k] * hg[k * nc + j];
                    }
                }
                qmat[i * nc + j] = gmat[i * nc + j] - acc;
            }
        }
        for i in 0..nc {
            col[i] = if w[i] > 0.0 { g[i] } else { 0.0 };
        }
        cholesky_solve(&hfac, nc, &mut col);
        for i in 0..nc {
            let mut acc = 0.0;
            for k in 0..nc {
                if w[k] > 0.0 {
                    acc += gmat[i * nc + k] * col[k];
                }
            }
            par[i] = g[i] - acc;
        }
        // Vehicle system.
        if nv > 0 {
            smat.copy_from_slice(&s0);
            v_new.copy_from_slice(&rv);
            for (ci, ct) in veh.contacts.iter().enumerate() {
                let Some(di) = ct.dof else { continue };
                v_new[di] += w[ci] * par[ci];
                for (cj, ctj) in veh.contacts.iter().enumerate() {
                    let Some(dj) = ctj.dof else { continue };
                    smat[di * nv + dj] -= w[ci] * w[cj] * qmat[ci * nc + cj];
                }
            }
            let ok = cholesky(&mut smat, nv);
            debug_assert!(ok, "vehicle effective matrix is positive definite");
            cholesky_solve(&smat, nv, &mut v_new);
        }
        // Modes: q = A⁻¹ (r_q + P W Eᵀ v).
        y.copy_from_slice(&rq);
        for (ci, ct) in veh.contacts.iter().enumerate() {
            if let (Some(d), true) = (ct.dof, on_deck[ci]) {
                let f = w[ci] * v_new[d];
                for n in 0..nm {
                    y[n] += f * phi[ci * nm + n];
                }
            }
        }
        for ci in 0..nc {
            z[ci] = if w[ci] > 0.0 {
                dinv_phi[ci * nm..(ci + 1) * nm]
                    .iter()
                    .zip(&y)
                    .map(|(a, b2)| a * b2)
                    .sum()
            } else {
                0.0
            };
        }
        cholesky_solve(&hfac, nc, &mut z);
        for n in 0..nm {
            let mut corr = 0.0;
            for ci in 0..nc {
                if w[ci] > 0.0 {
                    corr += dinv_phi[ci * nm + n] * z[ci];
                }
            }
            q_new[n] = y[n] / d_eff[n] - corr;
        }
        // Newmark update.
        for n in 0..nm {
            let acc = a0 * (q_new[n] - q[n]) - a2 * qd[n] - a3 * qdd[n];
            qd[n] += dt * ((1.0 - gamma) * qdd[n] + gamma * acc);
            qdd[n] = acc;
            q[n] = q_new[n];
        }
        for i in 0..nv {
            let acc = a0 * (v_new[i] - v[i]) - a2 * vd[i] - a3 * vdd[i];
            vd[i] += dt * ((1.0 - gamma) * vdd[i] + gamma * acc);
            vdd[i] = acc;
            v[i] = v_new[i];
        }
        record(
            step,
            t,
            s_cg,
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
        modes: nm,
    }
}
