//! Simulation helpers: measurement noise, the built-in trajectory, accuracy statistics.

use std::f64::consts::TAU;

use emtrack_core::{
    EulerAngles, GainMatrix, Pose,
    nalgebra::{Matrix3, Vector3},
    signal_matrix,
};
use rand::Rng;
use rand_distr::{Distribution, Normal};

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
    pub fn parse(text: &str) -> Result<Self, String> {
        let t = text.trim();
        let (number, relative) = match t.strip_suffix('%') {
            Some(n) => (n, true),
            None => (t, false),
        };
        let v: f64 = number
            .trim()
            .parse()
            .map_err(|_| format!("{text:?} is not a noise level: use SIGMA (signal units) or P% (of the largest element)"))?;
        if !(v.is_finite() && v >= 0.0) {
            return Err(format!("{text:?}: noise must be finite and non-negative"));
        }
        if relative && v > 1e6 {
            return Err(format!(
                "{text:?}: a relative noise above 1e6 % is not a noise level"
            ));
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

/// The built-in trajectory: `n` poses of a sensor moving along a closed figure-eight
/// in front of the transmitter (x from 0.16 m to 0.44 m, |y| ≤ 0.15 m, |z| ≤ 0.10 m),
/// turning through ±60° of yaw, ±40° of pitch and ±90° of roll. It stays in the `+x`
/// half-space, the default hemisphere. Sample `k` is at `t = k / rate`.
pub fn demo_trajectory(n: usize) -> Vec<Pose> {
    (0..n).map(|k| demo_pose(k, n)).collect()
}

/// Sample `k` of the `n`-sample built-in trajectory (see [`demo_trajectory`]), for
/// callers that stream it without holding it in memory.
pub fn demo_pose(k: usize, n: usize) -> Pose {
    let s = k as f64 / n.max(1) as f64; // one loop over the whole trajectory
    let a = TAU * s;
    let position_m = Vector3::new(
        0.30 + 0.14 * a.sin(),
        0.15 * (2.0 * a).sin(),
        0.10 * a.cos(),
    );
    let e = EulerAngles::from_degrees(
        60.0 * a.sin(),
        40.0 * (2.0 * a + 0.3).sin(),
        90.0 * (a + 1.0).sin(),
    );
    Pose::new(position_m, e.sensor_from_transmitter())
}

/// Noise-free or noisy signal matrices of poses.
pub fn simulate(gains: &GainMatrix, pose: &Pose, noise: Noise, rng: &mut impl Rng) -> Matrix3<f64> {
    noise.apply(&signal_matrix(gains, pose), rng)
}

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
    fn trajectory_stays_in_front() {
        for p in demo_trajectory(500) {
            assert!(p.position_m.x > 0.15 && p.position_m.norm() < 0.5);
        }
    }

    #[test]
    fn stats() {
        let mut s = ErrorStats::default();
        s.push(3.0);
        s.push(4.0);
        assert!((s.rms() - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(s.max(), 4.0);
    }
}
