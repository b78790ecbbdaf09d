//! WAV (RIFF/WAVE) and raw little-endian f32 captures, read as a stream in bounded
//! memory.
//!
//! The header parser reads the `fmt ` chunk (PCM, IEEE float, and
//! `WAVE_FORMAT_EXTENSIBLE` with a PCM or float sub-format), skips every other chunk
//! before `data`, and stops at the first sample: nothing is seeked, so a pipe works.
//! A recorder that streams to a pipe cannot know the length and writes a placeholder
//! (`0xFFFFFFFF`, `0x7FFFFFFF`, `0x7FFFF000`…, or 0 with a placeholder RIFF size):
//! such a data chunk is read to the end of the stream.
//!
//! Samples: 8-bit (unsigned), 16-, 24- and 32-bit integer PCM, 32- and 64-bit float.
//! Integer codes are scaled so that the largest code (127, 32767, 8388607,
//! 2147483647) is the full scale; float samples are taken as they are.

use std::io::{ErrorKind, Read};

/// Data-chunk sizes at or above this (bytes) are placeholders: "until the end of the
/// stream", not a length (0x7FFFF000 is what some recorders write, 0x7FFFFFFF and
/// 0xFFFFFFFF what others do).
pub const STREAMING_DATA_BYTES: u32 = 0x7FFF_F000;

/// Longest `fmt ` chunk accepted (bytes); real ones are 16, 18 or 40.
const MAX_FMT_BYTES: u32 = 1024;

/// How samples are stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// 8-bit unsigned PCM (128 is zero).
    U8,
    /// 16-bit signed PCM.
    I16,
    /// 24-bit signed PCM in three bytes (`arecord -f S24_3LE`).
    I24,
    /// 32-bit signed PCM (`arecord -f S32_LE`, or 24 valid bits left-justified).
    I32,
    /// 32-bit IEEE float.
    F32,
    /// 64-bit IEEE float.
    F64,
}

impl Encoding {
    /// Bytes per value.
    pub fn bytes(self) -> usize {
        match self {
            Self::U8 => 1,
            Self::I16 => 2,
            Self::I24 => 3,
            Self::I32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// The largest code of an integer encoding (what `--full-scale` maps to); `None`
    /// for float.
    pub fn max_code(self) -> Option<f64> {
        match self {
            Self::U8 => Some(127.0),
            Self::I16 => Some(32767.0),
            Self::I24 => Some(8_388_607.0),
            Self::I32 => Some(2_147_483_647.0),
            Self::F32 | Self::F64 => None,
        }
    }

    /// For messages: `16-bit PCM`, `32-bit float`.
    pub fn describe(self) -> &'static str {
        match self {
            Self::U8 => "8-bit PCM",
            Self::I16 => "16-bit PCM",
            Self::I24 => "24-bit PCM",
            Self::I32 => "32-bit PCM",
            Self::F32 => "32-bit float",
            Self::F64 => "64-bit float",
        }
    }
}

/// What a WAV header says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WavHeader {
    /// Channels per sample.
    pub channels: u16,
    /// Samples per second (per channel).
    pub sample_rate_hz: u32,
    /// How values are stored.
    pub encoding: Encoding,
    /// Bytes of sample data the header declares; `None` for a placeholder (read until
    /// the end of the stream).
    pub data_bytes: Option<u64>,
    /// Bytes of the file before the first sample.
    pub header_bytes: u64,
}

impl WavHeader {
    /// Bytes per sample (all channels).
    pub fn block_bytes(&self) -> usize {
        self.channels as usize * self.encoding.bytes()
    }

    /// Samples (per channel) the header declares, if it declares a length.
    pub fn declared_samples(&self) -> Option<u64> {
        self.data_bytes.map(|b| b / self.block_bytes() as u64)
    }
}

