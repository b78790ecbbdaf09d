//! Property-based fuzzing of the WAV reader: random bytes, headers with random fields
//! and chunk sizes (huge ones included), and truncations at any byte give a header and
//! samples or an error, never a panic, and never more values than the bytes hold.

use std::io::Cursor;

use emtrack_io::wav::{SampleReader, read_header};
use proptest::prelude::*;

/// Reads a header and every sample; the number of values read, or `None` for a
/// refused header.
fn read_everything(bytes: &[u8], piece: usize) -> Option<usize> {
    let mut r = Cursor::new(bytes.to_vec());
    let h = read_header(&mut r).ok()?;
    assert!(h.header_bytes <= bytes.len() as u64);
    assert!(h.channels > 0 && h.sample_rate_hz > 0);
    let mut s = SampleReader::wav(r, &h, 1.0);
    let mut buf = vec![0.0f32; piece.max(1) * h.channels as usize];
    let mut total = 0;
    loop {
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                assert!(n <= buf.len() && n % h.channels as usize == 0);
                total += n;
            }
            Err(e) => {
                assert!(e.values() <= buf.len() && !e.to_string().is_empty());
                total += e.values();
                break;
            }
        }
    }
    let data_bytes = bytes.len() as u64 - h.header_bytes;
    assert!((total * h.encoding.bytes()) as u64 <= data_bytes);
    Some(total)
}

fn chunk(id: &[u8], size: u32, body: &[u8]) -> Vec<u8> {
    let mut c = id.to_vec();
    c.extend_from_slice(&size.to_le_bytes());
    c.extend_from_slice(body);
    c
}

fn size() -> impl Strategy<Value = u32> {
    prop_oneof![
        Just(0u32),
        Just(u32::MAX),
        Just(0x7FFF_FFFF),
        Just(0x7FFF_F000),
        0u32..64,
        any::<u32>(),
    ]
}

/// A header whose every field is random or plausible, chunks of random declared sizes,
/// then data.
fn wav_like() -> impl Strategy<Value = Vec<u8>> {
    (
        prop_oneof![Just(1u16), Just(3), Just(0xFFFE), any::<u16>()],
        prop_oneof![Just(3u16), 1u16..9, any::<u16>()],
        prop_oneof![Just(100_000u32), any::<u32>()],
        prop_oneof![
            Just(8u16),
            Just(16),
            Just(24),
            Just(32),
            Just(64),
            any::<u16>()
        ],
        any::<bool>(),
        (size(), size(), size()),
        prop::collection::vec(any::<u8>(), 0..40),
        prop::collection::vec(any::<u8>(), 0..300),
        any::<bool>(),
    )
        .prop_map(
            |(
                tag,
                channels,
                rate,
                bits,
                junk_first,
                (riff, fmt_extra, data),
                ext,
                data_bytes,
                align_ok,
            )| {
                let block = if align_ok {
                    (channels as u32 * bits.div_ceil(8) as u32) as u16
                } else {
                    bits
                };
                let mut fmt = Vec::new();
                fmt.extend_from_slice(&tag.to_le_bytes());
                fmt.extend_from_slice(&channels.to_le_bytes());
                fmt.extend_from_slice(&rate.to_le_bytes());
                fmt.extend_from_slice(&rate.wrapping_mul(block as u32).to_le_bytes());
                fmt.extend_from_slice(&block.to_le_bytes());
                fmt.extend_from_slice(&bits.to_le_bytes());
                fmt.extend_from_slice(&ext);
                let fmt_size = if fmt_extra % 4 == 0 {
                    fmt.len() as u32
                } else {
                    fmt_extra
                };
                let mut v = b"RIFF".to_vec();
                v.extend_from_slice(&riff.to_le_bytes());
                v.extend_from_slice(b"WAVE");
                if junk_first {
                    v.extend(chunk(b"LIST", 3, b"abc\0"));
                }
                v.extend(chunk(b"fmt ", fmt_size, &fmt));
                v.extend(chunk(b"data", data, &data_bytes));
                v
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..600), piece in 1usize..50) {
        read_everything(&bytes, piece);
    }

    #[test]
    fn random_bytes_after_riff_wave_never_panic(tail in prop::collection::vec(any::<u8>(), 0..600), piece in 1usize..50) {
        let mut bytes = b"RIFF\xff\xff\xff\xffWAVE".to_vec();
        bytes.extend(tail);
        read_everything(&bytes, piece);
    }

    #[test]
    fn headers_with_random_fields_and_sizes_never_panic(bytes in wav_like(), piece in 1usize..50) {
        read_everything(&bytes, piece);
    }

    #[test]
    fn every_truncation_is_an_error_or_fewer_samples(bytes in wav_like(), cut in 0.0f64..1.0, piece in 1usize..50) {
        let n = (bytes.len() as f64 * cut) as usize;
        let whole = read_everything(&bytes, piece);
        let part = read_everything(&bytes[..n], piece);
        if let (Some(w), Some(p)) = (whole, part) {
            prop_assert!(p <= w);
        }
    }

    #[test]
    fn raw_f32_of_any_length_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..600), channels in 1usize..9) {
        let mut s = SampleReader::raw_f32(Cursor::new(bytes.clone()), channels);
        let mut buf = vec![0.0f32; 7 * channels];
        let mut total = 0;
        loop {
            match s.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => total += n,
                Err(e) => { total += e.values(); break }
            }
        }
        prop_assert_eq!(total, bytes.len() / (4 * channels) * channels);
    }
}
