//! FFT synthesis of two wheel tracks (paper Eq. 1 corrected as docs/physics.md §2; §3.3).
//!
//! With harmonics n_k = kΔn (the FFT grid; those in [n_min, n_max] are kept), the windward and leeward
//! tracks are
//!
//! r_W(x) = Σ_k [√(2 γ G Δn) cos(2π n_k x + φ_k) + √(2 (1 − γ) G Δn) cos(2π n_k x + θ_k^W)],
//! r_L(x) = Σ_k [√(2 γ G Δn) cos(2π n_k x + φ_k) + √(2 (1 − γ) G Δn) cos(2π n_k x + θ_k^L)],
//!
//! with G = G_d(n_k), γ = γ(n_k, d) and independent uniform phases φ, θ^W, θ^L (ChaCha streams 0, 1, 2 of
//! the record). Both tracks come out of one complex inverse FFT on a grid of spacing `dx_m` over one
//! period 1/Δn; the first approach + deck + run-out metres are kept, x measured along the path from the
//! start of the approach. Between grid points the profile is interpolated linearly.

use std::sync::Arc;

use rustfft::num_complex::Complex64;
use rustfft::Fft;

use super::coherence::RoadCoherence;
use super::iso8608::displacement_psd;
use crate::config::{Campaign, Kernels, RoadSettings};
use crate::fft::{plan_inverse, synthesize_pair};
use crate::seeds::{stream, unit_phasor};

/// Generates road records for one track separation (amplitudes are computed once).
pub struct RoadGenerator {
    pub settings: RoadSettings,
    pub coherence: RoadCoherence,
    pub track_distance: f64,
    /// Grid points per period.
    pub n_fft: usize,
    pub k_min: usize,
    pub k_max: usize,
    /// Path length kept: approach + deck + run-out, m.
    pub length: f64,
    shared_amp: Vec<f64>,
    own_amp: Vec<f64>,
    fft: Arc<dyn Fft<f64>>,
}

/// Which wheel track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Track {
    Windward,
    Leeward,
}

/// A pair of track profiles on a regular grid from x = 0 (start of the approach).
#[derive(Debug, Clone, PartialEq)]
pub struct RoadProfile {
    pub dx: f64,
    pub track_distance: f64,
    pub record_seed: u64,
    pub windward: Vec<f64>,
    pub leeward: Vec<f64>,
}

impl RoadGenerator {
    /// A generator for the campaign's road settings and tracks `track_distance` metres apart.
    pub fn new(campaign: &Campaign, kernels: Kernels, track_distance: f64) -> Self {
        let s = campaign.spec.road.clone();
        let coherence = RoadCoherence::from_campaign(campaign);
        let length = s.approach_m + campaign.bridge.length + s.runout_m;
        Self::with(s, coherence, kernels, track_distance, length)
    }

    /// A generator from explicit settings.
    pub fn with(
        s: RoadSettings,
        coherence: RoadCoherence,
        kernels: Kernels,
        track_distance: f64,
        length: f64,
    ) -> Self {
        let n_fft = (1.0 / (s.dn * s.dx_m)).round() as usize;
        let k_min = ((s.n_min / s.dn) - 1e-9).ceil().max(1.0) as usize;
        let k_max = ((s.n_max / s.dn) + 1e-9).floor() as usize;
        let (mut shared_amp, mut own_amp) = (Vec::new(), Vec::new());
        for k in k_min..=k_max {
            let n = k as f64 * s.dn;
            let g = displacement_psd(&s, n);
            let gamma = coherence.gamma(n, track_distance);
            shared_amp.push((2.0 * gamma * g * s.dn).sqrt());
            own_amp.push((2.0 * (1.0 - gamma) * g * s.dn).sqrt());
        }
        RoadGenerator {
            fft: plan_inverse(kernels, n_fft),
            settings: s,
            coherence,
            track_distance,
            n_fft,
            k_min,
            k_max,
            length,
            shared_amp,
            own_amp,
        }
    }

