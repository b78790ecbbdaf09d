//! Numbers written straight into an output buffer, without a `String` per field.
//!
//! Both forms are the *shortest* decimal that parses back to the same `f64`
//! (round-trip exact); they differ only in notation:
//! * [`push_json`]: serde_json's own form (its formatter, `zmij`: `0.3`, `1.0`, `1e-16`;
//!   `null` for NaN and infinities), so the JSON lines are byte for byte what
//!   `serde_json::to_writer` wrote before;
//! * [`push_display`]: Rust's `{}` form (`0.3`, `1`, `0.0000000000000001`, `NaN`, `inf`),
//!   what the CSV output has always had, rebuilt from the same shortest digits. One
//!   difference: when the exact binary value lies exactly halfway between two shortest
//!   decimals (common for magnitudes of about 10¹³ and more, rare below, with a short binary
//!   fraction, e.g. `182314872956182.125`), this takes the even
//!   last digit (`…182.12`) where `{}` takes the upper one (`…182.13`); both parse
//!   back to the same `f64`.

/// `v` as serde_json writes it.
#[inline]
pub fn push_json(out: &mut Vec<u8>, v: f64) {
    if v.is_finite() {
        out.extend_from_slice(zmij::Buffer::new().format_finite(v).as_bytes());
    } else {
        out.extend_from_slice(b"null");
    }
}

/// An unsigned integer in decimal.
#[inline]
pub fn push_u64(out: &mut Vec<u8>, v: u64) {
    out.extend_from_slice(itoa::Buffer::new().format(v).as_bytes());
}

/// `v` as `format!("{v}")` writes it: the shortest round-trip digits in plain decimal
/// notation, never an exponent.
///
/// When zmij's text has no exponent (the usual case: magnitudes of about 10⁻⁵ to
/// 10¹⁶) it is already `{}`'s text but for the `.0` of a whole number (`1.0` → `1`),
/// so it is appended as is; only an exponent form (`1e-16`) is rebuilt digit by digit
/// ([`push_plain_from_exponent`]).
#[inline(always)]
pub fn push_display(out: &mut Vec<u8>, v: f64) {
    if !v.is_finite() {
        out.extend_from_slice(if v.is_nan() {
            b"NaN"
        } else if v > 0.0 {
            b"inf"
        } else {
            b"-inf"
        });
        return;
    }
    let mut buffer = zmij::Buffer::new();
    let text = buffer.format_finite(v).as_bytes();
    // zmij writes plain decimals for decimal exponents −5..=15, so certainly inside
    // [10⁻⁴, 10¹⁴); the byte scan is only for the magnitudes outside.
    if (1e-4..1e14).contains(&v.abs()) {
        // Here zmij's text ends in `.0` exactly when `v` is whole (below 2⁵³ a whole
        // `f64`'s shortest digits are its integer's; a fraction's are never all
        // zeros). Decided from the value, not by reading back the two bytes zmij has
        // just stored (`strip_suffix`): the copy's length then waited for a load of
        // bytes still in the store buffer, which cost the CSV `solve` ~7 % of its time
        // (docs/design.md, "End to end, sixth pass").
        let whole = (v as i64) as f64 == v;
        out.extend_from_slice(&text[..text.len() - 2 * usize::from(whole)]);
        return;
    }
    if !text.iter().any(|&b| b == b'e' || b == b'E') {
        out.extend_from_slice(text.strip_suffix(b".0").unwrap_or(text));
        return;
    }
    push_plain_from_exponent(out, text);
}

/// zmij's text of a finite number (any notation) rewritten in plain decimal notation:
/// the digits, the point moved by the exponent, leading and trailing zeros dropped.
fn push_plain_from_exponent(out: &mut Vec<u8>, text: &[u8]) {
    let (negative, text) = match text.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, text),
    };
    if let Some((lead, fraction, exponent)) = small_exponent_form(text) {
        // `d.ddde-k` = `0.` + (k − 1) zeros + `dddd`.
        if negative {
            out.push(b'-');
        }
        out.extend_from_slice(b"0.");
        out.extend(core::iter::repeat_n(b'0', (-exponent - 1) as usize));
        out.push(lead);
        out.extend_from_slice(fraction);
        return;
    }
    push_plain_general(out, negative, text);
}

