//! Bridge modal models (paper §2 step 2, §3.1; docs/physics.md §3): frequencies, damping and unit-modal-mass
//! shapes at deck nodes, per girder (beam line), with the shapes interpolated at any contact point.
//!
//! Sources: [`beam`] (a simply supported beam with analytic sine modes, for validation), [`mdyn`] (the
//! plain-text folder exported from ABAQUS and read by the public MDyn solver) and [`native`] (wvbi's own
//! documented text format, which `wvbi bridge build` writes).

pub mod beam;
pub mod eigen;
mod error;
pub mod fe;
mod load;
pub mod mdyn;
pub mod native;

use serde::{Deserialize, Serialize};

pub use error::{EigenError, ModalError, ModelError};
pub use load::{load, LoadError};

/// What a mode mostly does, judged by its kinetic-energy shares (for reports; the solver uses all
/// components of every mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModeKind {
    Lateral,
    Vertical,
    Torsion,
}

/// One vibration mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mode {
    pub frequency_hz: f64,
    /// Damping ratio (0.01 = 1 %).
    pub damping: f64,
}

/// A beam line of the deck (one girder) with the x of its nodes, increasing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Girder {
    pub name: String,
    /// Transverse position of the girder axis, m (+y northward).
    pub y: f64,
    pub x: Vec<f64>,
}

/// Modal model of the deck: modes with unit modal mass and their shapes (lateral p [m], vertical h [m],
/// torsion α [rad]) at every girder node.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalModel {
    pub name: String,
    pub girders: Vec<Girder>,
    pub modes: Vec<Mode>,
    /// Layout: `shapes[g][mode][node][component]`, component 0 = p, 1 = h, 2 = α.
    pub shapes: Vec<Vec<f64>>,
    /// x of the supports P1, P2, … (abutments and piers), when known; names the spans in reports.
    pub supports: Vec<f64>,
}

/// Shape values of every mode at one point of a girder, ready to project forces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeAt {
    pub girder: usize,
    /// Index of the node at the left of the point and the weight of the right node.
    pub node: usize,
    pub weight: f64,
}

impl ModalModel {
    pub fn n_modes(&self) -> usize {
        self.modes.len()
    }

    /// Circular frequency of mode n, rad/s.
    pub fn omega(&self, n: usize) -> f64 {
        2.0 * std::f64::consts::PI * self.modes[n].frequency_hz
    }

    /// Where x falls on girder g, or `None` off the girder.
    pub fn locate(&self, girder: usize, x: f64) -> Option<ShapeAt> {
        self.locate_from(girder, x, None)
    }

    /// Like [`locate`](Self::locate), starting the search at node `hint` (the previous position of a point
    /// that moves monotonically), which makes it O(1) per step.
    #[inline]
    pub fn locate_from(&self, girder: usize, x: f64, hint: Option<usize>) -> Option<ShapeAt> {
        let xs = &self.girders[girder].x;
        if xs.len() < 2 || x < xs[0] || x > xs[xs.len() - 1] {
            return None;
        }
        let last = xs.len() - 2;
        let i = match hint {
            Some(h) if h <= last && xs[h] <= x => {
                let mut i = h;
                while i < last && xs[i + 1] <= x {
                    i += 1;
                }
                i
            }
            Some(h) if h <= last && h > 0 && xs[h - 1] <= x => h - 1,
            _ => (xs.partition_point(|&v| v <= x).max(1) - 1).min(last),
        };
        let weight = (x - xs[i]) / (xs[i + 1] - xs[i]);
        Some(ShapeAt {
            girder,
            node: i,
            weight,
        })
    }

    /// Shape component `comp` of mode n at a located point (linear between nodes).
    #[inline]
    pub fn shape(&self, at: ShapeAt, n: usize, comp: usize) -> f64 {
        let nn = self.girders[at.girder].x.len();
        let s = &self.shapes[at.girder];
        let a = s[(n * nn + at.node) * 3 + comp];
        let b = s[(n * nn + at.node + 1) * 3 + comp];
        a + at.weight * (b - a)
    }

    /// Fills `out[n]` with the vertical displacement shape at a point `offset` metres (+y) from the
    /// girder axis: h + offset·α (torsion α positive about +x, so that +y rises).
    pub fn vertical_row(&self, at: ShapeAt, offset: f64, out: &mut [f64]) {
        for (n, o) in out.iter_mut().enumerate().take(self.n_modes()) {
            *o = self.shape(at, n, 1) + offset * self.shape(at, n, 2);
        }
    }

