//! The coupled wind–vehicle–bridge integration (paper Eq. 2, §3.5; docs/physics.md §6–7).
//!
//! - [`coupled`]: the driver, [`simulate`]: plan, step to the end, observe;
//! - [`crossing`]: what a crossing integrates and the checks on it;
//! - `plan`: the constant part of the effective Newmark system, factorised once;
//! - [`step`]: [`CoupledSystem`], one time step as a state transition;
//! - [`observe`]: observers of the states — time histories and accident-ratio maxima (over the deck
//!   and over the whole crossing);
//! - [`accident`]: the accident ratios of Eq. 5 for any wheel layout;
//! - [`error`]: the errors, [`SolverError`];
//! - [`road`]: the road surface under the wheels;
//! - [`dense`]: small dense solves on preallocated buffers.

pub mod accident;
pub mod coupled;
pub mod crossing;
pub mod dense;
pub mod error;
pub mod observe;
mod plan;
pub mod road;
pub mod step;

pub use accident::{AccidentLayout, AccidentRatios};
pub use coupled::simulate;
pub use crossing::{AeroLoads, Aeroelastic, Crossing, Forcing, NoForcing, SolverSettings};
pub use error::{Factorisation, SolverError};
pub use observe::{
    AccidentMaxima, AccidentMode, AssessWindow, DeckWindow, History, HistoryRecorder, JobResult,
    Maxima, Maximum, Observer, StepView,
};
pub use road::{Road, RoadRate};
pub use step::{CoupledSystem, Dimensions};
