//! Complete elliptic integrals by Carlson's symmetric forms (duplication theorem).
//!
//! Parameter convention `m = k²` throughout: `K(m) = ∫₀^{π/2} dθ/√(1 − m sin²θ)`,
//! `E(m) = ∫₀^{π/2} √(1 − m sin²θ) dθ`.
//!
//! `K(m) = R_F(0, 1−m, 1)`, `D(m) = (K − E)/m = R_D(0, 1−m, 1)/3`, `E = K − m·D`.
//! The duplication iterations converge linearly by a factor 4 per step and are
//! accurate near `m → 1`, where `K` has its logarithmic singularity (no `1 − m`
//! cancellation: `1 − m` is passed in directly as `m_c` where the caller has it).
//!
//! # Reference
//! B. C. Carlson, "Numerical computation of real or complex elliptic integrals",
//! Numerical Algorithms 10 (1995) 13–26; DLMF §19.25(i) and §19.36(i).

/// Carlson's `R_F(x, y, z)` for `x, y, z ≥ 0`, at most one of them zero.
/// `None` outside that domain or if the iteration does not converge.
///
/// # Reference
/// Carlson 1995, algorithm for `R_F`; DLMF 19.36.1.
pub fn carlson_rf(x: f64, y: f64, z: f64) -> Option<f64> {
    if !(x >= 0.0 && y >= 0.0 && z >= 0.0 && (x + y + z).is_finite()) {
        return None;
    }
    if (x == 0.0) as u8 + (y == 0.0) as u8 + (z == 0.0) as u8 > 1 {
        return None;
    }
    const ERRTOL: f64 = 1e-3; // relative error ~ ERRTOL⁶/4 ≈ 2.5e-19
    let (mut x, mut y, mut z) = (x, y, z);
    for _ in 0..200 {
        let (sx, sy, sz) = (libm::sqrt(x), libm::sqrt(y), libm::sqrt(z));
        let lambda = sx * (sy + sz) + sy * sz;
        x = 0.25 * (x + lambda);
        y = 0.25 * (y + lambda);
        z = 0.25 * (z + lambda);
        let ave = (x + y + z) / 3.0;
        let (dx, dy, dz) = ((ave - x) / ave, (ave - y) / ave, (ave - z) / ave);
        if dx.abs().max(dy.abs()).max(dz.abs()) < ERRTOL {
            let e2 = dx * dy - dz * dz;
            let e3 = dx * dy * dz;
            return Some(
                (1.0 + (e2 / 24.0 - 0.1 - 3.0 / 44.0 * e3) * e2 + e3 / 14.0) / libm::sqrt(ave),
            );
        }
    }
    None
}

/// Carlson's `R_D(x, y, z)` for `x, y ≥ 0` (not both zero), `z > 0`.
///
/// # Reference
/// Carlson 1995, algorithm for `R_D`; DLMF 19.36.2.
pub fn carlson_rd(x: f64, y: f64, z: f64) -> Option<f64> {
    if !(x >= 0.0 && y >= 0.0 && z > 0.0 && x + y > 0.0 && (x + y + z).is_finite()) {
        return None;
    }
    const ERRTOL: f64 = 5e-4;
    let (mut x, mut y, mut z) = (x, y, z);
    let mut sum = 0.0;
    let mut fac = 1.0;
    for _ in 0..200 {
        let (sx, sy, sz) = (libm::sqrt(x), libm::sqrt(y), libm::sqrt(z));
        let lambda = sx * (sy + sz) + sy * sz;
        sum += fac / (sz * (z + lambda));
        fac *= 0.25;
        x = 0.25 * (x + lambda);
        y = 0.25 * (y + lambda);
        z = 0.25 * (z + lambda);
        let ave = 0.2 * (x + y + 3.0 * z);
        let (dx, dy, dz) = ((ave - x) / ave, (ave - y) / ave, (ave - z) / ave);
        if dx.abs().max(dy.abs()).max(dz.abs()) < ERRTOL {
            const C1: f64 = 3.0 / 14.0;
            const C2: f64 = 1.0 / 6.0;
            const C3: f64 = 9.0 / 22.0;
            const C4: f64 = 3.0 / 26.0;
            const C5: f64 = 0.25 * C3;
            const C6: f64 = 1.5 * C4;
            let ea = dx * dy;
            let eb = dz * dz;
            let ec = ea - eb;
            let ed = ea - 6.0 * eb;
            let ee = ed + ec + ec;
            let series = 1.0
                + ed * (-C1 + C5 * ed - C6 * dz * ee)
                + dz * (C2 * ee + dz * (-C3 * ec + dz * C4 * ea));
            return Some(3.0 * sum + fac * series / (ave * libm::sqrt(ave)));
        }
    }
    None
}

/// `K(m)`, the complete elliptic integral of the first kind, for `m < 1`.
///
/// `K(m) = R_F(0, 1 − m, 1)`.
///
/// # Reference
/// DLMF 19.25.1.
pub fn ellip_k(m: f64) -> Option<f64> {
    if m.is_nan() || m >= 1.0 {
        return None;
    }
    carlson_rf(0.0, 1.0 - m, 1.0)
}

