//! The project's own finite-element beam model of the reference (Orwell-like) bridge deck and its modes
//! (paper §3.1; docs/physics.md §3), producing a [`ModalModel`] with unit-modal-mass shapes at the FE nodes.
//!
//! # Model
//! - **Beam lines.** Each girder (`Bridge::spec.girders`) is an independent straight line of 3D
//!   Euler–Bernoulli beam elements along x from 0 to `Bridge::length`, through the centroid of its box
//!   (as in the paper's ABAQUS model: two independent lines of beam elements, each on its own piers).
//!   6 DOF per node: u, v, w, θx, θy, θz (θy = −∂w/∂x,
//!   θz = ∂v/∂x). Every span is divided into ⌈span / `element_length_m`⌉ equal elements, so each pier
//!   is a node.
//! - **Elements.** Axial and St Venant torsion with linear shape functions, bending in the two planes with
//!   cubic Hermite shape functions; stiffness and *consistent* mass matrices integrated with 4-point
//!   Gauss–Legendre quadrature of the section properties at the Gauss points, so tapered (haunched)
//!   elements are integrated, not averaged. Torsional mass: the polar mass moment of inertia per length
//!   (ρ(I_y + I_z) of the concrete plus that of the superimposed masses). **Not modelled (choices):**
//!   shear deformation and rotary inertia in bending (Euler–Bernoulli), warping torsion, the offsets
//!   between centroid, shear centre, mass centre and road surface (the box is treated as doubly
//!   symmetric), diaphragms. Consequently axial, lateral (v, θz), vertical (w, θy) and torsional (θx)
//!   motions are uncoupled; the solver exploits this by splitting the matrices into their connected DOF
//!   groups (found from the sparsity pattern, not assumed) and solving each group separately.
//! - **Section.** A single-cell thin-walled box: top slab of the girder's width (`width_m` of the
//!   bridge file, 12 m) and thickness `top_slab_m`; two vertical webs `web_spacing_m` apart (centre to
//!   centre) of thickness `web_thickness_m`; bottom slab between the webs' outer faces of thickness
//!   `bottom_slab_m`. Area, I_y (vertical bending), I_z (lateral bending) from the rectangles; Bredt's
//!   St Venant constant J = 4A₀² / ∮ds/t on the wall mid-lines. The overall depth is `depth_m` (4 m:
//!   every midspan and the approach spans) and rises to `haunch.depth_m` (12 m) at the haunch piers
//!   (P9 and P10): d(s) = d₀ + (d_h − d₀)·η, η = (1 − s/L_h)^e within L_h = `span_fraction` × the
//!   adjacent span of the pier (s = distance from the pier; e = 2, a parabola tangent to the 4 m soffit
//!   at its end), η = 0 elsewhere. With the default fraction ½ the depth is 4 m at the middle of P8–P9,
//!   P9–P10 and P10–P11. The bottom slab thickens with the same η to `haunch.bottom_slab_m` (the
//!   compression flange of a balanced-cantilever box; an assumption).
//! - **Mass.** Concrete density × area, plus superimposed masses per length: surfacing spread uniformly
//!   over the width (polar inertia m·B²/12) and edge items (barriers, parapets, services) at the two
//!   edges (polar inertia m·(B/2)²). The paper raises the concrete density for the asphalt and lumps
//!   parapets, barriers and diaphragms; the values here are assumptions (see [`StructureSpec`]).
//! - **Supports.** At every pier and abutment: vertical displacement w and torsional rotation θx fixed
//!   (bearings under both webs); θy, θz free. Lateral v: abutments (P1 and the last pier) fixed; the
//!   piers are springs k = 3EI/H³ of a fixed-base cantilever with a free head, H = deck height above
//!   ground (`Bridge::deck_height`) minus the girder depth (the pier top is at the soffit), I of a solid
//!   rectangular column per girder, plus the pier's Rayleigh-equivalent mass `modal_mass_fraction` ×
//!   (33/140 of a cantilever under a tip load) of its mass at the deck node. Longitudinal u: restrained
//!   only at the piers listed (P8–P14, the paper: the others let the deck slide) by the piers'
//!   longitudinal cantilever springs and equivalent masses; an abutment in the list is fixed.
//!
//! # Calibration
//! The first vertical and first lateral frequencies are set to the paper's values (0.77 Hz and 0.5 Hz)
//! by scaling the deck's vertical bending stiffness EI_y and lateral bending stiffness EI_z (factors in
//! [`Calibration`]). Vertical supports are rigid, so λ ∝ the vertical scale and one division hits the
//! target; laterally the pier springs are not scaled, so λ(s) = s·φᵀK_deckφ + φᵀK_pierφ is solved by
//! Newton's method with the exact derivative φᵀK_deckφ (λ(s), a minimum of functions affine in s, is
//! concave, so Newton converges monotonically after at most one step); the frequencies are then
//! recomputed with the final model. Torsion (GJ) and the axial stiffness are not calibrated. The scales
//! absorb what the simple model lacks or assumes: the real section (webs, slab thicknesses along the
//! deck, cantilevers), the masses, the piers as beams, the diaphragms. With the defaults they are
//! EI_y × ≈ 2.39 (uncalibrated first vertical ≈ 0.50 Hz) and EI_z × ≈ 0.51 (≈ 0.65 Hz).
//!
//! # Differences from the paper's ABAQUS model
//! The paper uses ~2,600 linear beam elements of ~1 m (two lines) with the piers as beam elements fixed
//! at their base, about 16,000 DOF. Here: cubic beam elements of ~5 m (262 per line, 1,578 DOF per
//! line for the reference bridge; cubic elements need far fewer than linear ones), piers condensed to
//! springs and equivalent masses (so pier modes are not represented), assumed section dimensions,
//! superimposed masses and pier sizes, and calibrated bending stiffnesses. The mode count below 5 Hz
//! therefore follows from this model, not from the paper's 74 (it happens to be 74 with the defaults).
//!
//! # Modes kept
//! All modes with f ≤ `max_frequency_hz` are found (count checked against the Sturm sequence of the
//! full 6-DOF line). Longitudinal modes (axial u only) have no lateral, vertical or torsional motion
//! (p, h, α ≡ 0) and are left out of the [`ModalModel`], which has no u component; their number is
//! reported. Then modes whose participation is below `min_participation` are dropped (participation =
//! the largest of the three effective modal mass fractions Γ_d² / (r_dᵀ M r_d), Γ_d = φᵀ M r_d with
//! φᵀMφ = 1, for the rigid unit lateral (r = 1 on every free v), vertical (w) and torsional (θx)
//! influence vectors; 0 keeps every mode), and finally the lowest `max_modes` are kept. With the
//! defaults no torsional mode lies below 5 Hz: torsion is restrained at every support, so each span
//! twists on its own and the lowest (main span) is at ≈ 5.4 Hz.
//!
//! # Output
//! Both girders are identical in the reference case, so the modes of one line are computed once and
//! placed on each girder (a mode of the south girder is zero on the north girder and vice versa; girders
//! of different widths get their own line). The [`ModalModel`] has, per girder, the FE node x and the
//! shapes `[mode][node][p = v, h = w, α = θx]`, unit modal mass with the full FE mass matrix (pier
//! equivalent masses included), frequencies ascending, damping `damping_ratio`.

