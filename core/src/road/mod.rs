//! Two-track pavement irregularities (paper §2 step 1, Eq. 1, §3.3; docs/physics.md §2).
//!
//! - [`iso8608`]: the displacement PSD G_d(n) of ISO 8608 classes A–H;
//! - [`coherence`]: the two-track coherence γ(n, d);
//! - [`profile`]: FFT synthesis of the two tracks and evaluation at any x;
//! - [`table`]: a tabulated road read from a file (the validation form of `wvbi simulate`).

pub mod coherence;
pub mod iso8608;
pub mod profile;
pub mod table;

pub use coherence::RoadCoherence;
pub use profile::{RoadGenerator, RoadProfile};
pub use table::RoadTable;
