//! Latency statistics and the replay results table.

use std::fmt::Write as _;

use super::{LogResult, LogStatus, ReplayReport};

/// Latency figures over a set of samples, µs (nearest-rank quantiles; 0 when there are none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct LatencyStats {
    /// Samples.
    pub n: usize,
    /// Median.
    pub median_us: u64,
    /// 99th percentile.
    pub p99_us: u64,
    /// 99.9th percentile.
    pub p999_us: u64,
    /// Largest.
    pub max_us: u64,
}

impl LatencyStats {
    /// Sorts `samples` in place and takes the nearest-rank quantiles.
    pub fn from_samples(samples: &mut [u64]) -> Self {
        samples.sort_unstable();
        let n = samples.len();
        if n == 0 {
            return Self::default();
        }
        let q = |p: f64| samples[((p * n as f64).ceil() as usize).clamp(1, n) - 1];
        Self {
            n,
            median_us: q(0.5),
            p99_us: q(0.99),
            p999_us: q(0.999),
            max_us: samples[n - 1],
        }
    }
}

/// The figure columns of a results row, after the log name (and status).
const FIGURE_HEADER: &str =
    "    dur s  states replans   setpts    n opt    med us  p99.9 us  outcomes";

/// The figure columns of `r`, in the order of [`FIGURE_HEADER`].
fn figures(r: &ReplayReport) -> String {
    let outcomes: Vec<String> = r.outcomes.iter().map(|(k, v)| format!("{k}={v}")).collect();
    format!(
        "{:>8.1} {:>7} {:>7} {:>8} {:>8} {:>9} {:>9}  {}",
        r.replay_duration_s,
        r.states,
        r.replans,
        r.setpoints,
        r.replan_latency_us.n,
        r.replan_latency_us.median_us,
        r.replan_latency_us.p999_us,
        outcomes.join(" ")
    )
}

/// The results table of one or more replays, plain text, one row per log.
pub fn format_table(reports: &[ReplayReport]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{:<52}{FIGURE_HEADER}", "log");
    for r in reports {
        let _ = writeln!(s, "{:<52} {}", r.log, figures(r));
    }
    s
}

/// The results of a multi-log replay, plain text: one row per log in the order given (its
/// figures, or `FAILED`), then each log's digest or the reason it failed, and a count line.
pub fn format_results(results: &[LogResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "{:<52} {:>7}{FIGURE_HEADER}", "log", "result");
    for res in results {
        let status = match res.status {
            LogStatus::Ok => "ok",
            LogStatus::Partial => "partial",
            LogStatus::Failed => "FAILED",
        };
        match &res.report {
            Some(r) => {
                let _ = writeln!(s, "{:<52} {status:>7} {}", r.log, figures(r));
            }
            None => {
                let name = std::path::Path::new(&res.path)
                    .file_name()
                    .map_or_else(|| res.path.clone(), |n| n.to_string_lossy().into_owned());
                let _ = writeln!(s, "{name:<52} {status:>7}  (see below)");
            }
        }
    }
    for res in results {
        match (&res.report, &res.error) {
            (Some(r), _) => {
                let _ = writeln!(
                    s,
                    "  {}: planner {}, output digest {} ({} bytes), setpoint-vs-flown RMSE {}",
                    res.path,
                    r.planner,
                    r.digest,
                    r.output_bytes,
                    r.setpoint_vs_flown_rmse_m
                        .map_or_else(|| "-".to_string(), |e| format!("{e:.3} m"))
                );
                if let Some(reason) = &r.stop_reason {
                    let _ = writeln!(
                        s,
                        "  {}: partial, replayed up to where the read stopped: {reason}",
                        res.path
                    );
                }
            }
            (None, e) => {
                let _ = writeln!(
                    s,
                    "  {}: failed: {}",
                    res.path,
                    e.as_deref().unwrap_or("(no reason given)")
                );
            }
        }
    }
    let count = |st: LogStatus| results.iter().filter(|r| r.status == st).count();
    let _ = writeln!(
        s,
        "{} log(s): {} ok, {} partial, {} failed",
        results.len(),
        count(LogStatus::Ok),
        count(LogStatus::Partial),
        count(LogStatus::Failed)
    );
    s
}

/// Prints [`format_table`] to standard output, with each log's digest below it.
pub fn print_table(reports: &[ReplayReport]) {
    print!("{}", format_table(reports));
    for r in reports {
        println!(
            "  {}: planner {}, output digest {} ({} bytes), setpoint-vs-flown RMSE {}",
            r.log,
            r.planner,
            r.digest,
            r.output_bytes,
            r.setpoint_vs_flown_rmse_m
                .map_or_else(|| "-".to_string(), |e| format!("{e:.3} m"))
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let mut v: Vec<u64> = (1..=1000).rev().collect();
        let s = LatencyStats::from_samples(&mut v);
        assert_eq!(
            (s.n, s.median_us, s.p99_us, s.p999_us, s.max_us),
            (1000, 500, 990, 999, 1000)
        );
        assert_eq!(LatencyStats::from_samples(&mut []), LatencyStats::default());
        let s = LatencyStats::from_samples(&mut [7]);
        assert_eq!((s.median_us, s.p999_us), (7, 7));
    }
}
