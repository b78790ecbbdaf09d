//! Whole messages: header, optional extended header and metadata, content.

use alloc::string::{String, ToString};
use alloc::vec::Vec;

use crate::header::{known_version, valid_type_name};
use crate::{DEVICE_NAME_SIZE, DecodeError, EXTENDED_HEADER_SIZE, EncodeError, HEADER_SIZE};
use crate::{ExtendedHeader, Header, Message, MetadataEntry, Timestamp, crc64, metadata};

/// One OpenIGTLink message: who sent it, when, and what.
#[derive(Debug, Clone, PartialEq)]
pub struct Packet {
    /// Header version: 1 (the default; protocols 1 and 2) or 2 (protocol 3: extended
    /// header, message id, metadata).
    pub version: u16,
    /// Device name, at most 20 bytes.
    pub device_name: String,
    /// When the data was generated.
    pub timestamp: Timestamp,
    /// Message id (header version 2 only; 0 otherwise).
    pub message_id: u32,
    /// Metadata (header version 2 only).
    pub metadata: Vec<MetadataEntry>,
    /// The content.
    pub message: Message,
}

impl Packet {
    /// A header-version-1 packet with a zero timestamp.
    pub fn new(device_name: &str, message: Message) -> Self {
        Self {
            version: 1,
            device_name: device_name.to_string(),
            timestamp: Timestamp::ZERO,
            message_id: 0,
            metadata: Vec::new(),
            message,
        }
    }

    /// The same with another header version.
    pub fn with_version(mut self, version: u16) -> Self {
        self.version = version;
        self
    }

    /// The same with a timestamp.
    pub fn with_timestamp(mut self, timestamp: Timestamp) -> Self {
        self.timestamp = timestamp;
        self
    }

    /// The same with metadata (needs header version 2).
    pub fn with_metadata(mut self, metadata: Vec<MetadataEntry>) -> Self {
        self.metadata = metadata;
        self
    }

    /// The value of a text metadata entry.
    pub fn metadata_value(&self, key: &str) -> Option<&str> {
        self.metadata
            .iter()
            .find(|e| e.key == key)
            .and_then(MetadataEntry::value_str)
    }
}

/// Encodes a packet.
pub fn encode(packet: &Packet) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::with_capacity(HEADER_SIZE + 64);
    encode_into(packet, &mut out)?;
    Ok(out)
}

/// Appends the encoded packet to `out` (on error, `out` is left as it was).
///
/// # Reference
/// OpenIGTLink `header.md` (CRC over the body); `v3_proposal.md` (body of header
/// version 2: extended header, content, metadata header, metadata).
pub fn encode_into(packet: &Packet, out: &mut Vec<u8>) -> Result<(), EncodeError> {
    if !known_version(packet.version) {
        return Err(EncodeError::UnsupportedVersion(packet.version));
    }
    if packet.version == 1 && (!packet.metadata.is_empty() || packet.message_id != 0) {
        return Err(EncodeError::MetadataNeedsVersion2);
    }
    let type_name = packet.message.type_name();
    if !valid_type_name(type_name.as_bytes()) {
        return Err(EncodeError::InvalidTypeName);
    }
    if packet.device_name.len() > DEVICE_NAME_SIZE {
        return Err(EncodeError::DeviceNameTooLong {
            len: packet.device_name.len(),
        });
    }
    let sizes = if packet.version >= 2 {
        Some(metadata::sizes(&packet.metadata)?)
    } else {
        None
    };
    let start = out.len();
    out.resize(start + HEADER_SIZE, 0);
    if let Some((metadata_header_size, metadata_size)) = sizes {
        let ext = ExtendedHeader {
            header_size: EXTENDED_HEADER_SIZE as u16,
            metadata_header_size,
            metadata_size,
            message_id: packet.message_id,
        };
        out.extend_from_slice(&ext.to_bytes());
    }
    if let Err(e) = packet.message.write_content(out) {
        out.truncate(start);
        return Err(e);
    }
    if sizes.is_some() {
        metadata::write(&packet.metadata, out);
    }
    let body = &out[start + HEADER_SIZE..];
    let header = Header {
        version: packet.version,
        type_name: type_name.to_string(),
        device_name: packet.device_name.clone(),
        timestamp: packet.timestamp,
        body_size: body.len() as u64,
        crc: crc64(body),
    };
    match header.to_bytes() {
        Ok(h) => {
            out[start..start + HEADER_SIZE].copy_from_slice(&h);
            Ok(())
        }
        Err(e) => {
            out.truncate(start);
            Err(e)
        }
    }
}

