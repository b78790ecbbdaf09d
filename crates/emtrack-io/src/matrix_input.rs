//! Signal-matrix records (SPEC §5.1): nine numbers row-major per line, separated by
//! commas and/or blanks, or a JSON object `{"s": [[…],[…],[…]]}`; blank lines and `#`
//! comments are skipped.

use std::io::BufRead;

use nalgebra::Matrix3;

/// A line that is not a record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineError {
    /// Not nine numbers.
    #[error("expected 9 numbers (S row-major), found {0}")]
    Count(usize),
    /// A token that is not a number.
    #[error("{token:?} is not a number")]
    NotANumber {
        /// The offending token (shortened).
        token: String,
    },
    /// A JSON line that is not `{"s": [[3 numbers] × 3]}`.
    #[error("JSON record is not {{\"s\": [[3 numbers], [3 numbers], [3 numbers]]}}: {0}")]
    Json(String),
}

/// An input that could not be read, with where.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// Reading failed.
    #[error("{source_name}: line {line}: {error}")]
    Io {
        /// Input name.
        source_name: String,
        /// 1-based line number.
        line: u64,
        /// The I/O error.
        error: std::io::Error,
    },
    /// A malformed line.
    #[error("{source_name}: line {line}: {error}")]
    Malformed {
        /// Input name.
        source_name: String,
        /// 1-based line number.
        line: u64,
        /// Why.
        error: LineError,
    },
}

#[derive(serde::Deserialize)]
struct JsonRecord {
    s: [[f64; 3]; 3],
}

fn shorten(token: &str) -> String {
    let mut t: String = token.chars().take(40).collect();
    if t.len() < token.len() {
        t.push('…');
    }
    t
}

/// Parses one line: `Ok(None)` for blank and comment lines, `Ok(Some(S))` for a record.
///
/// Numbers are Rust's `f64` syntax, so `nan` and `inf` parse: they are records, and the
/// solver reports them as degenerate (SPEC §4), rather than malformed lines. Anything
/// after a `#` is a comment. JSON objects may carry further keys besides `"s"`.
pub fn parse_line(line: &str) -> Result<Option<Matrix3<f64>>, LineError> {
    let content = line.trim();
    if content.starts_with('{') {
        let rec: JsonRecord =
            serde_json::from_str(content).map_err(|e| LineError::Json(e.to_string()))?;
        return Ok(Some(Matrix3::from_fn(|r, t| rec.s[r][t])));
    }
    let content = match content.find('#') {
        Some(i) => &content[..i],
        None => content,
    };
    let mut values = [0.0f64; 9];
    let mut n = 0;
    for token in content
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
    {
        if n < 9 {
            values[n] = token.parse().map_err(|_| LineError::NotANumber {
                token: shorten(token),
            })?;
        }
        n += 1;
    }
    match n {
        0 => Ok(None),
        9 => Ok(Some(Matrix3::from_row_slice(&values))),
        n => Err(LineError::Count(n)),
    }
}

/// Reads records from any `BufRead`, line by line in constant memory, with their
/// 1-based line numbers.
pub struct MatrixReader<R> {
    reader: R,
    source_name: String,
    line_no: u64,
    buf: String,
}

impl<R: BufRead> MatrixReader<R> {
    /// A reader over `reader`, named `source_name` in errors (a path or `<stdin>`).
    pub fn new(reader: R, source_name: impl Into<String>) -> Self {
        Self {
            reader,
            source_name: source_name.into(),
            line_no: 0,
            buf: String::new(),
        }
    }

    /// The input's name.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// Whether the next read would have to wait for the underlying reader: time to
    /// flush the output of a live stream.
    pub fn buffer_is_empty(&self) -> bool
    where
        R: BufferedInput,
    {
        self.reader.buffered_len() == 0
    }
}

/// A `BufRead` that can tell how much it has buffered.
pub trait BufferedInput {
    /// Bytes already read from the source and not yet consumed.
    fn buffered_len(&self) -> usize;
}

impl<T: std::io::Read> BufferedInput for std::io::BufReader<T> {
    fn buffered_len(&self) -> usize {
        self.buffer().len()
    }
}

