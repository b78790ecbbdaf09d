//! `emtrack track`: poses from raw receiver samples (SPEC §4, §5.3).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use emtrack_core::{Pose, Tracker};
use emtrack_dsp::{Demodulator, Framing};
use emtrack_io::{PoseRecord, PoseWriter};

use crate::capture::{Capture, CaptureError, DetectorArg, FramingArgs, OpenOptions};
use crate::cli_args::{Format, IgtlArgs, TrackingArgs, listen_value};
use crate::igtl_server::IgtlServer;
use crate::log::log_line;
use crate::streaming::{CaptureSource, Pace, PoseStream, install_signal_handlers, rate_value};

/// How to read a capture, shared by every command that tracks one (`track`, and `serve`
/// with a capture as its pose source); the path itself is each command's own argument.
#[derive(clap::Args, Debug, Clone)]
pub struct CaptureArgs {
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
}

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
    #[command(flatten)]
    pub source: CaptureArgs,
    #[command(flatten)]
    pub tracking: TrackingArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub format: Format,
    /// Also stream every pose over OpenIGTLink, listening on this address (HOST:PORT or
    /// a port on loopback), while the records are written. A capture file is then
    /// played at its own frame rate (see --rate-hz); SIGINT/SIGTERM stop at once (exit
    /// 0).
    #[arg(long, value_name = "ADDR", value_parser = listen_value)]
    pub igtl: Option<SocketAddr>,
    #[command(flatten)]
    pub igtl_options: IgtlArgs,
    /// With --igtl: hold the capture until this many clients are connected.
    #[arg(long, value_name = "N", default_value_t = 0, requires = "igtl")]
    pub wait_clients: usize,
    /// With --igtl: frames per second (0: as fast as possible). Default: a capture
    /// file's own frame rate; standard input is not paced unless given.
    #[arg(long, value_name = "HZ", value_parser = rate_value, requires = "igtl")]
    pub rate_hz: Option<f64>,
}

/// One frame of a capture: its record, and the pose to stream if it has one.
pub struct Frame {
    /// The output record.
    pub record: PoseRecord,
    /// The solved pose (`None` for an error record).
    pub pose: Option<Pose>,
    /// Start of the frame, seconds.
    pub t_s: f64,
}

/// A capture turned into pose records frame by frame, in bounded memory.
pub struct CapturePoses {
    capture: Capture,
    demod: Demodulator,
    tracker: Tracker,
    framing: Framing,
    buf: Vec<f32>,
    frame: u64,
    offset_skipped: bool,
    done: bool,
    live: bool,
}

impl CapturePoses {
    /// Opens the capture and sets up the demodulator and the tracker.
    pub fn open(
        path: &Path,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
    ) -> anyhow::Result<Self> {
        let tracker = tracking.tracker()?;
        let gains = *tracker.gains();
        let capture = Capture::open(&OpenOptions {
            path,
            raw_f32: source.raw_f32,
            channels: source.channels,
            sample_rate_hz: source.framing.sample_rate,
            full_scale: source.framing.full_scale,
        })?;
        let framing = source
            .framing
            .framing(capture.sample_rate_hz())
            .with_context(|| capture.name().to_string())?;
        let demod = Demodulator::new(framing, source.detector.into())
            .with_context(|| format!("{}: framing", capture.name()))?
            .with_gains(&gains)
            .with_clip_level(source.framing.clip_level());
        let buf = vec![0.0f32; demod.frame_len(capture.channels())];
        Ok(Self {
            capture,
            demod,
            tracker,
            framing,
            buf,
            frame: 0,
            offset_skipped: false,
            done: false,
            live: path.as_os_str() == "-",
        })
    }

    /// Whether the capture is standard input (flush every pose).
    pub fn is_live(&self) -> bool {
        self.live
    }

    fn skip_offset(&mut self) -> Result<bool, CaptureError> {
        let channels = self.capture.channels();
        let mut left = self.framing.frame_offset_samples;
        let piece = self.buf.len() / channels;
        while left > 0 {
            let n = (left.min(piece as u64)) as usize;
            let got = self.capture.fill(&mut self.buf[..n * channels])?;
            if got < n * channels {
                log_line!(
                    "emtrack: {}: the capture ends at sample {} within the frame offset of {}: no frame",
                    self.capture.name(),
                    self.capture.sample_offset(),
                    self.framing.frame_offset_samples
                );
                return Ok(false);
            }
            left -= n as u64;
        }
        Ok(true)
    }

    /// The frame rate of the capture (frames per second).
    pub fn frame_rate_hz(&self) -> f64 {
        1.0 / (self.framing.frame_start_s(1) - self.framing.frame_start_s(0))
    }

