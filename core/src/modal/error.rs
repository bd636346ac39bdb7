//! Error types of the modal models: reading modal files (MDyn folders, native JSON), checking a model's
//! consistency, building the FE model of the deck and solving its eigenproblem.

use thiserror::Error;

/// A modal model whose parts do not fit together (sizes, node order, non-finite values, frequencies).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModelError {
    #[error("a modal model needs at least one girder")]
    NoGirder,
    #[error("{girders} girders but {tables} shape tables; one per girder is needed")]
    ShapeTables { girders: usize, tables: usize },
    #[error("girder {girder}: needs two or more nodes with x strictly increasing")]
    NodeOrder { girder: String },
    #[error("girder {girder}: shape table has {found} values; {expected} are needed")]
    ShapeSize {
        girder: String,
        found: usize,
        expected: usize,
    },
    #[error("girder {girder}: non-finite shape value")]
    NonFiniteShape { girder: String },
    /// `mode` counts from 1.
    #[error(
        "mode {mode}: frequency {frequency_hz} Hz, damping {damping}; need a finite f > 0 and 0 ≤ damping < 1"
    )]
    Mode {
        mode: usize,
        frequency_hz: f64,
        damping: f64,
    },
}

/// A failure of the banded generalized eigen-solver ([`super::eigen`]).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EigenError {
    #[error(
        "zero pivot at row {row} of the LDLᵀ factorization (singular matrix or shift at an eigenvalue)"
    )]
    ZeroPivot { row: usize },
    #[error("the Sturm count at λ = {lambda}: zero pivot at row {row} of LDLᵀ(K − λM), even with λ raised")]
    Sturm { lambda: f64, row: usize },
    #[error("stiffness K is {k} × {k} but mass M is {m} × {m}")]
    SizeMismatch { k: usize, m: usize },
    #[error(
        "eigen options block_size = {block_size}, tolerance = {tolerance}: need block_size ≥ 1 and 0 < tolerance < 0.01"
    )]
    Options { block_size: usize, tolerance: f64 },
    #[error("shifted matrix K − σM (σ = {sigma}) cannot be factored: zero pivot at row {row}")]
    ShiftSingular { sigma: f64, row: usize },
    #[error(
        "shifted matrix K − σM (σ = {sigma}) is not positive definite: {below} eigenvalue(s) lie below the shift (a mechanism or missing support?)"
    )]
    NotPositiveDefinite { sigma: f64, below: usize },
    #[error("eigen-solver: {found} of {needed} eigenpairs found after {runs} Lanczos runs")]
    NotConverged {
        found: usize,
        needed: usize,
        runs: usize,
    },
    #[error("eigen-solver: {found} eigenvalues ≤ {cap} found, but the Sturm count is {sturm}")]
    CountMismatch {
        found: usize,
        cap: f64,
        sturm: usize,
    },
    #[error("eigen-solver: the Rayleigh–Ritz step failed: {reason}")]
    RayleighRitz { reason: &'static str },
}

/// A modal model that cannot be read or built. Errors of files name the file and the line or field;
/// errors of the FE model name the `[structure]` key, pier or girder of the bridge file.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ModalError {
    /// A line of a modal file is malformed or refers to something missing; `line` counts from 1.
    #[error("{file}:{line}: {message}")]
    Line {
        file: String,
        line: usize,
        message: String,
    },
    /// A field of a structured modal file (native JSON) has the wrong shape or value.
    #[error("{file}: {field}: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
    /// A modal file is unusable as a whole (empty, no path, …).
    #[error("{file}: {message}")]
    File { file: String, message: String },
    /// The model read from a file is inconsistent.
    #[error("{file}: {source}")]
    FileModel {
        file: String,
        #[source]
        source: ModelError,
    },
    /// A model built in memory (the FE model) is inconsistent.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A `[structure]` key of the bridge file has a value outside its allowed range or set.
    #[error("structure.{key}: {message}")]
    Structure { key: String, message: String },
    /// A pier is too short for the deck's girder depth (P1 is the west abutment).
    #[error("pier P{pier}: height {height_m:.2} m (deck height minus girder depth) is below 1 m")]
    PierHeight { pier: usize, height_m: f64 },
    /// The bridge has no girder of that index.
    #[error("the bridge has no girder {index}")]
    NoGirder { index: usize },
    /// A beam line with too few nodes, a section count that does not match, or nodes out of order.
    #[error("beam line: {reason}")]
    BeamLine { reason: &'static str },
    /// The modes found per DOF group do not add up to the Sturm count of the full line.
    #[error(
        "the FE line has {found} modes ≤ {max_frequency_hz} Hz, but the Sturm count of the full line is {sturm}"
    )]
    ModeCount {
        found: usize,
        max_frequency_hz: f64,
        sturm: usize,
    },
    /// The FE line has no mode of the kind a calibration target needs (`kind`: "vertical", "lateral").
    #[error("calibration: the FE line has no {kind} mode")]
    CalibrationNoMode { kind: &'static str },
    #[error(
        "calibration: the lateral stiffness scale did not converge (first lateral {first_lateral_hz} Hz, target {target_hz} Hz)"
    )]
    CalibrationDiverged {
        first_lateral_hz: f64,
        target_hz: f64,
    },
    #[error("calibration: the lateral mode has no deck bending energy")]
    CalibrationNoBending,
    #[error(transparent)]
    Eigen(#[from] EigenError),
    /// The FE model of a bridge file failed (the source names the key, pier or step).
    #[error("{file}: {source}")]
    Bridge {
        file: String,
        #[source]
        source: Box<ModalError>,
    },
}
