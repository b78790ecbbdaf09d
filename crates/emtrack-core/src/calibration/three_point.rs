//! The paper's three-point calibration (eq. 18–20), signed, then polished by least
//! squares on all 27 numbers.
//!
//! Setup: the sensor, aligned with the lab axes (`P = I`), is placed at
//! `P0 = (0, b, 0)`, `P1 = (a, b, 0)`, `P2 = (−a, b, 0)` of the lab frame; the
//! transmitter centre is at the unknown `Δ = (Δx, Δy, Δz)`. So the sensor positions in
//! the transmitter frame are `p_k = P_k − Δ = (X_k − Δx, h, z)` with `X = (0, a, −a)`,
//! `h = b − Δy`, `z = −Δz`, and
//!
//! `S_k[r][t] = G[r][t] · (3 p_r p_t / r_k⁵ − δ_rt / r_k³)`, `r_k = |p_k|`
//!
//! (the paper's eq. 19 for `k = 0`, with signs kept: eq. 20 takes absolute values).
//!
//! Closed form:
//! 1. The gains cancel in ratios of one element between points. `S[y][z]` and `S[z][y]`
//!    are `∝ h z / r_k⁵`, so `α_k = S_0/S_k = (r_k/r_0)⁵` (least squares over the two).
//! 2. Eq. 18, `r1² = a² − 2aΔx + r0²`, `r2² = a² + 2aΔx + r0²`, with `ρ_k² = α_k^{2/5}`:
//!    `r0² = 2a²/(ρ1² + ρ2² − 2)`, `Δx = r0²(ρ2² − ρ1²)/(4a)`.
//! 3. `h² + z² = r0² − Δx²`; the diagonal elements split it: `S_k[y][y] r_k⁵ =
//!    3 G_yy h² − G_yy r_k²` is linear in `(G_yy, G_yy h²)` over the three points (and
//!    likewise `z²` from `S[z][z]`).
//! 4. The gains (eq. 20, signed, over the three points): `G[r][t] = Σ w²SF / Σ w²F²`.
//! 5. Levenberg–Marquardt on all 27 residuals (9 gains + 3 offset), each matrix weighted
//!    by `1/max|S_k|`.
//!
//! Signs the data cannot carry: flipping `z → −z` (or `h → −h`) together with the signs
//! of the four gains with exactly one `z` (`y`) index gives identical signals. `h` takes
//! the sign of `b` (the offset is smaller than the distance, as in the paper's
//! `b > Δy`); the sign of `Δz` is given ([`OffsetZSign`]) or chosen so that fewer gains are
//! negative (all positive for ordinary hardware), refused when that is a tie (one
//! reversed z coil: transmitter or receiver cannot be told apart).
//!
//! Determinacy: `S[x][z], S[z][x], S[y][z], S[z][y] ∝ z` vanish at all three points when
//! `Δz = 0`, and `S[x][y], S[y][x], S[y][z], S[z][y] ∝ h` when `Δy = b`: those gains are
//! undetermined, and their error grows as `1/Δz` (`1/h`) as the offset shrinks.
//! `Δx = 0` is *not* degenerate here (points 1 and 2 have `p_x = ±a`), although the
//! paper's eq. 20, which uses `P0` alone, divides by `Δx`. `a = 0` repeats the point.
//!
//! # Reference
//! The paper, eq. 18–20.

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::{FitError, FitResult, Observation, Param, PointsFit, Weighting};

/// The sign of `Δz`, which the signals cannot tell when gains may be negative.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OffsetZSign {
    /// The sign that makes fewer of the nine gains negative; refused on a tie.
    #[default]
    Auto,
    /// `Δz > 0`.
    Positive,
    /// `Δz < 0`.
    Negative,
}

/// The three-point geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThreePointSetup {
    /// `a`, metres: P1 and P2 are at `x = ±a`.
    pub a_m: f64,
    /// `b`, metres: the points are at `y = b`.
    pub b_m: f64,
    /// How the sign of `Δz` is chosen.
    pub z_sign: OffsetZSign,
}

impl ThreePointSetup {
    /// The geometry with the automatic sign rule.
    pub fn new(a_m: f64, b_m: f64) -> Self {
        Self {
            a_m,
            b_m,
            z_sign: OffsetZSign::Auto,
        }
    }

