//! Byte-level fast paths for the two signal-matrix record forms: one pass over the
//! line, the numbers parsed in place, correctly rounded (`fast-float2`: Eisel–Lemire
//! with an exact fallback, the algorithm of `str::parse` with a faster digit scan;
//! the same `f64` for every text, `parse_f64_equals_std_parse`), no allocation.
//!
//! Each recognizes only well-formed records of the common shape and answers `None`
//! for anything else — comments, empty fields, other separators, any non-ASCII byte
//! (so a line they take is ASCII, hence UTF-8, checked or not),
//! further JSON keys, any malformed token — so that the general parser of
//! [`matrix_input`](crate::matrix_input) decides (and words the error) exactly as
//! before. A fast-path result equals the general parser's on the same line.

/// The nine numbers of a text record made of ASCII numbers separated by blanks
/// (space, tab) and/or single commas, nothing else on the line (after trimming).
#[inline]
pub(crate) fn text_record(bytes: &[u8]) -> Option<[f64; 9]> {
    let blank = |b: u8| b == b' ' || b == b'\t';
    let mut values = [0.0f64; 9];
    let mut n = 0;
    let mut i = 0;
    let mut after_comma = false;
    loop {
        while i < bytes.len() && blank(bytes[i]) {
            i += 1;
        }
        if i == bytes.len() {
            // A trailing comma is an empty field: the general parser says so.
            return (n == 9 && !after_comma).then_some(values);
        }
        if bytes[i] == b',' {
            if n == 0 || after_comma {
                return None;
            }
            after_comma = true;
            i += 1;
            continue;
        }
        let start = i;
        while i < bytes.len() {
            let b = bytes[i];
            if blank(b) || b == b',' {
                break;
            }
            // `#` (a comment), other whitespace and non-ASCII: the general parser.
            if b == b'#' || !b.is_ascii_graphic() {
                return None;
            }
            i += 1;
        }
        if n == 9 {
            return None;
        }
        values[n] = parse_f64(&bytes[start..i])?;
        n += 1;
        // Blank-separated tokens inside one comma field are fine; what matters is
        // that no comma field is empty.
        after_comma = false;
    }
}

/// The matrix of a JSON line that is exactly `{"s": [[a, b, c], [d, e, f], [g, h, i]]}`
/// (any JSON whitespace), numbers in JSON syntax.
#[inline]
pub(crate) fn json_record(bytes: &[u8]) -> Option<[f64; 9]> {
    let mut c = Cursor { bytes, i: 0 };
    c.expect(b'{')?;
    c.expect(b'"')?;
    c.raw(b's')?;
    c.raw(b'"')?;
    c.expect(b':')?;
    c.expect(b'[')?;
    let mut values = [0.0f64; 9];
    for row in 0..3 {
        if row > 0 {
            c.expect(b',')?;
        }
        c.expect(b'[')?;
        for col in 0..3 {
            if col > 0 {
                c.expect(b',')?;
            }
            values[3 * row + col] = c.number()?;
        }
        c.expect(b']')?;
    }
    c.expect(b']')?;
    c.expect(b'}')?;
    c.skip_ws();
    (c.i == c.bytes.len()).then_some(values)
}

/// Integers up to 2⁵³ are exact in an `f64`.
const MAX_EXACT_INT: u64 = 1 << 53;

/// The powers of ten that are exact in an `f64`, 10⁰ to 10²².
const EXACT_POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// Clinger's fast path: the decimal `±w·10^(−frac_digits)` correctly rounded, when
/// `w ≤ 2⁵³` (exact in an `f64`) and `frac_digits ≤ 22` (an exact power of ten), so
/// that one IEEE division rounds the exact quotient once — the same `f64` as any
/// correctly rounded parser (`str::parse`) gives; `None` outside that range. `digits`
/// is how many digits went into `w` (more than 19 may have wrapped it).
///
/// # Reference
/// W. D. Clinger, "How to read floating point numbers accurately", PLDI 1990 (the
/// exact case of §3); the same fast path opens `fast-float2` and `str::parse`.
#[inline]
fn clinger(negative: bool, w: u64, digits: usize, frac_digits: usize) -> Option<f64> {
    if digits > 19 || w > MAX_EXACT_INT || frac_digits >= EXACT_POW10.len() {
        return None;
    }
    let v = w as f64 / EXACT_POW10[frac_digits];
    Some(if negative { -v } else { v })
}

/// Fraction digits that [`eisel_lemire`] takes: 10⁻²⁷ to 10⁰ (inside the exponents for
/// which the algorithm's truncated product is never ambiguous, `−27..=55`).
const MAX_EL_FRAC_DIGITS: usize = 27;

