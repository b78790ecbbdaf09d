//! The field of a circular loop far from it, by its multipole expansion: cheaper than the
//! elliptic integrals ([`crate::field::loop_field_cylindrical`]) and with its gradient
//! for the same few operations more.
//!
//! Outside the sphere `r = a` the loop's scalar potential (field `f = −∇Φ`, per unit
//! moment, so that the first term is the dipole) is the zonal series
//!
//! `Φ = Σ_{n≥0} q_n a^{2n} Z_{2n+1}`, `Z_l = P_l(u)/r^{l+1}`, `u = n̂·d/r`,
//! `q_n = C(−3/2, n)/(n + 1)` (1, −3/4, 5/8, …, from the on-axis field
//! `2/(a² + z²)^{3/2} = (2/z³) Σ C(−3/2, n)(a/z)^{2n}`), and with `∇Z_l =
//! r^{−(l+2)}[P'_l(u) n̂ − P'_{l+1}(u) d̂]` (by `P'_{l+1} = uP'_l + (l+1)P_l`), `x = a²/r²`:
//!
//! `f = r^{−3} Σ_n q_n xⁿ [P'_{l+1} d̂ − P'_l n̂]`, `l = 2n + 1`,
//!
//! `∂f/∂d = r^{−4} Σ_n q_n xⁿ [P'_{l+1} I + P''_{l+1}(d̂n̂ᵀ + n̂d̂ᵀ) − (uP''_{l+1} +
//! (l+3)P'_{l+1}) d̂d̂ᵀ − P''_l n̂n̂ᵀ]` (symmetric, traceless),
//!
//! with `P'`, `P''` from their three-term recurrences `(l−1)P'_l = (2l−1)uP'_{l−1} −
//! lP'_{l−2}`, `(l−2)P''_l = (2l−1)uP''_{l−1} − (l+1)P''_{l−2}`. No term is singular on
//! the axis (`d̂` is defined for `r > 0`).
//!
//! **Truncation bound.** `|P'_l| ≤ l(l+1)/2` and `|P''_l| ≤ (l−1)l(l+1)(l+2)/8` on
//! `[−1, 1]`, `|q_n| ≤ 1`, so term `n` of `r³f` and of `r⁴∂f/∂d` is at most
//! `b_n = |q_n|(2n+3)⁴xⁿ`, and `b_{k+1}/b_k ≤ ρ_n = x((2n+5)/(2n+3))⁴` for `k ≥ n`. The
//! sum stops after term `n` once `b_{n+1}/(1 − ρ_{n+1}) ≤` [`TAIL`]: the neglected tail
//! is below `1e-16/r³` in the field (`1/r³` is the smallest dipole field at distance
//! `r`) and `1e-16/r⁴` in its gradient. It is used from [`MIN_RADII`] radii on (15
//! terms there, 11 at 10 radii, 6 at 100).
//!
//! # Reference
//! Jackson, *Classical Electrodynamics*, 3rd ed., §5.5 (eq. 5.37 ff., the loop's
//! expansion) and §3.3 (zonal harmonics); Abramowitz & Stegun 8.5.3–8.5.4 (Legendre
//! recurrences).

use nalgebra::{Matrix3, Vector3};

/// The expansion is used where the field point is at least this many loop radii from
/// the loop's centre (`x = a²/r² ≤ 1/36`).
pub const MIN_RADII: f64 = 6.0;

/// Bound on the neglected tail, relative to `1/r³` (field) and `1/r⁴` (gradient).
pub const TAIL: f64 = 1e-16;

/// Most terms summed (the bound needs 15 at [`MIN_RADII`]).
const MAX_TERMS: usize = 24;

