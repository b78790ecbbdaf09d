//! WAV headers written byte by byte (every field in view), and WAVs written by hound.

use super::*;
use std::io::Cursor;

/// A `fmt ` chunk body: tag, channels, rate, block align, bits.
fn fmt_body(tag: u16, channels: u16, rate: u32, block_align: u16, bits: u16) -> Vec<u8> {
    let mut f = Vec::new();
    f.extend_from_slice(&tag.to_le_bytes());
    f.extend_from_slice(&channels.to_le_bytes());
    f.extend_from_slice(&rate.to_le_bytes());
    f.extend_from_slice(&(rate * block_align as u32).to_le_bytes());
    f.extend_from_slice(&block_align.to_le_bytes());
    f.extend_from_slice(&bits.to_le_bytes());
    f
}

/// A WAVE_FORMAT_EXTENSIBLE body with a sub-format tag (1 PCM, 3 float).
fn extensible_body(channels: u16, container: u16, valid: u16, sub: u32) -> Vec<u8> {
    let mut f = fmt_body(
        0xFFFE,
        channels,
        48_000,
        channels * container / 8,
        container,
    );
    f.extend_from_slice(&22u16.to_le_bytes());
    f.extend_from_slice(&valid.to_le_bytes());
    f.extend_from_slice(&0u32.to_le_bytes()); // channel mask
    f.extend_from_slice(&sub.to_le_bytes());
    f.extend_from_slice(&SUBFORMAT_GUID_TAIL);
    f
}

fn chunk(id: &[u8; 4], body: &[u8]) -> Vec<u8> {
    let mut c = id.to_vec();
    c.extend_from_slice(&(body.len() as u32).to_le_bytes());
    c.extend_from_slice(body);
    if body.len() % 2 == 1 {
        c.push(0);
    }
    c
}

/// RIFF/WAVE around `chunks`, then a data chunk declaring `data_size` and holding
/// `data`.
fn wav(riff_size: Option<u32>, chunks: &[Vec<u8>], data_size: u32, data: &[u8]) -> Vec<u8> {
    let mut body = b"WAVE".to_vec();
    for c in chunks {
        body.extend_from_slice(c);
    }
    body.extend_from_slice(b"data");
    body.extend_from_slice(&data_size.to_le_bytes());
    body.extend_from_slice(data);
    let mut v = b"RIFF".to_vec();
    v.extend_from_slice(&riff_size.unwrap_or(body.len() as u32).to_le_bytes());
    v.extend_from_slice(&body);
    v
}

fn pcm16(channels: u16, data: &[u8]) -> Vec<u8> {
    wav(
        None,
        &[chunk(
            b"fmt ",
            &fmt_body(1, channels, 100_000, channels * 2, 16),
        )],
        data.len() as u32,
        data,
    )
}

/// Header and every sample of a WAV, read in pieces of `piece` values.
fn read_all(bytes: &[u8], full_scale: f64, piece: usize) -> (WavHeader, Vec<f32>, Option<String>) {
    let mut r = Cursor::new(bytes.to_vec());
    let h = read_header(&mut r).unwrap();
    assert_eq!(h.header_bytes, r.position());
    let mut s = SampleReader::wav(r, &h, full_scale);
    let mut out = Vec::new();
    let mut buf = vec![0.0f32; piece * h.channels as usize];
    loop {
        match s.read(&mut buf) {
            Ok(0) => return (h, out, None),
            Ok(n) => out.extend_from_slice(&buf[..n]),
            Err(e) => {
                out.extend_from_slice(&buf[..e.values()]);
                return (h, out, Some(e.to_string()));
            }
        }
    }
}