/// Why a WAV header was refused.
#[derive(Debug, thiserror::Error)]
pub enum WavError {
    /// No `RIFF…WAVE` at the start.
    #[error("not a WAV file (it does not start with a RIFF/WAVE header)")]
    NotWav,
    /// The input ends inside the header.
    #[error("the file ends inside the WAV header ({0})")]
    EndsInHeader(&'static str),
    /// A valid header of a kind not supported.
    #[error("{0}")]
    Unsupported(String),
    /// A header that contradicts itself.
    #[error("invalid WAV header: {0}")]
    Invalid(String),
    /// The reader failed.
    #[error("read error ({0})")]
    Io(std::io::Error),
}

/// Reads until `buf` is full or the end of the input; the bytes read.
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

fn exact<R: Read>(r: &mut R, buf: &mut [u8], what: &'static str) -> Result<(), WavError> {
    match read_full(r, buf) {
        Ok(n) if n == buf.len() => Ok(()),
        Ok(_) => Err(WavError::EndsInHeader(what)),
        Err(e) => Err(WavError::Io(e)),
    }
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

/// The tail shared by the `KSDATAFORMAT_SUBTYPE_PCM` / `_IEEE_FLOAT` GUIDs, after
/// their first four bytes (the format tag).
const SUBFORMAT_GUID_TAIL: [u8; 12] = [
    0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xAA, 0x00, 0x38, 0x9B, 0x71,
];

/// The encoding of a `fmt ` chunk's body, and its channels and rate.
fn parse_fmt(f: &[u8]) -> Result<(u16, u32, Encoding), WavError> {
    let mut tag = u16_at(f, 0);
    let channels = u16_at(f, 2);
    let sample_rate_hz = u32_at(f, 4);
    let block_align = u16_at(f, 12);
    let bits = u16_at(f, 14);
    // u32: a header's 16-bit sample width near u16::MAX rounds up past it.
    let mut container_bits = u32::from(bits).div_ceil(8) * 8;
    if tag == 0xFFFE {
        if f.len() < 40 {
            return Err(WavError::Invalid(format!(
                "WAVE_FORMAT_EXTENSIBLE fmt chunk of {} bytes (40 expected)",
                f.len()
            )));
        }
        let valid_bits = u16_at(f, 18);
        let sub = u32_at(f, 24);
        if f[28..40] != SUBFORMAT_GUID_TAIL || !(sub == 1 || sub == 3) {
            return Err(WavError::Unsupported(
                "unsupported WAVE_FORMAT_EXTENSIBLE sub-format (not PCM or IEEE float)".into(),
            ));
        }
        if valid_bits > bits {
            return Err(WavError::Invalid(format!(
                "{valid_bits} valid bits in a {bits}-bit container"
            )));
        }
        // wBitsPerSample is the container; valid bits are left-justified in it, so the
        // container's full scale is the sample's.
        tag = sub as u16;
        container_bits = u32::from(bits);
    }
    if channels == 0 {
        return Err(WavError::Invalid("0 channels".into()));
    }
    if sample_rate_hz == 0 {
        return Err(WavError::Invalid("sample rate 0 Hz".into()));
    }
    let encoding = match (tag, container_bits) {
        (1, 8) => Encoding::U8,
        (1, 16) => Encoding::I16,
        (1, 24) => Encoding::I24,
        (1, 32) => Encoding::I32,
        (3, 32) => Encoding::F32,
        (3, 64) => Encoding::F64,
        (1, b) => {
            return Err(WavError::Unsupported(format!(
                "unsupported sample format ({b}-bit PCM): use 8-, 16-, 24- or 32-bit PCM or 32-bit float"
            )));
        }
        (3, b) => {
            return Err(WavError::Unsupported(format!(
                "unsupported sample format ({b}-bit float): use 32- or 64-bit float or PCM"
            )));
        }
        (t, _) => {
            return Err(WavError::Unsupported(format!(
                "unsupported sample format (WAV format tag 0x{t:04X}, compressed or unknown): use PCM or float"
            )));
        }
    };
    let block = channels as usize * encoding.bytes();
    if block_align as usize != block {
        return Err(WavError::Invalid(format!(
            "block align {block_align} bytes is not {channels} channels × {} bytes",
            encoding.bytes()
        )));
    }
    Ok((channels, sample_rate_hz, encoding))
}

/// Reads a WAV header up to the first sample (the reader is left there).
pub fn read_header<R: Read>(r: &mut R) -> Result<WavHeader, WavError> {
    let mut riff = [0u8; 12];
    match read_full(r, &mut riff) {
        Ok(12) => {}
        Ok(_) => return Err(WavError::NotWav),
        Err(e) => return Err(WavError::Io(e)),
    }
    match &riff[..4] {
        b"RIFF" if &riff[8..] == b"WAVE" => {}
        b"RF64" | b"BW64" => {
            return Err(WavError::Unsupported(
                "RF64 WAV (over 4 GiB) is not supported: use raw f32, or WAV with a placeholder length".into(),
            ));
        }
        b"RIFX" => {
            return Err(WavError::Unsupported(
                "big-endian WAV (RIFX) is not supported".into(),
            ));
        }
        _ => return Err(WavError::NotWav),
    }
    let riff_size = u32_at(&riff, 4);
    let riff_placeholder = riff_size == 0 || riff_size >= STREAMING_DATA_BYTES;
    let mut offset = 12u64;
    let mut format = None;
    loop {
        let mut chunk = [0u8; 8];
        exact(r, &mut chunk, "no data chunk")?;
        offset += 8;
        let size = u32_at(&chunk, 4);
        match &chunk[..4] {
            b"fmt " => {
                if !(16..=MAX_FMT_BYTES).contains(&size) {
                    return Err(WavError::Invalid(format!("fmt chunk of {size} bytes")));
                }
                let mut body = vec![0u8; size as usize + (size & 1) as usize];
                exact(r, &mut body, "in the fmt chunk")?;
                offset += body.len() as u64;
                format = Some(parse_fmt(&body[..size as usize])?);
            }
            b"data" => {
                let Some((channels, sample_rate_hz, encoding)) = format else {
                    return Err(WavError::Invalid("data chunk before the fmt chunk".into()));
                };
                let streaming = size >= STREAMING_DATA_BYTES || (size == 0 && riff_placeholder);
                return Ok(WavHeader {
                    channels,
                    sample_rate_hz,
                    encoding,
                    data_bytes: (!streaming).then_some(size as u64),
                    header_bytes: offset,
                });
            }
            _ => {
                // Skipped without buffering (LIST, fact, PEAK, JUNK, …); chunks are
                // padded to an even size.
                let skip = size as u64 + (size & 1) as u64;
                let skipped =
                    std::io::copy(&mut r.take(skip), &mut std::io::sink()).map_err(WavError::Io)?;
                if skipped < skip {
                    return Err(WavError::EndsInHeader("in a chunk before the data chunk"));
                }
                offset += skip;
            }
        }
    }
}

/// Why samples could not be read. `values` is how many values of the call's buffer
/// were filled (whole samples) before the problem.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// The reader failed.
    #[error("read error ({error})")]
    Io {
        /// Values filled before.
        values: usize,
        /// The error.
        error: std::io::Error,
    },
    /// The data ends inside a sample.
    #[error(
        "truncated data: the capture ends {bytes} bytes into a {sample_bytes}-byte sample ({channels} channels of {encoding})"
    )]
    PartialSample {
        /// Values filled before.
        values: usize,
        /// Bytes of the partial sample.
        bytes: usize,
        /// Bytes of a whole sample.
        sample_bytes: usize,
        /// Channels.
        channels: usize,
        /// The encoding, described.
        encoding: &'static str,
    },
    /// The data ends before the length its header declares.
    #[error(
        "truncated data: the file ends before the {declared_samples} samples its WAV header declares"
    )]
    EndsBeforeDeclared {
        /// Values filled before.
        values: usize,
        /// Samples the header declares.
        declared_samples: u64,
    },
}

