//! The solver against closed-form and independent reference solutions (docs/physics.md §9, §4).

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::PI;

use wvbi_core::modal::{beam, mdyn, native};
use wvbi_core::solver::{
    simulate, AeroLoads, Crossing, Forcing, History, NoForcing, Road, SolverSettings,
};
use wvbi_core::vehicle::{VehicleFile, VehicleModel};

fn vehicle(text: &str) -> VehicleModel {
    VehicleFile::parse("vehicle.toml", text)
        .expect("vehicle parses")
        .model()
}

const VEHICLE1: &str = include_str!("../../examples/vehicles/vehicle1.toml");

/// Frýba's undamped moving-force solution by modal superposition with `modes` sine modes: midspan
/// deflection (up positive) at time t, the force P entering at x = 0 at t = 0 with speed v.
fn fryba_midspan(p: f64, v: f64, l: f64, ei: f64, m: f64, modes: usize, t: f64) -> f64 {
    let amp = (2.0 / (m * l)).sqrt();
    let tl = l / v;
    let mut w = 0.0;
    for j in 1..=modes {
        let k = j as f64 * PI / l;
        let om = k * k * (ei / m).sqrt();
        let big = k * v;
        let c = -p * amp / (om * om - big * big);
        let q = |tt: f64| c * ((big * tt).sin() - big / om * (om * tt).sin());
        let qd = |tt: f64| c * big * ((big * tt).cos() - (om * tt).cos());
        let qt = if t <= tl {
            q(t)
        } else {
            let (q0, qd0) = (q(tl), qd(tl));
            q0 * (om * (t - tl)).cos() + qd0 / om * (om * (t - tl)).sin()
        };
        w += amp * (j as f64 * PI / 2.0).sin() * qt;
    }
    w
}

#[test]
fn moving_force_matches_fryba_dynamic_amplification() {
    let (l, ei, m) = (30.0, 3.0e10, 1.2e4);
    let bridge = beam::simply_supported(l, ei, m, 15, 0.0, 601);
    let f1 = bridge.modes[0].frequency_hz;
    let veh = vehicle("name = \"p\"\n[moving_force]\nforce_kn = 100\n");
    let p = 100e3;
    let w_static = p * l.powi(3) / (48.0 * ei);
    for alpha in [0.1, 0.3, 0.6, 0.8] {
        let v = alpha * 2.0 * f1 * l;
        let t_end = l / v + 1.0 / f1;
        let dt = (l / v) / 4000.0;
        let crossing = Crossing {
            bridge: &bridge,
            girder: 0,
            lane_offset: 0.0,
            westbound: false,
            vehicle: &veh,
            speed: v,
            start_s: 0.0,
            end_s: v * t_end,
            road: Road::Flat,
            probes: &[l / 2.0],
            aeroelastic: None,
            initial_modes: None,
            settings: SolverSettings {
                dt_s: dt,
                ..Default::default()
            },
        };
        let mut h = History::default();
        simulate(&crossing, &NoForcing, Some(&mut h)).expect("simulate");
        let uz = h.column("uz_at_15").expect("probe column");
        let daf = uz.iter().fold(0.0f64, |a, &u| a.max(-u)) / w_static;
        // Reference: the closed form on a fine time grid with 200 modes.
        let n = 40_000;
        let daf_ref = (0..=n)
            .map(|i| -fryba_midspan(p, v, l, ei, m, 200, t_end * i as f64 / n as f64))
            .fold(0.0f64, f64::max)
            / w_static;
        let rel = daf / daf_ref - 1.0;
        eprintln!(
            "moving force α = {alpha}: DAF {daf:.5}, Frýba {daf_ref:.5} ({:+.4} %)",
            rel * 100.0
        );
        assert!(
            rel.abs() < 0.005,
            "α = {alpha}: DAF {daf:.5} vs Frýba {daf_ref:.5} ({:.3} %)",
            rel * 100.0
        );
        if alpha == 0.6 {
            assert!(
                daf_ref > 1.6 && daf_ref < 1.8,
                "α ≈ 0.6 is near the peak of the amplification: {daf_ref}"
            );
        }
    }
}

