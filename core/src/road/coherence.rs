//! Two-track coherence γ(n, d) (docs/physics.md §2). The tracks are built from a shared part with
//! cross-PSD γ G and independent parts with (1 − γ) G each, so the generated pair has coherence γ (the
//! paper's Eq. 1 with r_W as a pure reference would give √γ instead).

use crate::config::{Campaign, RoadCoherenceModel};

/// A coherence model with its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum RoadCoherence {
    /// γ = z K₁(z), z = 2π n d: an isotropic surface with waviness 2 **(choice, default)**.
    Isotropic,
    None,
    Full,
    /// γ(n) by linear interpolation, constant beyond the ends.
    Table(Vec<(f64, f64)>),
}

impl RoadCoherence {
    /// The model a campaign asks for.
    pub fn from_campaign(c: &Campaign) -> Self {
        match c.spec.road.coherence {
            RoadCoherenceModel::Isotropic => RoadCoherence::Isotropic,
            RoadCoherenceModel::None => RoadCoherence::None,
            RoadCoherenceModel::Full => RoadCoherence::Full,
            RoadCoherenceModel::Table => RoadCoherence::Table(c.road_coherence_table.clone()),
        }
    }

    /// γ at spatial frequency n (cycles/m) for tracks d metres apart, in [0, 1].
    pub fn gamma(&self, n: f64, d: f64) -> f64 {
        match self {
            RoadCoherence::Isotropic => {
                let z = 2.0 * std::f64::consts::PI * n * d;
                if z < 1e-8 {
                    1.0
                } else if z > 700.0 {
                    0.0
                } else {
                    (z * puruspe::Kn(1, z)).clamp(0.0, 1.0)
                }
            }
            RoadCoherence::None => 0.0,
            RoadCoherence::Full => 1.0,
            RoadCoherence::Table(t) => {
                let pts: Vec<[f64; 2]> = t.iter().map(|&(a, b)| [a, b]).collect();
                crate::stats::interp_linear_table(&pts, n)
            }
        }
    }

    /// Name and parameters, for metadata.
    pub fn describe(&self) -> serde_json::Value {
        match self {
            RoadCoherence::Isotropic => {
                serde_json::json!({"model": "isotropic", "formula": "z*K1(z), z = 2*pi*n*d"})
            }
            RoadCoherence::None => serde_json::json!({"model": "none"}),
            RoadCoherence::Full => serde_json::json!({"model": "full"}),
            RoadCoherence::Table(t) => serde_json::json!({"model": "table", "points": t}),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn isotropic_limits_and_known_values() {
        let c = RoadCoherence::Isotropic;
        assert_eq!(c.gamma(0.0, 2.2), 1.0);
        // z K1(z) at z = 1: K1(1) = 0.601907230197235 (Abramowitz & Stegun Table 9.8).
        let n = 1.0 / (2.0 * std::f64::consts::PI * 2.2);
        assert!((c.gamma(n, 2.2) - 0.601_907_230_197_235).abs() < 1e-9);
        // z = 2: 2 K1(2) = 2 × 0.139865881816522.
        assert!((c.gamma(2.0 * n, 2.2) - 0.279_731_763_633_044).abs() < 1e-9);
        assert!(c.gamma(20.0, 2.2) < 1e-50);
    }
}
