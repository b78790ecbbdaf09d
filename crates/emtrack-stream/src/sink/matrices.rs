//! Signal-matrix records as JSON lines (`track --emit matrices`, docs/reference.md §4.8):
//! the records `solve` reads back.

use std::io::Write;

use crate::source::capture::MatrixRecord;

/// Writes matrix records, one JSON object per line.
pub struct MatrixWriter<W: Write> {
    out: W,
}

impl<W: Write> MatrixWriter<W> {
    /// A writer onto `out`.
    pub fn new(out: W) -> Self {
        Self { out }
    }

    /// Writes one record (not flushed).
    pub fn write(&mut self, record: &MatrixRecord) -> std::io::Result<()> {
        serde_json::to_writer(&mut self.out, record)?;
        self.out.write_all(b"\n")
    }

    /// Flushes the output.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}