impl SampleError {
    /// Values filled before the problem.
    pub fn values(&self) -> usize {
        match self {
            Self::Io { values, .. }
            | Self::PartialSample { values, .. }
            | Self::EndsBeforeDeclared { values, .. } => *values,
        }
    }
}

/// Scratch buffer size, bytes (rounded down to whole samples).
const SCRATCH_BYTES: usize = 64 * 1024;

/// Interleaved samples of a capture as `f32` in signal units, in bounded memory.
pub struct SampleReader<R> {
    reader: R,
    encoding: Encoding,
    channels: usize,
    /// Data bytes left; `None`: until the end of the stream.
    remaining: Option<u64>,
    declared_samples: Option<u64>,
    scale: f64,
    scratch: Vec<u8>,
}

impl<R: Read> SampleReader<R> {
    /// Samples after a WAV header; integer codes scaled so the largest code is
    /// `full_scale`, float samples as they are.
    pub fn wav(reader: R, header: &WavHeader, full_scale: f64) -> Self {
        Self::new(
            reader,
            header.encoding,
            header.channels as usize,
            header.data_bytes,
            full_scale,
        )
    }

    /// Raw interleaved little-endian f32 until the end of the stream.
    pub fn raw_f32(reader: R, channels: usize) -> Self {
        Self::new(reader, Encoding::F32, channels, None, 1.0)
    }