/// `5⁻ⁿ` for `n = 0..=27` as 128-bit normalized significands (high word, low word):
/// `⌊2^b / 5ⁿ⌋ + 1` with `b = ⌈log₂ 5ⁿ⌉ + 127`, shifted into `[2¹²⁷, 2¹²⁸)` (`2¹²⁷`
/// for `n = 0`) — the entries for `q = −n` of Lemire's table (`fast-float2`'s
/// `POWER_OF_FIVE_128`, the same in `core::num::dec2flt`), recomputed exactly by
/// `tests::issue13_powers_of_five_are_lemires_table`.
#[allow(clippy::unreadable_literal)]
const POW5_NEG_128: [(u64, u64); MAX_EL_FRAC_DIGITS + 1] = [
    (0x8000_0000_0000_0000, 0x0000_0000_0000_0000),
    (0xcccc_cccc_cccc_cccc, 0xcccc_cccc_cccc_cccd),
    (0xa3d7_0a3d_70a3_d70a, 0x3d70_a3d7_0a3d_70a4),
    (0x8312_6e97_8d4f_df3b, 0x645a_1cac_0831_26ea),
    (0xd1b7_1758_e219_652b, 0xd3c3_6113_404e_a4a9),
    (0xa7c5_ac47_1b47_8423, 0x0fcf_80dc_3372_1d54),
    (0x8637_bd05_af6c_69b5, 0xa63f_9a49_c2c1_b110),
    (0xd6bf_94d5_e57a_42bc, 0x3d32_9076_0469_1b4d),
    (0xabcc_7711_8461_cefc, 0xfdc2_0d2b_36ba_7c3e),
    (0x8970_5f41_36b4_a597, 0x3168_0a88_f895_3031),
    (0xdbe6_fece_bded_d5be, 0xb573_440e_5a88_4d1c),
    (0xafeb_ff0b_cb24_aafe, 0xf78f_69a5_1539_d749),
    (0x8cbc_cc09_6f50_88cb, 0xf93f_87b7_442e_45d4),
    (0xe12e_1342_4bb4_0e13, 0x2865_a5f2_06b0_6fba),
    (0xb424_dc35_095c_d80f, 0x5384_84c1_9ef3_8c95),
    (0x901d_7cf7_3ab0_acd9, 0x0f9d_3701_4bf6_0a11),
    (0xe695_94be_c44d_e15b, 0x4c2e_be68_7989_a9b4),
    (0xb877_aa32_36a4_b449, 0x09be_feb9_fad4_87c3),
    (0x9392_ee8e_921d_5d07, 0x3aff_322e_6243_9fd0),
    (0xec1e_4a7d_b695_61a5, 0x2b31_e9e3_d06c_32e6),
    (0xbce5_0864_9211_1aea, 0x88f4_bb1c_a6bc_f585),
    (0x971d_a050_74da_7bee, 0xd3f6_fc16_ebca_5e04),
    (0xf1c9_0080_baf7_2cb1, 0x5324_c68b_12dd_6339),
    (0xc16d_9a00_9592_8a27, 0x75b7_053c_0f17_8294),
    (0x9abe_14cd_4475_3b52, 0xc492_6a96_7279_3543),
    (0xf796_87ae_d3ee_c551, 0x3a83_ddbd_83f5_2205),
    (0xc612_0625_7658_9dda, 0x9536_4afe_032a_819e),
    (0x9e74_d1b7_91e0_7e48, 0x775e_a264_cf55_347e),
];

