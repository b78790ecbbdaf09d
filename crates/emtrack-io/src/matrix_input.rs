//! Signal-matrix records (docs/reference.md §4.2): nine numbers row-major per line, separated by
//! commas and/or blanks, or a JSON object `{"s": [[…],[…],[…]]}`; blank lines and `#`
//! comments are skipped.
//!
//! Beyond the basic format: a leading UTF-8 byte order mark is dropped; the first line that
//! holds anything may be a header (every field a name such as `s00` or `r_m`, none a
//! number: a spreadsheet's or our own CSV header), which is skipped; an empty field
//! (`1,,2`) is an error, not skipped; a line is at most
//! [`MAX_LINE_BYTES`](crate::lines::MAX_LINE_BYTES) long.

use std::io::BufRead;

use crate::lines::{BoundedLines, LineReadError};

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
    /// Nothing between two commas (or before the first, or after the last).
    #[error("field {field} is empty (nothing between commas)")]
    EmptyField {
        /// 1-based comma-separated field.
        field: usize,
    },
    /// A line longer than the limit.
    #[error("line is longer than the limit of {max_bytes} bytes (1 MiB)")]
    TooLong {
        /// The limit, bytes.
        max_bytes: usize,
    },
    /// Bytes that are not UTF-8.
    #[error("not valid UTF-8 text")]
    NotUtf8,
    /// A record of another format that is not well formed: the message says what.
    #[error("{0}")]
    Record(String),
    /// More records than an input held in memory may have.
    #[error("more than {max} records: far more than a calibration needs (thin the input)")]
    TooManyRecords {
        /// The limit.
        max: usize,
    },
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

