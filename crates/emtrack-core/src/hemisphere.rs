//! The hemisphere: which of the two positions `±p` that fit a signal matrix to report.

use nalgebra::{Unit, Vector3};

/// A unit vector `h`; the reported position satisfies `p·h ≥ 0` (docs/reference.md §1).
///
/// A dipole field cannot tell `p` from `−p` (`M = I − 3uuᵀ` is even in `u`), so every
/// tracker has to be told which half-space the sensor lives in. Orientation is not
/// ambiguous.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hemisphere {
    h: Unit<Vector3<f64>>,
}

impl Hemisphere {
    /// `+x`, the default.
    pub const PLUS_X: Self = Self::axis(0, 1.0);
    /// `−x`.
    pub const MINUS_X: Self = Self::axis(0, -1.0);
    /// `+y`.
    pub const PLUS_Y: Self = Self::axis(1, 1.0);
    /// `−y`.
    pub const MINUS_Y: Self = Self::axis(1, -1.0);
    /// `+z`.
    pub const PLUS_Z: Self = Self::axis(2, 1.0);
    /// `−z`.
    pub const MINUS_Z: Self = Self::axis(2, -1.0);

    const fn axis(i: usize, sign: f64) -> Self {
        let mut v = [0.0; 3];
        v[i] = sign;
        Self {
            h: Unit::new_unchecked(Vector3::new(v[0], v[1], v[2])),
        }
    }

    /// A hemisphere around any non-zero finite vector (normalized here).
    pub fn new(v: Vector3<f64>) -> Option<Self> {
        if !v.iter().all(|x| x.is_finite()) {
            return None;
        }
        Unit::try_new(v, f64::MIN_POSITIVE).map(|h| Self { h })
    }

    /// The unit vector `h`.
    pub fn direction(&self) -> &Vector3<f64> {
        self.h.as_ref()
    }

    /// `u` or `−u`, whichever has `·h ≥ 0` (`u` itself on the boundary).
    #[inline]
    pub fn choose(&self, u: Vector3<f64>) -> Vector3<f64> {
        // Term by term, left to right (as nalgebra's `dot`), so that the batch's lane
        // copy of this test (`batch_kernel::solve_poses`) decides every sign alike.
        let h = self.h.as_ref();
        if u.x * h.x + u.y * h.y + u.z * h.z < 0.0 {
            -u
        } else {
            u
        }
    }
}

impl Default for Hemisphere {
    fn default() -> Self {
        Self::PLUS_X
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choose_flips_into_the_half_space() {
        let h = Hemisphere::MINUS_Z;
        assert_eq!(
            h.choose(Vector3::new(0.1, 0.0, 0.5)),
            Vector3::new(-0.1, 0.0, -0.5)
        );
        assert_eq!(
            h.choose(Vector3::new(0.1, 0.0, -0.5)),
            Vector3::new(0.1, 0.0, -0.5)
        );
        assert!(Hemisphere::new(Vector3::zeros()).is_none());
        assert!(Hemisphere::new(Vector3::new(f64::NAN, 1.0, 0.0)).is_none());
        let h = Hemisphere::new(Vector3::new(0.0, 3.0, 4.0)).unwrap();
        assert!((h.direction().norm() - 1.0).abs() < 1e-15);
    }
}
