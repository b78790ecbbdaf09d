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
///
/// A line that lies whole in the reader's buffer is handed out in place (no copy): it
/// is consumed from the reader only at the next call ([`held_bytes`](Self::held_bytes)
/// says how much of the buffer it still occupies). A line that crosses the end of the
/// buffer is gathered in an own buffer of at most `max_bytes` + 2 bytes.
pub struct BoundedLines<R> {
    reader: R,
    buf: Vec<u8>,
    line_no: u64,
    max_bytes: usize,
    failed: bool,
    /// Bytes of the last line handed out in place, still to be consumed.
    held: usize,
}

/// The body of [`BoundedLines::next_line`] and [`BoundedLines::next_line_bytes`],
/// which differ only in the last step (`$finish`: the line's bytes to its text or not).
macro_rules! next_line_body {
    ($self:ident, $finish:ident) => {{
        if $self.failed {
            return None;
        }
        $self.reader.consume(std::mem::take(&mut $self.held));
        // One byte of slack for the newline itself, one for a `\r` before it.
        let limit = $self.max_bytes + 2;
        // The whole line in the reader's buffer: hand it out in place. (Found first,
        // then borrowed again, so the fallback below may use the reader.)
        let in_place = match $self.reader.fill_buf() {
            Ok(a) => memchr::memchr(b'\n', a).map(|i| i + 1),
            Err(_) => None,
        };
        if let Some(take) = in_place.filter(|&take| take <= limit) {
            $self.line_no += 1;
            // `fill_buf` without a `consume` in between returns the same buffer.
            let result = match $self.reader.fill_buf() {
                Ok(available) => {
                    $self.held = take.min(available.len());
                    $finish($self.line_no, &available[..$self.held], $self.max_bytes)
                }
                Err(e) => Err(LineReadError::Io(e)),
            };
            $self.failed = result.is_err();
            return Some(result);
        }
        $self.buf.clear();
        let mut saw_any = false;
        loop {
            let available = match $self.reader.fill_buf() {
                Ok(a) => a,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => {
                    $self.line_no += 1;
                    $self.failed = true;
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
            let (take, done) = match memchr::memchr(b'\n', available) {
                Some(i) => (i + 1, true),
                None => (available.len(), false),
            };
            let room = limit - $self.buf.len().min(limit);
            if take > room {
                $self.line_no += 1;
                $self.failed = true;
                return Some(Err(LineReadError::TooLong {
                    max_bytes: $self.max_bytes,
                }));
            }
            $self.buf.extend_from_slice(&available[..take]);
            $self.reader.consume(take);
            if done {
                break;
            }
        }
        $self.line_no += 1;
        let result = $finish($self.line_no, &$self.buf, $self.max_bytes);
        if result.is_err() {
            $self.failed = true;
        }
        Some(result)
    }};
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
            held: 0,
        }
    }

    /// The reader underneath (to ask how much it has buffered: that includes the
    /// [`held_bytes`](Self::held_bytes) of the last line).
    pub fn get_ref(&self) -> &R {
        &self.reader
    }

    /// Bytes of the reader's buffer still taken by the line last returned (handed out
    /// in place, consumed at the next call); 0 when it was copied.
    pub fn held_bytes(&self) -> usize {
        self.held
    }

    /// The number of the line last returned (or that failed), 1-based; 0 before any.
    pub fn line_no(&self) -> u64 {
        self.line_no
    }

    /// The next line and its number; `None` at the end of the input. After an error
    /// the reader is finished (`None`): the input's position is no longer a line start.
    pub fn next_line(&mut self) -> Option<Result<(u64, &str), LineReadError>> {
        next_line_body!(self, finish)
    }

    /// [`next_line`](Self::next_line)'s line as bytes, not checked to be UTF-8 (for a
    /// reader whose fast path takes ASCII only): a caller that then finds it is not
    /// UTF-8 calls [`not_utf8`](Self::not_utf8), which ends the reader as `next_line`
    /// would have.
    pub fn next_line_bytes(&mut self) -> Option<Result<(u64, &[u8]), LineReadError>> {
        next_line_body!(self, finish_bytes)
    }

    /// The line last returned by [`next_line_bytes`](Self::next_line_bytes) is not
    /// UTF-8: `next_line`'s error for it, and the reader is finished.
    pub fn not_utf8(&mut self) -> LineReadError {
        self.failed = true;
        LineReadError::NotUtf8
    }
}