fn le16(v: &[i16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn pcm16_header_fields_and_scale() {
    let bytes = pcm16(3, &le16(&[32767, -32768, 0, 1, -1, 16384]));
    let (h, s, err) = read_all(&bytes, 100.0, 7);
    assert_eq!(err, None);
    assert_eq!(
        h,
        WavHeader {
            channels: 3,
            sample_rate_hz: 100_000,
            encoding: Encoding::I16,
            data_bytes: Some(12),
            header_bytes: 44,
        }
    );
    assert_eq!(h.declared_samples(), Some(2));
    let want = [
        100.0,
        -100.0 * 32768.0 / 32767.0,
        0.0,
        100.0 / 32767.0,
        -100.0 / 32767.0,
    ];
    for (a, b) in s.iter().zip(want) {
        assert_eq!(*a, b as f32);
    }
    assert_eq!(s.len(), 6);
}

#[test]
fn issue10_24_and_32_bit_pcm_and_8_bit_map_the_largest_code_to_the_full_scale() {
    // 24-bit in three bytes (arecord -f S24_3LE).
    let codes: [i32; 6] = [8_388_607, -8_388_608, 1, -1, 0, -4_194_304];
    let data: Vec<u8> = codes
        .iter()
        .flat_map(|c| c.to_le_bytes()[..3].to_vec())
        .collect();
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(1, 3, 48_000, 9, 24))],
        18,
        &data,
    );
    let (h, s, err) = read_all(&bytes, 2.0, 1);
    assert_eq!((h.encoding, err), (Encoding::I24, None));
    for (v, c) in s.iter().zip(codes) {
        assert_eq!(*v, (c as f64 * 2.0 / 8_388_607.0) as f32, "code {c}");
    }
    assert_eq!(s[0], 2.0);
    // 32-bit (arecord -f S32_LE).
    let codes: [i32; 3] = [i32::MAX, i32::MIN, -65536];
    let data: Vec<u8> = codes.iter().flat_map(|c| c.to_le_bytes()).collect();
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(1, 3, 48_000, 12, 32))],
        12,
        &data,
    );
    let (h, s, _) = read_all(&bytes, 5.0, 1);
    assert_eq!(h.encoding, Encoding::I32);
    assert_eq!(s[0], 5.0);
    assert_eq!(s[1], (-5.0 * 2_147_483_648.0 / 2_147_483_647.0) as f32);
    // 8-bit unsigned: 128 is zero, 255 the largest code.
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(1, 3, 8000, 3, 8))],
        3,
        &[255, 0, 128],
    );
    let (h, s, _) = read_all(&bytes, 127.0, 1);
    assert_eq!(h.encoding, Encoding::U8);
    assert_eq!(s, vec![127.0, -128.0, 0.0]);
    // 20-bit samples live in a 24-bit container.
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(1, 3, 8000, 9, 20))],
        0,
        &[],
    );
    assert_eq!(
        read_header(&mut Cursor::new(bytes)).unwrap().encoding,
        Encoding::I24
    );
}

#[test]
fn float_samples_are_not_scaled() {
    let data: Vec<u8> = [1.5f32, -2.0, 1e6]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(3, 3, 100_000, 12, 32))],
        12,
        &data,
    );
    let (h, s, _) = read_all(&bytes, 7.0, 1);
    assert_eq!(h.encoding, Encoding::F32);
    assert_eq!(s, vec![1.5, -2.0, 1e6]);
    let data: Vec<u8> = [0.25f64, -3.0, 8.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(3, 3, 100_000, 24, 64))],
        24,
        &data,
    );
    let (h, s, _) = read_all(&bytes, 7.0, 1);
    assert_eq!(h.encoding, Encoding::F64);
    assert_eq!(s, vec![0.25, -3.0, 8.0]);
}

#[test]
fn wave_format_extensible_pcm_and_float() {
    // 24 valid bits left-justified in 32: read as 32-bit, same full scale.
    let data: Vec<u8> = [0x7FFF_FF00u32 as i32, -256, 0]
        .iter()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &extensible_body(3, 32, 24, 1))],
        12,
        &data,
    );
    let (h, s, _) = read_all(&bytes, 1.0, 1);
    assert_eq!(h.encoding, Encoding::I32);
    assert!((s[0] - 1.0).abs() < 1e-6);
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &extensible_body(3, 24, 24, 1))],
        0,
        &[],
    );
    assert_eq!(
        read_header(&mut Cursor::new(bytes)).unwrap().encoding,
        Encoding::I24
    );
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &extensible_body(4, 32, 32, 3))],
        0,
        &[],
    );
    let h = read_header(&mut Cursor::new(bytes)).unwrap();
    assert_eq!((h.encoding, h.channels), (Encoding::F32, 4));
    // A sub-format that is neither, and a short extensible chunk.
    let mut body = extensible_body(3, 16, 16, 1);
    body[30] ^= 0xFF;
    let e = read_header(&mut Cursor::new(wav(
        None,
        &[chunk(b"fmt ", &body)],
        0,
        &[],
    )));
    assert!(e.unwrap_err().to_string().contains("sub-format"));
    let e = read_header(&mut Cursor::new(wav(
        None,
        &[chunk(b"fmt ", &extensible_body(3, 16, 16, 2))],
        0,
        &[],
    )));
    assert!(e.unwrap_err().to_string().contains("sub-format"));
    let body = fmt_body(0xFFFE, 3, 8000, 6, 16);
    let e = read_header(&mut Cursor::new(wav(
        None,
        &[chunk(b"fmt ", &body)],
        0,
        &[],
    )));
    assert!(e.unwrap_err().to_string().contains("EXTENSIBLE"));
    let e = read_header(&mut Cursor::new(wav(
        None,
        &[chunk(b"fmt ", &extensible_body(3, 16, 24, 1))],
        0,
        &[],
    )));
    assert!(e.unwrap_err().to_string().contains("valid bits"));
}

