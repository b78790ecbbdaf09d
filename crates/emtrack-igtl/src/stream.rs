//! Incremental decoding of a byte stream (a TCP connection) into packets.

use alloc::vec::Vec;

use crate::{DecodeError, HEADER_SIZE, Header, Packet, decode_body};

/// Decodes messages from bytes that arrive in arbitrary pieces.
///
/// The body size of each header is checked against a limit before any of the body is
/// buffered, so memory stays below `58 + max_body_size` plus the last piece pushed.
/// After an error the stream has lost its framing: the caller should drop the
/// connection (the decoder keeps returning errors or garbage).
///
/// ```
/// use emtrack_igtl::{encode, Message, Packet, StreamDecoder};
///
/// let bytes = encode(&Packet::new("Tracker", Message::GetStatus)).unwrap();
/// let mut d = StreamDecoder::new(1 << 16);
/// d.push(&bytes[..10]);
/// assert_eq!(d.next_packet(), Ok(None)); // needs more bytes
/// d.push(&bytes[10..]);
/// assert_eq!(d.next_packet().unwrap().unwrap().message, Message::GetStatus);
/// ```
#[derive(Debug, Clone)]
pub struct StreamDecoder {
    buf: Vec<u8>,
    start: usize,
    header: Option<Header>,
    max_body_size: u64,
}

impl StreamDecoder {
    /// A decoder that refuses bodies larger than `max_body_size` bytes.
    pub fn new(max_body_size: u64) -> Self {
        // Keep header + body addressable on every platform.
        let cap = (usize::MAX / 2) as u64;
        Self {
            buf: Vec::new(),
            start: 0,
            header: None,
            max_body_size: max_body_size.min(cap),
        }
    }

    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes received and not yet decoded.
    pub fn buffered_len(&self) -> usize {
        self.buf.len() - self.start
    }

    /// The next complete message, `Ok(None)` if more bytes are needed.
    pub fn next_packet(&mut self) -> Result<Option<Packet>, DecodeError> {
        let avail = &self.buf[self.start..];
        let header = match &self.header {
            Some(h) => h,
            None => {
                if avail.len() < HEADER_SIZE {
                    return Ok(None);
                }
                let h = Header::parse(avail)?;
                if h.body_size > self.max_body_size {
                    return Err(DecodeError::BodyTooLarge {
                        size: h.body_size,
                        limit: self.max_body_size,
                    });
                }
                self.header.insert(h)
            }
        };
        // body_size ≤ max_body_size ≤ usize::MAX / 2.
        let total = HEADER_SIZE + header.body_size as usize;
        if avail.len() < total {
            return Ok(None);
        }
        let result = decode_body(header, &avail[HEADER_SIZE..total]);
        self.start += total;
        self.header = None;
        result.map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Message, encode};

    #[test]
    fn byte_by_byte_and_many_at_once() {
        let a = encode(&Packet::new("A", Message::GetTransform)).unwrap();
        let b = encode(&Packet::new(
            "B",
            Message::Unknown {
                type_name: "STRING".into(),
                body: alloc::vec![0, 3, 0, 2, b'h', b'i'],
            },
        ))
        .unwrap();
        let mut all = a.clone();
        all.extend_from_slice(&b);
        let mut d = StreamDecoder::new(1024);
        let mut got = Vec::new();
        for byte in &all {
            d.push(core::slice::from_ref(byte));
            while let Some(p) = d.next_packet().unwrap() {
                got.push(p.device_name);
            }
        }
        assert_eq!(got, ["A", "B"]);
        assert_eq!(d.buffered_len(), 0);
        let mut d = StreamDecoder::new(1024);
        d.push(&all);
        assert_eq!(d.next_packet().unwrap().unwrap().device_name, "A");
        assert_eq!(d.next_packet().unwrap().unwrap().device_name, "B");
        assert_eq!(d.next_packet(), Ok(None));
    }

    #[test]
    fn body_limit_is_checked_before_buffering() {
        let big = encode(&Packet::new(
            "A",
            Message::Unknown {
                type_name: "IMAGE".into(),
                body: alloc::vec![0; 2000],
            },
        ))
        .unwrap();
        let mut d = StreamDecoder::new(1000);
        d.push(&big[..58]);
        assert_eq!(
            d.next_packet(),
            Err(DecodeError::BodyTooLarge {
                size: 2000,
                limit: 1000
            })
        );
    }
}
