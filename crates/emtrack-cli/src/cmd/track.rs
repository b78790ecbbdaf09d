//! `emtrack track`: poses from raw receiver samples (SPEC §4, §5.3).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use emtrack_dsp::Demodulator;
use emtrack_io::{PoseRecord, PoseWriter};

use crate::capture::{Capture, CaptureError, DetectorArg, FramingArgs, OpenOptions};
use crate::cli_args::{Format, TrackingArgs};

/// Poses from a raw capture: a WAV file (32-bit float, or 16-bit PCM scaled by
/// --full-scale) or raw interleaved little-endian f32 (--raw-f32 --channels N
/// --sample-rate HZ); `-` reads standard input, for an acquisition program piping
/// samples live. Channels 0, 1, 2 are receiver x, y, z. A frame is three slots
/// (transmitter x, y, z) of --slot-samples each, from --frame-offset on; the first
/// --settle-samples of a slot are skipped; the carrier phase need not be known. One
/// record per frame with "frame" and "t_s", written and flushed as soon as the frame is
/// complete; frames with saturated samples carry "clipped": N.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The capture: a file, or - for standard input.
    #[arg(long, value_name = "FILE|-")]
    pub capture: PathBuf,
    /// The capture is raw interleaved little-endian f32, not WAV.
    #[arg(long)]
    pub raw_f32: bool,
    /// Channels of a raw capture (default 3); for WAV, must match the header if given.
    #[arg(long, value_name = "N", value_parser = crate::capture::channels_value)]
    pub channels: Option<usize>,
    #[command(flatten)]
    pub framing: FramingArgs,
    /// Amplitude detector.
    #[arg(long, value_enum, default_value_t = DetectorArg::LeastSquares)]
    pub detector: DetectorArg,
    #[command(flatten)]
    pub tracking: TrackingArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub format: Format,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let mut tracker = args.tracking.tracker()?;
    let gains = *tracker.gains();
    let mut capture = Capture::open(&OpenOptions {
        path: &args.capture,
        raw_f32: args.raw_f32,
        channels: args.channels,
        sample_rate_hz: args.framing.sample_rate,
        full_scale: args.framing.full_scale,
    })?;
    let framing = args
        .framing
        .framing(capture.sample_rate_hz())
        .with_context(|| capture.name().to_string())?;
    let demod = Demodulator::new(framing, args.detector.into())
        .with_context(|| format!("{}: framing", capture.name()))?
        .with_gains(&gains)
        .with_clip_level(args.framing.clip_level());
    let live = args.capture.as_os_str() == "-";
    let channels = capture.channels();
    let stdout = std::io::stdout().lock();
    let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    let mut writer = PoseWriter::new(out, args.format.into());
    let result = (|| -> anyhow::Result<()> {
        // Skip the frame offset in bounded pieces.
        let mut skip = vec![0.0f32; 4096 * channels];
        let mut left = framing.frame_offset_samples;
        while left > 0 {
            let n = (left as usize).min(4096);
            let got = capture.fill(&mut skip[..n * channels])?;
            if got < n * channels {
                eprintln!(
                    "emtrack: {}: the capture ends at sample {} within the frame offset of {}: no frame",
                    capture.name(),
                    capture.sample_offset(),
                    framing.frame_offset_samples
                );
                return Ok(());
            }
            left -= n as u64;
        }
        let mut frame_buf = vec![0.0f32; demod.frame_len(channels)];
        let mut frame: u64 = 0;
        loop {
            let got = capture
                .fill(&mut frame_buf)
                .map_err(|mut e: CaptureError| {
                    e.frame = format!(" (frame {frame})");
                    e
                })?;
            if got == 0 {
                break;
            }
            if got < frame_buf.len() {
                eprintln!(
                    "emtrack: {}: trailing partial frame {frame} ({} of {} samples from sample offset {}) is not a pose",
                    capture.name(),
                    got / channels,
                    framing.frame_samples(),
                    capture.sample_offset() - (got / channels) as u64,
                );
                break;
            }
            let t_s = framing.frame_start_s(frame);
            let record = match demod.demodulate(&frame_buf, channels) {
                Ok(d) => match tracker.solve(&d.s) {
                    Ok(solved) => PoseRecord::solved(&solved),
                    Err(e) => PoseRecord::error(e.to_string()),
                }
                .with_clipped(d.clipped_samples),
                Err(e) => PoseRecord::error(e.to_string()),
            };
            writer.write(&record.at_frame(frame, t_s))?;
            if live {
                writer.flush()?;
            }
            frame += 1;
        }
        Ok(())
    })();
    writer.flush()?;
    std::io::stdout().flush()?;
    result
}
