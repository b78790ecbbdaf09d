//! The correctly rounded cube root of four numbers at once, bit for bit `libm::cbrt`.
//!
//! `libm::cbrt` (CORE-MATH's algorithm) is correctly rounded, and `solve`'s positions
//! are to stay byte for byte what they were, so a cheaper cube root must be correctly
//! rounded too. For a positive normal `x = m·2^(3q)`, `m ∈ [1, 8)`:
//!
//! 1. `a = m^(−1/3)` to 4.5·10⁻⁵ by a degree-4 polynomial in `f = m/2^r ∈ [1, 2)`
//!    times `2^(−r/3)`, then two Newton steps `a ← a + a(1 − m a³)/3` (each squares the
//!    relative error, times two: 4·10⁻⁹, 3·10⁻¹⁷), and `y = m a²` (a few ulp).
//! 2. One Newton step on `y³ = m` in double-double: the residual `y³ − m` from exact
//!    products (Dekker's two-product, no FMA needed) and `δ = (y³ − m)·a²/3`, so that
//!    `y − δ` is within ~2⁻⁹⁹ `y` of `∛m` (the step squares `y`'s 2⁻⁵¹ error, and `δ`
//!    itself is known to a few ulp).
//! 3. `s + t = y − δ` exactly (Fast2Sum). `s` is the correctly rounded `∛m` unless
//!    `|t|` is within 2⁻³⁰ half-ulp of the half-ulp (then the error could decide the
//!    rounding) or `s` is a power of two (the half-ulp below is then smaller): those
//!    lanes, and every input that is not a positive normal number, take `libm::cbrt`.
//!    The cube root has no exact midpoint cases, so "closer than the error bound"
//!    is the only way to be wrong, and it is excluded.
//! 4. `∛x = s·2^q`, exact (`s·2^q` is normal for every normal `x`).
//!
//! Plain IEEE additions and multiplications only (no fused multiply-add, which LLVM
//! never introduces by itself), so every target and `target-cpu` gives the same bits.
//!
//! # Reference
//! T. J. Dekker, "A floating-point technique for extending the available precision",
//! Numer. Math. 18 (1971) 224–242 (two-product, Fast2Sum); A. Sibidanov, P.
//! Zimmermann, CORE-MATH `cbrt` (2022) (the same rounding test, stated for its fast
//! path).

use wide::f64x4;

/// `2^(−r/3)`, `r = 0, 1, 2`.
const INV_CBRT_POW2: [f64; 3] = [1.0, 0.793_700_525_984_099_7, 0.629_960_524_947_436_6];

/// `f^(−1/3)` on `[1, 2]`, degree 4 (Chebyshev interpolation, relative error 4.5·10⁻⁵).
const POLY: [f64; 5] = [
    1.666_278_737_730_946_7,
    -1.162_397_357_307_900_3,
    0.684_652_707_732_317_1,
    -0.216_361_854_692_481_3,
    0.027_782_801_018_590_354,
];

/// Dekker's split of `a` into 26 and 27 high and low bits (`|a| < 2^995`).
#[inline(always)]
fn split(a: f64x4) -> (f64x4, f64x4) {
    let c = f64x4::splat(134_217_729.0) * a; // 2^27 + 1
    let hi = c - (c - a);
    (hi, a - hi)
}

/// `a·b = p + e` exactly (Dekker's two-product).
#[inline(always)]
fn two_product(a: f64x4, b: f64x4) -> (f64x4, f64x4) {
    let p = a * b;
    let (ah, al) = split(a);
    let (bh, bl) = split(b);
    let e = ((ah * bh - p) + ah * bl + al * bh) + al * bl;
    (p, e)
}

/// `∛m` correctly rounded for `m ∈ [1, 8)` given `f = m/2^r ∈ [1, 2)` and
/// `c = 2^(−r/3)`, and the lanes (bits) where the rounding is proved.
#[inline(always)]
fn reduced(m: f64x4, f: f64x4, c: f64x4) -> (f64x4, u32) {
    let p = |k: usize| f64x4::splat(POLY[k]);
    let mut a = ((((p(4) * f + p(3)) * f + p(2)) * f + p(1)) * f + p(0)) * c;
    let third = f64x4::splat(1.0 / 3.0);
    let one = f64x4::splat(1.0);
    for _ in 0..2 {
        let a3 = a * a * a;
        a = a + a * (one - m * a3) * third;
    }
    let a2 = a * a;
    let y = m * a2;
    // y³ = (yy + yy_err)·y = y3 + y3_err + yy_err·y; y3 − m is exact (Sterbenz).
    let (yy, yy_err) = two_product(y, y);
    let (y3, y3_err) = two_product(yy, y);
    let residual = ((y3 - m) + y3_err) + yy_err * y;
    let delta = residual * a2 * third;
    let s = y - delta;
    let t = (y - s) - delta;
    let exponent_bits = f64x4::splat(f64::INFINITY); // 0x7ff0…0
    let binade = s & exponent_bits; // 2^⌊log₂ s⌋
    let half_ulp = binade * f64x4::splat(f64::EPSILON * 0.5);
    let safe = t
        .abs()
        .simd_lt(half_ulp * f64x4::splat(1.0 - 1.0 / (1u64 << 30) as f64))
        & s.simd_ne(binade);
    (s, safe.to_bitmask())
}

