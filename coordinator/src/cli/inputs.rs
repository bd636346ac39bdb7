//! `wvbi inputs wind|road`: write one stochastic input record as NumPy `.npy` with a JSON sidecar, so
//! that users can look at what the solver will be driven with.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::json;
use wvbi_core::config::Kernels;
use wvbi_core::road::RoadGenerator;
use wvbi_core::seeds::{road_record_seed, wind_record_seed};
use wvbi_core::stats::report::{road_report, wind_report, Check};
use wvbi_core::wind::{reference_speed, Frame, Sample, WindField, WindGroup, WindModel};
use wvbi_core::{Campaign, CampaignSources};

use super::npy::{write_json, write_npy, LeBytes};

/// Loads and validates a campaign file.
pub fn load_campaign(path: &Path) -> Result<Campaign> {
    let sources = CampaignSources::load(path)?;
    Ok(sources.build()?)
}

/// The sidecar path: FIELD.npy → FIELD.json.
fn sidecar(out: &Path) -> PathBuf {
    out.with_extension("json")
}

fn check_out(out: &Path) -> Result<()> {
    anyhow::ensure!(
        out.extension().is_some_and(|e| e == "npy"),
        "--out {}: the file name must end in .npy",
        out.display()
    );
    Ok(())
}

/// Prints measured-vs-target checks as a table.
pub fn print_checks(checks: &[Check]) {
    outln!(
        "{:<62} {:>13} {:>13} {:>8}",
        "check",
        "measured",
        "target",
        "ratio"
    );
    for c in checks {
        outln!(
            "{:<62} {:>13.5e} {:>13.5e} {:>8.3}",
            c.what,
            c.measured,
            c.target,
            c.measured / c.target
        );
    }
}

/// Options of `wvbi inputs wind`.
pub struct WindArgs {
    pub campaign: PathBuf,
    pub beta: f64,
    pub lane: u32,
    pub gust: f64,
    pub record: u64,
    pub out: PathBuf,
    pub frame: Frame,
    pub f32: bool,
    pub stats: bool,
}

pub fn wind(a: &WindArgs) -> Result<()> {
    check_out(&a.out)?;
    let c = load_campaign(&a.campaign)?;
    let lane = c.bridge.lane(a.lane)?;
    let w = &c.spec.wind;
    let u_b = reference_speed(w, a.gust)?;
    let group = WindGroup::of(a.beta, w);
    let model = WindModel::build(w, c.spec.numerics.kernels, &c.bridge, group.angle_deg, u_b)?;
    let seed = wind_record_seed(c.spec.seed, group.angle_deg, a.gust, a.record);
    let t0 = std::time::Instant::now();
    if a.f32 {
        let f: WindField<f32> = model.synthesize(seed, a.frame, group.mirrored, None);
        finish_wind(a, &c, lane.id, &model, group, seed, &f, t0)
    } else {
        let f: WindField<f64> = model.synthesize(seed, a.frame, group.mirrored, None);
        finish_wind(a, &c, lane.id, &model, group, seed, &f, t0)
    }
}

