//! `emtrack excite`: the transmitter drive (docs/reference.md §4.9).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use emtrack_dsp::{Excitation, Framing};
use emtrack_io::wav::{Encoding, WavWriter, patch_wav_lengths};

use crate::capture::{DEFAULT_SAMPLE_RATE_HZ, PresetArg};
use crate::cli_args::{UsageError, positive_f64};

/// The transmitter drive, to play out of a sound card or DAQ: channels 0, 1, 2 drive
/// transmitter coils x, y, z in three sequential states per frame (slot t: channel t
/// carries A·cos(2πF n/fs), n from the start of the output, the same phase for every
/// coil; the others 0), with --idle-slot a fourth state with every coil off (the sync
/// marker of `track --sync auto`, and a measurement of the ambient field), and with
/// --ramp-samples R raised-cosine cross-fades at the state edges (inside the settle
/// samples). Before --frame-offset every channel is 0.
///
/// Writes a WAV file (32-bit float, or --pcm16 / --pcm24 where ±1 is full scale), or
/// raw interleaved little-endian f32 with --raw-f32; `-` is standard output (a WAV
/// stream then carries placeholder lengths, as `arecord` writes: `aplay` reads it).
/// --frames N frames, or endlessly without (in bounded memory, until the reader
/// closes the pipe).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output: a file, or - for standard output.
    #[arg(
        value_name = "FILE|-",
        required_unless_present = "output_flag",
        conflicts_with = "output_flag"
    )]
    pub output_arg: Option<PathBuf>,
    /// Output, as an option (same as the positional FILE).
    #[arg(long = "output", short = 'o', value_name = "FILE|-")]
    pub output_flag: Option<PathBuf>,
    /// Frames to write (default: endless).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub frames: Option<u64>,
    /// A fourth slot per frame with every coil off (frame = x, y, z, idle).
    #[arg(long)]
    pub idle_slot: bool,
    /// Raised-cosine ramps of R samples at every state edge (at most --settle-samples).
    #[arg(long, value_name = "R", default_value_t = 0)]
    pub ramp_samples: usize,
    /// Peak amplitude, 1 = full scale.
    #[arg(long, value_name = "A", default_value_t = 1.0, value_parser = positive_f64)]
    pub amplitude: f64,
    /// An extra output channel (channel 3) carrying the carrier during slot x of every
    /// frame: a hardware frame-sync line.
    #[arg(long)]
    pub marker: bool,
    /// Output channels (default 3, or 4 with --marker); channels beyond the coils and
    /// the marker are 0 (a 4-out sound card: --channels 4).
    #[arg(long, value_name = "N", value_parser = crate::capture::channels_value)]
    pub channels: Option<usize>,
    /// Raw interleaved little-endian f32 instead of WAV.
    #[arg(long, conflicts_with_all = ["pcm16", "pcm24"])]
    pub raw_f32: bool,
    /// 16-bit PCM WAV (32767 = full scale) instead of 32-bit float.
    #[arg(long, conflicts_with = "pcm24")]
    pub pcm16: bool,
    /// 24-bit PCM WAV (8388607 = full scale) instead of 32-bit float.
    #[arg(long)]
    pub pcm24: bool,
    /// A framing preset (see `track --help`): sets --sample-rate, --carrier-hz,
    /// --slot-samples and --settle-samples.
    #[arg(long, value_enum, conflicts_with_all = ["sample_rate", "carrier_hz", "slot_samples", "settle_samples"])]
    pub preset: Option<PresetArg>,
    /// Sample rate, Hz.
    #[arg(long, value_name = "HZ")]
    pub sample_rate: Option<f64>,
    /// Carrier frequency, Hz (default 10000; time division: frequency division's are
    /// --carriers-hz). A slot must hold a whole number of carrier cycles.
    #[arg(long, value_name = "F")]
    pub carrier_hz: Option<f64>,
    /// Samples per slot.
    #[arg(long, value_name = "N", default_value_t = 200)]
    pub slot_samples: usize,
    /// Settle samples at the start of each slot (the ramps must fit in them; default
    /// 40, time division only).
    #[arg(long, value_name = "M")]
    pub settle_samples: Option<usize>,
    /// Silent samples before the first frame.
    #[arg(long, value_name = "K", default_value_t = 0)]
    pub frame_offset: u64,
    /// Time or frequency division.
    #[command(flatten)]
    pub multiplex: crate::multiplex_args::MultiplexArgs,
}

/// Output values per write.
const PIECE_SAMPLES: usize = 4096;