use serde::{Deserialize, Serialize};

use super::eigen::{self, SymBand, Want};
use super::{Girder, ModalError, ModalModel, Mode, ModeKind};
use crate::config::Bridge;

/// DOFs per node and their order.
pub const DOF_PER_NODE: usize = 6;
/// Longitudinal displacement u, m.
pub const U: usize = 0;
/// Lateral displacement v (+y), m.
pub const V: usize = 1;
/// Vertical displacement w (+z), m.
pub const W: usize = 2;
/// Torsional rotation θx, rad.
pub const RX: usize = 3;
/// Rotation θy (= −∂w/∂x), rad.
pub const RY: usize = 4;
/// Rotation θz (= ∂v/∂x), rad.
pub const RZ: usize = 5;

/// The `[structure]` section of the bridge file: the deck's structural properties for the FE model.
/// Every field has a default (the reference bridge); all values are assumptions unless marked as the
/// paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StructureSpec {
    /// Target element length, m (default 5): each span gets ⌈span / length⌉ equal elements.
    pub element_length_m: f64,
    /// Young's modulus of the concrete, Pa (default 35e9).
    pub youngs_modulus_pa: f64,
    /// Poisson's ratio of the concrete (default 0.2); shear modulus G = E / (2(1 + ν)).
    pub poisson_ratio: f64,
    /// Density of the (reinforced, prestressed) concrete, kg/m³ (default 2500).
    pub density_kg_m3: f64,
    /// Box-girder cross-section (top slab width = the girder's `width_m`).
    pub section: BoxSectionSpec,
    /// Depth haunches over the main-span piers.
    pub haunch: HaunchSpec,
    /// Surfacing (asphalt and waterproofing) per girder, kg/m, spread over the width (default 2400:
    /// ≈ 0.1 m × 10 m × 2400 kg/m³).
    pub surfacing_kg_per_m: f64,
    /// Edge items per girder (two 1.7 m solid barriers, parapets, services), kg/m, at the two edges
    /// (default 2000).
    pub edge_kg_per_m: f64,
    /// Piers: lateral and longitudinal springs.
    pub piers: PierSpec,
    /// Modal damping ratio of every mode (default 0.01, the paper's 1 %).
    pub damping_ratio: f64,
    /// Frequency cap, Hz: modes above it are not kept (default 5, the paper's).
    pub max_frequency_hz: f64,
    /// Participation threshold in [0, 1]: modes whose largest effective modal mass fraction (lateral,
    /// vertical or torsional) is below it are dropped (default 0: keep every mode ≤ the cap).
    pub min_participation: f64,
    /// Most modes kept in the model (both girders together), lowest first (default 1000).
    pub max_modes: usize,
    /// Frequency targets of the stiffness calibration.
    pub calibration: CalibrationSpec,
}

/// Thin-walled single-cell box (see the module docs), dimensions in metres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoxSectionSpec {
    /// Overall depth at every midspan and in the approach spans, m (default 4, the paper's).
    pub depth_m: f64,
    /// Top slab thickness (average, including cantilevers), m (default 0.25).
    pub top_slab_m: f64,
    /// Bottom slab thickness, m (default 0.22).
    pub bottom_slab_m: f64,
    /// Thickness of each of the two webs, m (default 0.45).
    pub web_thickness_m: f64,
    /// Web spacing, centre to centre, m (default 6.5).
    pub web_spacing_m: f64,
}

/// Variable depth over the main piers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HaunchSpec {
    /// Piers with a haunch, by name (P1 = west abutment) (default ["P9", "P10"], the paper's).
    pub piers: Vec<String>,
    /// Depth at those piers, m (default 12, the paper's).
    pub depth_m: f64,
    /// Bottom slab thickness at those piers, m, following the same law as the depth (default 0.8: the
    /// thickened compression flange of a balanced-cantilever box; = `section.bottom_slab_m` for none).
    pub bottom_slab_m: f64,
    /// Haunch length as a fraction of each adjacent span, in (0, 1] (default 0.5: 4 m at midspan).
    pub span_fraction: f64,
    /// Exponent e of the depth law d₀ + (d_h − d₀)(1 − s/L_h)^e, ≥ 1 (default 2: parabolic).
    pub exponent: f64,
}

/// Piers as springs (fixed-base cantilevers with a free head) with equivalent masses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PierSpec {
    /// Width of the (solid, rectangular) column under each girder across the deck (along y), m
    /// (default 8: stiff enough that P9 and P10 move ≈ 7 % of the midspan amplitude in the first
    /// lateral mode, as the paper's Fig. 1(a) shows piers of large transverse stiffness).
    pub transverse_width_m: f64,
    /// Width of the column along the deck (along x), m (default 3).
    pub longitudinal_width_m: f64,
    /// Fraction of the pier's mass lumped at the deck node on the sprung DOFs (default 33/140 ≈ 0.236,
    /// the Rayleigh-equivalent mass of a cantilever under a tip load; 0 = massless springs).
    pub modal_mass_fraction: f64,
    /// Piers that restrain the deck longitudinally (default P8–P14, the paper's); the others let it
    /// slide. An abutment in the list is fixed. At least one is needed.
    pub longitudinal_restraint: Vec<String>,
}

/// Calibration targets, Hz; 0 leaves that stiffness unscaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationSpec {
    /// First lateral mode, Hz (default 0.5, paper §3.1), set by scaling the deck's EI_z.
    pub first_lateral_hz: f64,
    /// First vertical mode, Hz (default 0.77, paper §3.1), set by scaling the deck's EI_y.
    pub first_vertical_hz: f64,
}

impl Default for StructureSpec {
    fn default() -> Self {
        StructureSpec {
            element_length_m: 5.0,
            youngs_modulus_pa: 35e9,
            poisson_ratio: 0.2,
            density_kg_m3: 2500.0,
            section: BoxSectionSpec::default(),
            haunch: HaunchSpec::default(),
            surfacing_kg_per_m: 2400.0,
            edge_kg_per_m: 2000.0,
            piers: PierSpec::default(),
            damping_ratio: 0.01,
            max_frequency_hz: 5.0,
            min_participation: 0.0,
            max_modes: 1000,
            calibration: CalibrationSpec::default(),
        }
    }
}

impl Default for BoxSectionSpec {
    fn default() -> Self {
        BoxSectionSpec {
            depth_m: 4.0,
            top_slab_m: 0.25,
            bottom_slab_m: 0.22,
            web_thickness_m: 0.45,
            web_spacing_m: 6.5,
        }
    }
}