/// [`push_plain_from_exponent`] for any shape of zmij's text (sign already taken off).
fn push_plain_general(out: &mut Vec<u8>, negative: bool, text: &[u8]) {
    let (mantissa, exponent) = match text.iter().position(|&b| b == b'e' || b == b'E') {
        Some(i) => (&text[..i], parse_exponent(&text[i + 1..])),
        None => (text, 0),
    };
    // The significant digits (no point) and the point's place after `digits[0]`-start.
    let mut digits = [0u8; 32];
    let mut n = 0;
    let mut point = None;
    for &b in mantissa {
        if b == b'.' {
            point = Some(n as i32);
        } else if n < digits.len() {
            digits[n] = b;
            n += 1;
        }
    }
    let mut point = point.unwrap_or(n as i32) + exponent;
    let mut digits = &digits[..n];
    while let Some((b'0', rest)) = digits.split_first() {
        digits = rest;
        point -= 1;
    }
    while let Some((b'0', rest)) = digits.split_last() {
        digits = rest;
    }
    if negative {
        out.push(b'-');
    }
    if digits.is_empty() {
        out.push(b'0');
        return;
    }
    let len = digits.len() as i32;
    if point <= 0 {
        out.extend_from_slice(b"0.");
        out.extend(core::iter::repeat_n(b'0', (-point) as usize));
        out.extend_from_slice(digits);
    } else if point >= len {
        out.extend_from_slice(digits);
        out.extend(core::iter::repeat_n(b'0', (point - len) as usize));
    } else {
        out.extend_from_slice(&digits[..point as usize]);
        out.push(b'.');
        out.extend_from_slice(&digits[point as usize..]);
    }
}

/// zmij's usual form of a small number, `d[.ddd]e-k` (one nonzero digit, a fraction
/// without a trailing zero, a negative exponent): its lead digit, fraction digits and
/// exponent; `None` for any other shape (which the general rebuild handles).
fn small_exponent_form(text: &[u8]) -> Option<(u8, &[u8], i32)> {
    let e = text.iter().position(|&b| b == b'e')?;
    let (mantissa, exponent_text) = (&text[..e], &text[e + 1..]);
    let (&lead, fraction) = match mantissa {
        [d] => (d, &[][..]),
        [d, b'.', rest @ ..] if !rest.is_empty() => (d, rest),
        _ => return None,
    };
    let digits_ok = matches!(lead, b'1'..=b'9')
        && fraction.iter().all(u8::is_ascii_digit)
        && fraction.last() != Some(&b'0');
    let exponent_ok = matches!(exponent_text, [b'-', rest @ ..]
        if (1..=3).contains(&rest.len()) && rest.iter().all(u8::is_ascii_digit));
    (digits_ok && exponent_ok).then(|| (lead, fraction, parse_exponent(exponent_text)))
}

