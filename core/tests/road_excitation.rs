//! Road excitation and moving-contact kinematics against an independent reference (docs/solver.md,
//! "Road excitation" and "Moving-contact kinematics").
//!
//! The reference integrates the same beam–quarter-car model with classical RK4 on a fine step, written
//! out here from the equations (analytic sine modes, exact patch averages of the piecewise-linear road),
//! with the step boundaries placed on every corner of the road the tyre sees, so that the ramps are
//! resolved exactly. It shares no code with the solver's Newmark scheme.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::f64::consts::PI;

use wvbi_core::modal::beam;
use wvbi_core::solver::{simulate, Crossing, History, NoForcing, Road, RoadRate, SolverSettings};
use wvbi_core::vehicle::{VehicleFile, VehicleModel};

/// The beam of the case: 40 m, EI = 6.98e10 N·m², 18.5 t/m, 7 modes, 0.5 % damping.
const L: f64 = 40.0;
const EI: f64 = 6.98e10;
const MBAR: f64 = 18.5e3;
const MODES: usize = 7;
const ZETA: f64 = 0.005;
/// The quarter car: 18.5 t on 730 kN/m; g as the solver's vehicle files use it.
const MV: f64 = 18.5e3;
const KV: f64 = 730e3;
const G: f64 = 9.81;

/// A 1 m long, 4 cm deep dip with 1 cm ramps starting at x = 15 m.
const DIP_X: [f64; 6] = [0.0, 15.0, 15.01, 16.0, 16.01, 40.0];
const DIP_Z: [f64; 6] = [0.0, 0.0, -0.04, -0.04, 0.0, 0.0];

fn quarter_car(c_kn_s_m: f64) -> VehicleModel {
    let text = format!(
        "name = \"qc\"\n[quarter_car]\nsprung_mass_kg = {MV}\nsuspension_stiffness_kn_m = {}\n\
         suspension_damping_kn_s_m = {c_kn_s_m}\n",
        KV / 1e3
    );
    VehicleFile::parse("qc.toml", &text).unwrap().model()
}

/// A piecewise-linear road (held at its end values) as a tyre with a patch of `patch` metres sees
/// it: the patch mean and its derivative, from the closed-form antiderivative.
struct RefRoad {
    x: Vec<f64>,
    z: Vec<f64>,
    /// ∫ from x[0] to x[i].
    area: Vec<f64>,
    patch: f64,
}

impl RefRoad {
    fn new(x: &[f64], z: &[f64], patch: f64) -> Self {
        let mut area = vec![0.0];
        for i in 1..x.len() {
            area.push(area[i - 1] + 0.5 * (z[i - 1] + z[i]) * (x[i] - x[i - 1]));
        }
        RefRoad {
            x: x.to_vec(),
            z: z.to_vec(),
            area,
            patch,
        }
    }

    /// The segment that holds `at` (n − 1 before the first row, n beyond the last): the formulas
    /// below evaluate that segment's polynomial at u, so that a step that ends on a corner uses the
    /// polynomial of its own interval whatever the rounding of u.
    fn segment(&self, at: f64) -> usize {
        let n = self.x.len();
        if at < self.x[0] {
            n - 1
        } else if at >= self.x[n - 1] {
            n
        } else {
            (0..n - 1).rev().find(|&i| self.x[i] <= at).unwrap()
        }
    }

    fn point(&self, u: f64, seg: usize) -> (f64, f64) {
        let n = self.x.len();
        match seg {
            i if i == n - 1 => (self.z[0], 0.0),
            i if i == n => (self.z[n - 1], 0.0),
            i => {
                let s = (self.z[i + 1] - self.z[i]) / (self.x[i + 1] - self.x[i]);
                (self.z[i] + s * (u - self.x[i]), s)
            }
        }
    }

    fn antiderivative(&self, u: f64, seg: usize) -> f64 {
        let n = self.x.len();
        match seg {
            i if i == n - 1 => self.z[0] * (u - self.x[0]),
            i if i == n => self.area[n - 1] + self.z[n - 1] * (u - self.x[n - 1]),
            i => {
                let d = u - self.x[i];
                let s = (self.z[i + 1] - self.z[i]) / (self.x[i + 1] - self.x[i]);
                self.area[i] + self.z[i] * d + 0.5 * s * d * d
            }
        }
    }

    /// (elevation, d/dx) at the contact point u, on the pieces that hold the contact point `mid`
    /// (the middle of the current step interval).
    fn at(&self, u: f64, mid: f64) -> (f64, f64) {
        let h = 0.5 * self.patch;
        if h == 0.0 {
            return self.point(u, self.segment(mid));
        }
        let (sa, sb) = (self.segment(mid - h), self.segment(mid + h));
        (
            (self.antiderivative(u + h, sb) - self.antiderivative(u - h, sa)) / self.patch,
            (self.point(u + h, sb).0 - self.point(u - h, sa).0) / self.patch,
        )
    }

    /// Contact positions where the road the tyre sees has a corner.
    fn corners(&self) -> Vec<f64> {
        let h = 0.5 * self.patch;
        let mut v: Vec<f64> = self.x.iter().flat_map(|&x| [x - h, x + h]).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    }
}

