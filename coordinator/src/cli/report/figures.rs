//! The drawing of `wvbi report`'s figures: a small data description of a figure (panels of layers:
//! bands, lines, points, shaded regions; or a polar plot) and one renderer for SVG and PNG through
//! `plotters`. Text is drawn with the DejaVu Sans committed in `coordinator/assets/fonts/` (registered
//! from its bytes, so no system font or fontconfig is needed); SVG text names the generic
//! `sans-serif` family. Series differ by marker and dash as well as by colour, so a greyscale print
//! keeps them apart. Nothing here reads the store: the report builds the description from its tables.

use std::path::Path;

use anyhow::{anyhow, Result};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

/// The font every figure's text is drawn with (DejaVu Sans, its licence beside it).
static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

/// The family name the font is registered under (SVG text names it; viewers fall back to theirs).
const FAMILY: &str = "sans-serif";

/// Registers the committed font once.
pub fn register_font() -> Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the committed font DejaVuSans.ttf cannot be read"))
    }
}

/// Series colours: the Okabe–Ito colour-blind set, ordered so neighbours differ in lightness.
pub const PALETTE: [RGBColor; 6] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 159, 0),
    RGBColor(0, 114, 178),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
];

/// The shaded protocol region (green, as in the paper, light enough to print grey).
pub const PROTOCOL: RGBColor = RGBColor(120, 190, 120);
/// The unsafe region of the polar plots (red, as in the paper).
pub const UNSAFE: RGBColor = RGBColor(230, 120, 110);

/// A point marker.
#[derive(Clone, Copy, Debug)]
pub enum Marker {
    Circle,
    Square,
    Triangle,
    Cross,
}

/// Marker of series `i`.
pub fn marker(i: usize) -> Marker {
    [
        Marker::Circle,
        Marker::Square,
        Marker::Triangle,
        Marker::Cross,
    ][i % 4]
}

/// Colour of series `i`.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// One drawn layer of a panel, in data coordinates.
#[derive(Clone, Debug)]
pub enum Layer {
    /// A filled band between `lo` and `hi` over `x`.
    Band {
        x: Vec<f64>,
        lo: Vec<f64>,
        hi: Vec<f64>,
        colour: RGBColor,
        opacity: f64,
        label: Option<String>,
    },
    /// A polyline, solid or dashed, optionally with markers at its points.
    Line {
        points: Vec<(f64, f64)>,
        colour: RGBColor,
        dashed: bool,
        width: u32,
        marker: Option<Marker>,
        label: Option<String>,
    },
    /// Markers only.
    Points {
        points: Vec<(f64, f64)>,
        colour: RGBColor,
        marker: Marker,
        size: u32,
        filled: bool,
        label: Option<String>,
    },
    /// A filled polygon (the protocol's allowed region).
    Region {
        polygon: Vec<(f64, f64)>,
        colour: RGBColor,
        opacity: f64,
        label: Option<String>,
    },
}

/// One chart of a figure.
#[derive(Clone, Debug)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub log_x: bool,
    pub log_y: bool,
    pub layers: Vec<Layer>,
}

/// A polar plot of U_c(β) (paper Fig. 13): radial m/s, angle β.
#[derive(Clone, Debug)]
pub struct Polar {
    pub title: String,
    /// The radial range's top, m/s.
    pub r_max: f64,
    /// Series: label and (β°, U_c m/s) points in β order; closed around the circle when it spans it.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    /// The envelope the unsafe region lies outside of, (β°, U_c).
    pub envelope: Vec<(f64, f64)>,
}

/// A whole figure.
#[derive(Clone, Debug)]
pub enum Figure {
    /// Panels laid out in `cols` columns, under a figure title when there are several.
    Panels {
        title: String,
        cols: usize,
        panels: Vec<Panel>,
        size: (u32, u32),
    },
    Polar(Polar, (u32, u32)),
}

impl Figure {
    pub fn size(&self) -> (u32, u32) {
        match self {
            Figure::Panels { size, .. } | Figure::Polar(_, size) => *size,
        }
    }
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing a figure: {e}")
}

