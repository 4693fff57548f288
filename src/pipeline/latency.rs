//! Latency histograms: per pipeline stage and end to end, recorded without allocating.

use hdrhistogram::Histogram;
use serde::Serialize;
use serde::ser::{SerializeStruct, Serializer};
use std::time::Duration;

/// Largest latency a histogram resolves (longer ones are clamped to it), nanoseconds.
const MAX_NS: u64 = 60_000_000_000;

/// One latency histogram in nanoseconds (3 significant digits).
#[derive(Debug, Clone)]
pub struct Latency {
    h: Histogram<u64>,
}

impl Default for Latency {
    fn default() -> Self {
        Self {
            h: Histogram::new_with_bounds(1, MAX_NS, 3).expect("valid histogram bounds"),
        }
    }
}

/// Percentiles of a histogram, microseconds. In JSON, a histogram without samples has `count`
/// 0 and `null` for every statistic (a latency of 0 would be a measurement).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl Serialize for Percentiles {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let measured = |v: f64| (self.count > 0).then_some(v);
        let mut m = s.serialize_struct("Percentiles", 7)?;
        m.serialize_field("count", &self.count)?;
        m.serialize_field("p50", &measured(self.p50))?;
        m.serialize_field("p90", &measured(self.p90))?;
        m.serialize_field("p99", &measured(self.p99))?;
        m.serialize_field("p999", &measured(self.p999))?;
        m.serialize_field("max", &measured(self.max))?;
        m.serialize_field("mean", &measured(self.mean))?;
        m.end()
    }
}

/// Latency against percentile, as HdrHistogram's plots draw it: `(nines, microseconds)` with
/// `nines = -log10(1 - q)` for quantile `q` (0 the smallest sample, 1 the 90th percentile, 2
/// the 99th, 3 the 99.9th), so that the tail gets as much room as the body.
pub type PercentileCurve = Vec<(f64, f64)>;

impl Latency {
    /// Records one latency.
    pub fn record(&mut self, d: Duration) {
        let ns = (d.as_nanos() as u64).clamp(1, MAX_NS);
        // Cannot fail: the value is clamped into the bounds.
        let _ = self.h.record(ns);
    }

    /// Adds another histogram's samples.
    pub fn add(&mut self, other: &Latency) {
        let _ = self.h.add(&other.h);
    }

    /// Forgets every sample.
    pub fn reset(&mut self) {
        self.h.reset();
    }

    /// Samples recorded.
    pub fn count(&self) -> u64 {
        self.h.len()
    }

    /// Its percentiles, microseconds.
    pub fn percentiles(&self) -> Percentiles {
        if self.h.is_empty() {
            return Percentiles::default();
        }
        Percentiles {
            count: self.h.len(),
            p50: us(self.h.value_at_quantile(0.5)),
            p90: us(self.h.value_at_quantile(0.9)),
            p99: us(self.h.value_at_quantile(0.99)),
            p999: us(self.h.value_at_quantile(0.999)),
            max: us(self.h.max()),
            mean: self.h.mean() / 1000.0,
        }
    }

    /// The latency at every `step` nines from the smallest sample up to the quantile that the
    /// samples still resolve (`log10(count)` nines, at most `max_nines`), then the largest
    /// sample at that last position; empty without samples.
    pub fn by_percentile(&self, step: f64, max_nines: f64) -> PercentileCurve {
        let n = self.h.len();
        if n == 0 || step <= 0.0 {
            return Vec::new();
        }
        let top = (n as f64).log10().min(max_nines);
        let mut curve: PercentileCurve = (0..)
            .map(|k| f64::from(k) * step)
            .take_while(|&x| x < top)
            .map(|x| (x, us(self.h.value_at_quantile(1.0 - 10f64.powf(-x)))))
            .collect();
        curve.push((top, us(self.h.max())));
        curve
    }
}

/// Nanoseconds as microseconds.
fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// The stages of the pipeline, in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Waiting in the frame ring, from arrival to the start of processing.
    Queue,
    /// Deinterleaving the frame into eyes.
    Split,
    /// Binarising, tracing and identifying markers in every eye.
    Vision,
    /// The bending curve and the tip.
    Bending,
    /// The contact.
    Contact,
    /// Filling and serialising the LinkState.
    Publish,
    /// Arrival to the LinkState being ready (the state's `latency_us`).
    Total,
}

