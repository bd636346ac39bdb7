//! Veers' method for a skewed turbulent wind field (paper §2 step 1, §3.2; docs/physics.md §1).
//!
//! Per component (û, v̂, ŵ; mutually independent **(choice)**) and frequency f_k = kΔf, the cross-spectral
//! matrix on the generation plane is S_jm = Coh_jm √(G_j G_m) with G the Kaimal PSD (Eq. 6) and the
//! Davenport coherence Coh_jm = exp(−f √((C_x Δx̂)² + (C_z Δz)²) / Ū_jm), Ū_jm = (U_j + U_m)/2 (the
//! pair-mean speed) **(choice)**. Writing S = D^½ Coh D^½, D = diag(G), its Cholesky factor is
//! H = D^½ L with L the Cholesky factor of Coh, and
//!
//! u_j(t) = Σ_k √(2 G_j(f_k) Δf) Re[ e^{−i2π f_k τ_j} Σ_{m≤j} L_jm(f_k) e^{iθ_mk} e^{i2π f_k t} ],
//!
//! θ_mk independent uniform phases and τ_j the frozen-turbulence delay from the GP to the point
//! (see [`super::skew`]). The record is periodic with period 1/Δf, so the delay is an exact phase shift.
//!
//! **Band limit and interpolation (choices; convergence study in `docs/inputs.md`).** Only harmonics
//! Δf ≤ f_k ≤ f_max are synthesised. L depends on f only through the coherence, which is smooth in f,
//! so L is computed at log-spaced anchor frequencies (`anchors_per_decade`) and interpolated linearly
//! between them; each interpolated row is renormalised to unit length, so the auto-spectra — and
//! therefore every point's variance and PSD — are exact and only the coherence carries the (second-order)
//! interpolation error. Everything that depends on (geometry, β, U_b) and not on the record is built once
//! in [`WindModel::build`] and shared by all records of that (wind group, gust level).

use std::sync::Arc;

use rayon::prelude::*;
use rustfft::num_complex::Complex64;
use rustfft::Fft;

use super::field::{Frame, Sample, WindField, WindFieldPoint};
use super::gust::max_moving_average;
use super::skew::SkewGeometry;
use crate::config::{Bridge, Kernels, PointKind, Variance, WindSettings};
use crate::error::InputError;
use crate::fft::{plan_inverse, synthesize_pair};
use crate::seeds::{rng_key, stream_from_key, unit_phasor};

/// A generated point of the model, in the generation geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelPoint {
    pub kind: PointKind,
    pub x_deck: f64,
    /// Across-flow coordinate of the point's projection on the GP, m.
    pub x_gp: f64,
    /// Along-wind distance from the GP to the point, m.
    pub along_m: f64,
    pub z: f64,
    pub mean_speed: f64,
    /// Nominal σ = I U per component.
    pub sigma: [f64; 3],
    /// Frozen-turbulence delay s/U, s.
    pub delay_s: f64,
}

/// The record-independent part of Veers' method for one (wind angle, U_b).
pub struct WindModel {
    pub settings: WindSettings,
    pub kernels: Kernels,
    /// The angle the field is generated for.
    pub beta_deg: f64,
    pub u_b: f64,
    pub deck_length: f64,
    pub geometry: SkewGeometry,
    pub points: Vec<ModelPoint>,
    /// Samples per period, 1/(Δf Δt).
    pub n_t: usize,
    /// Harmonics 1..=k_max are synthesised.
    pub k_max: usize,
    anchors: Vec<f64>,
    /// Per component: for each anchor interval, the packed lower factor at its start (A) then the
    /// difference to the next anchor (D).
    factors: [Vec<f64>; 3],
    /// Per component, interval and row: (‖a‖², 2 a·d, ‖d‖²) for the row renormalisation.
    row_norms: [Vec<[f64; 3]>; 3],
    /// Per component, interval and row: the first column whose factor exceeds [`TRUNCATION`] at either
    /// end of the interval; columns before it are skipped.
    row_starts: [Vec<u32>; 3],
    /// √(2 G Δf) (scaled for `variance = "nominal"`), layout [c][k−1][j].
    amp: Vec<f64>,
    /// Target variance of the synthesised band per [c][j].
    band_variance: Vec<f64>,
    /// Scale applied to G for `variance = "nominal"` per [c][j] (1 for discrete).
    psd_scale: Vec<f64>,
    /// e^{−i2π f_k τ_j}, layout [k−1][j].
    delay: Vec<Complex64>,
    fft: Arc<dyn Fft<f64>>,
}

