//! Small statistics the library and its tools share.

/// The median of `values` (the upper of the two middle values for an even
/// count, NaN sorted last); 0 when empty, so a stage that never ran
/// reports 0 ms rather than panicking.
pub fn median(mut values: Vec<f64>) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    values[values.len() / 2]
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 3.0);
        assert_eq!(median(Vec::new()), 0.0);
        assert_eq!(median(vec![f64::NAN, 1.0, 2.0]), 2.0);
    }
}