/// `E(m)`, the complete elliptic integral of the second kind, for `m ≤ 1`.
///
/// `E(m) = R_F(0, 1−m, 1) − (m/3)·R_D(0, 1−m, 1)`; `E(1) = 1`.
///
/// # Reference
/// DLMF 19.25.1.
pub fn ellip_e(m: f64) -> Option<f64> {
    if m == 1.0 {
        return Some(1.0);
    }
    Some(ellip_k(m)? - m * ellip_d(m)?)
}

/// `D(m) = (K(m) − E(m))/m = ∫₀^{π/2} sin²θ dθ/√(1 − m sin²θ) = R_D(0, 1−m, 1)/3`,
/// free of the cancellation of `K − E` at small `m`.
///
/// # Reference
/// DLMF 19.25.1 (with 19.2.6's notation `D(k)`).
pub fn ellip_d(m: f64) -> Option<f64> {
    if m.is_nan() || m >= 1.0 {
        return None;
    }
    Some(carlson_rd(0.0, 1.0 - m, 1.0)? / 3.0)
}

/// `F₂(m) = ∫₀^{π/2} cos 2θ dθ/√(1 − m sin²θ) = K − 2D`, which is `O(m)` at small `m`:
/// there it is summed from its series `−(π/2) Σ_{n≥1} c_n² n/(n+1) mⁿ`,
/// `c_n = (2n−1)!!/(2n)!!` (binomial expansion of the integrand, `∫cos2θ sin²ⁿθ =
/// −(π/2)c_n·n/(n+1)`), so that the loop field has no cancellation near its axis.
///
/// # Reference
/// Derived here from the binomial series; cf. DLMF 19.5.1 for the series of `K`.
pub fn ellip_cos2(m: f64) -> Option<f64> {
    if m.is_nan() || m >= 1.0 {
        return None;
    }
    ellip_cos2_with_d(m, ellip_d(m)?)
}

/// [`ellip_cos2`] when `D(m)` is already known (saves one `R_D`).
pub fn ellip_cos2_with_d(m: f64, d: f64) -> Option<f64> {
    if m.is_nan() || m >= 1.0 {
        return None;
    }
    if m.abs() < 0.05 {
        let mut c = 0.5; // c_1
        let mut mn = m; // m^n
        let mut sum = 0.0;
        for n in 1..60 {
            let nf = n as f64;
            let term = c * c * nf / (nf + 1.0) * mn;
            sum += term;
            if term.abs() <= 1e-18 * sum.abs() {
                break;
            }
            c *= (2.0 * nf + 1.0) / (2.0 * nf + 2.0);
            mn *= m;
        }
        Some(-core::f64::consts::FRAC_PI_2 * sum)
    } else {
        Some(ellip_k(m)? - 2.0 * d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    fn rel(a: f64, b: f64) -> f64 {
        ((a - b) / b).abs()
    }

    #[test]
    fn known_values() {
        // Reference values (Abramowitz & Stegun Table 17.1; mpmath ellipk/ellipe).
        assert!(rel(ellip_k(0.0).unwrap(), FRAC_PI_2) < 1e-15);
        assert!(rel(ellip_e(0.0).unwrap(), FRAC_PI_2) < 1e-15);
        assert!(rel(ellip_k(0.5).unwrap(), 1.854_074_677_301_371_9) < 2e-15);
        assert!(rel(ellip_e(0.5).unwrap(), 1.350_643_881_047_675_5) < 2e-15);
        assert!(rel(ellip_k(0.9).unwrap(), 2.578_092_113_348_173_4) < 2e-15);
        assert!(rel(ellip_e(0.9).unwrap(), 1.104_774_732_704_073_3) < 2e-15);
        assert!(rel(ellip_k(0.99).unwrap(), 3.695_637_362_989_875) < 2e-15);
        assert!(rel(ellip_k(-1.0).unwrap(), 1.311_028_777_146_059_9) < 2e-15);
        assert!(rel(ellip_e(1.0).unwrap(), 1.0) < 1e-15);
        assert!(ellip_k(1.0).is_none() && ellip_k(f64::NAN).is_none());
    }

    #[test]
    fn near_one_and_legendre_relation() {
        // K(m) → ln(4/√(1−m)) as m → 1.
        let mc: f64 = 1e-12;
        let k = carlson_rf(0.0, mc, 1.0).unwrap();
        assert!((k - libm::log(4.0 / libm::sqrt(mc))).abs() < 1e-10);
        // Legendre: E K' + E' K − K K' = π/2.
        for m in [1e-6, 0.1, 0.3, 0.5, 0.77, 0.999] {
            let (k, e) = (ellip_k(m).unwrap(), ellip_e(m).unwrap());
            let (k1, e1) = (ellip_k(1.0 - m).unwrap(), ellip_e(1.0 - m).unwrap());
            assert!(
                (e * k1 + e1 * k - k * k1 - FRAC_PI_2).abs() < 1e-14,
                "m = {m}"
            );
        }
    }

    #[test]
    fn cos2_series_meets_the_direct_form() {
        for m in [0.049_999, 0.050_001, 0.03] {
            let direct = ellip_k(m).unwrap() - 2.0 * ellip_d(m).unwrap();
            assert!(rel(ellip_cos2(m).unwrap(), direct) < 1e-13, "m = {m}");
        }
        // Leading term −π m/16.
        let m = 1e-9;
        assert!(rel(ellip_cos2(m).unwrap(), -core::f64::consts::PI * m / 16.0) < 1e-8);
        assert_eq!(ellip_cos2(0.0), Some(0.0));
    }
}
