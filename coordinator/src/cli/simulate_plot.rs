//! `wvbi simulate --plot FILE.svg|png`: one crossing drawn like the paper's Figs 5 and 6 — against the
//! vehicle's position along the deck, (a) the vertical tyre reactions of every wheel (axle and side)
//! and (b) the accident ratios η_o, η_s, η_y of Eqs 5–7 with the limit η = 1 marked. Drawn with the
//! report's renderer (`report::figures`), so the font, palette and output are the same and the SVG
//! is byte for byte the same for the same history.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use wvbi_core::solver::History;
use wvbi_core::vehicle::{ContactDirection, TrackSide, VehicleModel};

use plotters::style::RGBColor;

use super::report::figures::{self, colour, Figure, Layer, Panel, PALETTE};

/// The format of a `--plot` file, from its extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlotFormat {
    Svg,
    Png,
}

/// A `--plot` destination, checked before anything is simulated.
#[derive(Clone, Debug)]
pub struct PlotTarget {
    pub path: PathBuf,
    pub format: PlotFormat,
}

impl PlotTarget {
    /// The target for `path`: `.svg` or `.png` (any case), anything else refused.
    pub fn new(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let format = match ext.as_deref() {
            Some("svg") => PlotFormat::Svg,
            Some("png") => PlotFormat::Png,
            _ => bail!(
                "--plot {}: the file must end in .svg or .png (the extension chooses the format)",
                path.display()
            ),
        };
        Ok(PlotTarget {
            path: path.to_path_buf(),
            format,
        })
    }
}

/// The figure's size in pixels (two panels stacked, legend column at the right).
const SIZE: (u32, u32) = (1400, 1000);

/// The label of wheel `wheel` of `vehicle`: its axle (front/rear, or the position when there are
/// more than two axles) and its side.
fn wheel_label(vehicle: &VehicleModel, wheel: u32) -> String {
    let Some(c) = vehicle
        .contacts
        .iter()
        .find(|c| c.wheel == wheel && c.direction == ContactDirection::Vertical)
    else {
        return format!("wheel {wheel}");
    };
    let mut axles: Vec<f64> = Vec::new();
    for x in vehicle.contacts.iter().map(|c| c.x_offset) {
        if !axles.iter().any(|a| (a - x).abs() < 1e-9) {
            axles.push(x);
        }
    }
    axles.sort_by(|a, b| b.total_cmp(a));
    let axle = match axles.iter().position(|a| (a - c.x_offset).abs() < 1e-9) {
        _ if axles.len() == 1 => String::new(),
        Some(0) => "front ".to_string(),
        Some(1) if axles.len() == 2 => "rear ".to_string(),
        _ => format!("axle at {:+.2} m, ", c.x_offset),
    };
    let sides = vehicle
        .contacts
        .iter()
        .filter(|o| o.direction == ContactDirection::Vertical && o.track != c.track)
        .count();
    let side = match (sides, c.track) {
        (0, _) => "",
        (_, TrackSide::Windward) => "windward ",
        (_, TrackSide::Leeward) => "leeward ",
    };
    let what = format!("{axle}{side}");
    if what.is_empty() {
        format!("F_z (wheel {wheel})")
    } else {
        format!("F_z {what}(wheel {wheel})")
    }
}