/// The figure as an SVG document.
pub fn svg(f: &Figure) -> Result<String> {
    register_font()?;
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, f.size()).into_drawing_area();
        draw(&root, f)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// The figure as a PNG file at `path`.
pub fn png(f: &Figure, path: &Path) -> Result<()> {
    register_font()?;
    let root = BitMapBackend::new(path, f.size()).into_drawing_area();
    draw(&root, f)?;
    root.present().map_err(err)?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, f: &Figure) -> Result<()> {
    root.fill(&WHITE).map_err(err)?;
    match f {
        Figure::Panels {
            title,
            cols,
            panels,
            ..
        } => {
            let area = if panels.len() > 1 {
                root.titled(title, (FAMILY, 26)).map_err(err)?
            } else {
                root.clone()
            };
            let entries = legend_entries(panels.iter().flat_map(|p| p.layers.iter()));
            let (plots, legend_area) = if entries.is_empty() {
                (area.clone(), None)
            } else {
                let (w, _) = area.dim_in_pixel();
                let (a, b) = area.split_horizontally(w as i32 - LEGEND_W);
                (a, Some(b))
            };
            let cols = (*cols).max(1);
            let rows = panels.len().div_ceil(cols).max(1);
            let cells = plots.split_evenly((rows, cols));
            for (p, cell) in panels.iter().zip(cells.iter()) {
                let (x0, x1) = p.x;
                let (y0, y1) = p.y;
                match (p.log_x, p.log_y) {
                    (false, false) => panel(cell, p, x0..x1, y0..y1)?,
                    (true, true) => panel(cell, p, (x0..x1).log_scale(), (y0..y1).log_scale())?,
                    (true, false) => panel(cell, p, (x0..x1).log_scale(), y0..y1)?,
                    (false, true) => panel(cell, p, x0..x1, (y0..y1).log_scale())?,
                }
            }
            if let Some(l) = legend_area {
                legend(&l, &entries, 60)?;
            }
        }
        Figure::Polar(p, _) => polar(root, p)?,
    }
    Ok(())
}

fn marker_element<DB: DrawingBackend>(
    m: Marker,
    at: (i32, i32),
    size: u32,
    style: ShapeStyle,
) -> DynElement<'static, DB, (i32, i32)> {
    let s = size as i32;
    match m {
        Marker::Circle => Circle::new(at, s, style).into_dyn(),
        Marker::Square => {
            Rectangle::new([(at.0 - s, at.1 - s), (at.0 + s, at.1 + s)], style).into_dyn()
        }
        Marker::Triangle => Polygon::new(
            vec![
                (at.0, at.1 - s - 1),
                (at.0 - s - 1, at.1 + s),
                (at.0 + s + 1, at.1 + s),
            ],
            style,
        )
        .into_dyn(),
        Marker::Cross => PathElement::new(
            vec![
                (at.0 - s, at.1 - s),
                (at.0 + s, at.1 + s),
                (at.0, at.1),
                (at.0 - s, at.1 + s),
                (at.0 + s, at.1 - s),
            ],
            style.stroke_width(2),
        )
        .into_dyn(),
    }
}

/// Width of the legend column at a figure's right, px.
const LEGEND_W: i32 = 270;

/// One legend line: the mark as its layer draws it, and the label.
#[derive(Clone, Debug)]
pub struct Entry {
    pub label: String,
    pub mark: Mark,
}

/// How a legend entry's mark is drawn.
#[derive(Clone, Debug)]
pub enum Mark {
    Fill(RGBColor, f64),
    Line {
        colour: RGBColor,
        dashed: bool,
        width: u32,
        marker: Option<Marker>,
    },
    Point(RGBColor, Marker, bool),
}