impl Default for HaunchSpec {
    fn default() -> Self {
        HaunchSpec {
            piers: vec!["P9".into(), "P10".into()],
            depth_m: 12.0,
            bottom_slab_m: 0.8,
            span_fraction: 0.5,
            exponent: 2.0,
        }
    }
}

impl Default for PierSpec {
    fn default() -> Self {
        PierSpec {
            transverse_width_m: 8.0,
            longitudinal_width_m: 3.0,
            modal_mass_fraction: 33.0 / 140.0,
            longitudinal_restraint: (8..=14).map(|i| format!("P{i}")).collect(),
        }
    }
}

impl Default for CalibrationSpec {
    fn default() -> Self {
        CalibrationSpec {
            first_lateral_hz: 0.5,
            first_vertical_hz: 0.77,
        }
    }
}

fn structure_error(key: &str, message: impl Into<String>) -> ModalError {
    ModalError::Structure {
        key: key.into(),
        message: message.into(),
    }
}

fn check(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), ModalError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(structure_error(
            key,
            format!("{v} is out of range; allowed: {lo} to {hi}"),
        ))
    }
}

/// Index of a pier by name (P1 = index 0).
fn pier_index(bridge: &Bridge, key: &str, name: &str) -> Result<usize, ModalError> {
    let np = bridge.pier_x.len();
    name.strip_prefix('P')
        .and_then(|s| s.parse::<usize>().ok())
        .filter(|&i| (1..=np).contains(&i))
        .map(|i| i - 1)
        .ok_or_else(|| structure_error(key, format!("unknown pier `{name}`; allowed: P1 to P{np}")))
}

impl StructureSpec {
    /// Checks ranges and pier names against the bridge.
    pub fn validate(&self, bridge: &Bridge) -> Result<(), ModalError> {
        check("element_length_m", self.element_length_m, 0.1, 100.0)?;
        check("youngs_modulus_pa", self.youngs_modulus_pa, 1e6, 1e13)?;
        check("poisson_ratio", self.poisson_ratio, 0.0, 0.49)?;
        check("density_kg_m3", self.density_kg_m3, 1.0, 1e5)?;
        let s = &self.section;
        check("section.depth_m", s.depth_m, 0.1, 100.0)?;
        check("section.top_slab_m", s.top_slab_m, 1e-3, 10.0)?;
        check("section.bottom_slab_m", s.bottom_slab_m, 1e-3, 10.0)?;
        check("section.web_thickness_m", s.web_thickness_m, 1e-3, 10.0)?;
        check("section.web_spacing_m", s.web_spacing_m, 0.1, 100.0)?;
        if s.top_slab_m + s.bottom_slab_m >= s.depth_m {
            return Err(structure_error(
                "section",
                "top_slab_m + bottom_slab_m must be < depth_m",
            ));
        }
        for g in &bridge.spec.girders {
            if s.web_spacing_m + s.web_thickness_m > g.width_m {
                return Err(structure_error(
                    "section",
                    format!(
                        "web_spacing_m + web_thickness_m = {} m exceeds the width {} m of girder {}",
                        s.web_spacing_m + s.web_thickness_m,
                        g.width_m,
                        g.name
                    ),
                ));
            }
        }
        let h = &self.haunch;
        check("haunch.depth_m", h.depth_m, s.depth_m, 100.0)?;
        check("haunch.bottom_slab_m", h.bottom_slab_m, 1e-3, 10.0)?;
        if s.top_slab_m + h.bottom_slab_m >= h.depth_m {
            return Err(structure_error(
                "haunch",
                "top_slab_m + haunch bottom_slab_m must be < haunch depth_m",
            ));
        }
        check("haunch.span_fraction", h.span_fraction, 1e-3, 1.0)?;
        check("haunch.exponent", h.exponent, 1.0, 10.0)?;
        for p in &h.piers {
            pier_index(bridge, "haunch.piers", p)?;
        }
        check("surfacing_kg_per_m", self.surfacing_kg_per_m, 0.0, 1e6)?;
        check("edge_kg_per_m", self.edge_kg_per_m, 0.0, 1e6)?;
        let p = &self.piers;
        check(
            "piers.transverse_width_m",
            p.transverse_width_m,
            0.01,
            100.0,
        )?;
        check(
            "piers.longitudinal_width_m",
            p.longitudinal_width_m,
            0.01,
            100.0,
        )?;
        check("piers.modal_mass_fraction", p.modal_mass_fraction, 0.0, 1.0)?;
        if p.longitudinal_restraint.is_empty() {
            return Err(structure_error(
                "piers.longitudinal_restraint",
                "needs at least one pier, or the deck slides freely",
            ));
        }
        for n in &p.longitudinal_restraint {
            pier_index(bridge, "piers.longitudinal_restraint", n)?;
        }
        check("damping_ratio", self.damping_ratio, 0.0, 0.99)?;
        check("max_frequency_hz", self.max_frequency_hz, 1e-3, 1e3)?;
        check("min_participation", self.min_participation, 0.0, 1.0)?;
        if self.max_modes == 0 {
            return Err(structure_error("max_modes", "must be ≥ 1"));
        }
        check(
            "calibration.first_lateral_hz",
            self.calibration.first_lateral_hz,
            0.0,
            1e3,
        )?;
        check(
            "calibration.first_vertical_hz",
            self.calibration.first_vertical_hz,
            0.0,
            1e3,
        )?;
        Ok(())
    }

    /// Shear modulus G = E / (2(1 + ν)), Pa.
    pub fn shear_modulus_pa(&self) -> f64 {
        self.youngs_modulus_pa / (2.0 * (1.0 + self.poisson_ratio))
    }
}

/// Geometric properties of a box section.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxGeometry {
    /// Area, m².
    pub area: f64,
    /// Height of the centroid above the soffit, m.
    pub centroid_m: f64,
    /// Second moment about the horizontal axis (vertical bending), m⁴.
    pub i_vertical: f64,
    /// Second moment about the vertical axis (lateral bending), m⁴.
    pub i_lateral: f64,
    /// Bredt's St Venant torsion constant, m⁴.
    pub torsion_j: f64,
}

