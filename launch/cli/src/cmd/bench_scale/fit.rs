//! The growth exponent `a` of `time ~ n^a`, least squares in log-log space.

/// Slope of `ln t` against `ln n` over the samples with `n, t > 0`; `None` with fewer than
/// two such samples or a single `n`.
///
/// # Shapes
/// `n`, `t`: `[m]` -> scalar.
pub fn growth_exponent(n: &[f64], t: &[f64]) -> Option<f64> {
    let pts: Vec<(f64, f64)> = n
        .iter()
        .zip(t)
        .filter(|(a, b)| **a > 0.0 && **b > 0.0)
        .map(|(a, b)| (a.ln(), b.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let m = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / m,
        pts.iter().map(|p| p.1).sum::<f64>() / m,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| sxy / sxx)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_known_exponents() {
        let n = [1.0, 2.0, 4.0, 8.0];
        let quad: Vec<f64> = n.iter().map(|x| 3.0 * x * x).collect();
        assert!((growth_exponent(&n, &quad).unwrap() - 2.0).abs() < 1e-12);
        let lin: Vec<f64> = n.iter().map(|x| 0.5 * x).collect();
        assert!((growth_exponent(&n, &lin).unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(growth_exponent(&[2.0, 2.0], &[1.0, 3.0]), None);
        assert_eq!(growth_exponent(&[2.0], &[1.0]), None);
    }
}
