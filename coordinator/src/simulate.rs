//! `wvbi simulate`: one crossing, with its time histories as CSV.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use wvbi_core::solver::{simulate, Crossing, History, NoForcing, Road, SolverSettings};
use wvbi_core::vehicle::VehicleFile;

use crate::bridge_cmd::load_modal;
use crate::npy::{write_atomic, write_json};

/// Options of the validation form (no wind).
pub struct ValidationArgs {
    pub bridge: PathBuf,
    pub vehicle: PathBuf,
    pub speed_mps: f64,
    pub road: Option<PathBuf>,
    pub dt: f64,
    pub start_x: f64,
    pub probes: Vec<f64>,
    /// The probe positions as written on the command line (they name the columns).
    pub probe_names: Vec<String>,
    pub out: PathBuf,
    pub summary: Option<PathBuf>,
}

/// A road file: two or three columns x, z [, z of the second track] in metres, optional header.
fn read_road(path: &Path) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let (mut x, mut w, mut l) = (Vec::new(), Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        let nums: Result<Vec<f64>, _> = cols.iter().map(|c| c.parse::<f64>()).collect();
        match nums {
            Ok(v) if v.len() == 2 || v.len() == 3 => {
                if x.last().is_some_and(|&p: &f64| v[0] <= p) {
                    bail!("{}:{}: x must increase", path.display(), i + 1);
                }
                x.push(v[0]);
                w.push(v[1]);
                l.push(*v.get(2).unwrap_or(&v[1]));
            }
            Err(_) if x.is_empty() => {} // header
            _ => bail!(
                "{}:{}: expected 2 or 3 numbers (x, z [, z of the second track]), found `{line}`",
                path.display(),
                i + 1
            ),
        }
    }
    if x.len() < 2 {
        bail!("{}: a road file needs at least two rows", path.display());
    }
    Ok((x, w, l))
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
    let bridge = load_modal(&a.bridge)?;
    let vtext = std::fs::read_to_string(&a.vehicle)
        .with_context(|| format!("{}: cannot read", a.vehicle.display()))?;
    let vehicle = VehicleFile::parse(&a.vehicle.display().to_string(), &vtext)?.model();
    let road_table = a.road.as_ref().map(|p| read_road(p)).transpose()?;
    let road = match &road_table {
        Some((x, w, l)) => Road::Table {
            s: x,
            windward: w,
            leeward: l,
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
        settings: SolverSettings {
            dt_s: a.dt,
            ..Default::default()
        },
    };
    let mut h = History::default();
    let t0 = std::time::Instant::now();
    let r = simulate(&crossing, &NoForcing, Some(&mut h));
    let wall = t0.elapsed().as_secs_f64();
    // Probe columns are named as given on the command line.
    for (i, name) in a.probe_names.iter().enumerate() {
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
    write_history(&a.out, &h)?;
    println!(
        "wrote {} ({} steps, {} modes, {} vehicle DOF) in {:.3} s",
        a.out.display(),
        r.steps,
        r.modes,
        vehicle.n_dof,
        wall
    );
    if let Some(p) = &a.summary {
        write_json(p, &summary(&r, &h, wall))?;
    }
    Ok(())
}

/// The summary: accident-ratio maxima (when defined), the largest magnitude of every history column with
/// its time and vehicle position, steps and wall time.
pub fn summary(r: &wvbi_core::solver::JobResult, h: &History, wall_s: f64) -> serde_json::Value {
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
    serde_json::json!({
        "eta_o": r.eta_o, "eta_s": r.eta_s, "eta_y": r.eta_y, "eta_g": r.eta_g, "governing": r.governing,
        "maxima": maxima, "steps": r.steps, "modes": r.modes, "dof": r.dof, "wall_time_s": wall_s,
    })
}
