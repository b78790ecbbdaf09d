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
    let [out] = loop_multipole_lanes::<GRADIENT, 1>([a], [n], [*d]);
    out
}

/// [`loop_multipole`] of `L` loops at once (e.g. a transmitter's three coils at one
/// receiver point): the lanes' recurrences are independent, so the processor overlaps
/// them; each lane's arithmetic is exactly [`loop_multipole`]'s (same operations, same
/// order, its own number of terms), so the results are bit for bit the same.
pub fn loop_multipole_lanes<const GRADIENT: bool, const L: usize>(
    a: [f64; L],
    n: [&Vector3<f64>; L],
    d: [Vector3<f64>; L],
) -> [Option<(Vector3<f64>, Matrix3<f64>)>; L] {
    let mut active = [false; L];
    let mut u = [0.0; L];
    let mut x = [0.0; L];
    let mut inv_r = [0.0; L];
    let mut dh = [Vector3::zeros(); L];
    for i in 0..L {
        let r2 = d[i].norm_squared();
        if a[i] > 0.0 && r2.is_finite() && r2 >= MIN_RADII * MIN_RADII * a[i] * a[i] {
            active[i] = true;
            let r = libm::sqrt(r2);
            inv_r[i] = 1.0 / r;
            dh[i] = d[i] * inv_r[i];
            u[i] = n[i].dot(&dh[i]).clamp(-1.0, 1.0);
            x[i] = a[i] * a[i] / r2;
        }
    }
    let valid = active;
    // P'_{l−1}, P'_l and P''_{l−1}, P''_l, starting at l = 1: P'_0 = 0, P'_1 = 1,
    // P''_0 = P''_1 = 0.
    let (mut dp_prev, mut dp) = ([0.0; L], [1.0; L]);
    let (mut ddp_prev, mut ddp) = ([0.0; L], [0.0; L]);
    // Σ q_n xⁿ P'_{l+1}, Σ q_n xⁿ P'_l (the field), and for the gradient
    // Σ q_n xⁿ P''_{l+1}, Σ q_n xⁿ (uP''_{l+1} + (l+3)P'_{l+1}), Σ q_n xⁿ P''_l.
    let (mut s_dh, mut s_n) = ([0.0; L], [0.0; L]);
    let (mut g_cross, mut g_dd, mut g_nn) = ([0.0; L], [0.0; L], [0.0; L]);
    let mut c = [1.0; L]; // q_n xⁿ
    for (k, t) in TERMS.iter().enumerate() {
        if !active.iter().any(|&v| v) {
            break;
        }
        for i in 0..L {
            if !active[i] {
                continue;
            }
            // l = 2k + 1: advance to P'_{l+1}, P''_{l+1} (P''_2 = 3).
            let dp1 = (t.a1 * u[i] * dp[i] - t.b1 * dp_prev[i]) * t.inv1;
            s_dh[i] += c[i] * dp1;
            s_n[i] += c[i] * dp[i];
            let ddp1 = if GRADIENT {
                let ddp1 = if k == 0 {
                    3.0
                } else {
                    (t.a1 * u[i] * ddp[i] - t.c1 * ddp_prev[i]) * t.inv2
                };
                g_cross[i] += c[i] * ddp1;
                g_dd[i] += c[i] * (u[i] * ddp1 + t.l3 * dp1);
                g_nn[i] += c[i] * ddp[i];
                ddp1
            } else {
                0.0
            };
            // Tail bound from term k + 1 on.
            let cx = c[i] * x[i];
            let rho = x[i] * t.rho;
            if rho < 1.0 && libm::fabs(cx) * t.bound <= TAIL * (1.0 - rho) {
                active[i] = false;
                continue;
            }
            // q_{k+1} = −q_k (2k+3)/(2(k+2)); two Legendre steps, to l + 2.
            c[i] = -cx * t.q_ratio;
            let dp2 = (t.a2 * u[i] * dp1 - t.b2 * dp[i]) * t.inv3;
            dp_prev[i] = dp1;
            dp[i] = dp2;
            if GRADIENT {
                let ddp2 = (t.a2 * u[i] * ddp1 - t.c2 * ddp[i]) * t.inv4;
                ddp_prev[i] = ddp1;
                ddp[i] = ddp2;
            }
        }
    }
    core::array::from_fn(|i| {
        if !valid[i] {
            return None;
        }
        let inv_r3 = inv_r[i] * inv_r[i] * inv_r[i];
        let f = (dh[i] * s_dh[i] - n[i] * s_n[i]) * inv_r3;
        if !GRADIENT {
            return f
                .iter()
                .all(|v| v.is_finite())
                .then_some((f, Matrix3::zeros()));
        }
        let cross = dh[i] * n[i].transpose();
        let j = (Matrix3::identity() * s_dh[i] + (cross + cross.transpose()) * g_cross[i]
            - dh[i] * dh[i].transpose() * g_dd[i]
            - n[i] * n[i].transpose() * g_nn[i])
            * (inv_r3 * inv_r[i]);
        (f.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((f, j))
    })
}

/// The constants of term `k` (`l = 2k + 1`), precomputed: the recurrences'
/// coefficients for `P'_{l+1}` (`a1 = 2l + 1`, `b1 = l + 1`, `inv1 = 1/l`), `P''_{l+1}`
/// (`c1 = l + 2`, `inv2 = 1/(l − 1)`), `P'_{l+2}` (`a2 = 2l + 3`, `b2 = l + 2`,
/// `inv3 = 1/(l + 1)`), `P''_{l+2}` (`c2 = l + 3`, `inv4 = 1/l`); `l3 = l + 3`;
/// `q_ratio = (2k+3)/(2(k+2))`; the tail bound `b_{k+1}/(q_k x^{k+1}) = q_ratio·(2k+5)⁴`
/// and `ρ_{k+1}/x = ((2k+7)/(2k+5))⁴`.
#[derive(Clone, Copy)]
struct Term {
    a1: f64,
    b1: f64,
    inv1: f64,
    c1: f64,
    inv2: f64,
    a2: f64,
    b2: f64,
    inv3: f64,
    c2: f64,
    inv4: f64,
    l3: f64,
    q_ratio: f64,
    bound: f64,
    rho: f64,
}

const fn pow4(v: f64) -> f64 {
    let v2 = v * v;
    v2 * v2
}

const fn terms() -> [Term; MAX_TERMS] {
    let zero = Term {
        a1: 0.0,
        b1: 0.0,
        inv1: 0.0,
        c1: 0.0,
        inv2: 0.0,
        a2: 0.0,
        b2: 0.0,
        inv3: 0.0,
        c2: 0.0,
        inv4: 0.0,
        l3: 0.0,
        q_ratio: 0.0,
        bound: 0.0,
        rho: 0.0,
    };
    let mut t = [zero; MAX_TERMS];
    let mut k = 0;
    while k < MAX_TERMS {
        let kf = k as f64;
        let l = 2.0 * kf + 1.0;
        let q_ratio = (2.0 * kf + 3.0) / (2.0 * (kf + 2.0));
        t[k] = Term {
            a1: 2.0 * l + 1.0,
            b1: l + 1.0,
            inv1: 1.0 / l,
            c1: l + 2.0,
            inv2: if k == 0 { 0.0 } else { 1.0 / (l - 1.0) },
            a2: 2.0 * l + 3.0,
            b2: l + 2.0,
            inv3: 1.0 / (l + 1.0),
            c2: l + 3.0,
            inv4: 1.0 / l,
            l3: l + 3.0,
            q_ratio,
            bound: q_ratio * pow4(2.0 * kf + 5.0),
            rho: pow4((2.0 * kf + 7.0) / (2.0 * kf + 5.0)),
        };
        k += 1;
    }
    t
}

const TERMS: [Term; MAX_TERMS] = terms();