/// Section properties of the thin-walled box `s` (depth `s.depth_m`) of top width `width` (module
/// docs).
pub fn box_geometry(s: &BoxSectionSpec, width: f64) -> BoxGeometry {
    let depth = s.depth_m;
    let (tt, tb, tw, bc) = (
        s.top_slab_m,
        s.bottom_slab_m,
        s.web_thickness_m,
        s.web_spacing_m,
    );
    let hw = depth - tt - tb;
    let bb = bc + tw;
    // (area, centroid z, own I about horizontal axis, own I about vertical axis incl. offset y²)
    let parts = [
        (
            width * tt,
            depth - tt / 2.0,
            width * tt.powi(3) / 12.0,
            tt * width.powi(3) / 12.0,
        ),
        (
            bb * tb,
            tb / 2.0,
            bb * tb.powi(3) / 12.0,
            tb * bb.powi(3) / 12.0,
        ),
        (
            2.0 * tw * hw,
            tb + hw / 2.0,
            2.0 * tw * hw.powi(3) / 12.0,
            2.0 * (hw * tw.powi(3) / 12.0 + tw * hw * (bc / 2.0).powi(2)),
        ),
    ];
    let area: f64 = parts.iter().map(|p| p.0).sum();
    let zc = parts.iter().map(|p| p.0 * p.1).sum::<f64>() / area;
    let i_vertical = parts.iter().map(|p| p.2 + p.0 * (p.1 - zc).powi(2)).sum();
    let i_lateral = parts.iter().map(|p| p.3).sum();
    let h0 = depth - (tt + tb) / 2.0;
    let a0 = bc * h0;
    let contour = bc / tt + bc / tb + 2.0 * h0 / tw;
    BoxGeometry {
        area,
        centroid_m: zc,
        i_vertical,
        i_lateral,
        torsion_j: 4.0 * a0 * a0 / contour,
    }
}

/// Beam section properties at one point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SectionProps {
    /// Axial stiffness EA, N.
    pub ea: f64,
    /// Vertical bending stiffness EI_y (bending in the x–z plane), N·m².
    pub ei_vertical: f64,
    /// Lateral bending stiffness EI_z (bending in the x–y plane), N·m².
    pub ei_lateral: f64,
    /// St Venant torsional stiffness GJ, N·m².
    pub gj: f64,
    /// Mass per length, kg/m.
    pub mass: f64,
    /// Polar mass moment of inertia per length about the beam axis, kg·m²/m.
    pub polar_mass: f64,
}

/// Gauss–Legendre points on [0, 1] and weights (summing to 1).
const NG: usize = 4;
const GAUSS_XI: [f64; NG] = [
    0.069_431_844_202_973_71,
    0.330_009_478_207_571_9,
    0.669_990_521_792_428_1,
    0.930_568_155_797_026_3,
];
const GAUSS_W: [f64; NG] = [
    0.173_927_422_568_726_9,
    0.326_072_577_431_273_1,
    0.326_072_577_431_273_1,
    0.173_927_422_568_726_9,
];

/// Which uncoupled motion a DOF (or a mode) belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DofGroup {
    /// u.
    Longitudinal,
    /// v and θz.
    Lateral,
    /// w and θy.
    Vertical,
    /// θx.
    Torsion,
}

impl DofGroup {
    /// The group of DOF component `c` (0…5 = u, v, w, θx, θy, θz).
    pub fn of_component(c: usize) -> Self {
        match c {
            U => DofGroup::Longitudinal,
            V | RZ => DofGroup::Lateral,
            W | RY => DofGroup::Vertical,
            _ => DofGroup::Torsion,
        }
    }

    fn index(self) -> usize {
        match self {
            DofGroup::Longitudinal => 0,
            DofGroup::Lateral => 1,
            DofGroup::Vertical => 2,
            DofGroup::Torsion => 3,
        }
    }

    const ALL: [DofGroup; 4] = [
        DofGroup::Longitudinal,
        DofGroup::Lateral,
        DofGroup::Vertical,
        DofGroup::Torsion,
    ];
}

/// One beam line: nodes, element sections at the Gauss points, supports, and the stiffness scales of
/// the calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct BeamLine {
    /// Node x, m, strictly increasing.
    pub x: Vec<f64>,
    /// Section properties at the 4 Gauss points of each element (element e joins nodes e and e + 1).
    pub sections: Vec<[SectionProps; NG]>,
    /// Fixed DOFs per node (order u, v, w, θx, θy, θz).
    pub fixed: Vec<[bool; DOF_PER_NODE]>,
    /// Grounded springs per node and DOF, N/m or N·m/rad.
    pub springs: Vec<[f64; DOF_PER_NODE]>,
    /// Lumped masses per node and DOF, kg or kg·m².
    pub lumped_mass: Vec<[f64; DOF_PER_NODE]>,
    /// Multiplies every element's EI_y.
    pub vertical_scale: f64,
    /// Multiplies every element's EI_z (not the springs).
    pub lateral_scale: f64,
}

/// Assembled matrices of a beam line on its free DOFs.
#[derive(Debug, Clone, PartialEq)]
pub struct Assembled {
    pub k: SymBand,
    pub m: SymBand,
    /// Global DOF (6·node + component) of each free unknown, increasing.
    pub dofs: Vec<usize>,
}

/// Modes of a beam line, ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct LineModes {
    pub frequency_hz: Vec<f64>,
    /// Dominant motion of each mode (largest kinetic-energy share; exact in an uncoupled line).
    pub group: Vec<DofGroup>,
    /// Mode shapes on all 6·nodes DOFs (zero at fixed DOFs), unit modal mass.
    pub vectors: Vec<Vec<f64>>,
    /// Effective modal mass fractions (lateral, vertical, torsional) of each mode.
    pub participation: Vec<[f64; 3]>,
    /// Sturm count of the full 6-DOF line at the cap (equals the number of modes found).
    pub sturm_count: usize,
    /// Largest relative residual ‖Kφ − λMφ‖ / ‖Kφ‖.
    pub max_residual: f64,
    /// max |ΦᵀMΦ − I|.
    pub orthonormality_error: f64,
    pub free_dofs: usize,
    pub half_bandwidth: usize,
}

fn omega2(f: f64) -> f64 {
    (2.0 * std::f64::consts::PI * f).powi(2)
}

fn hz(lambda: f64) -> f64 {
    lambda.max(0.0).sqrt() / (2.0 * std::f64::consts::PI)
}

struct UnionFind(Vec<usize>);

impl UnionFind {
    fn find(&mut self, mut i: usize) -> usize {
        while self.0[i] != i {
            self.0[i] = self.0[self.0[i]];
            i = self.0[i];
        }
        i
    }
    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            self.0[ra.max(rb)] = ra.min(rb);
        }
    }
}

impl BeamLine {
    /// A line with no supports whose sections come from `section(x)` evaluated at the Gauss points.
    pub fn from_sections(x: Vec<f64>, section: impl Fn(f64) -> SectionProps) -> Self {
        let sections = x
            .windows(2)
            .map(|w| std::array::from_fn(|g| section(w[0] + GAUSS_XI[g] * (w[1] - w[0]))))
            .collect();
        let nn = x.len();
        BeamLine {
            x,
            sections,
            fixed: vec![[false; DOF_PER_NODE]; nn],
            springs: vec![[0.0; DOF_PER_NODE]; nn],
            lumped_mass: vec![[0.0; DOF_PER_NODE]; nn],
            vertical_scale: 1.0,
            lateral_scale: 1.0,
        }
    }

    /// A uniform line of `elements` equal elements over [0, length], with no supports.
    pub fn uniform(length: f64, elements: usize, props: SectionProps) -> Self {
        let x = (0..=elements)
            .map(|i| length * i as f64 / elements as f64)
            .collect();
        Self::from_sections(x, |_| props)
    }