#[allow(clippy::too_many_arguments)]
fn finish_wind<T: Sample + LeBytes>(
    a: &WindArgs,
    c: &Campaign,
    lane: u32,
    model: &WindModel,
    group: WindGroup,
    seed: u64,
    f: &WindField<T>,
    t0: std::time::Instant,
) -> Result<()> {
    let w = &c.spec.wind;
    let shape = [3, f.n_points, f.n_steps];
    let nodes: Vec<serde_json::Value> = f
        .points
        .iter()
        .map(|p| json!({"kind": p.kind, "x_gp": p.x_gp, "x_deck": p.x_deck, "z": p.z, "mean_speed": p.mean_speed, "sigma": p.sigma}))
        .collect();
    let meta = json!({
        "dt": w.dt_s,
        "df": w.df_hz,
        "f_max": w.f_max_hz,
        "frame": a.frame.name(),
        "components": match a.frame { Frame::Gp => ["u_hat", "v_hat", "w_hat"], Frame::Deck => ["u_x", "u_y", "w"] },
        "beta_deg": a.beta,
        "lane": lane,
        "u_b": model.u_b,
        "u_3s": a.gust,
        "u_3s_measured": f.u3s_measured,
        "gust_factor_nominal": w.gust_factor,
        "gust_factor_measured": f.u3s_measured / model.u_b,
        "gust_window_s": w.gust_window_s,
        "gust_averaging_s": w.gust_averaging_s,
        "campaign_seed": c.spec.seed,
        "record": a.record,
        "record_seed": seed,
        "wind_group_angle_deg": group.angle_deg,
        "mirrored": group.mirrored,
        "variance": match w.variance { wvbi_core::config::Variance::Discrete => "discrete", wvbi_core::config::Variance::Nominal => "nominal" },
        "spectrum": {"A": w.kaimal_a, "L": w.length_scales_m, "B_over_A": w.kaimal_b_over_a},
        "coherence": {"C_x": w.coherence_cx, "C_z": w.coherence_cz, "mean_speed": "pair_mean"},
        "anchors_per_decade": w.anchors_per_decade,
        "kernels": kernels_name(c.spec.numerics.kernels),
        "dtype": <T as Sample>::DESCR,
        "shape": shape,
        "nodes": nodes,
    });
    write_npy(&a.out, &shape, &f.data)?;
    write_json(&sidecar(&a.out), &meta)?;
    outln!(
        "wrote {} [3, {}, {}] {} ({:.0} MB) and {}; U_b = {:.3} m/s, U_3s measured {:.3} m/s (G = {:.3} over {} s); {:.2} s",
        a.out.display(),
        f.n_points,
        f.n_steps,
        <T as Sample>::DESCR,
        f.bytes() as f64 / 1e6,
        sidecar(&a.out).display(),
        model.u_b,
        f.u3s_measured,
        f.u3s_measured / model.u_b,
        w.gust_window_s,
        t0.elapsed().as_secs_f64()
    );
    if a.stats {
        print_checks(&wind_report(model, f));
    }
    Ok(())
}

fn kernels_name(k: Kernels) -> &'static str {
    match k {
        Kernels::Native => "native",
        Kernels::Portable => "portable",
    }
}

/// Options of `wvbi inputs road`.
pub struct RoadArgs {
    pub campaign: PathBuf,
    pub record: u64,
    pub track_distance: Option<f64>,
    pub out: PathBuf,
    pub stats: bool,
}

pub fn road(a: &RoadArgs) -> Result<()> {
    check_out(&a.out)?;
    let c = load_campaign(&a.campaign)?;
    let r = &c.spec.road;
    let d = a.track_distance.unwrap_or(r.default_track_distance_m);
    anyhow::ensure!(
        d.is_finite() && (0.0..=10.0).contains(&d),
        "--track-distance {d}: allowed 0 to 10 m"
    );
    let g = RoadGenerator::new(&c, c.spec.numerics.kernels, d);
    let seed = road_record_seed(c.spec.seed, a.record, d);
    let p = g.generate(seed);
    let n = p.windward.len();
    let mut data = Vec::with_capacity(2 * n);
    data.extend_from_slice(&p.windward);
    data.extend_from_slice(&p.leeward);
    let meta = json!({
        "dx": p.dx,
        "x0": 0.0,
        "length": p.length(),
        "x_origin": "start of the approach, measured along the path in the direction of travel",
        "rows": ["windward", "leeward"],
        "class": r.class.name(),
        "gd_n0": r.gd_n0_value(),
        "n0": r.n0,
        "waviness": r.waviness,
        "n_min": r.n_min,
        "n_max": r.n_max,
        "dn": r.dn,
        "approach_m": r.approach_m,
        "runout_m": r.runout_m,
        "track_distance": d,
        "coherence": g.coherence.describe(),
        "campaign_seed": c.spec.seed,
        "record": a.record,
        "record_seed": seed,
        "kernels": kernels_name(c.spec.numerics.kernels),
        "dtype": "<f8",
        "shape": [2, n],
    });
    write_npy(&a.out, &[2, n], &data).context("writing the road record")?;
    write_json(&sidecar(&a.out), &meta)?;
    outln!(
        "wrote {} [2, {n}] <f8 (dx = {} m, {:.1} m) and {}; track distance {d} m",
        a.out.display(),
        p.dx,
        p.length(),
        sidecar(&a.out).display()
    );
    if a.stats {
        print_checks(&road_report(&g, &p));
    }
    Ok(())
}
