//! The campaign job pipeline on the paper campaign with a synthetic two-girder modal model (sine modes
//! in each plane; the reference FE model has its own tests): wind and road from seeds, deck loads,
//! vehicle aerodynamics, accident ratios.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use wvbi_core::job::{self, Job, Scenario};
use wvbi_core::modal::{native, Girder, ModalModel, Mode};
use wvbi_core::solver::History;
use wvbi_core::{Campaign, CampaignSources};

/// Sine modes on a 1287 m line for both girders: six lateral (from 0.5 Hz), six vertical (from 0.77 Hz)
/// and six torsional (from 1.6 Hz) modes per girder, each non-zero on its own girder only, unit modal
/// mass for 40 t/m (torsion: 600 t·m²/m).
fn synthetic_modes() -> ModalModel {
    let l = 1287.0;
    let nodes = 430;
    let x: Vec<f64> = (0..nodes)
        .map(|i| l * i as f64 / (nodes - 1) as f64)
        .collect();
    let families = [(0usize, 0.5, 40e3), (1, 0.77, 40e3), (2, 1.6, 600e3)];
    let mut modes = Vec::new();
    let mut owners = Vec::new();
    for owner in 0..2 {
        for &(kind, f0, mass) in &families {
            for k in 1..=6 {
                modes.push(Mode {
                    frequency_hz: f0 * (k as f64).powf(1.2),
                    damping: 0.01,
                });
                owners.push((owner, kind, mass, k));
            }
        }
    }
    let shapes = (0..2)
        .map(|g| {
            let mut sh = Vec::with_capacity(owners.len() * nodes * 3);
            for &(owner, kind, mass, k) in &owners {
                let amp = (2.0 / (mass * l)).sqrt();
                for &xi in &x {
                    let mut row = [0.0; 3];
                    if owner == g {
                        row[kind] = amp * (k as f64 * std::f64::consts::PI * xi / l).sin();
                    }
                    sh.extend_from_slice(&row);
                }
            }
            sh
        })
        .collect();
    ModalModel {
        name: "synthetic".into(),
        girders: vec![
            Girder {
                name: "south".into(),
                y: -7.0,
                x: x.clone(),
            },
            Girder {
                name: "north".into(),
                y: 7.0,
                x,
            },
        ],
        modes,
        shapes,
        supports: Vec::new(),
    }
}

fn campaign() -> Campaign {
    let mut src = CampaignSources::embedded_paper();
    src.campaign_text = src.campaign_text.replace(
        "# modal_model = \"orwell-modes.json\"",
        "modal_model = \"synthetic.json\"",
    );
    src.tables
        .push(("synthetic.json".into(), native::to_json(&synthetic_modes())));
    src.build().expect("campaign")
}

fn run(
    c: &Campaign,
    beta: f64,
    lane: u32,
    u3s: f64,
    mph: f64,
    record: u64,
    history: Option<&mut History>,
) -> wvbi_core::solver::JobResult {
    let modal = job::campaign_modal_model(c).expect("modal");
    let model = job::wind_model(c, beta, u3s).expect("wind model");
    let speed = mph * 0.447_04;
    let inputs = job::record_inputs(
        c,
        &model,
        &modal,
        beta,
        u3s,
        record,
        job::samples_for(c, speed),
    );
    let veh = c.vehicle("vehicle1").unwrap();
    let road = job::road_record(c, c.spec.numerics.kernels, veh.model.track_distance, record);
    let j = Job {
        scenario: Scenario {
            beta_deg: beta,
            lane,
            u3s,
            vehicle: "vehicle1".into(),
        },
        record,
        speed,
    };
    job::simulate(c, &modal, &j, &inputs, &road, &[614.0], history).expect("simulate")
}

#[test]
fn paper_case_runs_and_wind_drives_the_ratios() {
    let c = campaign();
    assert_eq!(c.vehicles.len(), 2);
    let mut h = History::default();
    let r = run(&c, 110.0, 4, 28.16, 50.0, 0, Some(&mut h));
    let eg = r.deck.eta_g.unwrap();
    assert!(eg.value.is_finite() && eg.value > 0.1, "η_G {eg:?}");
    // 50 mph over 250 + 1287 + 50 m.
    assert_eq!(
        r.steps,
        ((1587.0 / (50.0 * 0.447_04)) / 0.01f64).floor() as usize + 1
    );
    // The side force grows from zero on the approach ramp and the maximum happens on the deck.
    let es = r.deck.eta_s.unwrap();
    assert!(
        es.x_m > 0.0 && es.x_m < 1287.0,
        "η_s maximum at x = {}",
        es.x_m
    );
    let eta_s = h.column("eta_s").unwrap();
    assert!(
        eta_s[0].abs() < 1e-12,
        "no wind on the vehicle at t = 0: {}",
        eta_s[0]
    );
    // Stronger wind, larger ratios (same record).
    let strong = run(&c, 110.0, 4, 39.27, 50.0, 0, None);
    assert!(strong.deck.eta_g.unwrap().value > eg.value);
    // The deck reading never exceeds the whole crossing's.
    for (d, w) in r.deck.etas().iter().zip(r.crossing.etas()) {
        assert!(d.unwrap().value <= w.unwrap().value);
    }
    // Deterministic.
    let again = run(&c, 110.0, 4, 28.16, 50.0, 0, None);
    assert_eq!(again, r);
}

