//! The mean of a field over a small circular receiver from points on its axis.
//!
//! The field `g = A·f` seen by a receiver of axis `A` is harmonic in free space, so on the
//! receiver's plane `Δ₂g = −∂²_A g`, and Pizzetti's mean-value series for the disc of
//! radius `b` becomes a series in axial derivatives only:
//!
//! `⟨g⟩_disc = Σ_k (−1)^k b^{2k}/(4^k k!(k+1)!) ∂_A^{2k} g(0) = Σ_k M_k b^{2k}
//! g^{(2k)}(0)/(2k)!`, `M_k = (−1)^k C_k/4^k` (`C_k` Catalan: 1, −1/4, 1/8, −5/64, …).
//!
//! A symmetric rule on the axis, nodes `t_j = j·b/3` (`j = −K … K`), with weights
//! solving `Σ_j w_j t_j^{2k} = M_k b^{2k}` for `k = 0 … K`, is then exact for every
//! harmonic field polynomial of degree ≤ 2K + 1 — `2K + 1` field evaluations instead of
//! the 32 of the 4 × 8 area rule (exact to degree 7 for any polynomial). Weights exact
//! (rational, computed in exact arithmetic), `Σ|w| ≤ 83`.
//!
//! **Error bound.** The error is `Σ_{k>K} e_k b^{2k} g^{(2k)}(0)/(2k)!` with
//! `e_k = M_k − Σ_j w_j (j/3)^{2k}`. `g` along the axis is singular only where the line
//! meets a source point's complex distance, at `|t| ≥ δ` (the clearance from the
//! receiver's centre to the nearest transmitter wire), and for fields of sources at
//! distance `δ`, `|g^{(m)}(0)|/m! ≲ C(m+2, 2)|g|/δ^m` (a third-order pole; the dipole's
//! 1/r³). So the relative error is estimated by `E_K(t) = Σ_{k=K+1}^{K+3} |e_k|
//! C(2k+2, 2) t^{2k}`, `t = b/δ` (the coefficients `c_k` below), and the smallest `K`
//! (3 to 9) with `E_K(t) ≤` [`AXIAL_TOL`] is used; none (t > 0.122: a 5 mm receiver
//! closer than 4.6 cm to a 5 mm transmitter) → the area rule.
//! The estimate is checked against a 16 × 48 area rule in
//! `tests/core/receiver_rule.rs`.
//!
//! # Reference
//! P. Pizzetti (1909), the mean-value expansion `M(ρ) = Σ (ρ/2)^{2k} Δ^k u/(k!)²` in the
//! plane (Courant & Hilbert, *Methods of Mathematical Physics* II, ch. IV §3); the
//! moments of the semicircle law (the disc projected on a diameter).

/// Relative error target of the axial rule (see the module documentation).
pub const AXIAL_TOL: f64 = 1e-12;

/// Node spacing in units of the receiver radius.
const SPACING: f64 = 1.0 / 3.0;

/// `(w_0, w_1, …, w_K)` (node 0 and each node pair ±j) and the error coefficients
/// `|e_k| C(2k+2, 2)` for `k = K+1 … K+3`, `K = 3 … 9`.
const RULES: [(&[f64], [f64; 3]); 7] = [
    (
        &[9.58203125, -5.6162109375, 1.487109375, -0.1619140625],
        [1.188802e+01, 1.527406e+01, 3.031688e+01],
    ),
    (
        &[
            12.5911865234375,
            -8.02353515625,
            2.690771484375,
            -0.5058175223214286,
            0.04298793247767857,
        ],
        [4.284515e+01, 1.557722e+02, 4.629863e+02],
    ),
    (
        &[
            15.253184814453125,
            -10.241867065429688,
            3.9583897181919645,
            -0.9811743600027901,
            0.14862278529575892,
            -0.010563485281808036,
        ],
        [2.052378e+02, 1.462401e+03, 7.222125e+03],
    ),
    (
        &[
            17.565281829833985,
            -12.22366450718471,
            5.197013119288854,
            -1.5316736493791854,
            0.31377257210867743,
            -0.04059071924779322,
            0.002502269497165432,
        ],
        [1.274104e+03, 1.526282e+04, 1.179595e+05],
    ),
    (
        &[
            19.564499098524756,
            -13.972979617289134,
            6.363223192691803,
            -2.11477868608066,
            0.5258107672728501,
            -0.09360026803883639,
            0.010657584695787458,
            -0.0005825225141872876,
        ],
        [1.000690e+04, 1.843413e+05, 2.102866e+06],
    ),
    (
        &[
            21.2963373858877,
            -15.512391428278416,
            7.4408114603843005,
            -2.7025541048220227,
            0.7707171917484178,
            -0.16895609095439568,
            0.026805261034835878,
            -0.00273554602606041,
            0.00013456396949207015,
        ],
        [9.733453e+04, 2.596426e+06, 4.173068e+07],
    ),
    (
        &[
            22.803533754253934,
            -16.868868159808027,
            8.427339992405836,
            -3.278029081834585,
            1.0363210272926775,
            -0.2638146036487741,
            0.05210086442000345,
            -0.007478471660779331,
            0.0006925552206354726,
            -3.099951395241125e-05,
        ],
        [1.150954e+06, 4.254372e+07, 9.286761e+08],
    ),
];

/// The axial rule for a disc of radius `radius_m` at clearance `clearance_m` from the
/// nearest source: calls `f(t, w)` for its nodes (offsets along the axis, metres) and
/// weights (summing to 1) and returns `true`; `false` (and no call) if no rule meets
/// [`AXIAL_TOL`] there.
pub fn axial_rule(radius_m: f64, clearance_m: f64, mut f: impl FnMut(f64, f64)) -> bool {
    if !(clearance_m > 0.0 && radius_m > 0.0) {
        return false;
    }
    let t = radius_m / clearance_m;
    let t2 = t * t;
    if t2.is_nan() || t2 >= 0.0225 {
        return false;
    }
    // t^{2(K+1)}, from K = 3.
    let mut lead = t2 * t2 * t2 * t2;
    for (weights, coef) in RULES.iter() {
        let mut p = lead;
        lead *= t2;
        let mut estimate = 0.0;
        for c in coef {
            estimate += c * p;
            p *= t2;
        }
        if estimate <= AXIAL_TOL {
            let h = SPACING * radius_m;
            f(0.0, weights[0]);
            for (j, w) in weights.iter().enumerate().skip(1) {
                let tj = j as f64 * h;
                f(tj, *w);
                f(-tj, *w);
            }
            return true;
        }
    }
    false
}
