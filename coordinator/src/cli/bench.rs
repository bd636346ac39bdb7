//! `wvbi bench inputs`: the cost of the stochastic inputs of the paper's case on one thread.
//!
//! Wind: the reference bridge's 110 deck nodes and 14 platform points, 3 components, a 1000 s period at
//! 0.01 s, β = 110° and U_3s = 28.16 m/s. The first record includes building the model (spectra,
//! coherence factors, delays); further records reuse it. Records are kept as the solver's worker caches
//! them: f32, and only the time window the slowest crossing of the campaign needs (20 mph over approach,
//! deck and run-out). Road: one two-track record (both tracks) for vehicle 1's 2.2 m.

use std::time::Instant;

use anyhow::Result;
use serde_json::json;
use wvbi_core::road::RoadGenerator;
use wvbi_core::seeds::{road_record_seed, wind_record_seed};
use wvbi_core::wind::{reference_speed, Frame, WindField, WindGroup, WindModel};
use wvbi_core::Campaign;

/// The slowest driving speed of the paper's ladder, m/s (20 mph).
const SLOWEST_SPEED: f64 = 20.0 * 0.447_04;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Peak resident set size of this process, MB (Linux `VmHWM`).
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

pub fn inputs(c: &Campaign, records: usize, json_out: bool) -> Result<()> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let result = pool.install(|| -> Result<serde_json::Value> {
        let w = &c.spec.wind;
        let (beta, u3s) = (110.0, 28.16);
        let group = WindGroup::of(beta, w);
        let u_b = reference_speed(w, u3s)?;
        let r = &c.spec.road;
        let crossing_s = (r.approach_m + c.bridge.length + r.runout_m) / SLOWEST_SPEED;
        let n_keep = (crossing_s / w.dt_s).ceil() as usize + 2;

        let t = Instant::now();
        let model = WindModel::build(w, c.spec.numerics.kernels, &c.bridge, group.angle_deg, u_b)?;
        let first: WindField<f32> = model.synthesize(
            wind_record_seed(c.spec.seed, group.angle_deg, u3s, 0),
            Frame::Deck,
            group.mirrored,
            Some(n_keep),
        );
        let first_s = t.elapsed().as_secs_f64();
        let mut next = Vec::new();
        for rec in 1..=records as u64 {
            let t = Instant::now();
            let f: WindField<f32> = model.synthesize(
                wind_record_seed(c.spec.seed, group.angle_deg, u3s, rec),
                Frame::Deck,
                group.mirrored,
                Some(n_keep),
            );
            next.push(t.elapsed().as_secs_f64());
            std::hint::black_box(&f.data);
        }
        let next_s = median(next);

        let d = r.default_track_distance_m;
        let t = Instant::now();
        let g = RoadGenerator::new(c, c.spec.numerics.kernels, d);
        let road_setup_s = t.elapsed().as_secs_f64();
        let mut road = Vec::new();
        for rec in 0..records.max(3) as u64 {
            let t = Instant::now();
            let p = g.generate(road_record_seed(c.spec.seed, rec, d));
            road.push(t.elapsed().as_secs_f64());
            std::hint::black_box(&p.windward);
        }
        Ok(json!({
            "wind_first_record_s": first_s,
            "wind_next_record_s": next_s,
            "wind_amortised_100_s": (first_s + 99.0 * next_s) / 100.0,
            "road_pair_s": median(road),
            "road_setup_s": road_setup_s,
            "record_bytes": first.bytes(),
            "record_window_s": n_keep as f64 * w.dt_s,
            "model_bytes": model.memory_bytes(),
            "points": model.n_points(),
            "harmonics": model.k_max,
            "samples_per_period": model.n_t,
            "records_timed": records,
            "threads": 1,
            "kernels": format!("{:?}", c.spec.numerics.kernels).to_lowercase(),
            "peak_rss_mb": peak_rss_mb(),
        }))
    })?;
    if json_out {
        outln!("{}", serde_json::to_string(&result)?);
    } else {
        let g = |k: &str| result[k].as_f64().unwrap_or(f64::NAN);
        outln!(
            "wvbi bench inputs — paper case, {} points, one thread",
            result["points"]
        );
        outln!(
            "  wind, first record (model build included)  {:>9.3} s",
            g("wind_first_record_s")
        );
        outln!(
            "  wind, further records (median of {})       {:>9.3} s",
            records,
            g("wind_next_record_s")
        );
        outln!(
            "  wind, amortised over 100 records           {:>9.3} s   (issue target: ≤ 0.5 s)",
            g("wind_amortised_100_s")
        );
        outln!(
            "  road pair (median)                         {:>9.4} s   (issue target: ≤ 0.05 s)",
            g("road_pair_s")
        );
        outln!(
            "  cached record (f32, {:.0} s window)          {:>9.1} MB  (issue target: ≤ 150 MB)",
            g("record_window_s"),
            g("record_bytes") / 1e6
        );
        outln!(
            "  wind model                                 {:>9.1} MB",
            g("model_bytes") / 1e6
        );
        outln!(
            "  peak RSS                                   {:>9.1} MB",
            g("peak_rss_mb")
        );
        outln!("  (figures of this machine at this moment; its speed varies with load)");
    }
    Ok(())
}

