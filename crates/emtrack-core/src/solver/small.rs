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

/// Cholesky factor `L` (lower, `A = LLᵀ`) of a symmetric positive-definite 6×6 matrix:
/// nalgebra's generic factorization costs several times more at this size.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cholesky6 {
    l: [[f64; 6]; 6],
}

// Index loops mirror the textbook recurrences; iterator forms would obscure them.
#[allow(clippy::needless_range_loop)]
impl Cholesky6 {
    /// `None` unless `a` is (numerically) positive definite.
    #[inline]
    pub(crate) fn new(a: &nalgebra::Matrix6<f64>) -> Option<Self> {
        let mut l = [[0.0f64; 6]; 6];
        for j in 0..6 {
            let mut d = a[(j, j)];
            for k in 0..j {
                d -= l[j][k] * l[j][k];
            }
            if d.is_nan() || d <= 0.0 {
                return None;
            }
            let ljj = crate::math::sqrt(d);
            l[j][j] = ljj;
            let inv = 1.0 / ljj;
            for i in j + 1..6 {
                let mut v = a[(i, j)];
                for k in 0..j {
                    v -= l[i][k] * l[j][k];
                }
                l[i][j] = v * inv;
            }
        }
        Some(Self { l })
    }

    /// `x` with `A x = b`.
    #[inline]
    pub(crate) fn solve(&self, b: &nalgebra::Vector6<f64>) -> nalgebra::Vector6<f64> {
        let l = &self.l;
        let mut y = [0.0f64; 6];
        for i in 0..6 {
            let mut v = b[i];
            for k in 0..i {
                v -= l[i][k] * y[k];
            }
            y[i] = v / l[i][i];
        }
        let mut x = [0.0f64; 6];
        for i in (0..6).rev() {
            let mut v = y[i];
            for k in i + 1..6 {
                v -= l[k][i] * x[k];
            }
            x[i] = v / l[i][i];
        }
        nalgebra::Vector6::from_column_slice(&x)
    }

    /// `A⁻¹ = L⁻ᵀL⁻¹`.
    #[inline]
    pub(crate) fn inverse(&self) -> nalgebra::Matrix6<f64> {
        let l = &self.l;
        // M = L⁻¹, lower triangular.
        let mut m = [[0.0f64; 6]; 6];
        for j in 0..6 {
            m[j][j] = 1.0 / l[j][j];
            for i in j + 1..6 {
                let mut v = 0.0;
                for k in j..i {
                    v -= l[i][k] * m[k][j];
                }
                m[i][j] = v / l[i][i];
            }
        }
        let mut out = nalgebra::Matrix6::zeros();
        for i in 0..6 {
            for j in 0..=i {
                let mut v = 0.0;
                for k in i..6 {
                    v += m[k][i] * m[k][j];
                }
                out[(i, j)] = v;
                out[(j, i)] = v;
            }
        }
        out
    }
}

#[cfg(test)]
mod cholesky_tests {
    use super::*;
    use nalgebra::{Matrix6, Vector6};

    #[test]
    fn agrees_with_nalgebra() {
        let b = Matrix6::from_fn(|i, j| {
            ((i * 7 + j * 3) % 5) as f64 - 2.0 + if i == j { 0.5 } else { 0.0 }
        });
        let a = b.transpose() * b + Matrix6::identity() * 0.1;
        let ours = Cholesky6::new(&a).unwrap();
        let rhs = Vector6::new(1.0, -2.0, 0.5, 3.0, 0.0, 1.5);
        let x = ours.solve(&rhs);
        assert!((a * x - rhs).norm() < 1e-9);
        let inv = ours.inverse();
        assert!((inv * a - Matrix6::identity()).norm() < 1e-9);
        assert!(Cholesky6::new(&(-a)).is_none());
    }
}