    /// Both tracks over one whole period (n_fft points): (windward, leeward).
    pub fn full_period(&self, record_seed: u64) -> (Vec<f64>, Vec<f64>) {
        let count = self.k_max + 1 - self.k_min;
        let (mut rs, mut rw, mut rl) = (
            stream(record_seed, 0),
            stream(record_seed, 1),
            stream(record_seed, 2),
        );
        let mut cw = Vec::with_capacity(count);
        let mut cl = Vec::with_capacity(count);
        for i in 0..count {
            let (sr, si) = unit_phasor(&mut rs);
            let (wr, wi) = unit_phasor(&mut rw);
            let (lr, li) = unit_phasor(&mut rl);
            let (a, b) = (self.shared_amp[i], self.own_amp[i]);
            cw.push(Complex64::new(a * sr + b * wr, a * si + b * wi));
            cl.push(Complex64::new(a * sr + b * lr, a * si + b * li));
        }
        let mut buf = vec![Complex64::default(); self.n_fft];
        let mut scratch = vec![Complex64::default(); self.fft.get_inplace_scratch_len()];
        synthesize_pair(
            self.fft.as_ref(),
            count,
            self.k_min,
            |i| cw[i],
            |i| cl[i],
            &mut buf,
            &mut scratch,
        );
        (
            buf.iter().map(|z| z.re).collect(),
            buf.iter().map(|z| z.im).collect(),
        )
    }

    /// Road record with the given seed, cut to the path length.
    pub fn generate(&self, record_seed: u64) -> RoadProfile {
        let (mut w, mut l) = self.full_period(record_seed);
        let keep = ((self.length / self.settings.dx_m).ceil() as usize + 2).min(self.n_fft);
        w.truncate(keep);
        l.truncate(keep);
        RoadProfile {
            dx: self.settings.dx_m,
            track_distance: self.track_distance,
            record_seed,
            windward: w,
            leeward: l,
        }
    }

    /// Target variance of each track over the synthesised band, m².
    pub fn band_variance(&self) -> f64 {
        (self.k_min..=self.k_max)
            .map(|k| {
                displacement_psd(&self.settings, k as f64 * self.settings.dn) * self.settings.dn
            })
            .sum()
    }
}

impl RoadProfile {
    /// Elevation of a track at path position x (m from the start of the approach), linear between grid
    /// points, held at the end values outside the profile.
    pub fn elevation(&self, track: Track, x: f64) -> f64 {
        let v = self.track(track);
        let s = (x / self.dx).clamp(0.0, (v.len() - 1) as f64);
        let i = (s.floor() as usize).min(v.len().saturating_sub(2));
        let t = s - i as f64;
        v[i] + t * (v[i + 1] - v[i])
    }

    /// (elevation, slope) of a track at x in one lookup.
    #[inline]
    pub fn elevation_slope(&self, track: Track, x: f64) -> (f64, f64) {
        let v = self.track(track);
        let s = (x / self.dx).clamp(0.0, (v.len() - 1) as f64);
        let i = (s.floor() as usize).min(v.len().saturating_sub(2));
        let slope = (v[i + 1] - v[i]) / self.dx;
        (v[i] + (s - i as f64) * (v[i + 1] - v[i]), slope)
    }

    /// Slope dz/dx of a track at x (of the linear interpolant).
    pub fn slope(&self, track: Track, x: f64) -> f64 {
        let v = self.track(track);
        let s = (x / self.dx).clamp(0.0, (v.len() - 1) as f64);
        let i = (s.floor() as usize).min(v.len().saturating_sub(2));
        (v[i + 1] - v[i]) / self.dx
    }

    pub fn track(&self, track: Track) -> &[f64] {
        match track {
            Track::Windward => &self.windward,
            Track::Leeward => &self.leeward,
        }
    }

    /// Length covered, m.
    pub fn length(&self) -> f64 {
        (self.windward.len() - 1) as f64 * self.dx
    }
}

impl RoadProfile {
    /// The profile as a tyre sees it: a moving average over a contact patch of `patch_m` metres
    /// (**choice**, `solver.tyre_patch_m`). A tyre envelops irregularities shorter than its contact
    /// patch; without this filter, wavelengths of a few centimetres (the ISO 8608 band reaches
    /// 20 cycles/m) reach the wheels as slopes sampled once per time step — aliased at Δt = 0.01 s and
    /// highway speeds — and the results depend on Δt. `patch_m` ≤ dx returns the profile unchanged.
    pub fn contact_filtered(&self, patch_m: f64) -> RoadProfile {
        let w = (patch_m / self.dx).round() as usize;
        if w < 2 {
            return self.clone();
        }
        let filt = |v: &[f64]| -> Vec<f64> {
            let n = v.len();
            let half = w / 2;
            let mut prefix = Vec::with_capacity(n + 1);
            prefix.push(0.0);
            for x in v {
                prefix.push(prefix[prefix.len() - 1] + x);
            }
            (0..n)
                .map(|i| {
                    let (a, b) = (i.saturating_sub(half), (i + w - half).min(n));
                    (prefix[b] - prefix[a]) / (b - a) as f64
                })
                .collect()
        };
        RoadProfile {
            windward: filt(&self.windward),
            leeward: filt(&self.leeward),
            ..self.clone()
        }
    }
}
