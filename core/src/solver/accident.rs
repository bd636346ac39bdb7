//! Accident ratios of paper Eq. 5 (§2 step 3) from the contact forces, for any wheel layout.
//!
//! With F_Z the vertical and F_Y the lateral contact forces (compression and leeward positive), the
//! wheel lines L (leeward) and W (windward) and the axles a:
//!
//! - η_o = (F_Z,L − F_Z,W) / (F_Z,L + F_Z,W) (Eq. 5a),
//! - η_s = |f_S| / (μ_c (F_Z,L + F_Z,W)), f_S the aerodynamic side force on the body (Eq. 5b; the sum
//!   of the wheel lines equals the paper's sum of the axles F_Z,F + F_Z,R),
//! - η_y = max over axles |F_Y,a| / (μ_c F_Z,a) (Eq. 5c),
//! - η_G = max(η_o, η_s, η_y).
//!
//! The layout is derived once from the vehicle's contacts: a contact's wheel line is its
//! [`TrackSide`], its axle the group of contacts at the same longitudinal offset (within
//! [`AXLE_TOLERANCE_M`]), axles ordered front to rear. Every sum runs over the contacts in their order
//! in the vehicle and starts from its first term, so that for the paper's four-wheel vehicle (wheels
//! 1, 2 leeward, 1, 3 front) the sums are exactly F_Z1 + F_Z2, F_Z3 + F_Z4, F_1 + F_3 and F_2 + F_4.

use crate::vehicle::{ContactDirection, TrackSide, VehicleModel};

/// Contacts whose longitudinal offsets differ by at most this belong to the same axle, m.
pub const AXLE_TOLERANCE_M: f64 = 1e-6;

/// The accident ratios at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccidentRatios {
    /// η_o, overturning (Eq. 5a).
    pub overturning: f64,
    /// η_s, side-slip (Eq. 5b).
    pub side_slip: f64,
    /// η_y, yawing (Eq. 5c).
    pub yawing: f64,
    /// η_G = max(η_o, η_s, η_y).
    pub global: f64,
}

/// One axle: its contacts by direction, in vehicle order.
#[derive(Debug, Clone, PartialEq)]
pub struct Axle {
    /// Longitudinal offset from the centroid, m (+ forward).
    pub x_offset: f64,
    pub vertical: Vec<usize>,
    pub lateral: Vec<usize>,
}

/// Wheel lines and axles of a vehicle, as contact indices.
#[derive(Debug, Clone, PartialEq)]
pub struct AccidentLayout {
    /// Vertical contacts of the leeward and the windward wheel line, in vehicle order.
    pub leeward: Vec<usize>,
    pub windward: Vec<usize>,
    /// Axles front to rear.
    pub axles: Vec<Axle>,
}

/// Σ forces[i] over `idx` in order, starting from the first term (no leading 0.0 + …).
#[inline]
fn sum(forces: &[f64], idx: &[usize]) -> f64 {
    match idx.split_first() {
        Some((&first, rest)) => rest.iter().fold(forces[first], |a, &i| a + forces[i]),
        None => 0.0,
    }
}