    fn new(
        reader: R,
        encoding: Encoding,
        channels: usize,
        data_bytes: Option<u64>,
        full_scale: f64,
    ) -> Self {
        let channels = channels.max(1);
        let block = channels * encoding.bytes();
        let scratch = vec![0u8; (SCRATCH_BYTES / block).max(1) * block];
        Self {
            reader,
            encoding,
            channels,
            remaining: data_bytes,
            declared_samples: data_bytes.map(|b| b / block as u64),
            scale: encoding.max_code().map_or(1.0, |m| full_scale / m),
            scratch,
        }
    }

    /// The reader underneath.
    pub fn get_mut(&mut self) -> &mut R {
        &mut self.reader
    }

    /// The encoding.
    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Fills `out` (whose length should be a whole number of samples); returns the
    /// values filled: `out.len()`, or fewer (whole samples) at the end of the data.
    pub fn read(&mut self, out: &mut [f32]) -> Result<usize, SampleError> {
        let bytes = self.encoding.bytes();
        let block = self.channels * bytes;
        let mut filled = 0;
        while filled < out.len() {
            let mut want = ((out.len() - filled) * bytes).min(self.scratch.len());
            if let Some(rem) = self.remaining {
                want = want.min(usize::try_from(rem).unwrap_or(usize::MAX));
            }
            if want == 0 {
                break;
            }
            let got = read_full(&mut self.reader, &mut self.scratch[..want]).map_err(|error| {
                SampleError::Io {
                    values: filled,
                    error,
                }
            })?;
            if let Some(rem) = &mut self.remaining {
                *rem -= got as u64;
            }
            let whole = got / block * block;
            let values = whole / bytes;
            decode(
                self.encoding,
                self.scale,
                &self.scratch[..whole],
                &mut out[filled..filled + values],
            );
            filled += values;
            let at_end = got < want;
            if at_end
                && let (Some(rem), Some(declared_samples)) = (self.remaining, self.declared_samples)
                && rem > 0
            {
                return Err(SampleError::EndsBeforeDeclared {
                    values: filled,
                    declared_samples,
                });
            }
            if got != whole {
                return Err(SampleError::PartialSample {
                    values: filled,
                    bytes: got - whole,
                    sample_bytes: block,
                    channels: self.channels,
                    encoding: self.encoding.describe(),
                });
            }
            if at_end {
                break;
            }
        }
        Ok(filled)
    }
}

