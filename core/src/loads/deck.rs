//! Wind loads on the deck (paper Eq. 4 and the linear quasi-steady model it cites; docs/physics.md §3),
//! lumped at the deck wind points and projected on the modes.
//!
//! Per unit length, with q = ½ρU², B the girder width (the coefficients' reference length **(choice)**),
//! φ = w_r/U and α_a the deck's rotation as an angle of attack:
//!
//! D = qB [C_D + 2C_D u_r/U + (C_D′ − C_L) φ + C_D′ α_a],
//! L = qB [C_L + 2C_L u_r/U + (C_L′ + C_D) φ + C_L′ α_a],
//! M = qB² [C_M + 2C_M u_r/U + C_M′ φ + C_M′ α_a],
//!
//! with the relative velocities u_r = u − ṗ and w_r = w − ḣ − m₁(B/2) α̇_a. The terms in u and w are the
//! buffeting forces, computed once per wind record for every step and independent of the vehicle; the
//! terms in ṗ, ḣ, α̇_a and α_a are the self-excited forces, which enter the equations of motion as modal
//! aerodynamic damping and stiffness matrices.
//!
//! Sign conventions: drag D along +y (the mean wind's normal direction, always north), lift L up,
//! moment M nose-up, i.e. raising the windward (south, −y) edge. The structural torsion α of the modal
//! shapes is about +x (raising the north edge), so α_a = −α and the structural moment is M_x = −M.
//! Coefficients are taken at the nominal angle of attack α_s = 0 **(choice)**.
//!
//! Skew (**choice**, `SkewRule`): the cosine rule uses the components normal to the deck — mean
//! U sin β and fluctuation u^y — while `full` uses the whole along-flow speed U and û. The bridge starts
//! from its static equilibrium under the mean wind (aeroelastic stiffness included) **(choice)**.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::coefficients::DeckCoefficients;
use crate::config::PointKind;
use crate::modal::ModalModel;
use crate::solver::dense::lu_solve;
use crate::wind::{Frame, WindField};

/// How skew wind loads the deck.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SkewRule {
    #[default]
    Cosine,
    Full,
}

/// Settings of the deck loads.
#[derive(Debug, Clone, PartialEq)]
pub struct DeckAero {
    pub air_density: f64,
    pub skew: SkewRule,
    /// m₁ of the relative vertical velocity at the aerodynamic centre.
    pub m1: f64,
    pub coefficients: DeckCoefficients,
    /// Width B of each girder of the modal model, m.
    pub girder_widths: Vec<f64>,
}

/// The deck's modal wind loads of one record.
#[derive(Debug, Clone, PartialEq)]
pub struct DeckWindLoads {
    pub n_modes: usize,
    /// Sample interval of `series`, s.
    pub dt: f64,
    /// Mean modal force.
    pub mean: Vec<f64>,
    /// Model indices of the modes whose buffeting series is projected (ascending); the others' series
    /// is not computed and [`DeckWindLoads::add_at`] leaves their forces untouched.
    pub modes: Vec<usize>,
    /// Mean + buffeting modal force per sample of the projected modes, layout [sample][i] for mode
    /// `modes[i]`.
    pub series: Vec<f32>,
    /// Modal aerodynamic damping and stiffness, row-major n_m × n_m.
    pub c_ae: Vec<f64>,
    pub k_ae: Vec<f64>,
    /// Static modal displacement under the mean wind.
    pub q_static: Vec<f64>,
}

impl DeckWindLoads {
    pub fn samples(&self) -> usize {
        self.series.len() / self.modes.len().max(1)
    }

    /// Whether the buffeting series of every mode in `modes` is projected.
    pub fn projects(&self, modes: &[usize]) -> bool {
        modes.iter().all(|n| self.modes.binary_search(n).is_ok())
    }

    /// Adds the modal force at time t (linear in time between samples) of every projected mode to
    /// `out` (indexed by model mode).
    #[inline]
    pub fn add_at(&self, t: f64, out: &mut [f64]) {
        let n = self.modes.len();
        let ns = self.samples();
        if ns == 0 {
            return;
        }
        let f = (t / self.dt).max(0.0);
        let i = (f.floor() as usize).min(ns - 1);
        let j = (i + 1).min(ns - 1);
        let w = (f - i as f64).clamp(0.0, 1.0);
        let (a, b) = (
            &self.series[i * n..(i + 1) * n],
            &self.series[j * n..(j + 1) * n],
        );
        for (i, &m) in self.modes.iter().enumerate() {
            out[m] += a[i] as f64 + w * (b[i] as f64 - a[i] as f64);
        }
    }
}

