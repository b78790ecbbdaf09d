//! The 58-byte message header, its timestamp, and the extended header of version 2.

use alloc::string::String;

use crate::{DEVICE_NAME_SIZE, DecodeError, EXTENDED_HEADER_SIZE, EncodeError, HEADER_SIZE};
use crate::{TYPE_NAME_SIZE, codec::be};

/// A 64-bit OpenIGTLink timestamp: seconds since 1970-01-01 00:00:00 UTC in the upper
/// 32 bits, fractions of a second in units of 2⁻³² s in the lower 32 bits. Zero means
/// "unused".
///
/// # Reference
/// OpenIGTLink `timestamp.md` (the NTP-style fixed-point format of RFC 1305).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, PartialOrd, Ord, Hash)]
pub struct Timestamp {
    /// Whole seconds since the Unix epoch.
    pub seconds: u32,
    /// Fraction of a second, in units of 2⁻³² s.
    pub fraction: u32,
}

/// 2³², the number of fraction units in a second.
const FRACTIONS_PER_S: f64 = 4_294_967_296.0;

impl Timestamp {
    /// The "unused" timestamp.
    pub const ZERO: Self = Self {
        seconds: 0,
        fraction: 0,
    };

    /// From seconds since the Unix epoch, rounded to the nearest 2⁻³² s. Negative or
    /// NaN times give [`Timestamp::ZERO`]; times past 2106 saturate.
    pub fn from_unix_s(t_s: f64) -> Self {
        if t_s.is_nan() || t_s <= 0.0 {
            return Self::ZERO;
        }
        if t_s >= FRACTIONS_PER_S {
            return Self {
                seconds: u32::MAX,
                fraction: u32::MAX,
            };
        }
        let whole = libm::floor(t_s);
        let fraction = libm::round((t_s - whole) * FRACTIONS_PER_S);
        // `whole` < 2³² and `fraction` ≤ 2³² here: the casts are exact.
        let (seconds, fraction) = if fraction >= FRACTIONS_PER_S {
            (whole as u64 + 1, 0u64)
        } else {
            (whole as u64, fraction as u64)
        };
        if seconds > u64::from(u32::MAX) {
            return Self {
                seconds: u32::MAX,
                fraction: u32::MAX,
            };
        }
        Self {
            seconds: seconds as u32,
            fraction: fraction as u32,
        }
    }

    /// Seconds since the Unix epoch.
    pub fn to_unix_s(self) -> f64 {
        f64::from(self.seconds) + f64::from(self.fraction) / FRACTIONS_PER_S
    }

    /// The 64-bit field as sent.
    pub fn to_bits(self) -> u64 {
        (u64::from(self.seconds) << 32) | u64::from(self.fraction)
    }

    /// From the 64-bit field.
    pub fn from_bits(bits: u64) -> Self {
        Self {
            seconds: (bits >> 32) as u32,
            fraction: bits as u32,
        }
    }
}

/// The message header, big-endian on the wire:
///
/// | bytes | field | type |
/// | --- | --- | --- |
/// | 0–1 | `V` header version | uint16 |
/// | 2–13 | `TYPE` type name | char\[12\], zero-padded |
/// | 14–33 | `DEVICE_NAME` | char\[20\], zero-padded |
/// | 34–41 | `TIME_STAMP` | uint64 ([`Timestamp`]) |
/// | 42–49 | `BODY_SIZE` | uint64 |
/// | 50–57 | `CRC` of the body | uint64 ([`crate::crc64`]) |
///
/// # Reference
/// OpenIGTLink `header.md`; `igtl_header.h` (`igtl_header`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// Header version: 1 (protocols 1 and 2) or 2 (protocol 3, with extended header).
    pub version: u16,
    /// Message type, e.g. `TRANSFORM`: 1 to 12 printable ASCII characters.
    pub type_name: String,
    /// Device name, at most 20 bytes.
    pub device_name: String,
    /// When the data was generated.
    pub timestamp: Timestamp,
    /// Bytes of body after the header (extended header, content and metadata in
    /// version 2).
    pub body_size: u64,
    /// CRC-64/ECMA-182 of the body.
    pub crc: u64,
}

/// Whether a header version is one this crate reads and writes.
pub(crate) fn known_version(version: u16) -> bool {
    version == 1 || version == 2
}

/// The text of a zero-padded name field: the bytes before the first zero (or all of
/// them).
fn field_text(field: &[u8]) -> &[u8] {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    &field[..end]
}

