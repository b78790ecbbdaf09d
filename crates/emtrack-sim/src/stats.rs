//! Error statistics of simulated tracking: RMS, maximum, percentiles.

/// Root-mean-square and maximum of a set of errors, with the count of failures.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorStats {
    sum_sq: f64,
    max: f64,
    n: usize,
}

impl ErrorStats {
    /// Adds one error.
    pub fn push(&mut self, e: f64) {
        self.sum_sq += e * e;
        self.max = self.max.max(e);
        self.n += 1;
    }
    /// RMS (0 with no samples).
    pub fn rms(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }
    /// Max.
    pub fn max(&self) -> f64 {
        self.max
    }
}

/// `√(Σ v² / n)`, NaN for no values.
pub fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

/// The `q` quantile (0–1) of `v` by the nearest rank, sorting `v`; NaN for no values.
pub fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

/// The median (the upper one of an even count), NaN for no values.
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    if s.is_empty() {
        f64::NAN
    } else {
        s[s.len() / 2]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats() {
        let mut s = ErrorStats::default();
        s.push(3.0);
        s.push(4.0);
        assert!((s.rms() - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(s.max(), 4.0);
    }

    #[test]
    fn rms_percentile_median() {
        assert!(rms(&[]).is_nan());
        assert!((rms(&[3.0, 4.0]) - 12.5f64.sqrt()).abs() < 1e-15);
        let mut v = [5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(percentile(&mut v, 0.5), 3.0);
        assert_eq!(percentile(&mut v, 1.0), 5.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 3.0);
    }
}
