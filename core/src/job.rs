//! One job of a campaign — (scenario, record, driving speed) → [`JobResult`] — as pure functions the
//! worker calls (docs/architecture.md; paper §2 steps 1–3). Inputs are built from seeds: the wind record of the
//! case's wind group, its modal deck loads (computed once per record, shared by every speed and vehicle)
//! and the road record of the vehicle's track separation.
//!
//! Crossings (docs/physics.md §0): the vehicle's centroid starts `approach_m` before the deck in its direction
//! of travel and stops `runout_m` after it; westbound crossings are simulated mirrored onto eastbound
//! ones (travel coordinate s = L − x), which keeps y (north, leeward) and z.

use crate::config::{Campaign, Direction, Kernels};
use crate::loads::deck::{deck_wind_loads_of, DeckAero, DeckWindLoads};
use crate::loads::vehicle::VehicleWind;
use crate::modal::{ModalError, ModalModel};
use crate::road::{RoadGenerator, RoadProfile};
use crate::seeds::{road_record_seed, wind_record_seed};
use crate::solver::{
    simulate as integrate, AeroLoads, Aeroelastic, Crossing, Forcing, History, JobResult, Road,
};
use crate::wind::{reference_speed, Frame, WindField, WindGroup, WindModel};

/// A wind–lane–gust–vehicle case of a campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub beta_deg: f64,
    pub lane: u32,
    /// Nominal 3-s gust U_3s, m/s.
    pub u3s: f64,
    pub vehicle: String,
}

/// One simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    pub scenario: Scenario,
    pub record: u64,
    /// Driving speed, m/s.
    pub speed: f64,
}

/// The wind inputs of one (case angle, gust, record): the record in deck axes and its modal deck loads.
pub struct RecordInputs {
    pub wind: WindField<f32>,
    pub deck: DeckWindLoads,
    pub u_b: f64,
    pub record_seed: u64,
}

/// Length of the path a vehicle drives: approach + deck + run-out, m.
pub fn path_length(c: &Campaign) -> f64 {
    c.spec.road.approach_m + c.bridge.length + c.spec.road.runout_m
}

/// Wind samples needed for crossings at speeds down to `slowest` m/s.
pub fn samples_for(c: &Campaign, slowest: f64) -> usize {
    ((path_length(c) / slowest + 1.0) / c.spec.wind.dt_s).ceil() as usize + 2
}

/// The modal model a campaign uses: `solver.modal_model` when given (a native JSON file or an
/// MDyn/ABAQUS modal folder), the bridge file's FE model otherwise; modes above `solver.mode_cap_hz`
/// (and beyond `solver.max_modes`) dropped. Errors name the modal file (`folder/file` for a folder),
/// or the bridge file whose FE model failed.
pub fn campaign_modal_model(c: &Campaign) -> Result<ModalModel, ModalError> {
    let mut m = campaign_modal_model_untruncated(c)?;
    m.truncate(c.spec.solver.mode_cap_hz, c.spec.solver.max_modes);
    Ok(m)
}

/// [`campaign_modal_model`] before `solver.mode_cap_hz` and `solver.max_modes` drop modes.
pub fn campaign_modal_model_untruncated(c: &Campaign) -> Result<ModalModel, ModalError> {
    if let Some((folder, texts)) = &c.modal_folder {
        let t = crate::modal::mdyn::MdynTexts {
            nodes: &texts[0],
            modal: &texts[1],
            frequencies: &texts[2],
            beams: &texts[3],
            vehicle_beams: &texts[4],
        };
        let name = folder.trim_end_matches('/');
        let short = name.rsplit('/').next().unwrap_or(name);
        let mut m = crate::modal::mdyn::parse(&t, short).map_err(|e| in_folder(name, e))?;
        // The folder's one girder (its vehicle path) is the bridge girder it models: the bridge
        // file's only girder, or `solver.modal_girder`.
        m.girders[0].name = c.modal_folder_girder().to_string();
        return Ok(m);
    }
    Ok(match &c.modal_model_text {
        Some((name, text)) => crate::modal::native::from_json(name, text)?,
        None => {
            let spec = c.bridge.spec.structure.clone().unwrap_or_default();
            crate::modal::fe::reference_modes(&c.bridge, &spec)
                .map_err(|e| ModalError::Bridge {
                    file: c.bridge_file.clone(),
                    source: Box::new(e),
                })?
                .0
        }
    })
}

