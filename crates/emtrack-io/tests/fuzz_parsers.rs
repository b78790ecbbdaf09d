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
