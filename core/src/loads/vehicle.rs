//! Wind loads on the vehicle (paper Eq. 3, Fig. 2; docs/physics.md §5).
//!
//! The instantaneous wind at the vehicle is interpolated linearly between the two wind points (deck or
//! platform) adjacent to its centroid, and linearly in time between samples. With u_∥ the wind along the
//! direction of travel and u_⊥ across it (towards leeward), the relative wind has yaw angle
//! ψ = atan2(|u_⊥|, V − u_∥) ∈ [0°, 180°] and speed U_r² = (V − u_∥)² + u_⊥² **(choice: the paper's
//! ψ = arctan(u^y/(u^x − V_d)) written for both driving directions and all quadrants)**. Forces
//! ½ρU_r² C_i(ψ) A_f (side, lift) and moments ½ρU_r² C_j(ψ) A_f h_v (roll, pitch, yaw) about the body
//! centroid; side force, roll and yaw act towards the side the wind comes across to (sign of u_⊥).
//! On the approach the wind on the vehicle grows linearly from 0 at t = 0 to full when the front wheels
//! reach the deck (paper §3.4).

use super::coefficients::VehicleCoefficients;
use crate::solver::AeroLoads;
use crate::wind::{Frame, WindField};

/// Everything needed to evaluate the wind loads on one vehicle during one crossing.
pub struct VehicleWind<'a> {
    pub field: &'a WindField<f32>,
    pub beta_deg: f64,
    pub westbound: bool,
    /// Deck x of travel coordinate s = 0 (start of the deck in the direction of travel).
    pub deck_start_x: f64,
    pub speed: f64,
    pub air_density: f64,
    pub area: f64,
    pub moment_length: f64,
    pub coefficients: &'a VehicleCoefficients,
    /// Travel coordinate of the front wheels at t = 0 (negative on the approach).
    pub front_start_s: f64,
    /// Offset of the front wheels from the centroid, m.
    pub front_offset: f64,
    /// (sin β, cos β).
    pub sin_cos_beta: (f64, f64),
}

impl VehicleWind<'_> {
    /// Wind velocity (along travel, across towards leeward) at deck x and time t, mean included.
    pub fn wind_at(&self, x: f64, t: f64) -> (f64, f64) {
        let f = self.field;
        debug_assert_eq!(f.frame, Frame::Deck);
        let pts = &f.points;
        let n = pts.len();
        let k = pts.partition_point(|p| p.x_deck <= x).clamp(1, n - 1) - 1;
        let (a, b) = (&pts[k], &pts[k + 1]);
        let wx = ((x - a.x_deck) / (b.x_deck - a.x_deck)).clamp(0.0, 1.0);
        let ft = (t / f.dt).max(0.0);
        let i = (ft.floor() as usize).min(f.n_steps - 1);
        let i2 = (i + 1).min(f.n_steps - 1);
        let wt = (ft - i as f64).clamp(0.0, 1.0);
        let sample = |c: usize, j: usize| {
            let s = f.series(c, j);
            s[i] as f64 + wt * (s[i2] as f64 - s[i] as f64)
        };
        let (sb, cb) = self.sin_cos_beta;
        let at = |j: usize, p: &crate::wind::WindFieldPoint| {
            (
                p.mean_speed * cb + sample(0, j),
                p.mean_speed * sb + sample(1, j),
            )
        };
        let (ax, ay) = at(k, a);
        let (bx, by) = at(k + 1, b);
        let (ux, uy) = (ax + wx * (bx - ax), ay + wx * (by - ay));
        (if self.westbound { -ux } else { ux }, uy)
    }

    /// The loads with the centroid at travel coordinate s at time t.
    pub fn loads(&self, t: f64, s: f64) -> AeroLoads {
        let x = if self.westbound {
            self.deck_start_x - s
        } else {
            self.deck_start_x + s
        };
        let (mut u_par, mut u_perp) = self.wind_at(x, t);
        if self.front_start_s < 0.0 {
            let ramp = ((s + self.front_offset - self.front_start_s) / -self.front_start_s)
                .clamp(0.0, 1.0);
            u_par *= ramp;
            u_perp *= ramp;
        }
        let rel = self.speed - u_par;
        let ur2 = rel * rel + u_perp * u_perp;
        // libm (pure Rust) rather than the platform's atan2, which picks FMA code on some CPUs.
        let psi = libm::atan2(u_perp.abs(), rel).to_degrees();
        let c = self.coefficients.at(psi);
        let q = 0.5 * self.air_density * ur2 * self.area;
        let side = if u_perp < 0.0 { -1.0 } else { 1.0 };
        AeroLoads {
            side: side * q * c.cs,
            lift: q * c.cl,
            roll: side * q * self.moment_length * c.cr,
            pitch: q * self.moment_length * c.cp,
            yaw: side * q * self.moment_length * c.cy,
        }
    }
}
