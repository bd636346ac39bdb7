//! The coupled wind–vehicle–bridge integration (paper Eq. 2, §3.5; PHYSICS.md §6–7).
//!
//! - [`coupled`]: Newmark time stepping of bridge modes and vehicle DOFs coupled through tyre contact;
//! - [`road`]: the road surface under the wheels;
//! - [`dense`]: small dense solves on preallocated buffers.

pub mod coupled;
pub mod dense;
pub mod road;

pub use coupled::{
    simulate, AccidentMode, AeroLoads, Aeroelastic, Crossing, Forcing, History, JobResult, Maximum,
    NoForcing, SolverSettings,
};
pub use road::Road;
