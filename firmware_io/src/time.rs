//! Time units at the boundaries: seconds (`f64`, the deployment file's unit) to nanoseconds
//! (`u64`, the monotonic clocks' unit). The one home of the conversion for this crate and
//! `realtime` (issue 14).

/// Seconds -> nanoseconds, rounded; anything not finite and positive (NaN, infinities, zero,
/// negatives) is 0, so a bad value can never become a huge timeout.
#[inline]
pub fn s_to_ns(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s * 1e9).round() as u64
    } else {
        0
    }
}

/// Nanoseconds -> seconds.
#[inline]
pub fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_to_nanoseconds_and_back() {
        assert_eq!(s_to_ns(1.5), 1_500_000_000);
        assert_eq!(s_to_ns(0.000_000_001_4), 1);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 0.0, -3.0] {
            assert_eq!(s_to_ns(bad), 0, "{bad}");
        }
        assert!((ns_to_s(2_500_000_000) - 2.5).abs() < 1e-12);
    }
}
