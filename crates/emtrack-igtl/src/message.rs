//! Message contents: TRANSFORM, POSITION, STATUS, the queries, and everything else.

use alloc::borrow::ToOwned;
use alloc::string::String;
use alloc::vec::Vec;

use crate::{DecodeError, EncodeError, codec::be};

/// The type names this crate knows.
///
/// # Reference
/// OpenIGTLink `transform.md`, `position.md`, `status.md` (GET_ query types);
/// `query.md`.
pub mod type_names {
    /// 4×4 linear transform.
    pub const TRANSFORM: &str = "TRANSFORM";
    /// Position and quaternion.
    pub const POSITION: &str = "POSITION";
    /// Device status.
    pub const STATUS: &str = "STATUS";
    /// Query for one TRANSFORM.
    pub const GET_TRANSFORM: &str = "GET_TRANS";
    /// Query for one POSITION.
    pub const GET_POSITION: &str = "GET_POSITION";
    /// Query for one STATUS.
    pub const GET_STATUS: &str = "GET_STATUS";
}

/// STATUS codes.
///
/// # Reference
/// OpenIGTLink `status.md` (status codes); `igtl_status.h`.
pub mod status_code {
    /// 0 is not used.
    pub const INVALID: u16 = 0;
    /// OK (the default status).
    pub const OK: u16 = 1;
    /// Unknown error.
    pub const UNKNOWN_ERROR: u16 = 2;
    /// Not found (file, configuration, device).
    pub const NOT_FOUND: u16 = 4;
    /// Overflow / can't be reached (a sensor outside the calibrated volume).
    pub const OVERFLOW: u16 = 8;
    /// Illegal or unknown instruction, feature not implemented.
    pub const UNKNOWN_INSTRUCTION: u16 = 12;
    /// Device not ready (starting up).
    pub const NOT_READY: u16 = 13;
    /// Device not present (a sensor with no signal).
    pub const NOT_PRESENT: u16 = 16;
    /// Exiting, shutdown in progress.
    pub const SHUTDOWN: u16 = 19;
}

/// A `TRANSFORM` content: the upper 3×4 part of a 4×4 homogeneous matrix as 12 float32,
/// column by column: `R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ`. The translation is
/// in millimetres.
///
/// # Reference
/// OpenIGTLink `transform.md`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// The 12 values in wire order.
    pub matrix: [f32; 12],
}

/// Content size of TRANSFORM.
const TRANSFORM_SIZE: usize = 48;

impl Transform {
    /// From a rotation (row-major, `r[i][j]` is row `i`, column `j`) and a translation
    /// in millimetres.
    pub fn from_rotation_translation(r: [[f64; 3]; 3], t_mm: [f64; 3]) -> Self {
        let mut matrix = [0f32; 12];
        for col in 0..3 {
            for row in 0..3 {
                matrix[3 * col + row] = r[row][col] as f32;
            }
        }
        for i in 0..3 {
            matrix[9 + i] = t_mm[i] as f32;
        }
        Self { matrix }
    }

    /// The rotation part, row-major.
    pub fn rotation(&self) -> [[f32; 3]; 3] {
        let m = &self.matrix;
        [[m[0], m[3], m[6]], [m[1], m[4], m[7]], [m[2], m[5], m[8]]]
    }

    /// The translation in millimetres.
    pub fn translation_mm(&self) -> [f32; 3] {
        [self.matrix[9], self.matrix[10], self.matrix[11]]
    }
}

/// A `POSITION` content: position in millimetres and an orientation quaternion, 7
/// float32 in the protocol's order `X Y Z OX OY OZ W` (vector part first, scalar last).
///
/// Receivers also accept the short forms: 12 bytes (position only; identity
/// orientation) and 24 bytes (`OX OY OZ`, `W = √(1 − OX² − OY² − OZ²)`).
///
/// # Reference
/// OpenIGTLink `position.md`; `igtl_position.h` (`IGTL_POSITION_MESSAGE_DEFAULT_SIZE`
/// 28, `..._POSITON_ONLY_SIZE` 12, `..._WITH_QUATERNION3_SIZE` 24).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Position {
    /// `X Y Z` in millimetres.
    pub position_mm: [f32; 3],
    /// `OX OY OZ W`.
    pub quaternion_xyzw: [f32; 4],
}

/// A `STATUS` content: code (uint16), sub code (int64), error name (char\[20\]) and a
/// status message (the rest of the content, zero-terminated).
///
/// # Reference
/// OpenIGTLink `status.md`; `igtl_status.h` (`IGTL_STATUS_HEADER_SIZE` 30).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    /// Status code ([`status_code`]).
    pub code: u16,
    /// Device-specific sub code.
    pub subcode: i64,
    /// Short error name, at most 20 bytes ("OK", "Error", …).
    pub error_name: String,
    /// Free-text description.
    pub message: String,
}

/// Fixed part of STATUS content.
const STATUS_HEADER_SIZE: usize = 30;
/// Length of STATUS error name.
const ERROR_NAME_SIZE: usize = 20;

impl Status {
    /// A status with this code, error name and message, sub code 0.
    pub fn new(code: u16, error_name: &str, message: &str) -> Self {
        Self {
            code,
            subcode: 0,
            error_name: error_name.to_owned(),
            message: message.to_owned(),
        }
    }
}