impl AccidentLayout {
    /// The layout of a vehicle, or `None` when Eq. 5 is not defined for it: no aerodynamic body, a
    /// wheel line without vertical contacts, or an axle (lateral contacts) without vertical contacts.
    pub fn of(v: &VehicleModel) -> Option<Self> {
        v.aero?;
        let vertical = |ci: &usize| v.contacts[*ci].direction == ContactDirection::Vertical;
        let side = |s: TrackSide| -> Vec<usize> {
            (0..v.contacts.len())
                .filter(vertical)
                .filter(|&ci| v.contacts[ci].track == s)
                .collect()
        };
        let (leeward, windward) = (side(TrackSide::Leeward), side(TrackSide::Windward));
        let mut axles: Vec<Axle> = Vec::new();
        for (ci, ct) in v.contacts.iter().enumerate() {
            let at = axles
                .iter()
                .position(|a| (a.x_offset - ct.x_offset).abs() <= AXLE_TOLERANCE_M);
            let axle = match at {
                Some(i) => &mut axles[i],
                None => {
                    axles.push(Axle {
                        x_offset: ct.x_offset,
                        vertical: Vec::new(),
                        lateral: Vec::new(),
                    });
                    let last = axles.len() - 1;
                    &mut axles[last]
                }
            };
            match ct.direction {
                ContactDirection::Vertical => axle.vertical.push(ci),
                ContactDirection::Lateral => axle.lateral.push(ci),
            }
        }
        axles.sort_by(|a, b| b.x_offset.total_cmp(&a.x_offset));
        let complete = !leeward.is_empty()
            && !windward.is_empty()
            && !axles.is_empty()
            && axles.iter().all(|a| !a.vertical.is_empty());
        complete.then_some(AccidentLayout {
            leeward,
            windward,
            axles,
        })
    }

