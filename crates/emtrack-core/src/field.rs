//! Magnetic fields of single coils, normalized per unit dipole moment.
//!
//! Every function here returns `B / (μ0 m / 4π)` where `m` is the coil's dipole moment
//! (current × area × turns): the point-dipole field is then
//! `(3 d̂(d̂·n) − n)/|d|³` exactly, and finite coils approach it far away. The units are
//! m⁻³; the gain matrix carries everything else (the paper, eq. 1–2).

use core::f64::consts::PI;

use nalgebra::Vector3;

use crate::elliptic::{ellip_cos2_with_d, ellip_d};

/// Field of a point dipole of unit moment along unit vector `n`, at offset `d` from it:
/// `(3d(n·d) − n|d|²)/|d|⁵`. `None` at `d = 0`.
///
/// # Reference
/// Jackson, *Classical Electrodynamics*, 3rd ed., eq. 5.56; the paper, eq. 3.
#[inline]
pub fn dipole_field(n: &Vector3<f64>, d: &Vector3<f64>) -> Option<Vector3<f64>> {
    let r2 = d.norm_squared();
    if !r2.is_finite() || r2 <= 0.0 {
        return None;
    }
    let inv_r5 = 1.0 / (r2 * r2 * crate::math::sqrt(r2));
    Some((d * (3.0 * n.dot(d)) - n * r2) * inv_r5)
}

/// Axial and radial field `(f_z, f_ρ)` of a circular current loop of radius `a` (metres)
/// in the plane `z = 0`, centred on the axis, per unit moment (`μ0 I π a²/4π`), at
/// cylindrical coordinates `(ρ ≥ 0, z)`.
///
/// With `α² = a² + r² − 2aρ`, `β² = a² + r² + 2aρ`, `m = k² = 4aρ/β²` (so `1 − m =
/// α²/β²`), the field of Simpson et al. (NASA 2001),
/// `B_z = C/(2α²β)·[(a² − r²)E + α²K]`, `B_ρ = Cz/(2α²βρ)·[(a² + r²)E − α²K]`,
/// `C = μ0 I/π`, is rewritten with `D = (K − E)/m` and `F₂ = K − 2D` (see
/// [`crate::elliptic`]) so that no term cancels on or near the axis or far away:
///
/// `f_z = 4/(π a α² β)·[2a D (a² + z² − ρ²)/β² + (a − ρ) F₂]`,
/// `f_ρ = 4z/(π a α² β)·[F₂ + m D]`.
///
/// On the axis (`ρ = 0`) this is exactly `2/(a² + z²)^{3/2}`, i.e.
/// `B_z = μ0 I a²/(2(a² + z²)^{3/2})`; far away it is the dipole field. `None` on the
/// wire itself (`α = 0`) or for non-finite input.
///
/// # Reference
/// J. Simpson, J. Lane, C. Immer, R. Youngquist, "Simple analytic expressions for the
/// magnetic field of a circular current loop", NASA/TM-2013-217919 (2001); Jackson,
/// *Classical Electrodynamics*, 3rd ed., §5.5.
pub fn loop_field_cylindrical(a: f64, rho: f64, z: f64) -> Option<(f64, f64)> {
    if !(a > 0.0 && a.is_finite() && rho >= 0.0 && rho.is_finite() && z.is_finite()) {
        return None;
    }
    let r2 = rho * rho + z * z;
    let two_a_rho = 2.0 * a * rho;
    let alpha2 = (a - rho) * (a - rho) + z * z; // = a² + r² − 2aρ, without cancellation
    let beta2 = a * a + r2 + two_a_rho;
    if alpha2.is_nan() || alpha2 <= 0.0 || !beta2.is_finite() {
        return None;
    }
    let m = 2.0 * two_a_rho / beta2;
    let d = ellip_d(m)?;
    let f2 = ellip_cos2_with_d(m, d)?;
    let beta = crate::math::sqrt(beta2);
    let pre = 4.0 / (PI * a * alpha2 * beta);
    let fz = pre * (2.0 * a * d * ((a * a + z * z) - rho * rho) / beta2 + (a - rho) * f2);
    let frho = pre * z * (f2 + m * d);
    let (fz, frho) = (fz, frho);
    (fz.is_finite() && frho.is_finite()).then_some((fz, frho))
}

