//! Per-stage latency histograms (HdrHistogram), preallocated so that recording never allocates.
//!
//! ## Overview
//! [`LatencyStats`] holds one histogram per [`Stage`], each with fixed bounds
//! (1 ns .. [`MAX_TRACKABLE_NS`], 3 significant digits) and auto-resize off: the counts array is
//! allocated once in [`LatencyStats::new`] and [`LatencyStats::record_ns`] only increments a
//! counter (values above the bound are clamped to it). Each thread owns its own `LatencyStats`
//! (no sharing, no locks); the executive merges them at exit with [`LatencyStats::merge`] and
//! prints [`LatencyStats::table`], writes [`LatencyStats::to_json`], and puts
//! [`LatencyStats::log_lines`] into the flight log.

use hdrhistogram::Histogram;

/// Largest value a histogram tracks: 10 s in nanoseconds (larger values are clamped).
pub const MAX_TRACKABLE_NS: u64 = 10_000_000_000;

/// The measured stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Stage {
    /// One replan (planner call), start to end.
    Replan = 0,
    /// One whole tick of the planner loop (wake-up to sleep).
    Tick = 1,
    /// A polyline's arrival in the mailbox to its first use by a replan.
    PolylineArrivalToUse = 2,
    /// Link round trip (command to acknowledgement, or timesync).
    LinkRoundTrip = 3,
    /// How late the loop woke after its absolute deadline.
    TickLateness = 4,
}

/// Number of [`Stage`]s.
pub const STAGE_COUNT: usize = 5;

/// Every stage, in `repr(u8)` order.
pub const ALL_STAGES: [Stage; STAGE_COUNT] = [
    Stage::Replan,
    Stage::Tick,
    Stage::PolylineArrivalToUse,
    Stage::LinkRoundTrip,
    Stage::TickLateness,
];

impl Stage {
    /// Stable snake_case name (tables, JSON, log).
    pub fn name(self) -> &'static str {
        match self {
            Stage::Replan => "replan",
            Stage::Tick => "tick",
            Stage::PolylineArrivalToUse => "polyline_arrival_to_use",
            Stage::LinkRoundTrip => "link_round_trip",
            Stage::TickLateness => "tick_lateness",
        }
    }

    /// The stage with this `repr(u8)` value.
    pub fn from_u8(v: u8) -> Option<Stage> {
        ALL_STAGES.get(v as usize).copied()
    }
}

/// Summary of one stage, in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Number of samples.
    pub n: u64,
    /// Median, us.
    pub median_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// 99.9th percentile, us.
    pub p999_us: f64,
    /// Maximum, us.
    pub max_us: f64,
}

/// One preallocated histogram per stage; see the module doc.
#[derive(Debug, Clone)]
pub struct LatencyStats {
    hists: [Histogram<u64>; STAGE_COUNT],
}

impl Default for LatencyStats {
    fn default() -> Self {
        Self::new()
    }
}

fn new_hist() -> Histogram<u64> {
    // Constant bounds that hdrhistogram accepts (low >= 1, high >= 2 * low, sigfig <= 5): this
    // cannot fail, whatever the input.
    #[allow(clippy::expect_used)]
    Histogram::new_with_bounds(1, MAX_TRACKABLE_NS, 3).expect("constant histogram bounds are valid")
}

impl LatencyStats {
    /// Empty histograms for every stage (allocates all counts now).
    pub fn new() -> Self {
        LatencyStats {
            hists: [new_hist(), new_hist(), new_hist(), new_hist(), new_hist()],
        }
    }

    /// Record one duration of `stage` in nanoseconds. Never allocates; values above
    /// [`MAX_TRACKABLE_NS`] are clamped, 0 is recorded as 1 ns.
    pub fn record_ns(&mut self, stage: Stage, ns: u64) {
        self.hists[stage as usize].saturating_record(ns.max(1));
    }

