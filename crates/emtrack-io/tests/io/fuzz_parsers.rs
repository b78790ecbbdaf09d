//! Property-based fuzzing of the parsers: any text or bytes give a record, a skip or an
//! error, never a panic.

use std::io::Cursor;

use emtrack_io::{CalibrationFile, MatrixReader, parse_hemisphere, parse_line};
use proptest::prelude::*;

/// Strings made of the characters the formats care about, so that the parsers' edge
/// cases (separators, signs, exponents, brackets, quotes) are hit often.
fn format_like() -> impl Strategy<Value = String> {
    prop::collection::vec(
        prop_oneof![
            Just("1".to_string()),
            Just("-2.5e-3".to_string()),
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just(",".to_string()),
            Just(" ".to_string()),
            Just("\t".to_string()),
            Just("#".to_string()),
            Just("{\"s\":".to_string()),
            Just("[".to_string()),
            Just("]".to_string()),
            Just("}".to_string()),
            Just("\"".to_string()),
            Just("=".to_string()),
            Just("gains".to_string()),
            Just("\n".to_string()),
            Just("1e999".to_string()),
            any::<char>().prop_map(|c| c.to_string()),
        ],
        0..60,
    )
    .prop_map(|parts| parts.concat())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    #[test]
    fn parse_line_never_panics(line in format_like()) {
        if let Ok(Some(s)) = parse_line(&line) {
            prop_assert_eq!(s.len(), 9);
        }
    }

    #[test]
    fn parse_line_any_string(line in any::<String>()) {
        let _ = parse_line(&line);
    }

    #[test]
    fn reader_over_any_bytes_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..400)) {
        let mut last_line = 0;
        for item in MatrixReader::new(Cursor::new(bytes), "fuzz") {
            match item {
                Ok((line, _)) => {
                    prop_assert!(line > last_line);
                    last_line = line;
                }
                Err(e) => {
                    prop_assert!(e.to_string().starts_with("fuzz: line "));
                    break;
                }
            }
        }
    }

    #[test]
    fn calibration_text_never_panics(text in format_like()) {
        if let Err(e) = CalibrationFile::from_toml_str(&text, "fuzz.toml") {
            prop_assert!(e.to_string().starts_with("fuzz.toml: "));
        }
    }

    #[test]
    fn hemisphere_text_never_panics(text in format_like()) {
        let _ = parse_hemisphere(&text);
    }

    #[test]
    fn nine_numbers_always_parse(v in prop::array::uniform9(any::<f64>()), sep in prop_oneof![Just(" "), Just(","), Just(", "), Just("\t")]) {
        let line = v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(sep);
        let s = parse_line(&line).unwrap().unwrap();
        for (i, x) in v.iter().enumerate() {
            let got = s[(i / 3, i % 3)];
            prop_assert!(got == *x || (got.is_nan() && x.is_nan()));
        }
    }
}

/// The bounded line reader and the TOML shapes (issue 10).
mod issue10 {
    use std::io::{BufReader, Cursor};

    use emtrack_io::lines::{BoundedLines, LineReadError};
    use emtrack_io::{CalibrationFile, MatrixReader};
    use proptest::prelude::*;

    fn number_or_not() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("1".to_string()),
            Just("2.5".to_string()),
            Just("\"x\"".to_string()),
            Just("true".to_string()),
            Just("[1, 2, 3]".to_string()),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1500))]

        #[test]
        fn bounded_lines_never_exceed_the_limit(
            bytes in prop::collection::vec(prop_oneof![Just(b'\n'), Just(b'\r'), Just(b'1'), any::<u8>()], 0..400),
            max in 0usize..40,
            capacity in 1usize..16,
        ) {
            // A small BufReader so lines cross its buffer.
            let mut r = BoundedLines::with_max(BufReader::with_capacity(capacity, Cursor::new(bytes.clone())), max);
            let mut last = 0;
            let mut consumed = 0usize;
            while let Some(item) = r.next_line() {
                match item {
                    Ok((n, line)) => {
                        prop_assert_eq!(n, last + 1);
                        prop_assert!(line.len() <= max);
                        last = n;
                        consumed += line.len();
                    }
                    Err(LineReadError::TooLong { max_bytes }) => {
                        prop_assert_eq!(max_bytes, max);
                        // The line really was longer (not counting its newline).
                        break;
                    }
                    Err(_) => break,
                }
            }
            prop_assert!(consumed <= bytes.len());
            prop_assert!(r.next_line().is_none());
        }

        #[test]
        fn matrix_reader_with_huge_lines_never_panics(
            parts in prop::collection::vec(prop_oneof![
                Just("1 2 3 4 5 6 7 8 9\n".to_string()),
                Just("\u{feff}".to_string()),
                Just("s00,s01\n".to_string()),
                Just(",".to_string()),
                Just("1".repeat(2000)),
                Just("\n".to_string()),
            ], 0..30),
        ) {
            let text = parts.concat();
            for item in MatrixReader::new(Cursor::new(text), "fuzz") {
                if let Err(e) = item {
                    prop_assert!(e.to_string().starts_with("fuzz: line "));
                    break;
                }
            }
        }

        #[test]
        fn gains_are_accepted_exactly_when_3_by_3(
            rows in prop::collection::vec(prop::collection::vec(number_or_not(), 0..5), 0..5),
        ) {
            let text = format!(
                "gains = [{}]",
                rows.iter().map(|r| format!("[{}]", r.join(", "))).collect::<Vec<_>>().join(", ")
            );
            let exact = rows.len() == 3
                && rows.iter().all(|r| r.len() == 3 && r.iter().all(|v| v == "1" || v == "2.5"));
            match CalibrationFile::from_toml_str(&text, "fuzz.toml") {
                Ok(_) => prop_assert!(exact, "{}", text),
                Err(e) => {
                    prop_assert!(!exact, "{}: {}", text, e);
                    prop_assert!(e.to_string().starts_with("fuzz.toml: "));
                }
            }
        }
    }
}