    pub fn n_nodes(&self) -> usize {
        self.x.len()
    }

    pub fn n_elements(&self) -> usize {
        self.sections.len()
    }

    /// Element stiffness and consistent mass matrices (12 × 12, DOFs of node a then node b).
    fn element(&self, e: usize) -> ([[f64; 12]; 12], [[f64; 12]; 12]) {
        let l = self.x[e + 1] - self.x[e];
        let mut k = [[0.0; 12]; 12];
        let mut m = [[0.0; 12]; 12];
        let ax = [U, 6 + U];
        let tor = [RX, 6 + RX];
        let lat = [V, RZ, 6 + V, 6 + RZ];
        let ver = [W, RY, 6 + W, 6 + RY];
        let ver_sign = [1.0, -1.0, 1.0, -1.0];
        for g in 0..NG {
            let (xi, wt) = (GAUSS_XI[g], GAUSS_W[g] * l);
            let p = &self.sections[e][g];
            let n = [1.0 - xi, xi];
            let dn = [-1.0 / l, 1.0 / l];
            for a in 0..2 {
                for b in 0..2 {
                    k[ax[a]][ax[b]] += wt * p.ea * dn[a] * dn[b];
                    m[ax[a]][ax[b]] += wt * p.mass * n[a] * n[b];
                    k[tor[a]][tor[b]] += wt * p.gj * dn[a] * dn[b];
                    m[tor[a]][tor[b]] += wt * p.polar_mass * n[a] * n[b];
                }
            }
            let (x2, x3) = (xi * xi, xi * xi * xi);
            let h = [
                1.0 - 3.0 * x2 + 2.0 * x3,
                l * (xi - 2.0 * x2 + x3),
                3.0 * x2 - 2.0 * x3,
                l * (x3 - x2),
            ];
            let h2 = [
                (12.0 * xi - 6.0) / (l * l),
                (6.0 * xi - 4.0) / l,
                (6.0 - 12.0 * xi) / (l * l),
                (6.0 * xi - 2.0) / l,
            ];
            let eil = self.lateral_scale * p.ei_lateral;
            let eiv = self.vertical_scale * p.ei_vertical;
            for a in 0..4 {
                for b in 0..4 {
                    k[lat[a]][lat[b]] += wt * eil * h2[a] * h2[b];
                    m[lat[a]][lat[b]] += wt * p.mass * h[a] * h[b];
                    let s = ver_sign[a] * ver_sign[b];
                    k[ver[a]][ver[b]] += wt * eiv * s * h2[a] * h2[b];
                    m[ver[a]][ver[b]] += wt * p.mass * s * h[a] * h[b];
                }
            }
        }
        (k, m)
    }