    /// The next frame: its record (`frame`, `t_s`, the pose or an error, `clipped`) and,
    /// when solved, its pose; `None` at the end of the capture (a trailing partial frame
    /// is reported on stderr). Truncated or unreadable data is an error naming the
    /// capture and sample offset.
    pub fn next_frame(&mut self) -> anyhow::Result<Option<Frame>> {
        if self.done {
            return Ok(None);
        }
        if !self.offset_skipped {
            self.offset_skipped = true;
            if !self.skip_offset()? {
                self.done = true;
                return Ok(None);
            }
        }
        let frame = self.frame;
        let channels = self.capture.channels();
        let got = self.capture.fill(&mut self.buf).map_err(|mut e| {
            e.frame = format!(" (frame {frame})");
            e
        })?;
        if got < self.buf.len() {
            self.done = true;
            if got > 0 {
                log_line!(
                    "emtrack: {}: trailing partial frame {frame} ({} of {} samples from sample offset {}) is not a pose",
                    self.capture.name(),
                    got / channels,
                    self.framing.frame_samples(),
                    self.capture.sample_offset() - (got / channels) as u64,
                );
            }
            return Ok(None);
        }
        let t_s = self.framing.frame_start_s(frame);
        let (record, pose) = match self.demod.demodulate(&self.buf, channels) {
            Ok(d) => {
                let (record, pose) = match self.tracker.solve(&d.s) {
                    Ok(solved) => (PoseRecord::solved(&solved), Some(solved.pose)),
                    Err(e) => (PoseRecord::error(e.to_string()), None),
                };
                (record.with_clipped(d.clipped_samples), pose)
            }
            Err(e) => (PoseRecord::error(e.to_string()), None),
        };
        self.frame += 1;
        Ok(Some(Frame {
            record: record.at_frame(frame, t_s),
            pose,
            t_s,
        }))
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let Some(addr) = args.igtl else {
        return track(args);
    };
    let result = track_and_stream(args, addr);
    // Last words (the error) come after the queued log lines, not before them.
    crate::log::flush(Duration::from_secs(1));
    result
}

/// Records only: as fast as the capture is read.
fn track(args: &Args) -> anyhow::Result<()> {
    let mut poses = CapturePoses::open(&args.capture, &args.source, &args.tracking)?;
    let stdout = std::io::stdout().lock();
    let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    let mut writer = PoseWriter::new(out, args.format.into());
    let result = (|| -> anyhow::Result<()> {
        while let Some(frame) = poses.next_frame()? {
            writer.write(&frame.record)?;
            if poses.is_live() {
                writer.flush()?;
            }
        }
        Ok(())
    })();
    writer.flush()?;
    result
}

/// Records and an OpenIGTLink stream, paced and stopped as `serve` streams a capture.
fn track_and_stream(args: &Args, addr: SocketAddr) -> anyhow::Result<()> {
    crate::streaming::check_wait_clients(args.wait_clients, &args.igtl_options)?;
    let live = args.capture.as_os_str() == "-";
    let stop = install_signal_handlers()?;
    // The gains and coil files are checked before binding, even when the capture's
    // header is read later.
    args.tracking.tracker()?;
    let capture = CaptureSource::spawn(&args.capture, &args.source, &args.tracking, false)?;
    // A file's header (and the gains) are checked before binding; standard input's
    // header may take a while, and a client should be able to connect meanwhile.
    if !live && !capture.wait_opened(&stop)? {
        return Ok(());
    }
    let server = IgtlServer::bind(args.igtl_options.config(addr))
        .with_context(|| format!("--igtl: cannot listen on {addr}"))?;
    let stdout = std::io::stdout().lock();
    let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    let mut writer = PoseWriter::new(out, args.format.into());
    let result = (|| -> anyhow::Result<()> {
        if live && !capture.wait_opened(&stop)? {
            return Ok(());
        }
        let default_pace = if live { Pace::Unpaced } else { Pace::FrameTime };
        let pace = Pace::from_rate(args.rate_hz, default_pace);
        let mut stream = PoseStream::new(&server, &stop, pace, None);
        if !stream.wait_for_clients(args.wait_clients) {
            return Ok(());
        }
        while let Some(frame) = stream.recv(&capture.frames) {
            let frame = frame?;
            let Some(t_s) = stream.due(Some(frame.t_s)) else {
                break;
            };
            writer.write(&frame.record)?;
            writer.flush()?;
            if let Some(pose) = &frame.pose {
                stream.publish(pose, t_s);
            }
        }
        Ok(())
    })();
    let flushed = writer.flush();
    crate::streaming::shut_down(server, &stop);
    result.and(flushed.map_err(Into::into))
}
