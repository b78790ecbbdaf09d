//! The shortest round-trip text of an `f64` written straight into a caller's fixed-size
//! slice, for the numbers of pose records: zmij's bytes exactly (hence serde_json's,
//! and [`crate::float_text::push_display`]'s), without zmij's own buffer, its `memmove`
//! and `memset` calls for plain notation, or a copy out of it.
//!
//! Only the common case is done here: a normal `f64` with a nonzero significand field
//! (not a power of two), decimal exponent of the plain notation (`1e-5 ≤ |v| < 1e15`,
//! zmij's `FIXED_DEC_EXP` −5..=15 with the power of ten in the exact part of zmij's
//! table), not a whole number. Everything else returns `None` and goes to zmij as
//! before. The arithmetic is zmij's (`to_decimal` and `write` of zmij 1.0.23, MIT,
//! Victor Zverovich's Żmij algorithm ported by David Tolnay) line for line; the digits
//! are formed with SWAR on `u64` instead of SSE, and the decimal point is placed with
//! two overlapping fixed-size stores instead of a `memmove`. Tested against zmij bit
//! for bit (`tests::issue13_fixed_equals_zmij`).

/// Bytes of the slice a number is written into; bytes after the returned length may be
/// overwritten too (they are the next number's room).
pub(crate) const ROOM: usize = 40;

/// `10^k` for `k = 0..=20` as a normalized 128-bit significand `(hi, lo)`: zmij's table
/// entries for these powers, which are exact (`10^20 < 2^67`).
const POW10: [(u64, u64); 21] = pow10_table();

const fn pow10_table() -> [(u64, u64); 21] {
    let mut table = [(0, 0); 21];
    let mut p: u128 = 1;
    let mut k = 0;
    while k < table.len() {
        let n = p << p.leading_zeros();
        table[k] = ((n >> 64) as u64, n as u64);
        p *= 10;
        k += 1;
    }
    table
}

/// Eight decimal digits of `x < 10⁸` as bytes 0..=9, the most significant in the lowest
/// byte: zmij's scalar `to_bcd8` (Xiang JunBo's three steps, base 10⁴ → 10² → 10, each
/// division a multiply-shift whose remainder comes with it as `x + (2ᵏ − d)·⌊x/d⌋`), the
/// most significant digit in the highest byte, then one byte swap. Fewer instructions
/// than a `/` and a `%` per step (tested against `format!` by
/// `tests::issue13_bcd8_is_the_decimal_digits`).
#[inline(always)]
fn bcd8(x: u64) -> u64 {
    const DIV10K_SIG: u64 = (1 << 40) / 10_000 + 1;
    const NEG10K: u64 = (1 << 32) - 10_000;
    const DIV100_SIG: u64 = (1 << 19) / 100 + 1;
    const NEG100: u64 = (1 << 16) - 100;
    const DIV10_SIG: u64 = (1 << 10) / 10 + 1;
    const NEG10: u64 = (1 << 8) - 10;
    let abcd_efgh = x + NEG10K * ((x * DIV10K_SIG) >> 40);
    let ab_cd_ef_gh = abcd_efgh + NEG100 * (((abcd_efgh * DIV100_SIG) >> 19) & 0x7f_0000_007f);
    let a_b_c_d_e_f_g_h =
        ab_cd_ef_gh + NEG10 * (((ab_cd_ef_gh * DIV10_SIG) >> 10) & 0x000f_000f_000f_000f);
    a_b_c_d_e_f_g_h.swap_bytes()
}