#[test]
fn unknown_chunks_are_skipped_and_what_follows_data_is_not_a_sample() {
    let fmt = chunk(b"fmt ", &fmt_body(1, 3, 100_000, 6, 16));
    let data = le16(&[1, 2, 3, 4, 5, 6]);
    let bytes = wav(
        None,
        &[
            chunk(b"JUNK", &[0; 5]),
            fmt,
            chunk(b"LIST", b"odd"),
            chunk(b"fact", &[0; 4]),
        ],
        12,
        &[data, chunk(b"LIST", b"trailer after the samples")].concat(),
    );
    let (h, s, err) = read_all(&bytes, 32767.0, 1);
    assert_eq!(err, None);
    assert_eq!(h.header_bytes, 12 + 14 + 24 + 12 + 12 + 8);
    assert_eq!(s, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
}

#[test]
fn issue10_placeholder_lengths_read_to_the_end_of_the_stream() {
    let fmt = chunk(b"fmt ", &fmt_body(3, 3, 100_000, 12, 32));
    let data: Vec<u8> = (0..3000).flat_map(|i| (i as f32).to_le_bytes()).collect();
    for (riff, size) in [
        (None, 0xFFFF_FFFF),
        (None, 0x7FFF_FFFF),
        (None, 0x7FFF_F000),
        (Some(0xFFFF_FFFF), 0xFFFF_FFFF),
        (Some(0xFFFF_FFFF), 0),
        (Some(0), 0),
    ] {
        let bytes = wav(riff, std::slice::from_ref(&fmt), size, &data);
        let (h, s, err) = read_all(&bytes, 1.0, 333);
        assert_eq!((h.data_bytes, err), (None, None), "{riff:?} {size:#x}");
        assert_eq!(s.len(), 3000);
        assert_eq!(s[2999], 2999.0);
        // Cut inside a sample: reported with the whole samples before it.
        let (_, s, err) = read_all(&bytes[..bytes.len() - 5], 1.0, 333);
        assert_eq!(s.len(), 2997);
        assert_eq!(
            err.unwrap(),
            "truncated data: the capture ends 7 bytes into a 12-byte sample (3 channels of 32-bit float)"
        );
    }
    // A real length of 0 is an empty capture.
    let bytes = wav(None, std::slice::from_ref(&fmt), 0, &[]);
    assert_eq!(read_all(&bytes, 1.0, 1).0.data_bytes, Some(0));
    assert!(read_all(&bytes, 1.0, 1).1.is_empty());
}

#[test]
fn issue10_truncation_is_reported_not_a_panic() {
    let data = le16(&[1, 2, 3, 4, 5, 6, 7, 8, 9]);
    let fmt = chunk(b"fmt ", &fmt_body(1, 3, 100_000, 6, 16));
    // The file ends before the declared length, on a sample boundary and inside one.
    let bytes = wav(None, std::slice::from_ref(&fmt), 600, &data);
    let (_, s, err) = read_all(&bytes, 32767.0, 2);
    assert_eq!(s.len(), 9);
    assert_eq!(
        err.unwrap(),
        "truncated data: the file ends before the 100 samples its WAV header declares"
    );
    let (_, s, err) = read_all(&bytes[..bytes.len() - 1], 32767.0, 2);
    assert_eq!(s.len(), 6);
    assert!(err.unwrap().contains("100 samples"));
    // A declared length that is not whole samples.
    let bytes = wav(None, std::slice::from_ref(&fmt), 16, &data);
    let (_, s, err) = read_all(&bytes, 32767.0, 1);
    assert_eq!(s.len(), 6);
    assert_eq!(
        err.unwrap(),
        "truncated data: the capture ends 4 bytes into a 6-byte sample (3 channels of 16-bit PCM)"
    );
    // Every cut inside the header is an error, never a panic.
    let whole = pcm16(3, &data);
    for cut in 0..44 {
        let e = read_header(&mut Cursor::new(&whole[..cut])).unwrap_err();
        assert!(
            matches!(e, WavError::NotWav | WavError::EndsInHeader(_)),
            "{cut}: {e}"
        );
    }
}

#[test]
fn bad_headers_say_why() {
    let good_fmt = fmt_body(1, 3, 100_000, 6, 16);
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (b"this is not a WAV file at all".to_vec(), "not a WAV file"),
        (b"RIFF\x00\x00\x00\x00WAVX".to_vec(), "not a WAV file"),
        (b"RF64\xff\xff\xff\xffWAVE".to_vec(), "RF64"),
        (b"RIFX\x00\x00\x00\x00WAVE".to_vec(), "big-endian"),
        (wav(None, &[], 0, &[]), "data chunk before the fmt chunk"),
        (
            wav(None, &[chunk(b"fmt ", &good_fmt[..14])], 0, &[]),
            "fmt chunk of 14 bytes",
        ),
        (
            wav(
                None,
                &[chunk(b"fmt ", &fmt_body(1, 0, 100_000, 0, 16))],
                0,
                &[],
            ),
            "0 channels",
        ),
        (
            wav(None, &[chunk(b"fmt ", &fmt_body(1, 3, 0, 6, 16))], 0, &[]),
            "sample rate 0",
        ),
        (
            wav(
                None,
                &[chunk(b"fmt ", &fmt_body(1, 3, 8000, 8, 16))],
                0,
                &[],
            ),
            "block align 8",
        ),
        (
            wav(None, &[chunk(b"fmt ", &fmt_body(2, 3, 8000, 6, 4))], 0, &[]),
            "0x0002",
        ),
        (
            wav(
                None,
                &[chunk(b"fmt ", &fmt_body(1, 3, 8000, 15, 40))],
                0,
                &[],
            ),
            "40-bit PCM",
        ),
        (
            wav(
                None,
                &[chunk(b"fmt ", &fmt_body(3, 3, 8000, 6, 16))],
                0,
                &[],
            ),
            "16-bit float",
        ),
    ];
    for (bytes, needle) in cases {
        let e = read_header(&mut Cursor::new(bytes))
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    }
    // Huge declared sizes: no allocation of that size, an error at the end of input.
    let mut huge_fmt = b"RIFF\xff\xff\xff\xffWAVEfmt \xff\xff\xff\xff".to_vec();
    huge_fmt.extend_from_slice(&good_fmt);
    let e = read_header(&mut Cursor::new(huge_fmt))
        .unwrap_err()
        .to_string();
    assert!(e.contains("fmt chunk of 4294967295 bytes"), "{e}");
    let huge_junk = b"RIFF\xff\xff\xff\xffWAVEJUNK\xff\xff\xff\xffshort".to_vec();
    let e = read_header(&mut Cursor::new(huge_junk)).unwrap_err();
    assert!(matches!(e, WavError::EndsInHeader(_)), "{e}");
    // 32767 channels parse; capping them is the reader's policy (the command line's).
    let bytes = wav(
        None,
        &[chunk(b"fmt ", &fmt_body(1, 32767, 8000, 65534, 16))],
        0,
        &[],
    );
    assert_eq!(
        read_header(&mut Cursor::new(bytes)).unwrap().channels,
        32767
    );
}