    /// `P0, P1, P2` in the lab frame.
    pub fn lab_points(&self) -> [Vector3<f64>; 3] {
        [
            Vector3::new(0.0, self.b_m, 0.0),
            Vector3::new(self.a_m, self.b_m, 0.0),
            Vector3::new(-self.a_m, self.b_m, 0.0),
        ]
    }
}

/// Above this relative gain error per unit relative noise the result is refused: a gain
/// would be off by 100 % at 0.01 % noise.
pub const MAX_NOISE_SENSITIVITY: f64 = 1e4;
/// Above this estimated relative standard error of a gain the result is refused.
pub const MAX_RELATIVE_STD_ERR: f64 = 0.5;
/// Signals below this fraction of a matrix's largest element count as vanished.
const VANISHED: f64 = 1e-9;

/// Why the three-point method was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ThreePointError {
    /// `a` or `b` is zero or not finite.
    #[error("{what}")]
    BadGeometry {
        /// What is wrong.
        what: &'static str,
    },
    /// A signal is NaN or infinite.
    #[error("point P{point}: signal S[{row}][{col}] is not finite")]
    NonFinite {
        /// Point 0, 1, 2.
        point: usize,
        /// Receiver axis.
        row: usize,
        /// Transmitter axis.
        col: usize,
    },
    /// A matrix is all zeros.
    #[error("point P{point}: the signal matrix is all zeros")]
    ZeroSignal {
        /// Point 0, 1, 2.
        point: usize,
    },
    /// A matrix's signals are so large or so small that the fit's squares and products
    /// overflow or underflow f64 (an overflowed input, or signals in absurd units).
    #[error(
        "point P{point}: signals of magnitude {scale:.1e} are outside the range the fit can compute with (1e-150 to 1e150): overflowed input or wrong units?"
    )]
    OutOfRange {
        /// Point 0, 1, 2.
        point: usize,
        /// Largest `|S|` element of the point.
        scale: f64,
    },
    /// Two matrices are the same: a point measured twice?
    #[error(
        "points P{first} and P{second} have the same signals: a repeated point? (P0, P1, P2 must be at x = 0, a, −a)"
    )]
    RepeatedPoints {
        /// First point.
        first: usize,
        /// Second point.
        second: usize,
    },
    /// `Δz` is zero (or too small to be measured).
    #[error(
        "transmitter offset Δz is zero or too small (Δz ≈ {dz_m:.2e} m): S[x][z], S[z][x], S[y][z], S[z][y] vanish and their gains are undetermined (noise sensitivity {sensitivity:.1e}); offset the transmitter out of the plane of the points"
    )]
    ZeroOffsetZ {
        /// Estimated `Δz` (0 when the signals vanish).
        dz_m: f64,
        /// Relative gain error per unit relative noise (infinite when the signals vanish).
        sensitivity: f64,
    },
    /// `Δy = b` (the points level with the transmitter centre in y).
    #[error(
        "b − Δy is zero or too small (b − Δy ≈ {h_m:.2e} m): S[x][y], S[y][x], S[y][z], S[z][y] vanish and their gains are undetermined (noise sensitivity {sensitivity:.1e}); the points must be in front of the transmitter (b ≠ Δy)"
    )]
    ZeroHeight {
        /// Estimated `b − Δy`.
        h_m: f64,
        /// Relative gain error per unit relative noise.
        sensitivity: f64,
    },
    /// The sign of `Δz` cannot be told from the data.
    #[error(
        "the sign of Δz cannot be told from these signals (a reversed z coil on the transmitter or on the receiver look alike): give the sign of Δz"
    )]
    ZSignAmbiguous,
    /// The signals do not fit the three-point geometry.
    #[error("the signals do not fit the three-point geometry: {what}")]
    Inconsistent {
        /// What does not fit.
        what: &'static str,
    },
    /// A gain is too poorly determined to be written.
    #[error(
        "{param} is not determined by these points (relative standard error {relative_std_err:.1e}, noise sensitivity {sensitivity:.1e})"
    )]
    Undetermined {
        /// The worst parameter.
        param: Param,
        /// Its estimated relative standard error.
        relative_std_err: f64,
        /// Relative gain error per unit relative noise.
        sensitivity: f64,
    },
    /// The least-squares polish failed.
    #[error("least-squares polish: {0}")]
    Fit(FitError),
}