/// Independent reference for the sprung mass on a simply supported beam: RK4 with a very fine step on
/// the modal equations q̈_j + ω_j² q_j = −C φ_j(vt), M z̈ = k (u_b − z), C = M g + k (u_b − z).
#[allow(clippy::too_many_arguments)]
fn sprung_mass_rk4(
    l: f64,
    ei: f64,
    m: f64,
    mv: f64,
    kv: f64,
    v: f64,
    modes: usize,
    dt: f64,
) -> (f64, f64) {
    let amp = (2.0 / (m * l)).sqrt();
    let om: Vec<f64> = (1..=modes)
        .map(|j| (j as f64 * PI / l).powi(2) * (ei / m).sqrt())
        .collect();
    let n = 2 * modes + 2;
    let deriv = |t: f64, y: &[f64], out: &mut [f64]| {
        let x = v * t;
        let phi: Vec<f64> = (1..=modes)
            .map(|j| {
                if x <= l {
                    amp * (j as f64 * PI * x / l).sin()
                } else {
                    0.0
                }
            })
            .collect();
        let ub: f64 = (0..modes).map(|j| phi[j] * y[j]).sum();
        let z = y[2 * modes];
        let comp = mv * 9.81 + kv * (ub - z);
        for j in 0..modes {
            out[j] = y[modes + j];
            out[modes + j] = -om[j] * om[j] * y[j] - comp * phi[j];
        }
        out[2 * modes] = y[2 * modes + 1];
        out[2 * modes + 1] = kv * (ub - z) / mv;
    };
    let mut y = vec![0.0; n];
    let (mut k1, mut k2, mut k3, mut k4, mut tmp) = (
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
        vec![0.0; n],
    );
    let steps = (l / v / dt).round() as usize;
    let (mut max_mid, mut max_z) = (0.0f64, 0.0f64);
    for i in 0..steps {
        let t = i as f64 * dt;
        deriv(t, &y, &mut k1);
        for s in 0..n {
            tmp[s] = y[s] + 0.5 * dt * k1[s];
        }
        deriv(t + 0.5 * dt, &tmp, &mut k2);
        for s in 0..n {
            tmp[s] = y[s] + 0.5 * dt * k2[s];
        }
        deriv(t + 0.5 * dt, &tmp, &mut k3);
        for s in 0..n {
            tmp[s] = y[s] + dt * k3[s];
        }
        deriv(t + dt, &tmp, &mut k4);
        for s in 0..n {
            y[s] += dt / 6.0 * (k1[s] + 2.0 * k2[s] + 2.0 * k3[s] + k4[s]);
        }
        let mid: f64 = (1..=modes)
            .map(|j| amp * (j as f64 * PI / 2.0).sin() * y[j - 1])
            .sum();
        max_mid = max_mid.max(-mid);
        max_z = max_z.max(y[2 * modes].abs());
    }
    (max_mid, max_z)
}