/// Decodes the message at the start of `bytes`; returns it and the bytes it used.
/// Bytes after the message are left alone.
pub fn decode(bytes: &[u8]) -> Result<(Packet, usize), DecodeError> {
    let header = Header::parse(bytes)?;
    let needed = (HEADER_SIZE as u64).saturating_add(header.body_size);
    let total = usize::try_from(needed)
        .ok()
        .filter(|&n| n <= bytes.len())
        .ok_or(DecodeError::Truncated {
            needed,
            available: bytes.len(),
        })?;
    let packet = decode_body(&header, &bytes[HEADER_SIZE..total])?;
    Ok((packet, total))
}

/// Decodes a body of `header` (exactly `header.body_size` bytes), checking its CRC.
pub fn decode_body(header: &Header, body: &[u8]) -> Result<Packet, DecodeError> {
    if body.len() as u64 != header.body_size {
        return Err(DecodeError::Truncated {
            needed: (HEADER_SIZE as u64).saturating_add(header.body_size),
            available: HEADER_SIZE + body.len(),
        });
    }
    if !known_version(header.version) {
        return Err(DecodeError::UnsupportedVersion(header.version));
    }
    let computed = crc64(body);
    if computed != header.crc {
        return Err(DecodeError::CrcMismatch {
            header: header.crc,
            computed,
        });
    }
    let (content, message_id, metadata) = if header.version >= 2 {
        let ext = ExtendedHeader::parse(body)?;
        let after_ext = &body[usize::from(ext.header_size)..];
        let metadata_total = u64::from(ext.metadata_header_size) + u64::from(ext.metadata_size);
        let content_len = (after_ext.len() as u64)
            .checked_sub(metadata_total)
            .ok_or(DecodeError::BadMetadata("metadata larger than the body"))?
            as usize;
        let (content, meta) = after_ext.split_at(content_len);
        let (meta_header, meta_data) = meta.split_at(usize::from(ext.metadata_header_size));
        let entries = metadata::parse(meta_header, meta_data)?;
        (content, ext.message_id, entries)
    } else {
        (body, 0, Vec::new())
    };
    Ok(Packet {
        version: header.version,
        device_name: header.device_name.clone(),
        timestamp: header.timestamp,
        message_id,
        metadata,
        message: Message::parse_content(&header.type_name, content)?,
    })
}

