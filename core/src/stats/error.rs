//! Errors of the campaign statistics (docs/physics.md §8).

use thiserror::Error;

/// An input the statistics of paper §4 cannot use, naming what is wrong.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum StatsError {
    /// The sample has no values.
    #[error("{what}: empty sample")]
    Empty { what: &'static str },
    /// A value is NaN or infinite.
    #[error("{what}: value {index} is not finite ({value})")]
    NotFinite {
        what: &'static str,
        index: usize,
        value: f64,
    },
    /// A parameter is outside its allowed range.
    #[error("{what}: {message}")]
    Invalid { what: &'static str, message: String },
}

/// Checks that a sample is non-empty and finite.
pub(crate) fn check_sample(what: &'static str, sample: &[f64]) -> Result<(), StatsError> {
    if sample.is_empty() {
        return Err(StatsError::Empty { what });
    }
    match sample.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(StatsError::NotFinite {
            what,
            index,
            value: sample[index],
        }),
        None => Ok(()),
    }
}
