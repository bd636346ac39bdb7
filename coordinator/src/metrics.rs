//! The building blocks of the coordinator's Prometheus metrics (docs/observability.md): a histogram
//! updated with atomics only, so that recording costs no lock on a hot path, and the writer of the text
//! exposition format (version 0.0.4) that `GET /metrics` answers with. What the coordinator exposes
//! is `service::metrics`.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// The `Content-Type` of the text exposition format.
pub const CONTENT_TYPE: &str = "text/plain; version=0.0.4";

/// Upper bounds, s, of the store's commit latency buckets: half a millisecond (a small commit on a
/// fast disk) to 5 s (a stalled disk).
pub const COMMIT_BUCKETS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0,
];

/// A histogram of durations with fixed bucket bounds (seconds), recorded without a lock.
#[derive(Debug)]
pub struct Histogram {
    bounds: &'static [f64],
    /// Observations per bucket (not cumulative); the last one is above every bound.
    buckets: Vec<AtomicU64>,
    /// Sum of the observations, ns.
    sum_ns: AtomicU64,
}

/// What a [`Histogram`] holds at one moment.
#[derive(Debug, Clone, PartialEq)]
pub struct HistogramSnapshot {
    /// (upper bound s, observations at or below it): cumulative, one per bound, then `+Inf`.
    pub buckets: Vec<(f64, u64)>,
    /// Every observation (the `+Inf` bucket).
    pub count: u64,
    /// Sum of the observations, s.
    pub sum_s: f64,
}

impl Histogram {
    /// An empty histogram with these bucket bounds (seconds, increasing).
    pub fn new(bounds: &'static [f64]) -> Histogram {
        Histogram {
            bounds,
            buckets: (0..=bounds.len()).map(|_| AtomicU64::new(0)).collect(),
            sum_ns: AtomicU64::new(0),
        }
    }

    /// Records one observation.
    pub fn observe(&self, d: Duration) {
        let s = d.as_secs_f64();
        let i = self.bounds.partition_point(|b| *b < s);
        if let Some(b) = self.buckets.get(i) {
            b.fetch_add(1, Ordering::Relaxed);
        }
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.sum_ns.fetch_add(ns, Ordering::Relaxed);
    }

    /// The cumulative buckets, count and sum now (the count is the buckets' total, so the two always
    /// agree in one snapshot).
    pub fn snapshot(&self) -> HistogramSnapshot {
        let mut total = 0u64;
        let mut buckets = Vec::with_capacity(self.buckets.len());
        for (i, b) in self.buckets.iter().enumerate() {
            total += b.load(Ordering::Relaxed);
            buckets.push((self.bounds.get(i).copied().unwrap_or(f64::INFINITY), total));
        }
        HistogramSnapshot {
            buckets,
            count: total,
            sum_s: self.sum_ns.load(Ordering::Relaxed) as f64 * 1e-9,
        }
    }
}

/// The kind of a metric family, as its `# TYPE` line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Counter,
    Gauge,
    Histogram,
}

impl Kind {
    fn as_str(self) -> &'static str {
        match self {
            Kind::Counter => "counter",
            Kind::Gauge => "gauge",
            Kind::Histogram => "histogram",
        }
    }
}

/// A text exposition being written: families (`# HELP`, `# TYPE`) and their samples.
#[derive(Debug, Default)]
pub struct Exposition {
    text: String,
}

/// A sample value as the format writes it (`+Inf`, `-Inf`, `NaN`, else the shortest decimal).
fn value_text(v: f64) -> String {
    if v.is_nan() {
        "NaN".into()
    } else if v == f64::INFINITY {
        "+Inf".into()
    } else if v == f64::NEG_INFINITY {
        "-Inf".into()
    } else {
        format!("{v}")
    }
}

/// A label value with `\`, `"` and line feeds escaped.
fn escape_label(v: &str) -> String {
    v.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

/// Help text with `\` and line feeds escaped.
fn escape_help(v: &str) -> String {
    v.replace('\\', "\\\\").replace('\n', "\\n")
}

impl Exposition {
    /// Starts a family: its `# HELP` and `# TYPE` lines.
    pub fn family(&mut self, name: &str, kind: Kind, help: &str) {
        let _ = writeln!(self.text, "# HELP {name} {}", escape_help(help));
        let _ = writeln!(self.text, "# TYPE {name} {}", kind.as_str());
    }

    /// One sample of the current family.
    pub fn sample(&mut self, name: &str, labels: &[(&str, &str)], value: f64) {
        self.text.push_str(name);
        if !labels.is_empty() {
            self.text.push('{');
            for (i, (k, v)) in labels.iter().enumerate() {
                if i > 0 {
                    self.text.push(',');
                }
                let _ = write!(self.text, "{k}=\"{}\"", escape_label(v));
            }
            self.text.push('}');
        }
        let _ = writeln!(self.text, " {}", value_text(value));
    }

    /// A family of one sample without labels.
    pub fn single(&mut self, name: &str, kind: Kind, help: &str, value: f64) {
        self.family(name, kind, help);
        self.sample(name, &[], value);
    }

    /// A histogram family: its `_bucket` samples with `le`, `_sum` and `_count`.
    pub fn histogram(&mut self, name: &str, help: &str, h: &HistogramSnapshot) {
        self.family(name, Kind::Histogram, help);
        let bucket = format!("{name}_bucket");
        for (le, n) in &h.buckets {
            self.sample(&bucket, &[("le", &value_text(*le))], *n as f64);
        }
        self.sample(&format!("{name}_sum"), &[], h.sum_s);
        self.sample(&format!("{name}_count"), &[], h.count as f64);
    }

    /// The text.
    pub fn finish(self) -> String {
        self.text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observations_fall_in_the_first_bucket_whose_bound_holds_them() {
        let h = Histogram::new(&[0.001, 0.01]);
        h.observe(Duration::from_micros(500));
        h.observe(Duration::from_millis(1));
        h.observe(Duration::from_millis(5));
        h.observe(Duration::from_secs(2));
        let s = h.snapshot();
        assert_eq!(
            s.buckets,
            vec![(0.001, 2), (0.01, 3), (f64::INFINITY, 4)],
            "cumulative, `le` inclusive"
        );
        assert_eq!(s.count, 4);
        assert!((s.sum_s - 2.0065).abs() < 1e-12, "{}", s.sum_s);
    }

    #[test]
    fn the_text_has_help_type_escaped_labels_and_histogram_series() {
        let mut e = Exposition::default();
        e.family("wvbi_jobs", Kind::Gauge, "Jobs by state.");
        e.sample("wvbi_jobs", &[("state", "done")], 12.0);
        e.sample("wvbi_jobs", &[("state", "a\"b\\c\nd")], 0.5);
        let h = Histogram::new(&[0.5]);
        h.observe(Duration::from_millis(250));
        e.histogram("wvbi_t_seconds", "A time.", &h.snapshot());
        assert_eq!(
            e.finish(),
            "# HELP wvbi_jobs Jobs by state.\n# TYPE wvbi_jobs gauge\nwvbi_jobs{state=\"done\"} 12\n\
             wvbi_jobs{state=\"a\\\"b\\\\c\\nd\"} 0.5\n# HELP wvbi_t_seconds A time.\n\
             # TYPE wvbi_t_seconds histogram\nwvbi_t_seconds_bucket{le=\"0.5\"} 1\n\
             wvbi_t_seconds_bucket{le=\"+Inf\"} 1\nwvbi_t_seconds_sum 0.25\nwvbi_t_seconds_count 1\n"
        );
    }
}