/// A reader that hands out one byte per call.
struct Trickle(Cursor<Vec<u8>>);
impl Read for Trickle {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(1);
        self.0.read(&mut buf[..n])
    }
}

#[test]
fn short_reads_and_long_captures_cross_the_scratch_buffer() {
    let n = 3 * 40_000; // 240 kB of 16-bit samples: several scratch buffers.
    let codes: Vec<i16> = (0..n).map(|i| (i % 65536) as u16 as i16).collect();
    let bytes = pcm16(3, &le16(&codes));
    let (_, s, err) = read_all(&bytes, 32767.0, 10_001);
    assert_eq!(err, None);
    assert!(s.iter().zip(&codes).all(|(a, &c)| *a == c as f32));
    let mut r = Trickle(Cursor::new(bytes[..2000].to_vec()));
    let h = read_header(&mut r).unwrap();
    let mut s = SampleReader::wav(r, &h, 32767.0);
    let mut buf = vec![0.0; 3 * 50];
    assert_eq!(s.read(&mut buf).unwrap(), 150);
    assert_eq!(buf[149], 149.0);
}

#[test]
fn raw_f32_is_read_to_the_end() {
    let data: Vec<u8> = (0..9).flat_map(|i| (i as f32).to_le_bytes()).collect();
    let mut s = SampleReader::raw_f32(Cursor::new(data.clone()), 3);
    let mut buf = vec![0.0; 12];
    assert_eq!(s.read(&mut buf).unwrap(), 9);
    assert_eq!(s.read(&mut buf).unwrap(), 0);
    let mut s = SampleReader::raw_f32(Cursor::new(data[..30].to_vec()), 3);
    let e = s.read(&mut buf).unwrap_err();
    assert_eq!(e.values(), 6);
    assert!(
        e.to_string().contains("ends 6 bytes into a 12-byte sample"),
        "{e}"
    );
}