    /// The ratios for contact forces `forces` (one per contact), aerodynamic side force `side` and
    /// friction coefficient `mu` (no allocation).
    pub fn ratios(&self, forces: &[f64], side: f64, mu: f64) -> AccidentRatios {
        let (zl, zw) = (sum(forces, &self.leeward), sum(forces, &self.windward));
        let eta_o = (zl - zw) / (zl + zw);
        let eta_s = side.abs() / (mu * (zl + zw));
        let axle = |a: &Axle| sum(forces, &a.lateral).abs() / (mu * sum(forces, &a.vertical));
        let eta_y = match self.axles.split_first() {
            Some((first, rest)) => rest.iter().fold(axle(first), |m, a| m.max(axle(a))),
            None => f64::NAN,
        };
        AccidentRatios {
            overturning: eta_o,
            side_slip: eta_s,
            yawing: eta_y,
            global: eta_o.max(eta_s).max(eta_y),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::{AeroDofs, Contact};

    fn contact(wheel: u32, direction: ContactDirection, x: f64, y: f64) -> Contact {
        Contact {
            wheel,
            direction,
            dof: None,
            x_offset: x,
            y_offset: y,
            track: if y > 0.0 {
                TrackSide::Leeward
            } else {
                TrackSide::Windward
            },
            stiffness: 1.0,
            damping: 0.0,
            static_force: 0.0,
        }
    }

    /// A vehicle with the given (x, y) wheels: all vertical contacts, then all lateral ones.
    fn vehicle(wheels: &[(f64, f64)]) -> VehicleModel {
        let mut contacts = Vec::new();
        for dir in [ContactDirection::Vertical, ContactDirection::Lateral] {
            for (i, &(x, y)) in wheels.iter().enumerate() {
                contacts.push(contact(i as u32 + 1, dir, x, y));
            }
        }
        VehicleModel {
            name: "synthetic".into(),
            n_dof: 0,
            dof_names: Vec::new(),
            mass: Vec::new(),
            damping: Vec::new(),
            stiffness: Vec::new(),
            contacts,
            aero: Some(AeroDofs {
                heave: 0,
                sway: 1,
                roll: 2,
                pitch: 3,
                yaw: 4,
            }),
            total_mass: 1.0,
            track_distance: 2.0,
            reference_area: 1.0,
            moment_reference_length: 1.0,
        }
    }

    #[test]
    fn four_wheel_layout_sums_as_the_paper() {
        // Wheels 1, 2 leeward, 1, 3 front.
        let v = vehicle(&[(2.6, 1.1), (-2.4, 1.1), (2.6, -1.1), (-2.4, -1.1)]);
        let l = AccidentLayout::of(&v).expect("layout");
        assert_eq!(
            (l.leeward.as_slice(), l.windward.as_slice()),
            (&[0, 1][..], &[2, 3][..])
        );
        assert_eq!(l.axles.len(), 2);
        assert_eq!(
            (
                l.axles[0].vertical.as_slice(),
                l.axles[0].lateral.as_slice()
            ),
            (&[0, 2][..], &[4, 6][..])
        );
        assert_eq!(
            (
                l.axles[1].vertical.as_slice(),
                l.axles[1].lateral.as_slice()
            ),
            (&[1, 3][..], &[5, 7][..])
        );
        let f = [21.3e3, 18.7e3, 15.1e3, 13.9e3, 1.7e3, 1.1e3, 0.9e3, 0.6e3];
        let (mu, side) = (0.7, -4.2e3);
        let r = l.ratios(&f, side, mu);
        // The expressions of the four-wheel solver, term for term.
        let (fz, fy) = (&f[..4], &f[4..8]);
        let (zl, zw) = (fz[0] + fz[1], fz[2] + fz[3]);
        let eta_o = (zl - zw) / (zl + zw);
        let eta_s = f64::abs(side) / (mu * (zl + zw));
        let front = (fy[0] + fy[2]).abs() / (mu * (fz[0] + fz[2]));
        let rear = (fy[1] + fy[3]).abs() / (mu * (fz[1] + fz[3]));
        let eta_y = front.max(rear);
        assert_eq!(r.overturning.to_bits(), eta_o.to_bits());
        assert_eq!(r.side_slip.to_bits(), eta_s.to_bits());
        assert_eq!(r.yawing.to_bits(), eta_y.to_bits());
        assert_eq!(r.global.to_bits(), eta_o.max(eta_s).max(eta_y).to_bits());
    }

    #[test]
    fn six_wheel_three_axle_layout_matches_a_hand_computation() {
        // Wheels 1–3 leeward, 4–6 windward; axles at +3, 0 and −2.5 m, given out of order.
        let v = vehicle(&[
            (3.0, 1.0),
            (-2.5, 1.0),
            (0.0, 1.0),
            (3.0, -1.0),
            (-2.5, -1.0),
            (0.0, -1.0),
        ]);
        let l = AccidentLayout::of(&v).expect("layout");
        assert_eq!(l.leeward, vec![0, 1, 2]);
        assert_eq!(l.windward, vec![3, 4, 5]);
        let xs: Vec<f64> = l.axles.iter().map(|a| a.x_offset).collect();
        assert_eq!(xs, vec![3.0, 0.0, -2.5]);
        assert_eq!(l.axles[1].vertical, vec![2, 5]);
        assert_eq!(l.axles[1].lateral, vec![8, 11]);
        // Vertical 10, 20, 30 (leeward), 5, 10, 25 (windward) kN; lateral 1, 2, 3, 1, 3, 1 kN.
        let f = [
            10e3, 20e3, 30e3, 5e3, 10e3, 25e3, 1e3, 2e3, 3e3, 1e3, 3e3, 1e3,
        ];
        let (mu, side) = (0.5, 10e3);
        let r = l.ratios(&f, side, mu);
        // Leeward 60 kN, windward 40 kN: η_o = 20/100, η_s = 10/(0.5·100).
        assert!((r.overturning - 0.2).abs() < 1e-15);
        assert!((r.side_slip - 0.2).abs() < 1e-15);
        // Axles: front (wheels 1, 4) 2/(0.5·15), middle (3, 6) 4/(0.5·55), rear (2, 5) 5/(0.5·30).
        let (front, middle, rear) = (2.0 / 7.5, 4.0 / 27.5, 5.0 / 15.0);
        assert!(rear > front && front > middle);
        assert!((r.yawing - rear).abs() < 1e-15);
        assert!((r.global - rear).abs() < 1e-15);
    }

    #[test]
    fn layouts_without_eq5() {
        let mut v = vehicle(&[(2.0, 1.0), (-2.0, 1.0)]);
        assert!(AccidentLayout::of(&v).is_none(), "no windward wheel line");
        v = vehicle(&[(2.0, 1.0), (2.0, -1.0)]);
        v.aero = None;
        assert!(AccidentLayout::of(&v).is_none(), "no aerodynamic body");
    }
}