/// An error of a modal folder's file, named `folder/file`.
fn in_folder(folder: &str, e: ModalError) -> ModalError {
    let path = |file: String| format!("{folder}/{file}");
    match e {
        ModalError::Line {
            file,
            line,
            message,
        } => ModalError::Line {
            file: path(file),
            line,
            message,
        },
        ModalError::File { file, message } => ModalError::File {
            file: path(file),
            message,
        },
        ModalError::FileModel { file, source } => ModalError::FileModel {
            file: path(file),
            source,
        },
        other => other,
    }
}

/// The wind model of a case's wind group at a gust level (expensive; share it between records).
pub fn wind_model(c: &Campaign, beta_deg: f64, u3s: f64) -> Result<WindModel, crate::InputError> {
    let g = WindGroup::of(beta_deg, &c.spec.wind);
    WindModel::build(
        &c.spec.wind,
        c.spec.numerics.kernels,
        &c.bridge,
        g.angle_deg,
        reference_speed(&c.spec.wind, u3s)?,
    )
}

fn deck_aero(c: &Campaign, modal: &ModalModel) -> DeckAero {
    let widths = modal
        .girders
        .iter()
        .map(|g| {
            c.bridge
                .spec
                .girders
                .iter()
                .find(|b| b.name == g.name)
                .map_or(c.bridge.spec.girders[0].width_m, |b| b.width_m)
        })
        .collect();
    DeckAero {
        air_density: c.spec.solver.air_density_kg_m3,
        skew: c.spec.solver.skew_rule,
        m1: c.spec.solver.m1,
        coefficients: c.deck_coefficients.clone(),
        girder_widths: widths,
    }
}

/// Builds a record's wind inputs for case angle β (the group's record, mirrored when β < 90° shares it).
pub fn record_inputs(
    c: &Campaign,
    model: &WindModel,
    modal: &ModalModel,
    beta_deg: f64,
    u3s: f64,
    record: u64,
    samples: usize,
) -> RecordInputs {
    let g = WindGroup::of(beta_deg, &c.spec.wind);
    let seed = wind_record_seed(c.spec.seed, g.angle_deg, u3s, record);
    let wind: WindField<f32> = model.synthesize(seed, Frame::Deck, g.mirrored, Some(samples));
    let all: Vec<usize> = (0..modal.n_modes()).collect();
    inputs_from_wind(c, model, modal, wind, beta_deg, samples, seed, &all)
}

