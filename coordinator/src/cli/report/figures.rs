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
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok()
    });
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
    [Marker::Circle, Marker::Square, Marker::Triangle, Marker::Cross][i % 4]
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
    /// Where the legend goes.
    pub legend: SeriesLabelPosition,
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
            let cols = (*cols).max(1);
            let rows = panels.len().div_ceil(cols).max(1);
            let cells = area.split_evenly((rows, cols));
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
        Marker::Square => Rectangle::new([(at.0 - s, at.1 - s), (at.0 + s, at.1 + s)], style).into_dyn(),
        Marker::Triangle => Polygon::new(
            vec![(at.0, at.1 - s - 1), (at.0 - s - 1, at.1 + s), (at.0 + s + 1, at.1 + s)],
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
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .axis_desc_style((FAMILY, 17))
        .label_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()
        .map_err(err)?;
    let mut labelled = false;
    for layer in &p.layers {
        match layer {
            Layer::Region {
                polygon,
                colour,
                opacity,
                label,
            } => {
                let style = colour.mix(*opacity).filled();
                let a = chart
                    .draw_series(std::iter::once(Polygon::new(polygon.clone(), style)))
                    .map_err(err)?;
                if let Some(l) = label {
                    labelled = true;
                    a.label(l).legend(move |(x, y)| {
                        Rectangle::new([(x, y - 6), (x + 20, y + 6)], style)
                    });
                }
            }
            Layer::Band {
                x,
                lo,
                hi,
                colour,
                opacity,
                label,
            } => {
                let mut poly: Vec<(f64, f64)> = x.iter().copied().zip(hi.iter().copied()).collect();
                poly.extend(x.iter().copied().zip(lo.iter().copied()).rev());
                let style = colour.mix(*opacity).filled();
                let a = chart
                    .draw_series(std::iter::once(Polygon::new(poly, style)))
                    .map_err(err)?;
                if let Some(l) = label {
                    labelled = true;
                    a.label(l).legend(move |(x, y)| {
                        Rectangle::new([(x, y - 6), (x + 20, y + 6)], style)
                    });
                }
            }
            Layer::Line {
                points,
                colour,
                dashed,
                width,
                marker: m,
                label,
            } => {
                let style = colour.stroke_width(*width);
                let a = if *dashed {
                    chart
                        .draw_series(DashedLineSeries::new(points.clone(), 8, 5, style))
                        .map_err(err)?
                } else {
                    chart
                        .draw_series(LineSeries::new(points.clone(), style))
                        .map_err(err)?
                };
                let (d, m) = (*dashed, *m);
                let fill = colour.filled();
                if let Some(l) = label {
                    labelled = true;
                    a.label(l).legend(move |(x, y)| {
                        let (first, second) = if d {
                            (vec![(0, 0), (7, 0)], vec![(13, 0), (20, 0)])
                        } else {
                            (vec![(0, 0), (20, 0)], vec![])
                        };
                        EmptyElement::at((x, y))
                            + PathElement::new(first, style)
                            + PathElement::new(second, style)
                            + match m {
                                Some(m) => marker_element::<DB>(m, (10, 0), 4, fill),
                                None => PathElement::new(vec![], style).into_dyn(),
                            }
                    });
                }
                if let Some(m) = m {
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
                label,
            } => {
                let style = if *filled {
                    colour.filled()
                } else {
                    colour.stroke_width(1)
                };
                let (m, size) = (*m, *size);
                let a = chart
                    .draw_series(points.iter().map(|&pt| {
                        EmptyElement::at(pt) + marker_element::<DB>(m, (0, 0), size, style)
                    }))
                    .map_err(err)?;
                if let Some(l) = label {
                    labelled = true;
                    a.label(l)
                        .legend(move |(x, y)| marker_element::<DB>(m, (x + 10, y), size.max(3), style));
                }
            }
        }
    }
    if labelled {
        chart
            .configure_series_labels()
            .position(p.legend.clone())
            .label_font((FAMILY, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(150, 150, 150))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// (β°, r) to the plot's x, y: β = 0° at the top, clockwise (a compass).
fn to_xy(beta_deg: f64, r: f64) -> (f64, f64) {
    let t = beta_deg.to_radians();
    (r * t.sin(), r * t.cos())
}

fn polar<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, p: &Polar) -> Result<()> {
    let (w, h) = root.dim_in_pixel();
    // A square plotting area with room for the title, the angle labels and the legend.
    let legend_w = 250i32;
    let side = (h as i32 - 90).min(w as i32 - legend_w - 90).max(100);
    let area = root.titled(&p.title, (FAMILY, 22)).map_err(err)?;
    let plot = area.margin(10, 10, 40, 10);
    let plot = plot
        .split_horizontally(side + 60)
        .0;
    let r = p.r_max * 1.18;
    let mut chart = ChartBuilder::on(&plot)
        .margin(20)
        .build_cartesian_2d(-r..r, -r..r)
        .map_err(err)?;
    let ring = |radius: f64| -> Vec<(f64, f64)> {
        (0..=180).map(|i| to_xy(i as f64 * 2.0, radius)).collect()
    };
    // The unsafe region: outside the envelope, up to the outer ring.
    if p.envelope.len() >= 2 {
        chart
            .draw_series(std::iter::once(Polygon::new(ring(p.r_max), UNSAFE.mix(0.55).filled())))
            .map_err(err)?;
        let inner: Vec<(f64, f64)> = p.envelope.iter().map(|&(b, u)| to_xy(b, u)).collect();
        chart
            .draw_series(std::iter::once(Polygon::new(inner, WHITE.filled())))
            .map_err(err)?;
    }
    // Rings every 5 m/s with their labels, spokes every 30°.
    let grid = RGBColor(170, 170, 170);
    let mut ring_r = 5.0;
    while ring_r <= p.r_max + 1e-9 {
        chart
            .draw_series(std::iter::once(PathElement::new(ring(ring_r), grid.stroke_width(1))))
            .map_err(err)?;
        let at = to_xy(15.0, ring_r);
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{ring_r:.0}"),
                at,
                (FAMILY, 13).into_font().color(&RGBColor(90, 90, 90)),
            )))
            .map_err(err)?;
        ring_r += 5.0;
    }
    for k in 0..12 {
        let b = k as f64 * 30.0;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), to_xy(b, p.r_max)],
                grid.stroke_width(1),
            )))
            .map_err(err)?;
        let (x, y) = to_xy(b, p.r_max * 1.09);
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{b:.0}°"),
                (x, y),
                (FAMILY, 15)
                    .into_font()
                    .color(&BLACK)
                    .pos(plotters::style::text_anchor::Pos::new(
                        plotters::style::text_anchor::HPos::Center,
                        plotters::style::text_anchor::VPos::Center,
                    )),
            )))
            .map_err(err)?;
    }
    for (i, (label, pts)) in p.series.iter().enumerate() {
        let c = colour(i);
        let xy: Vec<(f64, f64)> = pts.iter().map(|&(b, u)| to_xy(b, u)).collect();
        let mut closed = xy.clone();
        if let Some(&first) = xy.first() {
            closed.push(first);
        }
        let style = c.stroke_width(3);
        if i % 2 == 1 {
            chart
                .draw_series(DashedLineSeries::new(closed, 8, 5, style))
                .map_err(err)?;
        } else {
            chart
                .draw_series(LineSeries::new(closed, style))
                .map_err(err)?;
        }
        let m = marker(i);
        let fill = c.filled();
        chart
            .draw_series(
                xy.iter()
                    .map(|&pt| EmptyElement::at(pt) + marker_element::<DB>(m, (0, 0), 5, fill)),
            )
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (20, 0)], style)
                    + marker_element::<DB>(m, (10, 0), 5, fill)
            });
    }
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(-r * 0.0, -r * 0.0), (0.0, 0.0)],
            UNSAFE.mix(0.55).filled(),
        )))
        .map_err(err)?
        .label("unsafe: U_3s above U_c")
        .legend(|(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], UNSAFE.mix(0.55).filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::Coordinate(side + 70, 60))
        .label_font((FAMILY, 15))
        .background_style(WHITE)
        .border_style(RGBColor(150, 150, 150))
        .draw()
        .map_err(err)?;
    let note = "radius: admissible 3-s gust U_c, m/s; angle: wind incidence β, clockwise from the top";
    area.draw(&Text::new(
        note,
        (10, h as i32 - 78),
        (FAMILY, 14).into_font().color(&RGBColor(60, 60, 60)),
    ))
    .map_err(err)?;
    Ok(())
}
