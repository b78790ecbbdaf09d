//! Measurement noise added to simulated signal matrices and raw samples.

use emtrack_core::nalgebra::Matrix3;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// A text that is not a noise level (`SIGMA` or `P%`), with the reason.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ParseNoiseError(String);

/// Measurement noise added to simulated signal matrices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// iid Gaussian with this standard deviation, in signal units.
    Absolute(f64),
    /// iid Gaussian with this standard deviation relative to the largest `|S|` element
    /// of each matrix (`0.1%` on the command line is `Relative(0.001)`).
    Relative(f64),
}

impl Noise {
    /// `SIGMA` (absolute, signal units) or `P%` (relative to the largest element).
    pub fn parse(text: &str) -> Result<Self, ParseNoiseError> {
        let t = text.trim();
        let (number, relative) = match t.strip_suffix('%') {
            Some(n) => (n, true),
            None => (t, false),
        };
        let v: f64 = number
            .trim()
            .parse()
            .map_err(|_| ParseNoiseError(format!("{text:?} is not a noise level: use SIGMA (signal units) or P% (of the largest element)")))?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(ParseNoiseError(format!(
                "{text:?}: noise must be finite and non-negative"
            )));
        }
        if relative && v > 1e6 {
            return Err(ParseNoiseError(format!(
                "{text:?}: a relative noise above 1e6 % is not a noise level"
            )));
        }
        Ok(if relative {
            Self::Relative(v / 100.0)
        } else {
            Self::Absolute(v)
        })
    }

    /// The standard deviation for a matrix `s`.
    pub fn sigma_for(&self, s: &Matrix3<f64>) -> f64 {
        match *self {
            Self::Absolute(sigma) => sigma,
            Self::Relative(fraction) => fraction * s.amax(),
        }
    }

    /// `s` plus noise.
    pub fn apply(&self, s: &Matrix3<f64>, rng: &mut impl Rng) -> Matrix3<f64> {
        let sigma = self.sigma_for(s);
        if sigma == 0.0 {
            return *s;
        }
        match Normal::new(0.0, sigma) {
            Ok(normal) => s.map(|v| v + normal.sample(rng)),
            // σ overflowed (an enormous relative level on enormous signals): the matrix is
            // all noise of infinite size, which the solver reports as non-finite.
            Err(_) => s.map(|_| f64::NAN),
        }
    }
}

impl Noise {
    /// The amplitude this level means for raw samples of a converter with `full_scale`:
    /// the absolute value, or the fraction of the full scale.
    pub fn amplitude(&self, full_scale: f64) -> f64 {
        match *self {
            Self::Absolute(v) => v,
            Self::Relative(r) => r * full_scale,
        }
    }
}

impl From<Noise> for emtrack_core::NoiseLevel {
    fn from(n: Noise) -> Self {
        match n {
            Noise::Absolute(s) => Self::Absolute(s),
            Noise::Relative(r) => Self::Relative(r),
        }
    }
}

impl std::fmt::Display for Noise {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Absolute(s) => write!(f, "σ = {s} (signal units)"),
            Self::Relative(r) => write!(f, "σ = {}% of the largest element", r * 100.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_parsing() {
        assert_eq!(Noise::parse("0.5"), Ok(Noise::Absolute(0.5)));
        assert_eq!(Noise::parse("0.1%"), Ok(Noise::Relative(0.001)));
        assert!(Noise::parse("-1").is_err());
        assert!(Noise::parse("nan").is_err());
        assert!(Noise::parse("lots").is_err());
    }

    #[test]
    fn amplitude_of_a_relative_level_is_a_fraction_of_full_scale() {
        assert_eq!(Noise::Relative(0.01).amplitude(1000.0), 10.0);
        assert_eq!(Noise::Absolute(3.0).amplitude(1000.0), 3.0);
    }
}