#[test]
fn westbound_lane_and_symmetric_case_run() {
    let c = campaign();
    // β = 70° in Lane 1 (westbound, mirrored record of 110°) and β = 90° in Lane 1.
    for (beta, lane) in [(70.0, 1), (90.0, 1), (90.0, 4)] {
        let r = run(&c, beta, lane, 28.16, 40.0, 1, None);
        let e = r.deck.eta_g.unwrap();
        assert!(
            e.value.is_finite() && e.value > 0.05,
            "β {beta} lane {lane}: {e:?}"
        );
        assert!(e.x_m >= -300.0 && e.x_m <= 1600.0);
    }
}

#[test]
fn halving_dt_changes_eta_by_less_than_one_percent() {
    let c = campaign();
    let mut fine_src = CampaignSources::embedded_paper();
    fine_src.campaign_text = fine_src
        .campaign_text
        .replace(
            "# modal_model = \"orwell-modes.json\"",
            "modal_model = \"synthetic.json\"",
        )
        .replace(
            "[solver]                    # paper §3.5, docs/physics.md §3–7\ndt_s = 0.01",
            "[solver]\ndt_s = 0.005",
        );
    fine_src
        .tables
        .push(("synthetic.json".into(), native::to_json(&synthetic_modes())));
    let fine = fine_src.build().unwrap();
    assert_eq!(fine.spec.solver.dt_s, 0.005);
    let a = run(&c, 110.0, 4, 34.13, 50.0, 2, None);
    let b = run(&fine, 110.0, 4, 34.13, 50.0, 2, None);
    for (x, y, n) in [
        (a.deck.eta_o, b.deck.eta_o, "η_o"),
        (a.deck.eta_s, b.deck.eta_s, "η_s"),
        (a.deck.eta_y, b.deck.eta_y, "η_y"),
        (a.deck.eta_g, b.deck.eta_g, "η_G"),
    ] {
        let (x, y) = (x.unwrap().value, y.unwrap().value);
        eprintln!(
            "{n}: Δt 0.01 → {x:.5}, Δt 0.005 → {y:.5} ({:+.3} %)",
            (x / y - 1.0) * 100.0
        );
        assert!((x / y - 1.0).abs() < 0.01, "{n}: {x} vs {y}");
    }
}

/// Deck loads projected only on the modes of the lanes a case angle runs (what a worker builds) are
/// bit for bit the full projection's on those modes, give the same job result, and refuse a job on a
/// girder whose modes were not projected.
#[test]
fn deck_loads_of_the_case_modes_match_the_full_projection() {
    let c = campaign();
    let modal = job::campaign_modal_model(&c).expect("modal");
    let (beta, u3s, mph) = (110.0, 28.16, 60.0);
    let speed = mph * 0.447_04;
    let samples = job::samples_for(&c, speed);
    let model = job::wind_model(&c, beta, u3s).expect("wind model");
    let full = job::record_inputs(&c, &model, &modal, beta, u3s, 1, samples);
    // The paper matrix runs β = 110° on Lane 4 only: the synthetic model's modes are split 18/18
    // between its girders (those under the campaign's mode cap kept), so half of them are projected.
    let modes = job::case_modes(&c, &modal, beta);
    let g4 = job::lane_girder(&c, &modal, 4).unwrap();
    assert_eq!(modes, job::girder_modes(&modal, g4));
    assert_eq!(modes.len() * 2, modal.n_modes());
    assert!(modes.len() >= 6, "{modes:?}");
    let part = job::inputs_from_wind(
        &c,
        &model,
        &modal,
        full.wind.clone(),
        beta,
        samples,
        full.record_seed,
        &modes,
    );
    assert_eq!(part.deck.modes, modes);
    assert_eq!(full.deck.samples(), part.deck.samples());
    assert_eq!(
        (
            &full.deck.mean,
            &full.deck.c_ae,
            &full.deck.k_ae,
            &full.deck.q_static
        ),
        (
            &part.deck.mean,
            &part.deck.c_ae,
            &part.deck.k_ae,
            &part.deck.q_static
        )
    );
    let nm = modal.n_modes();
    for t in [0, 1, 777, samples - 1] {
        for (i, &n) in modes.iter().enumerate() {
            assert_eq!(
                full.deck.series[t * nm + n].to_bits(),
                part.deck.series[t * modes.len() + i].to_bits(),
                "sample {t}, mode {n}"
            );
        }
    }
    let veh = c.vehicle("vehicle1").unwrap();
    let road = job::road_record(&c, c.spec.numerics.kernels, veh.model.track_distance, 1);
    let mut j = Job {
        scenario: Scenario {
            beta_deg: beta,
            lane: 4,
            u3s,
            vehicle: "vehicle1".into(),
        },
        record: 1,
        speed,
    };
    let a = job::simulate(&c, &modal, &j, &full, &road, &[], None).unwrap();
    let b = job::simulate(&c, &modal, &j, &part, &road, &[], None).unwrap();
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
    // Lane 1 runs on the other girder, whose modes were not projected.
    j.scenario.lane = 1;
    let e = job::simulate(&c, &modal, &j, &part, &road, &[], None).unwrap_err();
    assert!(e.to_string().contains("lane: 1 at β = 110°"), "{e}");
}