/// The decimal `±w·10^(−frac_digits)` correctly rounded by the Eisel–Lemire algorithm
/// on the digits already accumulated (`w` of at most 19 digits, `w ≠ 0`,
/// `frac_digits ≤ 27`), the same `f64` as `str::parse` (which runs the same algorithm
/// after its own digit scan); `None` outside that range and in the rare cases the
/// algorithm cannot decide (then the full parser does).
///
/// With `w` normalized (`w·2^lz ∈ [2⁶³, 2⁶⁴)`) and `T = 5^q·2^(−t)` the table's 128-bit
/// significand, the high 64 bits of `w·T` (refined by the low word when the first
/// product's low 9 bits are all ones) hold the 53-bit significand plus three rounding
/// bits; `⌊q·log₂10⌋ = (q·217706) >> 16` gives the binary exponent. Round to
/// nearest, ties to even (exactly-halfway products only occur for `q ≥ −4`).
///
/// # Reference
/// D. Lemire, "Number parsing at a gigabyte per second", Softw. Pract. Exp. 51 (2021),
/// §§6–8; N. Mushtak, D. Lemire, "Fast number parsing without fallback", Softw. Pract.
/// Exp. 53 (2023) (no ambiguity for `q ∈ [−27, 55]`); as in `fast-float2`'s
/// `compute_float`.
#[inline(always)]
fn eisel_lemire(negative: bool, w: u64, digits: usize, frac_digits: usize) -> Option<f64> {
    const EXPLICIT_BITS: i32 = 52;
    const MINIMUM_EXPONENT: i32 = -1023;
    const INFINITE_POWER: i32 = 0x7FF;
    if digits > 19 || w == 0 || frac_digits > MAX_EL_FRAC_DIGITS {
        return None;
    }
    let q = -(frac_digits as i32);
    let lz = w.leading_zeros();
    let w = w << lz;
    let (t_hi, t_lo) = POW5_NEG_128[frac_digits];
    let first = u128::from(w) * u128::from(t_hi);
    let (mut lo, mut hi) = (first as u64, (first >> 64) as u64);
    // Precision 52 + 3 bits: refine with the low word when the rest is all ones.
    const MASK: u64 = u64::MAX >> (EXPLICIT_BITS + 3);
    if hi & MASK == MASK {
        let second_hi = ((u128::from(w) * u128::from(t_lo)) >> 64) as u64;
        lo = lo.wrapping_add(second_hi);
        if second_hi > lo {
            hi += 1;
        }
    }
    let upperbit = (hi >> 63) as i32;
    let shift = upperbit + 64 - EXPLICIT_BITS - 3;
    let mut mantissa = hi >> shift;
    let mut power2 =
        ((q.wrapping_mul(152_170 + 65_536) >> 16) + 63) + upperbit - lz as i32 - MINIMUM_EXPONENT;
    if power2 <= 0 {
        // Subnormal: not reachable from 10⁻²⁷; the full parser decides.
        return None;
    }
    if lo <= 1 && q >= -4 && mantissa & 3 == 1 && (mantissa << shift) == hi {
        // Exactly halfway: round to even.
        mantissa &= !1;
    }
    mantissa += mantissa & 1;
    mantissa >>= 1;
    if mantissa >= 2 << EXPLICIT_BITS {
        mantissa = 1 << EXPLICIT_BITS;
        power2 += 1;
    }
    mantissa &= !(1 << EXPLICIT_BITS);
    if power2 >= INFINITE_POWER {
        return None;
    }
    let bits = mantissa | (power2 as u64) << EXPLICIT_BITS | u64::from(negative) << 63;
    Some(f64::from_bits(bits))
}

/// The top bit of every byte of `x` (little-endian) that is not an ASCII digit, exact
/// up to and including the lowest such byte (above it a borrow or carry may flag a
/// digit too); zero when all eight are digits.
///
/// # Reference
/// D. Lemire, "Number parsing at a gigabyte per second", Softw. Pract. Exp. 51 (2021),
/// §5 (SWAR digit check and conversion; as in `fast-float2`'s `parse_8digits`).
#[inline]
fn non_digit_bytes(x: u64) -> u64 {
    // A byte below `0` borrows into its top bit, one above `9` carries into it.
    let above = x.wrapping_add(0x4646_4646_4646_4646);
    let below = x.wrapping_sub(0x3030_3030_3030_3030);
    (above | below) & 0x8080_8080_8080_8080
}

/// The value of eight ASCII digits in `x` (first digit in the lowest byte), in three
/// multiplications ([`non_digit_bytes`]'s reference).
#[inline]
fn eight_digits_value(x: u64) -> u64 {
    const MASK: u64 = 0x0000_00FF_0000_00FF;
    const MUL1: u64 = 100 + (1_000_000 << 32);
    const MUL2: u64 = 1 + (10_000 << 32);
    let v = x.wrapping_sub(0x3030_3030_3030_3030);
    let v = v.wrapping_mul(10).wrapping_add(v >> 8);
    (v & MASK)
        .wrapping_mul(MUL1)
        .wrapping_add(((v >> 16) & MASK).wrapping_mul(MUL2))
        >> 32
}

/// `10^k` for `k` digits of a partial chunk, 10⁰ to 10⁷.
const POW10_U64: [u64; 8] = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000];