    /// Assembles K and M on the free DOFs (fixed DOFs eliminated, springs and lumped masses added).
    pub fn assemble(&self) -> Result<Assembled, ModalError> {
        let nn = self.n_nodes();
        if nn < 2 || self.sections.len() != nn - 1 {
            return Err(ModalError::BeamLine {
                reason: "needs ≥ 2 nodes and one section per element",
            });
        }
        if self
            .x
            .windows(2)
            .any(|w| w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater))
        {
            return Err(ModalError::BeamLine {
                reason: "node x must be strictly increasing",
            });
        }
        let mut map = vec![usize::MAX; nn * DOF_PER_NODE];
        let mut dofs = Vec::new();
        for (node, f) in self.fixed.iter().enumerate() {
            for (c, &fixed) in f.iter().enumerate() {
                if !fixed {
                    map[node * DOF_PER_NODE + c] = dofs.len();
                    dofs.push(node * DOF_PER_NODE + c);
                }
            }
        }
        let mut kd = 0;
        for e in 0..nn - 1 {
            let idx: Vec<usize> = (e * 6..e * 6 + 12)
                .map(|d| map[d])
                .filter(|&i| i != usize::MAX)
                .collect();
            if let (Some(a), Some(b)) = (idx.iter().min(), idx.iter().max()) {
                kd = kd.max(b - a);
            }
        }
        let n = dofs.len();
        let mut k = SymBand::zeros(n, kd);
        let mut m = SymBand::zeros(n, kd);
        for e in 0..nn - 1 {
            let (ke, me) = self.element(e);
            for a in 0..12 {
                let ia = map[e * 6 + a];
                if ia == usize::MAX {
                    continue;
                }
                for b in 0..12 {
                    let ib = map[e * 6 + b];
                    if ib == usize::MAX || ib > ia {
                        continue;
                    }
                    if ke[a][b] != 0.0 {
                        k.add(ia, ib, ke[a][b]);
                    }
                    if me[a][b] != 0.0 {
                        m.add(ia, ib, me[a][b]);
                    }
                }
            }
        }
        for node in 0..nn {
            for c in 0..DOF_PER_NODE {
                let i = map[node * DOF_PER_NODE + c];
                if i == usize::MAX {
                    continue;
                }
                if self.springs[node][c] != 0.0 {
                    k.add(i, i, self.springs[node][c]);
                }
                if self.lumped_mass[node][c] != 0.0 {
                    m.add(i, i, self.lumped_mass[node][c]);
                }
            }
        }
        Ok(Assembled { k, m, dofs })
    }

    /// The connected DOF groups of the assembled matrices (free-DOF indices, increasing), from their
    /// nonzero pattern.
    fn components(a: &Assembled) -> Vec<Vec<usize>> {
        let n = a.dofs.len();
        let mut uf = UnionFind((0..n).collect());
        for mat in [&a.k, &a.m] {
            mat.for_each_lower(|i, j, v| {
                if i != j && v != 0.0 {
                    uf.union(i, j);
                }
            });
        }
        let mut comp: Vec<Vec<usize>> = Vec::new();
        let mut slot = vec![usize::MAX; n];
        for i in 0..n {
            let r = uf.find(i);
            if slot[r] == usize::MAX {
                slot[r] = comp.len();
                comp.push(Vec::new());
            }
            comp[slot[r]].push(i);
        }
        comp
    }

    fn full_vector(&self, a: &Assembled, idx: &[usize], v: &[f64]) -> Vec<f64> {
        let mut full = vec![0.0; self.n_nodes() * DOF_PER_NODE];
        for (&i, &x) in idx.iter().zip(v) {
            full[a.dofs[i]] = x;
        }
        full
    }

    /// The lowest mode whose DOFs all belong to `group` (λ = ω², full 6-DOF vector), or `None` if the
    /// line has no free DOF of that group.
    pub fn lowest(&self, group: DofGroup) -> Result<Option<(f64, Vec<f64>)>, ModalError> {
        let a = self.assemble()?;
        let mut best: Option<(f64, Vec<f64>)> = None;
        for idx in Self::components(&a) {
            if idx
                .iter()
                .any(|&i| DofGroup::of_component(a.dofs[i] % DOF_PER_NODE) != group)
            {
                continue;
            }
            let (k, m) = (a.k.sub_matrix(&idx), a.m.sub_matrix(&idx));
            let r = eigen::solve(&k, &m, Want::Lowest(1), &eigen::Options::default())?;
            if let (Some(&l), Some(v)) = (r.values.first(), r.vectors.first()) {
                if best.as_ref().is_none_or(|b| l < b.0) {
                    best = Some((l, self.full_vector(&a, &idx, v)));
                }
            }
        }
        Ok(best)
    }

    /// Every mode with frequency ≤ `max_frequency_hz`, each DOF group solved separately, the total
    /// checked against the Sturm count of the full line.
    pub fn modes(&self, max_frequency_hz: f64) -> Result<LineModes, ModalError> {
        let a = self.assemble()?;
        let cap = omega2(max_frequency_hz);
        let sturm = eigen::sturm_count(&a.k, &a.m, cap)?;
        let mut found: Vec<(f64, Vec<f64>, Vec<f64>)> = Vec::new(); // λ, free vector, full vector
        let mut max_residual: f64 = 0.0;
        let n = a.dofs.len();
        for idx in Self::components(&a) {
            let (k, m) = (a.k.sub_matrix(&idx), a.m.sub_matrix(&idx));
            let r = eigen::solve(&k, &m, Want::Below(cap), &eigen::Options::default())?;
            max_residual = max_residual.max(r.max_residual);
            for (l, v) in r.values.into_iter().zip(r.vectors) {
                let mut free = vec![0.0; n];
                for (&i, &x) in idx.iter().zip(&v) {
                    free[i] = x;
                }
                let full = self.full_vector(&a, &idx, &v);
                found.push((l, free, full));
            }
        }
        if found.len() != sturm {
            return Err(ModalError::ModeCount {
                found: found.len(),
                max_frequency_hz,
                sturm,
            });
        }
        found.sort_by(|x, y| x.0.total_cmp(&y.0));
        // Mass products, kinetic-energy groups, participation and orthonormality.
        let group_of: Vec<usize> = a
            .dofs
            .iter()
            .map(|d| DofGroup::of_component(d % DOF_PER_NODE).index())
            .collect();
        let mut influence = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        for (i, d) in a.dofs.iter().enumerate() {
            match d % DOF_PER_NODE {
                V => influence[0][i] = 1.0,
                W => influence[1][i] = 1.0,
                RX => influence[2][i] = 1.0,
                _ => {}
            }
        }
        let mut m_infl = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        let mut totals = [0.0; 3];
        for d in 0..3 {
            a.m.mul_vec(&influence[d], &mut m_infl[d]);
            totals[d] = dot(&influence[d], &m_infl[d]);
        }
        let mut mphi = Vec::with_capacity(found.len());
        let mut group = Vec::with_capacity(found.len());
        let mut participation = Vec::with_capacity(found.len());
        for (_, free, _) in &found {
            let mut mv = vec![0.0; n];
            a.m.mul_vec(free, &mut mv);
            let mut e = [0.0; 4];
            for i in 0..n {
                // Split φᵢ(Mφ)ᵢ by the DOF group of i (cross-group terms are zero in this model).
                e[group_of[i]] += free[i] * mv[i];
            }
            let g = (0..4)
                .max_by(|&x, &y| e[x].total_cmp(&e[y]))
                .map_or(DofGroup::Longitudinal, |i| DofGroup::ALL[i]);
            group.push(g);
            participation.push(std::array::from_fn(|d| {
                if totals[d] > 0.0 {
                    dot(free, &m_infl[d]).powi(2) / totals[d]
                } else {
                    0.0
                }
            }));
            mphi.push(mv);
        }
        let mut orthonormality_error: f64 = 0.0;
        for (i, (_, fi, _)) in found.iter().enumerate() {
            for (j, mj) in mphi.iter().enumerate().take(i + 1) {
                let target = if i == j { 1.0 } else { 0.0 };
                orthonormality_error = orthonormality_error.max((dot(fi, mj) - target).abs());
            }
        }
        Ok(LineModes {
            frequency_hz: found.iter().map(|f| hz(f.0)).collect(),
            group,
            vectors: found.into_iter().map(|f| f.2).collect(),
            participation,
            sturm_count: sturm,
            max_residual,
            orthonormality_error,
            free_dofs: n,
            half_bandwidth: a.k.kd(),
        })
    }

    /// Strain energy of the grounded springs on the lateral DOFs, φᵀK_springφ (for the calibration).
    fn lateral_spring_energy(&self, phi: &[f64]) -> f64 {
        let mut e = 0.0;
        for (node, s) in self.springs.iter().enumerate() {
            for c in [V, RZ] {
                e += s[c] * phi[node * DOF_PER_NODE + c].powi(2);
            }
        }
        e
    }
}

#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Result of the stiffness calibration of one line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// Factor applied to the deck's vertical bending stiffness EI_y (1 = not calibrated).
    pub vertical_scale: f64,
    /// Factor applied to the deck's lateral bending stiffness EI_z (1 = not calibrated).
    pub lateral_scale: f64,
    /// First vertical and first lateral frequencies of the uncalibrated model, Hz.
    pub uncalibrated_first_vertical_hz: f64,
    pub uncalibrated_first_lateral_hz: f64,
    /// Newton iterations of the lateral calibration.
    pub lateral_iterations: usize,
}

/// Scales the line's EI_y and EI_z so that its first vertical and lateral modes have the target
/// frequencies (module docs). Targets of 0 leave the scale at 1.
pub fn calibrate(
    line: &mut BeamLine,
    targets: &CalibrationSpec,
) -> Result<Calibration, ModalError> {
    line.vertical_scale = 1.0;
    line.lateral_scale = 1.0;
    let missing = |kind: &'static str| ModalError::CalibrationNoMode { kind };
    let (lv0, _) = line
        .lowest(DofGroup::Vertical)?
        .ok_or_else(|| missing("vertical"))?;
    let (ll0, phi0) = line
        .lowest(DofGroup::Lateral)?
        .ok_or_else(|| missing("lateral"))?;
    if targets.first_vertical_hz > 0.0 {
        line.vertical_scale = omega2(targets.first_vertical_hz) / lv0;
    }
    let mut iterations = 0;
    if targets.first_lateral_hz > 0.0 {
        let target = omega2(targets.first_lateral_hz);
        let (mut s, mut lam, mut phi) = (1.0, ll0, phi0);
        while (lam / target - 1.0).abs() > 1e-12 {
            if iterations >= 60 {
                return Err(ModalError::CalibrationDiverged {
                    first_lateral_hz: hz(lam),
                    target_hz: targets.first_lateral_hz,
                });
            }
            // λ(s) = s·a + b with a = φᵀK_deckφ (unscaled), b = φᵀK_springφ.
            let deck = (lam - line.lateral_spring_energy(&phi)) / s;
            if deck.is_nan() || deck <= 0.0 {
                return Err(ModalError::CalibrationNoBending);
            }
            s = (s + (target - lam) / deck).max(s / 10.0);
            line.lateral_scale = s;
            let (l, p) = line
                .lowest(DofGroup::Lateral)?
                .ok_or_else(|| missing("lateral"))?;
            lam = l;
            phi = p;
            iterations += 1;
        }
    }
    Ok(Calibration {
        vertical_scale: line.vertical_scale,
        lateral_scale: line.lateral_scale,
        uncalibrated_first_vertical_hz: hz(lv0),
        uncalibrated_first_lateral_hz: hz(ll0),
        lateral_iterations: iterations,
    })
}

