//! A simply supported Euler–Bernoulli beam with analytic modes, for validation and quick checks:
//! φ_n(x) = √(2/(m̄L)) sin(nπx/L) (unit modal mass), ω_n = (nπ/L)² √(EI/m̄).

use super::{Girder, ModalModel, Mode};

/// Vertical modes of a simply supported beam of span `l` (m), bending stiffness `ei` (N·m²), mass per
/// length `m` (kg/m), on one girder at y = 0 with `nodes` nodes.
pub fn simply_supported(
    l: f64,
    ei: f64,
    m: f64,
    n_modes: usize,
    damping: f64,
    nodes: usize,
) -> ModalModel {
    let x: Vec<f64> = (0..nodes)
        .map(|i| l * i as f64 / (nodes - 1) as f64)
        .collect();
    let amp = (2.0 / (m * l)).sqrt();
    let mut shapes = Vec::with_capacity(n_modes * nodes * 3);
    let mut modes = Vec::new();
    for n in 1..=n_modes {
        let k = n as f64 * std::f64::consts::PI / l;
        modes.push(Mode {
            frequency_hz: k * k * (ei / m).sqrt() / (2.0 * std::f64::consts::PI),
            damping,
        });
        for &xi in &x {
            shapes.extend_from_slice(&[0.0, amp * (k * xi).sin(), 0.0]);
        }
    }
    ModalModel {
        name: format!("simply supported beam L = {l} m"),
        girders: vec![Girder {
            name: "beam".into(),
            y: 0.0,
            x,
        }],
        modes,
        shapes: vec![shapes],
    }
}