#[test]
fn sprung_mass_matches_an_independent_fine_step_solution() {
    // Yang & Yau (1997) / Biggs: L = 25 m, E = 2.87 GPa, I = 2.9 m⁴, m̄ = 2303 kg/m, M_v = 5750 kg,
    // k_v = 1595 kN/m, 100 km/h.
    let (l, ei, m) = (25.0, 2.87e9 * 2.9, 2303.0);
    let (mv, kv, v) = (5750.0, 1595e3, 100.0 / 3.6);
    let modes = 5;
    let bridge = beam::simply_supported(l, ei, m, modes, 0.0, 501);
    let veh = vehicle(include_str!("../../examples/vehicles/sprung_mass.toml"));
    let crossing = Crossing {
        bridge: &bridge,
        girder: 0,
        lane_offset: 0.0,
        westbound: false,
        vehicle: &veh,
        speed: v,
        start_s: 0.0,
        end_s: l,
        road: Road::Flat,
        probes: &[12.5],
        aeroelastic: None,
        initial_modes: None,
        settings: SolverSettings {
            dt_s: 5e-4,
            ..Default::default()
        },
    };
    let mut h = History::default();
    simulate(&crossing, &NoForcing, Some(&mut h)).expect("simulate");
    let mid = h
        .column("uz_at_12.5")
        .unwrap()
        .iter()
        .fold(0.0f64, |a, &u| a.max(-u));
    let zv = h
        .column("z_v")
        .unwrap()
        .iter()
        .fold(0.0f64, |a, &u| a.max(u.abs()));
    let (mid_ref, zv_ref) = sprung_mass_rk4(l, ei, m, mv, kv, v, modes, 2e-6);
    eprintln!(
        "sprung mass: midspan {mid:.6e} m vs {mid_ref:.6e}; vehicle {zv:.6e} m vs {zv_ref:.6e}"
    );
    assert!(
        (mid / mid_ref - 1.0).abs() < 0.01,
        "midspan {mid:.6e} vs {mid_ref:.6e}"
    );
    assert!(
        (zv / zv_ref - 1.0).abs() < 0.01,
        "vehicle {zv:.6e} vs {zv_ref:.6e}"
    );
    // Sanity: the static midspan deflection under the vehicle's weight is 5750·9.81·25³/(48 EI) ≈ 2.4 mm.
    assert!(mid > 0.002 && mid < 0.004, "{mid}");
}

#[test]
fn vehicle1_static_wheel_loads_match_table_1() {
    let v = vehicle(VEHICLE1);
    let loads: Vec<f64> = v.vertical_contacts().map(|(_, c)| c.static_force).collect();
    for (i, expect) in [19.620e3, 17.1675e3, 19.620e3, 17.1675e3]
        .iter()
        .enumerate()
    {
        assert!(
            (loads[i] - expect).abs() < 1e-6,
            "wheel {}: {} N",
            i + 1,
            loads[i]
        );
    }
    assert!((v.total_mass - 7500.0).abs() < 1e-9);
    // Mass, damping and stiffness are symmetric.
    let n = v.n_dof;
    for i in 0..n {
        for j in 0..n {
            assert_eq!(v.stiffness[i * n + j], v.stiffness[j * n + i]);
            assert_eq!(v.damping[i * n + j], v.damping[j * n + i]);
        }
    }
}

#[test]
fn steady_side_force_shifts_load_by_fs_h_over_b() {
    let v = vehicle(VEHICLE1);
    let fs = 10e3;
    let f = v.static_contact_forces(&AeroLoads {
        side: fs,
        ..Default::default()
    });
    let (l1, l2, h, b) = (2.6, 3.0, 1.0, 1.1);
    let (zl, zw) = (f[0] + f[1], f[2] + f[3]);
    assert!(
        ((zl - zw) - fs * h / b).abs() < 1e-6 * fs,
        "ΔF_Z = {} vs {}",
        zl - zw,
        fs * h / b
    );
    assert!(((zl + zw) - 7500.0 * 9.81).abs() < 1e-6);
    let (front, rear) = (f[4] + f[6], f[5] + f[7]);
    assert!(
        (front - fs * l2 / (l1 + l2)).abs() < 1e-6 * fs,
        "front lateral {front}"
    );
    assert!(
        (rear - fs * l1 / (l1 + l2)).abs() < 1e-6 * fs,
        "rear lateral {rear}"
    );
}

struct SteadySide(f64);
impl Forcing for SteadySide {
    fn vehicle(&self, _: usize, _: f64, _: f64) -> AeroLoads {
        AeroLoads {
            side: self.0,
            ..Default::default()
        }
    }
}