/// What the three-point method found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThreePointResult {
    /// The polished fit (gains, offset, standard errors, residual).
    pub fit: FitResult,
    /// Gains of the closed form (steps 1–4), before polishing.
    pub closed_form_gains: Matrix3<f64>,
    /// Offset of the closed form, metres.
    pub closed_form_offset_m: Vector3<f64>,
}

/// The signals of the three points for gains `G` and offset `Δ` (noise-free).
///
/// # Reference
/// The paper, eq. 19.
pub fn three_point_signals(
    gains: &Matrix3<f64>,
    setup: &ThreePointSetup,
    offset_m: &Vector3<f64>,
) -> [Matrix3<f64>; 3] {
    setup.lab_points().map(|q| {
        let p = q - offset_m;
        let r2 = p.norm_squared();
        let r = libm::sqrt(r2);
        let d = p * p.transpose() * (3.0 / (r2 * r2 * r)) - Matrix3::identity() / (r2 * r);
        gains.component_mul(&d)
    })
}

/// The three measurements as observations at lab positions, `P = I`.
pub fn three_point_observations(
    s: &[Matrix3<f64>; 3],
    setup: &ThreePointSetup,
) -> [Observation; 3] {
    let q = setup.lab_points();
    core::array::from_fn(|k| Observation {
        position_m: q[k],
        sensor_from_transmitter: Rotation3::identity(),
        s: s[k],
    })
}

/// The signal magnitudes the three-point fit computes with: its squares and products of
/// signals stay well inside f64 (whose squares overflow above about 1e154).
const SIGNAL_RANGE: (f64, f64) = (1e-150, 1e150);

fn check_inputs(s: &[Matrix3<f64>; 3], setup: &ThreePointSetup) -> Result<(), ThreePointError> {
    if !(setup.a_m.is_finite() && setup.a_m != 0.0) {
        return Err(ThreePointError::BadGeometry {
            what: "a must be a finite non-zero distance (a = 0 puts P1 and P2 on P0)",
        });
    }
    if !(setup.b_m.is_finite() && setup.b_m != 0.0) {
        return Err(ThreePointError::BadGeometry {
            what: "b must be a finite non-zero distance (the points are at y = b, in front of the transmitter)",
        });
    }
    for (point, m) in s.iter().enumerate() {
        for row in 0..3 {
            for col in 0..3 {
                if !m[(row, col)].is_finite() {
                    return Err(ThreePointError::NonFinite { point, row, col });
                }
            }
        }
        let scale = m.amax();
        if scale == 0.0 {
            return Err(ThreePointError::ZeroSignal { point });
        }
        if !(SIGNAL_RANGE.0..=SIGNAL_RANGE.1).contains(&scale) {
            return Err(ThreePointError::OutOfRange { point, scale });
        }
    }
    for (first, second) in [(0, 1), (0, 2), (1, 2)] {
        // Compared in units of the larger matrix, so no norm overflows.
        let k = s[first].amax().max(s[second].amax());
        let d = (s[first] / k - s[second] / k).norm();
        if d <= 1e-12 * (s[first] / k).norm().max((s[second] / k).norm()) {
            return Err(ThreePointError::RepeatedPoints { first, second });
        }
    }
    let vanished = |pairs: [(usize, usize); 2]| {
        s.iter().all(|m| {
            let scale = m.amax();
            pairs
                .iter()
                .all(|&(r, t)| m[(r, t)].abs() <= VANISHED * scale)
        })
    };
    if vanished([(0, 2), (2, 0)]) {
        return Err(ThreePointError::ZeroOffsetZ {
            dz_m: 0.0,
            sensitivity: f64::INFINITY,
        });
    }
    if vanished([(0, 1), (1, 0)]) {
        return Err(ThreePointError::ZeroHeight {
            h_m: 0.0,
            sensitivity: f64::INFINITY,
        });
    }
    if vanished([(1, 2), (2, 1)]) {
        return Err(ThreePointError::Inconsistent {
            what: "S[y][z] and S[z][y] vanish while S[x][z] and S[x][y] do not",
        });
    }
    Ok(())
}

