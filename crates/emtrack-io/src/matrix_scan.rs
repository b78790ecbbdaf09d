//! Byte-level fast paths for the two signal-matrix record forms: one pass over the
//! line, the numbers parsed in place, correctly rounded (`fast-float2`: Eisel–Lemire
//! with an exact fallback, the algorithm of `str::parse` with a faster digit scan;
//! the same `f64` for every text, `parse_f64_equals_std_parse`), no allocation.
//!
//! Each recognizes only well-formed records of the common shape and answers `None`
//! for anything else — comments, empty fields, other separators, non-ASCII bytes,
//! further JSON keys, any malformed token — so that the general parser of
//! [`matrix_input`](crate::matrix_input) decides (and words the error) exactly as
//! before. A fast-path result equals the general parser's on the same line.

/// The nine numbers of a text record made of ASCII numbers separated by blanks
/// (space, tab) and/or single commas, nothing else on the line (after trimming).
#[inline]
pub(crate) fn text_record(line: &str) -> Option<[f64; 9]> {
    let bytes = line.as_bytes();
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
pub(crate) fn json_record(line: &str) -> Option<[f64; 9]> {
    let mut c = Cursor {
        bytes: line.as_bytes(),
        i: 0,
    };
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

/// Whether the eight bytes of `x` (little-endian) are all ASCII digits.
///
/// # Reference
/// D. Lemire, "Number parsing at a gigabyte per second", Softw. Pract. Exp. 51 (2021),
/// §5 (SWAR digit check and conversion; as in `fast-float2`'s `parse_8digits`).
#[inline]
fn is_eight_digits(x: u64) -> bool {
    // A byte below `0` borrows into its top bit, one above `9` carries into it.
    let above = x.wrapping_add(0x4646_4646_4646_4646);
    let below = x.wrapping_sub(0x3030_3030_3030_3030);
    (above | below) & 0x8080_8080_8080_8080 == 0
}

/// The value of eight ASCII digits in `x` (first digit in the lowest byte), in three
/// multiplications ([`is_eight_digits`]'s reference).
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

/// Digits from `bytes[*i..]` accumulated into `w` (wrapping: the caller counts them),
/// eight at a time while eight follow; returns how many.
#[inline]
fn accumulate_digits(bytes: &[u8], i: &mut usize, w: &mut u64) -> usize {
    let start = *i;
    while let Some(Ok(chunk)) = bytes.get(*i..*i + 8).map(<[u8; 8]>::try_from) {
        let x = u64::from_le_bytes(chunk);
        if !is_eight_digits(x) {
            break;
        }
        *w = w
            .wrapping_mul(100_000_000)
            .wrapping_add(eight_digits_value(x));
        *i += 8;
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

/// A token of the plain form `[+-]?digits[.digits]` (no exponent) that [`clinger`]
/// takes; `None` for any other token (left to the full parser).
#[inline]
fn plain_decimal(token: &[u8]) -> Option<f64> {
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

    /// `b` after optional whitespace.
    #[inline]
    fn expect(&mut self, b: u8) -> Option<()> {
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
    /// that [`clinger`] takes is done there, any other goes to the full parser.
    #[inline]
    fn number(&mut self) -> Option<f64> {
        self.skip_ws();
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
        } else if let Some(v) = clinger(negative, w, digits, frac_digits) {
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
                let ours = json_record(&line);
                prop_assert_eq!(ours.map(|m| m[0].to_bits()), std.map(f64::to_bits), "{}", text);
                prop_assert_eq!(ours.map(|m| m[8].to_bits()), std.map(f64::to_bits), "{}", text);
            }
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

    #[test]
    fn fast_paths_take_the_common_shapes_and_leave_the_rest() {
        let nine = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0];
        for ok in [
            "1 2 3 4 5 6 7 8 9",
            "1,2,3,4,5,6,7,8,9",
            "1 2 3, 4 5 6 ,7\t8 9",
            " 1.0 2e0 +3 4 5 6 7 8 9 ",
        ] {
            assert_eq!(text_record(ok), Some(nine), "{ok}");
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
            assert_eq!(text_record(other), None, "{other}");
        }
        for ok in [
            r#"{"s":[[1,2,3],[4,5,6],[7,8,9]]}"#,
            r#" { "s" : [ [1.0, 2e0, 3E+0], [4, 5, 6], [7, 8, 9.0] ] } "#,
        ] {
            assert_eq!(json_record(ok), Some(nine), "{ok}");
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
            assert_eq!(json_record(other), None, "{other}");
        }
    }
}
