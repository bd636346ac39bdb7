//! `wvbi simulate`: one crossing, with its time histories as CSV.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use wvbi_core::road::RoadTable;
use wvbi_core::solver::{
    simulate, AssessWindow, Crossing, History, NoForcing, Road, RoadRate, SolverSettings,
};
use wvbi_core::vehicle::VehicleFile;

use super::bridge::load_modal;
use super::npy::{write_atomic, write_json};
use super::simulate_plot::{plot, speed_text, PlotTarget};

/// Options of the validation form (no wind).
pub struct ValidationArgs {
    pub bridge: PathBuf,
    pub vehicle: PathBuf,
    pub speed_mps: f64,
    pub road: Option<PathBuf>,
    pub dt: f64,
    /// Tyre patch over which a road file is averaged, m (0 = point contact).
    pub tyre_patch_m: f64,
    pub road_rate: RoadRate,
    pub convective: bool,
    pub start_x: f64,
    pub probes: Vec<f64>,
    /// The probe positions as written on the command line (they name the columns).
    pub probe_names: Vec<String>,
    pub out: PathBuf,
    pub summary: Option<PathBuf>,
    pub plot: Option<PlotTarget>,
}

/// Reads a road file (see [`RoadTable`]).
fn read_road(path: &Path) -> Result<RoadTable> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    Ok(RoadTable::parse(&path.display().to_string(), &text)?)
}

/// Writes a history as CSV, atomically.
pub fn write_history(path: &Path, h: &History) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "{}", h.columns.join(","))?;
        let n = h.columns.len();
        for row in h.values.chunks(n) {
            let line: Vec<String> = row.iter().map(|v| format!("{v:e}")).collect();
            writeln!(w, "{}", line.join(","))?;
        }
        Ok(())
    })
}

pub fn validation(a: &ValidationArgs) -> Result<()> {
    anyhow::ensure!(
        a.speed_mps > 0.0 && a.speed_mps < 150.0,
        "speed {} m/s: allowed 0 to 150 m/s",
        a.speed_mps
    );
    anyhow::ensure!(
        a.dt > 0.0 && a.dt <= 0.1,
        "--dt {}: allowed 0 to 0.1 s",
        a.dt
    );
    anyhow::ensure!(
        a.tyre_patch_m.is_finite() && (0.0..=5.0).contains(&a.tyre_patch_m),
        "--tyre-patch-m {}: allowed 0 (point contact) to 5 m",
        a.tyre_patch_m
    );
    let bridge = load_modal(&a.bridge)?;
    let vtext = std::fs::read_to_string(&a.vehicle)
        .with_context(|| format!("{}: cannot read", a.vehicle.display()))?;
    let vehicle = VehicleFile::parse(&a.vehicle.display().to_string(), &vtext)?.model();
    let road_table = a.road.as_ref().map(|p| read_road(p)).transpose()?;
    let road = match &road_table {
        Some(t) => Road::Table {
            s: &t.x,
            windward: &t.windward,
            leeward: &t.leeward,
            patch_m: a.tyre_patch_m,
        },
        None => Road::Flat,
    };
    let g = &bridge.girders[0];
    let length = g.x[g.x.len() - 1] - g.x[0];
    let rear = vehicle
        .contacts
        .iter()
        .map(|c| c.x_offset)
        .fold(0.0, f64::min);
    let end_s = length - rear + 1e-9;
    let crossing = Crossing {
        bridge: &bridge,
        girder: 0,
        lane_offset: 0.0,
        westbound: false,
        vehicle: &vehicle,
        speed: a.speed_mps,
        start_s: a.start_x - g.x[0],
        end_s,
        road,
        probes: &a.probes.iter().map(|p| p - g.x[0]).collect::<Vec<f64>>(),
        aeroelastic: None,
        initial_modes: None,
        settings: SolverSettings {
            dt_s: a.dt,
            road_rate: a.road_rate,
            convective: a.convective,
            ..Default::default()
        },
    };
    let mut h = History::default();
    let t0 = std::time::Instant::now();
    let r = simulate(&crossing, &NoForcing, Some(&mut h))?;
    let wall = t0.elapsed().as_secs_f64();
    rename_probes(&mut h, &a.probe_names);
    write_history(&a.out, &h)?;
    outln!(
        "wrote {} ({} steps, {} modes, {} vehicle DOF) in {:.3} s",
        a.out.display(),
        r.steps,
        r.modes,
        vehicle.n_dof,
        wall
    );
    if let Some(p) = &a.summary {
        write_json(p, &summary(&r, AssessWindow::Crossing, &h, wall))?;
    }
    if let Some(t) = &a.plot {
        let name = a.vehicle.file_stem().map_or_else(
            || a.vehicle.display().to_string(),
            |s| s.to_string_lossy().into_owned(),
        );
        let title = format!(
            "validation crossing (no wind): {}, {}, {}",
            a.bridge.file_stem().map_or_else(
                || a.bridge.display().to_string(),
                |s| s.to_string_lossy().into_owned()
            ),
            name,
            speed_text(a.speed_mps)
        );
        plot(t, &h, &vehicle, &title)?;
    }
    Ok(())
}