enum Sink {
    Wav(WavWriter<Box<dyn Write>>, Option<std::fs::File>),
    Raw(Box<dyn Write>),
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let path = args
        .output_arg
        .as_ref()
        .or(args.output_flag.as_ref())
        .expect("clap requires the output");
    let framing = match args.preset {
        Some(p) => Framing {
            frame_offset_samples: args.frame_offset,
            ..emtrack_dsp::Preset::from(p).framing()
        },
        None => Framing {
            sample_rate_hz: args.sample_rate.unwrap_or(DEFAULT_SAMPLE_RATE_HZ),
            carrier_hz: args.carrier_hz.unwrap_or(Framing::default().carrier_hz),
            slot_samples: args.slot_samples,
            settle_samples: args
                .settle_samples
                .unwrap_or(Framing::default().settle_samples),
            frame_offset_samples: args.frame_offset,
        },
    };
    crate::capture::check_tdm_only(
        args.multiplex.multiplex == crate::multiplex_args::Multiplex::Fdm,
        args.carrier_hz.is_some(),
        args.settle_samples.is_some(),
        args.preset.map(PresetArg::name),
    )?;
    framing.validate().context("framing")?;
    let channels = args.channels.unwrap_or(if args.marker { 4 } else { 3 });
    let marker = args.marker.then_some(3);
    let fdm = args.multiplex.fdm(
        framing.sample_rate_hz,
        framing.slot_samples,
        framing.frame_offset_samples,
    )?;
    let drive = match fdm {
        None => Excitation::new(
            framing,
            args.idle_slot,
            args.ramp_samples,
            args.amplitude,
            channels,
            marker,
        ),
        Some(_) if args.idle_slot || args.marker => Err(emtrack_dsp::ExciteError::FdmSlotOptions),
        Some(f) => Excitation::fdm(f, args.ramp_samples, args.amplitude, channels),
    }
    .map_err(|e| UsageError(e.to_string()))?;
    let framing = *drive.framing();
    let fs = framing.sample_rate_hz;
    let stdout = crate::output::is_stdout(path);
    let sink = if args.raw_f32 {
        let w: Box<dyn Write> = if stdout {
            Box::new(std::io::BufWriter::new(std::io::stdout().lock()))
        } else {
            Box::new(std::io::BufWriter::new(
                std::fs::File::create(path)
                    .with_context(|| format!("cannot create {}", path.display()))?,
            ))
        };
        Sink::Raw(w)
    } else {
        let rate = fs.round();
        if rate != fs || !(1.0..=u32::MAX as f64).contains(&rate) {
            return Err(UsageError(format!(
                "--sample-rate {fs}: a WAV file needs a whole number of Hz"
            ))
            .into());
        }
        let encoding = if args.pcm16 {
            Encoding::I16
        } else if args.pcm24 {
            Encoding::I24
        } else {
            Encoding::F32
        };
        let (w, file): (Box<dyn Write>, Option<std::fs::File>) = if stdout {
            (
                Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
                None,
            )
        } else {
            let f = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            (Box::new(std::io::BufWriter::new(f.try_clone()?)), Some(f))
        };
        let channels16 = u16::try_from(channels).context("--channels")?;
        Sink::Wav(WavWriter::new(w, channels16, rate as u32, encoding)?, file)
    };
    let slots = drive.slots_per_frame();
    if let Some(f) = drive.fdm_framing() {
        eprintln!(
            "emtrack: excite: fdm, {} windows of {} samples ({:.3} ms), carriers {} / {} / {} Hz on coils x / y / z, ramp {}, at {fs} Hz, {channels} channels to {}",
            args.frames
                .map_or_else(|| "endless".to_string(), |n| n.to_string()),
            f.window_samples,
            f.window_samples as f64 / fs * 1e3,
            f.carriers_hz[0],
            f.carriers_hz[1],
            f.carriers_hz[2],
            args.ramp_samples,
            crate::output::display_name(path)
        );
    } else {
        eprintln!(
            "emtrack: excite: {} frames of {} slots × {} samples ({:.3} ms per frame, {:.2} frames/s), carrier {} Hz ({} cycles per slot), settle {}, ramps {}, at {fs} Hz, {channels} channels{} to {}",
            args.frames
                .map_or_else(|| "endless".to_string(), |n| n.to_string()),
            slots,
            framing.slot_samples,
            drive.frame_samples() as f64 / fs * 1e3,
            fs / drive.frame_samples() as f64,
            framing.carrier_hz,
            framing.cycles_per_slot().round(),
            framing.settle_samples,
            args.ramp_samples,
            if marker.is_some() {
                " (marker on 3)"
            } else {
                ""
            },
            crate::output::display_name(path)
        );
    }
    let total = args
        .frames
        .map(|n| framing.frame_offset_samples + n.saturating_mul(drive.frame_samples()));
    write_samples(&drive, sink, total)
}

fn write_samples(drive: &Excitation, mut sink: Sink, total: Option<u64>) -> anyhow::Result<()> {
    let channels = drive.channels();
    let mut buf = vec![0.0f64; PIECE_SAMPLES * channels];
    let mut raw = Vec::with_capacity(PIECE_SAMPLES * channels * 4);
    let mut at = 0u64;
    loop {
        let n = match total {
            Some(t) if at >= t => break,
            Some(t) => (t - at).min(PIECE_SAMPLES as u64) as usize,
            None => PIECE_SAMPLES,
        };
        let piece = &mut buf[..n * channels];
        drive.fill(at, piece);
        match &mut sink {
            Sink::Wav(w, _) => w.write(piece)?,
            Sink::Raw(w) => {
                raw.clear();
                for &v in piece.iter() {
                    raw.extend_from_slice(&(v as f32).to_le_bytes());
                }
                w.write_all(&raw)?;
            }
        }
        at += n as u64;
    }
    match sink {
        Sink::Wav(w, file) => {
            let (_, bytes) = w.finish()?;
            if let Some(mut f) = file {
                patch_wav_lengths(&mut f, bytes)?;
            }
        }
        Sink::Raw(mut w) => w.flush()?,
    }
    Ok(())
}