#[test]
fn thirteen_dof_crossing_symmetry_and_settled_side_force() {
    let v = vehicle(VEHICLE1);
    let bridge = beam::simply_supported(60.0, 5e10, 2e4, 8, 0.01, 241);
    // Equal tracks with a bump: no roll, sway or yaw may appear.
    let s: Vec<f64> = (0..=200).map(|i| -50.0 + i as f64).collect();
    let z: Vec<f64> = s
        .iter()
        .map(|&x| {
            if (10.0..11.0).contains(&x) {
                0.02 * (PI * (x - 10.0)).sin()
            } else {
                0.0
            }
        })
        .collect();
    let mut crossing = Crossing {
        bridge: &bridge,
        girder: 0,
        lane_offset: 2.0,
        westbound: false,
        vehicle: &v,
        speed: 20.0,
        start_s: -30.0,
        end_s: 90.0,
        road: Road::Table {
            s: &s,
            windward: &z,
            leeward: &z,
            patch_m: 0.0,
        },
        probes: &[30.0],
        aeroelastic: None,
        initial_modes: None,
        settings: SolverSettings::default(),
    };
    // Torsion-free beam modes: the deck under both tracks moves alike.
    let mut h = History::default();
    let r = simulate(&crossing, &NoForcing, Some(&mut h)).expect("simulate");
    for i in 1..=4 {
        let fy = h.column(&format!("fy_{i}")).unwrap();
        assert!(
            fy.iter().all(|f| f.abs() < 1e-6),
            "lateral force of wheel {i}"
        );
    }
    let (f1, f3) = (h.column("fz_1").unwrap(), h.column("fz_3").unwrap());
    assert!(
        f1.iter().zip(&f3).all(|(a, b)| (a - b).abs() < 1e-6),
        "leeward and windward front loads differ"
    );
    assert!(
        f1.iter().any(|f| (f - 19.62e3).abs() > 100.0),
        "the bump and the bridge must excite the vehicle"
    );
    assert!(r.crossing.eta_o.unwrap().value.abs() < 1e-9);
    // A steady side force on a flat road settles at the static load transfer.
    crossing.road = Road::Flat;
    // The sway–roll motion is lightly damped (it rings for tens of seconds): settle for 70 s.
    crossing.start_s = -1420.0;
    crossing.end_s = -20.0;
    let fs = 8e3;
    let r = simulate(&crossing, &SteadySide(fs), None).expect("simulate");
    let expect = (fs * 1.0 / 1.1) / (7500.0 * 9.81);
    // The force is applied suddenly at t = 0: the maximum includes the dynamic overshoot, bounded by 2×.
    assert!(
        r.crossing.eta_o.unwrap().value > expect * 0.99
            && r.crossing.eta_o.unwrap().value < 2.0 * expect,
        "η_o {} vs static {expect}",
        r.crossing.eta_o.unwrap().value
    );
    let mut h = History::default();
    simulate(&crossing, &SteadySide(fs), Some(&mut h)).expect("simulate");
    let eta = h.column("eta_o").unwrap();
    assert!(
        (eta[eta.len() - 1] / expect - 1.0).abs() < 1e-3,
        "settled η_o {} vs {expect}",
        eta[eta.len() - 1]
    );
    let eta_s = h.column("eta_s").unwrap();
    assert!((eta_s[10] - fs / (0.7 * 7500.0 * 9.81)).abs() < 1e-9);
}