/// Entries of the coherence Cholesky factor below this (rows have unit norm) are dropped. At high
/// frequencies the coherence of distant points vanishes and the factor becomes nearly banded, which this
/// exploits; the dropped part changes a coherence by less than about √N · 1e-7 **(choice)**.
pub const TRUNCATION: f64 = 1e-7;

fn packed_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// In-place Cholesky factorisation of a packed (row-major lower) symmetric matrix.
fn cholesky_packed(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let rj = j * (j + 1) / 2;
        for k in 0..=j {
            let rk = k * (k + 1) / 2;
            let mut s = a[rj + k];
            for m in 0..k {
                s -= a[rj + m] * a[rk + m];
            }
            if k == j {
                if s.is_nan() || s <= 0.0 {
                    return false;
                }
                a[rj + j] = s.sqrt();
            } else {
                a[rj + k] = s / a[rk + k];
            }
        }
    }
    true
}

/// Σ_m (a_m + w d_m)(xr_m, xi_m) with four fixed accumulator lanes (SIMD-friendly, same order always).
#[inline]
fn interp_row_dot(a: &[f64], d: &[f64], w: f64, xr: &[f64], xi: &[f64]) -> (f64, f64) {
    let n = a.len();
    let (mut re, mut im) = ([0.0f64; 4], [0.0f64; 4]);
    let split = n - n % 4;
    for (((ac, dc), rc), ic) in a[..split]
        .chunks_exact(4)
        .zip(d[..split].chunks_exact(4))
        .zip(xr[..split].chunks_exact(4))
        .zip(xi[..split].chunks_exact(4))
    {
        for l in 0..4 {
            let h = ac[l] + w * dc[l];
            re[l] += h * rc[l];
            im[l] += h * ic[l];
        }
    }
    let (mut tr, mut ti) = (0.0, 0.0);
    for m in split..n {
        let h = a[m] + w * d[m];
        tr += h * xr[m];
        ti += h * xi[m];
    }
    (
        (re[0] + re[1]) + (re[2] + re[3]) + tr,
        (im[0] + im[1]) + (im[2] + im[3]) + ti,
    )
}

