//! The anisotropic gain matrix `G[r][t] = K_r C_t` (the paper, eq. 1–2 and 6).

use nalgebra::{Matrix3, Vector3};

use crate::GainError;

/// Per coil-pair gains, `G[r][t]`: rows receiver x, y, z; columns transmitter x, y, z
/// (docs/reference.md §1). Every element is finite and non-zero.
///
/// The paper's model is rank one, `G = K Cᵀ` ([`GainMatrix::from_factors`]), but any full
/// 3×3 matrix is allowed: a real instrument's cross-coupling gains need not factor.
///
/// # Reference
/// The paper, eq. 1, 2 and 6; Table 1 and Table 3 for the named sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GainMatrix {
    g: Matrix3<f64>,
    // 1/G, element-wise: the solver's `S ⊘ G` becomes nine multiplications.
    g_recip: Matrix3<f64>,
}

/// The paper's Table 1 (numerical simulations), rows receiver, columns transmitter.
pub const PAPER_SIMULATION_ROWS: [[f64; 3]; 3] = [
    [299.76, 356.78, 400.54],
    [308.91, 367.66, 412.76],
    [316.12, 376.25, 422.40],
];
/// The paper's Table 1 isotropic parameter (printed as the mean).
pub const PAPER_SIMULATION_ISOTROPIC: f64 = 362.36;
/// The paper's Table 3 (experiment), rows receiver, columns transmitter.
pub const PAPER_EXPERIMENT_ROWS: [[f64; 3]; 3] = [
    [293.0, 299.0, 308.0],
    [313.0, 319.0, 329.0],
    [333.0, 340.0, 351.0],
];
/// The paper's Table 3 isotropic parameter.
pub const PAPER_EXPERIMENT_ISOTROPIC: f64 = 321.0;

/// Names accepted by [`GainMatrix::named`] (docs/reference.md §2).
pub const NAMED_SETS: [&str; 4] = [
    "paper",
    "paper-isotropic",
    "paper-experiment",
    "paper-experiment-isotropic",
];

impl GainMatrix {
    /// A gain matrix from `G[r][t]`; refuses non-finite and zero elements.
    pub fn new(g: Matrix3<f64>) -> Result<Self, GainError> {
        for row in 0..3 {
            for col in 0..3 {
                let v = g[(row, col)];
                if !v.is_finite() {
                    return Err(GainError::NonFinite { row, col });
                }
                if v == 0.0 {
                    return Err(GainError::Zero { row, col });
                }
            }
        }
        Ok(Self::trusted(g))
    }

    fn trusted(g: Matrix3<f64>) -> Self {
        Self {
            g,
            g_recip: g.map(|v| 1.0 / v),
        }
    }

    /// A gain matrix from rows (receiver axes) of columns (transmitter axes).
    pub fn from_rows(rows: [[f64; 3]; 3]) -> Result<Self, GainError> {
        Self::new(Matrix3::from_fn(|r, t| rows[r][t]))
    }

    /// The same gain `g` on every pair: the "isotropic" model of the paper.
    pub fn isotropic(g: f64) -> Result<Self, GainError> {
        Self::new(Matrix3::repeat(g))
    }

    /// `G = K Cᵀ`, i.e. `G[r][t] = K_r C_t`, from the transmitter factors `C_t` (eq. 1)
    /// and the receiver factors `K_r` (eq. 2).
    ///
    /// # Reference
    /// The paper, eq. 1, 2 and 6.
    pub fn from_factors(
        transmitter_c: &Vector3<f64>,
        receiver_k: &Vector3<f64>,
    ) -> Result<Self, GainError> {
        Self::new(receiver_k * transmitter_c.transpose())
    }

    /// A named set of docs/reference.md §2: `paper` (Table 1), `paper-isotropic` (362.36),
    /// `paper-experiment` (Table 3), `paper-experiment-isotropic` (321).
    pub fn named(name: &str) -> Option<Self> {
        let m = match name {
            "paper" => Self::paper_simulation(),
            "paper-isotropic" => Self::paper_simulation_isotropic(),
            "paper-experiment" => Self::paper_experiment(),
            "paper-experiment-isotropic" => Self::paper_experiment_isotropic(),
            _ => return None,
        };
        Some(m)
    }

