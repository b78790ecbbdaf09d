//! OpenIGTLink device names of transforms in PLUS's `<From>To<To>` convention
//! (`StylusToTracker`, `StylusTipToReference`), checked so that a PLUS or 3D Slicer
//! client reads back exactly the frames we meant.
//!
//! A device name is the header's `char[20]` field: at most 20 bytes
//! ([`MAX_DEVICE_NAME_BYTES`]). A longer name is cut by the receiver (3D Slicer shows
//! `StylusTipToStylusSen` for `StylusTipToStylusSensor`), so it is refused here.
//!
//! PLUS (IGSIO's `igsioTransformName::SetTransformName`) splits a name at the one
//! `"To"` that is followed by an upper-case character (or a digit, which `toupper`
//! leaves unchanged): a name with none or with two such places is refused, the part
//! after `To` is cut at `"Transform"`, and both parts get an upper-case first letter.
//! A frame name is therefore: ASCII letters and digits, starting with an upper-case
//! letter, without `"Transform"`, without a `"To"` followed by an upper-case letter or
//! a digit, and not ending in `"To"` (which would make `…ToTo…`).
//!
//! # Reference
//! OpenIGTLink `header.md` (`DEVICE_NAME`, `char[20]`); IGSIO
//! `Source/IGSIOCommon/igsioCommon.cxx` (`igsioTransformName::SetTransformName`,
//! `Capitalize`); PLUS user manual, "Coordinate systems" (`FromToTo` naming).

use core::fmt;

/// Largest device name, bytes (the header's `char[20]` field).
///
/// # Reference
/// OpenIGTLink `header.md`; `igtl_header.h` (`IGTL_HEADER_NAME_SIZE` 20).
pub const MAX_DEVICE_NAME_BYTES: usize = 20;

/// The tracker's own frame (the transmitter frame), the `To` part of `<Name>ToTracker`.
pub const TRACKER_FRAME: &str = "Tracker";

/// The suffix of a tool's tip frame: the tip of `Stylus` is the frame `StylusTip`.
pub const TIP_SUFFIX: &str = "Tip";

/// Why a frame or device name was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The name is empty.
    #[error("the name is empty")]
    Empty,
    /// A character other than an ASCII letter or digit.
    #[error(
        "{found:?} is not allowed: only ASCII letters and digits (an OpenIGTLink/PLUS frame name)"
    )]
    BadCharacter {
        /// The character.
        found: char,
    },
    /// The first character is not an upper-case ASCII letter (PLUS capitalizes it, so
    /// the name would come back changed).
    #[error("must start with an upper-case letter (PLUS capitalizes frame names)")]
    NotCapitalized,
    /// `To` followed by an upper-case letter or a digit, or `To` at the end: PLUS would
    /// split the transform name there.
    #[error(
        "must not contain \"To\" followed by an upper-case letter or digit, nor end in \"To\" (PLUS splits <From>To<To> names there)"
    )]
    AmbiguousTo,
    /// Contains `Transform`, which PLUS cuts off the `To` part of a name.
    #[error("must not contain \"Transform\" (PLUS cuts it off transform names)")]
    ContainsTransform,
    /// The device name is longer than the header's field.
    #[error(
        "device name {name} is {len} bytes, longer than OpenIGTLink's {max}-byte device name",
        name = DeviceNameDisplay(bytes, *len),
        max = MAX_DEVICE_NAME_BYTES
    )]
    TooLong {
        /// The name's first bytes (for the message).
        bytes: [u8; 40],
        /// Its length in bytes.
        len: usize,
    },
}

/// Formats the stored bytes of a too-long name.
struct DeviceNameDisplay<'a>(&'a [u8; 40], usize);

impl fmt::Display for DeviceNameDisplay<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let shown = self.1.min(self.0.len());
        let text = core::str::from_utf8(&self.0[..shown]).unwrap_or("?");
        if self.1 > shown {
            write!(f, "{text}…")
        } else {
            f.write_str(text)
        }
    }
}

/// Checks a frame name (a sensor name, `StylusTip`, `Tracker`) against the rules of
/// the module docs.
pub fn check_frame_name(name: &str) -> Result<(), NameError> {
    let first = name.chars().next().ok_or(NameError::Empty)?;
    if let Some(found) = name.chars().find(|c| !c.is_ascii_alphanumeric()) {
        return Err(NameError::BadCharacter { found });
    }
    if !first.is_ascii_uppercase() {
        return Err(NameError::NotCapitalized);
    }
    if name.contains("Transform") {
        return Err(NameError::ContainsTransform);
    }
    if splits_at(name.as_bytes()) > 0 || name.ends_with("To") {
        return Err(NameError::AmbiguousTo);
    }
    Ok(())
}

/// How many places PLUS would split `name` at: `"To"` followed by a byte that
/// `toupper` leaves unchanged (an upper-case letter, a digit).
fn splits_at(name: &[u8]) -> usize {
    name.windows(3)
        .filter(|w| w[0] == b'T' && w[1] == b'o' && w[2].to_ascii_uppercase() == w[2])
        .count()
}

/// A device name of at most 20 bytes, stored inline (the core allocates nothing).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct DeviceName {
    bytes: [u8; MAX_DEVICE_NAME_BYTES],
    len: u8,
}

