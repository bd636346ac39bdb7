//! Welch's averaged periodogram: Hann window, 50 % overlap, segment mean removed, one-sided density
//! normalised so that Σ G Δf over the bins equals the variance.

use rustfft::num_complex::Complex64;
use rustfft::FftPlanner;

/// Auto- and cross-spectral densities of two signals on the Welch frequency grid.
#[derive(Debug, Clone)]
pub struct CrossSpectrum {
    pub freqs: Vec<f64>,
    pub pxx: Vec<f64>,
    pub pyy: Vec<f64>,
    pub pxy: Vec<Complex64>,
    /// Number of segments averaged.
    pub segments: usize,
}

impl CrossSpectrum {
    /// Co-coherence Re(G_xy)/√(G_xx G_yy) averaged over bins in [f_lo, f_hi], with the bin count.
    pub fn co_coherence(&self, f_lo: f64, f_hi: f64) -> (f64, usize) {
        let (mut sxy, mut sxx, mut syy, mut n) = (0.0, 0.0, 0.0, 0);
        for i in 0..self.freqs.len() {
            if self.freqs[i] >= f_lo && self.freqs[i] <= f_hi {
                sxy += self.pxy[i].re;
                sxx += self.pxx[i];
                syy += self.pyy[i];
                n += 1;
            }
        }
        (sxy / (sxx * syy).sqrt(), n)
    }

    /// Phase of the band-summed cross spectrum (radians).
    pub fn phase(&self, f_lo: f64, f_hi: f64) -> f64 {
        let mut s = Complex64::default();
        for i in 0..self.freqs.len() {
            if self.freqs[i] >= f_lo && self.freqs[i] <= f_hi {
                s += self.pxy[i];
            }
        }
        s.im.atan2(s.re)
    }
}

fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos())
        .collect()
}

/// Welch cross-spectral estimate of x and y (same length) sampled every `dt`, segments of `seg` samples.
pub fn welch_cross(x: &[f64], y: &[f64], dt: f64, seg: usize) -> CrossSpectrum {
    assert_eq!(x.len(), y.len());
    assert!(
        seg >= 8 && seg <= x.len(),
        "segment length must be between 8 and the record length"
    );
    let w = hann(seg);
    let wss: f64 = w.iter().map(|v| v * v).sum();
    let fft = FftPlanner::new().plan_fft_forward(seg);
    let nf = seg / 2 + 1;
    let (mut pxx, mut pyy, mut pxy) =
        (vec![0.0; nf], vec![0.0; nf], vec![Complex64::default(); nf]);
    let step = seg / 2;
    let mut segments = 0;
    let mut bx = vec![Complex64::default(); seg];
    let mut by = vec![Complex64::default(); seg];
    let mut start = 0;
    while start + seg <= x.len() {
        let (sx, sy) = (&x[start..start + seg], &y[start..start + seg]);
        let mx = sx.iter().sum::<f64>() / seg as f64;
        let my = sy.iter().sum::<f64>() / seg as f64;
        for i in 0..seg {
            bx[i] = Complex64::new((sx[i] - mx) * w[i], 0.0);
            by[i] = Complex64::new((sy[i] - my) * w[i], 0.0);
        }
        fft.process(&mut bx);
        fft.process(&mut by);
        for k in 0..nf {
            pxx[k] += bx[k].norm_sqr();
            pyy[k] += by[k].norm_sqr();
            pxy[k] += bx[k] * by[k].conj();
        }
        segments += 1;
        start += step;
    }
    let df = 1.0 / (seg as f64 * dt);
    for k in 0..nf {
        let one_sided = if k == 0 || (seg.is_multiple_of(2) && k == nf - 1) {
            1.0
        } else {
            2.0
        };
        let scale = one_sided * dt / (wss * segments as f64);
        pxx[k] *= scale;
        pyy[k] *= scale;
        pxy[k] *= scale;
    }
    CrossSpectrum {
        freqs: (0..nf).map(|k| k as f64 * df).collect(),
        pxx,
        pyy,
        pxy,
        segments,
    }
}

/// Welch PSD of x: (frequencies, one-sided density, segments).
pub fn welch_psd(x: &[f64], dt: f64, seg: usize) -> (Vec<f64>, Vec<f64>, usize) {
    let c = welch_cross(x, x, dt, seg);
    (c.freqs, c.pxx, c.segments)
}

/// Mean of `values` over the bins with frequency in [f_lo, f_hi], with the bin count.
pub fn band_mean(freqs: &[f64], values: &[f64], f_lo: f64, f_hi: f64) -> (f64, usize) {
    let (mut s, mut n) = (0.0, 0);
    for (f, v) in freqs.iter().zip(values) {
        if *f >= f_lo && *f <= f_hi {
            s += v;
            n += 1;
        }
    }
    (s / n as f64, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_power_lands_in_its_bin_and_integrates_to_variance() {
        // A sine of amplitude 2 at a bin centre has variance 2; Welch must integrate to it.
        let (dt, seg) = (0.01, 1000);
        let f0 = 10.0; // bin 100 at Δf = 0.1 Hz
        let x: Vec<f64> = (0..20_000)
            .map(|i| 2.0 * (2.0 * std::f64::consts::PI * f0 * i as f64 * dt).sin())
            .collect();
        let (f, p, _) = welch_psd(&x, dt, seg);
        let df = f[1] - f[0];
        let total: f64 = p.iter().sum::<f64>() * df;
        assert!((total - 2.0).abs() < 1e-6, "{total}");
        let peak = p
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(i, _)| i);
        assert_eq!(peak, Some(100));
    }
}
