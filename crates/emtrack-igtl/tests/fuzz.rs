//! Property-based fuzzing of the decoder: any bytes give a packet or an error, never a
//! panic; every encodable packet decodes back to itself, however the stream is cut.

use emtrack_igtl::{
    DecodeError, Header, Message, MetadataEntry, Packet, Position, Status, StreamDecoder,
    Timestamp, Transform, crc64, decode, decode_body, encode,
};
use proptest::prelude::*;

fn finite_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        -1e6f32..1e6f32,
        Just(0.0f32),
        Just(-0.0f32),
        Just(f32::MAX),
        Just(f32::MIN_POSITIVE),
    ]
}

fn ascii_name(max: usize) -> impl Strategy<Value = String> {
    proptest::string::string_regex(&format!("[A-Za-z0-9_]{{0,{max}}}")).unwrap()
}

fn text_without_nul(max: usize) -> impl Strategy<Value = String> {
    proptest::string::string_regex(&format!("[^\\x00]{{0,{max}}}")).unwrap()
}

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        prop::array::uniform12(finite_f32())
            .prop_map(|matrix| Message::Transform(Transform { matrix })),
        (
            prop::array::uniform3(finite_f32()),
            prop::array::uniform4(finite_f32())
        )
            .prop_map(
                |(position_mm, quaternion_xyzw)| Message::Position(Position {
                    position_mm,
                    quaternion_xyzw
                })
            ),
        (
            any::<u16>(),
            any::<i64>(),
            ascii_name(20),
            text_without_nul(40)
        )
            .prop_map(
                |(code, subcode, error_name, message)| Message::Status(Status {
                    code,
                    subcode,
                    error_name,
                    message
                })
            ),
        Just(Message::GetTransform),
        Just(Message::GetPosition),
        Just(Message::GetStatus),
        prop_oneof![Just("TRANSFORM"), Just("POSITION"), Just("STATUS")].prop_map(|t| {
            Message::Empty {
                type_name: t.into(),
            }
        }),
        (
            proptest::string::string_regex("[A-Z][A-Z_0-9]{0,11}").unwrap(),
            prop::collection::vec(any::<u8>(), 0..80)
        )
            .prop_filter("not a known type", |(t, _)| !matches!(
                t.as_str(),
                "TRANSFORM" | "POSITION" | "STATUS" | "GET_TRANS" | "GET_POSITION" | "GET_STATUS"
            ))
            .prop_map(|(type_name, body)| Message::Unknown { type_name, body }),
    ]
}

fn packet() -> impl Strategy<Value = Packet> {
    (
        message(),
        text_without_nul(6).prop_filter("fits 20 bytes", |s| s.len() <= 20),
        any::<u64>(),
        any::<bool>(),
        any::<u32>(),
        prop::collection::vec(
            (ascii_name(16), text_without_nul(12)).prop_map(|(k, v)| MetadataEntry::text(&k, &v)),
            0..4,
        ),
    )
        .prop_map(|(message, device, ts, v2, id, meta)| {
            let mut p = Packet::new(&device, message)
                .with_timestamp(Timestamp::from_bits(ts))
                .with_version(if v2 { 2 } else { 1 });
            if v2 {
                p.message_id = id;
                p.metadata = meta;
            }
            p
        })
}

