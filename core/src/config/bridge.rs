//! Bridge geometry (docs/physics.md §0 and §3): piers and spans, girders and lanes, the deck height profile and
//! the layout of the points where wind is generated (paper §3.2, Fig. 3a: deck nodes denser in the main
//! span, plus points on the approach platforms).
//!
//! Axes (docs/physics.md §0): x along the deck, eastward from P1 (west abutment, x = 0) to the east abutment;
//! y horizontal, northward; z up. The structural properties of the same bridge are added to this file by
//! the solver; nothing here is duplicated elsewhere.

use serde::{Deserialize, Serialize};

use super::{check_range, parse_toml};
use crate::error::ConfigError;

/// The bridge geometry file as written by the user.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BridgeSpec {
    pub name: String,
    pub deck: DeckSpec,
    pub girders: Vec<GirderSpec>,
    pub lanes: Vec<LaneSpec>,
    pub wind_nodes: WindNodeSpec,
    /// Structural properties for the project's FE model of the deck (`modal::fe`); defaults to the
    /// reference bridge's when absent.
    #[serde(default)]
    pub structure: Option<crate::modal::fe::StructureSpec>,
}

/// The deck: spans from the west abutment eastwards and the height profile.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DeckSpec {
    /// Span lengths in metres, from P1 eastwards; piers are numbered P1 … P(n+1).
    pub spans_m: Vec<f64>,
    /// Height of the solid edge barriers above the deck surface, m.
    pub barrier_height_m: f64,
    /// Height of the deck above ground (or water) along x: the z_j of the wind profile.
    pub height: HeightProfile,
}

/// Deck height above ground along the deck.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum HeightProfile {
    /// A parabolic vertical (crest) curve with its vertex at (`crest_x_m`, `crest_z_m`) passing through
    /// (`ref_x_m`, `ref_z_m`).
    Parabola {
        crest_x_m: f64,
        crest_z_m: f64,
        ref_x_m: f64,
        ref_z_m: f64,
    },
    /// Linear interpolation in a table of `[x, z]` points (x increasing; constant beyond the ends).
    Table { points: Vec<[f64; 2]> },
}

/// One box girder (beam line) of the deck.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GirderSpec {
    pub name: String,
    /// Transverse position of the girder axis from the deck centreline, m, +y northward.
    pub y_m: f64,
    /// Width of the girder's deck, m (the aerodynamic reference length B of its coefficients).
    pub width_m: f64,
}

/// A traffic lane: which girder carries it, where its centre lies and which way it runs.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LaneSpec {
    pub id: u32,
    pub girder: String,
    /// Transverse offset of the lane centre from its girder's axis, m, +y northward.
    pub offset_m: f64,
    pub direction: Direction,
}

/// Driving direction of a lane.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Driving +x (west to east).
    Eastbound,
    /// Driving −x (east to west).
    Westbound,
}

/// Where the wind is generated.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WindNodeSpec {
    /// Deck segments, contiguous from x = 0 to the deck length: `intervals` equal intervals each.
    pub deck: Vec<NodeSegment>,
    /// Distances beyond each abutment (m) of the approach-platform points, on both ends of the deck, so
    /// that either driving direction has wind on its approach. Each platform point takes the height of
    /// its abutment **(choice)**.
    pub platform_offsets_m: Vec<f64>,
}

/// Equal intervals between `from_m` and `to_m`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NodeSegment {
    pub from_m: f64,
    pub to_m: f64,
    pub intervals: u32,
}

/// Whether a wind point lies on the deck or on an approach platform.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum PointKind {
    Deck,
    Platform,
}

/// A point where wind is generated, in deck axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindPoint {
    pub kind: PointKind,
    pub x: f64,
    /// Height above ground, m.
    pub z: f64,
}

/// A lane as the solver uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    pub id: u32,
    pub girder: usize,
    /// Transverse position of the lane centre from the deck centreline, m.
    pub y: f64,
    pub offset_from_girder: f64,
    pub direction: Direction,
}

/// A validated bridge geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Bridge {
    pub spec: BridgeSpec,
    /// x of each pier, P1 = 0.
    pub pier_x: Vec<f64>,
    pub length: f64,
    pub lanes: Vec<Lane>,
    /// Wind points sorted by x: west platform, deck, east platform.
    pub wind_points: Vec<WindPoint>,
}

/// The most deck wind intervals a bridge file may give, all `wind_nodes.deck` segments together (each
/// is a point of the wind field, whose generation grows with the square of their number).
pub const MAX_DECK_INTERVALS: u64 = 10_000;

