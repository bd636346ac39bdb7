//! The quick-look reports behind `wvbi inputs … --stats`: measured against target σ, PSD at a few
//! frequencies and co-coherence at a few separations.

use serde::Serialize;

use super::{band_mean, mean_variance, welch_cross, welch_psd};
use crate::config::PointKind;
use crate::road::iso8608::displacement_psd;
use crate::road::profile::Track;
use crate::road::{RoadGenerator, RoadProfile};
use crate::wind::{Frame, Sample, WindField, WindModel};

/// One measured-vs-target figure.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub what: String,
    pub measured: f64,
    pub target: f64,
}

impl Check {
    fn new(what: String, measured: f64, target: f64) -> Self {
        Check {
            what,
            measured,
            target,
        }
    }
}

/// GP-frame series (û, v̂, ŵ) of field point `j`, whatever frame the field is in (v̂ of a mirrored record
/// has its sign flipped, which no statistic here sees).
fn gp_series<T: Sample>(model: &WindModel, field: &WindField<T>, j: usize) -> [Vec<f64>; 3] {
    let get = |c: usize| {
        field
            .series(c, j)
            .iter()
            .map(|v| v.to_f64())
            .collect::<Vec<f64>>()
    };
    let (a, b, w) = (get(0), get(1), get(2));
    match field.frame {
        Frame::Gp => [a, b, w],
        Frame::Deck => {
            let g = model.geometry;
            let sign = if field.mirrored { -1.0 } else { 1.0 };
            let u: Vec<f64> = a
                .iter()
                .zip(&b)
                .map(|(ux, uy)| g.deck_to_along(sign * ux, *uy))
                .collect();
            // The rotation is orthonormal: v̂ = u^x sin β − u^y cos β.
            let (sb, cb) = (g.beta_deg.to_radians().sin(), g.beta_deg.to_radians().cos());
            let v: Vec<f64> = a
                .iter()
                .zip(&b)
                .map(|(ux, uy)| sign * ux * sb - uy * cb)
                .collect();
            [u, v, w]
        }
    }
}

/// Wind record checks at three deck points (first, highest, last) and three separations.
pub fn wind_report<T: Sample>(model: &WindModel, field: &WindField<T>) -> Vec<Check> {
    let deck: Vec<usize> = (0..field.n_points)
        .filter(|&j| field.points[j].kind == PointKind::Deck)
        .collect();
    if deck.len() < 2 {
        return Vec::new();
    }
    let highest = *deck
        .iter()
        .max_by(|a, b| field.points[**a].z.total_cmp(&field.points[**b].z))
        .unwrap_or(&deck[0]);
    let picks = [deck[0], highest, deck[deck.len() - 1]];
    let seg = (1usize << 14).min(field.n_steps);
    let mut out = Vec::new();
    let names = ["u", "v", "w"];
    for &j in &picks {
        let mj = field.points[j].model_index;
        let s = gp_series(model, field, j);
        let x = field.points[j].x_deck;
        for c in 0..3 {
            let (_, var) = mean_variance(s[c].iter().copied());
            out.push(Check::new(
                format!("sigma_{} at x={x:.1} m (band target)", names[c]),
                var.sqrt(),
                model.band_variance(c, mj).sqrt(),
            ));
        }
        if seg >= 256 {
            let (fr, psd, _) = welch_psd(&s[0], field.dt, seg);
            for f0 in [0.01, 0.1, 1.0, 3.0] {
                if f0 * 1.2 > model.settings.f_max_hz || f0 < 5.0 / (seg as f64 * field.dt) {
                    continue;
                }
                let (est, _) = band_mean(&fr, &psd, f0 * 0.8, f0 * 1.2);
                let tv: Vec<f64> = fr
                    .iter()
                    .filter(|f| **f >= f0 * 0.8 && **f <= f0 * 1.2)
                    .map(|f| model.target_psd(0, mj, *f))
                    .collect();
                out.push(Check::new(
                    format!("PSD_u at x={x:.1} m, {f0} Hz"),
                    est,
                    tv.iter().sum::<f64>() / tv.len() as f64,
                ));
            }
        }
    }
    if seg >= 256 {
        let j = highest;
        let su = gp_series(model, field, j);
        for step in [1usize, 2, 5] {
            let Some(&m) = deck
                .iter()
                .find(|&&m| m == j + step)
                .or_else(|| deck.iter().find(|&&m| m + step == j))
            else {
                continue;
            };
            let sm = gp_series(model, field, m);
            let cs = welch_cross(&su[0], &sm[0], field.dt, seg);
            let (lo, hi) = (0.05, 0.15);
            let (g, _) = cs.co_coherence(lo, hi);
            let (mj, mm) = (field.points[j].model_index, field.points[m].model_index);
            let (mut num, mut den) = (0.0, 0.0);
            for &f in cs.freqs.iter().filter(|f| **f >= lo && **f <= hi) {
                let w = (model.target_psd(0, mj, f) * model.target_psd(0, mm, f)).sqrt();
                num += w * model.target_coherence(0, mj, mm, f);
                den += w;
            }
            let sep = (field.points[j].x_deck - field.points[m].x_deck).abs();
            out.push(Check::new(
                format!("co-coherence_u, {sep:.1} m apart, {lo}-{hi} Hz"),
                g,
                num / den,
            ));
        }
    }
    out
}

/// Road record checks: σ of each track, PSD at a few spatial frequencies, two-track coherence.
pub fn road_report(generator: &RoadGenerator, profile: &RoadProfile) -> Vec<Check> {
    let mut out = Vec::new();
    let target = generator.band_variance().sqrt();
    for (name, t) in [("windward", Track::Windward), ("leeward", Track::Leeward)] {
        let (_, v) = mean_variance(profile.track(t).iter().copied());
        out.push(Check::new(
            format!("sigma {name} (m; long waves make one record vary)"),
            v.sqrt(),
            target,
        ));
    }
    let seg = (1usize << 14).min(profile.windward.len());
    let cs = welch_cross(&profile.windward, &profile.leeward, profile.dx, seg);
    let s = &generator.settings;
    for n0 in [0.02, 0.1, 0.5, 2.0, 10.0] {
        if n0 * 1.2 > s.n_max || n0 < 5.0 / (seg as f64 * profile.dx) {
            continue;
        }
        let (est, _) = band_mean(&cs.freqs, &cs.pxx, n0 * 0.8, n0 * 1.2);
        let tv: Vec<f64> = cs
            .freqs
            .iter()
            .filter(|f| **f >= n0 * 0.8 && **f <= n0 * 1.2)
            .map(|f| displacement_psd(s, *f))
            .collect();
        out.push(Check::new(
            format!("G_d windward at {n0} cycles/m"),
            est,
            tv.iter().sum::<f64>() / tv.len() as f64,
        ));
    }
    let d = generator.track_distance;
    for (lo, hi) in [(0.01, 0.03), (0.03, 0.08), (0.08, 0.2)] {
        let (g, _) = cs.co_coherence(lo, hi);
        let (mut num, mut den) = (0.0, 0.0);
        for &f in cs.freqs.iter().filter(|f| **f >= lo && **f <= hi) {
            let w = displacement_psd(s, f);
            num += w * generator.coherence.gamma(f, d);
            den += w;
        }
        out.push(Check::new(
            format!("two-track coherence {lo}-{hi} cycles/m (d = {d} m)"),
            g,
            num / den,
        ));
    }
    out
}