/// The labelled layers' legend entries, each label once, in drawing order.
fn legend_entries<'a>(layers: impl Iterator<Item = &'a Layer>) -> Vec<Entry> {
    let mut out: Vec<Entry> = Vec::new();
    for l in layers {
        let (label, mark) = match l {
            Layer::Band {
                colour,
                opacity,
                label: Some(label),
                ..
            }
            | Layer::Region {
                colour,
                opacity,
                label: Some(label),
                ..
            } => (label, Mark::Fill(*colour, *opacity)),
            Layer::Line {
                colour,
                dashed,
                width,
                marker,
                label: Some(label),
                ..
            } => (
                label,
                Mark::Line {
                    colour: *colour,
                    dashed: *dashed,
                    width: *width,
                    marker: *marker,
                },
            ),
            Layer::Points {
                colour,
                marker,
                filled,
                label: Some(label),
                ..
            } => (label, Mark::Point(*colour, *marker, *filled)),
            _ => continue,
        };
        if !out.iter().any(|e| e.label == *label) {
            out.push(Entry {
                label: label.clone(),
                mark,
            });
        }
    }
    out
}

/// Draws the legend in its own area, one entry per line from `top` px.
fn legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    top: i32,
) -> Result<()> {
    let line_h = 24;
    let x = 8;
    let (w, _) = area.dim_in_pixel();
    let box_h = entries.len() as i32 * line_h + 12;
    area.draw(&Rectangle::new(
        [(2, top - 8), (w as i32 - 6, top - 8 + box_h)],
        RGBColor(150, 150, 150).stroke_width(1),
    ))
    .map_err(err)?;
    for (i, e) in entries.iter().enumerate() {
        let y = top + i as i32 * line_h + 4;
        match &e.mark {
            Mark::Fill(c, o) => {
                area.draw(&Rectangle::new(
                    [(x, y - 7), (x + 26, y + 7)],
                    c.mix(*o).filled(),
                ))
                .map_err(err)?;
            }
            Mark::Line {
                colour,
                dashed,
                width,
                marker: m,
            } => {
                let style = colour.stroke_width(*width);
                if *dashed {
                    for (a, b) in [(0, 8), (13, 21)] {
                        area.draw(&PathElement::new(
                            vec![(x + a, y), (x + b.min(26), y)],
                            style,
                        ))
                        .map_err(err)?;
                    }
                    area.draw(&PathElement::new(vec![(x + 26, y), (x + 26, y)], style))
                        .map_err(err)?;
                } else {
                    area.draw(&PathElement::new(vec![(x, y), (x + 26, y)], style))
                        .map_err(err)?;
                }
                if let Some(m) = m {
                    area.draw(&marker_element::<DB>(*m, (x + 13, y), 4, colour.filled()))
                        .map_err(err)?;
                }
            }
            Mark::Point(c, m, filled) => {
                let style = if *filled {
                    c.filled()
                } else {
                    c.stroke_width(1)
                };
                area.draw(&marker_element::<DB>(*m, (x + 13, y), 4, style))
                    .map_err(err)?;
            }
        }
        area.draw(&Text::new(
            e.label.clone(),
            (x + 36, y),
            (FAMILY, 15)
                .into_font()
                .color(&BLACK)
                .pos(plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Left,
                    plotters::style::text_anchor::VPos::Center,
                )),
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// A tick label: up to 3 significant digits, no trailing zeros.
fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0".into();
    }
    let digits = (2 - v.abs().log10().floor() as i32).clamp(0, 6) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

fn panel<DB, X, Y>(area: &DrawingArea<DB, Shift>, p: &Panel, x: X, y: Y) -> Result<()>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, (FAMILY, 20))
        .margin(12)
        .x_label_area_size(52)
        .y_label_area_size(72)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    let fmt = |v: &f64| tick(*v);
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .x_label_formatter(&fmt)
        .y_label_formatter(&fmt)
        .axis_desc_style((FAMILY, 17))
        .label_style((FAMILY, 15))
        .light_line_style(RGBColor(238, 238, 238))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()
        .map_err(err)?;
    for layer in &p.layers {
        match layer {
            Layer::Region {
                polygon,
                colour,
                opacity,
                ..
            } => {
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        polygon.clone(),
                        colour.mix(*opacity).filled(),
                    )))
                    .map_err(err)?;
            }
            Layer::Band {
                x,
                lo,
                hi,
                colour,
                opacity,
                ..
            } => {
                let mut poly: Vec<(f64, f64)> = x.iter().copied().zip(hi.iter().copied()).collect();
                poly.extend(x.iter().copied().zip(lo.iter().copied()).rev());
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        poly,
                        colour.mix(*opacity).filled(),
                    )))
                    .map_err(err)?;
            }
            Layer::Line {
                points,
                colour,
                dashed,
                width,
                marker: m,
                ..
            } => {
                if points.is_empty() {
                    continue;
                }
                let style = colour.stroke_width(*width);
                if *dashed {
                    chart
                        .draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))
                        .map_err(err)?;
                } else {
                    chart
                        .draw_series(LineSeries::new(points.clone(), style))
                        .map_err(err)?;
                }
                if let Some(m) = *m {
                    let fill = colour.filled();
                    chart
                        .draw_series(points.iter().map(|&pt| {
                            EmptyElement::at(pt) + marker_element::<DB>(m, (0, 0), 4, fill)
                        }))
                        .map_err(err)?;
                }
            }
            Layer::Points {
                points,
                colour,
                marker: m,
                size,
                filled,
                ..
            } => {
                let style = if *filled {
                    colour.filled()
                } else {
                    colour.stroke_width(1)
                };
                let (m, size) = (*m, *size);
                chart
                    .draw_series(points.iter().map(|&pt| {
                        EmptyElement::at(pt) + marker_element::<DB>(m, (0, 0), size, style)
                    }))
                    .map_err(err)?;
            }
        }
    }
    Ok(())
}

