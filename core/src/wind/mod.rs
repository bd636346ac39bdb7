//! Turbulent skew wind fields (paper §2 step 1, §3.2; docs/physics.md §1).
//!
//! - [`profile`]: mean speed, intensities and the Kaimal spectrum (Eq. 6);
//! - [`skew`]: the generation plane and frozen-turbulence transport;
//! - [`veers`]: the record-independent [`WindModel`] and the synthesis of records;
//! - [`gust`]: the measured 3-s gust;
//! - [`field`]: the record arrays.
//!
//! Wind groups (paper §3.5): with `symmetric_records`, β and 180° − β share records. The group angle is
//! max(β, 180° − β) ≥ 90°; its records are generated for that angle on the real bridge, and a case
//! with β < 90° sees them x-mirrored. The mirrored record keeps the mean speeds of the points it came
//! from, so on a bridge whose height profile is not symmetric it is an approximation — the one the
//! paper makes; turn `symmetric_records` off to generate every angle for its own geometry.

pub mod field;
pub mod gust;
pub mod profile;
pub mod skew;
pub mod veers;

pub use field::{Frame, Sample, WindField, WindFieldPoint};
pub use profile::COMPONENTS;
pub use veers::{ModelPoint, WindModel};

use crate::config::WindSettings;
use crate::error::InputError;

/// Which generated records a case uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindGroup {
    /// The angle the records are generated for, and the wind-seed key.
    pub angle_deg: f64,
    /// Whether the case sees the group's records x-mirrored.
    pub mirrored: bool,
}

impl WindGroup {
    /// The group of wind angle β.
    pub fn of(beta_deg: f64, settings: &WindSettings) -> Self {
        if settings.symmetric_records && beta_deg < 90.0 {
            WindGroup {
                angle_deg: 180.0 - beta_deg,
                mirrored: true,
            }
        } else {
            WindGroup {
                angle_deg: beta_deg,
                mirrored: false,
            }
        }
    }
}

/// U_b for a nominal gust level: U_b = U_3s / G.
pub fn reference_speed(settings: &WindSettings, u3s: f64) -> Result<f64, InputError> {
    if !(u3s > 0.0 && u3s < 250.0) {
        return Err(InputError::OutOfRange {
            what: "gust level U_3s (m/s)",
            value: u3s.to_string(),
            allowed: "0 to 250".into(),
        });
    }
    Ok(u3s / settings.gust_factor)
}
