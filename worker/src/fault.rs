//! Fault injection for the fault suite (docs/testing.md, "Fault suite"): a test makes chosen jobs fail
//! on every attempt, so that it can show a poison job parked with its error after the attempt cap while
//! the rest of the campaign finishes.
//!
//! It is switched on only by the environment variable [`FAIL_JOBS_VAR`], which no configuration file,
//! flag or coordinator message can set: a campaign run without it never fails a job on purpose. Its
//! value is one or more job patterns separated by `;`, each a comma-separated list of `field=value`
//! with the fields `beta` (β, degrees), `lane`, `u3s` (m/s), `vehicle`, `record` and `speed` (m/s); a
//! job matches a pattern when it equals every field the pattern gives (numbers within 1e-6). Example:
//! `WVBI_FAULT_FAIL_JOBS="record=2,speed=22.352"`.
//!
//! The failure is reported as retryable, as a worker-local fault would be, so the coordinator retries
//! it until `policy.max_attempts` and then parks it with the error text.

use wvbi_core::job::Scenario;

/// The environment variable that makes matching jobs fail (test use only).
pub const FAIL_JOBS_VAR: &str = "WVBI_FAULT_FAIL_JOBS";

/// The fields a pattern may give.
const FIELDS: &str = "beta, lane, u3s, vehicle, record, speed";

/// One job pattern: the fields it fixes.
#[derive(Debug, Clone, Default, PartialEq)]
struct Pattern {
    beta_deg: Option<f64>,
    lane: Option<u32>,
    u3s: Option<f64>,
    vehicle: Option<String>,
    record: Option<u64>,
    speed_m_s: Option<f64>,
}

fn near(a: Option<f64>, b: f64) -> bool {
    a.is_none_or(|a| (a - b).abs() <= 1e-6)
}

impl Pattern {
    fn matches(&self, sc: &Scenario, record: u64, speed_m_s: f64) -> bool {
        near(self.beta_deg, sc.beta_deg)
            && self.lane.is_none_or(|l| l == sc.lane)
            && near(self.u3s, sc.u3s)
            && self.vehicle.as_deref().is_none_or(|v| v == sc.vehicle)
            && self.record.is_none_or(|r| r == record)
            && near(self.speed_m_s, speed_m_s)
    }
}

/// The injected faults of this process: empty unless [`FAIL_JOBS_VAR`] is set.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    fail: Vec<Pattern>,
    /// The variable's text, for the warning and the error a failed job reports.
    spec: String,
}

impl Faults {
    /// Reads [`FAIL_JOBS_VAR`]; unset or empty means no faults.
    pub fn from_env() -> Result<Self, String> {
        match std::env::var(FAIL_JOBS_VAR) {
            Ok(v) => Self::parse(&v),
            Err(std::env::VarError::NotPresent) => Ok(Faults::default()),
            Err(std::env::VarError::NotUnicode(_)) => {
                Err(format!("{FAIL_JOBS_VAR}: the value is not UTF-8"))
            }
        }
    }

    /// Parses a value of [`FAIL_JOBS_VAR`].
    pub fn parse(spec: &str) -> Result<Self, String> {
        let mut fail = Vec::new();
        for pat in spec.split(';').map(str::trim).filter(|p| !p.is_empty()) {
            let mut p = Pattern::default();
            for field in pat.split(',').map(str::trim) {
                let (k, v) = field.split_once('=').ok_or_else(|| {
                    format!("{FAIL_JOBS_VAR}: `{field}` is not field=value (fields: {FIELDS})")
                })?;
                let (k, v) = (k.trim(), v.trim());
                let num = |what: &str| -> Result<f64, String> {
                    v.parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| format!("{FAIL_JOBS_VAR}: {what} `{v}` is not a number"))
                };
                let int = |what: &str| -> Result<u64, String> {
                    v.parse::<u64>().map_err(|_| {
                        format!("{FAIL_JOBS_VAR}: {what} `{v}` is not a non-negative integer")
                    })
                };
                match k {
                    "beta" => p.beta_deg = Some(num("beta")?),
                    "lane" => {
                        p.lane =
                            Some(u32::try_from(int("lane")?).map_err(|_| {
                                format!("{FAIL_JOBS_VAR}: lane `{v}` is out of range")
                            })?)
                    }
                    "u3s" => p.u3s = Some(num("u3s")?),
                    "vehicle" => p.vehicle = Some(v.to_string()),
                    "record" => p.record = Some(int("record")?),
                    "speed" => p.speed_m_s = Some(num("speed")?),
                    _ => {
                        return Err(format!(
                            "{FAIL_JOBS_VAR}: unknown field `{k}`; allowed: {FIELDS}"
                        ))
                    }
                }
            }
            fail.push(p);
        }
        Ok(Faults {
            fail,
            spec: spec.trim().to_string(),
        })
    }

    /// Whether any fault is injected.
    pub fn any(&self) -> bool {
        !self.fail.is_empty()
    }

    /// The variable's text.
    pub fn spec(&self) -> &str {
        &self.spec
    }

    /// Whether the job (scenario, record, speed) is made to fail.
    pub fn fails(&self, sc: &Scenario, record: u64, speed_m_s: f64) -> bool {
        self.fail.iter().any(|p| p.matches(sc, record, speed_m_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sc() -> Scenario {
        Scenario {
            beta_deg: 110.0,
            lane: 4,
            u3s: 28.16,
            vehicle: "vehicle1".into(),
        }
    }

    #[test]
    fn patterns_match_on_every_field_they_give() {
        let f = Faults::parse("record=2,speed=22.352; vehicle=vehicle2").unwrap();
        assert!(f.any());
        assert!(f.fails(&sc(), 2, 22.352));
        assert!(f.fails(&sc(), 2, 22.352 + 5e-7));
        assert!(!f.fails(&sc(), 2, 22.36));
        assert!(!f.fails(&sc(), 3, 22.352));
        let mut s2 = sc();
        s2.vehicle = "vehicle2".into();
        assert!(f.fails(&s2, 9, 1.0));
        let f =
            Faults::parse("beta=110,lane=4,u3s=28.16,vehicle=vehicle1,record=0,speed=30").unwrap();
        assert!(f.fails(&sc(), 0, 30.0));
        assert!(!f.fails(&sc(), 0, 31.0));
        assert!(!Faults::parse("").unwrap().any());
        assert!(!Faults::parse(" ; ").unwrap().any());
    }

    #[test]
    fn a_malformed_value_names_the_variable_the_field_and_the_allowed_fields() {
        for (spec, want) in [
            ("record", "`record` is not field=value"),
            ("colour=red", "unknown field `colour`; allowed: beta, lane"),
            ("speed=fast", "speed `fast` is not a number"),
            ("speed=inf", "speed `inf` is not a number"),
            ("record=-1", "record `-1` is not a non-negative integer"),
            ("lane=99999999999", "lane `99999999999` is out of range"),
        ] {
            let e = Faults::parse(spec).unwrap_err();
            assert!(e.starts_with("WVBI_FAULT_FAIL_JOBS: "), "{e}");
            assert!(e.contains(want), "{spec}: {e}");
        }
    }
}