/// Big-endian reads at offsets that the callers have bounds-checked. Out-of-range
/// reads (a bug) give zeros in release builds rather than a panic.
pub(crate) mod be {
    fn array<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
        match at.checked_add(N).and_then(|end| b.get(at..end)) {
            Some(s) => s.try_into().unwrap_or([0; N]),
            None => {
                debug_assert!(false, "read of {N} bytes at {at} past {}", b.len());
                [0; N]
            }
        }
    }
    pub(crate) fn u16_at(b: &[u8], at: usize) -> u16 {
        u16::from_be_bytes(array(b, at))
    }
    pub(crate) fn u32_at(b: &[u8], at: usize) -> u32 {
        u32::from_be_bytes(array(b, at))
    }
    pub(crate) fn u64_at(b: &[u8], at: usize) -> u64 {
        u64::from_be_bytes(array(b, at))
    }
    pub(crate) fn f32_at(b: &[u8], at: usize) -> f32 {
        f32::from_be_bytes(array(b, at))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Position, Status, Transform, status_code};
    use alloc::vec;

    fn transform() -> Transform {
        Transform::from_rotation_translation(
            [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            [120.5, -33.25, 250.0],
        )
    }

    #[test]
    fn transform_layout() {
        let p = Packet::new("SensorToTracker", Message::Transform(transform()));
        let b = encode(&p).unwrap();
        assert_eq!(b.len(), 106);
        let f = |i: usize| f32::from_be_bytes(b[58 + 4 * i..62 + 4 * i].try_into().unwrap());
        // Columns: first column (0, 1, 0), second (−1, 0, 0).
        assert_eq!([f(0), f(1), f(2)], [0.0, 1.0, 0.0]);
        assert_eq!([f(3), f(4), f(5)], [-1.0, 0.0, 0.0]);
        assert_eq!([f(9), f(10), f(11)], [120.5, -33.25, 250.0]);
        assert_eq!(
            u64::from_be_bytes(b[50..58].try_into().unwrap()),
            crc64(&b[58..])
        );
        assert_eq!(decode(&b).unwrap(), (p, 106));
    }

    #[test]
    fn version_2_layout_with_metadata() {
        let p = Packet::new("SensorToTracker", Message::Transform(transform()))
            .with_version(2)
            .with_metadata(vec![MetadataEntry::text("TransformStatus", "OK")]);
        let mut p = p;
        p.message_id = 7;
        let b = encode(&p).unwrap();
        let body = &b[58..];
        // Extended header: 12, metadata header 2 + 8, metadata 15 + 2, id 7.
        assert_eq!(&body[0..12], &[0, 12, 0, 10, 0, 0, 0, 17, 0, 0, 0, 7]);
        assert_eq!(body.len(), 12 + 48 + 10 + 17);
        let meta = &body[60..];
        assert_eq!(&meta[0..10], &[0, 1, 0, 15, 0, 3, 0, 0, 0, 2]);
        assert_eq!(&meta[10..], b"TransformStatusOK");
        let (back, n) = decode(&b).unwrap();
        assert_eq!(n, b.len());
        assert_eq!(back.metadata_value("TransformStatus"), Some("OK"));
        assert_eq!(back, p);
    }

    #[test]
    fn status_and_position_and_queries() {
        let s = Packet::new(
            "emtrack",
            Message::Status(Status::new(status_code::OK, "OK", "streaming")),
        );
        let b = encode(&s).unwrap();
        assert_eq!(b.len(), 58 + 30 + 9 + 1);
        assert_eq!(*b.last().unwrap(), 0);
        assert_eq!(decode(&b).unwrap().0, s);

        let p = Packet::new(
            "Tool",
            Message::Position(Position {
                position_mm: [1.0, 2.0, 3.0],
                quaternion_xyzw: [0.0, 0.0, 0.6, 0.8],
            }),
        );
        let b = encode(&p).unwrap();
        assert_eq!(b.len(), 58 + 28);
        assert_eq!(decode(&b).unwrap().0, p);

        for q in [
            Message::GetTransform,
            Message::GetPosition,
            Message::GetStatus,
        ] {
            let p = Packet::new("", q);
            let b = encode(&p).unwrap();
            assert_eq!(b.len(), 58);
            assert_eq!(decode(&b).unwrap().0, p);
        }
        let empty = Packet::new(
            "Other",
            Message::Empty {
                type_name: "TRANSFORM".into(),
            },
        );
        assert_eq!(decode(&encode(&empty).unwrap()).unwrap().0, empty);
    }

    #[test]
    fn short_position_forms() {
        let mut b = encode(&Packet::new(
            "T",
            Message::Unknown {
                type_name: "POSITION".into(),
                body: [1f32, 2.0, 3.0, 0.0, 0.6, 0.0]
                    .iter()
                    .flat_map(|v| v.to_be_bytes())
                    .collect(),
            },
        ))
        .unwrap();
        match decode(&b).unwrap().0.message {
            Message::Position(p) => {
                assert_eq!(p.quaternion_xyzw[1], 0.6);
                assert!((p.quaternion_xyzw[3] - 0.8).abs() < 1e-6);
            }
            m => panic!("{m:?}"),
        }
        b.truncate(58 + 12);
        b[42..50].copy_from_slice(&12u64.to_be_bytes());
        let crc = crc64(&b[58..]);
        b[50..58].copy_from_slice(&crc.to_be_bytes());
        match decode(&b).unwrap().0.message {
            Message::Position(p) => assert_eq!(p.quaternion_xyzw, [0.0, 0.0, 0.0, 1.0]),
            m => panic!("{m:?}"),
        }
    }

    #[test]
    fn errors() {
        let p = Packet::new("SensorToTracker", Message::Transform(transform()));
        let mut b = encode(&p).unwrap();
        assert!(matches!(
            decode(&b[..100]),
            Err(DecodeError::Truncated {
                needed: 106,
                available: 100
            })
        ));
        b[70] ^= 1;
        assert!(matches!(decode(&b), Err(DecodeError::CrcMismatch { .. })));
        // A TRANSFORM with a wrong content size.
        let odd = Packet::new(
            "X",
            Message::Unknown {
                type_name: "TRANSFORM".into(),
                body: vec![0; 47],
            },
        );
        assert!(matches!(
            decode(&encode(&odd).unwrap()),
            Err(DecodeError::BadContentSize { size: 47, .. })
        ));
        // Version 1 cannot carry metadata.
        let meta = p.clone().with_metadata(vec![MetadataEntry::text("k", "v")]);
        assert_eq!(encode(&meta), Err(EncodeError::MetadataNeedsVersion2));
        let long = Packet::new(
            "",
            Message::Status(Status::new(1, "ABCDEFGHIJKLMNOPQRSTU", "")),
        );
        assert_eq!(
            encode(&long),
            Err(EncodeError::ErrorNameTooLong { len: 21 })
        );
        let mut out = vec![9u8];
        assert!(encode_into(&long, &mut out).is_err());
        assert_eq!(out, [9]);
    }

    #[test]
    fn unknown_types_pass_through() {
        let p = Packet::new(
            "Probe",
            Message::Unknown {
                type_name: "IMAGE".into(),
                body: vec![1, 2, 3],
            },
        );
        assert_eq!(decode(&encode(&p).unwrap()).unwrap().0, p);
    }
}