impl WindModel {
    /// Builds the model for wind angle `beta_deg` and reference mean speed `u_b` (m/s at the lowest deck
    /// point).
    pub fn build(
        settings: &WindSettings,
        kernels: Kernels,
        bridge: &Bridge,
        beta_deg: f64,
        u_b: f64,
    ) -> Result<Self, InputError> {
        if !(10.0..=170.0).contains(&beta_deg) {
            return Err(InputError::OutOfRange {
                what: "wind angle β (degrees)",
                value: beta_deg.to_string(),
                allowed: "10 to 170 (near 0° and 180° the generation plane degenerates)".into(),
            });
        }
        if !(u_b > 0.0 && u_b < 200.0) {
            return Err(InputError::OutOfRange {
                what: "mean speed U_b (m/s)",
                value: u_b.to_string(),
                allowed: "0 to 200".into(),
            });
        }
        let s = settings;
        let n_t = (1.0 / (s.df_hz * s.dt_s)).round() as usize;
        let k_max = (s.f_max_hz / s.df_hz + 1e-9).floor() as usize;
        let geometry = SkewGeometry::new(beta_deg, bridge.length);
        let points: Vec<ModelPoint> = bridge
            .wind_points
            .iter()
            .map(|p| {
                let (x_gp, along_m) = geometry.project(p.x);
                let mean_speed = s.mean_speed(p.z, u_b);
                let sigma = [0, 1, 2].map(|c| s.intensity(p.z, c) * mean_speed);
                ModelPoint {
                    kind: p.kind,
                    x_deck: p.x,
                    x_gp,
                    along_m,
                    z: p.z,
                    mean_speed,
                    sigma,
                    delay_s: along_m / mean_speed,
                }
            })
            .collect();
        let n = points.len();
        let np = packed_len(n);

        // Anchor frequencies: log-spaced from Δf, the last exactly at f_kmax.
        let f_top = k_max as f64 * s.df_hz;
        let mut anchors = vec![s.df_hz];
        let ratio = libm::pow(10.0, 1.0 / s.anchors_per_decade as f64);
        while *anchors.last().unwrap_or(&f_top) * ratio < f_top * (1.0 - 1e-9) {
            let next = anchors[anchors.len() - 1] * ratio;
            anchors.push(next);
        }
        anchors.push(f_top);
        let n_int = anchors.len() - 1;

        let mut factors: [Vec<f64>; 3] = Default::default();
        let mut row_norms: [Vec<[f64; 3]>; 3] = Default::default();
        let mut row_starts: [Vec<u32>; 3] = Default::default();
        for c in 0..3 {
            // r_jm = √((C_x Δx̂)² + (C_z Δz)²) / Ū_jm, so that Coh = exp(−f r).
            let mut r = vec![0.0; np];
            for j in 0..n {
                for m in 0..=j {
                    let (pj, pm) = (&points[j], &points[m]);
                    let dx = s.coherence_cx[c] * (pj.x_gp - pm.x_gp);
                    let dz = s.coherence_cz[c] * (pj.z - pm.z);
                    r[j * (j + 1) / 2 + m] =
                        (dx * dx + dz * dz).sqrt() / (0.5 * (pj.mean_speed + pm.mean_speed));
                }
            }
            let mut at_anchor: Vec<Vec<f64>> = Vec::with_capacity(anchors.len());
            for &f in &anchors {
                let mut l: Vec<f64> = r.iter().map(|&rj| libm::exp(-f * rj)).collect();
                if !cholesky_packed(&mut l, n) {
                    return Err(InputError::Model(format!(
                        "coherence matrix of component {} is not positive definite at {f} Hz \
                         (two wind points coincide on the generation plane?)",
                        super::COMPONENTS[c]
                    )));
                }
                at_anchor.push(l);
            }
            let mut fac = Vec::with_capacity(2 * np * n_int);
            let mut norms = Vec::with_capacity(n * n_int);
            let mut starts = Vec::with_capacity(n * n_int);
            for a in 0..n_int {
                let (la, lb) = (&at_anchor[a], &at_anchor[a + 1]);
                let d: Vec<f64> = la.iter().zip(lb).map(|(x, y)| y - x).collect();
                for j in 0..n {
                    let r0 = j * (j + 1) / 2;
                    let start = (0..=j)
                        .find(|&m| la[r0 + m].abs().max(lb[r0 + m].abs()) > TRUNCATION)
                        .unwrap_or(j);
                    let row = r0 + start..r0 + j + 1;
                    let (ar, dr) = (&la[row.clone()], &d[row]);
                    let dot =
                        |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>();
                    norms.push([dot(ar, ar), 2.0 * dot(ar, dr), dot(dr, dr)]);
                    starts.push(start as u32);
                }
                fac.extend_from_slice(la);
                fac.extend_from_slice(&d);
            }
            factors[c] = fac;
            row_norms[c] = norms;
            row_starts[c] = starts;
        }

        // Amplitudes and band variances. The Kaimal PSD of each (component, frequency, point) is
        // evaluated once (it enters both the band variance and the amplitude; its `pow` is most of the
        // build), and once for points that share their σ and mean speed (the approach platforms at
        // one height): the same inputs give the same bits, so this is the plain evaluation, faster.
        let mut amp = vec![0.0; 3 * k_max * n];
        let mut psd_scale = vec![1.0; 3 * n];
        let mut band_variance = vec![0.0; 3 * n];
        for c in 0..3 {
            let key = |p: &ModelPoint| (p.sigma[c].to_bits(), p.mean_speed.to_bits());
            let same_as: Vec<Option<usize>> = (0..n)
                .map(|j| (0..j).find(|&m| key(&points[m]) == key(&points[j])))
                .collect();
            // Σ_k G(f_k) Δf per point, each in ascending k from −0.0 as an iterator's sum.
            let mut sum = vec![-0.0; n];
            for k in 1..=k_max {
                let f = k as f64 * s.df_hz;
                let row = &mut amp[(c * k_max + k - 1) * n..(c * k_max + k) * n];
                for (j, p) in points.iter().enumerate() {
                    row[j] = match same_as[j] {
                        Some(m) => row[m],
                        None => s.kaimal_psd(c, f, p.sigma[c], p.mean_speed),
                    };
                    sum[j] += row[j] * s.df_hz;
                }
            }
            for (j, p) in points.iter().enumerate() {
                let nominal = p.sigma[c] * p.sigma[c];
                if s.variance == Variance::Nominal && sum[j] > 0.0 {
                    psd_scale[c * n + j] = nominal / sum[j];
                }
                band_variance[c * n + j] = sum[j] * psd_scale[c * n + j];
            }
            for k in 1..=k_max {
                let row = &mut amp[(c * k_max + k - 1) * n..(c * k_max + k) * n];
                for (j, a) in row.iter_mut().enumerate() {
                    let g = *a * psd_scale[c * n + j];
                    *a = (2.0 * g * s.df_hz).sqrt();
                }
            }
        }
        let mut delay = vec![Complex64::new(1.0, 0.0); k_max * n];
        for k in 1..=k_max {
            let f = k as f64 * s.df_hz;
            for (j, p) in points.iter().enumerate() {
                if p.delay_s != 0.0 {
                    let (sn, cs) = libm::sincos(-2.0 * std::f64::consts::PI * f * p.delay_s);
                    delay[(k - 1) * n + j] = Complex64::new(cs, sn);
                }
            }
        }
        Ok(WindModel {
            settings: s.clone(),
            kernels,
            beta_deg,
            u_b,
            deck_length: bridge.length,
            geometry,
            points,
            n_t,
            k_max,
            anchors,
            factors,
            row_norms,
            row_starts,
            amp,
            band_variance,
            psd_scale,
            delay,
            fft: plan_inverse(kernels, n_t),
        })
    }