/// A header with a correct CRC over `body`, so that body parsing is reached.
fn header_for(version: u16, type_name: &str, body: &[u8]) -> Header {
    Header {
        version,
        type_name: type_name.into(),
        device_name: "fuzz".into(),
        timestamp: Timestamp::ZERO,
        body_size: body.len() as u64,
        crc: crc64(body),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn any_bytes_decode_or_fail(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        if let Ok((_, used)) = decode(&bytes) {
            prop_assert!(used <= bytes.len());
        }
    }

    #[test]
    fn round_trip(p in packet()) {
        let bytes = encode(&p).unwrap();
        let (back, used) = decode(&bytes).unwrap();
        prop_assert_eq!(used, bytes.len());
        prop_assert_eq!(back, p);
    }

    #[test]
    fn mutated_messages_never_panic(
        p in packet(),
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in any::<prop::sample::Index>(),
        fix_crc in any::<bool>(),
    ) {
        let mut bytes = encode(&p).unwrap();
        for (i, v) in flips {
            let i = i.index(bytes.len());
            bytes[i] = v;
        }
        if fix_crc && bytes.len() >= 58 {
            let crc = crc64(&bytes[58..]);
            bytes[50..58].copy_from_slice(&crc.to_be_bytes());
        }
        let _ = decode(&bytes);
        let _ = decode(&bytes[..cut.index(bytes.len() + 1)]);
    }

    /// Bodies of every known type with a valid CRC: the content and metadata parsers
    /// see arbitrary bytes.
    #[test]
    fn any_body_of_known_types(
        body in prop::collection::vec(any::<u8>(), 0..120),
        version in 1u16..=2,
        t in prop_oneof![
            Just("TRANSFORM"), Just("POSITION"), Just("STATUS"), Just("GET_TRANS"),
            Just("GET_STATUS"), Just("GET_POSITION"), Just("STRING")
        ],
    ) {
        let h = header_for(version, t, &body);
        let _ = decode_body(&h, &body);
        // Also through the whole-message path.
        let mut bytes = h.to_bytes().unwrap().to_vec();
        bytes.extend_from_slice(&body);
        let _ = decode(&bytes);
    }

    /// Version-2 bodies with a plausible extended header and arbitrary metadata sizes.
    #[test]
    fn any_extended_header(
        ext in (0u16..40, 0u16..60, 0u32..60, any::<u32>()),
        rest in prop::collection::vec(any::<u8>(), 0..100),
    ) {
        let mut body = Vec::new();
        body.extend_from_slice(&ext.0.to_be_bytes());
        body.extend_from_slice(&ext.1.to_be_bytes());
        body.extend_from_slice(&ext.2.to_be_bytes());
        body.extend_from_slice(&ext.3.to_be_bytes());
        body.extend_from_slice(&rest);
        let h = header_for(2, "TRANSFORM", &body);
        let _ = decode_body(&h, &body);
    }

    #[test]
    fn stream_split_anywhere(
        packets in prop::collection::vec(packet(), 1..5),
        cuts in prop::collection::vec(1usize..40, 1..50),
    ) {
        let mut all = Vec::new();
        for p in &packets {
            all.extend_from_slice(&encode(p).unwrap());
        }
        let mut d = StreamDecoder::new(1 << 20);
        let mut got = Vec::new();
        let mut at = 0;
        let mut k = 0;
        while at < all.len() {
            let n = cuts[k % cuts.len()].min(all.len() - at);
            k += 1;
            d.push(&all[at..at + n]);
            at += n;
            while let Some(p) = d.next_packet().unwrap() {
                got.push(p);
            }
        }
        prop_assert_eq!(got, packets);
        prop_assert_eq!(d.buffered_len(), 0);
    }

    #[test]
    fn stream_of_garbage_is_bounded(
        chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..200), 0..20),
    ) {
        let mut d = StreamDecoder::new(256);
        for c in &chunks {
            d.push(c);
            loop {
                match d.next_packet() {
                    Ok(Some(_)) => continue,
                    Ok(None) => break,
                    Err(_) => return Ok(()),
                }
            }
            // Without an error, at most one header + body + the last chunk is held.
            prop_assert!(d.buffered_len() <= 58 + 256 + c.len());
        }
    }
}

/// Many cheap random inputs from a fixed generator, biased towards valid headers.
#[test]
fn xorshift_smoke_fuzz() {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let template = encode(
        &Packet::new("SensorToTracker", Message::GetStatus)
            .with_version(2)
            .with_metadata(vec![MetadataEntry::text("a", "b")]),
    )
    .unwrap();
    let mut ok = 0;
    for _ in 0..30_000 {
        let len = (next() % 160) as usize;
        let mut bytes: Vec<u8> = if next() % 2 == 0 {
            let mut b = template.clone();
            b.resize(len.max(58), 0);
            for _ in 0..(next() % 4) {
                let i = (next() as usize) % b.len();
                b[i] = next() as u8;
            }
            b
        } else {
            (0..len).map(|_| next() as u8).collect()
        };
        if bytes.len() >= 58 && next() % 2 == 0 {
            let body_len = (bytes.len() - 58) as u64;
            bytes[42..50].copy_from_slice(&body_len.to_be_bytes());
            let crc = crc64(&bytes[58..]);
            bytes[50..58].copy_from_slice(&crc.to_be_bytes());
        }
        if decode(&bytes).is_ok() {
            ok += 1;
        }
    }
    // Some mutated templates still decode; the rest are errors, and nothing panicked.
    assert!(ok > 0);
}

#[test]
fn crc_test_vectors() {
    assert_eq!(crc64(b"123456789"), 0x6C40_DF5F_0B49_7347);
    assert_eq!(crc64(b""), 0);
    // An independent bitwise implementation (MSB first, polynomial 0x42F0E1EBA9EA3693,
    // init 0, no reflection, no final XOR) agrees on other inputs.
    fn bitwise(data: &[u8]) -> u64 {
        let mut crc = 0u64;
        for &b in data {
            crc ^= u64::from(b) << 56;
            for _ in 0..8 {
                crc = if crc & (1 << 63) != 0 {
                    (crc << 1) ^ 0x42F0_E1EB_A9EA_3693
                } else {
                    crc << 1
                };
            }
        }
        crc
    }
    for data in [&b"a"[..], b"OpenIGTLink", &[0u8; 48], &[0xff; 7]] {
        assert_eq!(crc64(data), bitwise(data));
    }
    assert_eq!(bitwise(b"123456789"), 0x6C40_DF5F_0B49_7347);
    // Not CRC-64/XZ, whose check value is 0x995DC9BBDF1939FA.
    assert_ne!(crc64(b"123456789"), 0x995D_C9BB_DF19_39FA);
}

#[test]
fn garbage_header_errors() {
    assert!(matches!(
        decode(b"GET / HTTP/1.1\r\nHost: localhost\r\n\r\n"),
        Err(DecodeError::Truncated { .. }) | Err(DecodeError::UnsupportedVersion(_))
    ));
    let http =
        b"GET / HTTP/1.1\r\nHost: localhost:18944\r\nUser-Agent: curl/8\r\nAccept: */*\r\n\r\n";
    assert!(matches!(
        decode(http),
        Err(DecodeError::UnsupportedVersion(_))
    ));
}
