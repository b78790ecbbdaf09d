//! The nearest rotation to a 3×3 matrix (orthogonal polar factor).

use nalgebra::{Matrix3, Rotation3};

use super::small::{gram, mul};

/// Cofactor matrix, `cof(X) = det(X)·X⁻ᵀ`.
fn cofactor(x: &Matrix3<f64>) -> Matrix3<f64> {
    let c0 = x.column(1).cross(&x.column(2));
    let c1 = x.column(2).cross(&x.column(0));
    let c2 = x.column(0).cross(&x.column(1));
    Matrix3::from_columns(&[c0, c1, c2])
}

const MAX_ITERATIONS: usize = 16;

/// The rotation nearest to `m` in the Frobenius norm, i.e. the orthogonal factor `U Vᵀ`
/// of `m = U Σ Vᵀ`, or `None` if `m` is not finite or `det m ≤ 0` (no rotation is then
/// the polar factor; the caller decides what a reflection means).
///
/// It is the solution of the orthogonal Procrustes problem: the maximum-likelihood
/// rotation when `m` is a rotation plus isotropic Gaussian noise. It is computed by the
/// scaled Newton iteration `X ← (γX + X⁻ᵀ/γ)/2`, `γ = (‖X⁻¹‖/‖X‖)^½` (Higham 1986),
/// which converges quadratically for any non-singular `m` (ten steps for a badly skewed
/// one); when `m` is already within 10 % of orthogonal, the cheaper inverse-free
/// Newton–Schulz iteration is used instead (none to four steps for noisy data). SVD is
/// the fallback if an iteration does not settle.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    if !m.iter().all(|v| v.is_finite()) {
        return None;
    }
    let mut x = *m;
    // Close to orthogonal (the usual case), the inverse-free Newton–Schulz iteration
    // X ← X(3I − XᵀX)/2 converges quadratically to the same polar factor.
    let mut e = gram(&x) - Matrix3::identity();
    if e.norm_squared() < 0.01 && x.determinant() > 0.0 {
        for _ in 0..MAX_ITERATIONS {
            let err2 = e.norm_squared();
            x -= mul(&x, &e) * 0.5;
            // Quadratic convergence (E ← ¾E² + O(E³)): from ‖E‖ < 1e-8 this last step
            // leaves ~1e-16, rounding level.
            if err2 < 1e-16 {
                return Some(Rotation3::from_matrix_unchecked(x));
            }
            e = gram(&x) - Matrix3::identity();
        }
        x = *m;
    }
    for _ in 0..MAX_ITERATIONS {
        let cof = cofactor(&x);
        let det = x.column(0).dot(&cof.column(0));
        if !det.is_finite() || det <= 0.0 {
            return None;
        }
        // X⁻ᵀ = cof/det; ‖X⁻¹‖_F = ‖cof‖_F/det.
        let norm_x = x.norm();
        let gamma = crate::math::sqrt(cof.norm() / (det * norm_x));
        let next = (x * gamma + cof / (det * gamma)) * 0.5;
        let step = (next - x).norm();
        x = next;
        if step < 1e-13 {
            return Some(Rotation3::from_matrix_unchecked(x));
        }
    }
    svd_rotation(m)
}

fn svd_rotation(m: &Matrix3<f64>) -> Option<Rotation3<f64>> {
    let det = m.determinant();
    if det.is_nan() || det <= 0.0 {
        return None;
    }
    let svd = m.svd(true, true);
    let u = svd.u?;
    let v_t = svd.v_t?;
    let r = u * v_t;
    if r.iter().all(|v| v.is_finite()) && r.determinant() > 0.0 {
        Some(Rotation3::from_matrix_unchecked(r))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn agrees_with_svd() {
        let base = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.7).into_inner();
        let skew = Matrix3::new(1.1, 0.05, -0.02, 0.01, 0.93, 0.07, -0.04, 0.02, 1.2);
        let m = base * skew;
        let r = nearest_rotation(&m).unwrap();
        let svd = svd_rotation(&m).unwrap();
        assert!((r.matrix() - svd.matrix()).norm() < 1e-13);
        assert!((r.matrix().transpose() * r.matrix() - Matrix3::identity()).norm() < 1e-14);
    }

    #[test]
    fn keeps_a_rotation() {
        let r0 = Rotation3::from_euler_angles(0.3, -1.2, 2.9);
        let r = nearest_rotation(r0.matrix()).unwrap();
        assert!((r.matrix() - r0.matrix()).norm() < 1e-15);
    }

    #[test]
    fn refuses_reflections_and_singular() {
        let m = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert!(nearest_rotation(&m).is_none());
        assert!(nearest_rotation(&Matrix3::zeros()).is_none());
        let mut m = Matrix3::identity();
        m[(0, 0)] = f64::NAN;
        assert!(nearest_rotation(&m).is_none());
    }
}
