//! The road surface under a wheel: flat, a generated two-track [`RoadProfile`], or a table from a file,
//! as the tyre sees it, and the road's rate over a time step (docs/solver.md, "Road excitation").

use serde::{Deserialize, Serialize};

use crate::road::profile::Track;
use crate::road::RoadProfile;
use crate::vehicle::TrackSide;

/// Road irregularity along the travel coordinate s (m).
#[derive(Debug, Clone, Copy)]
pub enum Road<'a> {
    Flat,
    /// A generated profile whose x = 0 lies at travel coordinate `origin_s`. The caller averages it over
    /// the tyre patch beforehand (`RoadProfile::contact_filtered`), on its own grid.
    Profile {
        profile: &'a RoadProfile,
        origin_s: f64,
    },
    /// A table: s increasing, one elevation per track (the same slice for both gives equal tracks),
    /// linear between rows and held at the end values outside them. The tyre sees the exact mean of
    /// this piecewise-linear road over a patch of `patch_m` metres centred on the contact point
    /// (0 = point contact).
    Table {
        s: &'a [f64],
        windward: &'a [f64],
        leeward: &'a [f64],
        patch_m: f64,
    },
}

/// How the road's rate ṙ enters the tyre dampers (`solver.road_rate`).
///
/// - `Step` (default): the increment of the road the tyre sees over the time step, divided by Δt:
///   ṙ(t) = (r(s(t)) − r(s(t) − VΔt)) / Δt. The damper's impulse over a step is then c·Δr whatever the
///   road does inside the step, so a short, steep feature (a ramp of a few millimetres) gives the
///   physical impulse at any Δt.
/// - `Slope`: the slope of the road at the contact times the speed, ṙ = V·dr/ds (the solver before
///   solver version 2). A step that samples a steep ramp gives an impulse many times the physical one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RoadRate {
    #[default]
    Step,
    Slope,
}

/// (elevation, slope) of the linear interpolant of a table at x.
fn table(s: &[f64], z: &[f64], x: f64) -> (f64, f64) {
    if s.len() < 2 || x <= s[0] {
        return (z.first().copied().unwrap_or(0.0), 0.0);
    }
    if x >= s[s.len() - 1] {
        return (z[z.len() - 1], 0.0);
    }
    let i = s.partition_point(|&v| v <= x) - 1;
    let slope = (z[i + 1] - z[i]) / (s[i + 1] - s[i]);
    (z[i] + slope * (x - s[i]), slope)
}

/// ∫ of the table's interpolant (held constant outside the rows) over [a, b], a < b: exact, segment by
/// segment (trapezoids of the clipped segments).
fn table_integral(s: &[f64], z: &[f64], a: f64, b: f64) -> f64 {
    let n = s.len();
    let (first, last) = (s[0], s[n - 1]);
    let mut sum = 0.0;
    if a < first {
        sum += z[0] * (b.min(first) - a);
    }
    if b > last {
        sum += z[n - 1] * (b - a.max(last));
    }
    let (lo, hi) = (a.max(first), b.min(last));
    if lo < hi {
        let mut i = s.partition_point(|&v| v <= lo).clamp(1, n - 1) - 1;
        let mut x0 = lo;
        let mut z0 = table(s, z, lo).0;
        while x0 < hi {
            let x1 = s[i + 1].min(hi);
            let z1 = if x1 == s[i + 1] {
                z[i + 1]
            } else {
                table(s, z, x1).0
            };
            sum += 0.5 * (z0 + z1) * (x1 - x0);
            x0 = x1;
            z0 = z1;
            i += 1;
            if i + 1 >= n {
                break;
            }
        }
    }
    sum
}

/// Whether a table is read through a patch (a table of fewer than two rows, or no patch, is read at
/// the point).
fn patched(s: &[f64], patch: f64) -> bool {
    s.len() >= 2 && patch > 0.0
}

/// Elevation of a table as a tyre with a patch of `patch` metres sees it.
fn table_patch_elevation(s: &[f64], z: &[f64], x: f64, patch: f64) -> f64 {
    if !patched(s, patch) {
        return table(s, z, x).0;
    }
    table_integral(s, z, x - 0.5 * patch, x + 0.5 * patch) / patch
}

/// (elevation, slope) of a table as a tyre with a patch of `patch` metres sees it.
fn table_patch(s: &[f64], z: &[f64], x: f64, patch: f64) -> (f64, f64) {
    if !patched(s, patch) {
        return table(s, z, x);
    }
    let (a, b) = (x - 0.5 * patch, x + 0.5 * patch);
    (
        table_patch_elevation(s, z, x, patch),
        (table(s, z, b).0 - table(s, z, a).0) / patch,
    )
}

