//! Error types: small enums, no allocation.

/// Why bytes are not an OpenIGTLink message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// Fewer bytes than the header or its body size needs.
    #[error("truncated message: {needed} bytes needed, {available} available")]
    Truncated {
        /// Bytes the message needs (header + body).
        needed: u64,
        /// Bytes given.
        available: usize,
    },
    /// A header version other than 1 or 2.
    #[error("unsupported header version {0} (1 and 2 are defined)")]
    UnsupportedVersion(u16),
    /// The type name is empty or not printable ASCII.
    #[error("type name is empty or not printable ASCII")]
    InvalidTypeName,
    /// The body is larger than the receiver accepts.
    #[error("body of {size} bytes exceeds the limit of {limit} bytes")]
    BodyTooLarge {
        /// `BODY_SIZE` of the header.
        size: u64,
        /// The receiver's limit.
        limit: u64,
    },
    /// The CRC in the header is not the CRC-64/ECMA-182 of the body.
    #[error("CRC mismatch: header says {header:#018x}, body has {computed:#018x}")]
    CrcMismatch {
        /// CRC field of the header.
        header: u64,
        /// CRC of the body as received.
        computed: u64,
    },
    /// The extended header (header version 2) is inconsistent with the body.
    #[error("invalid extended header: {0}")]
    BadExtendedHeader(&'static str),
    /// The metadata (header version 2) is inconsistent.
    #[error("invalid metadata: {0}")]
    BadMetadata(&'static str),
    /// A known message type whose content has a size its format does not allow.
    #[error("{type_name} content of {size} bytes (expected {expected})")]
    BadContentSize {
        /// The message type.
        type_name: &'static str,
        /// Content bytes received.
        size: usize,
        /// What the format allows.
        expected: &'static str,
    },
}

/// Why a message cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A header version other than 1 or 2.
    #[error("unsupported header version {0} (1 and 2 are defined)")]
    UnsupportedVersion(u16),
    /// The device name does not fit its 20-byte field.
    #[error("device name of {len} bytes does not fit 20 bytes")]
    DeviceNameTooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// A type name that is empty, longer than 12 bytes or not printable ASCII.
    #[error("type name must be 1 to 12 printable ASCII characters")]
    InvalidTypeName,
    /// The STATUS error name does not fit its 20-byte field.
    #[error("status error name of {len} bytes does not fit 20 bytes")]
    ErrorNameTooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// Metadata or a message id was given for header version 1, which has no place
    /// for them.
    #[error("metadata and message ids need header version 2")]
    MetadataNeedsVersion2,
    /// More metadata than the 16/32-bit size fields can describe.
    #[error("metadata too large for its size fields")]
    MetadataTooLarge,
}