    /// The paper's Table 1.
    pub fn paper_simulation() -> Self {
        Self::trusted(Matrix3::from_fn(|r, t| PAPER_SIMULATION_ROWS[r][t]))
    }

    /// The paper's Table 1 isotropic parameter, 362.36 on every pair.
    pub fn paper_simulation_isotropic() -> Self {
        Self::trusted(Matrix3::repeat(PAPER_SIMULATION_ISOTROPIC))
    }

    /// The paper's Table 3.
    pub fn paper_experiment() -> Self {
        Self::trusted(Matrix3::from_fn(|r, t| PAPER_EXPERIMENT_ROWS[r][t]))
    }

    /// The paper's Table 3 isotropic parameter, 321 on every pair.
    pub fn paper_experiment_isotropic() -> Self {
        Self::trusted(Matrix3::repeat(PAPER_EXPERIMENT_ISOTROPIC))
    }

    /// The matrix `G[r][t]`.
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.g
    }

    /// `1/G[r][t]`, element-wise.
    pub fn reciprocal(&self) -> &Matrix3<f64> {
        &self.g_recip
    }

    /// `G[r][t]` as rows.
    pub fn rows(&self) -> [[f64; 3]; 3] {
        let g = &self.g;
        [
            [g[(0, 0)], g[(0, 1)], g[(0, 2)]],
            [g[(1, 0)], g[(1, 1)], g[(1, 2)]],
            [g[(2, 0)], g[(2, 1)], g[(2, 2)]],
        ]
    }

    /// Arithmetic mean of the nine gains (how the paper forms its isotropic parameter).
    pub fn mean(&self) -> f64 {
        self.g.sum() / 9.0
    }

    /// The isotropic model of these gains: their mean on every pair.
    pub fn isotropic_mean(&self) -> Result<Self, GainError> {
        Self::isotropic(self.mean())
    }

    /// Whether all nine gains are equal.
    pub fn is_isotropic(&self) -> bool {
        let g0 = self.g[(0, 0)];
        self.g.iter().all(|&v| v == g0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_sets_match_the_paper_tables() {
        // The paper, Table 1: row "C_xK_x C_yK_x C_zK_x" is receiver x.
        let g = GainMatrix::named("paper").unwrap();
        assert_eq!(g.matrix()[(0, 1)], 356.78);
        assert_eq!(g.matrix()[(2, 0)], 316.12);
        // Table 1's printed isotropic value is 362.36; the mean of the nine is 362.353.
        assert!((g.mean() - 362.3533).abs() < 1e-3);
        assert!(GainMatrix::named("paper-isotropic").unwrap().is_isotropic());
        // The paper, Table 3.
        let e = GainMatrix::named("paper-experiment").unwrap();
        assert_eq!(e.matrix()[(1, 2)], 329.0);
        assert_eq!(
            GainMatrix::named("paper-experiment-isotropic")
                .unwrap()
                .matrix()[(2, 2)],
            321.0
        );
        assert!(GainMatrix::named("nope").is_none());
        for name in NAMED_SETS {
            assert!(GainMatrix::named(name).is_some());
        }
    }

    #[test]
    fn refuses_zero_and_nan() {
        let mut m = Matrix3::repeat(1.0);
        m[(1, 2)] = 0.0;
        assert_eq!(GainMatrix::new(m), Err(GainError::Zero { row: 1, col: 2 }));
        m[(1, 2)] = f64::NAN;
        assert_eq!(
            GainMatrix::new(m),
            Err(GainError::NonFinite { row: 1, col: 2 })
        );
    }

    #[test]
    fn factors_give_receiver_rows_transmitter_columns() {
        let c = Vector3::new(1.0, 2.0, 3.0);
        let k = Vector3::new(10.0, 20.0, 30.0);
        let g = GainMatrix::from_factors(&c, &k).unwrap();
        // G[r][t] = K_r C_t.
        assert_eq!(g.matrix()[(0, 2)], 30.0);
        assert_eq!(g.matrix()[(2, 0)], 30.0);
        assert_eq!(g.matrix()[(1, 2)], 60.0);
    }
}
