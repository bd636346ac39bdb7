//! The 13-DOF high-sided vehicle (paper §3.4, Fig. 3b, Table 1; docs/physics.md §4).
//!
//! DOFs (travel frame, from static equilibrium): body heave z, sway y, roll θ, pitch φ, yaw ψ (rotations
//! right-handed about x_v, y_v, z), then the vertical displacements of wheels 1–4 and their lateral
//! displacements. Wheels 1, 2 are leeward (y_v = +b) and 3, 4 windward (−b); 1, 3 front (x_v = +L1) and
//! 2, 4 rear (−L2). A body point r = (x, y, z) moves by u_cg + ω × r, so the upper vertical spring of
//! wheel i stretches by z + θ y_i − φ x_i − z_wi and the upper lateral spring, h below the centroid, by
//! y + ψ x_i + θ h − y_wi; K = Σ k a aᵀ over the springs, C likewise. The lower springs (tyres) are the
//! contact channels. No gravity roll stiffness (P-Δ) term **(choice)**.

use super::spec::{ThirteenDofSpec, GRAVITY};
use super::{AeroDofs, Contact, ContactDirection, TrackSide, VehicleModel};

pub const N_DOF: usize = 13;
pub const DOF_NAMES: [&str; N_DOF] = [
    "z", "y", "roll", "pitch", "yaw", "z_w1", "z_w2", "z_w3", "z_w4", "y_w1", "y_w2", "y_w3",
    "y_w4",
];

/// (x, y) of wheel i (0-based: wheels 1–4) relative to the centroid.
pub fn wheel_position(s: &ThirteenDofSpec, i: usize) -> (f64, f64) {
    let x = if i.is_multiple_of(2) { s.l1_m } else { -s.l2_m };
    let y = if i < 2 { s.b_m } else { -s.b_m };
    (x, y)
}

fn add_spring(mat: &mut [f64], k: f64, a: &[(usize, f64)]) {
    for &(i, ai) in a {
        for &(j, aj) in a {
            mat[i * N_DOF + j] += k * (ai * aj);
        }
    }
}

/// Static vertical load of wheel i, N.
pub fn static_wheel_load(s: &ThirteenDofSpec, i: usize) -> f64 {
    let front = i.is_multiple_of(2);
    let body_share = if front { s.l2_m } else { s.l1_m } / (s.l1_m + s.l2_m);
    let wheel = if front {
        s.front_wheel_mass_kg
    } else {
        s.rear_wheel_mass_kg
    };
    (0.5 * s.body_mass_kg * body_share + wheel) * GRAVITY
}

pub fn assemble(name: &str, s: &ThirteenDofSpec) -> VehicleModel {
    let mut mass = vec![0.0; N_DOF * N_DOF];
    let diag = [
        s.body_mass_kg,
        s.body_mass_kg,
        s.roll_inertia_kg_m2,
        s.pitch_inertia_kg_m2,
        s.yaw_inertia_kg_m2,
        s.front_wheel_mass_kg,
        s.rear_wheel_mass_kg,
        s.front_wheel_mass_kg,
        s.rear_wheel_mass_kg,
        s.front_wheel_mass_kg,
        s.rear_wheel_mass_kg,
        s.front_wheel_mass_kg,
        s.rear_wheel_mass_kg,
    ];
    for (i, m) in diag.iter().enumerate() {
        mass[i * N_DOF + i] = *m;
    }
    let mut stiffness = vec![0.0; N_DOF * N_DOF];
    let mut damping = vec![0.0; N_DOF * N_DOF];
    let mut contacts = Vec::new();
    for i in 0..4 {
        let (x, y) = wheel_position(s, i);
        let front = i.is_multiple_of(2);
        let vertical = [(0, 1.0), (2, y), (3, -x), (5 + i, -1.0)];
        let lateral = [(1, 1.0), (4, x), (2, s.h_m), (9 + i, -1.0)];
        let (cv, cl) = if front {
            (
                s.upper_vertical_damping_front_kn_s_m,
                s.upper_lateral_damping_front_kn_s_m,
            )
        } else {
            (
                s.upper_vertical_damping_rear_kn_s_m,
                s.upper_lateral_damping_rear_kn_s_m,
            )
        };
        add_spring(
            &mut stiffness,
            s.upper_vertical_stiffness_kn_m * 1e3,
            &vertical,
        );
        add_spring(
            &mut stiffness,
            s.upper_lateral_stiffness_kn_m * 1e3,
            &lateral,
        );
        add_spring(&mut damping, cv * 1e3, &vertical);
        add_spring(&mut damping, cl * 1e3, &lateral);
        let track = if y > 0.0 {
            TrackSide::Leeward
        } else {
            TrackSide::Windward
        };
        contacts.push(Contact {
            wheel: i as u32 + 1,
            direction: ContactDirection::Vertical,
            dof: Some(5 + i),
            x_offset: x,
            y_offset: y,
            track,
            stiffness: s.lower_vertical_stiffness_kn_m * 1e3,
            damping: s.lower_vertical_damping_kn_s_m * 1e3,
            static_force: static_wheel_load(s, i),
        });
    }
    for i in 0..4 {
        let (x, y) = wheel_position(s, i);
        contacts.push(Contact {
            wheel: i as u32 + 1,
            direction: ContactDirection::Lateral,
            dof: Some(9 + i),
            x_offset: x,
            y_offset: y,
            track: if y > 0.0 {
                TrackSide::Leeward
            } else {
                TrackSide::Windward
            },
            stiffness: s.lower_lateral_stiffness_kn_m * 1e3,
            damping: s.lower_lateral_damping_kn_s_m * 1e3,
            static_force: 0.0,
        });
    }
    VehicleModel {
        name: name.into(),
        n_dof: N_DOF,
        dof_names: DOF_NAMES.to_vec(),
        mass,
        damping,
        stiffness,
        contacts,
        aero: Some(AeroDofs {
            heave: 0,
            sway: 1,
            roll: 2,
            pitch: 3,
            yaw: 4,
        }),
        total_mass: s.body_mass_kg + 2.0 * (s.front_wheel_mass_kg + s.rear_wheel_mass_kg),
        track_distance: 2.0 * s.b_m,
        reference_area: s.reference_area_m2,
        moment_reference_length: s.moment_reference_length_m,
    }
}