/// Field of a circular loop of radius `a`, unit normal `n` (right-handed with the
/// current), per unit moment, at offset `d` from its centre.
///
/// # Reference
/// See [`loop_field_cylindrical`].
pub fn circular_loop_field(a: f64, n: &Vector3<f64>, d: &Vector3<f64>) -> Option<Vector3<f64>> {
    let z = n.dot(d);
    let radial = d - n * z;
    let rho = radial.norm();
    let (fz, frho) = loop_field_cylindrical(a, rho, z)?;
    let mut b = n * fz;
    if rho > 0.0 {
        b += radial * (frho / rho);
    }
    Some(b)
}

/// Field of one straight segment from `p1` to `p2` carrying unit current, in units of
/// `μ0 I/4π`, at a point whose offsets from the ends are `r1 = x − p1`, `r2 = x − p2`:
/// `(r1 × r2)(|r1| + |r2|) / (|r1||r2|(|r1||r2| + r1·r2))`.
///
/// # Reference
/// J. D. Hanson, S. P. Hirshman, "Compact expressions for the Biot–Savart fields of a
/// filamentary segment", Phys. Plasmas 9 (2002) 4410, eq. 8.
fn segment_field(r1: &Vector3<f64>, r2: &Vector3<f64>) -> Option<Vector3<f64>> {
    let (l1, l2) = (r1.norm(), r2.norm());
    let den = l1 * l2 * (l1 * l2 + r1.dot(r2));
    if den.is_nan() || den <= 0.0 {
        return None;
    }
    Some(r1.cross(r2) * ((l1 + l2) / den))
}

/// Field of a rectangular loop (`width` along unit `u`, `height` along `v = n × u`,
/// normal `n`, current right-handed about `n`) per unit moment, at offset `d` from its
/// centre: the sum of its four segments (Biot–Savart), divided by the area.
///
/// # Reference
/// Hanson & Hirshman 2002 (segments); Jackson §5.6 (the dipole limit).
pub fn rectangular_loop_field(
    width: f64,
    height: f64,
    n: &Vector3<f64>,
    u: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    if !(width > 0.0 && height > 0.0 && width.is_finite() && height.is_finite()) {
        return None;
    }
    let v = n.cross(u);
    let (hw, hh) = (0.5 * width, 0.5 * height);
    // Corners counter-clockwise seen from +n: current circulates right-handed about n.
    let corners = [
        u * hw + v * hh,
        -u * hw + v * hh,
        -u * hw - v * hh,
        u * hw - v * hh,
    ];
    let mut b = Vector3::zeros();
    for i in 0..4 {
        let p1 = corners[i];
        let p2 = corners[(i + 1) % 4];
        b += segment_field(&(d - p1), &(d - p2))?;
    }
    Some(b / (width * height))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_on_axis_is_the_closed_form() {
        let a = 0.01;
        for z in [
            -1e3, -1.0, -0.03, -1e-3, 0.0, 1e-9, 1e-3, 0.005, 0.02, 10.0, 1e4,
        ] {
            let (fz, fr) = loop_field_cylindrical(a, 0.0, z).unwrap();
            let exact = 2.0 / libm::pow(a * a + z * z, 1.5);
            assert!(((fz - exact) / exact).abs() < 1e-14, "z = {z}");
            assert_eq!(fr, 0.0);
        }
    }

    #[test]
    fn rectangle_far_field_is_the_dipole() {
        let n = Vector3::new(0.0, 0.0, 1.0);
        let u = Vector3::new(1.0, 0.0, 0.0);
        let d = Vector3::new(0.3, -0.5, 0.8) * 100.0;
        let b = rectangular_loop_field(0.02, 0.01, &n, &u, &d).unwrap();
        let dip = dipole_field(&n, &d).unwrap();
        assert!((b - dip).norm() < 1e-6 * dip.norm(), "{b} vs {dip}");
    }
}