/// Digits from `bytes[*i..]` accumulated into `w` (wrapping: the caller counts them),
/// eight bytes at a time while eight bytes follow; returns how many.
///
/// A chunk of eight bytes whose first `k < 8` bytes are digits gives those `k` at
/// once: the lowest flagged byte of the SWAR check is exactly the first non-digit
/// (digit bytes below it neither borrow nor carry), and the `k` digits shifted to the
/// top with `'0'` bytes under them are an eight-digit number of value `d₁…d_k`.
/// Only the last bytes of the text (fewer than eight left) go one at a time.
#[inline]
fn accumulate_digits(bytes: &[u8], i: &mut usize, w: &mut u64) -> usize {
    let start = *i;
    while let Some(Ok(chunk)) = bytes.get(*i..*i + 8).map(<[u8; 8]>::try_from) {
        let x = u64::from_le_bytes(chunk);
        let flagged = non_digit_bytes(x);
        if flagged == 0 {
            *w = w
                .wrapping_mul(100_000_000)
                .wrapping_add(eight_digits_value(x));
            *i += 8;
            continue;
        }
        let k = (flagged.trailing_zeros() / 8) as usize;
        if k > 0 {
            let shift = 64 - 8 * k as u32;
            let padded = (x << shift) | (0x3030_3030_3030_3030 >> (8 * k as u32));
            *w = w
                .wrapping_mul(POW10_U64[k])
                .wrapping_add(eight_digits_value(padded));
            *i += k;
        }
        return *i - start;
    }
    while let Some(&b) = bytes.get(*i) {
        let d = b.wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        *w = w.wrapping_mul(10).wrapping_add(u64::from(d));
        *i += 1;
    }
    *i - start
}

/// The eight bytes of `bytes` from `at`, zero bytes past its end (zero is no digit, so
/// the SWAR digit check stops there); `None` only when the slice is shorter than eight
/// bytes or `at` is past its end. Near the end it is the slice's last eight bytes
/// shifted down, not a byte-by-byte copy.
#[inline(always)]
fn load8(bytes: &[u8], at: usize) -> Option<u64> {
    if let Some(Ok(chunk)) = bytes.get(at..at.wrapping_add(8)).map(<[u8; 8]>::try_from) {
        return Some(u64::from_le_bytes(chunk));
    }
    let len = bytes.len();
    let last: [u8; 8] = bytes.get(len.checked_sub(8)?..)?.try_into().ok()?;
    let beyond = (at.checked_add(8)? - len).min(8) as u32;
    (at <= len).then(|| {
        u64::from_le_bytes(last)
            .checked_shr(8 * beyond)
            .unwrap_or(0)
    })
}

/// The value of the first `k` (1..=8) bytes of `x`, all ASCII digits: shifted to the top
/// with `'0'` bytes under them, an eight-digit number ([`accumulate_digits`]' method).
#[inline(always)]
fn first_digits_value(x: u64, k: usize) -> u64 {
    let shift = 8 * k as u32;
    let padded = (x << (64 - shift)) | (0x3030_3030_3030_3030 >> 8 >> (shift - 8));
    eight_digits_value(padded)
}

/// The usual number of a matrix record in one straight pass: `-?d+.d+` with 1–7
/// integer digits (no leading zero but `0` itself) and 1–15 fraction digits, at most 19
/// digits in all, no exponent, that [`clinger`] or [`eisel_lemire`] takes; its value and
/// where it ends. Three eight-byte loads at fixed places (the integer digits, the first
/// eight fraction digits, the rest) instead of a digit loop, one check of the slice's
/// length each. `None` for anything else, which the caller then parses as before: the
/// same value for every text this takes (`tests::usual_numbers_equal_std_parse`).
#[inline(always)]
fn usual_number(bytes: &[u8], start: usize) -> Option<(f64, usize)> {
    let negative = bytes.get(start) == Some(&b'-');
    let i = start + usize::from(negative);
    let x0 = load8(bytes, i)?;
    let int_digits = (non_digit_bytes(x0).trailing_zeros() / 8) as usize;
    let point = x0.checked_shr(8 * int_digits as u32).unwrap_or(0) as u8;
    if !(1..8).contains(&int_digits) || point != b'.' || (int_digits > 1 && x0 as u8 == b'0') {
        return None;
    }
    let int_value = first_digits_value(x0, int_digits);
    let frac_start = i + int_digits + 1;
    let x1 = load8(bytes, frac_start)?;
    let flagged1 = non_digit_bytes(x1);
    let (w, frac_digits) = if flagged1 != 0 {
        let k = (flagged1.trailing_zeros() / 8) as usize;
        if k == 0 {
            return None;
        }
        let w = int_value * POW10_U64[k] + first_digits_value(x1, k);
        (w, k)
    } else {
        let x2 = load8(bytes, frac_start + 8)?;
        let k = (non_digit_bytes(x2).trailing_zeros() / 8) as usize;
        if k == 8 || int_digits + 8 + k > 19 {
            return None;
        }
        let w = int_value * 100_000_000 + eight_digits_value(x1);
        let w = if k == 0 {
            w
        } else {
            w.wrapping_mul(POW10_U64[k])
                .wrapping_add(first_digits_value(x2, k))
        };
        (w, 8 + k)
    };
    let end = frac_start + frac_digits;
    if let Some(b'e' | b'E') = bytes.get(end) {
        return None;
    }
    let digits = int_digits + frac_digits;
    if let Some(v) = clinger(negative, w, digits, frac_digits) {
        return Some((v, end));
    }
    Some((eisel_lemire(negative, w, digits, frac_digits)?, end))
}

