//! The campaign matrix and policies (docs/architecture.md; paper §3.5): which wind angles on which lanes,
//! gust levels, vehicles, the driving-speed ladder and the number of records.
//!
//! ```toml
//! [matrix]
//! cases = [ { lane = 1, beta_deg = [45, 50, 60, 70, 80, 90] }, { lane = 4, beta_deg = [90, 100, 110] } ]
//! gusts_m_s = [16.83, 22.21, 28.16, 34.13, 39.27]   # nominal U_3s levels
//! vehicles = ["vehicle1", "vehicle2"]
//! speeds = { from = 20, to = 80, step = 5, unit = "mph" }
//! records = 100                  # or adaptive: { pilot = 10, target_w95 = 0.15, max = 100 }
//!
//! [policy]
//! stop_at_first_accident = true   # the paper's procedure
//! lease_s = 300
//! max_attempts = 3
//! lease_order = "records-first"   # the default
//! ```

use serde::{Deserialize, Serialize};

/// `[matrix]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MatrixSpec {
    pub cases: Vec<CaseSpec>,
    /// Nominal 3-s gust levels U_3s, m/s.
    pub gusts_m_s: Vec<f64>,
    /// Vehicle names from `[[vehicles]]`.
    pub vehicles: Vec<String>,
    pub speeds: SpeedLadder,
    /// Records per scenario (the same record indices for every scenario): a number, or an adaptive
    /// design that runs a pilot and then as many records as the target width needs ([`Records`]).
    pub records: Records,
}

/// `matrix.records`: a fixed number of records per scenario, or an adaptive design (docs/physics.md
/// §8.5).
///
/// ```toml
/// records = 100                                              # every scenario runs records 0..100
/// records = { pilot = 10, target_w95 = 0.15, max = 100 }     # adaptive
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Records {
    Fixed(u64),
    Adaptive(AdaptiveRecords),
}

/// An adaptive records design (paper §4.1, steps 1–3, run live): every scenario runs `pilot` records;
/// then, each time it gains a decided record, the records its V_c sample needs for Ŵ95 ≤ `target_w95`
/// are estimated again from all its records so far (the bootstrap of Eq. 7 at N_r = N, and `rule`), and
/// records are released up to that need, never beyond `max`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveRecords {
    /// Records every scenario runs first (≥ 2: one record has no spread).
    pub pilot: u64,
    /// The normalised 95 % width Ŵ95 = W95 / mean V_c a scenario is run to (the paper's 0.15).
    pub target_w95: f64,
    /// Records a scenario never goes beyond; the store holds this many per scenario.
    pub max: u64,
    /// How the need is computed from the records so far: `"eq9"` (the default, N (Ŵ95 / target)², what
    /// the paper's Eq. 9 implies) or `"printed-eq10"` (the paper's Eq. 10 as printed).
    #[serde(default)]
    pub rule: crate::stats::RecordsRule,
}

impl Records {
    /// Records per scenario the store holds: the fixed number, or the adaptive design's `max`.
    pub fn quota(&self) -> u64 {
        match self {
            Records::Fixed(n) => *n,
            Records::Adaptive(a) => a.max,
        }
    }

    /// The adaptive design, if the campaign has one.
    pub fn adaptive(&self) -> Option<&AdaptiveRecords> {
        match self {
            Records::Fixed(_) => None,
            Records::Adaptive(a) => Some(a),
        }
    }
}

impl Serialize for Records {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Records::Fixed(n) => s.serialize_u64(*n),
            Records::Adaptive(a) => a.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Records {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Records;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "a number of records (e.g. 100) or an adaptive design \
                     { pilot = 10, target_w95 = 0.15, max = 100 }",
                )
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Records, E> {
                Ok(Records::Fixed(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Records, E> {
                u64::try_from(v)
                    .map(Records::Fixed)
                    .map_err(|_| E::custom(format!("{v} is out of range; allowed: 1 to 1000000")))
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, m: A) -> Result<Records, A::Error> {
                AdaptiveRecords::deserialize(serde::de::value::MapAccessDeserializer::new(m))
                    .map(Records::Adaptive)
            }
        }
        d.deserialize_any(V)
    }
}

/// Wind angles simulated on one lane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaseSpec {
    pub lane: u32,
    pub beta_deg: Vec<f64>,
}

/// Unit of the speed ladder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedUnit {
    Mph,
    Kmh,
    MS,
}

impl SpeedUnit {
    /// Metres per second per unit.
    pub fn to_m_s(self) -> f64 {
        match self {
            SpeedUnit::Mph => 0.447_04,
            SpeedUnit::Kmh => 1.0 / 3.6,
            SpeedUnit::MS => 1.0,
        }
    }
}

/// The driving-speed ladder from, from + step, …, to (inclusive).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedLadder {
    pub from: f64,
    pub to: f64,
    pub step: f64,
    pub unit: SpeedUnit,
}

impl SpeedLadder {
    /// The ladder's speeds in its unit, ascending.
    pub fn values(&self) -> Vec<f64> {
        let n = ((self.to - self.from) / self.step + 1e-9).floor() as usize + 1;
        (0..n).map(|i| self.from + i as f64 * self.step).collect()
    }

    /// The ladder's speeds in m/s.
    pub fn values_m_s(&self) -> Vec<f64> {
        self.values()
            .into_iter()
            .map(|v| v * self.unit.to_m_s())
            .collect()
    }
}

/// `[policy]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySpec {
    /// Release the next speed of a ladder only after a safe one, and stop at the first accident (paper
    /// §2 step 4, §3.5). Off: every speed of every ladder runs.
    pub stop_at_first_accident: bool,
    /// How long a worker holds a leased job before it returns to the queue, s.
    pub lease_s: f64,
    /// Attempts before a failing job is parked as failed.
    pub max_attempts: u32,
    /// Which ready jobs a worker is leased first; it changes no result, only the order in which they
    /// come. Optional, `"records-first"` by default (see [`LeaseOrder`]).
    pub lease_order: LeaseOrder,
}

/// `policy.lease_order`: the order in which ready jobs are leased.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LeaseOrder {
    /// `"records-first"`: lowest record index first, then scenario, then speed, so that early records of
    /// every scenario complete first and partial results mean something; a worker that holds wind
    /// records is offered the jobs on those records first.
    #[default]
    RecordsFirst,
}

impl Default for PolicySpec {
    fn default() -> Self {
        PolicySpec {
            stop_at_first_accident: true,
            lease_s: 300.0,
            max_attempts: 3,
            lease_order: LeaseOrder::RecordsFirst,
        }
    }
}
