//! Fully unrolled 3×3 products: nalgebra's generic `Mul` is not inlined into the solver
//! and costs a call and a loop per product in the hot path.

use nalgebra::Matrix3;

/// `A·B`.
#[inline(always)]
pub(crate) fn mul(a: &Matrix3<f64>, b: &Matrix3<f64>) -> Matrix3<f64> {
    let a = a.as_slice(); // column-major
    let b = b.as_slice();
    let mut out = [0.0f64; 9];
    for j in 0..3 {
        let (b0, b1, b2) = (b[3 * j], b[3 * j + 1], b[3 * j + 2]);
        for i in 0..3 {
            out[3 * j + i] = a[i] * b0 + a[3 + i] * b1 + a[6 + i] * b2;
        }
    }
    Matrix3::from_column_slice(&out)
}

/// `AᵀA` (symmetric: six dot products).
#[inline(always)]
pub(crate) fn gram(a: &Matrix3<f64>) -> Matrix3<f64> {
    let a = a.as_slice();
    let dot = |i: usize, j: usize| {
        a[3 * i] * a[3 * j] + a[3 * i + 1] * a[3 * j + 1] + a[3 * i + 2] * a[3 * j + 2]
    };
    let (d00, d01, d02, d11, d12, d22) = (
        dot(0, 0),
        dot(0, 1),
        dot(0, 2),
        dot(1, 1),
        dot(1, 2),
        dot(2, 2),
    );
    Matrix3::new(d00, d01, d02, d01, d11, d12, d02, d12, d22)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn agree_with_nalgebra() {
        let a = Matrix3::new(1.0, 2.0, -3.0, 4.5, 5.0, 6.0, -7.0, 8.0, 9.25);
        let b = Matrix3::new(0.5, -1.0, 2.0, 3.0, 0.25, -6.0, 7.0, 1.5, 0.0);
        assert_eq!(mul(&a, &b), a * b);
        assert!((gram(&a) - a.transpose() * a).norm() < 1e-12);
    }
}
