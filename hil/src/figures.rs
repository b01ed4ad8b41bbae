//! Latency figures as the stack reports them: n, median, p99, p99.9 (and max) with a unit,
//! printed as a table or as one JSON object (`imagineuav bench <what> --json`).

use serde::Serialize;

/// One measured figure.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Figure {
    /// What was measured.
    pub name: String,
    /// Unit of the values ("us", "ms", "frames/s", ...).
    pub unit: String,
    /// Number of samples.
    pub n: usize,
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p99_9: f64,
    /// Maximum.
    pub max: f64,
}

/// Nearest-rank percentile of sorted samples (`q` in [0, 1]).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let rank = (q * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

impl Figure {
    /// Summarises raw samples (any order; non-finite samples are dropped).
    pub fn from_samples(name: &str, unit: &str, samples: &[f64]) -> Figure {
        let mut s: Vec<f64> = samples.iter().copied().filter(|x| x.is_finite()).collect();
        s.sort_by(f64::total_cmp);
        Figure {
            name: name.to_string(),
            unit: unit.to_string(),
            n: s.len(),
            median: percentile(&s, 0.5),
            p99: percentile(&s, 0.99),
            p99_9: percentile(&s, 0.999),
            max: s.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// A table of figures, one line each.
pub fn table(figures: &[Figure]) -> String {
    let mut out = format!(
        "{:<44} {:>8} {:>12} {:>12} {:>12} {:>12}  unit\n",
        "figure", "n", "median", "p99", "p99.9", "max"
    );
    for f in figures {
        out.push_str(&format!(
            "{:<44} {:>8} {:>12.3} {:>12.3} {:>12.3} {:>12.3}  {}\n",
            f.name, f.n, f.median, f.p99, f.p99_9, f.max, f.unit
        ));
    }
    out
}

/// One JSON object: `{"machine": ..., "figures": [...]}`.
pub fn json(what: &str, figures: &[Figure]) -> String {
    let v = serde_json::json!({
        "bench": what,
        "machine": machine_description(),
        "figures": figures,
    });
    v.to_string()
}

/// A short description of this machine (CPU model, cores, kernel) for the record.
pub fn machine_description() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown kernel".into());
    format!("{cpu}, {cores} cores, Linux {kernel}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_1_to_1000() {
        let s: Vec<f64> = (1..=1000).rev().map(f64::from).collect();
        let f = Figure::from_samples("x", "us", &s);
        assert_eq!(f.n, 1000);
        assert_eq!(f.median, 500.0);
        assert_eq!(f.p99, 990.0);
        assert_eq!(f.p99_9, 999.0);
        assert_eq!(f.max, 1000.0);
        let j = json("t", &[f]);
        let v: serde_json::Value = serde_json::from_str(&j).expect("json");
        assert_eq!(v["figures"][0]["p99_9"], 999.0);
    }
}