/// Decodes whole values of `bytes` into `out` (one value per `encoding.bytes()`).
fn decode(encoding: Encoding, scale: f64, bytes: &[u8], out: &mut [f32]) {
    let n = encoding.bytes();
    let it = out.iter_mut().zip(bytes.chunks_exact(n));
    match encoding {
        Encoding::U8 => it.for_each(|(o, b)| *o = ((b[0] as f64 - 128.0) * scale) as f32),
        Encoding::I16 => {
            it.for_each(|(o, b)| *o = (i16::from_le_bytes([b[0], b[1]]) as f64 * scale) as f32)
        }
        Encoding::I24 => it.for_each(|(o, b)| {
            // Sign-extended from the top byte.
            let v = i32::from_le_bytes([0, b[0], b[1], b[2]]) >> 8;
            *o = (v as f64 * scale) as f32
        }),
        Encoding::I32 => it.for_each(|(o, b)| {
            *o = (i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64 * scale) as f32
        }),
        Encoding::F32 => it.for_each(|(o, b)| *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        Encoding::F64 => it.for_each(|(o, b)| {
            *o = f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
        }),
    }
}

#[cfg(test)]
mod tests;

/// A streaming WAV writer: integer PCM (16, 24 or 32 bits) or 32-bit float, any
/// number of channels. The header is written first with placeholder lengths
/// ([`STREAMING_DATA_BYTES`]-style `0xFFFFFFFF`, what `arecord` writes to a pipe and
/// `aplay` and emtrack's own reader accept), so a pipe works; a file is finished by
/// [`patch_wav_lengths`].
///
/// Values are in full-scale units: ±1 is the largest code of integer PCM (rounded,
/// saturating), and float samples are written as they are.
pub struct WavWriter<W: std::io::Write> {
    out: W,
    encoding: Encoding,
    data_bytes: u64,
}

impl<W: std::io::Write> WavWriter<W> {
    /// Writes the header (44 bytes, `WAVE_FORMAT_PCM` or `WAVE_FORMAT_IEEE_FLOAT`).
    pub fn new(
        mut out: W,
        channels: u16,
        sample_rate_hz: u32,
        encoding: Encoding,
    ) -> std::io::Result<Self> {
        let (tag, bits): (u16, u16) = match encoding {
            Encoding::I16 => (1, 16),
            Encoding::I24 => (1, 24),
            Encoding::I32 => (1, 32),
            Encoding::F32 => (3, 32),
            Encoding::U8 | Encoding::F64 => {
                return Err(std::io::Error::new(
                    ErrorKind::InvalidInput,
                    "the writer writes 16/24/32-bit PCM or 32-bit float",
                ));
            }
        };
        let block = channels as u32 * bits as u32 / 8;
        let mut h = Vec::with_capacity(44);
        h.extend_from_slice(b"RIFF");
        h.extend_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
        h.extend_from_slice(b"WAVEfmt ");
        h.extend_from_slice(&16u32.to_le_bytes());
        h.extend_from_slice(&tag.to_le_bytes());
        h.extend_from_slice(&channels.to_le_bytes());
        h.extend_from_slice(&sample_rate_hz.to_le_bytes());
        h.extend_from_slice(&(sample_rate_hz.saturating_mul(block)).to_le_bytes());
        h.extend_from_slice(&(block as u16).to_le_bytes());
        h.extend_from_slice(&bits.to_le_bytes());
        h.extend_from_slice(b"data");
        h.extend_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
        out.write_all(&h)?;
        Ok(Self {
            out,
            encoding,
            data_bytes: 0,
        })
    }

    /// Writes interleaved values (full-scale units).
    pub fn write(&mut self, values: &[f64]) -> std::io::Result<()> {
        let mut buf = Vec::with_capacity(values.len() * self.encoding.bytes());
        for &v in values {
            let v = if v.is_nan() { 0.0 } else { v };
            match self.encoding {
                Encoding::I16 => {
                    let k = (v * 32767.0).round().clamp(-32768.0, 32767.0) as i16;
                    buf.extend_from_slice(&k.to_le_bytes());
                }
                Encoding::I24 => {
                    let k = (v * 8_388_607.0).round().clamp(-8_388_608.0, 8_388_607.0) as i32;
                    buf.extend_from_slice(&k.to_le_bytes()[..3]);
                }
                Encoding::I32 => {
                    let k = (v * 2_147_483_647.0)
                        .round()
                        .clamp(-2_147_483_648.0, 2_147_483_647.0)
                        as i32;
                    buf.extend_from_slice(&k.to_le_bytes());
                }
                Encoding::F32 => buf.extend_from_slice(&(v as f32).to_le_bytes()),
                Encoding::U8 | Encoding::F64 => unreachable!("refused by new"),
            }
        }
        self.data_bytes += buf.len() as u64;
        self.out.write_all(&buf)
    }

    /// Bytes of samples written so far.
    pub fn data_bytes(&self) -> u64 {
        self.data_bytes
    }

    /// Flushes and returns the output.
    pub fn finish(mut self) -> std::io::Result<(W, u64)> {
        self.out.flush()?;
        Ok((self.out, self.data_bytes))
    }
}

/// Replaces the placeholder lengths of a file written by [`WavWriter`] with the real
/// ones (when they fit in 32 bits; a longer file keeps its placeholders, which mean
/// "to the end").
pub fn patch_wav_lengths<F: std::io::Write + std::io::Seek>(
    f: &mut F,
    data_bytes: u64,
) -> std::io::Result<()> {
    use std::io::SeekFrom;
    if data_bytes + 36 >= STREAMING_DATA_BYTES as u64 {
        return Ok(());
    }
    f.seek(SeekFrom::Start(4))?;
    f.write_all(&((data_bytes + 36) as u32).to_le_bytes())?;
    f.seek(SeekFrom::Start(40))?;
    f.write_all(&(data_bytes as u32).to_le_bytes())?;
    f.flush()
}