#[test]
fn halving_the_step_barely_changes_the_response() {
    let v = vehicle(VEHICLE1);
    let bridge = beam::simply_supported(60.0, 5e10, 2e4, 8, 0.01, 241);
    let s: Vec<f64> = (0..=400).map(|i| -100.0 + 0.5 * i as f64).collect();
    let z: Vec<f64> = s
        .iter()
        .map(|&x| 0.004 * (0.3 * x).sin() + 0.002 * (1.1 * x).cos())
        .collect();
    let zl: Vec<f64> = s.iter().map(|&x| 0.004 * (0.3 * x + 0.2).sin()).collect();
    let run = |dt: f64| {
        let c = Crossing {
            bridge: &bridge,
            girder: 0,
            lane_offset: 2.0,
            westbound: false,
            vehicle: &v,
            speed: 22.0,
            start_s: -80.0,
            end_s: 80.0,
            road: Road::Table {
                s: &s,
                windward: &z,
                leeward: &zl,
                patch_m: 0.0,
            },
            probes: &[],
            aeroelastic: None,
            initial_modes: None,
            settings: SolverSettings {
                dt_s: dt,
                ..Default::default()
            },
        };
        simulate(&c, &SteadySide(5e3), None).expect("simulate")
    };
    let (a, b) = (run(0.01), run(0.005));
    eprintln!(
        "Δt 0.01 vs 0.005: η_o {} / {}, η_y {} / {}",
        a.crossing.eta_o.unwrap().value,
        b.crossing.eta_o.unwrap().value,
        a.crossing.eta_y.unwrap().value,
        b.crossing.eta_y.unwrap().value
    );
    for (x, y, name) in [
        (a.crossing.eta_o, b.crossing.eta_o, "η_o"),
        (a.crossing.eta_y, b.crossing.eta_y, "η_y"),
        (a.crossing.eta_g, b.crossing.eta_g, "η_G"),
    ] {
        let (x, y) = (x.unwrap(), y.unwrap());
        assert!(
            (x.value / y.value - 1.0).abs() < 0.01,
            "{name}: {} (Δt = 0.01) vs {} (Δt = 0.005)",
            x.value,
            y.value
        );
    }
}

#[test]
fn modal_files_round_trip() {
    let m = beam::simply_supported(25.0, 1e9, 2000.0, 4, 0.02, 21);
    let back = native::from_json("m.json", &native::to_json(&m)).unwrap();
    assert_eq!(back, m);
    assert!(native::from_json(
        "bad.json",
        "{\"format\": \"other\", \"name\": \"x\", \"girders\": [], \"modes\": []}"
    )
    .unwrap_err()
    .to_string()
    .starts_with("bad.json: format:"));
    // An MDyn folder written from the same beam reads back to the same model.
    let x = &m.girders[0].x;
    let nodes: String = x
        .iter()
        .enumerate()
        .map(|(i, xi)| format!("{} {xi} 0.0 0.0\n", 1001 + i))
        .collect();
    let beams: String = (0..x.len() - 1)
        .map(|i| {
            format!(
                "{} {} {} {} 1\n",
                1 + i,
                x[i + 1] - x[i],
                1001 + i,
                1002 + i
            )
        })
        .collect();
    let vehicle_beams: String = (0..x.len() - 1)
        .map(|i| format!("{} 1.5\n", 1 + i))
        .collect();
    let freqs: String = m
        .modes
        .iter()
        .map(|md| format!("{} {}\n", md.frequency_hz, md.damping * 100.0))
        .collect();
    let mut modal = String::new();
    for n in 0..m.n_modes() {
        for j in 0..x.len() {
            let s = &m.shapes[0][(n * x.len() + j) * 3..(n * x.len() + j) * 3 + 3];
            modal.push_str(&format!("0 {} {} {} 0 0\n", s[0], s[1], s[2]));
        }
    }
    let texts = mdyn::MdynTexts {
        nodes: &nodes,
        modal: &modal,
        frequencies: &freqs,
        beams: &beams,
        vehicle_beams: &vehicle_beams,
    };
    let read = mdyn::parse(&texts, "beam").unwrap();
    assert_eq!(read.girders[0].x, m.girders[0].x);
    for (a, b) in read.shapes[0].iter().zip(&m.shapes[0]) {
        assert!((a - b).abs() < 1e-12 * b.abs().max(1.0));
    }
    for (a, b) in read.modes.iter().zip(&m.modes) {
        assert!(
            (a.frequency_hz - b.frequency_hz).abs() < 1e-12
                && (a.damping - b.damping).abs() < 1e-12
        );
    }
    // A short modal file is refused with the file and line.
    let short: String = modal.lines().take(30).map(|l| format!("{l}\n")).collect();
    let e = mdyn::parse(
        &mdyn::MdynTexts {
            modal: &short,
            ..texts
        },
        "beam",
    )
    .unwrap_err();
    assert!(e.to_string().starts_with("ModalInformation.txt:30:"), "{e}");
}
