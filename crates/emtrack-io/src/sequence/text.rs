//! The text of sequence headers: bounded line reading (the binary data follows the
//! header in the same stream), numbers, and the fixed-width frame count that the
//! writer patches in place.

use std::io::{BufRead, Read};

use super::{MAX_HEADER_LINE_BYTES, SequenceError};

/// Header lines of a stream, one at a time, each at most
/// [`MAX_HEADER_LINE_BYTES`]; after the header, the same reader goes on with the
/// binary data.
pub(super) struct HeaderLines<'a, R> {
    pub(super) reader: &'a mut R,
    buf: Vec<u8>,
    pub(super) line: u64,
    name: &'a str,
}

impl<'a, R: BufRead> HeaderLines<'a, R> {
    pub(super) fn new(reader: &'a mut R, name: &'a str) -> Self {
        Self {
            reader,
            buf: Vec::new(),
            line: 0,
            name,
        }
    }

    /// The next line without its `\n` / `\r\n`, or `None` at the end of the stream.
    pub(super) fn next_line(&mut self) -> Result<Option<String>, SequenceError> {
        self.buf.clear();
        let limit = MAX_HEADER_LINE_BYTES as u64 + 1;
        let n = (&mut *self.reader)
            .take(limit)
            .read_until(b'\n', &mut self.buf)
            .map_err(|e| SequenceError::io(self.name, e))?;
        if n == 0 {
            return Ok(None);
        }
        self.line += 1;
        if self.buf.last() == Some(&b'\n') {
            self.buf.pop();
            if self.buf.last() == Some(&b'\r') {
                self.buf.pop();
            }
        } else if n as u64 == limit {
            return Err(self.error(format!(
                "header line longer than {MAX_HEADER_LINE_BYTES} bytes (binary data without \
                 a header?)"
            )));
        }
        std::str::from_utf8(&self.buf)
            .map(|l| Some(l.to_string()))
            .map_err(|_| self.error("header line is not text (binary data without a header?)"))
    }

    pub(super) fn error(&self, reason: impl Into<String>) -> SequenceError {
        SequenceError::Header {
            path: self.name.to_string(),
            line: self.line,
            reason: reason.into(),
        }
    }
}

/// `n` whitespace-separated unsigned integers.
pub(super) fn unsigned_list(text: &str) -> Option<Vec<u64>> {
    text.split_ascii_whitespace()
        .map(|t| t.parse::<u64>().ok())
        .collect()
}

/// Counts (and discards) what is left in a stream, up to `limit + 1` bytes: enough to
/// tell "exactly `limit`" from "more".
pub(super) fn remaining_bytes(
    reader: &mut impl Read,
    limit: u64,
    name: &str,
) -> Result<u64, SequenceError> {
    std::io::copy(
        &mut reader.take(limit.saturating_add(1)),
        &mut std::io::sink(),
    )
    .map_err(|e| SequenceError::io(name, e))
}

/// Width of the frame count in the header (`DimSize`, `sizes`), right-aligned after
/// padding as PLUS writes it, so that the writer can patch it in place.
pub(super) const COUNT_WIDTH: usize = 21;

/// The frame count right-aligned in [`COUNT_WIDTH`] bytes (` …      801`).
pub(super) fn padded_count(n: u64) -> String {
    format!("{n:>COUNT_WIDTH$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_and_the_data_after_them() {
        let mut data: &[u8] = b"A = 1\r\nB = 2\n\x00\x01\x02";
        let mut lines = HeaderLines::new(&mut data, "t");
        assert_eq!(lines.next_line().unwrap().as_deref(), Some("A = 1"));
        assert_eq!(lines.next_line().unwrap().as_deref(), Some("B = 2"));
        assert_eq!(remaining_bytes(lines.reader, 10, "t").unwrap(), 3);
    }

    #[test]
    fn an_endless_line_is_refused_without_buffering_it() {
        let big = vec![b'x'; MAX_HEADER_LINE_BYTES + 10];
        let mut data: &[u8] = &big;
        let mut lines = HeaderLines::new(&mut data, "t");
        let e = lines.next_line().unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("longer than"), "{e}");
    }

    #[test]
    fn padded_counts_have_a_fixed_width() {
        assert_eq!(padded_count(0).len(), COUNT_WIDTH);
        assert_eq!(padded_count(u64::MAX).len(), COUNT_WIDTH);
        assert_eq!(padded_count(801).trim(), "801");
    }
}