/// (β°, r) to the plot's x, y: β = 0° at the top, clockwise (a compass).
fn to_xy(beta_deg: f64, r: f64) -> (f64, f64) {
    let t = beta_deg.to_radians();
    (r * t.sin(), r * t.cos())
}

/// Runs of (β, U_c) points in β order whose neighbours are at most [`POLAR_GAP`] apart.
fn runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    for &p in points {
        match out.last_mut() {
            Some(run) if run.last().is_some_and(|l| p.0 - l.0 <= POLAR_GAP + 1e-9) => run.push(p),
            _ => out.push(vec![p]),
        }
    }
    out
}

/// Points further apart in β than this, degrees, are not joined (no case lies between them).
const POLAR_GAP: f64 = 30.0;
/// Half the sector each computed β stands for at the ends of a run, degrees.
const POLAR_HALF_SECTOR: f64 = 5.0;

/// A run as a polar curve: U_c linear in β between its points, sampled every degree.
fn arc(run: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for w in run.windows(2) {
        let ((b0, u0), (b1, u1)) = (w[0], w[1]);
        let steps = ((b1 - b0).abs().ceil() as usize).max(1);
        for i in 0..steps {
            let t = i as f64 / steps as f64;
            out.push((b0 + t * (b1 - b0), u0 + t * (u1 - u0)));
        }
    }
    if let Some(&l) = run.last() {
        out.push(l);
    }
    out
}

