//! Key/value metadata of header version 2.

use alloc::string::{String, ToString};
use alloc::vec::Vec;

use crate::{DecodeError, EncodeError, codec::be};

/// Value encodings: IANA character-set MIBenum numbers.
///
/// # Reference
/// OpenIGTLink `v3_proposal.md` (VALUE_ENCODING); IANA "Character Sets" registry.
pub mod encoding {
    /// US-ASCII.
    pub const US_ASCII: u16 = 3;
    /// UTF-8.
    pub const UTF_8: u16 = 106;
}

/// One metadata entry: an ASCII key and a value in some character encoding.
///
/// On the wire the metadata follows the content: a metadata header (`INDEX_COUNT`
/// uint16, then per entry `KEY_SIZE` uint16, `VALUE_ENCODING` uint16, `VALUE_SIZE`
/// uint32) and the metadata proper (each key followed by its value, in index order).
///
/// # Reference
/// OpenIGTLink `v3_proposal.md` (Metadata); `igtl_header.h`
/// (`igtl_metadata_header_entry`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetadataEntry {
    /// The key.
    pub key: String,
    /// IANA MIBenum of the value's encoding ([`encoding`]).
    pub encoding: u16,
    /// The value's bytes.
    pub value: Vec<u8>,
}

impl MetadataEntry {
    /// A text entry: US-ASCII if the value is ASCII, UTF-8 otherwise.
    pub fn text(key: &str, value: &str) -> Self {
        Self {
            key: key.to_string(),
            encoding: if value.is_ascii() {
                encoding::US_ASCII
            } else {
                encoding::UTF_8
            },
            value: value.as_bytes().to_vec(),
        }
    }

    /// The value as text, if it is valid UTF-8 (which includes US-ASCII).
    pub fn value_str(&self) -> Option<&str> {
        core::str::from_utf8(&self.value).ok()
    }
}

/// Sizes of encoded metadata: (metadata header, keys and values).
pub(crate) fn sizes(entries: &[MetadataEntry]) -> Result<(u16, u32), EncodeError> {
    let count = u16::try_from(entries.len()).map_err(|_| EncodeError::MetadataTooLarge)?;
    let header = 2u32 + 8 * u32::from(count);
    let header = u16::try_from(header).map_err(|_| EncodeError::MetadataTooLarge)?;
    let mut data = 0u32;
    for e in entries {
        u16::try_from(e.key.len()).map_err(|_| EncodeError::MetadataTooLarge)?;
        let v = u32::try_from(e.value.len()).map_err(|_| EncodeError::MetadataTooLarge)?;
        data = data
            .checked_add(e.key.len() as u32)
            .and_then(|d| d.checked_add(v))
            .ok_or(EncodeError::MetadataTooLarge)?;
    }
    Ok((header, data))
}

/// Appends the metadata header and the metadata (call [`sizes`] first).
pub(crate) fn write(entries: &[MetadataEntry], out: &mut Vec<u8>) {
    out.extend_from_slice(&(entries.len() as u16).to_be_bytes());
    for e in entries {
        out.extend_from_slice(&(e.key.len() as u16).to_be_bytes());
        out.extend_from_slice(&e.encoding.to_be_bytes());
        out.extend_from_slice(&(e.value.len() as u32).to_be_bytes());
    }
    for e in entries {
        out.extend_from_slice(e.key.as_bytes());
        out.extend_from_slice(&e.value);
    }
}

/// Parses a metadata header and the metadata that follows it. An empty header means
/// no metadata.
pub(crate) fn parse(header: &[u8], data: &[u8]) -> Result<Vec<MetadataEntry>, DecodeError> {
    if header.is_empty() {
        return if data.is_empty() {
            Ok(Vec::new())
        } else {
            Err(DecodeError::BadMetadata(
                "metadata without a metadata header",
            ))
        };
    }
    if header.len() < 2 {
        return Err(DecodeError::BadMetadata(
            "metadata header shorter than 2 bytes",
        ));
    }
    let count = usize::from(be::u16_at(header, 0));
    if header.len() != 2 + 8 * count {
        return Err(DecodeError::BadMetadata(
            "metadata header size does not match its index count",
        ));
    }
    let mut entries = Vec::with_capacity(count);
    let mut at = 0usize;
    for i in 0..count {
        let base = 2 + 8 * i;
        let key_size = usize::from(be::u16_at(header, base));
        let encoding = be::u16_at(header, base + 2);
        let value_size = be::u32_at(header, base + 4) as usize;
        let key = take(data, &mut at, key_size)?;
        let value = take(data, &mut at, value_size)?;
        let key = core::str::from_utf8(key)
            .map_err(|_| DecodeError::BadMetadata("key is not text"))?
            .to_string();
        entries.push(MetadataEntry {
            key,
            encoding,
            value: value.to_vec(),
        });
    }
    if at != data.len() {
        return Err(DecodeError::BadMetadata(
            "metadata size does not match its entries",
        ));
    }
    Ok(entries)
}

fn take<'a>(data: &'a [u8], at: &mut usize, n: usize) -> Result<&'a [u8], DecodeError> {
    let end = at
        .checked_add(n)
        .filter(|&end| end <= data.len())
        .ok_or(DecodeError::BadMetadata("entry runs past the metadata"))?;
    let s = &data[*at..end];
    *at = end;
    Ok(s)
}
