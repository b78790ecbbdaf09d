//! Text lines read in bounded memory: every line-oriented input (signal matrices,
//! stage and point records) goes through [`BoundedLines`], so a hostile input (one
//! endless line, binary data without newlines) costs at most [`MAX_LINE_BYTES`] of
//! memory and ends with an error naming the line, never an allocation of its size.

use std::io::{BufRead, ErrorKind};

/// Longest line accepted, bytes (1 MiB): a signal-matrix or stage record is a few
/// hundred bytes, so this is generous and still bounds memory.
pub const MAX_LINE_BYTES: usize = 1 << 20;

/// The UTF-8 byte order mark some editors put at the start of a text file.
const BOM: &[u8] = b"\xEF\xBB\xBF";

/// Why a line could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LineReadError {
    /// Longer than the limit; nothing past the limit was buffered.
    #[error("line is longer than the limit of {max_bytes} bytes (1 MiB)")]
    TooLong {
        /// The limit, bytes.
        max_bytes: usize,
    },
    /// Not UTF-8.
    #[error("not valid UTF-8 text")]
    NotUtf8,
    /// The reader failed.
    #[error("{0}")]
    Io(std::io::Error),
}

/// Lines of a `BufRead`, each at most `max_bytes` long, with 1-based line numbers; a
/// leading UTF-8 byte order mark is dropped, and so are the line's `\n` or `\r\n`.
pub struct BoundedLines<R> {
    reader: R,
    buf: Vec<u8>,
    line_no: u64,
    max_bytes: usize,
    failed: bool,
}

impl<R: BufRead> BoundedLines<R> {
    /// Lines of `reader`, at most [`MAX_LINE_BYTES`] each.
    pub fn new(reader: R) -> Self {
        Self::with_max(reader, MAX_LINE_BYTES)
    }

    /// Lines of `reader`, at most `max_bytes` each (the newline not counted).
    pub fn with_max(reader: R, max_bytes: usize) -> Self {
        Self {
            reader,
            buf: Vec::new(),
            line_no: 0,
            max_bytes,
            failed: false,
        }
    }

    /// The reader underneath (to ask how much it has buffered).
    pub fn get_ref(&self) -> &R {
        &self.reader
    }

    /// The number of the line last returned (or that failed), 1-based; 0 before any.
    pub fn line_no(&self) -> u64 {
        self.line_no
    }

    /// The next line and its number; `None` at the end of the input. After an error
    /// the reader is finished (`None`): the input's position is no longer a line start.
    pub fn next_line(&mut self) -> Option<Result<(u64, &str), LineReadError>> {
        if self.failed {
            return None;
        }
        self.buf.clear();
        let mut saw_any = false;
        loop {
            let available = match self.reader.fill_buf() {
                Ok(a) => a,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    self.line_no += 1;
                    self.failed = true;
                    return Some(Err(LineReadError::Io(e)));
                }
            };
            if available.is_empty() {
                if !saw_any {
                    return None;
                }
                break;
            }
            saw_any = true;
            let (take, done) = match available.iter().position(|&b| b == b'\n') {
                Some(i) => (i + 1, true),
                None => (available.len(), false),
            };
            // One byte of slack for the newline itself, one for a `\r` before it.
            let room = self.max_bytes + 2 - self.buf.len().min(self.max_bytes + 2);
            if take > room {
                self.line_no += 1;
                self.failed = true;
                return Some(Err(LineReadError::TooLong {
                    max_bytes: self.max_bytes,
                }));
            }
            self.buf.extend_from_slice(&available[..take]);
            self.reader.consume(take);
            if done {
                break;
            }
        }
        self.line_no += 1;
        let mut line: &[u8] = &self.buf;
        if let Some(l) = line.strip_suffix(b"\n") {
            line = l.strip_suffix(b"\r").unwrap_or(l);
        }
        if self.line_no == 1 {
            line = line.strip_prefix(BOM).unwrap_or(line);
        }
        if line.len() > self.max_bytes {
            self.failed = true;
            return Some(Err(LineReadError::TooLong {
                max_bytes: self.max_bytes,
            }));
        }
        match std::str::from_utf8(line) {
            Ok(s) => Some(Ok((self.line_no, s))),
            Err(_) => {
                self.failed = true;
                Some(Err(LineReadError::NotUtf8))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{BufReader, Cursor, Read};

    fn all(text: &[u8], max: usize) -> Vec<Result<(u64, String), String>> {
        let mut r = BoundedLines::with_max(Cursor::new(text.to_vec()), max);
        let mut out = Vec::new();
        while let Some(item) = r.next_line() {
            out.push(
                item.map(|(n, s)| (n, s.to_string()))
                    .map_err(|e| e.to_string()),
            );
        }
        out
    }

    #[test]
    fn lines_numbers_bom_and_crlf() {
        let got = all(b"\xEF\xBB\xBFa b\r\n\nc\n\xEF\xBB\xBFd", 100);
        let ok = |n, s: &str| Ok((n, s.to_string()));
        assert_eq!(
            got,
            vec![ok(1, "a b"), ok(2, ""), ok(3, "c"), ok(4, "\u{feff}d")]
        );
        assert!(all(b"", 100).is_empty());
    }

    #[test]
    fn a_line_at_the_limit_passes_one_byte_more_does_not() {
        let mut text = vec![b'1'; 10];
        text.extend_from_slice(b"\r\n");
        assert_eq!(all(&text, 10), vec![Ok((1, "1".repeat(10)))]);
        let got = all(b"ok\n12345678901\nnever\n", 10);
        assert_eq!(got.len(), 2, "the reader stops at the long line");
        assert_eq!(got[0], Ok((1, "ok".to_string())));
        assert!(got[1].as_ref().unwrap_err().contains("limit of 10 bytes"));
        // Without a final newline too.
        assert!(all(b"12345678901", 10)[0].is_err());
    }

    /// A reader that yields `len` bytes of `b'1'` without a newline, in small pieces,
    /// and counts what was taken from it.
    struct Endless {
        left: u64,
    }
    impl Read for Endless {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = (buf.len() as u64).min(self.left) as usize;
            buf[..n].fill(b'1');
            self.left -= n as u64;
            Ok(n)
        }
    }

    #[test]
    fn an_endless_line_is_refused_after_at_most_the_limit() {
        let total = 64 * MAX_LINE_BYTES as u64;
        let mut r = BoundedLines::new(BufReader::with_capacity(8192, Endless { left: total }));
        let e = r.next_line().unwrap().unwrap_err();
        assert!(matches!(e, LineReadError::TooLong { .. }), "{e}");
        assert!(r.buf.capacity() <= 2 * MAX_LINE_BYTES + 8192);
        let left = r.get_ref().get_ref().left;
        assert!(total - left <= MAX_LINE_BYTES as u64 + 8192 * 2, "{left}");
        assert!(r.next_line().is_none());
    }

    #[test]
    fn invalid_utf8_is_its_own_error() {
        let got = all(b"fine\n\xff\xfe\n", 100);
        assert_eq!(got[1], Err("not valid UTF-8 text".to_string()));
    }
}
