//! Errors of the coupled integration: inputs a crossing cannot be integrated with, checked once when the
//! system is planned, and factorisations of the effective system (paper Eq. 2 under Newmark's scheme)
//! that fail, at plan time or during the time loop.

use thiserror::Error;

/// A matrix the coupled system factorises (Cholesky).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Factorisation {
    /// K_v + tyre stiffness: the vehicle's static equilibrium on the road at t = 0.
    StaticEquilibrium,
    /// The body block A of the vehicle's effective matrix (the DOFs without contacts).
    VehicleBody,
    /// The Schur complement C − Bᵀ A⁻¹ B of the vehicle on its wheel DOFs, without the deck.
    WheelSchur,
    /// W⁻¹ + G of one group of contacts that share bridge modes (the Woodbury capacitance matrix).
    ContactGroup { group: usize },
    /// The wheel Schur complement with the bridge's flexibility at the contacts.
    VehicleEffective,
}

impl std::fmt::Display for Factorisation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Factorisation::StaticEquilibrium => write!(f, "static vehicle stiffness"),
            Factorisation::VehicleBody => write!(f, "vehicle body block"),
            Factorisation::WheelSchur => write!(f, "vehicle wheel schur complement"),
            Factorisation::ContactGroup { group } => write!(f, "contact matrix of group {group}"),
            Factorisation::VehicleEffective => write!(f, "vehicle effective matrix"),
        }
    }
}

/// Why a crossing cannot be integrated.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SolverError {
    /// An input of the crossing is out of its domain (`what` names it, `value` is what was given).
    #[error("coupled solver: {what} = {value} is not allowed: {reason}")]
    InvalidInput {
        what: &'static str,
        value: String,
        reason: &'static str,
    },
    /// A constant matrix of the plan is not positive definite.
    #[error("coupled solver: {which} is not positive definite (when planning the crossing)")]
    PlanNotPositiveDefinite { which: Factorisation },
    /// A matrix of the time loop is not positive definite at a step.
    #[error("coupled solver: {which} is not positive definite at step {step} (t = {time_s} s)")]
    NotPositiveDefinite {
        which: Factorisation,
        step: usize,
        time_s: f64,
    },
    /// The contact forces became NaN or infinite.
    #[error(
        "coupled solver: contact force {contact} is not finite at step {step} (t = {time_s} s)"
    )]
    NonFinite {
        contact: usize,
        step: usize,
        time_s: f64,
    },
}

impl SolverError {
    pub(crate) fn invalid(
        what: &'static str,
        value: impl std::fmt::Display,
        reason: &'static str,
    ) -> Self {
        SolverError::InvalidInput {
            what,
            value: value.to_string(),
            reason,
        }
    }
}
