//! Tracking sequence files, as PLUS (`VirtualCapture`, `SavedDataSource`) and 3D
//! Slicer's Sequences module read and write them (docs/reference.md §4.9): MetaIO
//! `.igs.mha` / `.seq.mha` and NRRD `.igs.nrrd` / `.seq.nrrd`.
//!
//! A sequence is a header and frames; a frame has a timestamp (seconds), PLUS's frame
//! number, and named transforms (`StylusToTracker`, …): each a 4×4 matrix written
//! row-major with its translation in millimetres, and a status (`OK`, `INVALID`). Both
//! file forms keep every frame's fields as header lines `Seq_Frame%04d_<Field>`; the
//! pixel data that follows is empty or a blank byte per frame for tracking-only files,
//! and is checked for its length but never decoded otherwise.
//!
//! * [`read_sequence`] reads files written by PLUS itself (both header variants: the
//!   older `DimSize = 1 1 N` with `MET_UCHAR` and the newer `DimSize = 0 0 N` with
//!   `MET_OTHER`, fields in any order, `CustomFrameFieldNames`, extra fields, compressed
//!   pixel data) in memory proportional to the header, never to a `DimSize`;
//! * [`SequenceWriter`] writes them incrementally: committed frames are a valid file at
//!   any moment (the frame count is patched in place, the trailer rewritten).
//!
//! # Reference
//! PLUS toolkit, `vtkPlusMetaImageSequenceIO` / `vtkPlusNrrdSequenceIO` (IGSIO
//! `vtkIGSIOMetaImageSequenceIO`, `vtkIGSIONrrdSequenceIO`); MetaIO
//! (`MetaImage` header keys); NRRD format 4 (teem).

mod frame;
mod metaio;
mod nrrd;
mod text;
mod writer;

use std::io::BufReader;
use std::path::Path;

pub use frame::{SeqFrame, SeqTransform};
pub use writer::SequenceWriter;

/// The longest header line accepted (1 MiB): a frame's line is a few hundred bytes.
pub const MAX_HEADER_LINE_BYTES: usize = 1 << 20;

/// Which of the two forms a file has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SequenceFormat {
    /// MetaIO (`.mha`): `Key = Value` header lines, `ElementDataFile = LOCAL` last.
    MetaIo,
    /// NRRD (`.nrrd`): `NRRD0004`, `field: value` and `Key:=value` lines, a blank line;
    /// `gzip`: `encoding: gz` (else `raw`).
    Nrrd {
        /// The pixel data gzip-compressed.
        gzip: bool,
    },
}

impl SequenceFormat {
    /// The form of a file name: `….mha` MetaIO, `….nrrd` NRRD (raw); `None` otherwise.
    pub fn from_path(path: &Path) -> Option<Self> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".mha") {
            Some(Self::MetaIo)
        } else if name.ends_with(".nrrd") {
            Some(Self::Nrrd { gzip: false })
        } else {
            None
        }
    }
}

/// A sequence file read: its header fields (the fixed MetaIO/NRRD ones and any
/// others, in file order; frame fields are not among them) and its frames.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sequence {
    /// Header fields other than the frames' (`ObjectType`, `DimSize`, `sizes`, …; NRRD
    /// key/value pairs `key:=value` too), values trimmed.
    pub header: Vec<(String, String)>,
    /// The frames, in order (`Seq_Frame0000` first).
    pub frames: Vec<SeqFrame>,
}

impl Sequence {
    /// A header field's value (the first with that key, ASCII case-insensitive).
    pub fn header_value(&self, key: &str) -> Option<&str> {
        self.header
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(key))
            .map(|(_, v)| v.as_str())
    }

    /// The transform names of the file, in order of first appearance.
    pub fn transform_names(&self) -> Vec<&str> {
        let mut names: Vec<&str> = Vec::new();
        for f in &self.frames {
            for t in &f.transforms {
                if !names.contains(&t.name.as_str()) {
                    names.push(&t.name);
                }
            }
        }
        names
    }
}

/// Why a sequence file could not be read or written; every message names the file
/// and, where there is one, the line or the frame and the field.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    /// Opening, reading or writing failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        source: std::io::Error,
    },
    /// A header line is malformed.
    #[error("{path}: line {line}: {reason}")]
    Header {
        /// The file.
        path: String,
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        reason: String,
    },
    /// A frame's field is missing or malformed.
    #[error("{path}: frame {frame}: {field}: {reason}")]
    Frame {
        /// The file.
        path: String,
        /// The frame index (`Seq_Frame%04d`).
        frame: u64,
        /// The field (`Timestamp`, `StylusToTrackerTransform`, …).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The file as a whole is inconsistent (its dimensions, its pixel data, its
    /// frame count).
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

impl SequenceError {
    pub(crate) fn file(path: &str, reason: impl Into<String>) -> Self {
        Self::File {
            path: path.to_string(),
            reason: reason.into(),
        }
    }

    pub(crate) fn io(path: &str, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_string(),
            source,
        }
    }
}

/// Reads a sequence file, MetaIO or NRRD (told apart by their first line, whatever
/// the name). Memory: the header's frames; the pixel data is streamed past.
pub fn read_sequence(path: &Path) -> Result<Sequence, SequenceError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| SequenceError::io(&name, e))?;
    read_sequence_from(BufReader::new(file), &name)
}

/// [`read_sequence`] from any reader; `name` is used in messages.
pub fn read_sequence_from<R: std::io::BufRead>(
    mut reader: R,
    name: &str,
) -> Result<Sequence, SequenceError> {
    let head = reader.fill_buf().map_err(|e| SequenceError::io(name, e))?;
    if head.starts_with(b"NRRD") {
        nrrd::read(reader, name)
    } else if head.is_empty() {
        Err(SequenceError::file(name, "empty file: not a sequence file"))
    } else {
        metaio::read(reader, name)
    }
}