impl BufferedInput for std::io::StdinLock<'_> {
    fn buffered_len(&self) -> usize {
        // StdinLock exposes its buffer through fill_buf only; assume empty so live
        // streams are flushed promptly.
        0
    }
}

impl<T: AsRef<[u8]>> BufferedInput for std::io::Cursor<T> {
    fn buffered_len(&self) -> usize {
        let len = self.get_ref().as_ref().len() as u64;
        (len.saturating_sub(self.position())) as usize
    }
}

impl<R: BufRead> Iterator for MatrixReader<R> {
    type Item = Result<(u64, Matrix3<f64>), InputError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            self.buf.clear();
            self.line_no += 1;
            match self.reader.read_line(&mut self.buf) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(error) => {
                    let error = if error.kind() == std::io::ErrorKind::InvalidData {
                        std::io::Error::new(error.kind(), "not valid UTF-8 text")
                    } else {
                        error
                    };
                    return Some(Err(InputError::Io {
                        source_name: self.source_name.clone(),
                        line: self.line_no,
                        error,
                    }));
                }
            }
            match parse_line(&self.buf) {
                Ok(None) => continue,
                Ok(Some(s)) => return Some(Ok((self.line_no, s))),
                Err(error) => {
                    return Some(Err(InputError::Malformed {
                        source_name: self.source_name.clone(),
                        line: self.line_no,
                        error,
                    }));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    #[test]
    fn separators_comments_and_json() {
        let a = parse_line("1,2,3,4,5,6,7,8,9").unwrap().unwrap();
        let b = parse_line("1 2\t3 ,4, 5 6 7 8 9  # trailing")
            .unwrap()
            .unwrap();
        let c = parse_line(r#"{"s": [[1,2,3],[4,5,6],[7,8,9]], "t_s": 0.5}"#)
            .unwrap()
            .unwrap();
        assert_eq!(a, b);
        assert_eq!(a, c);
        assert_eq!(a[(0, 1)], 2.0);
        assert_eq!(a[(2, 0)], 7.0);
        assert_eq!(parse_line("").unwrap(), None);
        assert_eq!(parse_line("   ").unwrap(), None);
        assert_eq!(parse_line("# header").unwrap(), None);
        assert!(parse_line("1e3 -2.5E-7 +3 4 5 6 7 8 9").unwrap().is_some());
        // NaN parses: it is a degenerate record, not a malformed line.
        assert!(parse_line("nan 0 0 0 0 0 0 0 0").unwrap().unwrap()[(0, 0)].is_nan());
    }

    #[test]
    fn malformed_lines_say_why() {
        assert_eq!(parse_line("1 2 3"), Err(LineError::Count(3)));
        assert_eq!(
            parse_line("1 2 3 4 5 6 7 8 9 10"),
            Err(LineError::Count(10))
        );
        assert!(matches!(
            parse_line("1 2 x 4 5 6 7 8 9"),
            Err(LineError::NotANumber { .. })
        ));
        assert!(matches!(
            parse_line(r#"{"s": [[1,2],[4,5,6],[7,8,9]]}"#),
            Err(LineError::Json(_))
        ));
        assert!(matches!(parse_line("{not json"), Err(LineError::Json(_))));
        assert!(matches!(parse_line("1,,2"), Err(LineError::Count(2))));
    }

    #[test]
    fn reader_counts_lines_and_stops_at_malformed() {
        let text = "# header\n\n1 2 3 4 5 6 7 8 9\n1 2 3\n9 8 7 6 5 4 3 2 1\n";
        let mut r = MatrixReader::new(Cursor::new(text), "test.txt");
        let (line, _) = r.next().unwrap().unwrap();
        assert_eq!(line, 3);
        let err = r.next().unwrap().unwrap_err();
        assert_eq!(
            err.to_string(),
            "test.txt: line 4: expected 9 numbers (S row-major), found 3"
        );
    }

    #[test]
    fn invalid_utf8_is_an_error_with_a_line() {
        let bytes: Vec<u8> = b"1 2 3 4 5 6 7 8 9\n\xff\xfe\n".to_vec();
        let mut r = MatrixReader::new(Cursor::new(bytes), "bin");
        assert!(r.next().unwrap().is_ok());
        let err = r.next().unwrap().unwrap_err();
        assert!(err.to_string().starts_with("bin: line 2:"), "{err}");
    }
}