    /// Number of generated points.
    pub fn n_points(&self) -> usize {
        self.points.len()
    }

    /// Target variance of component c at point j over the synthesised band (what a record's variance
    /// converges to; equals σ² for `variance = "nominal"`).
    pub fn band_variance(&self, c: usize, j: usize) -> f64 {
        self.band_variance[c * self.points.len() + j]
    }

    /// Target one-sided PSD of component c at point j, including the nominal-variance scale.
    pub fn target_psd(&self, c: usize, j: usize, f: f64) -> f64 {
        let p = &self.points[j];
        self.settings.kaimal_psd(c, f, p.sigma[c], p.mean_speed)
            * self.psd_scale[c * self.points.len() + j]
    }

    /// Target coherence of component c between points j and m at frequency f (exact Davenport form).
    pub fn target_coherence(&self, c: usize, j: usize, m: usize, f: f64) -> f64 {
        let s = &self.settings;
        let (pj, pm) = (&self.points[j], &self.points[m]);
        let dx = s.coherence_cx[c] * (pj.x_gp - pm.x_gp);
        let dz = s.coherence_cz[c] * (pj.z - pm.z);
        libm::exp(-f * (dx * dx + dz * dz).sqrt() / (0.5 * (pj.mean_speed + pm.mean_speed)))
    }

    /// Bytes held by the model.
    pub fn memory_bytes(&self) -> usize {
        let f: usize = self.factors.iter().map(|v| v.len() * 8).sum();
        let r: usize = self.row_norms.iter().map(|v| v.len() * 24).sum();
        f + r + self.amp.len() * 8 + self.delay.len() * 16
    }