/// What the reference returns: the extreme deck deflection at the probe (most negative, m) and the
/// largest |z| of the car body (m).
#[derive(Debug, Clone, Copy)]
struct Peaks {
    deflection: f64,
    body: f64,
}

/// RK4 of q̈_n + 2ζω_n q̇_n + ω_n² q_n = −(M g + F) φ_n(x), M z̈ = F with
/// F = k (r + u − z) + c (ṙ + u̇ − ż), u = Σ φ_n q_n, u̇ = Σ φ_n q̇_n [+ V Σ φ′_n q_n], x = V t, from
/// x = 0 to x = L, the car starting in static equilibrium and the beam at rest. Step boundaries fall
/// on every corner of the road and on sub-steps of at most `h` seconds between them.
fn reference(road: &RefRoad, c: f64, v: f64, convective: bool, probe: f64, h: f64) -> Peaks {
    let amp = (2.0 / (MBAR * L)).sqrt();
    let om: Vec<f64> = (1..=MODES)
        .map(|j| (j as f64 * PI / L).powi(2) * (EI / MBAR).sqrt())
        .collect();
    let kn: Vec<f64> = (1..=MODES).map(|j| j as f64 * PI / L).collect();
    let n = 2 * MODES + 2;
    let deriv = |t: f64, mid: f64, y: &[f64], out: &mut [f64]| {
        let x = v * t;
        let (mut u, mut ud) = (0.0, 0.0);
        let mut phi = [0.0; MODES];
        for j in 0..MODES {
            phi[j] = amp * (kn[j] * x).sin();
            u += phi[j] * y[j];
            ud += phi[j] * y[MODES + j];
            if convective {
                ud += v * amp * kn[j] * (kn[j] * x).cos() * y[j];
            }
        }
        let (r, slope) = road.at(x, mid);
        let (z, zd) = (y[2 * MODES], y[2 * MODES + 1]);
        let f = KV * (r + u - z) + c * (slope * v + ud - zd);
        for j in 0..MODES {
            out[j] = y[MODES + j];
            out[MODES + j] =
                -2.0 * ZETA * om[j] * y[MODES + j] - om[j] * om[j] * y[j] - (MV * G + f) * phi[j];
        }
        out[2 * MODES] = zd;
        out[2 * MODES + 1] = f / MV;
    };
    let mut times: Vec<f64> = road
        .corners()
        .into_iter()
        .filter(|&x| x > 0.0 && x < L)
        .map(|x| x / v)
        .collect();
    times.insert(0, 0.0);
    times.push(L / v);
    let mut y = vec![0.0; n];
    y[2 * MODES] = road.at(0.0, 0.0).0;
    let mut k = vec![vec![0.0; n]; 4];
    let mut tmp = vec![0.0; n];
    let probe_row: Vec<f64> = (0..MODES).map(|j| amp * (kn[j] * probe).sin()).collect();
    let mut peaks = Peaks {
        deflection: 0.0,
        body: y[2 * MODES].abs(),
    };
    for w in times.windows(2) {
        let steps = ((w[1] - w[0]) / h).ceil().max(1.0) as usize;
        let dt = (w[1] - w[0]) / steps as f64;
        let mid = 0.5 * v * (w[0] + w[1]);
        for i in 0..steps {
            let t = w[0] + i as f64 * dt;
            deriv(t, mid, &y, &mut k[0]);
            for s in 0..n {
                tmp[s] = y[s] + 0.5 * dt * k[0][s];
            }
            deriv(t + 0.5 * dt, mid, &tmp, &mut k[1]);
            for s in 0..n {
                tmp[s] = y[s] + 0.5 * dt * k[1][s];
            }
            deriv(t + 0.5 * dt, mid, &tmp, &mut k[2]);
            for s in 0..n {
                tmp[s] = y[s] + dt * k[2][s];
            }
            deriv(t + dt, mid, &tmp, &mut k[3]);
            for s in 0..n {
                y[s] += dt / 6.0 * (k[0][s] + 2.0 * k[1][s] + 2.0 * k[2][s] + k[3][s]);
            }
            let u: f64 = (0..MODES).map(|j| probe_row[j] * y[j]).sum();
            peaks.deflection = peaks.deflection.min(u);
            peaks.body = peaks.body.max(y[2 * MODES].abs());
        }
    }
    peaks
}