/// A token of the plain form `[+-]?digits[.digits]` (no exponent) that [`clinger`] or
/// [`eisel_lemire`] takes; `None` for any other token (left to the full parser).
#[inline]
fn plain_decimal(token: &[u8]) -> Option<f64> {
    if let Some((v, end)) = usual_number(token, 0)
        && end == token.len()
    {
        return Some(v);
    }
    let (negative, mut i) = match token.first() {
        Some(b'-') => (true, 1),
        Some(b'+') => (false, 1),
        _ => (false, 0),
    };
    let mut w = 0u64;
    let int_digits = accumulate_digits(token, &mut i, &mut w);
    let mut frac_digits = 0;
    if token.get(i) == Some(&b'.') {
        i += 1;
        frac_digits = accumulate_digits(token, &mut i, &mut w);
    }
    let digits = int_digits + frac_digits;
    if digits == 0 || i != token.len() {
        return None;
    }
    clinger(negative, w, digits, frac_digits)
        .or_else(|| eisel_lemire(negative, w, digits, frac_digits))
}

/// The number that is all of `token`, with Rust's `str::parse::<f64>` syntax and value.
#[inline]
fn parse_f64(token: &[u8]) -> Option<f64> {
    plain_decimal(token).or_else(|| parse_f64_full(token))
}

/// [`parse_f64`] without the plain-decimal fast path.
#[inline]
fn parse_f64_full(token: &[u8]) -> Option<f64> {
    match fast_float2::parse_partial::<f64, _>(token) {
        // fast-float2 also takes `infinity`/`nan` spellings std may not: only plain
        // numbers here; anything else (and a partial match) goes to `str::parse`.
        Ok((v, n)) if n == token.len() && v.is_finite() => Some(v),
        _ => std::str::from_utf8(token).ok()?.parse().ok(),
    }
}

struct Cursor<'a> {
    bytes: &'a [u8],
    i: usize,
}