/// Haunch shape η(x) ∈ [0, 1] at x: (1 − s/L_h)^e near a haunch pier (the largest over the haunch
/// piers), 0 elsewhere (module docs).
pub fn haunch_shape(bridge: &Bridge, spec: &StructureSpec, x: f64) -> Result<f64, ModalError> {
    let h = &spec.haunch;
    let px = &bridge.pier_x;
    let mut eta: f64 = 0.0;
    for name in &h.piers {
        let i = pier_index(bridge, "haunch.piers", name)?;
        let xp = px[i];
        let span = if x < xp {
            if i == 0 {
                continue;
            }
            xp - px[i - 1]
        } else {
            if i + 1 >= px.len() {
                continue;
            }
            px[i + 1] - xp
        };
        let lh = h.span_fraction * span;
        let s = (x - xp).abs();
        if s < lh {
            eta = eta.max((1.0 - s / lh).powf(h.exponent));
        }
    }
    Ok(eta)
}

/// Girder depth at x, m: `section.depth_m` rising to `haunch.depth_m` at the haunch piers.
pub fn girder_depth(bridge: &Bridge, spec: &StructureSpec, x: f64) -> Result<f64, ModalError> {
    let d0 = spec.section.depth_m;
    Ok(d0 + (spec.haunch.depth_m - d0) * haunch_shape(bridge, spec, x)?)
}

/// The box section at x: depth and bottom slab thickness follow the haunch shape.
fn section_at(bridge: &Bridge, spec: &StructureSpec, x: f64) -> Result<BoxSectionSpec, ModalError> {
    let eta = haunch_shape(bridge, spec, x)?;
    let mut s = spec.section.clone();
    s.depth_m += (spec.haunch.depth_m - s.depth_m) * eta;
    s.bottom_slab_m += (spec.haunch.bottom_slab_m - s.bottom_slab_m) * eta;
    Ok(s)
}

/// The uncalibrated beam line of girder `girder` of the bridge (module docs).
pub fn reference_line(
    bridge: &Bridge,
    spec: &StructureSpec,
    girder: usize,
) -> Result<BeamLine, ModalError> {
    spec.validate(bridge)?;
    let g = bridge
        .spec
        .girders
        .get(girder)
        .ok_or(ModalError::NoGirder { index: girder })?;
    let width = g.width_m;
    let px = &bridge.pier_x;
    let mut x = vec![0.0];
    let mut pier_node = vec![0];
    for w in px.windows(2) {
        let ne = ((w[1] - w[0]) / spec.element_length_m).ceil().max(1.0) as usize;
        for k in 1..=ne {
            x.push(if k == ne {
                w[1]
            } else {
                w[0] + (w[1] - w[0]) * k as f64 / ne as f64
            });
        }
        pier_node.push(x.len() - 1);
    }
    let (e, gmod, rho) = (
        spec.youngs_modulus_pa,
        spec.shear_modulus_pa(),
        spec.density_kg_m3,
    );
    let (ms, me) = (spec.surfacing_kg_per_m, spec.edge_kg_per_m);
    // Section errors can only come from pier names, validated above.
    let mut line = BeamLine::from_sections(x, |xx| {
        let sec = section_at(bridge, spec, xx).unwrap_or_else(|_| spec.section.clone());
        let b = box_geometry(&sec, width);
        SectionProps {
            ea: e * b.area,
            ei_vertical: e * b.i_vertical,
            ei_lateral: e * b.i_lateral,
            gj: gmod * b.torsion_j,
            mass: rho * b.area + ms + me,
            polar_mass: rho * (b.i_vertical + b.i_lateral)
                + ms * width * width / 12.0
                + me * (width / 2.0).powi(2),
        }
    });
    let mut longitudinal = vec![false; px.len()];
    for n in &spec.piers.longitudinal_restraint {
        longitudinal[pier_index(bridge, "piers.longitudinal_restraint", n)?] = true;
    }
    let p = &spec.piers;
    let (bt, bl) = (p.transverse_width_m, p.longitudinal_width_m);
    let (i_t, i_l) = (bl * bt.powi(3) / 12.0, bt * bl.powi(3) / 12.0);
    let last = px.len() - 1;
    for (i, &node) in pier_node.iter().enumerate() {
        let f = &mut line.fixed[node];
        f[W] = true;
        f[RX] = true;
        if i == 0 || i == last {
            f[V] = true;
            f[U] = longitudinal[i];
            continue;
        }
        let h = bridge.deck_height(px[i]) - girder_depth(bridge, spec, px[i])?;
        if h < 1.0 {
            return Err(ModalError::PierHeight {
                pier: i + 1,
                height_m: h,
            });
        }
        let pier_mass = p.modal_mass_fraction * rho * bt * bl * h;
        line.springs[node][V] = 3.0 * e * i_t / h.powi(3);
        line.lumped_mass[node][V] = pier_mass;
        if longitudinal[i] {
            line.springs[node][U] = 3.0 * e * i_l / h.powi(3);
            line.lumped_mass[node][U] = pier_mass;
        }
    }
    Ok(line)
}

/// The reference line of girder `girder`, with its bending stiffnesses calibrated (see [`calibrate`]).
pub fn calibrated_line(
    bridge: &Bridge,
    spec: &StructureSpec,
    girder: usize,
) -> Result<(BeamLine, Calibration), ModalError> {
    let mut line = reference_line(bridge, spec, girder)?;
    let c = calibrate(&mut line, &spec.calibration)?;
    Ok((line, c))
}

/// What was built for one girder (timing-free facts).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GirderReport {
    pub girder: String,
    pub nodes: usize,
    pub elements: usize,
    /// 6 × nodes.
    pub dofs: usize,
    /// DOFs left after the supports.
    pub free_dofs: usize,
    pub half_bandwidth: usize,
    pub calibration: Calibration,
    /// Modes ≤ the cap of the full 6-DOF line by Sturm count (all kinds, longitudinal included).
    pub sturm_count: usize,
    /// Modes ≤ the cap found by the eigen-solver (equals `sturm_count`).
    pub modes_found: usize,
    /// Longitudinal modes ≤ the cap, left out of the modal model.
    pub longitudinal_dropped: usize,
    /// Modes below `min_participation`, left out.
    pub participation_dropped: usize,
    /// Lowest frequency of each kind of the calibrated line, Hz (`None`: no DOF of that kind).
    pub first_lateral_hz: Option<f64>,
    pub first_vertical_hz: Option<f64>,
    pub first_torsion_hz: Option<f64>,
    pub first_longitudinal_hz: Option<f64>,
    /// Deck mass of the line (concrete and superimposed, without pier masses), kg.
    pub deck_mass_kg: f64,
    pub max_residual: f64,
    pub orthonormality_error: f64,
}