impl Stage {
    /// Every stage, in order.
    pub const ALL: [Stage; 7] = [
        Stage::Queue,
        Stage::Split,
        Stage::Vision,
        Stage::Bending,
        Stage::Contact,
        Stage::Publish,
        Stage::Total,
    ];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Queue => "queue",
            Stage::Split => "split",
            Stage::Vision => "vision",
            Stage::Bending => "bending",
            Stage::Contact => "contact",
            Stage::Publish => "publish",
            Stage::Total => "total",
        }
    }
}

/// A histogram per stage.
#[derive(Debug, Clone, Default)]
pub struct StageLatency {
    stages: [Latency; 7],
}

impl StageLatency {
    /// Records a latency of `stage`.
    pub fn record(&mut self, stage: Stage, d: Duration) {
        self.stages[stage as usize].record(d);
    }

    /// The histogram of `stage`.
    pub fn get(&self, stage: Stage) -> &Latency {
        &self.stages[stage as usize]
    }

    /// Adds another set's samples.
    pub fn add(&mut self, other: &StageLatency) {
        for (a, b) in self.stages.iter_mut().zip(&other.stages) {
            a.add(b);
        }
    }

    /// Forgets every sample.
    pub fn reset(&mut self) {
        self.stages.iter_mut().for_each(Latency::reset);
    }

    /// `(stage name, percentiles)` for every stage, in pipeline order.
    pub fn report(&self) -> LatencyReport {
        LatencyReport(
            Stage::ALL
                .iter()
                .map(|s| (s.name(), self.get(*s).percentiles()))
                .collect(),
        )
    }
}

/// Percentiles by name, in the order they were added; serialises as a JSON object.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LatencyReport(pub Vec<(&'static str, Percentiles)>);

impl LatencyReport {
    /// Adds a named histogram's percentiles at the end.
    pub fn push(&mut self, name: &'static str, p: Percentiles) {
        self.0.push((name, p));
    }
}

impl Serialize for LatencyReport {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            m.serialize_entry(k, v)?;
        }
        m.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_histogram_without_samples_gives_null_statistics_not_zeros() {
        let mut l = Latency::default();
        let empty = serde_json::to_value(l.percentiles()).unwrap();
        assert_eq!(empty["count"], 0);
        for k in ["p50", "p90", "p99", "p999", "max", "mean"] {
            assert!(empty[k].is_null(), "{k}: {}", empty[k]);
        }
        l.record(Duration::from_micros(250));
        let one = serde_json::to_value(l.percentiles()).unwrap();
        assert_eq!(one["count"], 1);
        for k in ["p50", "p90", "p99", "p999", "max", "mean"] {
            let v = one[k].as_f64().unwrap();
            assert!((v - 250.0).abs() < 0.5, "{k}: {v}");
        }
    }

    #[test]
    fn the_percentile_curve_of_uniform_samples_follows_their_quantiles() {
        let mut l = Latency::default();
        assert!(l.by_percentile(0.1, 3.0).is_empty());
        // 1 to 10 000 us, each once: the latency at quantile q is 10 000 q us.
        for us in 1..=10_000u64 {
            l.record(Duration::from_micros(us));
        }
        let curve = l.by_percentile(0.25, 3.0);
        assert!(
            curve
                .windows(2)
                .all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1)
        );
        for &(x, got) in &curve[..curve.len() - 1] {
            let want = 10_000.0 * (1.0 - 10f64.powf(-x));
            // Three significant digits, and a sample's own width.
            assert!(
                (got - want).abs() <= 1e-3 * want + 1.0,
                "{x} nines: {got} against {want}"
            );
        }
        assert_eq!(curve.last(), Some(&(3.0, l.percentiles().max)));
        assert!((l.percentiles().max - 10_000.0).abs() < 10.0);
        // Ten samples resolve one nine, not three.
        let mut few = Latency::default();
        (1..=10).for_each(|ms| few.record(Duration::from_millis(ms)));
        let curve = few.by_percentile(0.5, 3.0);
        assert_eq!(
            curve.iter().map(|p| p.0).collect::<Vec<_>>(),
            [0.0, 0.5, 1.0]
        );
        assert!((curve[2].1 - 10_000.0).abs() < 10.0);
    }
}