impl Cursor<'_> {
    #[inline]
    fn skip_ws(&mut self) {
        while let Some(b' ' | b'\t' | b'\n' | b'\r') = self.bytes.get(self.i) {
            self.i += 1;
        }
    }

    /// `b` after optional whitespace (looked for first without any: the usual line).
    #[inline]
    fn expect(&mut self, b: u8) -> Option<()> {
        if self.raw(b).is_some() {
            return Some(());
        }
        self.skip_ws();
        self.raw(b)
    }

    /// `b` right here.
    #[inline]
    fn raw(&mut self, b: u8) -> Option<()> {
        (self.bytes.get(self.i) == Some(&b)).then(|| self.i += 1)
    }

    #[inline]
    fn digits(&mut self) -> usize {
        let start = self.i;
        while self.bytes.get(self.i).is_some_and(u8::is_ascii_digit) {
            self.i += 1;
        }
        self.i - start
    }

    /// A JSON number: `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`, its digits
    /// accumulated in the same pass that checks the syntax: a number without exponent
    /// that [`clinger`] or [`eisel_lemire`] takes is done there, any other goes to the
    /// full parser.
    #[inline]
    fn number(&mut self) -> Option<f64> {
        self.skip_ws();
        if let Some((v, end)) = usual_number(self.bytes, self.i) {
            self.i = end;
            return Some(v);
        }
        let start = self.i;
        let negative = self.raw(b'-').is_some();
        let mut w = 0u64;
        let mut digits = match self.bytes.get(self.i) {
            Some(b'0') => {
                self.i += 1;
                1
            }
            Some(b'1'..=b'9') => accumulate_digits(self.bytes, &mut self.i, &mut w),
            _ => return None,
        };
        let mut frac_digits = 0;
        if self.raw(b'.').is_some() {
            frac_digits = accumulate_digits(self.bytes, &mut self.i, &mut w);
            if frac_digits == 0 {
                return None;
            }
            digits += frac_digits;
        }
        if let Some(b'e' | b'E') = self.bytes.get(self.i) {
            self.i += 1;
            if let Some(b'+' | b'-') = self.bytes.get(self.i) {
                self.i += 1;
            }
            if self.digits() == 0 {
                return None;
            }
        } else if let Some(v) = clinger(negative, w, digits, frac_digits)
            .or_else(|| eisel_lemire(negative, w, digits, frac_digits))
        {
            return Some(v);
        }
        let v = parse_f64_full(&self.bytes[start..self.i])?;
        // serde_json refuses numbers beyond f64 ("number out of range"): so do we.
        v.is_finite().then_some(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The fast parser gives `str::parse`'s answer: any f64's shortest texts, and
        /// random digit strings with exponents (ties and near-ties).
        #[test]
        fn parse_f64_equals_std_parse(
            bits in any::<u64>(),
            int in "[+-]?[0-9]{0,20}",
            frac in proptest::option::of("[0-9]{0,20}"),
            exp in proptest::option::of("[eE][+-]?[0-9]{1,3}"),
            junk in "(|inf|nan|NaN|infinity|x|\\.|e)",
        ) {
            let v = f64::from_bits(bits);
            let mut texts = vec![format!("{v}"), format!("{v:e}"), format!("{v:?}")];
            let mut t = int.clone();
            if let Some(f) = &frac { t.push('.'); t.push_str(f); }
            if let Some(e) = &exp { t.push_str(e); }
            texts.push(t.clone());
            t.push_str(&junk);
            texts.push(t);
            texts.push(junk.clone());
            for text in texts {
                let std = text.parse::<f64>().ok();
                let ours = parse_f64(text.as_bytes());
                prop_assert_eq!(ours.map(f64::to_bits), std.map(f64::to_bits), "{}", text);
            }
        }
    }

    proptest! {
        /// Regression (issue 13): the one-pass JSON number (digits accumulated while
        /// the syntax is checked, Clinger's exact case done there) gives `str::parse`'s
        /// bits for any f64's JSON text (serde_json's, as emtrack writes it) and for
        /// random JSON digit strings (up to 24 digits, leading zeros in the fraction,
        /// 2⁵³ ± a few, with and without an exponent).
        #[test]
        fn issue13_one_pass_json_numbers_equal_std_parse(
            bits in any::<u64>(),
            int in "-?(0|[1-9][0-9]{0,11})",
            frac in proptest::option::of("[0-9]{1,12}"),
            exp in proptest::option::of("[eE][+-]?[0-9]{1,3}"),
            near in 0u64..64,
        ) {
            let v = f64::from_bits(bits);
            let mut texts = Vec::new();
            if v.is_finite() {
                texts.push(serde_json::to_string(&v).unwrap());
            }
            let mut t = int.clone();
            if let Some(f) = &frac { t.push('.'); t.push_str(f); }
            texts.push(t.clone());
            if let Some(e) = &exp { t.push_str(e); }
            texts.push(t);
            let big = (1u64 << 53) - 32 + near;
            texts.push(format!("{big}"));
            texts.push(format!("-{}.{}", big / 1000, big % 1000));
            texts.push(format!("0.000{big}"));
            for text in texts {
                let line = format!("{{\"s\":[[{text},1,2],[3,4,5],[6,7,{text}]]}}");
                let std = text.parse::<f64>().ok().filter(|x| x.is_finite());
                let ours = json_record(line.as_bytes());
                prop_assert_eq!(ours.map(|m| m[0].to_bits()), std.map(f64::to_bits), "{}", text);
                prop_assert_eq!(ours.map(|m| m[8].to_bits()), std.map(f64::to_bits), "{}", text);
            }
        }
    }

    proptest! {
        /// The straight-line pass over the usual number: whatever it takes is
        /// `str::parse`'s bits for the text it says it read, and that text is the whole
        /// number (what follows is no digit, point or exponent); the shapes around its
        /// limits (7/8 integer digits, 15/16 fraction digits, 19/20 digits, leading
        /// zeros), at the start, middle and end of a line (the zero-filled loads; a
        /// slice under eight bytes is left to the digit loop).
        #[test]
        fn usual_numbers_equal_std_parse(
            sign in "-?",
            int in "[0-9]{0,9}",
            frac in "[0-9]{0,18}",
            point in any::<bool>(),
            tail in "(|,|]]}|e5|E-3|x| |\\.\\.)",
            lead in 0usize..3,
        ) {
            let number = if point { format!("{sign}{int}.{frac}") } else { format!("{sign}{int}{frac}") };
            let text = format!("{}{number}{tail}", "[".repeat(lead));
            let bytes = text.as_bytes();
            if let Some((v, end)) = usual_number(bytes, lead) {
                let read = &text[lead..end];
                prop_assert_eq!(read, &number, "{}", text);
                prop_assert!(!tail.starts_with(|c: char| c.is_ascii_digit() || c == 'e' || c == 'E'));
                let std = read.parse::<f64>().unwrap();
                prop_assert_eq!(v.to_bits(), std.to_bits(), "{}", text);
            }
            // The whole token and the JSON line: the fast paths' answer is std's.
            let std = number.parse::<f64>().ok();
            prop_assert_eq!(parse_f64(number.as_bytes()).map(f64::to_bits), std.map(f64::to_bits), "{}", number);
        }
    }

    #[test]
    fn usual_number_takes_the_record_shapes() {
        for (text, n) in [
            ("14048.64920970058", 17),
            ("-8.600049645465317,", 18),
            ("0.5]]}  ", 3),
            ("-0.0]]}  ", 4),
            ("1234567.123456789012", 20),
            ("9.1,1,2,3", 3),
        ] {
            let (v, end) = usual_number(text.as_bytes(), 0).unwrap_or_else(|| panic!("{text}"));
            assert_eq!(end, n, "{text}");
            assert_eq!(
                v.to_bits(),
                text[..n].parse::<f64>().unwrap().to_bits(),
                "{text}"
            );
        }
        for text in [
            "12345678.5",
            // At least eight bytes, so that the shape checks (not the length) refuse.
            "01.5,1,2,3",
            "1.,1,2,3,4",
            "1.5e3,1,2",
            "1234.5E1,2",
            ".5,1,2,3,4",
            "+1.5,2,3,4",
            "1,2,3,4,5,6",
            "01.5",
            "1.",
            "1.5e3",
            ".5",
            "+1.5",
            "1",
            "1.1234567890123456",
            "12345.123456789012345",
            "-",
            "",
            "1.5E1",
        ] {
            assert_eq!(usual_number(text.as_bytes(), 0), None, "{text}");
        }
    }

    proptest! {
        /// The eight-at-a-time digit loop gives the byte-by-byte loop's value, count
        /// and end, whatever follows the digits (any byte, the end of the text).
        #[test]
        fn issue13_eight_digits_at_a_time_equal_one_at_a_time(
            digits in "[0-9]{0,40}",
            tail in prop::collection::vec(any::<u8>(), 0..10),
            skip in 0usize..3,
        ) {
            let mut text = digits.into_bytes();
            text.extend_from_slice(&tail);
            let start = skip.min(text.len());
            let (mut i, mut w) = (start, 0u64);
            let n = accumulate_digits(&text, &mut i, &mut w);
            let (mut j, mut v) = (start, 0u64);
            while let Some(&b) = text.get(j) {
                if !b.is_ascii_digit() {
                    break;
                }
                v = v.wrapping_mul(10).wrapping_add(u64::from(b - b'0'));
                j += 1;
            }
            prop_assert_eq!((n, i, w), (j - start, j, v));
        }
    }

    /// `⌊2^b / 5ⁿ⌋ + 1` (`b = ⌈log₂ 5ⁿ⌉ + 127`) normalized into `[2¹²⁷, 2¹²⁸)`, by long
    /// division one bit at a time (an independent computation of Lemire's entries).
    fn pow5_neg_128_exact(n: u32) -> u128 {
        let d = 5u128.pow(n);
        if n == 0 {
            return 1 << 127;
        }
        let z = 128 - (d - 1).leading_zeros(); // ⌈log₂ d⌉
        let b = z + 127;
        let (mut quotient, mut remainder) = (0u128, 0u128);
        for bit in (0..=b).rev() {
            remainder = (remainder << 1) | u128::from(bit == b);
            quotient <<= 1;
            if remainder >= d {
                remainder -= d;
                quotient |= 1;
            }
        }
        let mut t = quotient + 1;
        while t < 1 << 127 {
            t <<= 1;
        }
        t
    }

    /// Regression (issue 13): the copied table of powers of five is Lemire's, entry by
    /// entry.
    #[test]
    fn issue13_powers_of_five_are_lemires_table() {
        for (n, &(hi, lo)) in POW5_NEG_128.iter().enumerate() {
            let t = pow5_neg_128_exact(n as u32);
            assert_eq!((hi, lo), ((t >> 64) as u64, t as u64), "5^-{n}");
        }
    }

    proptest! {
        /// Regression (issue 13): numbers of 17–19 significant digits (beyond Clinger's
        /// 2⁵³), which the Eisel–Lemire step takes on the digits already accumulated,
        /// give `str::parse`'s bits: any u64's digits with the point anywhere (and
        /// leading zeros after it, up to 27 fraction digits), exact halfway points
        /// between two doubles above 2⁵², in the plain text token and in the JSON line.
        #[test]
        fn issue13_eisel_lemire_equals_std_parse(
            w in any::<u64>(),
            small in 1u64..(1 << 53),
            point in 0usize..21,
            zeros in 0usize..10,
            negative in any::<bool>(),
            n in (1u64 << 52)..(1u64 << 63),
        ) {
            let mut texts = Vec::new();
            for w in [w, w >> 4, w >> 8, (1u64 << 53) + small, small * 1000 + 7] {
                let digits = w.to_string();
                let p = point.min(digits.len());
                let (int, frac) = digits.split_at(digits.len() - p);
                let int = if int.is_empty() { "0" } else { int };
                let sign = if negative { "-" } else { "" };
                if frac.is_empty() {
                    texts.push(format!("{sign}{int}"));
                } else {
                    texts.push(format!("{sign}{int}.{frac}"));
                }
                texts.push(format!("{sign}0.{}{digits}", "0".repeat(zeros)));
                texts.push(format!("{sign}{digits}"));
            }
            // The exact midpoint of `m` and the next double, and its neighbours.
            let m = n as f64;
            let twice = 2 * u128::from(m as u64) + u128::from((m.next_up() - m) as u64);
            let mid = if twice % 2 == 0 {
                format!("{}", twice / 2)
            } else {
                format!("{}.5", twice / 2)
            };
            texts.push(mid.clone());
            texts.push(format!("{mid}1"));
            texts.push(format!("{}", twice / 2 + 1));
            for text in texts {
                let std = text.parse::<f64>().ok();
                let ours = parse_f64(text.as_bytes());
                prop_assert_eq!(ours.map(f64::to_bits), std.map(f64::to_bits), "{}", text);
                let line = format!("{{\"s\":[[{text},1,2],[3,4,5],[6,7,{text}]]}}");
                let json = json_record(line.as_bytes());
                prop_assert_eq!(json.map(|m| m[0].to_bits()), std.map(f64::to_bits), "{}", text);
                prop_assert_eq!(json.map(|m| m[8].to_bits()), std.map(f64::to_bits), "{}", text);
            }
        }
    }

    #[test]
    fn fast_paths_take_the_common_shapes_and_leave_the_rest() {
        let nine = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0];
        for ok in [
            "1 2 3 4 5 6 7 8 9",
            "1,2,3,4,5,6,7,8,9",
            "1 2 3, 4 5 6 ,7\t8 9",
            " 1.0 2e0 +3 4 5 6 7 8 9 ",
        ] {
            assert_eq!(text_record(ok.as_bytes()), Some(nine), "{ok}");
        }
        for other in [
            "1 2 3 4 5 6 7 8",
            "1 2 3 4 5 6 7 8 9 10",
            "1,,2,3,4,5,6,7,8,9",
            ",1,2,3,4,5,6,7,8,9",
            "1,2,3,4,5,6,7,8,9,",
            "1 2 3 4 5 6 7 8 9 # c",
            "1 2 x 4 5 6 7 8 9",
            "1\u{a0}2 3 4 5 6 7 8 9",
            "",
        ] {
            assert_eq!(text_record(other.as_bytes()), None, "{other}");
        }
        for ok in [
            r#"{"s":[[1,2,3],[4,5,6],[7,8,9]]}"#,
            r#" { "s" : [ [1.0, 2e0, 3E+0], [4, 5, 6], [7, 8, 9.0] ] } "#,
        ] {
            assert_eq!(json_record(ok.as_bytes()), Some(nine), "{ok}");
        }
        for other in [
            r#"{"s":[[1,2,3],[4,5,6],[7,8,9]], "t_s": 1}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8]]}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8,+9]]}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8,09]]}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8,1.]]}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8,1e999]]}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8,NaN]]}"#,
            r#"{"s":[[1,2,3],[4,5,6],[7,8,9]]} x"#,
            r#"{"t":[[1,2,3],[4,5,6],[7,8,9]]}"#,
        ] {
            assert_eq!(json_record(other.as_bytes()), None, "{other}");
        }
    }
}