    /// Harmonic coefficients of every (component, frequency, point) of one record, layout [c][k−1][j].
    fn coefficients(&self, record_seed: u64) -> Vec<Complex64> {
        let n = self.points.len();
        let key = rng_key(record_seed);
        let mut coefs = vec![Complex64::default(); 3 * self.k_max * n];
        let np = packed_len(n);
        coefs.par_chunks_mut(n).enumerate().for_each_init(
            || (vec![0.0; n], vec![0.0; n]),
            |(xr, xi), (idx, out)| {
                let c = idx / self.k_max;
                let k = idx % self.k_max + 1;
                let mut rng = stream_from_key(&key, ((c as u64) << 40) | k as u64);
                for m in 0..n {
                    let (re, im) = unit_phasor(&mut rng);
                    xr[m] = re;
                    xi[m] = im;
                }
                let f = k as f64 * self.settings.df_hz;
                let a = self
                    .anchors
                    .partition_point(|&fa| fa <= f)
                    .clamp(1, self.anchors.len() - 1)
                    - 1;
                let w = (f - self.anchors[a]) / (self.anchors[a + 1] - self.anchors[a]);
                let base = 2 * np * a;
                let (fa, fd) = (
                    &self.factors[c][base..base + np],
                    &self.factors[c][base + np..base + 2 * np],
                );
                let norms = &self.row_norms[c][a * n..(a + 1) * n];
                let starts = &self.row_starts[c][a * n..(a + 1) * n];
                let amp = &self.amp[(c * self.k_max + k - 1) * n..(c * self.k_max + k) * n];
                let delay = &self.delay[(k - 1) * n..k * n];
                for j in 0..n {
                    let m0 = starts[j] as usize;
                    let row = j * (j + 1) / 2 + m0..j * (j + 1) / 2 + j + 1;
                    let (sr, si) =
                        interp_row_dot(&fa[row.clone()], &fd[row], w, &xr[m0..=j], &xi[m0..=j]);
                    let [na, ad, dd] = norms[j];
                    let scale = amp[j] / (na + w * (ad + w * dd)).sqrt();
                    out[j] = Complex64::new(sr * scale, si * scale) * delay[j];
                }
            },
        );
        coefs
    }

    /// Synthesises one record.
    ///
    /// `mirrored` presents the record x-mirrored (paper §3.5: the record of β serves 180° − β): point
    /// order reversed, x → L − x, and v̂ (GP frame) or u^x (deck frame) negated. `n_keep` samples from
    /// t = 0 are kept (the whole period if `None`). The measured U_3s uses the GP along-flow speed
    /// U_j + û_j at the deck points over the settings' gust window.
    pub fn synthesize<T: Sample>(
        &self,
        record_seed: u64,
        frame: Frame,
        mirrored: bool,
        n_keep: Option<usize>,
    ) -> WindField<T> {
        let n = self.points.len();
        let n_t = self.n_t;
        let n_keep = n_keep.unwrap_or(n_t).clamp(1, n_t);
        let coefs = self.coefficients(record_seed);
        let k_max = self.k_max;
        let coef = |c: usize, j: usize, i: usize| coefs[(c * k_max + i) * n + j];
        let s = &self.settings;
        let n_avg = ((s.gust_averaging_s / s.dt_s).round() as usize).max(1);
        let n_win = ((s.gust_window_s / s.dt_s).round() as usize).clamp(n_avg, n_t);

        let mut data = vec![T::from_f64(0.0); 3 * n * n_keep];
        let (du, rest) = data.split_at_mut(n * n_keep);
        let (dv, dw) = rest.split_at_mut(n * n_keep);
        let mut rows: [Vec<&mut [T]>; 3] = [
            du.chunks_mut(n_keep).collect(),
            dv.chunks_mut(n_keep).collect(),
            dw.chunks_mut(n_keep).collect(),
        ];
        if mirrored {
            rows.iter_mut().for_each(|r| r.reverse());
        }
        let [ru, rv, rw] = rows;
        let fft = self.fft.as_ref();
        let geom = self.geometry;
        let sign_v = if mirrored { -1.0 } else { 1.0 };
        let gusts: Vec<f64> = (0..n.div_ceil(2))
            .into_par_iter()
            .zip(
                ru.into_par_iter()
                    .chunks(2)
                    .zip(rv.into_par_iter().chunks(2))
                    .zip(rw.into_par_iter().chunks(2)),
            )
            .map_init(
                || {
                    (
                        vec![Complex64::default(); n_t],
                        vec![Complex64::default(); fft.get_inplace_scratch_len()],
                    )
                },
                |(buf, scratch), (pair, ((mut ou, mut ov), mut ow))| {
                    let j0 = 2 * pair;
                    let nodes: Vec<usize> = (j0..(j0 + 2).min(n)).collect();
                    let mut gust = f64::INFINITY;
                    // Vertical component of both nodes in one transform.
                    let j1 = nodes.get(1).copied();
                    synthesize_pair(
                        fft,
                        k_max,
                        1,
                        |i| coef(2, j0, i),
                        |i| j1.map_or(Complex64::default(), |j| coef(2, j, i)),
                        buf,
                        scratch,
                    );
                    for (slot, _) in nodes.iter().enumerate() {
                        let row = &mut ow[slot];
                        for (t, o) in row.iter_mut().enumerate() {
                            *o = T::from_f64(if slot == 0 { buf[t].re } else { buf[t].im });
                        }
                    }
                    for (slot, &j) in nodes.iter().enumerate() {
                        synthesize_pair(
                            fft,
                            k_max,
                            1,
                            |i| coef(0, j, i),
                            |i| coef(1, j, i),
                            buf,
                            scratch,
                        );
                        if self.points[j].kind == PointKind::Deck && n_win >= n_avg {
                            let u = self.points[j].mean_speed;
                            gust = gust.min(
                                u + max_moving_average(buf[..n_win].iter().map(|z| z.re), n_avg),
                            );
                        }
                        let (ou, ov) = (&mut ou[slot], &mut ov[slot]);
                        for t in 0..n_keep {
                            let (uh, vh) = (buf[t].re, buf[t].im);
                            let (a, b) = match frame {
                                Frame::Gp => (uh, sign_v * vh),
                                Frame::Deck => {
                                    let (ux, uy) = geom.gp_to_deck(uh, vh);
                                    (sign_v * ux, uy)
                                }
                            };
                            ou[t] = T::from_f64(a);
                            ov[t] = T::from_f64(b);
                        }
                    }
                    gust
                },
            )
            .collect();
        let u3s_measured = gusts.into_iter().fold(f64::INFINITY, f64::min);

        let points = self.presented_points(mirrored);
        WindField {
            frame,
            beta_deg: if mirrored {
                180.0 - self.beta_deg
            } else {
                self.beta_deg
            },
            generated_beta_deg: self.beta_deg,
            mirrored,
            dt: s.dt_s,
            n_points: n,
            n_steps: n_keep,
            points,
            u3s_measured,
            data,
        }
    }

