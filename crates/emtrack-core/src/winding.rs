//! Quadrature over the discrete turns of a winding: Gauss rules of the *discrete*
//! uniform measure, so that a winding of `N` equally spaced turns (or layers) is summed
//! with `q < N` field evaluations and the sum is the explicit one whenever the field is
//! a polynomial of degree ≤ 2q − 1 along the winding.
//!
//! The turns of a layer (or the layers of a winding) sit at the midpoints of `N` equal
//! cells of the winding's extent: in units of the extent, at
//! `t_k = (k + ½)/N − ½`, `k = 0 … N−1`, each of weight `1/N`. The `q`-point Gauss rule
//! of this measure has nodes `τ_i` and weights `ω_i` with
//! `Σ_i ω_i p(τ_i) = (1/N) Σ_k p(t_k)` for every polynomial `p` of degree ≤ 2q − 1
//! (for `q = N` it is the explicit sum itself). Its Jacobi matrix is that of the discrete
//! Chebyshev (Gram) polynomials, scaled to `t`: zero diagonal and off-diagonal
//! `b_j = √(j²(1 − j²/N²) / (4(4j² − 1)))`, `j = 1 … q−1` (→ the Legendre values
//! `j/(2√(4j² − 1))` on `[−½, ½]` as `N → ∞`). Nodes are its eigenvalues (bisection
//! on the Sturm sequence), weights the Christoffel numbers
//! `ω_i = 1/Σ_{j<q} π_j(τ_i)²` of the orthonormal polynomials `π_j`.
//!
//! For a field analytic in an ellipse with foci at the ends of the winding's extent and
//! parameter `ρ` (sum of semi-axes over half the focal distance), the rule's error is
//! `O(ρ^{−2q})`. The field of a turn is singular only where the field point lies on
//! the wire; if the point is at distance `δ` from every wire of a winding whose turns
//! span `2h`, then `ρ ≥ δ/h + √(1 + (δ/h)²)` ([`order_needed`]).
//!
//! # Reference
//! G. H. Golub, J. H. Welsch, "Calculation of Gauss quadrature rules", Math. Comp. 23
//! (1969) 221–230; W. Gautschi, *Orthogonal Polynomials: Computation and
//! Approximation* (Oxford 2004), §1.5.2 (discrete Chebyshev polynomials) and §2.1;
//! L. N. Trefethen, *Approximation Theory and Approximation Practice* (SIAM 2013),
//! ch. 19 (Gauss quadrature error for analytic functions).

/// The orders of the stored rules.
pub const ORDERS: [usize; 7] = [2, 3, 4, 6, 8, 12, 16];
const STORED: usize = 2 + 3 + 4 + 6 + 8 + 12 + 16;

/// Windings of at most this many turns (or layers) are summed explicitly where a stored
/// rule would not be accurate enough (close to the winding); longer ones then use the
/// largest stored rule.
pub const EXPLICIT_MAX: u32 = 64;

/// The most turns per layer (and layers) a winding may have.
pub const MAX_COUNT: u32 = 1_000_000;

/// `ln(1/ε)` of the target quadrature error `ε = 1e-16` relative (see
/// [`order_needed`]); measured worst errors are below 1e-13 from 2 to 100 winding sizes.
const LN_INV_TOL: f64 = 36.841_361_487_904_734;

/// The Jacobi off-diagonal `b_j` of the `N`-point discrete uniform measure on `t`.
fn off_diagonal(n: f64, j: usize) -> f64 {
    let j = j as f64;
    libm::sqrt(j * j * (1.0 - (j / n) * (j / n)) / (4.0 * (4.0 * j * j - 1.0)))
}

/// Number of eigenvalues of the `q × q` Jacobi matrix (zero diagonal, off-diagonal
/// `b`) below `x` (Sturm sequence of the `LDLᵀ` pivots).
fn count_below(b: &[f64], q: usize, x: f64) -> usize {
    let mut count = 0;
    let mut d = -x;
    if d < 0.0 {
        count += 1;
    }
    for bj in b.iter().take(q).skip(1) {
        let prev = if d == 0.0 { f64::EPSILON * 1e-3 } else { d };
        d = -x - bj * bj / prev;
        if d < 0.0 {
            count += 1;
        }
    }
    count
}