/// The summary: accident-ratio maxima (when defined) of the reading `assess` at the top level, both
/// readings under `deck` and `crossing`, the largest magnitude of every history column with its time
/// and vehicle position, steps and wall time.
pub fn summary(
    r: &wvbi_core::solver::JobResult,
    assess: AssessWindow,
    h: &History,
    wall_s: f64,
) -> serde_json::Value {
    let (t, x) = (
        h.column("t").unwrap_or_default(),
        h.column("x_vehicle").unwrap_or_default(),
    );
    let mut maxima = serde_json::Map::new();
    for name in h
        .columns
        .iter()
        .filter(|c| *c != "t" && *c != "x_vehicle" && !c.starts_with("eta_"))
    {
        let col = h.column(name).unwrap_or_default();
        if let Some((i, v)) = col
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        {
            maxima.insert(
                name.clone(),
                serde_json::json!({"value": v, "abs": v.abs(), "t": t[i], "x": x[i]}),
            );
        }
    }
    let a = r.assessed(assess);
    serde_json::json!({
        "eta_o": a.eta_o, "eta_s": a.eta_s, "eta_y": a.eta_y, "eta_g": a.eta_g, "governing": a.governing,
        "assess": assess, "deck": r.deck, "crossing": r.crossing,
        "maxima": maxima, "steps": r.steps, "modes": r.modes, "dof": r.dof, "wall_time_s": wall_s,
    })
}

/// Names the probe columns as the positions were written on the command line.
fn rename_probes(h: &mut History, names: &[String]) {
    for (i, name) in names.iter().enumerate() {
        if let Some(c) = h
            .columns
            .iter_mut()
            .filter(|c| c.starts_with("uz_at_"))
            .nth(i)
        {
            *c = format!("uz_at_{name}");
        }
        if let Some(c) = h
            .columns
            .iter_mut()
            .filter(|c| c.starts_with("uy_at_"))
            .nth(i)
        {
            *c = format!("uy_at_{name}");
        }
    }
}

/// Options of the campaign form.
pub struct CampaignArgs {
    pub campaign: PathBuf,
    pub beta: f64,
    pub lane: u32,
    pub gust: f64,
    pub record: u64,
    pub vehicle: String,
    pub speed_mps: f64,
    pub probes: Vec<f64>,
    pub probe_names: Vec<String>,
    pub out: Option<PathBuf>,
    pub summary: Option<PathBuf>,
    pub plot: Option<PlotTarget>,
}

/// One crossing of a campaign job with the inputs it was built from.
pub struct OneCrossing {
    pub inputs: wvbi_core::job::RecordInputs,
    pub road: wvbi_core::road::RoadProfile,
    pub result: wvbi_core::solver::JobResult,
    /// Seconds spent building the wind and road records, and in the simulation.
    pub inputs_s: f64,
    pub simulation_s: f64,
}

/// Builds the wind and road records of job `j` of campaign `c` and simulates it.
pub fn crossing(
    c: &wvbi_core::Campaign,
    modal: &wvbi_core::modal::ModalModel,
    j: &wvbi_core::job::Job,
    probes: &[f64],
    history: Option<&mut History>,
) -> Result<OneCrossing> {
    use wvbi_core::job;
    let sc = &j.scenario;
    let veh = c.vehicle(&sc.vehicle)?;
    let t0 = std::time::Instant::now();
    let model = job::wind_model(c, sc.beta_deg, sc.u3s)?;
    let samples = job::samples_for(c, j.speed);
    let inputs = job::record_inputs(c, &model, modal, sc.beta_deg, sc.u3s, j.record, samples);
    let road = job::road_record(
        c,
        c.spec.numerics.kernels,
        veh.model.track_distance,
        j.record,
    );
    let inputs_s = t0.elapsed().as_secs_f64();
    let t1 = std::time::Instant::now();
    let result = job::simulate(c, modal, j, &inputs, &road, probes, history)?;
    Ok(OneCrossing {
        inputs,
        road,
        result,
        inputs_s,
        simulation_s: t1.elapsed().as_secs_f64(),
    })
}

