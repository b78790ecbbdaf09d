//! Whole text files (TOML: calibration, coils, hardware) read in bounded memory: a
//! hostile input (`--gains /dev/zero`, gigabytes on standard input) ends with an error
//! after [`MAX_TEXT_FILE_BYTES`], never an allocation of its size.

use std::io::{Error, ErrorKind, Read};
use std::path::Path;

/// Largest TOML file accepted, bytes (16 MiB): a calibration or coil file is a few
/// kilobytes, so this is generous and still bounds memory (the TOML parser takes
/// several times the text's size).
pub const MAX_TEXT_FILE_BYTES: u64 = 16 << 20;

/// Reads all of `reader` as UTF-8 text, at most [`MAX_TEXT_FILE_BYTES`].
pub fn read_text(reader: impl Read) -> std::io::Result<String> {
    let mut bytes = Vec::new();
    reader
        .take(MAX_TEXT_FILE_BYTES + 1)
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > MAX_TEXT_FILE_BYTES {
        return Err(Error::new(
            ErrorKind::InvalidData,
            format!(
                "larger than the limit of {MAX_TEXT_FILE_BYTES} bytes (16 MiB) for a TOML file"
            ),
        ));
    }
    String::from_utf8(bytes)
        .map_err(|_| Error::new(ErrorKind::InvalidData, "stream did not contain valid UTF-8"))
}

/// Reads the file at `path` as UTF-8 text, at most [`MAX_TEXT_FILE_BYTES`].
pub fn read_text_file(path: &Path) -> std::io::Result<String> {
    read_text(std::fs::File::open(path)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn issue10_sweep_toml_text_is_bounded() {
        assert_eq!(read_text(&b"gains = 1\n"[..]).unwrap(), "gains = 1\n");
        let e = read_text(std::io::repeat(b'a')).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::InvalidData);
        assert!(e.to_string().contains("16 MiB"), "{e}");
        let e = read_text(&b"\xff\xfe"[..]).unwrap_err();
        assert!(e.to_string().contains("UTF-8"), "{e}");
    }
}
