//! NRRD sequence files (`.igs.nrrd`, `.seq.nrrd`): `NRRD0004`, `field: value` lines,
//! the frames as key/value pairs `Seq_Frame0000_<Field>:=value`, a blank line, then the
//! pixel data (`encoding: raw` or `gz`); emtrack writes a 1×1 `uint8` blank image per
//! frame (`sizes: 1 1 N`), as PLUS does for tracking-only data.

use std::io::{BufRead, Write};

use flate2::Compression;
use flate2::bufread::MultiGzDecoder;
use flate2::write::GzEncoder;

use super::frame::{FrameFields, split_frame_key};
use super::metaio::truncate;
use super::text::{HeaderLines, padded_count, remaining_bytes, unsigned_list};
use super::{Sequence, SequenceError};

/// The header up to the frames for `count` frames, and the byte offset of the padded
/// count.
pub(super) fn header(count: u64, gzip: bool) -> (Vec<u8>, u64) {
    let mut out = format!(
        "NRRD0004\n\
         # Complete NRRD file format specification at:\n\
         # http://teem.sourceforge.net/nrrd/format.html\n\
         # Written by emtrack {}: tracking only, a blank 1x1 image per frame\n\
         dimension: 3\n\
         encoding: {}\n\
         endian: little\n\
         kinds: domain domain list\n\
         sizes: 1 1",
        env!("CARGO_PKG_VERSION"),
        if gzip { "gz" } else { "raw" }
    )
    .into_bytes();
    let offset = out.len() as u64;
    out.extend_from_slice(padded_count(count).as_bytes());
    out.extend_from_slice(
        b"\nspace dimension: 2\nspace directions: (1,0) (0,1) none\nspace origin: (0,0)\ntype: uint8\n",
    );
    (out, offset)
}

/// What follows the frames: the blank line and `count` blank pixels.
pub(super) fn trailer(count: u64, gzip: bool) -> std::io::Result<Vec<u8>> {
    let zeros = vec![0u8; usize::try_from(count).unwrap_or(usize::MAX)];
    let mut out = b"\n".to_vec();
    if gzip {
        let mut enc = GzEncoder::new(out, Compression::default());
        enc.write_all(&zeros)?;
        out = enc.finish()?;
    } else {
        out.extend_from_slice(&zeros);
    }
    Ok(out)
}

/// Bytes of one sample of an NRRD `type`.
fn type_bytes(t: &str) -> Option<u64> {
    Some(match t {
        "uint8" | "uchar" | "unsigned char" | "uint8_t" | "int8" | "signed char" | "int8_t" => 1,
        "int16" | "short" | "short int" | "signed short" | "signed short int" | "int16_t"
        | "uint16" | "ushort" | "unsigned short" | "unsigned short int" | "uint16_t" => 2,
        "int32" | "int" | "signed int" | "int32_t" | "uint32" | "uint" | "unsigned int"
        | "uint32_t" | "float" => 4,
        "int64"
        | "longlong"
        | "long long"
        | "long long int"
        | "int64_t"
        | "uint64"
        | "ulonglong"
        | "unsigned long long"
        | "unsigned long long int"
        | "uint64_t"
        | "double" => 8,
        _ => return None,
    })
}

pub(super) fn read<R: BufRead>(mut reader: R, name: &str) -> Result<Sequence, SequenceError> {
    let mut lines = HeaderLines::new(&mut reader, name);
    let mut header: Vec<(String, String)> = Vec::new();
    let mut frames = FrameFields::default();
    let mut ended = false;
    while let Some(line) = lines.next_line()? {
        if lines.line == 1 {
            if !line.starts_with("NRRD000") {
                return Err(lines.error("not an NRRD file: expected NRRD0004"));
            }
            continue;
        }
        if line.is_empty() {
            ended = true;
            break;
        }
        if line.starts_with('#') {
            continue;
        }
        if let Some((key, value)) = line.split_once(":=") {
            match split_frame_key(key) {
                Some(Ok((index, field))) => frames
                    .add(index, field, value)
                    .map_err(|r| lines.error(r))?,
                Some(Err(reason)) => return Err(lines.error(reason)),
                None => header.push((key.to_string(), value.trim().to_string())),
            }
        } else if let Some((field, value)) = line.split_once(": ") {
            header.push((field.trim().to_string(), value.trim().to_string()));
        } else {
            return Err(lines.error(format!(
                "expected \"field: value\" or \"key:=value\", found {:?}",
                truncate(&line)
            )));
        }
    }
    let get = |key: &str| {
        header
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    };
    let detached = get("data file").or(get("datafile")).is_some();
    if !ended && !detached {
        return Err(SequenceError::file(
            name,
            format!(
                "truncated header: no blank line after line {} (the end of an NRRD header)",
                lines.line
            ),
        ));
    }
    let sizes_text = get("sizes").ok_or_else(|| SequenceError::file(name, "no sizes field"))?;
    let sizes = unsigned_list(sizes_text)
        .filter(|s| !s.is_empty())
        .ok_or_else(|| {
            SequenceError::file(name, format!("sizes {sizes_text:?}: expected counts"))
        })?;
    if let Some(d) = get("dimension")
        && d.parse::<usize>().ok() != Some(sizes.len())
    {
        return Err(SequenceError::file(
            name,
            format!("dimension {d} but sizes has {} counts", sizes.len()),
        ));
    }
    let count = *sizes.last().expect("sizes is not empty");
    if !detached {
        let t = get("type").ok_or_else(|| SequenceError::file(name, "no type field"))?;
        let bytes = type_bytes(t)
            .ok_or_else(|| SequenceError::file(name, format!("type {t:?} unknown")))?;
        let total = sizes
            .iter()
            .fold(u128::from(bytes), |a, &s| a * u128::from(s));
        let expected = u64::try_from(total)
            .map_err(|_| SequenceError::file(name, format!("sizes {sizes_text}: too large")))?;
        let encoding = get("encoding").unwrap_or("");
        let found = match encoding {
            "raw" => remaining_bytes(lines.reader, expected, name)?,
            "gz" | "gzip" => {
                remaining_bytes(&mut MultiGzDecoder::new(lines.reader), expected, name).map_err(
                    |e| SequenceError::file(name, format!("pixel data (encoding: gz): {e}")),
                )?
            }
            other => {
                return Err(SequenceError::file(
                    name,
                    format!("encoding {other:?}: only raw and gz are read"),
                ));
            }
        };
        if found != expected {
            let found = if found > expected {
                "more".to_string()
            } else {
                found.to_string()
            };
            return Err(SequenceError::file(
                name,
                format!(
                    "pixel data: sizes {sizes_text} of {t} means {expected} bytes \
                     ({encoding}), the file has {found} (wrong sizes, or a truncated file?)"
                ),
            ));
        }
    }
    let frames = frames.finish(count, name)?;
    Ok(Sequence { header, frames })
}