/// Whether `name` is a valid type name: 1 to 12 printable ASCII characters.
pub(crate) fn valid_type_name(name: &[u8]) -> bool {
    !name.is_empty() && name.len() <= TYPE_NAME_SIZE && name.iter().all(|b| b.is_ascii_graphic())
}

impl Header {
    /// Parses the first 58 bytes of `bytes`, checking the version and the type name
    /// (device names that are not UTF-8 are decoded with replacement characters). The
    /// body is not looked at.
    pub fn parse(bytes: &[u8]) -> Result<Self, DecodeError> {
        let h: &[u8; HEADER_SIZE] = bytes
            .get(..HEADER_SIZE)
            .and_then(|b| b.try_into().ok())
            .ok_or(DecodeError::Truncated {
                needed: HEADER_SIZE as u64,
                available: bytes.len(),
            })?;
        let version = be::u16_at(h, 0);
        if !known_version(version) {
            return Err(DecodeError::UnsupportedVersion(version));
        }
        let type_name = field_text(&h[2..2 + TYPE_NAME_SIZE]);
        if !valid_type_name(type_name) {
            return Err(DecodeError::InvalidTypeName);
        }
        // Only a name: bytes that are not UTF-8 (a Latin-1 name, say) are replaced
        // rather than refused.
        let device = field_text(&h[14..14 + DEVICE_NAME_SIZE]);
        let device_name = String::from_utf8_lossy(device).into_owned();
        Ok(Self {
            version,
            // Checked to be ASCII above.
            type_name: type_name.iter().map(|&b| char::from(b)).collect(),
            device_name,
            timestamp: Timestamp::from_bits(be::u64_at(h, 34)),
            body_size: be::u64_at(h, 42),
            crc: be::u64_at(h, 50),
        })
    }

    /// The 58 bytes of this header.
    pub fn to_bytes(&self) -> Result<[u8; HEADER_SIZE], EncodeError> {
        if !known_version(self.version) {
            return Err(EncodeError::UnsupportedVersion(self.version));
        }
        if !valid_type_name(self.type_name.as_bytes()) {
            return Err(EncodeError::InvalidTypeName);
        }
        let device = self.device_name.as_bytes();
        if device.len() > DEVICE_NAME_SIZE {
            return Err(EncodeError::DeviceNameTooLong { len: device.len() });
        }
        let mut h = [0u8; HEADER_SIZE];
        h[0..2].copy_from_slice(&self.version.to_be_bytes());
        h[2..2 + self.type_name.len()].copy_from_slice(self.type_name.as_bytes());
        h[14..14 + device.len()].copy_from_slice(device);
        h[34..42].copy_from_slice(&self.timestamp.to_bits().to_be_bytes());
        h[42..50].copy_from_slice(&self.body_size.to_be_bytes());
        h[50..58].copy_from_slice(&self.crc.to_be_bytes());
        Ok(h)
    }
}

/// The extended header that starts the body in header version 2, big-endian:
///
/// | bytes | field | type |
/// | --- | --- | --- |
/// | 0–1 | `EXT_HEADER_SIZE` (12) | uint16 |
/// | 2–3 | `METADATA_HEADER_SIZE`: index count (2 bytes) + 8 bytes per entry | uint16 |
/// | 4–7 | `METADATA_SIZE`: bytes of keys and values | uint32 |
/// | 8–11 | `MSG_ID` | uint32 |
///
/// The body is then `extended header | content | metadata header | metadata`, so the
/// content has `BODY_SIZE − EXT_HEADER_SIZE − METADATA_HEADER_SIZE − METADATA_SIZE`
/// bytes.
///
/// # Reference
/// OpenIGTLink `v3_proposal.md`; `igtl_header.h` (`igtl_extended_header`,
/// `IGTL_EXTENDED_HEADER_SIZE`); `igtlMessageBase.cxx` (`GetMetaDataHeaderSize`
/// counts the 2-byte index count).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ExtendedHeader {
    /// Size of the extended header itself (at least 12).
    pub header_size: u16,
    /// Size of the metadata header (index count and entries).
    pub metadata_header_size: u16,
    /// Size of the metadata keys and values.
    pub metadata_size: u32,
    /// Message id.
    pub message_id: u32,
}