/// The solver on the same case: (most negative deflection at the probe, largest |z| of the body).
fn solver(
    c: f64,
    v: f64,
    road: Road,
    dt: f64,
    road_rate: RoadRate,
    convective: bool,
    probe: f64,
) -> Peaks {
    let bridge = beam::simply_supported(L, EI, MBAR, MODES, ZETA, 201);
    let veh = quarter_car(c / 1e3);
    let probes = [probe];
    let crossing = Crossing {
        bridge: &bridge,
        girder: 0,
        lane_offset: 0.0,
        westbound: false,
        vehicle: &veh,
        speed: v,
        start_s: 0.0,
        end_s: L + 1e-9,
        road,
        probes: &probes,
        aeroelastic: None,
        initial_modes: None,
        settings: SolverSettings {
            dt_s: dt,
            road_rate,
            convective,
            ..Default::default()
        },
    };
    let mut h = History::default();
    simulate(&crossing, &NoForcing, Some(&mut h)).unwrap();
    let uz = h.column(&format!("uz_at_{probe}")).unwrap();
    let z = h.column("z_v").unwrap();
    Peaks {
        deflection: uz.iter().fold(0.0, |a, &u| a.min(u)),
        body: z.iter().fold(0.0, |a, &u| a.max(u.abs())),
    }
}

fn dip(patch: f64) -> Road<'static> {
    Road::Table {
        s: &DIP_X,
        windward: &DIP_Z,
        leeward: &DIP_Z,
        patch_m: patch,
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// The reference at h and h/2 agree to 1e-6: it is converged far below the tolerances tested.
fn converged_reference(road: &RefRoad, c: f64, v: f64, convective: bool, probe: f64) -> Peaks {
    let (a, b) = (
        reference(road, c, v, convective, probe, 2e-5),
        reference(road, c, v, convective, probe, 1e-5),
    );
    assert!(
        rel(a.deflection, b.deflection) < 1e-6 && rel(a.body, b.body) < 1e-6,
        "reference not converged: {a:?} vs {b:?}"
    );
    b
}

#[test]
fn a_short_dip_converges_at_the_campaign_step_with_point_contact() {
    let (c, v) = (10e3, 20.0);
    let reference = converged_reference(&RefRoad::new(&DIP_X, &DIP_Z, 0.0), c, v, true, 20.0);
    let at = |dt, rate| solver(c, v, dip(0.0), dt, rate, true, 20.0).deflection;
    let (d10, d5) = (at(0.01, RoadRate::Step), at(0.005, RoadRate::Step));
    let slope10 = at(0.01, RoadRate::Slope);
    eprintln!(
        "dip, point contact: reference {:.4} mm; step rate {:.4} mm (Δt 0.01), {:.4} mm (0.005); \
         slope rate {:.4} mm (0.01)",
        reference.deflection * 1e3,
        d10 * 1e3,
        d5 * 1e3,
        slope10 * 1e3
    );
    // The physical answer is about 3.9 mm (static 3.5 mm under the car's weight at midspan).
    assert!(reference.deflection < -3.5e-3 && reference.deflection > -4.5e-3);
    assert!(rel(d10, reference.deflection) < 0.02, "Δt 0.01: {d10}");
    assert!(rel(d5, reference.deflection) < 0.005, "Δt 0.005: {d5}");
    // The pointwise slope reading, which samples the 1 cm ramp, is far off at the same step.
    assert!(
        rel(slope10, reference.deflection) > 0.2,
        "slope rate: {slope10}"
    );
}

#[test]
fn a_short_dip_seen_through_the_tyre_patch_matches_the_reference() {
    let (c, v, patch) = (10e3, 20.0, 0.25);
    let reference = converged_reference(&RefRoad::new(&DIP_X, &DIP_Z, patch), c, v, true, 20.0);
    let d10 = solver(c, v, dip(patch), 0.01, RoadRate::Step, true, 20.0).deflection;
    eprintln!(
        "dip, 0.25 m patch: reference {:.4} mm; solver {:.4} mm (Δt 0.01)",
        reference.deflection * 1e3,
        d10 * 1e3
    );
    assert!(rel(d10, reference.deflection) < 0.01, "Δt 0.01: {d10}");
}

#[test]
fn the_convective_deck_velocity_matches_a_reference_that_includes_it() {
    // A stiffly damped car at 40 m/s on a smooth road: the deck's convective velocity V φ′ q is
    // comparable to φ q̇ and moves the body by over 10 %.
    let (c, v) = (100e3, 40.0);
    let flat = RefRoad::new(&[0.0, L], &[0.0, 0.0], 0.0);
    let with = converged_reference(&flat, c, v, true, 20.0);
    let without = reference(&flat, c, v, false, 20.0, 1e-5);
    let got = solver(c, v, Road::Flat, 0.01, RoadRate::Step, true, 20.0);
    let old = solver(c, v, Road::Flat, 0.01, RoadRate::Step, false, 20.0);
    eprintln!(
        "convective: body {:.4} mm (reference with the term {:.4}, without {:.4}; solver without \
         {:.4}); deflection {:.4} mm vs {:.4}",
        got.body * 1e3,
        with.body * 1e3,
        without.body * 1e3,
        old.body * 1e3,
        got.deflection * 1e3,
        with.deflection * 1e3
    );
    assert!(rel(without.body, with.body) > 0.05, "the term must matter");
    assert!(
        rel(got.body, with.body) < 0.01,
        "body {:?} vs {:?}",
        got,
        with
    );
    assert!(rel(got.deflection, with.deflection) < 0.01);
    // And the solver without the term matches the reference without it.
    assert!(rel(old.body, without.body) < 0.01, "{old:?} vs {without:?}");
}
