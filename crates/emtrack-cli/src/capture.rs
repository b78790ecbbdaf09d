//! Raw receiver captures (docs/reference.md §4.7): the framing flags shared by `track` and
//! `simulate --capture`, and where `simulate --capture` writes. The readers are
//! `emtrack-stream`'s.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use emtrack_dsp::{Detector, Framing};
use emtrack_stream::source::capture::FramingConfig;
pub use emtrack_stream::source::capture::{
    Capture, DEFAULT_SAMPLE_RATE_HZ, MAX_CHANNELS, OpenOptions,
};

use emtrack_sim::Noise;

/// Default full scale, in signal-matrix units (docs/reference.md §1 "volts"): the paper's Table 1
/// hardware peaks at about 2.1e5 on the built-in trajectory (R = 0.16 m), so 2.5e5
/// leaves room for noise and hum.
pub const DEFAULT_FULL_SCALE: f64 = 250_000.0;

/// The framing flags (docs/reference.md §4.7), with emtrack's defaults: 100 kHz, 10 kHz carrier,
/// 200-sample slots, 40 settle samples, no offset.
#[derive(clap::Args, Debug, Clone)]
pub struct FramingArgs {
    /// A framing preset for a sound card or DAQ rate, giving whole carrier cycles per
    /// slot: 44.1k (carrier 5512.5 Hz, slots 176, settle 44), 48k (6 kHz, 192, 48),
    /// 96k (12 kHz, 384, 96), 100k (10 kHz, 200, 40: the default framing). Sets
    /// --sample-rate, --carrier-hz, --slot-samples and --settle-samples.
    #[arg(long, value_enum, conflicts_with_all = ["sample_rate", "carrier_hz", "slot_samples", "settle_samples"])]
    pub preset: Option<PresetArg>,
    /// Sample rate, Hz (default 100000; a WAV file's header gives its own, and a
    /// different --sample-rate is an error).
    #[arg(long, value_name = "HZ")]
    pub sample_rate: Option<f64>,
    /// Carrier frequency, Hz (default 10000; time division: frequency division's are
    /// --carriers-hz). A slot must hold a whole number of carrier cycles.
    #[arg(long, value_name = "F")]
    pub carrier_hz: Option<f64>,
    /// Samples per slot (a frame is three slots: transmitter x, y, z).
    #[arg(long, value_name = "N", default_value_t = 200)]
    pub slot_samples: usize,
    /// Samples of the capture before the first frame.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub frame_offset: u64,
    /// Transient samples at the start of each slot, not used (default 40; time
    /// division only).
    #[arg(long, value_name = "M")]
    pub settle_samples: Option<usize>,
    /// Full scale in signal units: integer PCM WAV maps its largest code to V (8-bit
    /// 127, 16-bit 32767, 24-bit 8388607, 32-bit 2147483647); float samples (WAV or
    /// raw) are signal units as they are, not scaled; samples within 1 ppm of ±V count
    /// as clipped.
    #[arg(long, value_name = "V", default_value_t = DEFAULT_FULL_SCALE)]
    pub full_scale: f64,
}

/// `--preset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PresetArg {
    /// 44.1 kHz.
    #[value(name = "44.1k")]
    Fs44k1,
    /// 48 kHz.
    #[value(name = "48k")]
    Fs48k,
    /// 96 kHz.
    #[value(name = "96k")]
    Fs96k,
    /// 100 kHz.
    #[value(name = "100k")]
    Fs100k,
}

impl PresetArg {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Fs44k1 => "44.1k",
            Self::Fs48k => "48k",
            Self::Fs96k => "96k",
            Self::Fs100k => "100k",
        }
    }
}

impl From<PresetArg> for emtrack_dsp::Preset {
    fn from(p: PresetArg) -> Self {
        match p {
            PresetArg::Fs44k1 => Self::Fs44k1,
            PresetArg::Fs48k => Self::Fs48k,
            PresetArg::Fs96k => Self::Fs96k,
            PresetArg::Fs100k => Self::Fs100k,
        }
    }
}