impl ExtendedHeader {
    /// Parses the first 12 bytes of a version-2 body.
    pub fn parse(body: &[u8]) -> Result<Self, DecodeError> {
        let e: &[u8; EXTENDED_HEADER_SIZE] = body
            .get(..EXTENDED_HEADER_SIZE)
            .and_then(|b| b.try_into().ok())
            .ok_or(DecodeError::BadExtendedHeader("body shorter than 12 bytes"))?;
        let header_size = be::u16_at(e, 0);
        if usize::from(header_size) < EXTENDED_HEADER_SIZE {
            return Err(DecodeError::BadExtendedHeader("size below 12 bytes"));
        }
        if usize::from(header_size) > body.len() {
            return Err(DecodeError::BadExtendedHeader("larger than the body"));
        }
        Ok(Self {
            header_size,
            metadata_header_size: be::u16_at(e, 2),
            metadata_size: be::u32_at(e, 4),
            message_id: be::u32_at(e, 8),
        })
    }

    /// The 12 bytes of this extended header (`header_size` is written as 12).
    pub fn to_bytes(&self) -> [u8; EXTENDED_HEADER_SIZE] {
        let mut e = [0u8; EXTENDED_HEADER_SIZE];
        e[0..2].copy_from_slice(&(EXTENDED_HEADER_SIZE as u16).to_be_bytes());
        e[2..4].copy_from_slice(&self.metadata_header_size.to_be_bytes());
        e[4..8].copy_from_slice(&self.metadata_size.to_be_bytes());
        e[8..12].copy_from_slice(&self.message_id.to_be_bytes());
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamp_fixed_point() {
        let t = Timestamp::from_unix_s(1.5);
        assert_eq!(t.seconds, 1);
        assert_eq!(t.fraction, 0x8000_0000);
        assert_eq!(t.to_unix_s(), 1.5);
        assert_eq!(Timestamp::from_bits(t.to_bits()), t);
        assert_eq!(Timestamp::from_unix_s(-3.0), Timestamp::ZERO);
        assert_eq!(Timestamp::from_unix_s(f64::NAN), Timestamp::ZERO);
        assert_eq!(Timestamp::from_unix_s(1e20).seconds, u32::MAX);
        // Rounding up to a whole second carries.
        let t = Timestamp::from_unix_s(2.0 - 1e-12);
        assert_eq!((t.seconds, t.fraction), (2, 0));
        // A 2026 time keeps sub-microsecond resolution.
        let now = 1_797_000_000.123_456_7;
        assert!((Timestamp::from_unix_s(now).to_unix_s() - now).abs() < 1e-6);
    }

    #[test]
    fn header_round_trip_and_layout() {
        let h = Header {
            version: 1,
            type_name: "TRANSFORM".into(),
            device_name: "SensorToTracker".into(),
            timestamp: Timestamp {
                seconds: 0x0102_0304,
                fraction: 0x0506_0708,
            },
            body_size: 48,
            crc: 0x1122_3344_5566_7788,
        };
        let b = h.to_bytes().unwrap();
        assert_eq!(&b[0..2], &[0, 1]);
        assert_eq!(&b[2..11], b"TRANSFORM");
        assert_eq!(&b[11..14], &[0, 0, 0]);
        assert_eq!(&b[14..29], b"SensorToTracker");
        assert_eq!(&b[34..42], &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(&b[42..50], &[0, 0, 0, 0, 0, 0, 0, 48]);
        assert_eq!(
            &b[50..58],
            &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]
        );
        assert_eq!(Header::parse(&b).unwrap(), h);
    }

    #[test]
    fn header_checks() {
        let h = Header {
            version: 1,
            type_name: "STATUS".into(),
            device_name: String::new(),
            timestamp: Timestamp::ZERO,
            body_size: 0,
            crc: 0,
        };
        let good = h.to_bytes().unwrap();
        let mut b = good;
        b[1] = 7;
        assert_eq!(Header::parse(&b), Err(DecodeError::UnsupportedVersion(7)));
        let mut b = good;
        b[2] = 0;
        assert_eq!(Header::parse(&b), Err(DecodeError::InvalidTypeName));
        let mut b = good;
        b[3] = b' ';
        assert_eq!(Header::parse(&b), Err(DecodeError::InvalidTypeName));
        let mut b = good;
        b[14] = 0xff;
        assert_eq!(Header::parse(&b).unwrap().device_name, "\u{fffd}");
        assert!(matches!(
            Header::parse(&good[..57]),
            Err(DecodeError::Truncated { needed: 58, .. })
        ));
        // A full-length device name without a terminating zero is allowed.
        let mut long = h.clone();
        long.device_name = "ABCDEFGHIJKLMNOPQRST".into();
        let b = long.to_bytes().unwrap();
        assert_eq!(Header::parse(&b).unwrap().device_name, long.device_name);
        long.device_name.push('U');
        assert_eq!(
            long.to_bytes(),
            Err(EncodeError::DeviceNameTooLong { len: 21 })
        );
    }
}