/// The modal model's girder a lane's crossings run on: the girder named like the bridge file's girder
/// of the lane; when no girder has that name, the only one if the modal model and the bridge file each
/// have one girder (e.g. a simply supported beam). Otherwise the lane has no modal girder: an error
/// naming the lane, its girder and the modal girders (an MDyn/ABAQUS folder's one girder is named
/// after the bridge girder it models, see [`Campaign::modal_folder_girder`]).
pub fn lane_girder(
    c: &Campaign,
    modal: &ModalModel,
    lane: u32,
) -> Result<usize, crate::InputError> {
    let lane = c.bridge.lane(lane)?;
    let gname = &c.bridge.spec.girders[lane.girder].name;
    if let Some(g) = modal.girders.iter().position(|g| &g.name == gname) {
        return Ok(g);
    }
    if modal.girders.len() == 1 && c.bridge.spec.girders.len() == 1 {
        return Ok(0);
    }
    Err(crate::InputError::OutOfRange {
        what: "lane",
        value: format!(
            "{} (on girder `{gname}` of {}, which no modal girder is named like)",
            lane.id, c.bridge_file
        ),
        allowed: format!(
            "lanes on the modal girders {}",
            modal
                .girders
                .iter()
                .map(|g| format!("`{}`", g.name))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })
}

/// The modes a crossing on girder g integrates: those with any shape component on it.
pub fn girder_modes(modal: &ModalModel, girder: usize) -> Vec<usize> {
    modal.active_modes(girder, &[0, 1, 2])
}

/// The modes whose deck loads the campaign's crossings at case angle β read: the union of
/// [`girder_modes`] over the girders of the lanes the matrix runs at β (every mode when the matrix
/// has no case at β).
pub fn case_modes(c: &Campaign, modal: &ModalModel, beta_deg: f64) -> Vec<usize> {
    let mut girders: Vec<usize> = c
        .spec
        .matrix
        .iter()
        .flat_map(|m| &m.cases)
        .filter(|k| {
            k.beta_deg
                .iter()
                .any(|&b| crate::seeds::milli(b) == crate::seeds::milli(beta_deg))
        })
        .filter_map(|k| lane_girder(c, modal, k.lane).ok())
        .collect();
    girders.sort_unstable();
    girders.dedup();
    if girders.is_empty() {
        return (0..modal.n_modes()).collect();
    }
    let mut modes: Vec<usize> = girders
        .iter()
        .flat_map(|&g| girder_modes(modal, g))
        .collect();
    modes.sort_unstable();
    modes.dedup();
    modes
}

/// A case's record inputs from its wind record (in deck axes, presented for β): the modal deck loads
/// projected for β. [`record_inputs`] is `synthesize` then this; a worker that holds the other case of
/// the wind group passes that record presented for β ([`WindModel::reorient`]) instead of synthesising.
/// Only the buffeting series of `modes` are projected ([`case_modes`] for a campaign's jobs); a job
/// whose girder needs another mode is refused by [`simulate`].
#[allow(clippy::too_many_arguments)]
pub fn inputs_from_wind(
    c: &Campaign,
    model: &WindModel,
    modal: &ModalModel,
    wind: WindField<f32>,
    beta_deg: f64,
    samples: usize,
    record_seed: u64,
    modes: &[usize],
) -> RecordInputs {
    let deck = deck_wind_loads_of(modal, &wind, beta_deg, &deck_aero(c, modal), samples, modes);
    RecordInputs {
        wind,
        deck,
        u_b: model.u_b,
        record_seed,
    }
}

/// The road record of a vehicle, as its tyres see it (averaged over `solver.tyre_patch_m`).
pub fn road_record(
    c: &Campaign,
    kernels: Kernels,
    track_distance: f64,
    record: u64,
) -> RoadProfile {
    RoadGenerator::new(c, kernels, track_distance)
        .generate(road_record_seed(c.spec.seed, record, track_distance))
        .contact_filtered(c.spec.solver.tyre_patch_m)
}

struct CaseForcing<'a> {
    deck: &'a DeckWindLoads,
    vehicle: VehicleWind<'a>,
}

impl Forcing for CaseForcing<'_> {
    fn bridge(&self, _step: usize, t: f64, out: &mut [f64]) {
        self.deck.add_at(t, out);
    }
    fn vehicle(&self, _step: usize, t: f64, s: f64) -> AeroLoads {
        self.vehicle.loads(t, s)
    }
}

/// Where the crossings of a lane run: the modal model's girder, the direction, and the travel span of the
/// vehicle's centroid (travel coordinate s, m, 0 at the deck's start: the approach before it, the deck,
/// the run-out after it; `road.approach_m` and `road.runout_m`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrossingSpan {
    pub girder: usize,
    pub westbound: bool,
    /// First and last node x of the girder, m.
    pub x_first: f64,
    pub x_last: f64,
    /// Centroid travel coordinate at t = 0 and where the crossing ends, m.
    pub start_s: f64,
    pub end_s: f64,
}

impl CrossingSpan {
    /// The deck x where travel starts (s = 0): the girder's first node eastbound, its last westbound.
    pub fn deck_start_x(&self) -> f64 {
        if self.westbound {
            self.x_last
        } else {
            self.x_first
        }
    }