fn hound_wav(
    spec: hound::WavSpec,
    write: impl FnOnce(&mut hound::WavWriter<&mut Cursor<Vec<u8>>>),
) -> Vec<u8> {
    let mut c = Cursor::new(Vec::new());
    {
        let mut w = hound::WavWriter::new(&mut c, spec).unwrap();
        write(&mut w);
        w.finalize().unwrap();
    }
    c.into_inner()
}

#[test]
fn hound_written_wavs_read_back() {
    let spec = |bits, fmt| hound::WavSpec {
        channels: 3,
        sample_rate: 96_000,
        bits_per_sample: bits,
        sample_format: fmt,
    };
    for bits in [8u16, 16, 24, 32] {
        let max = (1i64 << (bits - 1)) - 1;
        let codes = [max, -max - 1, 0, 1, -1, max / 3];
        let bytes = hound_wav(spec(bits, hound::SampleFormat::Int), |w| {
            for &c in &codes {
                match bits {
                    8 => w.write_sample(c as i8).unwrap(),
                    16 => w.write_sample(c as i16).unwrap(),
                    _ => w.write_sample(c as i32).unwrap(),
                }
            }
        });
        let (h, s, err) = read_all(&bytes, 10.0, 1);
        assert_eq!(
            (h.channels, h.sample_rate_hz, err),
            (3, 96_000, None),
            "{bits}"
        );
        assert_eq!(h.encoding.max_code(), Some(max as f64));
        for (v, c) in s.iter().zip(codes) {
            assert_eq!(
                *v,
                (c as f64 * 10.0 / max as f64) as f32,
                "{bits}-bit code {c}"
            );
        }
    }
    let bytes = hound_wav(spec(32, hound::SampleFormat::Float), |w| {
        for v in [0.5f32, -1.25, 3.0] {
            w.write_sample(v).unwrap();
        }
    });
    let (h, s, _) = read_all(&bytes, 10.0, 1);
    assert_eq!((h.encoding, s), (Encoding::F32, vec![0.5, -1.25, 3.0]));
}

/// Found by the header fuzzer: a sample width near `u16::MAX` overflowed the container
/// width (`bits.div_ceil(8) * 8` in 16 bits) and panicked instead of being refused.
#[test]
fn fuzz_found_a_sample_width_near_u16_max_is_refused_not_an_overflow() {
    for bits in [65_535u16, 65_529, 65_528] {
        for tag in [1u16, 3, 0x55] {
            let bytes = wav(
                None,
                &[chunk(b"fmt ", &fmt_body(tag, 3, 48_000, 12, bits))],
                0,
                &[],
            );
            let err = read_header(&mut Cursor::new(bytes)).unwrap_err();
            assert!(
                matches!(err, WavError::Unsupported(_) | WavError::Invalid(_)),
                "{bits}-bit, tag {tag}: {err}"
            );
        }
    }
}