/// `--channels N`: 1 to [`MAX_CHANNELS`] (fewer than 3 is refused with the capture's
/// name when the capture is opened).
pub fn channels_value(text: &str) -> Result<usize, String> {
    let n: usize = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a channel count"))?;
    if n < 3 {
        return Err(format!("{n} channels: the receiver needs 3 (x, y, z)"));
    }
    if n > MAX_CHANNELS {
        return Err(format!("{n} channels: at most {MAX_CHANNELS}"));
    }
    Ok(n)
}

/// `--carrier-hz` (given: `carrier`), `--settle-samples` (`settle`) and `--preset`
/// (`preset`, its name) are time division's: with frequency division (`fdm`) they
/// would be ignored (a preset's sample rate alone would be used), so each is a usage
/// error naming it.
pub fn check_tdm_only(
    fdm: bool,
    carrier: bool,
    settle: bool,
    preset: Option<&str>,
) -> Result<(), crate::cli_args::UsageError> {
    if let (true, Some(name)) = (fdm, preset) {
        return Err(crate::cli_args::UsageError(format!(
            "--preset {name} applies with --multiplex tdm, not with --multiplex fdm (its carrier, \
             slots and settle are time division's, and would be ignored): give the rate with \
             --sample-rate and the carriers with --carriers-hz"
        )));
    }
    let why = match (fdm, carrier, settle) {
        (false, ..) | (true, false, false) => return Ok(()),
        (true, true, _) => ("--carrier-hz", "the carriers are --carriers-hz"),
        (true, false, true) => (
            "--settle-samples",
            "frequency division has no slots to settle",
        ),
    };
    Err(crate::cli_args::UsageError(format!(
        "{} applies with --multiplex tdm, not with --multiplex fdm ({}): it would be ignored",
        why.0, why.1
    )))
}

impl FramingArgs {
    /// The framing asked for, as the pipeline takes it.
    pub fn config(&self) -> FramingConfig {
        let default = FramingConfig::default();
        FramingConfig {
            preset: self.preset.map(|p| (p.into(), p.name())),
            sample_rate_hz: self.sample_rate,
            carrier_hz: self.carrier_hz.unwrap_or(default.carrier_hz),
            slot_samples: self.slot_samples,
            settle_samples: self.settle_samples.unwrap_or(default.settle_samples),
            frame_offset_samples: self.frame_offset,
            full_scale: self.full_scale,
        }
    }

    /// The time-division flags given (`--carrier-hz`, `--settle-samples`, `--preset`), refused with
    /// frequency division (`fdm`), which would ignore them ([`check_tdm_only`]).
    pub fn check_multiplex(&self, fdm: bool) -> Result<(), crate::cli_args::UsageError> {
        check_tdm_only(
            fdm,
            self.carrier_hz.is_some(),
            self.settle_samples.is_some(),
            self.preset.map(PresetArg::name),
        )
    }

    /// The sample rate these flags ask for: the preset's, `--sample-rate`, or none.
    pub fn requested_sample_rate(&self) -> Option<f64> {
        self.config().requested_sample_rate()
    }

    /// The framing, with the sample rate given by the capture (WAV) or the flag.
    pub fn framing(&self, sample_rate_hz: f64) -> anyhow::Result<Framing> {
        Ok(self.config().framing(sample_rate_hz)?)
    }

    /// Refuses framing whose frame buffers and detector tables would take more than
    /// [`emtrack_stream::source::capture::MAX_FRAME_BUFFER_BYTES`] with `channels`
    /// channels (a usage error saying what was asked).
    pub fn check_buffers(&self, channels: usize) -> anyhow::Result<()> {
        Ok(self.config().check_buffers(channels)?)
    }
}

/// `--detector`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum DetectorArg {
    /// Least-squares fit of the carrier with a quadratic drift (and, on windows of
    /// 5 ms or more, 50/60 Hz terms): rejects mains hum and drift.
    #[default]
    LeastSquares,
    /// The textbook lock-in (for comparison: hum and drift leak into the amplitudes).
    PlainLockIn,
}