/// One paper simulation: the campaign's wind, road and vehicle for (β, lane, gust, record, speed).
pub fn campaign(a: &CampaignArgs) -> Result<()> {
    use wvbi_core::job;
    anyhow::ensure!(
        a.speed_mps > 0.0 && a.speed_mps < 150.0,
        "speed {} m/s: allowed 0 to 150 m/s",
        a.speed_mps
    );
    let c = super::inputs::load_campaign(&a.campaign)?;
    c.bridge.lane(a.lane)?;
    let veh = c.vehicle(&a.vehicle)?;
    let t0 = std::time::Instant::now();
    let modal = job::campaign_modal_model(&c).map_err(anyhow::Error::msg)?;
    let t_modal = t0.elapsed().as_secs_f64();
    let j = job::Job {
        scenario: job::Scenario {
            beta_deg: a.beta,
            lane: a.lane,
            u3s: a.gust,
            vehicle: a.vehicle.clone(),
        },
        record: a.record,
        speed: a.speed_mps,
    };
    let mut h = History::default();
    let one = crossing(&c, &modal, &j, &a.probes, Some(&mut h))?;
    let (inputs, road, r) = (one.inputs, one.road, one.result);
    let (t_inputs, wall) = (one.inputs_s, one.simulation_s);
    rename_probes(&mut h, &a.probe_names);
    if let Some(out) = &a.out {
        write_history(out, &h)?;
    }
    let show = |m: Option<wvbi_core::solver::Maximum>| {
        m.map_or("-".to_string(), |m| {
            format!("{:.4} (t = {:.2} s, x = {:.1} m)", m.value, m.time_s, m.x_m)
        })
    };
    outln!(
        "β = {}°, lane {}, U_3s = {} m/s (U_b = {:.2}, measured U_3s {:.2}), {}, {:.2} km/h, record {}: {} steps, {} modes",
        a.beta, a.lane, a.gust, inputs.u_b, inputs.wind.u3s_measured, a.vehicle, a.speed_mps * 3.6, a.record, r.steps, r.modes
    );
    let assess = c.spec.solver.assess;
    let read = r.assessed(assess);
    outln!("  assessed over the {} (solver.assess):", assess.as_str());
    outln!("  eta_o {}", show(read.eta_o));
    outln!("  eta_s {}", show(read.eta_s));
    outln!("  eta_y {}", show(read.eta_y));
    outln!(
        "  eta_G {}  governed by {}",
        show(read.eta_g),
        read.governing
            .map_or("no mode (no ratio recorded)", mode_name)
    );
    outln!(
        "  eta_G over the deck {}, over the whole crossing {}",
        show(r.deck.eta_g),
        show(r.crossing.eta_g)
    );
    outln!(
        "  modal model {:.2} s, inputs {:.2} s, simulation {:.3} s",
        t_modal,
        t_inputs,
        wall
    );
    if let Some(p) = &a.summary {
        let mut s = summary(&r, assess, &h, wall);
        s["record_seed"] = serde_json::json!(inputs.record_seed);
        s["road_seed"] = serde_json::json!(road.record_seed);
        s["u_3s_measured"] = serde_json::json!(inputs.wind.u3s_measured);
        write_json(p, &s)?;
    }
    if let Some(t) = &a.plot {
        let title = scenario_title(&j.scenario, a.record, a.speed_mps);
        plot(t, &h, &veh.model, &title)?;
    }
    Ok(())
}

/// The figure title of a campaign crossing: β, lane, U_3s, vehicle, speed and record.
fn scenario_title(s: &wvbi_core::job::Scenario, record: u64, speed_mps: f64) -> String {
    format!(
        "β = {}°, lane {}, U_3s = {} m/s, {}, {}, record {}",
        s.beta_deg,
        s.lane,
        s.u3s,
        s.vehicle,
        speed_text(speed_mps),
        record
    )
}