    /// The model's points as a record presents them: in model order, or x-mirrored (order reversed,
    /// x → L − x on the deck, x_gp negated).
    fn presented_points(&self, mirrored: bool) -> Vec<WindFieldPoint> {
        let n = self.points.len();
        (0..n)
            .map(|k| {
                let j = if mirrored { n - 1 - k } else { k };
                let p = &self.points[j];
                WindFieldPoint {
                    kind: p.kind,
                    x_gp: if mirrored { -p.x_gp } else { p.x_gp },
                    x_deck: if mirrored {
                        self.deck_length - p.x_deck
                    } else {
                        p.x_deck
                    },
                    z: p.z,
                    mean_speed: p.mean_speed,
                    sigma: p.sigma,
                    model_index: j,
                }
            })
            .collect()
    }

    /// A record of this model presented the other way: `field` (synthesised by this model, mirrored or
    /// not) as [`WindModel::synthesize`] would have returned it with `mirrored`, bit for bit, without
    /// synthesising it again. The presentation is an involution of the data (point order reversed, one
    /// component negated: v̂ in the GP frame, u^x in the deck frame; both exact in any sample type); the
    /// point descriptions are rebuilt from the model, as `synthesize` builds them.
    pub fn reorient<T: Sample>(&self, field: &WindField<T>, mirrored: bool) -> WindField<T> {
        if field.mirrored == mirrored {
            return field.clone();
        }
        let (n, n_t) = (field.n_points, field.n_steps);
        let negated = match field.frame {
            Frame::Gp => 1,
            Frame::Deck => 0,
        };
        let mut data = Vec::with_capacity(field.data.len());
        for c in 0..3 {
            for j in (0..n).rev() {
                let row = &field.data[(c * n + j) * n_t..(c * n + j + 1) * n_t];
                if c == negated {
                    data.extend(row.iter().map(|v| T::from_f64(-v.to_f64())));
                } else {
                    data.extend_from_slice(row);
                }
            }
        }
        let points = self.presented_points(mirrored);
        WindField {
            frame: field.frame,
            beta_deg: if mirrored {
                180.0 - self.beta_deg
            } else {
                self.beta_deg
            },
            generated_beta_deg: self.beta_deg,
            mirrored,
            dt: field.dt,
            n_points: n,
            n_steps: n_t,
            points,
            u3s_measured: field.u3s_measured,
            data,
        }
    }
}