impl InputError {
    /// The error of a line that [`BoundedLines`] could not read (too long, not UTF-8, or
    /// an I/O error), at 1-based `line` of `source_name`.
    pub(crate) fn from_line_read(source_name: &str, line: u64, e: LineReadError) -> Self {
        let malformed = |error| InputError::Malformed {
            source_name: source_name.to_string(),
            line,
            error,
        };
        match e {
            LineReadError::TooLong { max_bytes } => malformed(LineError::TooLong { max_bytes }),
            LineReadError::NotUtf8 => malformed(LineError::NotUtf8),
            LineReadError::Io(error) => InputError::Io {
                source_name: source_name.to_string(),
                line,
                error,
            },
        }
    }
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

/// The line without its `#` comment and surrounding blanks.
fn content(line: &str) -> &str {
    let line = line.trim();
    match line.find('#') {
        Some(i) => line[..i].trim_end(),
        None => line,
    }
}

/// The tokens of a text record: comma-separated fields, each one or more
/// blank-separated tokens; an empty comma field is an error.
fn tokens(content: &str) -> impl Iterator<Item = Result<&str, LineError>> {
    let has_commas = content.contains(',');
    content.split(',').enumerate().flat_map(move |(i, field)| {
        let mut words = field.split_whitespace().peekable();
        let empty = has_commas && words.peek().is_none();
        let err = empty.then_some(Err(LineError::EmptyField { field: i + 1 }));
        err.into_iter().chain(words.map(Ok))
    })
}

/// Whether `content` (a line without its comment) is a header: at least one field,
/// every field a name (letters, digits, `_`, `.`, starting with a letter or `_`,
/// optionally in double quotes) and none a number (`nan` and `inf` are numbers).
pub fn is_header(content: &str) -> bool {
    let mut any = false;
    for token in tokens(content) {
        let Ok(token) = token else { return false };
        let name = token
            .strip_prefix('"')
            .and_then(|t| t.strip_suffix('"'))
            .unwrap_or(token);
        let mut chars = name.chars();
        let first_ok = chars
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_');
        if !first_ok
            || !chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.')
            || name.parse::<f64>().is_ok()
        {
            return false;
        }
        any = true;
    }
    any
}

/// Parses one line: `Ok(None)` for blank and comment lines, `Ok(Some(S))` for a record.
///
/// Numbers are Rust's `f64` syntax, so `nan` and `inf` parse: they are records, and the
/// solver reports them as degenerate (docs/reference.md §3), rather than malformed lines. Anything
/// after a `#` is a comment. JSON objects may carry further keys besides `"s"`. An
/// empty field between commas is an error.
pub fn parse_line(line: &str) -> Result<Option<Matrix3<f64>>, LineError> {
    let trimmed = line.trim();
    match fast_record(trimmed.as_bytes()) {
        Some(m) => Ok(Some(m)),
        None => parse_line_general(trimmed),
    }
}

/// The record of a line by the byte-level fast paths alone, from its bytes before any
/// UTF-8 check; `None` where [`parse_line`] needs its general parser. A line taken is
/// ASCII (the fast paths refuse every other byte), so valid UTF-8, and `str::trim`
/// would have trimmed it the same: for ASCII both drop exactly `\t \n \x0B \x0C \r`
/// and the space. Equals `parse_line` on every line it takes.
#[inline]
fn fast_record(bytes: &[u8]) -> Option<Matrix3<f64>> {
    let is_ws = |b: &u8| matches!(b, b'\t' | b'\n' | b'\x0B' | b'\x0C' | b'\r' | b' ');
    let start = bytes.iter().position(|b| !is_ws(b)).unwrap_or(bytes.len());
    let end = bytes
        .iter()
        .rposition(|b| !is_ws(b))
        .map_or(start, |i| i + 1);
    let trimmed = &bytes[start..end];
    let fast = if trimmed.first() == Some(&b'{') {
        crate::matrix_scan::json_record(trimmed)
    } else {
        crate::matrix_scan::text_record(trimmed)
    };
    fast.map(|v| Matrix3::from_row_slice(&v))
}

/// [`parse_line`] without the byte-level fast paths (which must agree with it).
fn parse_line_general(trimmed: &str) -> Result<Option<Matrix3<f64>>, LineError> {
    if trimmed.starts_with('{') {
        let rec: JsonRecord =
            serde_json::from_str(trimmed).map_err(|e| LineError::Json(e.to_string()))?;
        return Ok(Some(Matrix3::from_fn(|r, t| rec.s[r][t])));
    }
    let content = content(trimmed);
    if content.is_empty() {
        return Ok(None);
    }
    let mut values = [0.0f64; 9];
    let mut n = 0;
    for token in tokens(content) {
        let token = token?;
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

/// The note for an input that held no record (not an error: the run succeeds and
/// prints this on stderr, for every command that reads records).
pub fn no_records_note(source_name: &str) -> String {
    format!("no records in {source_name}")
}

/// Reads records from any `BufRead`, line by line in bounded memory (lines of at most
/// [`MAX_LINE_BYTES`](crate::lines::MAX_LINE_BYTES)), with their 1-based line numbers.
pub struct MatrixReader<R> {
    lines: BoundedLines<R>,
    source_name: String,
    records: u64,
    /// A line with content was seen (a header may only come before).
    seen_content: bool,
}

impl<R: BufRead> MatrixReader<R> {
    /// A reader over `reader`, named `source_name` in errors (a path or `<stdin>`).
    pub fn new(reader: R, source_name: impl Into<String>) -> Self {
        Self {
            lines: BoundedLines::new(reader),
            source_name: source_name.into(),
            records: 0,
            seen_content: false,
        }
    }

    /// The input's name.
    pub fn source_name(&self) -> &str {
        &self.source_name
    }

    /// Records returned so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Whether the next read would have to wait for the underlying reader: time to
    /// flush the output of a live stream.
    pub fn buffer_is_empty(&self) -> bool
    where
        R: BufferedInput,
    {
        // The last line may still sit in the buffer (handed out in place).
        self.lines.get_ref().buffered_len() <= self.lines.held_bytes()
    }
}

/// Records read in one go by [`MatrixReader::read_batch`]: their input lines and
/// matrices, side by side (the matrices as one slice, for a batched solve).
#[derive(Debug, Clone, Default)]
pub struct MatrixBatch {
    /// 1-based input line of each record.
    pub lines: Vec<u64>,
    /// The signal matrices.
    pub matrices: Vec<Matrix3<f64>>,
}

/// Why [`MatrixReader::read_batch`] stopped.
#[derive(Debug)]
pub enum BatchEnd {
    /// The batch is full; more may follow at once.
    Full,
    /// The input has nothing more buffered: a live stream's output should be flushed.
    Drained,
    /// The end of the input.
    End,
    /// A malformed line or a read error, after the records before it.
    Error(InputError),
}

impl<R: BufRead + BufferedInput> MatrixReader<R> {
    /// Clears `batch` and reads up to `max` records into it, stopping early where
    /// the record-by-record reader would flush (nothing more buffered), at the end,
    /// or at an error (returned after the records before it).
    pub fn read_batch(&mut self, batch: &mut MatrixBatch, max: usize) -> BatchEnd {
        batch.lines.clear();
        batch.matrices.clear();
        while batch.matrices.len() < max.max(1) {
            match self.next() {
                None => return BatchEnd::End,
                Some(Err(e)) => return BatchEnd::Error(e),
                Some(Ok((line, s))) => {
                    batch.lines.push(line);
                    batch.matrices.push(s);
                    if self.buffer_is_empty() {
                        return BatchEnd::Drained;
                    }
                }
            }
        }
        BatchEnd::Full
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
            let malformed = |line, error| InputError::Malformed {
                source_name: self.source_name.clone(),
                line,
                error,
            };
            // After the first content line, the bytes go to the fast paths before any
            // UTF-8 check (a line they take is ASCII); the rest as text, as before.
            if self.seen_content {
                let (line_no, bytes) = match self.lines.next_line_bytes()? {
                    Ok(l) => l,
                    Err(e) => {
                        let line = self.lines.line_no();
                        return Some(Err(InputError::from_line_read(&self.source_name, line, e)));
                    }
                };
                if let Some(s) = fast_record(bytes) {
                    self.records += 1;
                    return Some(Ok((line_no, s)));
                }
                let parsed = std::str::from_utf8(bytes).map(parse_line);
                match parsed {
                    Ok(Ok(None)) => continue,
                    Ok(Ok(Some(s))) => {
                        self.records += 1;
                        return Some(Ok((line_no, s)));
                    }
                    Ok(Err(error)) => return Some(Err(malformed(line_no, error))),
                    Err(_) => {
                        let e = self.lines.not_utf8();
                        return Some(Err(InputError::from_line_read(
                            &self.source_name,
                            line_no,
                            e,
                        )));
                    }
                }
            }
            let (line_no, line) = match self.lines.next_line()? {
                Ok(l) => l,
                Err(e) => {
                    let line = self.lines.line_no();
                    return Some(Err(InputError::from_line_read(&self.source_name, line, e)));
                }
            };
            if !self.seen_content {
                let c = content(line);
                if c.is_empty() {
                    continue;
                }
                self.seen_content = true;
                if !c.starts_with('{') && is_header(c) {
                    continue;
                }
            }
            match parse_line(line) {
                Ok(None) => continue,
                Ok(Some(s)) => {
                    self.records += 1;
                    return Some(Ok((line_no, s)));
                }
                Err(error) => return Some(Err(malformed(line_no, error))),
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
        assert_eq!(parse_line("1,,2"), Err(LineError::EmptyField { field: 2 }));
    }

    /// Regression (issue 13): the line handed out in place still sits in the reader's
    /// buffer; the live stream's flush point must not count it.
    #[test]
    fn issue13_buffer_is_empty_after_the_last_buffered_line() {
        let text = "1 2 3 4 5 6 7 8 9\n9 8 7 6 5 4 3 2 1\n";
        let mut r = MatrixReader::new(std::io::BufReader::new(Cursor::new(text)), "x");
        assert!(r.next().unwrap().is_ok());
        assert!(!r.buffer_is_empty(), "the second line is buffered");
        assert!(r.next().unwrap().is_ok());
        assert!(r.buffer_is_empty(), "only the held line is left");
        assert!(r.next().is_none());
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

#[cfg(test)]
mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Lines made of the pieces records are made of (numbers of every syntax,
        /// blanks, commas, comments, JSON punctuation, non-ASCII): the fast paths never
        /// change what a line means, nor the error it gets, and nothing panics.
        #[test]
        fn fast_paths_agree_with_the_general_parser(
            pieces in prop::collection::vec(prop::sample::select(vec![
                "1", "-2.5", "3e-7", "+4", "0.30000000000000004", "1e400", "nan", "inf",
                ".5", "5.", "-0", "09", "x", " ", "  ", "\t", ",", ", ", "#", "{", "}",
                "[", "]", "\"s\"", ":", "\u{a0}", "é", "\r",
            ]), 0..40),
            json in any::<bool>(),
        ) {
            let mut line: String = pieces.concat();
            if json {
                line = format!("{{\"s\": [[{line}]]}}");
            }
            let trimmed = line.trim();
            prop_assert_eq!(parse_line(&line), parse_line_general(trimmed));
        }

        /// Nine random finite values in both record forms, as emtrack writes them.
        #[test]
        fn fast_paths_read_back_the_written_values_exactly(
            bits in prop::collection::vec(any::<u64>(), 9),
            commas in any::<bool>(),
        ) {
            let v: Vec<f64> = bits.iter().map(|&b| f64::from_bits(b)).filter(|x| x.is_finite()).collect();
            prop_assume!(v.len() == 9);
            let sep = if commas { "," } else { " " };
            let text = v.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(sep);
            let rows: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|t| v[3 * r + t]));
            let json = serde_json::json!({ "s": rows }).to_string();
            let m = Matrix3::from_row_slice(&v);
            prop_assert_eq!(parse_line(&text).unwrap().unwrap(), m);
            prop_assert_eq!(parse_line(&json).unwrap().unwrap(), m);
            prop_assert_eq!(parse_line_general(&json).unwrap().unwrap(), m);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        /// Near-valid numbers (long digit runs, 19/20 digits, leading zeros, signs,
        /// missing parts, huge/small exponents, NaN/Infinity spellings) in every slot of
        /// both record forms: the fast paths accept exactly what the general parser
        /// (`str::parse` for text, serde_json for JSON) accepts, with the same bits.
        #[test]
        fn near_valid_numbers_are_read_as_the_general_parser_reads_them(
            tok in "[+-]{0,2}(0{0,3}[0-9]{0,22})(\\.[0-9]{0,22})?([eE][+-]?[0-9]{0,4})?|[+-]?(nan|NaN|inf|Infinity|infinity|INF)|[0-9]{17,21}|9007199254740993|0\\.[0]{18,24}[1-9]",
            slot in 0usize..9,
        ) {
            let mut v = vec!["1".to_string(); 9];
            v[slot] = tok.clone();
            let text = v.join(" ");
            let rows = (0..3).map(|r| format!("[{}]", v[3 * r..3 * r + 3].join(","))).collect::<Vec<_>>().join(",");
            let json = format!("{{\"s\":[{rows}]}}");
            let bits = |r: &Result<Option<Matrix3<f64>>, LineError>| r.as_ref().map(|m| m.map(|m| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>())).map_err(|e| e.to_string());
            prop_assert_eq!(bits(&parse_line(&text)), bits(&parse_line_general(&text)), "{}", text);
            prop_assert_eq!(bits(&parse_line(&json)), bits(&parse_line_general(&json)), "{}", json);
        }
    }
}

#[cfg(test)]
mod issue13_bytes {
    use super::*;
    use proptest::prelude::*;
    use std::io::{BufReader, Cursor};

    /// The reader as it was: every line checked to be UTF-8 first, then `parse_line`.
    fn reference(text: &[u8], capacity: usize) -> Vec<Result<(u64, Vec<u64>), String>> {
        let mut lines = BoundedLines::new(BufReader::with_capacity(capacity, Cursor::new(text)));
        let mut seen_content = false;
        let mut out = Vec::new();
        while let Some(item) = lines.next_line() {
            let (line_no, line) = match item {
                Ok(l) => l,
                Err(e) => {
                    let line = lines.line_no();
                    out.push(Err(InputError::from_line_read("in", line, e).to_string()));
                    break;
                }
            };
            if !seen_content {
                let c = content(line);
                if c.is_empty() {
                    continue;
                }
                seen_content = true;
                if !c.starts_with('{') && is_header(c) {
                    continue;
                }
            }
            match parse_line(line) {
                Ok(None) => {}
                Ok(Some(m)) => out.push(Ok((line_no, m.iter().map(|x| x.to_bits()).collect()))),
                Err(error) => {
                    let e = InputError::Malformed {
                        source_name: "in".into(),
                        line: line_no,
                        error,
                    };
                    out.push(Err(e.to_string()));
                }
            }
        }
        out
    }

    fn ours(text: &[u8], capacity: usize) -> Vec<Result<(u64, Vec<u64>), String>> {
        let reader = MatrixReader::new(BufReader::with_capacity(capacity, Cursor::new(text)), "in");
        let mut out = Vec::new();
        for item in reader {
            match item {
                Ok((n, m)) => out.push(Ok((n, m.iter().map(|x| x.to_bits()).collect()))),
                Err(e) => {
                    out.push(Err(e.to_string()));
                }
            }
        }
        out
    }

    #[test]
    fn issue13_invalid_utf8_after_a_record_ends_the_reader() {
        let text = b"1 2 3 4 5 6 7 8 9\n\xff\n1 2 3 4 5 6 7 8 9\n";
        let got = ours(text, 64);
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(got[1].as_ref().unwrap_err().contains("line 2"), "{got:?}");
        assert_eq!(got, reference(text, 64));
    }

    proptest! {
        /// Regression (issue 13): records taken from the line's bytes before the UTF-8
        /// check read exactly as checked text did: the same records, line numbers,
        /// errors (invalid UTF-8 in or around a record, non-ASCII blanks such as
        /// U+00A0 and U+3000 at a line's ends, `\x0B`/`\x0C` whitespace, `\r\n`, a BOM,
        /// headers and comments), with lines in place or gathered across the buffer.
        #[test]
        fn issue13_bytes_first_equals_text_first(
            lines in prop::collection::vec(prop::sample::select(vec![
                "1 2 3 4 5 6 7 8 9",
                "{\"s\":[[1,2,3],[4,5,6],[7,8,9.5]]}",
                " {\"s\": [[1,2,3],[4,5,6],[7,8,9]]}\x0B",
                "\x0C1,2,3,4,5,6,7,8,9\r",
                "\u{a0}1 2 3 4 5 6 7 8 9",
                "1 2 3 4 5 6 7 8 9\u{3000}",
                "# comment",
                "",
                "a b c",
                "1 2 3 4 5 6 7 8",
                "\u{feff}1 2 3 4 5 6 7 8 9",
                "1 2 3 4 5 6 7 8 9 # é",
            ]), 0..12),
            bad in prop::option::of((0usize..12, prop::sample::select(vec![
                &b"\xff"[..], b"\xc3", b"\xe2\x82", b"1 2 3 4 5 6 7 8 \xff9", b"\xef\xbb\xbf",
            ]))),
            capacity in 8usize..64,
        ) {
            let mut text: Vec<Vec<u8>> = lines.iter().map(|l| l.as_bytes().to_vec()).collect();
            if let Some((at, bytes)) = bad {
                let at = at.min(text.len());
                text.insert(at, bytes.to_vec());
            }
            let text = text.join(&b"\n"[..]);
            prop_assert_eq!(ours(&text, capacity), reference(&text, capacity));
        }
    }
}

#[cfg(test)]
mod issue10 {
    use super::*;
    use std::io::Cursor;

    fn read_all(text: &[u8]) -> (Vec<u64>, Option<String>) {
        let mut lines = Vec::new();
        for item in MatrixReader::new(Cursor::new(text.to_vec()), "in.txt") {
            match item {
                Ok((line, _)) => lines.push(line),
                Err(e) => return (lines, Some(e.to_string())),
            }
        }
        (lines, None)
    }

    #[test]
    fn issue10_empty_fields_are_refused_wherever_they_are() {
        for (line, field) in [
            ("1,,2,3,4,5,6,7,8,9", 2),
            (",1,2,3,4,5,6,7,8,9", 1),
            ("1,2,3,4,5,6,7,8,9,", 10),
            ("1, ,2,3,4,5,6,7,8,9", 2),
            ("1,2,3,4,5,6,7,8,9,  # comment", 10),
            ("1 2 3, 4 5 6,, 7 8 9", 3),
        ] {
            assert_eq!(
                parse_line(line),
                Err(LineError::EmptyField { field }),
                "{line:?}"
            );
        }
        let (ok, err) = read_all(b"1 2 3 4 5 6 7 8 9\n1,2,,3,4,5,6,7,8,9\n");
        assert_eq!(ok, vec![1]);
        assert_eq!(
            err.unwrap(),
            "in.txt: line 2: field 3 is empty (nothing between commas)"
        );
        // Blanks around commas and runs of blanks are separators, not empty fields.
        assert!(parse_line("1 , 2 ,3,  4\t5 6 7 8 9").unwrap().is_some());
    }

    #[test]
    fn issue10_a_leading_bom_is_accepted() {
        let (ok, err) = read_all(b"\xEF\xBB\xBF1 2 3 4 5 6 7 8 9\n1 2 3 4 5 6 7 8 9\n");
        assert_eq!((ok, err), (vec![1, 2], None));
        let (ok, err) = read_all(b"\xEF\xBB\xBF{\"s\": [[1,2,3],[4,5,6],[7,8,9]]}\n");
        assert_eq!((ok, err), (vec![1], None));
        // Only at the start of the input.
        let (_, err) = read_all(b"1 2 3 4 5 6 7 8 9\n\xEF\xBB\xBF1 2 3 4 5 6 7 8 9\n");
        assert!(err.unwrap().starts_with("in.txt: line 2: "));
    }

    #[test]
    fn issue10_a_header_first_line_is_skipped_and_only_there() {
        for header in [
            "s00,s01,s02,s10,s11,s12,s20,s21,s22",
            "\"s_xx\" \"s_xy\" \"s_xz\" \"s_yx\" \"s_yy\" \"s_yz\" \"s_zx\" \"s_zy\" \"s_zz\"",
            // Our own pose CSV header (solve --format csv).
            "line,frame,t_s,r_m,alpha_deg,beta_deg,position_x_m,position_y_m,position_z_m",
        ] {
            let text = format!("# comment\n\n{header}\n1 2 3 4 5 6 7 8 9\n");
            let (ok, err) = read_all(text.as_bytes());
            assert_eq!((ok, err), (vec![4], None), "{header}");
            // With a BOM before it too.
            let text = format!("\u{feff}{header}\n1 2 3 4 5 6 7 8 9\n");
            assert_eq!(read_all(text.as_bytes()), (vec![2], None), "{header}");
            // Not on a later line.
            let text = format!("1 2 3 4 5 6 7 8 9\n{header}\n");
            let (ok, err) = read_all(text.as_bytes());
            assert_eq!(ok, vec![1]);
            assert!(err.unwrap().starts_with("in.txt: line 2: "));
        }
        // Not a header: numbers (nan and inf are numbers), a mix, or garbage.
        for first in [
            "nan nan nan nan nan nan nan nan nan",
            "inf,inf,inf,inf,inf,inf,inf,inf,infinity",
            "s00 1 2 3 4 5 6 7 8",
            "s00,,s01",
            "%%% garbage",
            "a-b c",
        ] {
            assert!(!is_header(first), "{first}");
        }
        let (ok, err) = read_all(b"1x 2 3\n1 2 3 4 5 6 7 8 9\n");
        assert!(ok.is_empty() && err.unwrap().starts_with("in.txt: line 1: "));
    }

    #[test]
    fn issue10_a_line_over_1_mib_is_refused_with_its_number_after_the_records_before() {
        let mut text = b"1 2 3 4 5 6 7 8 9\n".to_vec();
        text.extend(std::iter::repeat_n(b'1', crate::lines::MAX_LINE_BYTES + 1));
        text.extend_from_slice(b"\n1 2 3 4 5 6 7 8 9\n");
        let (ok, err) = read_all(&text);
        assert_eq!(ok, vec![1]);
        assert_eq!(
            err.unwrap(),
            "in.txt: line 2: line is longer than the limit of 1048576 bytes (1 MiB)"
        );
        let mut r = MatrixReader::new(Cursor::new(b"1 2 3 4 5 6 7 8 9\n# c\n".to_vec()), "x");
        assert!(r.next().unwrap().is_ok());
        assert!(r.next().is_none());
        assert_eq!(r.records(), 1);
        assert_eq!(no_records_note("<stdin>"), "no records in <stdin>");
    }
}
