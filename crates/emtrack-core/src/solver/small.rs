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
/// nalgebra's generic factorization costs several times more at this size. Each
/// column is its own monomorphized step (`column::<J>`), so every loop has a constant
/// trip count and unrolls into registers (the loop form kept `L` in memory, a store
/// and reload on the critical path of every element); the reciprocals of the diagonal
/// are kept, so that the triangular solves multiply instead of divide.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cholesky6 {
    l: [[f64; 6]; 6],
    inv_diag: [f64; 6],
}

/// Column `J` of the factor: `L_JJ = √(A_JJ − Σ_k L_Jk²)`,
/// `L_iJ = (A_iJ − Σ_k L_ik L_Jk)/L_JJ`; `false` unless the pivot is positive.
#[inline(always)]
#[allow(clippy::needless_range_loop)]
fn column<const J: usize>(
    a: &nalgebra::Matrix6<f64>,
    diagonal_scale: f64,
    l: &mut [[f64; 6]; 6],
    inv_diag: &mut [f64; 6],
) -> bool {
    let mut d = a[(J, J)] * diagonal_scale;
    for k in 0..J {
        d -= l[J][k] * l[J][k];
    }
    if d.is_nan() || d <= 0.0 {
        return false;
    }
    let ljj = crate::math::sqrt(d);
    l[J][J] = ljj;
    let inv = 1.0 / ljj;
    inv_diag[J] = inv;
    for i in J + 1..6 {
        let mut v = a[(i, J)];
        for k in 0..J {
            v -= l[i][k] * l[J][k];
        }
        l[i][J] = v * inv;
    }
    true
}

// Index loops mirror the textbook recurrences; iterator forms would obscure them.
#[allow(clippy::needless_range_loop)]
impl Cholesky6 {
    /// `None` unless `a` is (numerically) positive definite.
    ///
    /// # Reference
    /// Golub & Van Loan, *Matrix Computations* (4th ed.), Algorithm 4.2.1.
    #[inline]
    pub(crate) fn new(a: &nalgebra::Matrix6<f64>) -> Option<Self> {
        Self::new_scaled_diagonal(a, 1.0)
    }

    /// The factor of `a` with its diagonal multiplied by `diagonal_scale` (the
    /// Levenberg–Marquardt damping `A_ii·(1 + μ)`), without a copy of `a`: the same
    /// bits as [`Self::new`] of the scaled copy (`x·1 = x` for `μ = 0`).
    #[inline(always)]
    pub(crate) fn new_scaled_diagonal(
        a: &nalgebra::Matrix6<f64>,
        diagonal_scale: f64,
    ) -> Option<Self> {
        let mut l = [[0.0f64; 6]; 6];
        let mut inv_diag = [0.0f64; 6];
        let c = diagonal_scale;
        let ok = column::<0>(a, c, &mut l, &mut inv_diag)
            && column::<1>(a, c, &mut l, &mut inv_diag)
            && column::<2>(a, c, &mut l, &mut inv_diag)
            && column::<3>(a, c, &mut l, &mut inv_diag)
            && column::<4>(a, c, &mut l, &mut inv_diag)
            && column::<5>(a, c, &mut l, &mut inv_diag);
        ok.then_some(Self { l, inv_diag })
    }

    /// `x` with `A x = b` (`L y = b`, then `Lᵀ x = y`).
    #[inline(always)]
    pub(crate) fn solve(&self, b: &nalgebra::Vector6<f64>) -> nalgebra::Vector6<f64> {
        let (l, inv) = (&self.l, &self.inv_diag);
        let mut y = [0.0f64; 6];
        for i in 0..6 {
            let mut v = b[i];
            for k in 0..i {
                v -= l[i][k] * y[k];
            }
            y[i] = v * inv[i];
        }
        let mut x = [0.0f64; 6];
        for i in (0..6).rev() {
            let mut v = y[i];
            for k in i + 1..6 {
                v -= l[k][i] * x[k];
            }
            x[i] = v * inv[i];
        }
        nalgebra::Vector6::from_column_slice(&x)
    }

    /// `M = L⁻¹` (lower triangular).
    #[inline(always)]
    fn inverse_factor(&self) -> [[f64; 6]; 6] {
        let (l, inv) = (&self.l, &self.inv_diag);
        let mut m = [[0.0f64; 6]; 6];
        for j in 0..6 {
            m[j][j] = inv[j];
            for i in j + 1..6 {
                let mut v = 0.0;
                for k in j..i {
                    v -= l[i][k] * m[k][j];
                }
                m[i][j] = v * inv[i];
            }
        }
        m
    }

    /// `A⁻¹ = L⁻ᵀL⁻¹`.
    #[inline(always)]
    pub(crate) fn inverse(&self) -> nalgebra::Matrix6<f64> {
        let m = self.inverse_factor();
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

    /// The diagonal of [`Self::inverse`], bit for bit (the same sums in the same
    /// order), without the off-diagonal elements: what the standard deviations need.
    #[inline(always)]
    pub(crate) fn inverse_diagonal(&self) -> [f64; 6] {
        let m = self.inverse_factor();
        core::array::from_fn(|i| {
            let mut v = 0.0;
            for k in i..6 {
                v += m[k][i] * m[k][i];
            }
            v
        })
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
        let diagonal = ours.inverse_diagonal();
        for i in 0..6 {
            assert_eq!(diagonal[i].to_bits(), inv[(i, i)].to_bits(), "{i}");
        }
        let na = a.cholesky().unwrap().l();
        for i in 0..6 {
            for j in 0..=i {
                assert!(
                    (ours.l[i][j] - na[(i, j)]).abs() < 1e-12 * na[(j, j)],
                    "{i} {j}"
                );
            }
        }
        assert!(Cholesky6::new(&(-a)).is_none());
    }
}
