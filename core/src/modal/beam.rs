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
        supports: vec![0.0, l],
    }
}

/// A bridge file describing a simply supported beam (for validation and quick checks):
///
/// ```toml
/// name = "yang-yau"
/// [simply_supported]
/// span_m = 25.0
/// ei_n_m2 = 8.323e9
/// mass_kg_m = 2303.0
/// modes = 5
/// damping = 0.0      # ratio, default 0
/// nodes = 201        # default 201
/// ```
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamFile {
    pub name: String,
    pub simply_supported: BeamSpec,
}

#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeamSpec {
    pub span_m: f64,
    pub ei_n_m2: f64,
    pub mass_kg_m: f64,
    pub modes: usize,
    #[serde(default)]
    pub damping: f64,
    #[serde(default = "default_nodes")]
    pub nodes: usize,
}

/// The most nodes a beam file may ask for (`simply_supported.nodes`).
pub const MAX_NODES: usize = 10_001;

fn default_nodes() -> usize {
    201
}

impl BeamFile {
    /// Parses a beam file and builds its analytic modes.
    pub fn parse(file: &str, text: &str) -> Result<ModalModel, crate::ConfigError> {
        let b: BeamFile = crate::config::parse_toml(file, text)?;
        let s = &b.simply_supported;
        crate::config::check_range(file, "simply_supported.span_m", s.span_m, 1e-3, 1e5)?;
        crate::config::check_range(file, "simply_supported.ei_n_m2", s.ei_n_m2, 1e-3, 1e20)?;
        crate::config::check_range(file, "simply_supported.mass_kg_m", s.mass_kg_m, 1e-6, 1e9)?;
        crate::config::check_range(file, "simply_supported.damping", s.damping, 0.0, 0.99)?;
        if s.modes == 0 || s.modes > 500 {
            return Err(crate::ConfigError::invalid(
                file,
                "simply_supported.modes",
                format!("{} is out of range; allowed: 1 to 500", s.modes),
            ));
        }
        // The shapes take modes × nodes × 3 numbers: an unbounded node count would exhaust memory.
        if !(3..=MAX_NODES).contains(&s.nodes) {
            return Err(crate::ConfigError::invalid(
                file,
                "simply_supported.nodes",
                format!("{} is out of range; allowed: 3 to {MAX_NODES}", s.nodes),
            ));
        }
        let mut m = simply_supported(
            s.span_m,
            s.ei_n_m2,
            s.mass_kg_m,
            s.modes,
            s.damping,
            s.nodes,
        );
        m.name = b.name;
        Ok(m)
    }
}