/// `wvbi simulate --db DB --job ID`: replays a stored job with its time histories and compares the
/// result with the stored one. A replay that differs is an error (exit status 1): the same job on the
/// same build and CPU features must give the same bits.
pub fn replay(
    db: Option<PathBuf>,
    job: u64,
    out: Option<&Path>,
    summary_json: Option<&Path>,
    plot_to: Option<&PlotTarget>,
) -> Result<()> {
    use wvbi_coordinator::store::CampaignStore;
    let db = super::db::find_db(db)?;
    let j = super::db::runtime()?.block_on(async {
        let store = super::db::open(&db).await?;
        let j = store.job_for_replay(job).await;
        store.close().await;
        anyhow::Ok(j?)
    })?;
    let wj = wvbi_worker::WorkJob {
        scenario: wvbi_core::job::Scenario {
            beta_deg: j.scenario.beta_deg,
            lane: j.scenario.lane,
            u3s: j.scenario.u3s,
            vehicle: j.scenario.vehicle.clone(),
        },
        record: j.record,
        speed_m_s: j.speed_m_s,
        wind_seed: j.wind_seed,
        road_seed: j.road_seed,
    };
    let exec = wvbi_worker::Executor::new(&j.sources, 1 << 30).map_err(anyhow::Error::msg)?;
    let mut h = History::default();
    let t0 = std::time::Instant::now();
    let r = exec
        .run_with_history(&wj, &[], Some(&mut h))
        .map_err(|e| anyhow::anyhow!("job {job}: {e}"))?;
    let wall = t0.elapsed().as_secs_f64();
    if let Some(out) = out {
        write_history(out, &h)?;
        outln!("wrote {}", out.display());
    }
    let campaign = j.sources.build().map_err(anyhow::Error::msg)?;
    let assess = campaign.spec.solver.assess;
    if let Some(p) = summary_json {
        write_json(p, &summary(&r, assess, &h, wall))?;
    }
    if let Some(t) = plot_to {
        let veh = campaign.vehicle(&wj.scenario.vehicle)?;
        let title = format!(
            "job {job}: {}",
            scenario_title(&wj.scenario, wj.record, wj.speed_m_s)
        );
        plot(t, &h, &veh.model, &title)?;
    }
    let values = |m: [Option<wvbi_core::solver::Maximum>; 4]| m.map(|m| m.map(|m| m.value));
    let got = values(r.crossing.etas());
    let got_deck = values(r.deck.etas());
    let got_g = values(r.assessed(assess).etas())[3];
    let sc = &wj.scenario;
    outln!(
        "job {job}: β = {}°, lane {}, U_3s = {} m/s, {}, record {}, {:.2} km/h: η_G = {}",
        sc.beta_deg,
        sc.lane,
        sc.u3s,
        sc.vehicle,
        wj.record,
        wj.speed_m_s * 3.6,
        got_g.map_or("-".into(), |v| format!("{v:.6}"))
    );
    match (j.stored, j.stored_deck) {
        (Some(s), Some(d)) => {
            let stored = s.map(|m| m.map(|m| m.value));
            let stored_deck = d.map(|m| m.map(|m| m.value));
            let same = stored
                .iter()
                .chain(&stored_deck)
                .zip(got.iter().chain(&got_deck))
                .all(|(a, b)| a.map(f64::to_bits) == b.map(f64::to_bits));
            if !same {
                bail!(
                    "job {job}: the replay DIFFERS from the stored result (stored η_G {} over the \
                     crossing and {} over the deck, now {} and {}): another build or CPU \
                     features?",
                    eta_text(stored[3]),
                    eta_text(stored_deck[3]),
                    eta_text(got[3]),
                    eta_text(got_deck[3])
                );
            }
            outln!("  identical to the stored result, bit for bit");
        }
        _ => outln!("  the job has no stored result yet"),
    }
    Ok(())
}

/// An accident mode's name as the results tables write it.
fn mode_name(m: wvbi_core::solver::AccidentMode) -> &'static str {
    match m {
        wvbi_core::solver::AccidentMode::Overturning => "overturning",
        wvbi_core::solver::AccidentMode::SideSlip => "side_slip",
        wvbi_core::solver::AccidentMode::Yawing => "yawing",
    }
}

/// An η maximum for a message: its value in full, or "none" when there is none.
fn eta_text(v: Option<f64>) -> String {
    v.map_or_else(|| "none".into(), |v| v.to_string())
}
