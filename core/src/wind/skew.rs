//! Skew geometry of the generation plane (paper §2 step 1, §3.2, Fig. 1a; docs/physics.md §0–1).
//!
//! The mean wind blows towards d = (cos β, sin β) in deck axes. The generation plane (GP) is vertical,
//! perpendicular to d, through P1 (x = 0) for β ≤ 90° and through the east abutment (x = L) for
//! β > 90°, so that every deck point lies downwind of it. GP axes: x̂ = (sin β, −cos β) across the flow
//! (so that x̂ = x at β = 90°), ŷ = d along the flow, ẑ up; (x̂, ŷ, ẑ) is right-handed. A point at
//! deck x projects to x̂ = (x − x_pivot) sin β on the GP and lies s = (x − x_pivot) cos β downwind of it.
//! Turbulence generated at the projection reaches the point s/U_j later (frozen turbulence, the natural
//! reading of the paper). Platform points beyond the pivot abutment have s < 0: their turbulence is
//! advanced instead, which for a stationary field is equally valid.
//!
//! Velocity components: û along ŷ (along-flow), v̂ along x̂ (across-flow), ŵ up. In deck axes
//! u^x = û cos β + v̂ sin β, u^y = û sin β − v̂ cos β, w = ŵ.

/// GP geometry for one wind angle on a deck of length L.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkewGeometry {
    pub beta_deg: f64,
    pub pivot_x: f64,
    sin_b: f64,
    cos_b: f64,
}

impl SkewGeometry {
    pub fn new(beta_deg: f64, deck_length: f64) -> Self {
        let b = beta_deg.to_radians();
        // Exact values at 90° so that β = 90° gives GP = SP and zero delays to the last bit.
        let (sin_b, cos_b) = if beta_deg == 90.0 {
            (1.0, 0.0)
        } else {
            (libm::sin(b), libm::cos(b))
        };
        let pivot_x = if beta_deg <= 90.0 { 0.0 } else { deck_length };
        SkewGeometry {
            beta_deg,
            pivot_x,
            sin_b,
            cos_b,
        }
    }

    /// (x̂ on the GP, along-wind distance s from the GP) of a point at deck x.
    pub fn project(&self, x: f64) -> (f64, f64) {
        let r = x - self.pivot_x;
        (r * self.sin_b, r * self.cos_b)
    }

    /// GP components (û, v̂) to deck components (u^x, u^y).
    #[inline]
    pub fn gp_to_deck(&self, u_hat: f64, v_hat: f64) -> (f64, f64) {
        (
            u_hat * self.cos_b + v_hat * self.sin_b,
            u_hat * self.sin_b - v_hat * self.cos_b,
        )
    }

    /// The along-flow component û from deck components.
    #[inline]
    pub fn deck_to_along(&self, ux: f64, uy: f64) -> f64 {
        ux * self.cos_b + uy * self.sin_b
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn crosswind_gp_is_structural_plane() {
        let g = SkewGeometry::new(90.0, 1287.0);
        for x in [-250.0, 0.0, 400.0, 1287.0, 1337.0] {
            assert_eq!(g.project(x), (x, 0.0));
        }
        assert_eq!(g.gp_to_deck(1.0, 0.0), (0.0, 1.0));
        assert_eq!(g.gp_to_deck(0.0, 1.0), (1.0, 0.0));
    }

    #[test]
    fn beta_and_its_supplement_mirror() {
        let l = 1287.0;
        for beta in [45.0, 60.0, 70.0, 80.0] {
            let a = SkewGeometry::new(beta, l);
            let b = SkewGeometry::new(180.0 - beta, l);
            for x in [-100.0, 0.0, 300.0, 1287.0] {
                let (xa, sa) = a.project(x);
                let (xb, sb) = b.project(l - x);
                assert_relative_eq!(sa, sb, epsilon = 1e-9);
                assert_relative_eq!(xa, -xb, epsilon = 1e-9);
            }
            // Deck points lie downwind of the GP.
            assert!(a.project(600.0).1 > 0.0 && b.project(600.0).1 > 0.0);
            // u^x flips, u^y stays when v̂ flips.
            let (ux, uy) = a.gp_to_deck(1.3, 0.4);
            let (uxb, uyb) = b.gp_to_deck(1.3, -0.4);
            assert_relative_eq!(ux, -uxb, epsilon = 1e-12);
            assert_relative_eq!(uy, uyb, epsilon = 1e-12);
        }
    }

    #[test]
    fn rotation_is_orthonormal() {
        let g = SkewGeometry::new(110.0, 1287.0);
        let (ux, uy) = g.gp_to_deck(0.7, -1.9);
        assert_relative_eq!(ux * ux + uy * uy, 0.49 + 3.61, epsilon = 1e-12);
        assert_relative_eq!(g.deck_to_along(ux, uy), 0.7, epsilon = 1e-12);
    }
}