/// `(g, w)` of `y_k = 3w − g x_k` by least squares over the three points.
fn diagonal_split(y: [f64; 3], x: [f64; 3]) -> Option<f64> {
    // Unknowns (w, g): columns (3, −x_k).
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for k in 0..3 {
        a11 += 9.0;
        a12 += -3.0 * x[k];
        a22 += x[k] * x[k];
        b1 += 3.0 * y[k];
        b2 += -x[k] * y[k];
    }
    let det = a11 * a22 - a12 * a12;
    if !(det.abs() > 1e-300) {
        return None;
    }
    let w = (a22 * b1 - a12 * b2) / det;
    let g = (a11 * b2 - a12 * b1) / det;
    let v = w / g;
    v.is_finite().then_some(v)
}

fn fit_gains(s: &[Matrix3<f64>; 3], p: &[Vector3<f64>; 3]) -> Matrix3<f64> {
    let mut num = Matrix3::zeros();
    let mut den = Matrix3::zeros();
    for k in 0..3 {
        let w = 1.0 / s[k].amax();
        let r2 = p[k].norm_squared();
        let r = libm::sqrt(r2);
        let f = p[k] * p[k].transpose() * (3.0 / (r2 * r2 * r)) - Matrix3::identity() / (r2 * r);
        num += s[k].component_mul(&f) * (w * w);
        den += f.component_mul(&f) * (w * w);
    }
    num.component_div(&den)
}

/// Steps 1–4 of the method (module docs): the offset from ratios of signals between the
/// points, then the gains. Returns `(G, Δ)`.
///
/// # Reference
/// The paper, eq. 18–20.
pub fn three_point_closed_form(
    s: &[Matrix3<f64>; 3],
    setup: &ThreePointSetup,
) -> Result<(Matrix3<f64>, Vector3<f64>), ThreePointError> {
    check_inputs(s, setup)?;
    let a = setup.a_m;
    // Step 1: α_k = (r_k/r_0)⁵ from S[y][z], S[z][y].
    let mut rho2 = [1.0; 3];
    for k in 1..3 {
        let (mut num, mut den) = (0.0, 0.0);
        for (r, t) in [(1, 2), (2, 1)] {
            num += s[0][(r, t)] * s[k][(r, t)];
            den += s[k][(r, t)] * s[k][(r, t)];
        }
        let alpha = num / den;
        if !(alpha > 0.0 && alpha.is_finite()) {
            return Err(ThreePointError::Inconsistent {
                what: "S[y][z] changes sign between the points",
            });
        }
        rho2[k] = libm::pow(alpha, 0.4);
    }
    // Step 2: eq. 18.
    let den = rho2[1] + rho2[2] - 2.0;
    if !(den > 0.0) {
        return Err(ThreePointError::Inconsistent {
            what: "the distances from S[y][z] contradict eq. 18 (r1² + r2² > 2 r0²)",
        });
    }
    let r0_sq = 2.0 * a * a / den;
    let dx = r0_sq * (rho2[2] - rho2[1]) / (4.0 * a);
    let xs = [-dx, a - dx, -a - dx];
    let r_sq = [r0_sq, rho2[1] * r0_sq, rho2[2] * r0_sq];
    let q = r0_sq - dx * dx;
    if !(q > 0.0) {
        return Err(ThreePointError::Inconsistent {
            what: "the distances from S[y][z] leave no room for b − Δy and Δz",
        });
    }
    // Step 3: split h² + z² = q with the diagonal elements.
    let r5 = r_sq.map(|v| v * v * libm::sqrt(v));
    let h2_y = diagonal_split(core::array::from_fn(|k| s[k][(1, 1)] * r5[k]), r_sq);
    let z2_z = diagonal_split(core::array::from_fn(|k| s[k][(2, 2)] * r5[k]), r_sq);
    let h2 = match (h2_y, z2_z) {
        (Some(h2), Some(z2)) => (h2 + q - z2) / 2.0,
        (Some(h2), None) => h2,
        (None, Some(z2)) => q - z2,
        (None, None) => {
            return Err(ThreePointError::Inconsistent {
                what: "S[y][y] and S[z][z] do not follow the dipole model",
            });
        }
    };
    let h2 = h2.clamp(0.0, q);
    let h = libm::sqrt(h2).copysign(setup.b_m);
    let z_abs = libm::sqrt(q - h2);
    // Step 4: gains for p_z = −|z| (Δz > 0); the other sign flips four gains.
    let positions =
        |pz: f64| -> [Vector3<f64>; 3] { core::array::from_fn(|k| Vector3::new(xs[k], h, pz)) };
    let g_pos = fit_gains(s, &positions(-z_abs));
    let flip = Matrix3::from_fn(|r, t| if (r == 2) != (t == 2) { -1.0 } else { 1.0 });
    let g_neg = g_pos.component_mul(&flip);
    let negatives = |g: &Matrix3<f64>| g.iter().filter(|v| **v < 0.0).count();
    let positive = match setup.z_sign {
        OffsetZSign::Positive => true,
        OffsetZSign::Negative => false,
        OffsetZSign::Auto => match negatives(&g_pos).cmp(&negatives(&g_neg)) {
            core::cmp::Ordering::Less => true,
            core::cmp::Ordering::Greater => false,
            core::cmp::Ordering::Equal => return Err(ThreePointError::ZSignAmbiguous),
        },
    };
    let (g, dz) = if positive {
        (g_pos, z_abs)
    } else {
        (g_neg, -z_abs)
    };
    if !g.iter().all(|v| v.is_finite()) {
        return Err(ThreePointError::Inconsistent {
            what: "the gains of the closed form are not finite",
        });
    }
    Ok((g, Vector3::new(dx, setup.b_m - h, dz)))
}