/// Line `line_no`'s text from its bytes (with its newline, if any): the `\n` or
/// `\r\n` and, on line 1, a byte order mark dropped; at most `max_bytes`, UTF-8.
fn finish(line_no: u64, bytes: &[u8], max_bytes: usize) -> Result<(u64, &str), LineReadError> {
    let (line_no, line) = finish_bytes(line_no, bytes, max_bytes)?;
    match std::str::from_utf8(line) {
        Ok(s) => Ok((line_no, s)),
        Err(_) => Err(LineReadError::NotUtf8),
    }
}

/// [`finish`] without the UTF-8 check.
#[inline]
fn finish_bytes(
    line_no: u64,
    bytes: &[u8],
    max_bytes: usize,
) -> Result<(u64, &[u8]), LineReadError> {
    let mut line = bytes;
    if let Some(l) = line.strip_suffix(b"\n") {
        line = l.strip_suffix(b"\r").unwrap_or(l);
    }
    if line_no == 1 {
        line = line.strip_prefix(BOM).unwrap_or(line);
    }
    if line.len() > max_bytes {
        return Err(LineReadError::TooLong { max_bytes });
    }
    Ok((line_no, line))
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
    fn issue13_a_line_is_handed_out_in_place_and_consumed_at_the_next_call() {
        let mut r = BoundedLines::new(BufReader::with_capacity(
            64,
            Cursor::new(b"ab\r\ncd\n".to_vec()),
        ));
        assert_eq!(r.next_line().unwrap().unwrap(), (1, "ab"));
        assert_eq!(r.held_bytes(), 4);
        assert_eq!(r.get_ref().buffer().len(), 7, "not consumed yet");
        assert_eq!(r.next_line().unwrap().unwrap(), (2, "cd"));
        assert_eq!((r.held_bytes(), r.get_ref().buffer().len()), (3, 3));
        assert!(r.next_line().is_none());
        assert_eq!((r.held_bytes(), r.get_ref().buffer().len()), (0, 0));
    }

    /// The lines as the format defines them, for comparison: split at `\n`, a final
    /// piece without one, a `\r` before a `\n` dropped, a BOM on line 1 dropped; the first
    /// line over the limit or not UTF-8 ends the input with its error.
    fn reference(text: &[u8], max: usize) -> Vec<Result<(u64, String), String>> {
        let mut out = Vec::new();
        let mut pieces: Vec<&[u8]> = text.split(|&b| b == b'\n').collect();
        let last = pieces.pop().filter(|p| !p.is_empty());
        let ended = pieces.len();
        for (i, piece) in pieces.into_iter().chain(last).enumerate() {
            let mut line = match i < ended {
                true => piece.strip_suffix(b"\r").unwrap_or(piece),
                false => piece,
            };
            if i == 0 {
                line = line.strip_prefix(BOM).unwrap_or(line);
            }
            if line.len() > max {
                out.push(Err(format!(
                    "line is longer than the limit of {max} bytes (1 MiB)"
                )));
                break;
            }
            match std::str::from_utf8(line) {
                Ok(s) => out.push(Ok((i as u64 + 1, s.to_string()))),
                Err(_) => {
                    out.push(Err("not valid UTF-8 text".to_string()));
                    break;
                }
            }
        }
        out
    }

    proptest::proptest! {
        /// Regression (issue 13): lines handed out in place or gathered across the
        /// reader's buffer are the lines of the format, with their numbers and errors.
        #[test]
        fn issue13_lines_in_place_or_gathered_are_the_reference_lines(
            bytes in proptest::collection::vec(proptest::prop_oneof![
                proptest::strategy::Just(b'\n'), proptest::strategy::Just(b'\r'),
                proptest::strategy::Just(b'1'), proptest::prelude::any::<u8>()], 0..300),
            max in 0usize..40,
            capacity in 1usize..64,
        ) {
            let mut r = BoundedLines::with_max(BufReader::with_capacity(capacity, Cursor::new(bytes.clone())), max);
            let mut got = Vec::new();
            while let Some(item) = r.next_line() {
                got.push(item.map(|(n, s)| (n, s.to_string())).map_err(|e| e.to_string()));
            }
            // A too-long line can be refused before its invalid UTF-8 is seen, and
            // the other way round; the lines before the first error are the same.
            let want = reference(&bytes, max);
            let ok = |v: &Vec<Result<(u64, String), String>>| v.iter().take_while(|x| x.is_ok()).cloned().collect::<Vec<_>>();
            proptest::prop_assert_eq!(ok(&got), ok(&want));
            proptest::prop_assert_eq!(got.len(), want.len());
        }
    }

    #[test]
    fn invalid_utf8_is_its_own_error() {
        let got = all(b"fine\n\xff\xfe\n", 100);
        assert_eq!(got[1], Err("not valid UTF-8 text".to_string()));
    }
}