impl DeviceName {
    /// `<from>To<to>`, both frame names checked ([`check_frame_name`]) and the result
    /// at most [`MAX_DEVICE_NAME_BYTES`] bytes.
    pub fn transform(from: &str, to: &str) -> Result<Self, NameError> {
        check_frame_name(from)?;
        check_frame_name(to)?;
        let len = from.len() + 2 + to.len();
        let mut out = Self {
            bytes: [0; MAX_DEVICE_NAME_BYTES],
            len: 0,
        };
        if len > MAX_DEVICE_NAME_BYTES {
            let mut bytes = [0u8; 40];
            for (b, c) in bytes
                .iter_mut()
                .zip(from.bytes().chain(*b"To").chain(to.bytes()))
            {
                *b = c;
            }
            return Err(NameError::TooLong { bytes, len });
        }
        for (b, c) in out
            .bytes
            .iter_mut()
            .zip(from.bytes().chain(*b"To").chain(to.bytes()))
        {
            *b = c;
        }
        out.len = len as u8;
        debug_assert_eq!(splits_at(out.as_str().as_bytes()), 1);
        Ok(out)
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.bytes[..usize::from(self.len)])
            .expect("built from ASCII frame names")
    }

    /// `(from, to)`, split the way PLUS splits it.
    pub fn frames(&self) -> (&str, &str) {
        let s = self.as_str();
        let b = s.as_bytes();
        let at = b
            .windows(3)
            .position(|w| w[0] == b'T' && w[1] == b'o' && w[2].to_ascii_uppercase() == w[2])
            .expect("a device name has one To");
        (&s[..at], &s[at + 2..])
    }
}

impl fmt::Display for DeviceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Debug for DeviceName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "DeviceName({:?})", self.as_str())
    }
}

/// The tip frame's name of a tool, `<name>Tip`, into `buf`; `None` if it does not fit.
pub fn tip_frame<'b>(name: &str, buf: &'b mut [u8; MAX_DEVICE_NAME_BYTES]) -> Option<&'b str> {
    let len = name.len() + TIP_SUFFIX.len();
    if len > buf.len() {
        return None;
    }
    buf[..name.len()].copy_from_slice(name.as_bytes());
    buf[name.len()..len].copy_from_slice(TIP_SUFFIX.as_bytes());
    core::str::from_utf8(&buf[..len]).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plus_names_are_built_and_split_back() {
        for (from, to) in [
            ("Stylus", "Tracker"),
            ("Stylus", "Reference"),
            ("StylusTip", "Reference"),
            ("Tool", "Tracker"),
            ("Probe2", "Ref"),
        ] {
            let n = DeviceName::transform(from, to).unwrap();
            assert_eq!(n.frames(), (from, to));
            assert_eq!(n.as_str().len(), from.len() + 2 + to.len());
        }
        assert_eq!(
            DeviceName::transform("StylusTip", "Reference")
                .unwrap()
                .as_str(),
            "StylusTipToReference"
        );
    }

    #[test]
    fn the_20_byte_limit_is_checked() {
        // 20 bytes exactly is allowed, 21 is not.
        let ok = DeviceName::transform("NeedleTip", "Reference").unwrap();
        assert_eq!(ok.as_str().len(), 20);
        let e = DeviceName::transform("NeedleTips", "Reference").unwrap_err();
        assert!(matches!(e, NameError::TooLong { len: 21, .. }));
        extern crate std;
        let msg = std::format!("{e}");
        assert!(msg.contains("NeedleTipsToReference is 21 bytes"), "{msg}");
    }

    #[test]
    fn frame_names_plus_cannot_read_back_are_refused() {
        assert_eq!(check_frame_name(""), Err(NameError::Empty));
        assert!(matches!(
            check_frame_name("My tool"),
            Err(NameError::BadCharacter { found: ' ' })
        ));
        assert!(matches!(
            check_frame_name("Stylus-1"),
            Err(NameError::BadCharacter { found: '-' })
        ));
        assert_eq!(check_frame_name("stylus"), Err(NameError::NotCapitalized));
        assert_eq!(check_frame_name("1Stylus"), Err(NameError::NotCapitalized));
        assert_eq!(check_frame_name("ToolToX"), Err(NameError::AmbiguousTo));
        assert_eq!(check_frame_name("Tool2To3"), Err(NameError::AmbiguousTo));
        assert_eq!(check_frame_name("AutoTo"), Err(NameError::AmbiguousTo));
        assert_eq!(
            check_frame_name("MyTransform"),
            Err(NameError::ContainsTransform)
        );
        // "To" followed by a lower-case letter is fine (PLUS's own example: TestTool).
        for ok in ["Tool", "TestTool", "Stylus", "Reference", "Photo", "R2"] {
            assert_eq!(check_frame_name(ok), Ok(()), "{ok}");
        }
    }

    #[test]
    fn tip_frame_appends_tip() {
        let mut buf = [0u8; MAX_DEVICE_NAME_BYTES];
        assert_eq!(tip_frame("Stylus", &mut buf), Some("StylusTip"));
        let mut buf = [0u8; MAX_DEVICE_NAME_BYTES];
        assert_eq!(tip_frame("ABCDEFGHIJKLMNOPQR", &mut buf), None);
    }
}