/// The `q`-point Gauss rule of the `n`-point discrete uniform measure on
/// `t_k = (k + ½)/n − ½`, `q < n`, `q ≤ 16`: nodes (ascending, in `(−½, ½)`) and weights
/// (summing to 1) written into `nodes[..q]`, `weights[..q]`. `false` (and nothing
/// written) for other `q`.
pub fn discrete_gauss_rule(n: u32, q: usize, nodes: &mut [f64], weights: &mut [f64]) -> bool {
    if q == 0 || q > 16 || q as u64 >= n as u64 || nodes.len() < q || weights.len() < q {
        return false;
    }
    let nf = n as f64;
    let mut b = [0.0; 16];
    for (j, bj) in b.iter_mut().enumerate().take(q).skip(1) {
        *bj = off_diagonal(nf, j);
    }
    for i in 0..q {
        // The i-th smallest eigenvalue by bisection on [−½, ½] (all lie inside: the
        // measure's support is within (−½, ½)).
        let (mut lo, mut hi) = (-0.5, 0.5);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if count_below(&b, q, mid) > i {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let x = 0.5 * (lo + hi);
        // Christoffel number: 1/Σ π_j(x)², orthonormal π_0 = 1,
        // b_{j+1} π_{j+1} = x π_j − b_j π_{j−1}.
        let (mut p_prev, mut p) = (0.0, 1.0);
        let mut sum = 1.0;
        for j in 1..q {
            let next = (x * p - b[j - 1] * p_prev) / b[j];
            p_prev = p;
            p = next;
            sum += p * p;
        }
        nodes[i] = x;
        weights[i] = 1.0 / sum;
    }
    // Symmetrize (the measure is symmetric about 0) and normalize the weights.
    for i in 0..q / 2 {
        let k = q - 1 - i;
        let t = 0.5 * (nodes[k] - nodes[i]);
        let w = 0.5 * (weights[k] + weights[i]);
        nodes[i] = -t;
        nodes[k] = t;
        weights[i] = w;
        weights[k] = w;
    }
    if q % 2 == 1 {
        nodes[q / 2] = 0.0;
    }
    let total: f64 = weights[..q].iter().sum();
    for w in &mut weights[..q] {
        *w /= total;
    }
    true
}

/// The smallest `q` with `ρ^{−2q} ≤ ε` for a winding whose turns span `2·half_span_m`
/// seen from a point at least `clearance_m` from every wire: `ρ = t + √(1 + t²)`,
/// `t = clearance/half_span`. `usize::MAX` when the point may be inside the winding's
/// bounding sphere (`clearance ≤ 0`); 1 for a winding of no extent.
pub fn order_needed(clearance_m: f64, half_span_m: f64) -> usize {
    if half_span_m.is_nan() || half_span_m <= 0.0 {
        return 1;
    }
    if clearance_m.is_nan() || clearance_m <= 0.0 {
        return usize::MAX;
    }
    let t = clearance_m / half_span_m;
    let ln_rho = libm::log(t + libm::sqrt(1.0 + t * t));
    let q = libm::ceil(LN_INV_TOL / (2.0 * ln_rho));
    if q.is_finite() && q >= 1.0 {
        (q as usize).max(1)
    } else {
        1
    }
}

/// The stored rules of one winding direction (turns along the length, or layers across
/// the depth) with `n` equally spaced members.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rules {
    n: u32,
    nodes: [f64; STORED],
    weights: [f64; STORED],
}

impl Rules {
    /// Rules for `n ≥ 1` members (orders ≥ n are the explicit sum, not stored).
    pub(crate) fn new(n: u32) -> Self {
        let mut r = Self {
            n: n.max(1),
            nodes: [0.0; STORED],
            weights: [0.0; STORED],
        };
        let mut at = 0;
        for q in ORDERS {
            if (q as u32) < r.n {
                discrete_gauss_rule(r.n, q, &mut r.nodes[at..at + q], &mut r.weights[at..at + q]);
            }
            at += q;
        }
        r
    }

    /// Half the span of the members' positions, in units of the extent:
    /// `(N − 1)/(2N)`.
    pub(crate) fn half_span(&self) -> f64 {
        (self.n - 1) as f64 / (2.0 * self.n as f64)
    }

    /// Calls `f(t, w)` for the nodes of the smallest stored rule of order ≥ `needed`, or
    /// for every member (`t_k`, `1/N`) where that order reaches `N` — or where none is
    /// large enough and `N ≤` [`EXPLICIT_MAX`]; otherwise the largest stored rule.
    pub(crate) fn for_each(&self, needed: usize, mut f: impl FnMut(f64, f64)) {
        let mut at = 0;
        let mut chosen = None;
        for q in ORDERS {
            if q >= needed {
                chosen = Some((at, q));
                break;
            }
            at += q;
        }
        let (at, q) = match chosen {
            Some(c) => c,
            None if self.n <= EXPLICIT_MAX => (0, usize::MAX),
            None => (STORED - 16, 16),
        };
        if q as u64 >= self.n as u64 {
            let n = self.n as f64;
            for k in 0..self.n {
                f((k as f64 + 0.5) / n - 0.5, 1.0 / n);
            }
        } else {
            for i in at..at + q {
                f(self.nodes[i], self.weights[i]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_sum_polynomials_of_degree_2q_minus_1_exactly() {
        for n in [3u32, 5, 9, 17, 40, 1000] {
            for q in ORDERS {
                if q as u32 >= n {
                    continue;
                }
                let mut x = [0.0; 16];
                let mut w = [0.0; 16];
                assert!(discrete_gauss_rule(n, q, &mut x, &mut w));
                for deg in 0..2 * q as i32 {
                    let p = |t: f64| libm::pow(t + 0.3, deg as f64);
                    let rule: f64 = (0..q).map(|i| w[i] * p(x[i])).sum();
                    let exact: f64 = (0..n)
                        .map(|k| p((k as f64 + 0.5) / n as f64 - 0.5))
                        .sum::<f64>()
                        / n as f64;
                    assert!(
                        (rule - exact).abs() < 1e-14,
                        "n {n} q {q} deg {deg}: {rule} vs {exact}"
                    );
                }
            }
        }
        // A million turns: the second moment (N² − 1)/(12N²).
        let n = MAX_COUNT;
        let mut x = [0.0; 16];
        let mut w = [0.0; 16];
        assert!(discrete_gauss_rule(n, 16, &mut x, &mut w));
        let m2: f64 = (0..16).map(|i| w[i] * x[i] * x[i]).sum();
        let nf = n as f64;
        assert!((m2 - (nf * nf - 1.0) / (12.0 * nf * nf)).abs() < 1e-15);
        assert!(!discrete_gauss_rule(4, 4, &mut x, &mut w));
        assert!(!discrete_gauss_rule(100, 17, &mut x, &mut w));
    }

    #[test]
    fn order_grows_as_the_point_nears() {
        assert_eq!(order_needed(1.0, 0.0), 1);
        assert_eq!(order_needed(0.0, 1.0), usize::MAX);
        assert!(order_needed(2.0, 1.0) > order_needed(20.0, 1.0));
        assert!(order_needed(1e300, 1e-300) >= 1);
    }
}