/// Polylines of `(x, y)` split where `y` is not finite (η is undefined there).
fn pieces(x: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for (&a, &b) in x.iter().zip(y) {
        if a.is_finite() && b.is_finite() {
            if let Some(last) = out.last_mut() {
                last.push((a, b));
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|p| !p.is_empty());
    out
}

/// `(lo, hi)` of the finite values, widened by 5 % (and to a unit span when flat).
fn range(values: impl Iterator<Item = f64>, include: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values
        .chain(include.iter().copied())
        .filter(|v| v.is_finite())
    {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 };
    (lo - pad, hi + pad)
}

/// The accident ratios' colours: the palette's two after the four wheels', and Okabe–Ito sky blue, so
/// no ratio looks like a wheel in the figure's one legend.
const ETA_COLOURS: [RGBColor; 3] = [PALETTE[4], PALETTE[5], RGBColor(86, 180, 233)];

/// The η = 1 line (dark grey, dashed: distinct from every series).
const LIMIT: RGBColor = RGBColor(90, 90, 90);

/// Adds `(x, y)` as solid lines (one legend entry however many pieces). A history has thousands of
/// points: dashes would break into noise, so series differ by colour only.
fn series(layers: &mut Vec<Layer>, x: &[f64], y: &[f64], c: RGBColor, label: String) {
    for (k, pts) in pieces(x, y).into_iter().enumerate() {
        layers.push(Layer::Line {
            points: pts,
            colour: c,
            dashed: false,
            width: 1,
            marker: None,
            label: (k == 0).then(|| label.clone()),
        });
    }
}

/// Draws the crossing of `h` (columns t, x_vehicle, fz_*, eta_*) to `target`, under `title`.
pub fn plot(target: &PlotTarget, h: &History, vehicle: &VehicleModel, title: &str) -> Result<()> {
    let Some(x) = h.column("x_vehicle") else {
        bail!("--plot: the history has no x_vehicle column");
    };
    let mut fz_layers = Vec::new();
    let mut fz_values = Vec::new();
    for (i, name) in h
        .columns
        .iter()
        .filter(|c| c.starts_with("fz_"))
        .enumerate()
    {
        let col = h.column(name).unwrap_or_default();
        let kn: Vec<f64> = col.iter().map(|v| v / 1e3).collect();
        let label = name
            .strip_prefix("fz_")
            .and_then(|w| w.parse::<u32>().ok())
            .map_or_else(|| name.clone(), |w| wheel_label(vehicle, w));
        series(&mut fz_layers, &x, &kn, colour(i), label);
        fz_values.extend(kn);
    }
    let x_range = range(x.iter().copied(), &[]);
    let x_label = "vehicle position along the deck x (m)".to_string();
    let mut panels = vec![Panel {
        title: "(a) vertical tyre reactions".into(),
        x_label: x_label.clone(),
        y_label: "vertical reaction F_z (kN)".into(),
        x: x_range,
        y: range(fz_values.into_iter(), &[]),
        log_x: false,
        log_y: false,
        layers: fz_layers,
    }];
    let etas = [
        ("eta_o", "η_o overturning (Eq. 5)"),
        ("eta_s", "η_s sideslip (Eq. 6)"),
        ("eta_y", "η_y yawing (Eq. 7)"),
    ];
    if etas.iter().any(|(c, _)| h.column(c).is_some()) {
        let mut layers = Vec::new();
        let mut values = Vec::new();
        for (i, (name, label)) in etas.iter().enumerate() {
            if let Some(col) = h.column(name) {
                series(&mut layers, &x, &col, ETA_COLOURS[i], (*label).to_string());
                values.extend(col);
            }
        }
        layers.push(Layer::Line {
            points: vec![(x_range.0, 1.0), (x_range.1, 1.0)],
            colour: LIMIT,
            dashed: true,
            width: 2,
            marker: None,
            label: Some("η = 1: limit of safety".into()),
        });
        panels.push(Panel {
            title: "(b) accident ratios".into(),
            x_label,
            y_label: "accident ratio η (-)".into(),
            x: x_range,
            y: range(values.into_iter(), &[0.0, 1.0]),
            log_x: false,
            log_y: false,
            layers,
        });
    }
    if panels.len() == 1 {
        // A single panel carries the figure's title (the renderer titles only several).
        panels[0].title = title.to_string();
    }
    let fig = Figure::Panels {
        title: title.to_string(),
        cols: 1,
        panels,
        size: SIZE,
    };
    match target.format {
        PlotFormat::Svg => {
            let text = figures::svg(&fig)?;
            super::npy::write_atomic(&target.path, |w| {
                use std::io::Write;
                w.write_all(text.as_bytes())
            })?;
        }
        PlotFormat::Png => figures::png(&fig, &target.path)?,
    }
    outln!("wrote {}", target.path.display());
    Ok(())
}

/// The speed as the title shows it: km/h and mph.
pub fn speed_text(speed_mps: f64) -> String {
    format!(
        "{:.1} km/h ({:.1} mph)",
        speed_mps * 3.6,
        speed_mps / 0.447_04
    )
}