impl Bridge {
    /// Parses and validates a bridge geometry file.
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        let spec: BridgeSpec = parse_toml(file, text)?;
        Self::from_spec(file, spec)
    }

    /// Validates a parsed specification.
    pub fn from_spec(file: &str, spec: BridgeSpec) -> Result<Self, ConfigError> {
        if spec.deck.spans_m.is_empty() {
            return Err(ConfigError::invalid(
                file,
                "deck.spans_m",
                "needs at least one span",
            ));
        }
        let mut pier_x = vec![0.0];
        for (i, &s) in spec.deck.spans_m.iter().enumerate() {
            check_range(file, &format!("deck.spans_m[{i}]"), s, 1.0, 5000.0)?;
            pier_x.push(pier_x[i] + s);
        }
        let length = *pier_x.last().unwrap_or(&0.0);
        check_range(
            file,
            "deck.barrier_height_m",
            spec.deck.barrier_height_m,
            0.0,
            10.0,
        )?;
        match &spec.deck.height {
            HeightProfile::Parabola {
                crest_x_m,
                crest_z_m,
                ref_x_m,
                ref_z_m,
            } => {
                check_range(file, "deck.height.crest_z_m", *crest_z_m, 1.0, 1000.0)?;
                check_range(file, "deck.height.ref_z_m", *ref_z_m, 1.0, 1000.0)?;
                check_range(file, "deck.height.crest_x_m", *crest_x_m, -1e4, 1e4)?;
                check_range(file, "deck.height.ref_x_m", *ref_x_m, -1e4, 1e4)?;
                if (ref_x_m - crest_x_m).abs() < 1e-6 {
                    return Err(ConfigError::invalid(
                        file,
                        "deck.height.ref_x_m",
                        "must differ from crest_x_m",
                    ));
                }
            }
            HeightProfile::Table { points } => {
                // A NaN x would also break the interpolation's search (`deck_height`).
                if let Some(k) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
                    return Err(ConfigError::invalid(
                        file,
                        format!("deck.height.points[{k}]"),
                        format!(
                            "[{}, {}] is not a point; allowed: finite numbers [x, z] in m",
                            points[k][0], points[k][1]
                        ),
                    ));
                }
                if points.is_empty() || points.windows(2).any(|w| w[1][0] <= w[0][0]) {
                    return Err(ConfigError::invalid(
                        file,
                        "deck.height.points",
                        "needs at least one [x, z] point with x strictly increasing",
                    ));
                }
            }
        }
        if spec.girders.is_empty() {
            return Err(ConfigError::invalid(
                file,
                "girders",
                "needs at least one girder",
            ));
        }
        for (i, g) in spec.girders.iter().enumerate() {
            check_range(
                file,
                &format!("girders[{i}].width_m"),
                g.width_m,
                1.0,
                100.0,
            )?;
            check_range(file, &format!("girders[{i}].y_m"), g.y_m, -100.0, 100.0)?;
        }
        let names: Vec<&str> = spec.girders.iter().map(|g| g.name.as_str()).collect();
        let mut lanes = Vec::new();
        for (i, l) in spec.lanes.iter().enumerate() {
            let girder = names.iter().position(|n| *n == l.girder).ok_or_else(|| {
                ConfigError::invalid(
                    file,
                    format!("lanes[{i}].girder"),
                    format!(
                        "unknown girder `{}`; allowed: {}",
                        l.girder,
                        names.join(", ")
                    ),
                )
            })?;
            if lanes.iter().any(|x: &Lane| x.id == l.id) {
                return Err(ConfigError::invalid(
                    file,
                    format!("lanes[{i}].id"),
                    format!("lane {} is defined twice", l.id),
                ));
            }
            check_range(
                file,
                &format!("lanes[{i}].offset_m"),
                l.offset_m,
                -50.0,
                50.0,
            )?;
            lanes.push(Lane {
                id: l.id,
                girder,
                y: spec.girders[girder].y_m + l.offset_m,
                offset_from_girder: l.offset_m,
                direction: l.direction,
            });
        }
        if lanes.is_empty() {
            return Err(ConfigError::invalid(
                file,
                "lanes",
                "needs at least one lane",
            ));
        }
        // Deck wind nodes: contiguous segments covering [0, length].
        let segs = &spec.wind_nodes.deck;
        if segs.is_empty() {
            return Err(ConfigError::invalid(
                file,
                "wind_nodes.deck",
                "needs at least one segment",
            ));
        }
        let tol = 1e-6 * length.max(1.0);
        let mut expect = 0.0;
        let mut deck_x = vec![0.0];
        let mut intervals = 0u64;
        for (i, s) in segs.iter().enumerate() {
            let key = format!("wind_nodes.deck[{i}]");
            // A NaN would pass the comparisons below and reach the deck height's interpolation.
            for (k, v) in [("from_m", s.from_m), ("to_m", s.to_m)] {
                if !v.is_finite() {
                    return Err(ConfigError::invalid(
                        file,
                        format!("{key}.{k}"),
                        format!("{v} is not a position; allowed: a finite x in m, from 0 to the deck length {length} m"),
                    ));
                }
            }
            // Every interval adds a wind point; an unbounded count would exhaust memory here.
            intervals += u64::from(s.intervals);
            if intervals > MAX_DECK_INTERVALS {
                return Err(ConfigError::invalid(
                    file,
                    format!("{key}.intervals"),
                    format!(
                        "{} makes {intervals} deck intervals in all; allowed: at most {MAX_DECK_INTERVALS} in all",
                        s.intervals
                    ),
                ));
            }
            if (s.from_m - expect).abs() > tol {
                return Err(ConfigError::invalid(
                    file,
                    format!("{key}.from_m"),
                    format!("{} leaves a gap or overlap; segments must be contiguous, this one must start at {expect}", s.from_m),
                ));
            }
            if s.to_m <= s.from_m || s.intervals == 0 {
                return Err(ConfigError::invalid(
                    file,
                    key,
                    "needs to_m > from_m and intervals ≥ 1",
                ));
            }
            for k in 1..=s.intervals {
                deck_x.push(s.from_m + (s.to_m - s.from_m) * k as f64 / s.intervals as f64);
            }
            expect = s.to_m;
        }
        if (expect - length).abs() > tol {
            return Err(ConfigError::invalid(
                file,
                "wind_nodes.deck",
                format!("segments end at {expect} m but the deck (sum of deck.spans_m) is {length} m long"),
            ));
        }
        let mut offs = spec.wind_nodes.platform_offsets_m.clone();
        for (i, &o) in offs.iter().enumerate() {
            check_range(
                file,
                &format!("wind_nodes.platform_offsets_m[{i}]"),
                o,
                1e-3,
                1e4,
            )?;
        }
        offs.sort_by(f64::total_cmp);
        offs.dedup();
        let mut bridge = Bridge {
            spec,
            pier_x,
            length,
            lanes,
            wind_points: Vec::new(),
        };
        let (z_west, z_east) = (bridge.deck_height(0.0), bridge.deck_height(length));
        let mut pts: Vec<WindPoint> = offs
            .iter()
            .rev()
            .map(|&o| WindPoint {
                kind: PointKind::Platform,
                x: -o,
                z: z_west,
            })
            .collect();
        pts.extend(deck_x.iter().map(|&x| WindPoint {
            kind: PointKind::Deck,
            x,
            z: bridge.deck_height(x),
        }));
        pts.extend(offs.iter().map(|&o| WindPoint {
            kind: PointKind::Platform,
            x: length + o,
            z: z_east,
        }));
        if let Some(p) = pts.iter().find(|p| p.z.is_nan() || p.z <= 0.5) {
            return Err(ConfigError::invalid(
                file,
                "deck.height",
                format!(
                    "deck height {:.3} m at x = {:.1} m; it must stay above 0.5 m",
                    p.z, p.x
                ),
            ));
        }
        bridge.wind_points = pts;
        Ok(bridge)
    }

    /// Deck height above ground at x (clamped to the deck).
    pub fn deck_height(&self, x: f64) -> f64 {
        let x = x.clamp(0.0, self.length);
        match &self.spec.deck.height {
            HeightProfile::Parabola {
                crest_x_m,
                crest_z_m,
                ref_x_m,
                ref_z_m,
            } => {
                let a = (crest_z_m - ref_z_m) / (ref_x_m - crest_x_m).powi(2);
                crest_z_m - a * (x - crest_x_m).powi(2)
            }
            HeightProfile::Table { points } => crate::stats::interp_linear_table(points, x),
        }
    }

    /// The lane with this id, or an error listing the allowed ids.
    pub fn lane(&self, id: u32) -> Result<&Lane, crate::error::InputError> {
        self.lanes
            .iter()
            .find(|l| l.id == id)
            .ok_or_else(|| crate::error::InputError::OutOfRange {
                what: "lane",
                value: id.to_string(),
                allowed: self
                    .lanes
                    .iter()
                    .map(|l| l.id.to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Number of deck wind nodes.
    pub fn deck_node_count(&self) -> usize {
        self.wind_points
            .iter()
            .filter(|p| p.kind == PointKind::Deck)
            .count()
    }
}