/// A message content, by type.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// `TRANSFORM`.
    Transform(Transform),
    /// `POSITION`.
    Position(Position),
    /// `STATUS`.
    Status(Status),
    /// `GET_TRANS`: asks for one TRANSFORM of the named device (any device if the name
    /// is empty).
    GetTransform,
    /// `GET_POSITION`: asks for one POSITION.
    GetPosition,
    /// `GET_STATUS`: asks for one STATUS.
    GetStatus,
    /// A TRANSFORM, POSITION or STATUS with no content: the answer to a GET_ query when
    /// no data is available.
    ///
    /// # Reference
    /// OpenIGTLink `query.md` ("a returned message must be null body").
    Empty {
        /// The data type.
        type_name: String,
    },
    /// Any other type, content kept as bytes. Receivers skip what they do not know.
    Unknown {
        /// The type name.
        type_name: String,
        /// The content (the body, less the extended header and metadata of version 2).
        body: Vec<u8>,
    },
}

impl Message {
    /// The type name sent in the header.
    pub fn type_name(&self) -> &str {
        match self {
            Self::Transform(_) => type_names::TRANSFORM,
            Self::Position(_) => type_names::POSITION,
            Self::Status(_) => type_names::STATUS,
            Self::GetTransform => type_names::GET_TRANSFORM,
            Self::GetPosition => type_names::GET_POSITION,
            Self::GetStatus => type_names::GET_STATUS,
            Self::Empty { type_name } | Self::Unknown { type_name, .. } => type_name,
        }
    }

    /// Appends the content.
    pub(crate) fn write_content(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        match self {
            Self::Transform(t) => {
                for v in t.matrix {
                    out.extend_from_slice(&v.to_be_bytes());
                }
            }
            Self::Position(p) => {
                for v in p.position_mm.iter().chain(p.quaternion_xyzw.iter()) {
                    out.extend_from_slice(&v.to_be_bytes());
                }
            }
            Self::Status(s) => {
                let name = s.error_name.as_bytes();
                if name.len() > ERROR_NAME_SIZE {
                    return Err(EncodeError::ErrorNameTooLong { len: name.len() });
                }
                out.extend_from_slice(&s.code.to_be_bytes());
                out.extend_from_slice(&s.subcode.to_be_bytes());
                let mut field = [0u8; ERROR_NAME_SIZE];
                field[..name.len()].copy_from_slice(name);
                out.extend_from_slice(&field);
                out.extend_from_slice(s.message.as_bytes());
                out.push(0);
            }
            Self::GetTransform | Self::GetPosition | Self::GetStatus | Self::Empty { .. } => {}
            Self::Unknown { body, .. } => out.extend_from_slice(body),
        }
        Ok(())
    }

    /// Decodes a content of type `type_name`.
    pub(crate) fn parse_content(type_name: &str, content: &[u8]) -> Result<Self, DecodeError> {
        let data_type = matches!(
            type_name,
            type_names::TRANSFORM | type_names::POSITION | type_names::STATUS
        );
        if data_type && content.is_empty() {
            return Ok(Self::Empty {
                type_name: type_name.to_owned(),
            });
        }
        Ok(match type_name {
            type_names::TRANSFORM => {
                if content.len() != TRANSFORM_SIZE {
                    return Err(DecodeError::BadContentSize {
                        type_name: type_names::TRANSFORM,
                        size: content.len(),
                        expected: "48",
                    });
                }
                let mut matrix = [0f32; 12];
                for (i, v) in matrix.iter_mut().enumerate() {
                    *v = be::f32_at(content, 4 * i);
                }
                Self::Transform(Transform { matrix })
            }
            type_names::POSITION => {
                let f = |i: usize| be::f32_at(content, 4 * i);
                let position_mm = match content.len() {
                    12 | 24 | 28 => [f(0), f(1), f(2)],
                    size => {
                        return Err(DecodeError::BadContentSize {
                            type_name: type_names::POSITION,
                            size,
                            expected: "12, 24 or 28",
                        });
                    }
                };
                let quaternion_xyzw = match content.len() {
                    12 => [0.0, 0.0, 0.0, 1.0],
                    24 => {
                        let (x, y, z) = (f(3), f(4), f(5));
                        let w2 = 1.0 - x * x - y * y - z * z;
                        [x, y, z, libm::sqrtf(if w2 > 0.0 { w2 } else { 0.0 })]
                    }
                    _ => [f(3), f(4), f(5), f(6)],
                };
                Self::Position(Position {
                    position_mm,
                    quaternion_xyzw,
                })
            }
            type_names::STATUS => {
                if content.len() < STATUS_HEADER_SIZE {
                    return Err(DecodeError::BadContentSize {
                        type_name: type_names::STATUS,
                        size: content.len(),
                        expected: "at least 30",
                    });
                }
                Self::Status(Status {
                    code: be::u16_at(content, 0),
                    subcode: be::u64_at(content, 2) as i64,
                    error_name: zero_terminated_text(&content[10..STATUS_HEADER_SIZE]),
                    message: zero_terminated_text(&content[STATUS_HEADER_SIZE..]),
                })
            }
            // Query bodies are empty; anything in them is ignored.
            type_names::GET_TRANSFORM => Self::GetTransform,
            type_names::GET_POSITION => Self::GetPosition,
            type_names::GET_STATUS => Self::GetStatus,
            other => Self::Unknown {
                type_name: other.to_owned(),
                body: content.to_vec(),
            },
        })
    }
}

/// Text up to the first zero byte, invalid UTF-8 replaced.
fn zero_terminated_text(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}