/// The paper's three-point method: the closed form (eq. 18–20, signed), then a
/// least-squares polish of all 27 numbers over the 9 gains and the 3 offset
/// coordinates. Refuses degenerate setups (module docs) with a typed error instead of
/// returning meaningless gains.
///
/// # Reference
/// The paper, eq. 18–20.
pub fn three_point(
    s: &[Matrix3<f64>; 3],
    setup: &ThreePointSetup,
) -> Result<ThreePointResult, ThreePointError> {
    let (g0, d0) = three_point_closed_form(s, setup)?;
    let obs = three_point_observations(s, setup);
    let fit = PointsFit {
        fit_offset: true,
        weighting: Weighting::Relative,
        initial_offset_m: d0,
        initial_gains: Some(g0),
        ..PointsFit::default()
    }
    .fit(&obs)
    .map_err(|e| match e {
        FitError::Undetermined {
            param: Param::Offset { axis: 2 },
            ..
        } => ThreePointError::ZeroOffsetZ {
            dz_m: d0.z,
            sensitivity: f64::INFINITY,
        },
        FitError::Undetermined {
            param: Param::Offset { axis: 1 },
            ..
        } => ThreePointError::ZeroHeight {
            h_m: setup.b_m - d0.y,
            sensitivity: f64::INFINITY,
        },
        e => ThreePointError::Fit(e),
    })?;
    let (r, t) = fit.weakest_gain;
    let relative_std_err = fit.gain_std_err[(r, t)] / fit.gains[(r, t)].abs();
    if fit.noise_sensitivity > MAX_NOISE_SENSITIVITY || !(relative_std_err <= MAX_RELATIVE_STD_ERR)
    {
        let q = setup.lab_points()[0] - fit.offset_m;
        let (h, z) = (q.y, -q.z);
        let involves = |axis: usize| r == axis || t == axis;
        let sensitivity = fit.noise_sensitivity;
        let z_small = z.abs() <= h.abs();
        if involves(2) && r != t && (z_small || !involves(1)) {
            return Err(ThreePointError::ZeroOffsetZ {
                dz_m: fit.offset_m.z,
                sensitivity,
            });
        }
        if involves(1) && r != t {
            return Err(ThreePointError::ZeroHeight {
                h_m: h,
                sensitivity,
            });
        }
        return Err(ThreePointError::Undetermined {
            param: Param::Gain { row: r, col: t },
            relative_std_err,
            sensitivity,
        });
    }
    Ok(ThreePointResult {
        fit,
        closed_form_gains: g0,
        closed_form_offset_m: d0,
    })
}