    /// The deck x of travel coordinate `s`.
    pub fn deck_x(&self, s: f64) -> f64 {
        if self.westbound {
            self.x_last - s
        } else {
            self.x_first + s
        }
    }

    /// The number of states the solver computes for a crossing at `speed_m_s` with time step `dt_s`
    /// (the result's `steps`).
    pub fn steps(&self, speed_m_s: f64, dt_s: f64) -> usize {
        crate::solver::crossing::step_count(self.start_s, self.end_s, speed_m_s, dt_s)
    }
}

/// The [`CrossingSpan`] of a lane's crossings in campaign `c` on `modal`.
pub fn crossing_span(
    c: &Campaign,
    modal: &ModalModel,
    lane: u32,
) -> Result<CrossingSpan, crate::InputError> {
    let westbound = c.bridge.lane(lane)?.direction == Direction::Westbound;
    let girder = lane_girder(c, modal, lane)?;
    let gx = &modal.girders[girder].x;
    let (x_first, x_last) = (gx[0], gx[gx.len() - 1]);
    let r = &c.spec.road;
    Ok(CrossingSpan {
        girder,
        westbound,
        x_first,
        x_last,
        start_s: -r.approach_m,
        end_s: (x_last - x_first) + r.runout_m,
    })
}

/// Runs one job. `history` receives time histories when given; `probes` are deck x positions.
pub fn simulate(
    c: &Campaign,
    modal: &ModalModel,
    job: &Job,
    inputs: &RecordInputs,
    road: &RoadProfile,
    probes: &[f64],
    history: Option<&mut History>,
) -> Result<JobResult, crate::InputError> {
    let sc = &job.scenario;
    let lane = c.bridge.lane(sc.lane)?;
    let veh = c.vehicle(&sc.vehicle)?;
    let span = crossing_span(c, modal, sc.lane)?;
    let girder = span.girder;
    if !inputs.deck.projects(&girder_modes(modal, girder)) {
        return Err(crate::InputError::OutOfRange {
            what: "lane",
            value: format!("{} at β = {}°", sc.lane, sc.beta_deg),
            allowed: "the lanes whose modes the record's deck loads were projected on (the matrix's lanes at this angle)".into(),
        });
    }
    let (westbound, deck_start_x, start_s) = (span.westbound, span.deck_start_x(), span.start_s);
    let front = veh
        .model
        .contacts
        .iter()
        .map(|k| k.x_offset)
        .fold(0.0, f64::max);
    let probes_s: Vec<f64> = probes
        .iter()
        .map(|&x| {
            if westbound {
                deck_start_x - x
            } else {
                x - deck_start_x
            }
        })
        .collect();
    let vw = VehicleWind {
        field: &inputs.wind,
        beta_deg: sc.beta_deg,
        westbound,
        deck_start_x,
        speed: job.speed,
        air_density: c.spec.solver.air_density_kg_m3,
        area: veh.model.reference_area,
        moment_length: veh.model.moment_reference_length,
        coefficients: veh.aero_for(sc.lane),
        front_start_s: start_s + front,
        front_offset: front,
        sin_cos_beta: libm::sincos(sc.beta_deg.to_radians()),
    };
    let forcing = CaseForcing {
        deck: &inputs.deck,
        vehicle: vw,
    };
    let crossing = Crossing {
        bridge: modal,
        girder,
        lane_offset: lane.offset_from_girder,
        westbound,
        vehicle: &veh.model,
        speed: job.speed,
        start_s,
        end_s: span.end_s,
        road: Road::Profile {
            profile: road,
            origin_s: start_s,
        },
        probes: &probes_s,
        settings: c.spec.solver.settings(),
        aeroelastic: Some(Aeroelastic {
            damping: &inputs.deck.c_ae,
            stiffness: &inputs.deck.k_ae,
            threshold: c.spec.solver.aeroelastic_coupling_threshold,
        }),
        initial_modes: Some(&inputs.deck.q_static),
    };
    Ok(integrate(&crossing, &forcing, history)?)
}
