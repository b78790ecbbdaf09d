//! Angle helpers: wrapping and degree conversion.

use core::f64::consts::PI;

/// Wraps an angle into `(−π, π]`, the range docs/reference.md §1 fixes for `α`, `ψ` and `φ`.
pub fn wrap_pi(angle_rad: f64) -> f64 {
    if angle_rad > -PI && angle_rad <= PI {
        return angle_rad;
    }
    let two_pi = 2.0 * PI;
    let mut a = angle_rad - two_pi * libm::floor((angle_rad + PI) / two_pi);
    // floor puts the result in [−π, π); move the closed end to +π.
    if a <= -PI {
        a += two_pi;
    }
    a
}

/// `atan2` with the result in `(−π, π]`: `atan2(−0, x<0)` gives `−π`, which is mapped to `π`.
pub fn atan2_wrapped(y: f64, x: f64) -> f64 {
    let a = libm::atan2(y, x);
    if a <= -PI { a + 2.0 * PI } else { a }
}

/// Degrees to radians.
pub fn deg(degrees: f64) -> f64 {
    degrees * (PI / 180.0)
}

/// Radians to degrees.
pub fn to_deg(radians: f64) -> f64 {
    radians * (180.0 / PI)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_pi_range() {
        assert_eq!(wrap_pi(PI), PI);
        assert_eq!(wrap_pi(-PI), PI);
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_pi(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
        assert_eq!(atan2_wrapped(-0.0, -1.0), PI);
    }
}