/// The loop's field per unit moment at offset `d` from its centre (radius `a`, unit
/// normal `n`) by the expansion, and its gradient `∂f/∂d` if `GRADIENT`. `None` closer
/// than [`MIN_RADII`]·a or for non-finite input.
///
/// # Reference
/// See the module documentation.
pub fn loop_multipole<const GRADIENT: bool>(
    a: f64,
    n: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let r2 = d.norm_squared();
    if !(a > 0.0 && r2.is_finite() && r2 >= MIN_RADII * MIN_RADII * a * a) {
        return None;
    }
    let r = libm::sqrt(r2);
    let inv_r = 1.0 / r;
    let dh = d * inv_r;
    let u = n.dot(&dh).clamp(-1.0, 1.0);
    let x = a * a / r2;
    // P'_{l−1}, P'_l and P''_{l−1}, P''_l, starting at l = 1: P'_0 = 0, P'_1 = 1,
    // P''_0 = P''_1 = 0.
    let (mut dp_prev, mut dp) = (0.0, 1.0);
    let (mut ddp_prev, mut ddp) = (0.0, 0.0);
    // Σ q_n xⁿ P'_{l+1}, Σ q_n xⁿ P'_l (the field), and for the gradient
    // Σ q_n xⁿ P''_{l+1}, Σ q_n xⁿ (uP''_{l+1} + (l+3)P'_{l+1}), Σ q_n xⁿ P''_l.
    let (mut s_dh, mut s_n) = (0.0, 0.0);
    let (mut g_cross, mut g_dd, mut g_nn) = (0.0, 0.0, 0.0);
    let mut c = 1.0; // q_n xⁿ
    let mut l = 1usize;
    for k in 0..MAX_TERMS {
        // Advance to P'_{l+1}, P''_{l+1}.
        let lf = (l + 1) as f64;
        let dp_next = ((2.0 * lf - 1.0) * u * dp - lf * dp_prev) / (lf - 1.0);
        let ddp_next = if l + 1 == 2 {
            3.0
        } else {
            ((2.0 * lf - 1.0) * u * ddp - (lf + 1.0) * ddp_prev) / (lf - 2.0)
        };
        s_dh += c * dp_next;
        s_n += c * dp;
        if GRADIENT {
            g_cross += c * ddp_next;
            g_dd += c * (u * ddp_next + (l as f64 + 3.0) * dp_next);
            g_nn += c * ddp;
        }
        // Tail bound from term k + 1 on: b_{k+1} = |q_{k+1}|x^{k+1}(2k+5)⁴.
        let kf = k as f64;
        let c_ratio = (2.0 * kf + 3.0) / (2.0 * (kf + 2.0)) * x;
        let b_next = libm::fabs(c) * c_ratio * pow4(2.0 * kf + 5.0);
        let rho = x * pow4((2.0 * kf + 7.0) / (2.0 * kf + 5.0));
        if rho < 1.0 && b_next <= TAIL * (1.0 - rho) {
            break;
        }
        // q_{k+1} = −q_k (2k+3)/(2(k+2)); then two Legendre steps to l + 2.
        c = -c * c_ratio;
        let lf2 = (l + 2) as f64;
        let dp_next2 = ((2.0 * lf2 - 1.0) * u * dp_next - lf2 * dp) / (lf2 - 1.0);
        let ddp_next2 = ((2.0 * lf2 - 1.0) * u * ddp_next - (lf2 + 1.0) * ddp) / (lf2 - 2.0);
        dp_prev = dp_next;
        dp = dp_next2;
        ddp_prev = ddp_next;
        ddp = ddp_next2;
        l += 2;
    }
    let inv_r3 = inv_r * inv_r * inv_r;
    let f = (dh * s_dh - n * s_n) * inv_r3;
    if !GRADIENT {
        return f.iter().all(|v| v.is_finite()).then_some((f, Matrix3::zeros()));
    }
    let cross = dh * n.transpose();
    let j = (Matrix3::identity() * s_dh + (cross + cross.transpose()) * g_cross
        - dh * dh.transpose() * g_dd
        - n * n.transpose() * g_nn)
        * (inv_r3 * inv_r);
    (f.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((f, j))
}

#[inline]
fn pow4(v: f64) -> f64 {
    let v2 = v * v;
    v2 * v2
}
