//! The road surface under a wheel: flat, a generated two-track [`RoadProfile`], or a table from a file.

use crate::road::profile::Track;
use crate::road::RoadProfile;
use crate::vehicle::TrackSide;

/// Road irregularity along the travel coordinate s (m).
#[derive(Debug, Clone, Copy)]
pub enum Road<'a> {
    Flat,
    /// A generated profile whose x = 0 lies at travel coordinate `origin_s`.
    Profile {
        profile: &'a RoadProfile,
        origin_s: f64,
    },
    /// A table: s increasing, one elevation per track (the same slice for both gives equal tracks).
    Table {
        s: &'a [f64],
        windward: &'a [f64],
        leeward: &'a [f64],
    },
}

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

impl Road<'_> {
    /// (elevation, slope dz/ds) of a track at travel coordinate s.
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
            } => match track {
                TrackSide::Windward => table(xs, windward, s),
                TrackSide::Leeward => table(xs, leeward, s),
            },
        }
    }
}