/// `wvbi bench simulate`: one simulation of the paper case (reference bridge with all its modes
/// ≤ 5 Hz, vehicle 1, β = 110°, Lane 4, U_3s = 28.16 m/s, wind and road inputs) at 50 and 20 mph on one
/// thread, excluding record generation; the median of `repeats` runs each.
pub fn simulate(c: &Campaign, repeats: usize, json_out: bool) -> Result<()> {
    use wvbi_core::job;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let result = pool.install(|| -> Result<serde_json::Value> {
        let (beta, lane, u3s, vehicle) = (110.0, 4, 28.16, "vehicle1");
        let t = Instant::now();
        let modal = job::campaign_modal_model(c).map_err(anyhow::Error::msg)?;
        let modal_s = t.elapsed().as_secs_f64();
        let veh = c.vehicle(vehicle)?;
        let model = job::wind_model(c, beta, u3s)?;
        let slow = 20.0 * 0.447_04;
        let samples = job::samples_for(c, slow);
        let t = Instant::now();
        let inputs = job::record_inputs(c, &model, &modal, beta, u3s, 0, samples);
        let record_s = t.elapsed().as_secs_f64();
        let road = job::road_record(c, c.spec.numerics.kernels, veh.model.track_distance, 0);
        let mut out = serde_json::Map::new();
        for mph in [50.0, 20.0] {
            let j = job::Job {
                scenario: job::Scenario {
                    beta_deg: beta,
                    lane,
                    u3s,
                    vehicle: vehicle.into(),
                },
                record: 0,
                speed: mph * 0.447_04,
            };
            let mut times = Vec::new();
            let mut last = None;
            for _ in 0..repeats {
                let t = Instant::now();
                let r = job::simulate(c, &modal, &j, &inputs, &road, &[], None)?;
                times.push(t.elapsed().as_secs_f64());
                last = Some(r);
            }
            let r = last.ok_or_else(|| anyhow::anyhow!("no run"))?;
            let ms = median(times) * 1e3;
            out.insert(format!("ms_per_simulation_{}mph", mph as u32), ms.into());
            out.insert(format!("steps_{}mph", mph as u32), r.steps.into());
            out.insert(
                format!("eta_g_{}mph", mph as u32),
                r.assessed(c.spec.solver.assess)
                    .eta_g
                    .map_or(f64::NAN, |m| m.value)
                    .into(),
            );
            if mph == 50.0 {
                out.insert("steps_per_s".into(), (r.steps as f64 / (ms / 1e3)).into());
                out.insert("modes".into(), r.modes.into());
                out.insert("active_modes".into(), r.active_modes.into());
                out.insert("dof".into(), r.dof.into());
            }
        }
        out.insert("modal_model_s".into(), modal_s.into());
        out.insert("record_inputs_s".into(), record_s.into());
        out.insert("repeats".into(), repeats.into());
        Ok(serde_json::Value::Object(out))
    })?;
    if json_out {
        outln!("{}", serde_json::to_string(&result)?);
    } else {
        let g = |k: &str| result[k].as_f64().unwrap_or(f64::NAN);
        outln!(
            "wvbi bench simulate — paper case (β = 110°, Lane 4, 28.16 m/s, vehicle 1), one thread"
        );
        outln!(
            "  modes {} ({} on the vehicle's girder are integrated; the other girder's are exactly decoupled), DOF {}",
            result["modes"], result["active_modes"], result["dof"]
        );
        outln!(
            "  50 mph: {:>8.2} ms per simulation, {} steps (issue target: ≤ 12 ms; this machine's speed varies with load)",
            g("ms_per_simulation_50mph"),
            result["steps_50mph"]
        );
        outln!(
            "  20 mph: {:>8.2} ms per simulation, {} steps",
            g("ms_per_simulation_20mph"),
            result["steps_20mph"]
        );
        outln!("  {:.0} steps/s", g("steps_per_s"));
        outln!("  (not timed above) modal model {:.2} s, one record's wind inputs and deck loads {:.2} s", g("modal_model_s"), g("record_inputs_s"));
    }
    Ok(())
}
