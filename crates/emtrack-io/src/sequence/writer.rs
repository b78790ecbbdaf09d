//! Writing a sequence file incrementally, so that a recording stopped at any moment
//! (Ctrl-C, the end of the source, a crash) is a valid file with every committed frame.
//!
//! Both forms keep the frames' fields in the header, before the pixel data, and the
//! frame count near the top. The writer therefore keeps the file in this shape:
//! `header (count padded to a fixed width) | frames' lines | trailer`, where the
//! trailer is `ElementDataFile = LOCAL` (MetaIO, `DimSize = 0 0 N`: no pixel data) or
//! the blank line and the N blank pixels (NRRD, `sizes: 1 1 N`). A commit writes the
//! new frames' lines over the old trailer, a new trailer after them, truncates the file
//! there, and then patches the count in place (PLUS pads `DimSize` for the same
//! reason). Commits happen every [`SequenceWriter::with_commit_interval`] (50 ms by
//! default), at [`SequenceWriter::finish`] and on drop: a crash loses at most the
//! frames of the last interval. A process killed inside a commit (microseconds) can
//! leave the count one commit behind the frames; the reader then says so.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use super::frame::SeqFrame;
use super::text::padded_count;
use super::{SequenceError, SequenceFormat, metaio, nrrd};

/// Default time between two commits.
pub const DEFAULT_COMMIT_INTERVAL: Duration = Duration::from_millis(50);

/// A sequence file being written; see the module documentation.
pub struct SequenceWriter {
    file: File,
    path: String,
    format: SequenceFormat,
    /// Frames committed.
    committed: u64,
    /// Offset of the padded count.
    count_offset: u64,
    /// Offset just after the committed frames' lines (where the trailer starts).
    frames_end: u64,
    pending: Vec<u8>,
    pending_frames: u64,
    commit_every: Duration,
    last_commit: Instant,
    failed: bool,
}

/// A name or value that would break a header line.
fn check_text(text: &str, what: &str, index: u64, path: &str) -> Result<(), SequenceError> {
    let bad = text.is_empty()
        || text.bytes().any(|b| b == b'\n' || b == b'\r')
        || (what != "value"
            && !text
                .bytes()
                .all(|b| b.is_ascii_graphic() && b != b'=' && b != b':'));
    if bad {
        return Err(SequenceError::Frame {
            path: path.to_string(),
            frame: index,
            field: text.to_string(),
            reason: format!("not a valid {what} for a sequence file header"),
        });
    }
    Ok(())
}

impl SequenceWriter {
    /// Creates (truncates) `path` and writes an empty sequence: a valid file of 0
    /// frames until the first commit.
    pub fn create(path: &Path, format: SequenceFormat) -> Result<Self, SequenceError> {
        let name = path.display().to_string();
        let file = File::create(path).map_err(|e| SequenceError::io(&name, e))?;
        let (header, count_offset) = match format {
            SequenceFormat::MetaIo => metaio::header(0),
            SequenceFormat::Nrrd { gzip } => nrrd::header(0, gzip),
        };
        let mut w = Self {
            file,
            path: name,
            format,
            committed: 0,
            count_offset,
            frames_end: header.len() as u64,
            pending: header,
            pending_frames: 0,
            commit_every: DEFAULT_COMMIT_INTERVAL,
            last_commit: Instant::now(),
            failed: false,
        };
        // The header is written as the first commit's "frames".
        w.frames_end = 0;
        w.commit()?;
        Ok(w)
    }

    /// Commits at most this long after a frame (zero: every frame).
    pub fn with_commit_interval(mut self, every: Duration) -> Self {
        self.commit_every = every;
        self
    }

    /// Frames written so far (committed or not).
    pub fn frames(&self) -> u64 {
        self.committed + self.pending_frames
    }

    /// The file's name, for messages.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Adds a frame as the next one (its `index` is ignored: frames are numbered in
    /// the order written); commits if the interval has passed.
    pub fn write_frame(&mut self, frame: &SeqFrame) -> Result<(), SequenceError> {
        let index = self.frames();
        let path = self.path.as_str();
        for t in &frame.transforms {
            check_text(&t.name, "transform name", index, path)?;
            if let Some(s) = &t.status {
                check_text(s, "status", index, path)?;
            }
        }
        for (k, v) in &frame.fields {
            check_text(k, "field name", index, path)?;
            check_text(v, "value", index, path)?;
        }
        let finite = frame.timestamp_s.is_finite()
            && frame.unfiltered_timestamp_s.is_none_or(f64::is_finite)
            && frame
                .transforms
                .iter()
                .all(|t| t.matrix.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(SequenceError::Frame {
                path: path.to_string(),
                frame: index,
                field: "Timestamp".into(),
                reason: "a timestamp or transform is not finite".into(),
            });
        }
        let (sep, image_status) = match self.format {
            SequenceFormat::MetaIo => (" = ", "ImageStatus"),
            SequenceFormat::Nrrd { .. } => (":=", "ImageStatus"),
        };
        frame.push_lines(index, &mut self.pending, sep, image_status);
        self.pending_frames += 1;
        if self.last_commit.elapsed() >= self.commit_every {
            self.commit()?;
        }
        Ok(())
    }

    /// Writes the pending frames, the trailer and the new count; the file is then a
    /// complete sequence of [`SequenceWriter::frames`] frames.
    pub fn commit(&mut self) -> Result<(), SequenceError> {
        if self.failed {
            return Err(SequenceError::file(&self.path, "an earlier write failed"));
        }
        let result = self.commit_inner();
        if result.is_err() {
            self.failed = true;
        }
        result
    }

    fn commit_inner(&mut self) -> Result<(), SequenceError> {
        self.last_commit = Instant::now();
        let count = self.frames();
        let trailer = match self.format {
            SequenceFormat::MetaIo => metaio::TRAILER.as_bytes().to_vec(),
            SequenceFormat::Nrrd { gzip } => {
                nrrd::trailer(count, gzip).map_err(|e| SequenceError::io(&self.path, e))?
            }
        };
        let io = |e| SequenceError::io(&self.path, e);
        self.file
            .seek(SeekFrom::Start(self.frames_end))
            .map_err(io)?;
        self.file.write_all(&self.pending).map_err(io)?;
        self.file.write_all(&trailer).map_err(io)?;
        let frames_end = self.frames_end + self.pending.len() as u64;
        self.file
            .set_len(frames_end + trailer.len() as u64)
            .map_err(io)?;
        self.file
            .seek(SeekFrom::Start(self.count_offset))
            .map_err(io)?;
        self.file
            .write_all(padded_count(count).as_bytes())
            .map_err(io)?;
        self.file.flush().map_err(io)?;
        self.frames_end = frames_end;
        self.committed = count;
        self.pending.clear();
        self.pending_frames = 0;
        Ok(())
    }

    /// Commits what is pending and closes the file; returns the number of frames.
    pub fn finish(mut self) -> Result<u64, SequenceError> {
        self.commit()?;
        self.file
            .sync_data()
            .map_err(|e| SequenceError::io(&self.path, e))?;
        Ok(self.committed)
    }
}

impl Drop for SequenceWriter {
    fn drop(&mut self) {
        if self.pending_frames > 0 && !self.failed {
            let _ = self.commit();
        }
    }
}
