//! # emtrack-igtl
//!
//! OpenIGTLink encoding and decoding with no I/O, for emtrack's pose stream (docs/reference.md §5).
//!
//! * the 58-byte big-endian message header ([`Header`]): header version, type name,
//!   device name, timestamp (seconds + 2⁻³² fractions, [`Timestamp`]), body size and the
//!   CRC-64/ECMA-182 of the body ([`crc64`]);
//! * header version 2 (OpenIGTLink protocol 3): the 12-byte extended header
//!   ([`ExtendedHeader`]), message id and key/value metadata ([`MetadataEntry`]);
//! * message contents ([`Message`]): `TRANSFORM`, `POSITION`, `STATUS`, the queries
//!   `GET_TRANS`, `GET_POSITION`, `GET_STATUS`, null-body replies, and any other type
//!   kept as raw bytes;
//! * [`encode`] / [`decode`] of whole messages ([`Packet`]) and a [`StreamDecoder`] that
//!   takes bytes as they arrive from a socket and bounds the body size.
//!
//! Decoding is total: any byte sequence gives a packet or a [`DecodeError`], never a
//! panic (fuzzed in `tests/fuzz.rs`).
//!
//! ```
//! use emtrack_igtl::{decode, encode, Message, Packet, Timestamp, Transform};
//!
//! let t = Transform::from_rotation_translation(
//!     [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
//!     [100.0, -20.0, 5.5], // millimetres
//! );
//! let packet = Packet::new("SensorToTracker", Message::Transform(t))
//!     .with_timestamp(Timestamp::from_unix_s(1.5));
//! let bytes = encode(&packet).unwrap();
//! assert_eq!(bytes.len(), 58 + 48);
//! let (back, used) = decode(&bytes).unwrap();
//! assert_eq!(used, bytes.len());
//! assert_eq!(back, packet);
//! ```
//!
//! # Reference
//! OpenIGTLink protocol description, version 3.0 (`Documents/Protocol/` of the
//! openigtlink/OpenIGTLink repository): `header.md`, `timestamp.md`, `transform.md`,
//! `position.md`, `status.md`, `query.md`, `v3_proposal.md`; the C library's
//! `igtl_header.h`, `igtl_status.h`, `igtl_position.h` for sizes.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

extern crate alloc;

mod codec;
mod crc64;
mod error;
mod header;
mod message;
mod metadata;
mod stream;

pub use codec::{Packet, decode, decode_body, encode, encode_into};
pub use crc64::crc64;
pub use error::{DecodeError, EncodeError};
pub use header::{ExtendedHeader, Header, Timestamp};
pub use message::{Message, Position, Status, Transform, status_code, type_names};
pub use metadata::{MetadataEntry, encoding};
pub use stream::StreamDecoder;

/// Size of the message header in bytes.
///
/// # Reference
/// OpenIGTLink `header.md` (`IGTL_HEADER_SIZE`).
pub const HEADER_SIZE: usize = 58;

/// Size of the extended header of header version 2, in bytes.
///
/// # Reference
/// OpenIGTLink `igtl_header.h` (`IGTL_EXTENDED_HEADER_SIZE`), `v3_proposal.md`.
pub const EXTENDED_HEADER_SIZE: usize = 12;

/// Length of the type-name field (`char[12]`, zero-padded).
pub const TYPE_NAME_SIZE: usize = 12;

/// Length of the device-name field (`char[20]`, zero-padded).
pub const DEVICE_NAME_SIZE: usize = 20;

/// The port OpenIGTLink servers listen on by default (3D Slicer's OpenIGTLinkIF, PLUS).
pub const DEFAULT_PORT: u16 = 18944;