/// `libm::cbrt` of each of `x`, bit for bit, four at a time.
///
/// # Reference
/// See the module documentation (Dekker 1971; CORE-MATH `cbrt`).
#[inline]
pub fn cbrt4(x: [f64; 4]) -> [f64; 4] {
    let mut m = [1.0f64; 4];
    let mut f = [1.0f64; 4];
    let mut c = [1.0f64; 4];
    let mut pow2 = [1.0f64; 4];
    let mut direct = 0u32;
    for lane in 0..4 {
        let bits = x[lane].to_bits();
        let biased = (bits >> 52) as i64; // includes the sign bit: negatives are > 0x7ff
        if (1..0x7ff).contains(&biased) {
            let k = biased - 1023;
            let (q, r) = (k.div_euclid(3), k.rem_euclid(3));
            let mantissa = bits & ((1u64 << 52) - 1);
            m[lane] = f64::from_bits(mantissa | ((1023 + r as u64) << 52));
            f[lane] = f64::from_bits(mantissa | (1023u64 << 52));
            c[lane] = INV_CBRT_POW2[r as usize];
            pow2[lane] = f64::from_bits(((q + 1023) as u64) << 52);
            direct |= 1 << lane;
        }
    }
    let (s, safe) = reduced(f64x4::new(m), f64x4::new(f), f64x4::new(c));
    let s = (s * f64x4::new(pow2)).to_array();
    let proved = direct & safe;
    core::array::from_fn(|lane| {
        if proved & (1 << lane) != 0 {
            s[lane]
        } else {
            libm::cbrt(x[lane])
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn check(x: [f64; 4]) {
        let got = cbrt4(x);
        for lane in 0..4 {
            let want = libm::cbrt(x[lane]);
            assert!(
                got[lane].to_bits() == want.to_bits() || (got[lane].is_nan() && want.is_nan()),
                "cbrt({:e}) = {:e}, libm {:e}",
                x[lane],
                got[lane],
                want
            );
        }
    }

    /// Every binade's mantissa range, densely, and the neighbours of the perfect cubes:
    /// the vector cube root is libm's bit for bit.
    #[test]
    fn cbrt4_is_bit_identical_to_libm_on_dense_ranges() {
        // 2²⁰ mantissas of [1, 8) (the reduced range, all three exponents mod 3).
        let n = 1u64 << 20;
        for i in (0..n).step_by(4) {
            let x = core::array::from_fn(|j| 1.0 + 7.0 * (i + j as u64) as f64 / n as f64);
            check(x);
        }
        // Log-spaced over the whole normal range, with each value's neighbours.
        let mut v = f64::MIN_POSITIVE;
        while v < f64::MAX / 1.1 {
            check([v, v.next_up(), v.next_down(), v * 1.000_000_3]);
            v *= 1.013;
        }
        // Perfect cubes and their neighbours.
        for k in 1..2000u32 {
            let c = f64::from(k).powi(3) / 512.0;
            check([c, c.next_up(), c.next_down(), -c]);
        }
    }

    /// Zero, negatives, subnormals, infinities and NaN go to libm (same bits).
    #[test]
    fn cbrt4_passes_the_special_values_to_libm() {
        check([0.0, -0.0, f64::INFINITY, f64::NEG_INFINITY]);
        check([f64::NAN, -8.0, 5e-324, 2.0e-310]);
        check([f64::MAX, f64::MIN_POSITIVE, -f64::MIN_POSITIVE, 1.0]);
        check([8.0, 27.0, 0.125, 2.0]);
    }

    /// The proved path is the one taken: over 2¹⁸ mantissas of the reduced range all
    /// but a handful of lanes are proved (a fallback for every lane would also pass
    /// the bit-identity tests), and each proved result is libm's.
    #[test]
    fn cbrt4_proves_almost_every_lane() {
        let n = 1u32 << 18;
        let mut unproved = 0;
        for i in 0..n {
            let m = 1.0 + 7.0 * f64::from(i) / f64::from(n);
            let r = ((m.to_bits() >> 52) as i64 - 1023) as usize;
            let f = m / f64::from(1u32 << r);
            let (s, safe) = reduced(
                f64x4::splat(m),
                f64x4::splat(f),
                f64x4::splat(INV_CBRT_POW2[r]),
            );
            if safe & 1 == 0 {
                unproved += 1;
            } else {
                assert_eq!(s.to_array()[0].to_bits(), libm::cbrt(m).to_bits(), "{m}");
            }
        }
        assert!(unproved <= 4, "{unproved} unproved lanes");
    }

    proptest! {
        /// Any bit patterns.
        #[test]
        fn cbrt4_equals_libm_on_any_bits(bits in proptest::array::uniform4(any::<u64>())) {
            check(bits.map(f64::from_bits));
        }

        /// Distances of the solver's range (1e-4 to 1e3 m), densely random.
        #[test]
        fn cbrt4_equals_libm_on_distances(x in proptest::array::uniform4(1e-12f64..1e9)) {
            check(x);
        }
    }
}
