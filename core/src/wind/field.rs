//! A generated wind record: zero-mean turbulent fluctuations at every generated point, [3][N_p][N_t].

use serde::Serialize;

use crate::config::PointKind;

/// Axes of the velocity components.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Frame {
    /// (û, v̂, ŵ): along-flow, across-flow, vertical.
    Gp,
    /// (u^x, u^y, w) in deck axes.
    Deck,
}

impl Frame {
    pub fn name(self) -> &'static str {
        match self {
            Frame::Gp => "gp",
            Frame::Deck => "deck",
        }
    }
}

/// Sample precision of a stored record.
pub trait Sample: Copy + Send + Sync + 'static {
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    /// NumPy dtype string.
    const DESCR: &'static str;
}

impl Sample for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    const DESCR: &'static str = "<f8";
}

impl Sample for f32 {
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    const DESCR: &'static str = "<f4";
}

/// A point of a record as presented to its user (mirrored records show mirrored positions).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindFieldPoint {
    pub kind: PointKind,
    pub x_gp: f64,
    pub x_deck: f64,
    pub z: f64,
    pub mean_speed: f64,
    pub sigma: [f64; 3],
    /// Index of the point in the generating model.
    #[serde(skip)]
    pub model_index: usize,
}

/// One wind record.
#[derive(Debug, Clone)]
pub struct WindField<T: Sample> {
    pub frame: Frame,
    /// The case's wind angle.
    pub beta_deg: f64,
    /// The angle the record was generated for (differs from `beta_deg` for mirrored records).
    pub generated_beta_deg: f64,
    pub mirrored: bool,
    pub dt: f64,
    pub n_points: usize,
    pub n_steps: usize,
    pub points: Vec<WindFieldPoint>,
    /// Measured U_3s of the record (see [`super::gust`]).
    pub u3s_measured: f64,
    /// Layout [component][point][step].
    pub data: Vec<T>,
}

impl<T: Sample> WindField<T> {
    /// The time series of component c at point j.
    pub fn series(&self, c: usize, j: usize) -> &[T] {
        let start = (c * self.n_points + j) * self.n_steps;
        &self.data[start..start + self.n_steps]
    }

    /// Bytes of sample data.
    pub fn bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<T>()
    }
}