fn parse_exponent(text: &[u8]) -> i32 {
    let (sign, digits) = match text.split_first() {
        Some((b'-', rest)) => (-1, rest),
        Some((b'+', rest)) => (1, rest),
        _ => (1, text),
    };
    sign * digits
        .iter()
        .fold(0i32, |e, &d| e * 10 + i32::from(d.wrapping_sub(b'0')))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn display(v: f64) -> String {
        let mut out = Vec::new();
        push_display(&mut out, v);
        String::from_utf8(out).unwrap()
    }

    fn json(v: f64) -> String {
        let mut out = Vec::new();
        push_json(&mut out, v);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn display_matches_std_on_the_edges() {
        for v in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.3,
            1e-16,
            1.5e-7,
            123.0,
            1e13,
            99_999_999_999_999.0,
            -4_503_599_627_370_496.0,
            1e15,
            1e16,
            1e17,
            1.2345e20,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            -2.5e-300,
            0.1 + 0.2,
            -0.0001,
            1e-5,
            123456789012345.6,
            9007199254740993.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            179.999_999_999_999_97,
        ] {
            assert_eq!(display(v), format!("{v}"), "{v:e}");
            assert_eq!(display(v), rebuilt(v), "{v:e}");
            assert_eq!(json(v), serde_json::to_string(&v).unwrap(), "{v:e}");
        }
    }

    /// The general rebuild applied to every number (the old `push_display`), without
    /// either shortcut.
    fn rebuilt(v: f64) -> String {
        let mut out = Vec::new();
        if v.is_finite() {
            let mut buffer = zmij::Buffer::new();
            let text = buffer.format_finite(v).as_bytes();
            match text.split_first() {
                Some((b'-', rest)) => push_plain_general(&mut out, true, rest),
                _ => push_plain_general(&mut out, false, text),
            }
        } else {
            push_display(&mut out, v);
        }
        String::from_utf8(out).unwrap()
    }

    proptest! {
        /// Regression (issue 13): the shortcuts of `push_display` (zmij's plain text,
        /// its small exponent form) write the same bytes as the digit-by-digit rebuild, for any bits and for the ordinary
        /// magnitudes of pose records.
        #[test]
        fn issue13_display_shortcut_equals_the_rebuild(bits in any::<u64>(), v in -1e6f64..1e6, k in -22i32..22) {
            let x = f64::from_bits(bits);
            prop_assert_eq!(display(x), rebuilt(x));
            let y = v * 10f64.powi(k);
            prop_assert_eq!(display(y), rebuilt(y));
            let z = y.round();
            prop_assert_eq!(display(z), rebuilt(z));
            let small = v * 10f64.powi(k - 300);
            prop_assert_eq!(display(small), rebuilt(small));
        }

        #[test]
        fn display_and_json_match_std_and_serde_json_on_any_bits(bits in any::<u64>()) {
            let v = f64::from_bits(bits);
            let (ours, std) = (display(v), format!("{v}"));
            // An exact decimal tie between two shortest forms: the even digit here,
            // the upper one in std; the same length and value either way.
            let tie = ours.len() == std.len() && ours.parse::<f64>().ok() == Some(v);
            prop_assert!(ours == std || tie, "{} vs {}", ours, std);
            prop_assert_eq!(json(v), serde_json::to_string(&v).unwrap());
            if v.is_finite() {
                prop_assert_eq!(display(v).parse::<f64>().unwrap().to_bits(), bits);
            }
        }

        #[test]
        /// Regression (issue 13): the `.0` of a whole number is dropped from the value
        /// (`v` whole), not from zmij's bytes; whole numbers across the shortcut's range
        /// [1e-4, 1e14), their neighbours one and a few ulps away and halves, against
        /// `{}` (exactly: below 2⁵³ no tie arises for these).
        #[test]
        fn issue13_whole_numbers_drop_the_point_zero(n in 1i64..100_000_000_000_000, ulps in -3i64..=3, half in any::<bool>(), negative in any::<bool>()) {
            let whole = n as f64;
            let v = f64::from_bits((whole.to_bits() as i64 + ulps) as u64);
            let v = if half { v + 0.5 } else { v };
            let v = if negative { -v } else { v };
            prop_assert_eq!(display(v), format!("{v}"));
        }

        fn display_matches_std_on_ordinary_values(v in -1e6f64..1e6, k in -30i32..30) {
            let v = v * 10f64.powi(k);
            let (ours, std) = (display(v), format!("{v}"));
            // The documented tie (module docs): an exact halfway value may end in the
            // even digit where std rounds up; same length, same f64 (common from ~1e13,
            // rare but possible below).
            let tie = ours.len() == std.len()
                && ours.parse::<f64>().map(f64::to_bits) == Ok(v.to_bits());
            prop_assert!(ours == std || tie, "{} vs {}", ours, std);
        }

        /// Regression: proptest cases of the test above (ties at 8.5e14 and -8.7e13).
        #[test]
        fn issue13_display_ties_parse_back(k in 9i32..10) {
            for m in [848525.4954436203, -86677.28163299162] {
                let v = m * 10f64.powi(k);
                prop_assert_eq!(display(v).parse::<f64>().unwrap().to_bits(), v.to_bits());
            }
        }
    }
}