/// One mode of the modal model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeReport {
    pub frequency_hz: f64,
    /// Index of the girder the mode lives on.
    pub girder: usize,
    pub kind: ModeKind,
    /// Span of the largest displacement (rotation for torsion), e.g. "P9–P10".
    pub dominant_span: String,
    /// Effective modal mass fractions (lateral, vertical, torsional).
    pub participation: [f64; 3],
}

/// Facts about the FE modal model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FeReport {
    pub girders: Vec<GirderReport>,
    /// The kept modes, in the model's order.
    pub modes: Vec<ModeReport>,
    /// Modes beyond `max_modes`, left out.
    pub dropped_by_max_modes: usize,
}

fn span_label(bridge: &Bridge, x: f64) -> String {
    let px = &bridge.pier_x;
    let i = (px.partition_point(|&p| p <= x).max(1) - 1).min(px.len().saturating_sub(2));
    format!("P{}–P{}", i + 1, i + 2)
}

struct LineResult {
    line: BeamLine,
    calibration: Calibration,
    modes: LineModes,
    firsts: [Option<f64>; 4],
}

/// Builds, calibrates and solves the FE model of the bridge's deck: the modal model and a report.
pub fn reference_modes(
    bridge: &Bridge,
    spec: &StructureSpec,
) -> Result<(ModalModel, FeReport), ModalError> {
    spec.validate(bridge)?;
    let ng = bridge.spec.girders.len();
    let mut results: Vec<LineResult> = Vec::new();
    let mut which = Vec::with_capacity(ng);
    for g in 0..ng {
        let w = bridge.spec.girders[g].width_m;
        if let Some(prev) =
            (0..g).find(|&h| bridge.spec.girders[h].width_m.to_bits() == w.to_bits())
        {
            which.push(which[prev]);
            continue;
        }
        let (line, calibration) = calibrated_line(bridge, spec, g)?;
        let modes = line.modes(spec.max_frequency_hz)?;
        let mut firsts = [None; 4];
        for (slot, grp) in firsts.iter_mut().zip(DofGroup::ALL) {
            *slot = line.lowest(grp)?.map(|(l, _)| hz(l));
        }
        which.push(results.len());
        results.push(LineResult {
            line,
            calibration,
            modes,
            firsts,
        });
    }
    // Candidate modes: (frequency, girder, index in its line).
    let mut cand: Vec<(f64, usize, usize)> = Vec::new();
    let mut reports = Vec::with_capacity(ng);
    for g in 0..ng {
        let r = &results[which[g]];
        let lm = &r.modes;
        let (mut longitudinal, mut low) = (0, 0);
        for n in 0..lm.frequency_hz.len() {
            if lm.group[n] == DofGroup::Longitudinal {
                longitudinal += 1;
            } else if lm.participation[n].iter().fold(0.0f64, |a, &b| a.max(b))
                < spec.min_participation
            {
                low += 1;
            } else {
                cand.push((lm.frequency_hz[n], g, n));
            }
        }
        let deck_mass_kg = r
            .line
            .sections
            .iter()
            .enumerate()
            .map(|(e, s)| {
                let l = r.line.x[e + 1] - r.line.x[e];
                (0..NG).map(|q| GAUSS_W[q] * l * s[q].mass).sum::<f64>()
            })
            .sum();
        reports.push(GirderReport {
            girder: bridge.spec.girders[g].name.clone(),
            nodes: r.line.n_nodes(),
            elements: r.line.n_elements(),
            dofs: r.line.n_nodes() * DOF_PER_NODE,
            free_dofs: lm.free_dofs,
            half_bandwidth: lm.half_bandwidth,
            calibration: r.calibration.clone(),
            sturm_count: lm.sturm_count,
            modes_found: lm.frequency_hz.len(),
            longitudinal_dropped: longitudinal,
            participation_dropped: low,
            first_longitudinal_hz: r.firsts[0],
            first_lateral_hz: r.firsts[1],
            first_vertical_hz: r.firsts[2],
            first_torsion_hz: r.firsts[3],
            deck_mass_kg,
            max_residual: lm.max_residual,
            orthonormality_error: lm.orthonormality_error,
        });
    }
    cand.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let dropped_by_max_modes = cand.len().saturating_sub(spec.max_modes);
    cand.truncate(spec.max_modes);
    let nm = cand.len();
    let mut girders = Vec::with_capacity(ng);
    let mut shapes = Vec::with_capacity(ng);
    for g in 0..ng {
        let line = &results[which[g]].line;
        let nn = line.n_nodes();
        let mut s = vec![0.0; nm * nn * 3];
        for (mi, &(_, cg, n)) in cand.iter().enumerate() {
            if cg != g {
                continue;
            }
            let v = &results[which[g]].modes.vectors[n];
            for j in 0..nn {
                let o = (mi * nn + j) * 3;
                s[o] = v[j * DOF_PER_NODE + V];
                s[o + 1] = v[j * DOF_PER_NODE + W];
                s[o + 2] = v[j * DOF_PER_NODE + RX];
            }
        }
        girders.push(Girder {
            name: bridge.spec.girders[g].name.clone(),
            y: bridge.spec.girders[g].y_m,
            x: line.x.clone(),
        });
        shapes.push(s);
    }
    let modes = cand
        .iter()
        .map(|c| Mode {
            frequency_hz: c.0,
            damping: spec.damping_ratio,
        })
        .collect();
    let mode_reports = cand
        .iter()
        .map(|&(f, g, n)| {
            let r = &results[which[g]];
            let (kind, comp) = match r.modes.group[n] {
                DofGroup::Lateral => (ModeKind::Lateral, V),
                DofGroup::Vertical => (ModeKind::Vertical, W),
                _ => (ModeKind::Torsion, RX),
            };
            let v = &r.modes.vectors[n];
            let jmax = (0..r.line.n_nodes())
                .max_by(|&a, &b| {
                    v[a * DOF_PER_NODE + comp]
                        .abs()
                        .total_cmp(&v[b * DOF_PER_NODE + comp].abs())
                })
                .unwrap_or(0);
            ModeReport {
                frequency_hz: f,
                girder: g,
                kind,
                dominant_span: span_label(bridge, r.line.x[jmax]),
                participation: r.modes.participation[n],
            }
        })
        .collect();
    let model = ModalModel {
        name: format!("{} (FE beam model)", bridge.spec.name),
        girders,
        modes,
        shapes,
        supports: bridge.pier_x.clone(),
    };
    model.validate()?;
    Ok((
        model,
        FeReport {
            girders: reports,
            modes: mode_reports,
            dropped_by_max_modes,
        },
    ))
}