/// zmij's text of `v` into `dst` from its start, and its length; `None` where `v` is
/// not of the case this handles (see the module), `dst` then unspecified.
#[inline(always)]
pub(crate) fn write_fixed(dst: &mut [u8; ROOM], v: f64) -> Option<usize> {
    let bits = v.to_bits();
    let raw_exp = ((bits >> 52) & 0x7ff) as i32;
    let bin_sig = bits & ((1 << 52) - 1);
    // Powers of two (zmij's irregular case); zero, subnormals, NaN and infinities have
    // a decimal exponent outside the table's (below).
    if bin_sig == 0 {
        return None;
    }
    let bin_sig = bin_sig | (1 << 52);
    let bin_exp = raw_exp - 1075;
    // compute_dec_exp(bin_exp, true): floor(log10(2^bin_exp)).
    let dec_exp = (bin_exp * 315_653) >> 20;
    let k = -dec_exp - 1;
    if !(0..POW10.len() as i32).contains(&k) {
        return None;
    }
    // compute_exp_shift(bin_exp, dec_exp + 1) + EXTRA_SHIFT (6).
    let pow10_bin_exp = (-(dec_exp + 1) * 217_707) >> 16;
    let shift = (bin_exp + pow10_bin_exp + 1 + 6) as u32;
    let (hi, lo) = POW10[k as usize];
    let x = bin_sig << shift;
    // umul192_hi128(hi, lo, x).
    let p = u128::from(hi) * u128::from(x);
    let p_lo = (p as u64).wrapping_add(((u128::from(lo) * u128::from(x)) >> 64) as u64);
    let p_hi = (p >> 64) as u64 + u64::from(p_lo < p as u64);
    let mut integral = p_hi >> 6;
    let fractional = (p_hi << 58) | (p_lo >> 6);
    let even = 1 - (bin_sig & 1);
    let half_ulp = (hi >> (7 - shift)) + even;
    let round_up = fractional.wrapping_add(half_ulp) < fractional;
    let round_down = half_ulp > fractional;
    integral += u64::from(round_up);
    let mut digit = ((u128::from(fractional) * 10 + ((1 << 63) + 6)) >> 64) as u64;
    if fractional == 1 << 62 {
        digit = 2; // Round 2.5 to 2.
    }
    let has_last_digit = !(round_up || round_down);
    let sig = integral;
    let extra = u32::from(sig >= 1_000_000_000_000_000);
    let out_exp = dec_exp + 15 + extra as i32;
    if !(-5..=15).contains(&out_exp) {
        return None;
    }
    // The significant digits, the first in the lowest byte: `sig`'s 16 (the first a
    // `0` when there is no extra digit, dropped) then the last digit, as `lo16` (the
    // first 16) and `b16` (a 17th).
    let bcd = u128::from(bcd8(sig / 100_000_000)) | u128::from(bcd8(sig % 100_000_000)) << 64;
    let ascii = bcd | 0x3030_3030_3030_3030_3030_3030_3030_3030;
    let last = u128::from(b'0' + digit as u8);
    // A select of two constant shifts, not a shift by a variable count and a 128-bit
    // multiplication.
    let lo16 = if extra == 0 {
        (ascii >> 8) | (last << 120)
    } else {
        ascii
    };
    let b16 = last as u8;
    // zmij's length: all digits with the last, else `sig`'s up to its last nonzero one.
    let length = if has_last_digit {
        16 + extra as usize
    } else {
        extra as usize + 15 - (bcd.leading_zeros() / 8) as usize
    };
    let negative = (bits >> 63) as usize;
    dst[0] = b'-';
    let d: &mut [u8; ROOM - 1] = (&mut dst[negative..negative + ROOM - 1]).try_into().ok()?;
    if out_exp >= 0 {
        let point = out_exp as usize + 1;
        if length <= point {
            return None; // A whole number: zmij's integer form.
        }
        // `ddd.ddd`: all digits from 0, then those after the point again one further.
        d[..16].copy_from_slice(&lo16.to_le_bytes());
        d[16] = b16;
        let tail =
            lo16.checked_shr(8 * point as u32).unwrap_or(0) | u128::from(b16) << (8 * (16 - point));
        d[point + 1..point + 17].copy_from_slice(&tail.to_le_bytes());
        d[point] = b'.';
        Some(negative + length + 1)
    } else {
        // `0.000ddd`.
        let zeros = (-out_exp - 1) as usize;
        d[..8].copy_from_slice(b"0.000000");
        d[2 + zeros..18 + zeros].copy_from_slice(&lo16.to_le_bytes());
        d[18 + zeros] = b16;
        Some(negative + 2 + zeros + length)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ours(v: f64) -> Option<String> {
        let mut dst = [0u8; ROOM];
        let n = write_fixed(&mut dst, v)?;
        Some(String::from_utf8(dst[..n].to_vec()).unwrap())
    }

    fn zmij(v: f64) -> String {
        zmij::Buffer::new().format_finite(v).to_string()
    }

    fn check(v: f64) -> Result<(), TestCaseError> {
        if let Some(text) = ours(v) {
            prop_assert_eq!(&text, &zmij(v), "{:e} ({:#x})", v, v.to_bits());
        }
        Ok(())
    }

    #[test]
    fn issue13_bcd8_is_the_decimal_digits() {
        for x in (0..100_000_000u64)
            .step_by(9_973)
            .chain([0, 1, 9, 10, 99_999_999])
        {
            let bcd = bcd8(x).to_le_bytes();
            let text: String = bcd.iter().map(|&b| char::from(b + b'0')).collect();
            assert_eq!(text, format!("{x:08}"));
        }
    }

    /// Every `x < 10⁸` (every seventh without optimization): the multiply-shift steps
    /// are exact over the whole range, not only at the sampled values above. The
    /// reference digits count up like an odometer.
    #[test]
    fn bcd8_is_exact_for_every_eight_digit_number() {
        let step = if cfg!(debug_assertions) { 7 } else { 1 };
        let mut digits = [0u8; 8];
        let mut x = 0u64;
        while x < 100_000_000 {
            assert_eq!(bcd8(x), u64::from_le_bytes(digits), "{x}");
            for _ in 0..step {
                let mut i = 7;
                loop {
                    digits[i] += 1;
                    if digits[i] < 10 || i == 0 {
                        break;
                    }
                    digits[i] = 0;
                    i -= 1;
                }
            }
            x += step;
        }
    }

    #[test]
    fn issue13_pow10_is_zmijs_exact_table() {
        // zmij's POW10_MINOR entries 0..=20 (the 64-bit significands of 10^k) and the
        // low words of the exact powers.
        assert_eq!(POW10[0], (0x8000_0000_0000_0000, 0));
        assert_eq!(POW10[1], (0xa000_0000_0000_0000, 0));
        assert_eq!(POW10[19], (0x8ac7_2304_89e8_0000, 0));
        assert_eq!(POW10[20].0, 0xad78_ebc5_ac62_0000);
    }

    #[test]
    fn issue13_fixed_takes_the_usual_numbers_and_refuses_the_rest() {
        for v in [
            0.1,
            -0.1,
            8.644389030807686,
            -179.99999999999997,
            1.5e-5,
            123456789.125,
        ] {
            assert_eq!(ours(v).as_deref(), Some(&*zmij(v)), "{v}");
        }
        for v in [
            0.0,
            -0.0,
            1.0,
            90.0,
            0.5,
            1e-7,
            1e15,
            1e300,
            5e-324,
            f64::NAN,
            f64::INFINITY,
        ] {
            assert_eq!(ours(v), None, "{v}");
        }
    }

    /// Every binary exponent of the fast writer's range (and a few beyond it each
    /// side), 4 000 significands each from a fixed generator plus the extremes of the
    /// significand field: zmij's bytes (review2; the proptest samples exponents in
    /// steps of four).
    #[test]
    fn fixed_equals_zmij_at_every_binary_exponent() {
        let mut state = 0x243f_6a88_85a3_08d3u64;
        for raw_exp in 1023 - 24..=1023 + 54u64 {
            for i in 0..4_000u64 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let sig = match i {
                    0 => 1,
                    1 => (1 << 52) - 1,
                    2 => 1 << 51,
                    _ => state & ((1 << 52) - 1),
                };
                let v = f64::from_bits(raw_exp << 52 | sig);
                check(v).unwrap();
                check(-v).unwrap();
            }
        }
    }

    proptest! {
        /// Regression (issue 13): the fixed-notation writer gives zmij's bytes for every
        /// number it takes: any bits, the magnitudes of pose records and around every
        /// power of ten of the range (a few ulps each side), whole numbers and halves.
        #[test]
        fn issue13_fixed_equals_zmij(
            bits in any::<u64>(),
            m in -1e6f64..1e6,
            k in -12i32..12,
            p in -6i32..17,
            ulps in -4i64..=4,
            w in 1i64..1_000_000_000_000_000,
        ) {
            check(f64::from_bits(bits))?;
            check(m * 10f64.powi(k))?;
            let near = f64::from_bits((10f64.powi(p).to_bits() as i64 + ulps) as u64);
            check(near)?;
            check(-near)?;
            let whole = w as f64;
            check(whole)?;
            check(whole + 0.5)?;
            check(f64::from_bits((whole.to_bits() as i64 + ulps) as u64))?;
            // Values in [1e-5, 1e15) at random bits of the significand.
            let scaled = f64::from_bits((bits & ((1 << 52) - 1)) | ((1023 + (k * 4) as i64) as u64) << 52);
            check(scaled)?;
        }
    }
}