/// Results the solver computes pass the coordinator's result rules in both directions, and each rule
/// refuses the result a dishonest or broken worker would send.
#[test]
fn honest_results_pass_the_result_rules_and_each_mutation_is_refused() {
    use wvbi_core::result_rules::{Reported, ResultRules};
    use wvbi_core::solver::AccidentMode;
    let c = campaign();
    let modal = job::campaign_modal_model(&c).unwrap();
    let rules = ResultRules::of(&c, &modal);
    let speed = 40.0 * 0.447_04;
    let mut honest = Vec::new();
    for (beta, lane) in [(110.0, 4), (70.0, 1)] {
        let r = run(&c, beta, lane, 28.16, 40.0, 1, None);
        let rep = Reported {
            crossing: r.crossing,
            deck: r.deck,
            steps: r.steps as u64,
        };
        assert_eq!(rules.check(lane, speed, &rep), Ok(()), "lane {lane}");
        honest.push((lane, rep));
    }
    // The no-op answer passes too.
    for lane in [1, 4] {
        let p = rules.plausible(lane, speed).unwrap();
        assert_eq!(rules.check(lane, speed, &p), Ok(()));
    }
    let (lane, good) = honest[0];
    let refused = |f: &dyn Fn(&mut Reported)| {
        let mut r = good;
        f(&mut r);
        rules.check(lane, speed, &r).map_err(|e| e.reason)
    };
    assert_eq!(refused(&|r| r.deck.eta_s = None), Err("missing"));
    assert_eq!(
        refused(&|r| r.crossing = wvbi_core::solver::Maxima::NONE),
        Err("missing")
    );
    assert_eq!(
        refused(&|r| r.crossing.eta_y.as_mut().unwrap().time_s = f64::NAN),
        Err("not_finite")
    );
    assert_eq!(
        refused(&|r| r.crossing.eta_s.as_mut().unwrap().value = -0.5),
        Err("negative")
    );
    let huge = |r: &mut Reported| {
        for m in [&mut r.crossing, &mut r.deck] {
            m.eta_o.as_mut().unwrap().value = 1e300;
            m.eta_g = m.eta_o;
            m.governing = Some(AccidentMode::Overturning);
        }
    };
    assert_eq!(refused(&huge), Err("out_of_bound"));
    assert_eq!(refused(&|r| r.steps += 1), Err("steps"));
    assert_eq!(refused(&|r| r.steps = 0), Err("steps"));
    let end_t = (good.steps - 1) as f64 * 0.01;
    assert_eq!(
        refused(&|r| r.crossing.eta_o.as_mut().unwrap().time_s = end_t + 0.01),
        Err("time")
    );
    assert_eq!(
        refused(&|r| r.deck.eta_o.as_mut().unwrap().time_s = -0.01),
        Err("time")
    );
    assert_eq!(
        refused(&|r| r.deck.eta_o.as_mut().unwrap().x_m = 1287.0 + 51.0),
        Err("position")
    );
    // η_G not the largest, or the mode not the largest's.
    assert_eq!(
        refused(&|r| r.crossing.eta_g.as_mut().unwrap().value *= 0.5),
        Err("governing")
    );
    let wrong_mode = match good.deck.governing {
        Some(AccidentMode::Yawing) => AccidentMode::SideSlip,
        _ => AccidentMode::Yawing,
    };
    assert_eq!(
        refused(&|r| r.deck.governing = Some(wrong_mode)),
        Err("governing")
    );
    // A deck maximum above the whole crossing's (both readings self-consistent).
    let deck_above = |r: &mut Reported| {
        r.deck = r.crossing;
        let m = r.deck.eta_g.unwrap();
        for e in [&mut r.deck.eta_o, &mut r.deck.eta_s, &mut r.deck.eta_y] {
            let e = e.as_mut().unwrap();
            if e.value == m.value {
                e.value *= 1.01;
            }
        }
        let g = r.deck.etas()[..3].iter().map(|e| e.unwrap()).fold(
            None::<wvbi_core::solver::Maximum>,
            |b, e| match b {
                Some(b) if b.value >= e.value => Some(b),
                _ => Some(e),
            },
        );
        r.deck.eta_g = g;
    };
    assert_eq!(refused(&deck_above), Err("deck_above_crossing"));
    assert_eq!(
        rules.check(9, speed, &good).map_err(|e| e.reason),
        Err("lane")
    );
}
