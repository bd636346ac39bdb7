//! wvbi-core: the physics of wind–vehicle–bridge interaction (W-VBI) campaigns.
//!
//! This crate is pure and synchronous: no network, no database, no async runtime. It holds the domain
//! types (campaign and bridge specifications), the stochastic inputs of paper §2 step 1 — turbulent skew
//! wind fields (§3.2, Veers' method) and two-track ISO 8608 pavements (§3.3) — their seeds, the
//! statistics used to verify them, and the reduction of a campaign's critical speeds (bootstrap, fits,
//! accident shares, critical wind curves; paper §4, docs/physics.md §8). Equation and section numbers
//! refer to Camara, Jagadeesh & Divall, "Wind-vehicle-bridge interaction and driving safety
//! reliability under skew winds" (the paper); `docs/physics.md` sections are those of the project's
//! physics notes.

pub mod check;
pub mod config;
pub mod error;
pub mod fft;
pub mod job;
pub mod loads;
pub mod modal;
pub mod plan;
pub mod result_rules;
pub mod road;
pub mod seeds;
pub mod solver;
pub mod stats;
pub mod vehicle;
pub mod wind;

pub use config::{Bridge, Campaign, CampaignSources};

/// The solver version every result records. It names the physics, not the release: it is bumped by
/// every change that can move a result's bits (an equation, a default, an integration detail), and
/// only by those, so that results of two solvers are never silently mixed in one campaign
/// (docs/solver.md, "Solver version"). History: "0.1.0" (the crate version, used before the
/// constant existed); "1" (the same physics, renamed); "2" (the road's rate in the tyre dampers is
/// its increment over the step, `solver.road_rate = "step"`; road tables are averaged over the tyre
/// patch); "3" (the deck's velocity under a moving contact includes the convective term V·φ′·q,
/// `solver.convective`); "4" (the accident ratios are assessed over the deck by default,
/// `solver.assess`, and every result also carries the deck reading).
pub const SOLVER_VERSION: &str = "4";
pub use error::{ConfigError, InputError};
pub use modal::{EigenError, ModalError, ModelError};
