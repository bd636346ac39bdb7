//! Wind loads: on the deck (paper Eq. 4 and the linear quasi-steady model, docs/physics.md §3) and on the
//! vehicle (Eq. 3, docs/physics.md §5), from coefficient tables read from CSV.

pub mod coefficients;
pub mod deck;
pub mod lanes;
pub mod vehicle;

pub use coefficients::{DeckCoefficients, VehicleCoefficients};
pub use lanes::LaneDerivation;