    /// Fills `out[n]` with the lateral displacement shape p at a point.
    pub fn lateral_row(&self, at: ShapeAt, out: &mut [f64]) {
        for (n, o) in out.iter_mut().enumerate().take(self.n_modes()) {
            *o = self.shape(at, n, 0);
        }
    }

    /// Modes whose shape components `comps` are non-zero somewhere on girder g, ascending.
    pub fn active_modes(&self, girder: usize, comps: &[usize]) -> Vec<usize> {
        let nn = self.girders[girder].x.len();
        let s = &self.shapes[girder];
        (0..self.n_modes())
            .filter(|&n| (0..nn).any(|j| comps.iter().any(|&c| s[(n * nn + j) * 3 + c] != 0.0)))
            .collect()
    }

    /// The dominant component of mode n (largest Σ shape² over nodes; torsion weighted by a radius of
    /// gyration of 4 m so that rotations compare with displacements).
    pub fn kind(&self, n: usize) -> ModeKind {
        let mut e = [0.0f64; 3];
        for (g, gi) in self.girders.iter().enumerate() {
            let nn = gi.x.len();
            for j in 0..nn {
                for (c, ec) in e.iter_mut().enumerate() {
                    let v = self.shapes[g][(n * nn + j) * 3 + c];
                    *ec += v * v * if c == 2 { 16.0 } else { 1.0 };
                }
            }
        }
        match (0..3).max_by(|a, b| e[*a].total_cmp(&e[*b])) {
            Some(0) => ModeKind::Lateral,
            Some(1) => ModeKind::Vertical,
            _ => ModeKind::Torsion,
        }
    }

    /// Keeps the modes with frequency ≤ `f_max` (and at most `max_modes`, lowest first).
    pub fn truncate(&mut self, f_max: f64, max_modes: usize) {
        let keep: Vec<usize> = (0..self.n_modes())
            .filter(|&n| self.modes[n].frequency_hz <= f_max)
            .take(max_modes)
            .collect();
        self.select(&keep);
    }

    /// Keeps the given modes, in that order.
    pub fn select(&mut self, keep: &[usize]) {
        for (g, gi) in self.girders.iter().enumerate() {
            let nn = gi.x.len();
            let old = &self.shapes[g];
            let mut s = Vec::with_capacity(keep.len() * nn * 3);
            for &n in keep {
                s.extend_from_slice(&old[n * nn * 3..(n + 1) * nn * 3]);
            }
            self.shapes[g] = s;
        }
        self.modes = keep.iter().map(|&n| self.modes[n].clone()).collect();
    }

    /// The span a deck x lies in, as "P9–P10", when the supports are known.
    pub fn span_name(&self, x: f64) -> Option<String> {
        let s = &self.supports;
        if s.len() < 2 || x < s[0] || x > s[s.len() - 1] {
            return None;
        }
        let i = (s.partition_point(|&v| v <= x).max(1) - 1).min(s.len() - 2);
        Some(format!("P{}–P{}", i + 1, i + 2))
    }

    /// Checks internal consistency (sizes, increasing node x, finite values).
    pub fn validate(&self) -> Result<(), ModelError> {
        if self.girders.is_empty() {
            return Err(ModelError::NoGirder);
        }
        if self.shapes.len() != self.girders.len() {
            return Err(ModelError::ShapeTables {
                girders: self.girders.len(),
                tables: self.shapes.len(),
            });
        }
        for (g, gi) in self.girders.iter().enumerate() {
            if gi.x.len() < 2 || gi.x.windows(2).any(|w| w[1] <= w[0]) {
                return Err(ModelError::NodeOrder {
                    girder: gi.name.clone(),
                });
            }
            let expected = self.modes.len() * gi.x.len() * 3;
            if self.shapes[g].len() != expected {
                return Err(ModelError::ShapeSize {
                    girder: gi.name.clone(),
                    found: self.shapes[g].len(),
                    expected,
                });
            }
            if self.shapes[g].iter().any(|v| !v.is_finite()) {
                return Err(ModelError::NonFiniteShape {
                    girder: gi.name.clone(),
                });
            }
        }
        for (n, m) in self.modes.iter().enumerate() {
            if !(m.frequency_hz > 0.0
                && m.frequency_hz.is_finite()
                && (0.0..1.0).contains(&m.damping))
            {
                return Err(ModelError::Mode {
                    mode: n + 1,
                    frequency_hz: m.frequency_hz,
                    damping: m.damping,
                });
            }
        }
        Ok(())
    }
}