    /// Summary of `stage` (all zeros when empty).
    pub fn summary(&self, stage: Stage) -> Summary {
        let h = &self.hists[stage as usize];
        let n = h.len();
        if n == 0 {
            return Summary {
                n: 0,
                median_us: 0.0,
                p99_us: 0.0,
                p999_us: 0.0,
                max_us: 0.0,
            };
        }
        let us = |ns: u64| ns as f64 / 1000.0;
        Summary {
            n,
            median_us: us(h.value_at_quantile(0.5)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }

    /// Add every sample of `other` (e.g. the link thread's stats into the loop's).
    pub fn merge(&mut self, other: &LatencyStats) {
        for (a, b) in self.hists.iter_mut().zip(other.hists.iter()) {
            // Same bounds on both sides, so the addition cannot fail; on the impossible failure
            // the samples of that stage are left out rather than panicking at exit.
            let _ = a.add(b);
        }
    }

    /// Forget every sample (keeps the allocation).
    pub fn reset(&mut self) {
        for h in self.hists.iter_mut() {
            h.reset();
        }
    }

    /// A printable table, one line per stage, values in us.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<24} {:>9} {:>11} {:>11} {:>11} {:>11}\n",
            "stage", "n", "median_us", "p99_us", "p99.9_us", "max_us"
        );
        for st in ALL_STAGES {
            let m = self.summary(st);
            s.push_str(&format!(
                "{:<24} {:>9} {:>11.1} {:>11.1} {:>11.1} {:>11.1}\n",
                st.name(),
                m.n,
                m.median_us,
                m.p99_us,
                m.p999_us,
                m.max_us
            ));
        }
        s
    }

    /// `{"replan": {"n":..,"median_us":..,"p99_us":..,"p999_us":..,"max_us":..}, ...}`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut map = serde_json::Map::new();
        for st in ALL_STAGES {
            let v = serde_json::to_value(self.summary(st)).unwrap_or(serde_json::Value::Null);
            map.insert(st.name().to_string(), v);
        }
        serde_json::Value::Object(map)
    }

    /// One short line per stage for the flight log's logging messages, e.g.
    /// `latency replan n=100 median_us=210.0 p99_us=400.0 p999_us=450.0 max_us=460.0`.
    pub fn log_lines(&self) -> Vec<String> {
        ALL_STAGES
            .iter()
            .map(|&st| {
                let m = self.summary(st);
                format!(
                    "latency {} n={} median_us={:.1} p99_us={:.1} p999_us={:.1} max_us={:.1}",
                    st.name(),
                    m.n,
                    m.median_us,
                    m.p99_us,
                    m.p999_us,
                    m.max_us
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_of_known_samples() {
        let mut s = LatencyStats::new();
        for i in 1..=1000u64 {
            s.record_ns(Stage::Replan, i * 1000); // 1..1000 us
        }
        let m = s.summary(Stage::Replan);
        assert_eq!(m.n, 1000);
        assert!((m.median_us - 500.0).abs() < 1.0, "{m:?}");
        assert!((m.p99_us - 990.0).abs() < 2.0, "{m:?}");
        assert!((m.max_us - 1000.0).abs() < 1.0, "{m:?}");
        assert_eq!(s.summary(Stage::Tick).n, 0);
        let j = s.to_json();
        assert_eq!(j["replan"]["n"], 1000);
        assert!(s.table().contains("replan"));
        assert_eq!(s.log_lines().len(), STAGE_COUNT);
    }

    #[test]
    fn clamps_and_merges() {
        let mut a = LatencyStats::new();
        let mut b = LatencyStats::new();
        a.record_ns(Stage::LinkRoundTrip, u64::MAX);
        b.record_ns(Stage::LinkRoundTrip, 0);
        a.merge(&b);
        let m = a.summary(Stage::LinkRoundTrip);
        assert_eq!(m.n, 2);
        assert!(m.max_us >= MAX_TRACKABLE_NS as f64 / 1000.0 * 0.99);
        a.reset();
        assert_eq!(a.summary(Stage::LinkRoundTrip).n, 0);
    }
}
