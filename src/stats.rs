//! Small statistics the library and its tools share.

/// The median of `values` (the upper of the two middle values for an even
/// count, NaN sorted last); 0 when empty, so a stage that never ran
/// reports 0 ms rather than panicking.
pub fn median(values: Vec<f64>) -> f64 {
    quantile(values, 0.5)
}

/// The value below which a fraction `q` (0..=1) of `values` lie: the
/// element at `⌊q·n⌋` after sorting (NaN last), the last for `q = 1`;
/// 0 when empty.
pub fn quantile(mut values: Vec<f64>, q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let at = (q.clamp(0.0, 1.0) * values.len() as f64) as usize;
    values[at.min(values.len() - 1)]
}

/// Peak resident memory of this process so far, bytes (Linux's `VmHWM`;
/// `None` where `/proc/self/status` does not say).
pub fn peak_resident_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

#[cfg(test)]
mod tests {
    use super::{median, peak_resident_bytes, quantile};

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 3.0);
        assert_eq!(median(Vec::new()), 0.0);
        assert_eq!(median(vec![f64::NAN, 1.0, 2.0]), 2.0);
    }

    #[test]
    fn quantiles_and_peak_memory() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(v.clone(), 0.99), 100.0);
        assert_eq!(quantile(v.clone(), 0.0), 1.0);
        assert_eq!(quantile(v, 1.0), 100.0);
        assert_eq!(quantile(Vec::new(), 0.9), 0.0);
        if cfg!(target_os = "linux") {
            assert!(peak_resident_bytes().is_some_and(|b| b > 1 << 20));
        }
    }
}