/// Computes the deck loads of a wind record in deck axes (u^x, u^y, w) at angle β, for `samples`
/// samples from t = 0, with the buffeting series of every mode.
pub fn deck_wind_loads(
    modal: &ModalModel,
    field: &WindField<f32>,
    beta_deg: f64,
    aero: &DeckAero,
    samples: usize,
) -> DeckWindLoads {
    let all: Vec<usize> = (0..modal.n_modes()).collect();
    deck_wind_loads_of(modal, field, beta_deg, aero, samples, &all)
}

/// Like [`deck_wind_loads`], with the buffeting series of the modes `modes` only (model indices,
/// ascending): those a crossing integrates (e.g. the modes acting on the girders of the lanes a case
/// angle is run on). Each projected value is bit for bit the one [`deck_wind_loads`] gives: a mode's
/// sum runs over the deck points in the same order whatever else is projected, and the samples are
/// split over the rayon pool's threads, which cannot change a value. The mean force, aeroelastic
/// matrices and static state always cover every mode.
pub fn deck_wind_loads_of(
    modal: &ModalModel,
    field: &WindField<f32>,
    beta_deg: f64,
    aero: &DeckAero,
    samples: usize,
    modes: &[usize],
) -> DeckWindLoads {
    assert!(
        modes.windows(2).all(|w| w[0] < w[1]) && modes.iter().all(|&n| n < modal.n_modes()),
        "projected modes must be ascending model indices"
    );
    assert_eq!(
        field.frame,
        Frame::Deck,
        "deck loads need a deck-frame record"
    );
    let nm = modal.n_modes();
    let (sb, cb) = libm::sincos(beta_deg.to_radians());
    let c = aero.coefficients.at(0.0);
    let rho = aero.air_density;
    let deck: Vec<usize> = (0..field.n_points)
        .filter(|&j| field.points[j].kind == PointKind::Deck)
        .collect();
    // Tributary lengths of the deck points.
    let xs: Vec<f64> = deck.iter().map(|&j| field.points[j].x_deck).collect();
    let trib: Vec<f64> = (0..xs.len())
        .map(|k| {
            let lo = if k == 0 {
                xs[0]
            } else {
                0.5 * (xs[k - 1] + xs[k])
            };
            let hi = if k + 1 == xs.len() {
                xs[k]
            } else {
                0.5 * (xs[k] + xs[k + 1])
            };
            hi - lo
        })
        .collect();
    let nd = deck.len();
    let mut mean = vec![0.0; nm];
    let mut au = vec![0.0; nm * nd];
    let mut aw = vec![0.0; nm * nd];
    let mut c_ae = vec![0.0; nm * nm];
    let mut k_ae = vec![0.0; nm * nm];
    let mut shape = vec![[0.0f64; 3]; nm];
    for (k, &j) in deck.iter().enumerate() {
        let p = &field.points[j];
        let u_n = match aero.skew {
            SkewRule::Cosine => p.mean_speed * sb,
            SkewRule::Full => p.mean_speed,
        };
        for (g, width) in aero
            .girder_widths
            .iter()
            .enumerate()
            .take(modal.girders.len())
        {
            let Some(at) = modal.locate(g, p.x_deck) else {
                continue;
            };
            for (n, sh) in shape.iter_mut().enumerate() {
                *sh = [
                    modal.shape(at, n, 0),
                    modal.shape(at, n, 1),
                    modal.shape(at, n, 2),
                ];
            }
            let bw = *width;
            let qb = 0.5 * rho * u_n * u_n * bw * trib[k];
            let over_u = if u_n > 0.0 { 1.0 / u_n } else { 0.0 };
            // Local (D, L, M_x) per unit of u, w; self-excited damping and stiffness (rows D, L, M_x;
            // columns ṗ, ḣ, α̇ and p, h, α of the structural axes).
            let fu = [
                2.0 * c.cd * qb * over_u,
                2.0 * c.cl * qb * over_u,
                -2.0 * c.cm * qb * bw * over_u,
            ];
            let fw = [
                (c.dcd - c.cl) * qb * over_u,
                (c.dcl + c.cd) * qb * over_u,
                -c.dcm * qb * bw * over_u,
            ];
            let f0 = [c.cd * qb, c.cl * qb, -c.cm * qb * bw];
            let r = aero.m1 * bw / 2.0;
            let cl = [
                [fu[0], fw[0], -fw[0] * r],
                [fu[1], fw[1], -fw[1] * r],
                [fu[2], fw[2], -fw[2] * r],
            ];
            let kl = [
                [0.0, 0.0, c.dcd * qb],
                [0.0, 0.0, c.dcl * qb],
                [0.0, 0.0, -c.dcm * qb * bw],
            ];
            for n in 0..nm {
                let s = shape[n];
                mean[n] += f0[0] * s[0] + f0[1] * s[1] + f0[2] * s[2];
                au[n * nd + k] += fu[0] * s[0] + fu[1] * s[1] + fu[2] * s[2];
                aw[n * nd + k] += fw[0] * s[0] + fw[1] * s[1] + fw[2] * s[2];
                for m in 0..nm {
                    let t = shape[m];
                    let (mut cc, mut kk) = (0.0, 0.0);
                    for a in 0..3 {
                        for b2 in 0..3 {
                            cc += s[a] * cl[a][b2] * t[b2];
                            kk += s[a] * kl[a][b2] * t[b2];
                        }
                    }
                    c_ae[n * nm + m] += cc;
                    k_ae[n * nm + m] += kk;
                }
            }
        }
    }
    let samples = samples.min(field.n_steps);
    // Buffeting rows of the projected modes, point-major (au_t[k][i] for mode modes[i]), so that one
    // sample's modal forces are accumulated across modes at once; each mode's sum runs over the deck
    // points in their order, exactly as a dot product per mode would.
    let np = modes.len();
    let mut au_t = vec![0.0; nd * np];
    let mut aw_t = vec![0.0; nd * np];
    for (i, &n) in modes.iter().enumerate() {
        for k in 0..nd {
            au_t[k * np + i] = au[n * nd + k];
            aw_t[k * np + i] = aw[n * nd + k];
        }
    }
    let mean_p: Vec<f64> = modes.iter().map(|&n| mean[n]).collect();
    let mut series = vec![0.0f32; samples * np];
    let chunk = 64;
    let fill = |t0: usize, rows: &mut [f32]| {
        let mut acc = vec![0.0f64; np];
        for (dt_i, row) in rows.chunks_mut(np.max(1)).enumerate() {
            let t = t0 + dt_i;
            acc.copy_from_slice(&mean_p);
            for (k, &j) in deck.iter().enumerate() {
                let (ux, uy, wz) = (
                    field.series(0, j)[t] as f64,
                    field.series(1, j)[t] as f64,
                    field.series(2, j)[t] as f64,
                );
                let u = match aero.skew {
                    SkewRule::Cosine => uy,
                    SkewRule::Full => ux * cb + uy * sb,
                };
                let (ru, rw) = (&au_t[k * np..(k + 1) * np], &aw_t[k * np..(k + 1) * np]);
                for ((f, a), b) in acc.iter_mut().zip(ru).zip(rw) {
                    *f += a * u + b * wz;
                }
            }
            for (o, f) in row.iter_mut().zip(&acc) {
                *o = *f as f32;
            }
        }
    };
    if np > 0 {
        // Samples are independent: the split over threads cannot change a value.
        series
            .par_chunks_mut(chunk * np)
            .enumerate()
            .for_each(|(c, rows)| fill(c * chunk, rows));
    }
    // Static equilibrium: (Ω² + K_ae) q = F_mean.
    let mut a = k_ae.clone();
    for n in 0..nm {
        a[n * nm + n] += modal.omega(n).powi(2);
    }
    let mut q_static = mean.clone();
    if !lu_solve(&mut a, nm, &mut q_static) {
        q_static.fill(0.0);
    }
    DeckWindLoads {
        n_modes: nm,
        dt: field.dt,
        modes: modes.to_vec(),
        mean,
        series,
        c_ae,
        k_ae,
        q_static,
    }
}
