//! Fixed-size arrays of TOML files read with their exact shape: serde reads `[f64; 3]`
//! from the first three elements and silently drops the rest (`[1, 2, 3, 4]`, or
//! `[1, 2, 3, "x"]`), so every fixed-size key is read as a TOML value and checked
//! here, with the key and index in the message.

use toml::Value;

fn describe(v: &Value) -> String {
    match v {
        Value::String(s) => {
            let short: String = s.chars().take(20).collect();
            format!("a string {short:?}")
        }
        Value::Array(a) => format!("an array of {}", a.len()),
        other => {
            let t = other.type_str();
            let article = if t.starts_with(['a', 'e', 'i', 'o', 'u']) {
                "an"
            } else {
                "a"
            };
            format!("{article} {t}")
        }
    }
}

fn number(v: &Value, key: &str) -> Result<f64, String> {
    match v {
        Value::Float(x) => Ok(*x),
        Value::Integer(i) => Ok(*i as f64),
        other => Err(format!(
            "{key}: expected a number, found {}",
            describe(other)
        )),
    }
}

/// `key` as an array of exactly `N` numbers (integers or floats).
pub(crate) fn numbers<const N: usize>(v: &Value, key: &str) -> Result<[f64; N], String> {
    let Value::Array(items) = v else {
        return Err(format!(
            "{key}: expected an array of {N} numbers, found {}",
            describe(v)
        ));
    };
    if items.len() != N {
        return Err(format!(
            "{key}: expected {N} numbers, found {} elements",
            items.len()
        ));
    }
    let mut out = [0.0; N];
    for (i, (o, item)) in out.iter_mut().zip(items).enumerate() {
        *o = number(item, &format!("{key}[{i}]"))?;
    }
    Ok(out)
}

/// `key` as a 3×3 array: three rows of three numbers, rows first.
pub(crate) fn matrix3(v: &Value, key: &str) -> Result<[[f64; 3]; 3], String> {
    let Value::Array(rows) = v else {
        return Err(format!(
            "{key}: expected 3 rows of 3 numbers (a 3×3 array), found {}",
            describe(v)
        ));
    };
    if rows.len() != 3 {
        return Err(format!(
            "{key}: expected 3 rows of 3 numbers (a 3×3 array), found {} rows",
            rows.len()
        ));
    }
    let mut out = [[0.0; 3]; 3];
    for (r, (o, row)) in out.iter_mut().zip(rows).enumerate() {
        *o = numbers::<3>(row, &format!("{key}[{r}]"))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(text: &str) -> Value {
        toml::from_str::<toml::Table>(&format!("k = {text}")).unwrap()["k"].clone()
    }

    #[test]
    fn exact_shapes_pass_and_every_other_shape_is_named() {
        assert_eq!(
            numbers::<3>(&value("[1, 2.5, -3]"), "k"),
            Ok([1.0, 2.5, -3.0])
        );
        assert_eq!(
            matrix3(&value("[[1,2,3],[4,5,6],[7,8,9.5]]"), "k").unwrap()[2][2],
            9.5
        );
        for (text, message) in [
            ("[1, 2, 3, 4]", "k: expected 3 numbers, found 4 elements"),
            ("[1, 2]", "k: expected 3 numbers, found 2 elements"),
            ("[]", "k: expected 3 numbers, found 0 elements"),
            (
                "[1, 2, \"x\"]",
                "k[2]: expected a number, found a string \"x\"",
            ),
            (
                "[1, 2, [3]]",
                "k[2]: expected a number, found an array of 1",
            ),
            ("3", "k: expected an array of 3 numbers, found an integer"),
        ] {
            assert_eq!(numbers::<3>(&value(text), "k").unwrap_err(), message);
        }
        for (text, message) in [
            (
                "[[1,2,3,4],[4,5,6],[7,8,9]]",
                "k[0]: expected 3 numbers, found 4 elements",
            ),
            (
                "[[1,2,3],[4,5,6],[7,8,9],[1,2,3]]",
                "k: expected 3 rows of 3 numbers (a 3×3 array), found 4 rows",
            ),
            (
                "[[1,2,3],[4,5,6,\"x\"],[7,8,9]]",
                "k[1]: expected 3 numbers, found 4 elements",
            ),
            (
                "[[1,2,3],[4,5,true],[7,8,9]]",
                "k[1][2]: expected a number, found a boolean",
            ),
            (
                "[1,2,3]",
                "k[0]: expected an array of 3 numbers, found an integer",
            ),
        ] {
            assert_eq!(matrix3(&value(text), "k").unwrap_err(), message);
        }
    }
}