impl From<DetectorArg> for Detector {
    fn from(d: DetectorArg) -> Self {
        match d {
            DetectorArg::LeastSquares => Detector::default(),
            DetectorArg::PlainLockIn => Detector::PlainLockIn,
        }
    }
}

/// Parses an amplitude: SIGMA in signal units or P% of the full scale.
pub fn amplitude(noise: Noise, full_scale: f64) -> f64 {
    match noise {
        Noise::Absolute(v) => v,
        Noise::Relative(r) => r * full_scale,
    }
}

/// Where `simulate --capture` writes.
pub enum CaptureSink {
    Wav16(hound::WavWriter<std::io::BufWriter<std::fs::File>>, f64),
    WavF32(hound::WavWriter<std::io::BufWriter<std::fs::File>>),
    Raw(Box<dyn std::io::Write>),
}

impl CaptureSink {
    /// A WAV file (16-bit PCM with the full scale, or 32-bit float) or raw f32
    /// (a file, or `-` for stdout).
    pub fn create(
        path: &PathBuf,
        raw_f32: bool,
        pcm16: bool,
        channels: usize,
        sample_rate_hz: f64,
        full_scale: f64,
    ) -> anyhow::Result<Self> {
        if raw_f32 {
            if pcm16 {
                bail!("--pcm16 writes WAV; raw captures are f32 (drop --raw-f32 or --pcm16)");
            }
            let w: Box<dyn std::io::Write> = if path.as_os_str() == "-" {
                Box::new(std::io::BufWriter::new(std::io::stdout().lock()))
            } else {
                Box::new(std::io::BufWriter::new(
                    std::fs::File::create(path)
                        .with_context(|| format!("cannot create {}", path.display()))?,
                ))
            };
            return Ok(Self::Raw(w));
        }
        if path.as_os_str() == "-" {
            bail!(
                "a WAV capture needs a file (it is finished by seeking); use --raw-f32 for stdout"
            );
        }
        let rate = sample_rate_hz.round();
        if rate != sample_rate_hz || !(1.0..=u32::MAX as f64).contains(&rate) {
            bail!("--sample-rate {sample_rate_hz}: a WAV file needs a whole number of Hz");
        }
        let spec = hound::WavSpec {
            channels: u16::try_from(channels).context("--channels")?,
            sample_rate: rate as u32,
            bits_per_sample: if pcm16 { 16 } else { 32 },
            sample_format: if pcm16 {
                hound::SampleFormat::Int
            } else {
                hound::SampleFormat::Float
            },
        };
        let w = hound::WavWriter::create(path, spec)
            .with_context(|| format!("cannot create {}", path.display()))?;
        Ok(if pcm16 {
            Self::Wav16(w, full_scale)
        } else {
            Self::WavF32(w)
        })
    }

    /// Writes samples in signal units, saturating at ±full scale (the ADC's rails) and,
    /// for 16-bit PCM, rounding to `round(x/V·32767)`.
    pub fn write(&mut self, values: &[f64], full_scale: f64) -> anyhow::Result<()> {
        match self {
            Self::Wav16(w, fs) => {
                for &v in values {
                    let k = (v / *fs * 32767.0).round().clamp(-32768.0, 32767.0) as i16;
                    w.write_sample(k)?;
                }
            }
            Self::WavF32(w) => {
                for &v in values {
                    w.write_sample(v.clamp(-full_scale, full_scale) as f32)?;
                }
            }
            Self::Raw(w) => {
                for &v in values {
                    w.write_all(&(v.clamp(-full_scale, full_scale) as f32).to_le_bytes())?;
                }
            }
        }
        Ok(())
    }

    /// Finishes the file.
    pub fn finish(self) -> anyhow::Result<()> {
        match self {
            Self::Wav16(w, _) => w.finalize()?,
            Self::WavF32(w) => w.finalize()?,
            Self::Raw(mut w) => w.flush()?,
        }
        Ok(())
    }
}
