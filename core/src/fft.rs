//! FFT plans and the packed real synthesis used by the wind and road generators.
//!
//! Both generators write a real signal as a sum of harmonics, x(t_n) = Σ_k Re(c_k e^{i2π k n/N}). Two
//! such signals a, b share one complex inverse FFT: with Z_k = A_k + i B_k and the Hermitian halves
//! A_k = c^a_k/2, A_{N−k} = conj(c^a_k)/2 (likewise B), the inverse transform is a + i b. Plans come from
//! RustFFT: its run-time-dispatched SIMD planner for [`Kernels::Native`], its scalar planner for
//! [`Kernels::Portable`].

use std::sync::Arc;

use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner, FftPlannerScalar};

use crate::config::Kernels;

/// Plans an inverse (unnormalised, e^{+i}) FFT of length n.
pub fn plan_inverse(kernels: Kernels, n: usize) -> Arc<dyn Fft<f64>> {
    match kernels {
        Kernels::Native => FftPlanner::new().plan_fft_inverse(n),
        Kernels::Portable => FftPlannerScalar::new().plan_fft_inverse(n),
    }
}

/// Plans a forward (e^{−i}) FFT of length n.
pub fn plan_forward(kernels: Kernels, n: usize) -> Arc<dyn Fft<f64>> {
    match kernels {
        Kernels::Native => FftPlanner::new().plan_fft_forward(n),
        Kernels::Portable => FftPlannerScalar::new().plan_fft_forward(n),
    }
}

/// Synthesises two real signals from their harmonic coefficients in one inverse FFT.
///
/// `ca(i)` and `cb(i)` give the coefficients of harmonic `k0 + i` for `i < count`; all harmonics must lie
/// strictly between 0 and N/2. On return `buf[n].re` is a(t_n) and `buf[n].im` is b(t_n).
pub fn synthesize_pair(
    fft: &dyn Fft<f64>,
    count: usize,
    k0: usize,
    ca: impl Fn(usize) -> Complex64,
    cb: impl Fn(usize) -> Complex64,
    buf: &mut [Complex64],
    scratch: &mut [Complex64],
) {
    let n = buf.len();
    assert!(
        k0 >= 1 && 2 * (k0 + count) <= n + 1,
        "harmonics must lie below N/2"
    );
    buf.fill(Complex64::new(0.0, 0.0));
    for i in 0..count {
        let (a, b) = (ca(i), cb(i));
        let k = k0 + i;
        let (ar, ai, br, bi) = (0.5 * a.re, 0.5 * a.im, 0.5 * b.re, 0.5 * b.im);
        buf[k] = Complex64::new(ar - bi, ai + br);
        buf[n - k] = Complex64::new(ar + bi, br - ai);
    }
    fft.process_with_scratch(buf, scratch);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packed_pair_matches_direct_sum_on_both_planners() {
        let n = 64;
        let ca: Vec<Complex64> = (0..5)
            .map(|i| Complex64::new(1.0 + i as f64, -0.5 * i as f64))
            .collect();
        let cb: Vec<Complex64> = (0..5)
            .map(|i| Complex64::new(0.3 * i as f64, 2.0 - i as f64))
            .collect();
        for kernels in [Kernels::Native, Kernels::Portable] {
            let fft = plan_inverse(kernels, n);
            let mut buf = vec![Complex64::default(); n];
            let mut scratch = vec![Complex64::default(); fft.get_inplace_scratch_len()];
            synthesize_pair(
                fft.as_ref(),
                5,
                3,
                |i| ca[i],
                |i| cb[i],
                &mut buf,
                &mut scratch,
            );
            for (t, z) in buf.iter().enumerate() {
                let direct = |c: &[Complex64]| -> f64 {
                    c.iter()
                        .enumerate()
                        .map(|(i, ci)| {
                            let ph = 2.0 * std::f64::consts::PI * ((3 + i) * t) as f64 / n as f64;
                            (ci * Complex64::new(ph.cos(), ph.sin())).re
                        })
                        .sum()
                };
                assert!((z.re - direct(&ca)).abs() < 1e-12, "a at {t}");
                assert!((z.im - direct(&cb)).abs() < 1e-12, "b at {t}");
            }
        }
    }
}
