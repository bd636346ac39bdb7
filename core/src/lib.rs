//! wvbi-core: the physics of wind–vehicle–bridge interaction (W-VBI) campaigns.
//!
//! This crate is pure and synchronous: no network, no database, no async runtime. It holds the domain
//! types (campaign and bridge specifications), the stochastic inputs of paper §2 step 1 — turbulent skew
//! wind fields (§3.2, Veers' method) and two-track ISO 8608 pavements (§3.3) — their seeds, and the
//! statistics used to verify them. Equation and section numbers refer to
//! Camara, Jagadeesh & Divall, "Wind-vehicle-bridge interaction and driving safety reliability under skew
//! winds" (the paper); `docs/physics.md` sections are those of the project's physics notes.

pub mod config;
pub mod error;
pub mod fft;
pub mod job;
pub mod loads;
pub mod modal;
pub mod plan;
pub mod road;
pub mod seeds;
pub mod solver;
pub mod stats;
pub mod vehicle;
pub mod wind;

pub use config::{Bridge, Campaign, CampaignSources};

/// The solver version every result records: the crate version.
pub const SOLVER_VERSION: &str = env!("CARGO_PKG_VERSION");
pub use error::{ConfigError, InputError};
pub use modal::{EigenError, ModalError, ModelError};