fn polar<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &Polar) -> Result<()> {
    let area = root.titled(&p.title, (FAMILY, 22)).map_err(err)?;
    let (w, h) = area.dim_in_pixel();
    let side = (h as i32 - 40).min(w as i32 - LEGEND_W).max(100);
    let (left, right) = area.split_horizontally(side);
    let (square, bottom) = left.split_vertically(side);
    let r = p.r_max * 1.16;
    let mut chart = ChartBuilder::on(&square)
        .margin(4)
        .build_cartesian_2d(-r..r, -r..r)
        .map_err(err)?;
    let ring =
        |radius: f64| -> Vec<(f64, f64)> { (0..=360).map(|i| to_xy(i as f64, radius)).collect() };
    let unsafe_fill = UNSAFE.mix(0.6).filled();
    // The unsafe region: for every run of computed β, from the lowest lane's U_c to the outer ring.
    for run in runs(&p.envelope) {
        let (Some(&first), Some(&last)) = (run.first(), run.last()) else {
            continue;
        };
        let mut curve = vec![(first.0 - POLAR_HALF_SECTOR, first.1)];
        curve.extend(arc(&run));
        curve.push((last.0 + POLAR_HALF_SECTOR, last.1));
        let mut poly: Vec<(f64, f64)> = curve
            .iter()
            .map(|&(b, u)| to_xy(b, u.min(p.r_max)))
            .collect();
        let (b0, b1) = (curve[0].0, curve[curve.len() - 1].0);
        let steps = ((b1 - b0).ceil() as usize).max(1);
        poly.extend(
            (0..=steps)
                .rev()
                .map(|i| to_xy(b0 + (b1 - b0) * i as f64 / steps as f64, p.r_max)),
        );
        chart
            .draw_series(std::iter::once(Polygon::new(poly, unsafe_fill)))
            .map_err(err)?;
    }
    // Rings every 5 m/s with their labels, spokes every 30°.
    let grid = RGBColor(150, 150, 150);
    let step = if p.r_max > 40.0 { 10.0 } else { 5.0 };
    let mut ring_r = step;
    while ring_r <= p.r_max + 1e-9 {
        chart
            .draw_series(std::iter::once(PathElement::new(
                ring(ring_r),
                grid.stroke_width(1),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{ring_r:.0}"),
                to_xy(15.0, ring_r),
                (FAMILY, 14).into_font().color(&RGBColor(70, 70, 70)),
            )))
            .map_err(err)?;
        ring_r += step;
    }
    let centred = |size| {
        (FAMILY, size)
            .into_font()
            .color(&BLACK)
            .pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Center,
            ))
    };
    for k in 0..12 {
        let b = k as f64 * 30.0;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), to_xy(b, p.r_max)],
                grid.stroke_width(1),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{b:.0}°"),
                to_xy(b, p.r_max * 1.08),
                centred(15),
            )))
            .map_err(err)?;
    }
    let mut entries = Vec::new();
    for (i, (label, pts)) in p.series.iter().enumerate() {
        let c = colour(i);
        let style = c.stroke_width(3);
        for run in runs(pts) {
            let xy: Vec<(f64, f64)> = arc(&run).iter().map(|&(b, u)| to_xy(b, u)).collect();
            if i % 2 == 1 {
                chart
                    .draw_series(DashedLineSeries::new(xy, 8, 5, style))
                    .map_err(err)?;
            } else {
                chart.draw_series(LineSeries::new(xy, style)).map_err(err)?;
            }
        }
        let m = marker(i);
        let fill = c.filled();
        chart
            .draw_series(pts.iter().map(|&(b, u)| {
                EmptyElement::at(to_xy(b, u)) + marker_element::<DB>(m, (0, 0), 5, fill)
            }))
            .map_err(err)?;
        entries.push(Entry {
            label: label.clone(),
            mark: Mark::Line {
                colour: c,
                dashed: i % 2 == 1,
                width: 3,
                marker: Some(m),
            },
        });
    }
    entries.push(Entry {
        label: "unsafe: gust above U_c".into(),
        mark: Mark::Fill(UNSAFE, 0.6),
    });
    legend(&right, &entries, 40)?;
    let notes = [
        "radius: admissible 3-s gust U_c (m/s)",
        "angle: wind incidence β, clockwise",
        "from the top; white sectors: β not",
        "computed",
    ];
    for (i, n) in notes.iter().enumerate() {
        right
            .draw(&Text::new(
                *n,
                (8, 60 + entries.len() as i32 * 24 + 20 + i as i32 * 20),
                (FAMILY, 14).into_font().color(&RGBColor(60, 60, 60)),
            ))
            .map_err(err)?;
    }
    let _ = bottom;
    Ok(())
}
