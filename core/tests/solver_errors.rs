//! The coupled solver's failures are errors in release builds too (bad inputs, factorisations that
//! fail), and its plan–step–observe API sees every state once.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use wvbi_core::modal::{beam, ModalModel};
use wvbi_core::solver::{
    simulate, Aeroelastic, CoupledSystem, Crossing, Factorisation, History, NoForcing, Observer,
    Road, SolverError, SolverSettings, StepView,
};
use wvbi_core::vehicle::{VehicleFile, VehicleModel};

const VEHICLE1: &str = include_str!("../../examples/vehicles/vehicle1.toml");
const SPRUNG: &str = include_str!("../../examples/vehicles/sprung_mass.toml");

fn vehicle(text: &str) -> VehicleModel {
    VehicleFile::parse("vehicle.toml", text)
        .expect("vehicle parses")
        .model()
}

fn bridge() -> ModalModel {
    beam::simply_supported(60.0, 5e10, 2e4, 8, 0.01, 241)
}

fn crossing<'a>(b: &'a ModalModel, v: &'a VehicleModel) -> Crossing<'a> {
    Crossing {
        bridge: b,
        girder: 0,
        lane_offset: 0.0,
        westbound: false,
        vehicle: v,
        speed: 20.0,
        start_s: -10.0,
        end_s: 70.0,
        road: Road::Flat,
        probes: &[30.0],
        aeroelastic: None,
        initial_modes: None,
        settings: SolverSettings::default(),
    }
}

fn invalid_what(e: SolverError) -> &'static str {
    match e {
        SolverError::InvalidInput { what, .. } => what,
        other => panic!("expected an invalid input, got {other}"),
    }
}

#[test]
fn bad_inputs_are_refused_when_planning() {
    let (b, v) = (bridge(), vehicle(VEHICLE1));
    let mut c = crossing(&b, &v);
    c.settings.dt_s = 0.0;
    assert_eq!(
        invalid_what(CoupledSystem::new(&c).err().expect("dt 0")),
        "solver.dt_s"
    );
    c.settings.dt_s = 0.01;
    c.girder = 1;
    assert_eq!(
        invalid_what(simulate(&c, &NoForcing, None).expect_err("girder")),
        "girder index"
    );
    c.girder = 0;
    c.lane_offset = f64::NAN;
    let e = simulate(&c, &NoForcing, None).expect_err("nan");
    assert!(e.to_string().contains("lane offset"), "{e}");
    c.lane_offset = 0.0;
    c.speed = 0.0;
    assert_eq!(
        invalid_what(simulate(&c, &NoForcing, None).expect_err("speed")),
        "crossing speed"
    );
    c.speed = 20.0;
    c.settings.newmark_beta = 0.0;
    assert_eq!(
        invalid_what(simulate(&c, &NoForcing, None).expect_err("beta")),
        "solver.newmark_beta"
    );
    c.settings.newmark_beta = 0.25;
    let short = [0.0; 3];
    c.initial_modes = Some(&short);
    assert_eq!(
        invalid_what(simulate(&c, &NoForcing, None).expect_err("q0")),
        "initial modes"
    );
}

#[test]
fn a_vehicle_that_is_not_positive_definite_is_refused() {
    let b = bridge();
    let mut v = vehicle(VEHICLE1);
    v.mass[0] = -1e9;
    let c = crossing(&b, &v);
    let e = simulate(&c, &NoForcing, None).expect_err("negative mass");
    assert_eq!(
        e,
        SolverError::PlanNotPositiveDefinite {
            which: Factorisation::VehicleBody
        }
    );
    assert!(e.to_string().contains("vehicle body block"), "{e}");
}

#[test]
fn a_contact_matrix_that_fails_in_the_time_loop_is_an_error() {
    // A negative aeroelastic stiffness makes the bridge's effective diagonal negative: W⁻¹ + G loses
    // positive definiteness as soon as the wheel reaches the deck.
    let (b, v) = (bridge(), vehicle(SPRUNG));
    let n = b.n_modes();
    let s = SolverSettings::default();
    let a0 = 1.0 / (s.newmark_beta * s.dt_s * s.dt_s);
    let a1 = s.newmark_gamma / (s.newmark_beta * s.dt_s);
    let mut k_ae = vec![0.0; n * n];
    for i in 0..n {
        let w = b.omega(i);
        // Effective diagonal ≈ −1e-3: the bridge flexibility at the wheel is large and negative.
        k_ae[i * n + i] = -(w * w + a1 * 2.0 * b.modes[i].damping * w + a0) - 1e-3;
    }
    let c_ae = vec![0.0; n * n];
    let mut c = crossing(&b, &v);
    c.aeroelastic = Some(Aeroelastic {
        damping: &c_ae,
        stiffness: &k_ae,
        threshold: 0.1,
    });
    let mut sys = CoupledSystem::new(&c).expect("plans");
    let mut last = 0;
    let e = loop {
        match sys.step(&NoForcing) {
            Ok(Some(view)) => last = view.step,
            Ok(None) => panic!("the crossing must fail"),
            Err(e) => break e,
        }
    };
    match &e {
        SolverError::NotPositiveDefinite {
            which: Factorisation::ContactGroup { group: 0 },
            step,
            time_s,
        } => {
            // The wheel starts 10 m before the deck at 20 m/s: the first step on the deck is 51.
            assert_eq!(*step, last + 1);
            assert_eq!(*step, 51);
            assert!((time_s - 0.51).abs() < 1e-12);
        }
        other => panic!("expected a contact matrix failure, got {other}"),
    }
    // A failed system stays failed.
    assert_eq!(sys.step(&NoForcing).err(), Some(e));
}

#[derive(Default)]
struct Count {
    steps: Vec<usize>,
}

impl Observer for Count {
    fn observe(&mut self, s: &StepView) {
        self.steps.push(s.step);
    }
}

#[test]
fn every_state_is_observed_once_and_the_loop_ends() {
    let (b, v) = (bridge(), vehicle(VEHICLE1));
    let c = crossing(&b, &v);
    let mut sys = CoupledSystem::new(&c).expect("plans");
    assert!(sys.has_accident_ratios());
    assert!(sys.view().is_none());
    let mut count = Count::default();
    while let Some(view) = sys.step(&NoForcing).expect("steps") {
        count.observe(&view);
    }
    let dims = sys.dimensions();
    assert_eq!(count.steps, (0..dims.steps).collect::<Vec<_>>());
    assert!(sys.is_finished());
    assert!(sys.step(&NoForcing).expect("ended").is_none());
    let mut h = History::default();
    let r = simulate(&c, &NoForcing, Some(&mut h)).expect("simulates");
    assert_eq!(h.rows(), dims.steps);
    assert_eq!(r.steps, dims.steps);
    let last = sys.view().expect("last state");
    assert_eq!(h.column("t").expect("t").last(), Some(&last.time_s));
    assert_eq!(
        h.column("uz_at_30").expect("probe").last(),
        Some(&last.probe(0).0)
    );
}
