//! The assessment window of the accident ratios (docs/physics.md §7, `solver.assess`): every crossing
//! yields the maxima over the deck — front axle on the deck to rear axle off it — and over the whole
//! crossing, approach and run-out included, in one pass.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use wvbi_core::modal::beam;
use wvbi_core::solver::{
    simulate, AeroLoads, AssessWindow, Crossing, DeckWindow, Forcing, History, Maxima, Road,
    SolverSettings,
};
use wvbi_core::vehicle::{VehicleFile, VehicleModel};

const VEHICLE1: &str = include_str!("../../examples/vehicles/vehicle1.toml");

fn vehicle1() -> VehicleModel {
    VehicleFile::parse("vehicle1.toml", VEHICLE1)
        .expect("vehicle parses")
        .model()
}

/// A side force of 3 kN that grows to 8 kN between s = 70 m and 80 m, in the run-out of a 60 m deck.
struct GustInTheRunOut;
impl Forcing for GustInTheRunOut {
    fn vehicle(&self, _: usize, _: f64, s: f64) -> AeroLoads {
        AeroLoads {
            side: 3e3 + 5e3 * ((s - 70.0) / 10.0).clamp(0.0, 1.0),
            ..Default::default()
        }
    }
}

fn crossing<'a>(
    bridge: &'a wvbi_core::modal::ModalModel,
    v: &'a VehicleModel,
    start_s: f64,
    end_s: f64,
) -> Crossing<'a> {
    Crossing {
        bridge,
        girder: 0,
        lane_offset: 2.0,
        westbound: false,
        vehicle: v,
        speed: 20.0,
        start_s,
        end_s,
        road: Road::Flat,
        probes: &[],
        aeroelastic: None,
        initial_modes: None,
        settings: SolverSettings::default(),
    }
}

#[test]
fn the_window_runs_from_the_front_axle_on_to_the_rear_axle_off() {
    let v = vehicle1();
    let bridge = beam::simply_supported(60.0, 5e10, 2e4, 8, 0.01, 241);
    let c = crossing(&bridge, &v, -30.0, 90.0);
    let w = DeckWindow::of(&c);
    // Vehicle 1: front wheels 2.6 m ahead of the centroid, rear wheels 3.0 m behind (paper Table 1).
    assert_eq!((w.front_m, w.rear_m, w.deck_len_m), (2.6, -3.0, 60.0));
    assert_eq!(w.s_range(), (-2.6, 63.0));
    assert!(!w.contains(-2.61) && w.contains(-2.6) && w.contains(0.0));
    assert!(w.contains(63.0) && !w.contains(63.01));
}

#[test]
fn a_gust_in_the_run_out_raises_the_crossing_maxima_only() {
    let v = vehicle1();
    let bridge = beam::simply_supported(60.0, 5e10, 2e4, 8, 0.01, 241);
    let c = crossing(&bridge, &v, -30.0, 90.0);
    let mut h = History::default();
    let r = simulate(&c, &GustInTheRunOut, Some(&mut h)).expect("simulate");
    let (deck, whole) = (r.deck, r.crossing);
    let (ds, cs) = (deck.eta_s.unwrap(), whole.eta_s.unwrap());
    let weight = 7500.0 * 9.81;
    eprintln!(
        "η_s: deck {:.5} at x = {:.2} m, crossing {:.5} at x = {:.2} m; η_G deck {:?}, crossing {:?}",
        ds.value, ds.x_m, cs.value, cs.x_m, deck.governing, whole.governing
    );
    // η_s follows the side force: 3 kN on the deck, 8 kN at the end of the run-out.
    assert!(
        (ds.value / (3e3 / (0.7 * weight)) - 1.0).abs() < 0.02,
        "{ds:?}"
    );
    assert!(
        (cs.value / (8e3 / (0.7 * weight)) - 1.0).abs() < 0.02,
        "{cs:?}"
    );
    assert!(cs.x_m > 70.0 && (-2.6..=63.0).contains(&ds.x_m));
    // The deck reading never exceeds the whole crossing's.
    for (d, w) in deck.etas().iter().zip(whole.etas()) {
        assert!(d.unwrap().value <= w.unwrap().value);
    }
    assert!(deck.eta_g.unwrap().value < whole.eta_g.unwrap().value);
    assert_eq!(r.assessed(AssessWindow::Deck), &deck);
    assert_eq!(r.assessed(AssessWindow::Crossing), &whole);
    // The deck maxima are those of the history's states in the window, bit for bit: s = x here
    // (eastbound, the deck starts at x = 0), and the window is s + 2.6 ≥ 0 and s − 3.0 ≤ 60.
    let x = h.column("x_vehicle").unwrap();
    let inside: Vec<bool> = x
        .iter()
        .map(|&s| s + 2.6 >= 0.0 && s - 3.0 <= 60.0)
        .collect();
    let first = inside.iter().position(|&i| i).unwrap();
    let last = inside.iter().rposition(|&i| i).unwrap();
    assert!(
        x[first] >= -2.6 && x[first - 1] < -2.6,
        "opens at s = {}",
        x[first]
    );
    assert!(
        x[last] <= 63.0 && x[last + 1] > 63.0,
        "closes at s = {}",
        x[last]
    );
    let cols = ["eta_o", "eta_s", "eta_y", "eta_g"];
    for ((col, d), w) in cols.into_iter().zip(deck.etas()).zip(whole.etas()) {
        let eta = h.column(col).unwrap();
        let in_window = (first..=last).map(|i| eta[i]).fold(f64::MIN, f64::max);
        assert_eq!(in_window.to_bits(), d.unwrap().value.to_bits(), "{col}");
        let all = eta.iter().copied().fold(f64::MIN, f64::max);
        assert_eq!(all.to_bits(), w.unwrap().value.to_bits(), "{col}");
    }
}

#[test]
fn a_crossing_that_never_reaches_the_deck_has_no_deck_reading() {
    let v = vehicle1();
    let bridge = beam::simply_supported(60.0, 5e10, 2e4, 8, 0.01, 241);
    let c = crossing(&bridge, &v, -200.0, -20.0);
    let r = simulate(&c, &GustInTheRunOut, None).expect("simulate");
    assert_eq!(r.deck, Maxima::NONE);
    assert!(r.crossing.eta_g.unwrap().value > 0.0);
}
