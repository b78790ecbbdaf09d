//! MetaIO sequence files (`.igs.mha`, `.seq.mha`): `Key = Value` lines from
//! `ObjectType = Image` to `ElementDataFile = LOCAL`, the frames' fields among them,
//! then the pixel data (none for `DimSize = 0 0 N`, a byte per frame for the older
//! `1 1 N` `MET_UCHAR`).

use std::io::BufRead;

use super::frame::{FrameFields, split_frame_key};
use super::text::{HeaderLines, padded_count, remaining_bytes, unsigned_list};
use super::{Sequence, SequenceError};

/// The fixed header as emtrack writes it, before `DimSize` (the order of the issue and
/// of PLUS's older writer).
const FIXED_HEADER: &str = "ObjectType = Image\n\
NDims = 3\n\
BinaryData = True\n\
BinaryDataByteOrderMSB = False\n\
CompressedData = False\n\
TransformMatrix = 1 0 0 0 1 0 0 0 1\n\
Offset = 0 0 0\n\
CenterOfRotation = 0 0 0\n\
AnatomicalOrientation = RAI\n\
ElementSpacing = 1 1 1\n";

/// The last header line.
pub(super) const TRAILER: &str = "ElementDataFile = LOCAL\n";

/// The header up to the frames for `count` frames, and the byte offset of the padded
/// count (patched in place as frames are added).
pub(super) fn header(count: u64) -> (Vec<u8>, u64) {
    let mut out = FIXED_HEADER.as_bytes().to_vec();
    out.extend_from_slice(b"DimSize = 0 0");
    let offset = out.len() as u64;
    out.extend_from_slice(padded_count(count).as_bytes());
    out.extend_from_slice(b"\nElementType = MET_OTHER\n");
    (out, offset)
}

/// Bytes of one element of a MetaIO `ElementType` (`MET_OTHER`: none).
fn element_bytes(element_type: &str) -> Option<u64> {
    Some(match element_type {
        "MET_CHAR" | "MET_UCHAR" => 1,
        "MET_SHORT" | "MET_USHORT" => 2,
        "MET_INT" | "MET_UINT" | "MET_LONG" | "MET_ULONG" | "MET_FLOAT" => 4,
        "MET_LONG_LONG" | "MET_ULONG_LONG" | "MET_DOUBLE" => 8,
        "MET_OTHER" => 0,
        _ => return None,
    })
}

pub(super) fn read<R: BufRead>(mut reader: R, name: &str) -> Result<Sequence, SequenceError> {
    let mut lines = HeaderLines::new(&mut reader, name);
    let mut header: Vec<(String, String)> = Vec::new();
    let mut frames = FrameFields::default();
    let mut data_file = None;
    while let Some(line) = lines.next_line()? {
        let Some((key, value)) = line.split_once('=') else {
            let reason = if lines.line == 1 {
                "not a MetaIO sequence file: expected \"ObjectType = Image\"".to_string()
            } else {
                format!("expected \"Key = Value\", found {:?}", truncate(&line))
            };
            return Err(lines.error(reason));
        };
        let (key, value) = (key.trim().to_string(), value.trim().to_string());
        if lines.line == 1 && !(key == "ObjectType" && value == "Image") {
            return Err(lines.error(format!(
                "not a MetaIO sequence file: the first line is {:?}, not \"ObjectType = Image\"",
                truncate(&line)
            )));
        }
        match split_frame_key(&key) {
            Some(Ok((index, field))) => frames
                .add(index, field, &value)
                .map_err(|r| lines.error(r))?,
            Some(Err(reason)) => return Err(lines.error(reason)),
            None if key == "ElementDataFile" => {
                data_file = Some(value);
                break;
            }
            None => header.push((key, value)),
        }
    }
    let Some(data_file) = data_file else {
        return Err(SequenceError::file(
            name,
            format!(
                "truncated header: no \"ElementDataFile = LOCAL\" line after line {} (the \
                 header's last line)",
                lines.line
            ),
        ));
    };
    let get = |key: &str| {
        header
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    };
    let dims =
        get("DimSize").ok_or_else(|| SequenceError::file(name, "no DimSize in the header"))?;
    let dims = match unsigned_list(dims).as_deref() {
        Some(&[a, b, n]) => [a, b, n],
        _ => {
            return Err(SequenceError::file(
                name,
                format!("DimSize {dims:?}: expected three counts (columns rows frames)"),
            ));
        }
    };
    let count = dims[2];
    if data_file == "LOCAL" {
        check_pixel_data(lines.reader, name, &header, dims)?;
    }
    header.push(("ElementDataFile".into(), data_file));
    let frames = frames.finish(count, name)?;
    Ok(Sequence { header, frames })
}

/// The pixel data after the header has the length its dimensions (or
/// `CompressedDataSize`) say; it is read past, not kept.
fn check_pixel_data<R: BufRead>(
    reader: &mut R,
    name: &str,
    header: &[(String, String)],
    dims: [u64; 3],
) -> Result<(), SequenceError> {
    let get = |key: &str| {
        header
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    };
    let compressed = get("CompressedData").is_some_and(|v| v.eq_ignore_ascii_case("true"));
    let expected = if compressed {
        match get("CompressedDataSize").map(str::parse::<u64>) {
            Some(Ok(n)) => n,
            Some(Err(_)) => {
                return Err(SequenceError::file(
                    name,
                    "CompressedDataSize is not a count",
                ));
            }
            // Without a size the compressed stream cannot be checked here.
            None => return Ok(()),
        }
    } else {
        let element_type = get("ElementType")
            .ok_or_else(|| SequenceError::file(name, "no ElementType in the header"))?;
        let bytes = element_bytes(element_type).ok_or_else(|| {
            SequenceError::file(
                name,
                format!("ElementType {element_type:?} is not a MetaIO type"),
            )
        })?;
        let channels = match get("ElementNumberOfChannels").map(str::parse::<u64>) {
            None => 1,
            Some(Ok(n)) => n,
            Some(Err(_)) => {
                return Err(SequenceError::file(
                    name,
                    "ElementNumberOfChannels is not a count",
                ));
            }
        };
        let pixels = u128::from(dims[0]) * u128::from(dims[1]) * u128::from(dims[2]);
        if bytes == 0 && pixels > 0 {
            return Err(SequenceError::file(
                name,
                format!(
                    "ElementType MET_OTHER with DimSize {} {} {}: the pixel data has no size",
                    dims[0], dims[1], dims[2]
                ),
            ));
        }
        let total = pixels * u128::from(bytes) * u128::from(channels);
        u64::try_from(total).map_err(|_| {
            SequenceError::file(name, format!("DimSize {dims:?}: pixel data too large"))
        })?
    };
    let found = remaining_bytes(reader, expected, name)?;
    if found != expected {
        let found = if found > expected {
            "more".to_string()
        } else {
            found.to_string()
        };
        return Err(SequenceError::file(
            name,
            format!(
                "pixel data: the header (DimSize {} {} {}) means {expected} bytes after \
                 ElementDataFile, the file has {found} (wrong DimSize, or a truncated file?)",
                dims[0], dims[1], dims[2]
            ),
        ));
    }
    Ok(())
}

/// A line quoted in a message: its first 60 characters.
pub(super) fn truncate(line: &str) -> &str {
    match line.char_indices().nth(60) {
        Some((i, _)) => &line[..i],
        None => line,
    }
}