impl Road<'_> {
    /// (elevation, slope dz/ds) of a track at travel coordinate s, as the tyre sees it.
    #[inline]
    pub fn at(&self, track: TrackSide, s: f64) -> (f64, f64) {
        match self {
            Road::Flat => (0.0, 0.0),
            Road::Profile { profile, origin_s } => {
                let t = match track {
                    TrackSide::Windward => Track::Windward,
                    TrackSide::Leeward => Track::Leeward,
                };
                profile.elevation_slope(t, s - origin_s)
            }
            Road::Table {
                s: xs,
                windward,
                leeward,
                patch_m,
            } => match track {
                TrackSide::Windward => table_patch(xs, windward, s, *patch_m),
                TrackSide::Leeward => table_patch(xs, leeward, s, *patch_m),
            },
        }
    }

    /// Elevation of a track at travel coordinate s, as the tyre sees it (the first value of
    /// [`Road::at`], without the slope).
    #[inline]
    pub fn elevation(&self, track: TrackSide, s: f64) -> f64 {
        match self {
            Road::Flat => 0.0,
            Road::Profile { profile, origin_s } => {
                let t = match track {
                    TrackSide::Windward => Track::Windward,
                    TrackSide::Leeward => Track::Leeward,
                };
                profile.elevation(t, s - origin_s)
            }
            Road::Table {
                s: xs,
                windward,
                leeward,
                patch_m,
            } => match track {
                TrackSide::Windward => table_patch_elevation(xs, windward, s, *patch_m),
                TrackSide::Leeward => table_patch_elevation(xs, leeward, s, *patch_m),
            },
        }
    }

    /// (elevation, rate ṙ) of a track seen by a contact at travel coordinate s moving at `speed`, the
    /// rate read as `rate` says over a step of `dt` seconds.
    #[inline]
    pub fn excitation(
        &self,
        track: TrackSide,
        s: f64,
        speed: f64,
        dt: f64,
        rate: RoadRate,
    ) -> (f64, f64) {
        match rate {
            RoadRate::Slope => {
                let (r, slope) = self.at(track, s);
                (r, slope * speed)
            }
            RoadRate::Step => {
                let r = self.elevation(track, s);
                (r, (r - self.elevation(track, s - speed * dt)) / dt)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_mean_of_a_ramp_table_is_exact() {
        // A 4 cm dip with 1 cm ramps between x = 15 and 16.01.
        let s = [0.0, 15.0, 15.01, 16.0, 16.01, 40.0];
        let z = [0.0, 0.0, -0.04, -0.04, 0.0, 0.0];
        let road = Road::Table {
            s: &s,
            windward: &z,
            leeward: &z,
            patch_m: 0.25,
        };
        // Fully inside the bottom: the depth; fully outside: zero.
        assert!((road.at(TrackSide::Windward, 15.5).0 + 0.04).abs() < 1e-15);
        assert_eq!(road.at(TrackSide::Windward, 10.0), (0.0, 0.0));
        // Patch [14.9, 15.15]: the ramp's area ½·0.01·0.04 plus 0.14 m at full depth.
        let (r, slope) = road.at(TrackSide::Windward, 15.025);
        let want = -(0.5 * 0.01 * 0.04 + 0.14 * 0.04) / 0.25;
        assert!((r - want).abs() < 1e-15, "{r} vs {want}");
        assert!((slope + 0.04 / 0.25).abs() < 1e-12, "{slope}");
        // Past the ends the table is held: a patch over the first row sees the first value.
        let held = Road::Table {
            s: &[0.0, 1.0],
            windward: &[0.01, 0.03],
            leeward: &[0.01, 0.03],
            patch_m: 0.5,
        };
        let (r, _) = held.at(TrackSide::Leeward, 0.0);
        assert!((r - (0.25 * 0.01 + 0.25 * 0.0125) / 0.5).abs() < 1e-15);
        let (r, slope) = held.at(TrackSide::Leeward, 3.0);
        assert_eq!((r, slope), (0.03, 0.0));
    }

    #[test]
    fn step_rate_is_the_increment_over_the_step() {
        let s = [0.0, 15.0, 15.01, 40.0];
        let z = [0.0, 0.0, -0.04, -0.04];
        let road = Road::Table {
            s: &s,
            windward: &z,
            leeward: &z,
            patch_m: 0.0,
        };
        // A step from 14.9 to 15.1 m at 20 m/s and Δt = 0.01 s crosses the whole ramp.
        let (r, rd) = road.excitation(TrackSide::Windward, 15.1, 20.0, 0.01, RoadRate::Step);
        assert_eq!(r, -0.04);
        assert!((rd + 4.0).abs() < 1e-12, "{rd}");
        // The pointwise slope on the ramp is 4 (m/m) · 20 m/s.
        let (_, rd) = road.excitation(TrackSide::Windward, 15.005, 20.0, 0.01, RoadRate::Slope);
        assert!((rd + 80.0).abs() < 1e-9, "{rd}");
        assert_eq!(
            road.excitation(TrackSide::Windward, 20.0, 20.0, 0.01, RoadRate::Step),
            (-0.04, 0.0)
        );
    }
}
