//! `emtrack track`: poses from raw receiver samples (SPEC §4, §5.3).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::Context;
use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{Pose, Tracker};
use emtrack_dsp::{Demodulator, Framing};
use emtrack_io::matrix_input::no_records_note;
use emtrack_io::{PoseRecord, PoseWriter};

use crate::capture::{Capture, CaptureError, DetectorArg, FramingArgs, OpenOptions};
use crate::cli_args::{Format, IgtlArgs, TrackingArgs, listen_value};
use crate::igtl_server::{IgtlServer, PoseSink};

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

/// Poses from a raw capture: a WAV file (8-, 16-, 24- or 32-bit PCM scaled by
/// --full-scale, or 32/64-bit float; a WAV streamed with a placeholder length, as
/// `arecord` writes to a pipe, is read to its end) or raw interleaved little-endian f32
/// (--raw-f32 --channels N --sample-rate HZ); `-` reads standard input, for an
/// acquisition program piping samples live. Channels 0, 1, 2 are receiver x, y, z. A frame is three slots
/// (transmitter x, y, z) of --slot-samples each, from --frame-offset on; the first
/// --settle-samples of a slot are skipped; the carrier phase need not be known. One
/// record per frame with "frame" and "t_s", written and flushed as soon as the frame is
/// complete; frames with saturated samples carry "clipped": N.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The capture: a file, or - for standard input (also given as --capture or
    /// --input).
    #[arg(
        value_name = "FILE|-",
        required_unless_present = "capture_flag",
        conflicts_with = "capture_flag"
    )]
    pub capture_arg: Option<PathBuf>,
    /// The capture, as an option (same as the positional FILE).
    #[arg(long = "capture", visible_alias = "input", value_name = "FILE|-")]
    pub capture_flag: Option<PathBuf>,
    #[command(flatten)]
    pub source: CaptureArgs,
    #[command(flatten)]
    pub tracking: TrackingArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub format: Format,
    /// Also stream every pose over OpenIGTLink, listening on this address (HOST:PORT or
    /// a port on loopback), while the records are written.
    #[arg(long, value_name = "ADDR", value_parser = listen_value)]
    pub igtl: Option<SocketAddr>,
    #[command(flatten)]
    pub igtl_options: IgtlArgs,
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

/// Frames looked at before the framing is judged.
const FRAMING_CHECK_FRAMES: u32 = 10;

/// Of those, this many bad frames (distorted or unsolvable) make the framing suspect.
const FRAMING_CHECK_BAD: u32 = 9;

/// Looks at the first frames of a capture: when nearly all are distorted or cannot be
/// solved, the slots are most likely cut in the wrong places (slot length, offset,
/// channel count, a WAV header read as samples) rather than the field being wrong, and
/// the user gets one hint on stderr instead of a stream of "distorted" poses.
#[derive(Debug, Default)]
struct FramingCheck {
    seen: u32,
    bad: u32,
    done: bool,
}

impl FramingCheck {
    /// Whether frame `frame` should be judged.
    fn wants(&self, frame: u64) -> bool {
        !self.done && frame < FRAMING_CHECK_MAX_FRAME
    }

    /// Counts a frame (`None`: a frame that says nothing about framing, such as a
    /// silent or clipped one); true when it is time to warn.
    fn record(&mut self, bad: Option<bool>) -> bool {
        if self.done {
            return false;
        }
        if let Some(bad) = bad {
            self.seen += 1;
            self.bad += u32::from(bad);
        }
        if self.seen >= FRAMING_CHECK_FRAMES {
            self.done = true;
            return self.bad >= FRAMING_CHECK_BAD;
        }
        false
    }

    /// At the end of a short capture: true when every frame (at least 3) was bad.
    fn finish(&mut self) -> bool {
        let warn = !self.done && self.seen >= 3 && self.bad == self.seen;
        self.done = true;
        warn
    }
}

/// A frame counts as misframed when more than this fraction of its windows' energy is
/// structured misfit (a window straddling a slot boundary gives 0.1 to 0.4; noise and
/// hum below 0.01)…
const FRAMING_CHECK_STRUCTURED: f64 = 0.05;

/// …or when its relative residual exceeds this and this factor times what the
/// measured noise explains (slots in the wrong order, channels rotated: residuals of
/// 0.02 to 0.4 on noise-free data).
const FRAMING_CHECK_RESIDUAL: f64 = 0.01;
const FRAMING_CHECK_NOISE_FACTOR: f64 = 3.0;

/// Frames after which the check gives up waiting for frames it can judge (a silent or
/// clipped capture).
const FRAMING_CHECK_MAX_FRAME: u64 = 100;

/// How well a frame's detection windows fit one steady carrier each.
#[derive(Debug, Clone, Copy)]
struct WindowFit {
    /// Energy of the windows (about a straight line) that is neither the fitted
    /// carrier nor white noise, as a fraction of all of it: near 0 when every window
    /// holds one steady carrier, large when windows straddle a slot boundary (the
    /// misfit is then carrier-shaped, not white).
    structured: f64,
    /// The relative residual that white noise of the measured level explains.
    expected_residual: f64,
}

/// Fits each window with its carrier amplitudes `(I, Q)` and splits what is left
/// into white noise (estimated from sample-to-sample differences, which white noise
/// has at twice its power and a carrier-shaped misfit at a small fraction of it) and
/// the rest.
fn window_fit(
    frame: &[f32],
    channels: usize,
    f: &Framing,
    i: &Matrix3<f64>,
    q: &Matrix3<f64>,
) -> WindowFit {
    let (n, m) = (f.slot_samples, f.settle_samples);
    let l = n.saturating_sub(m);
    let omega = f.omega_rad_per_sample();
    let (mut explained, mut left, mut noise, mut amp2) = (0.0, 0.0, 0.0, 0.0);
    let mut r = vec![0.0; l];
    for t in 0..3 {
        for ch in 0..3 {
            let (a, b) = (i[(ch, t)], q[(ch, t)]);
            amp2 += a * a + b * b;
            for (k, rk) in r.iter_mut().enumerate() {
                let phase = omega * (m + k) as f64;
                let fit = a * phase.cos() + b * phase.sin();
                explained += fit * fit;
                *rk = frame[(t * n + m + k) * channels + ch] as f64 - fit;
            }
            // Remove the window's line (offset and drift; slow hum is nearly one).
            let lf = l as f64;
            let kmean = (lf - 1.0) / 2.0;
            let rmean = r.iter().sum::<f64>() / lf;
            let skk: f64 = (0..l).map(|k| (k as f64 - kmean).powi(2)).sum();
            let skr: f64 = r
                .iter()
                .enumerate()
                .map(|(k, v)| (k as f64 - kmean) * (v - rmean))
                .sum();
            let slope = if skk > 0.0 { skr / skk } else { 0.0 };
            for (k, rk) in r.iter_mut().enumerate() {
                *rk -= rmean + slope * (k as f64 - kmean);
            }
            left += r.iter().map(|v| v * v).sum::<f64>();
            let d: f64 = r.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / 2.0;
            noise += if l > 1 { d * lf / (lf - 1.0) } else { 0.0 };
        }
    }
    let total = explained + left;
    if !(total > 0.0 && amp2 > 0.0) || l < 2 {
        return WindowFit {
            structured: 0.0,
            expected_residual: f64::INFINITY,
        };
    }
    let noise = noise.min(left);
    // Each amplitude's noise is σ·√(2/L) with σ² = noise / 9L; nine of them relative
    // to ‖S‖ = √(Σ A²).
    let sigma2 = noise / (9.0 * l as f64);
    WindowFit {
        structured: (left - noise).max(0.0) / total,
        expected_residual: 3.0 * (sigma2 * 2.0 / l as f64).sqrt() / amp2.sqrt(),
    }
}

/// A capture turned into pose records frame by frame, in bounded memory.
pub struct CapturePoses {
    capture: Capture,
    demod: Demodulator,
    tracker: Tracker,
    out: crate::cli_args::FrameOut,
    framing: Framing,
    buf: Vec<f32>,
    frame: u64,
    offset_skipped: bool,
    done: bool,
    live: bool,
    check: FramingCheck,
    raw_f32: bool,
}

impl CapturePoses {
    /// Opens the capture and sets up the demodulator and the tracker.
    pub fn open(
        path: &Path,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
    ) -> anyhow::Result<Self> {
        let tracker = tracking.tracker()?;
        let out = tracking.frame_out()?;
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
        source
            .framing
            .check_buffers(capture.channels())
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
            out,
            framing,
            buf,
            frame: 0,
            offset_skipped: false,
            done: false,
            live: path.as_os_str() == "-",
            check: FramingCheck::default(),
            raw_f32: source.raw_f32,
        })
    }

    /// Frames delivered so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    /// The capture's name in messages.
    pub fn name(&self) -> &str {
        self.capture.name()
    }

    /// Whether the frame in the buffer looks misframed, given its solved residual
    /// (`None`: not solvable): windows that do not hold one steady carrier, or a model
    /// misfit far beyond what the measured noise explains, or no solution.
    fn misframed(&self, residual: Option<f64>) -> bool {
        let Ok((i, q, _)) = self.demod.iq(&self.buf, self.capture.channels()) else {
            return false;
        };
        let w = window_fit(&self.buf, self.capture.channels(), &self.framing, &i, &q);
        if w.structured > FRAMING_CHECK_STRUCTURED {
            return true;
        }
        match residual {
            Some(r) => {
                r.is_nan()
                    || (r > FRAMING_CHECK_RESIDUAL
                        && r > FRAMING_CHECK_NOISE_FACTOR * w.expected_residual)
            }
            // No solution: bad whatever the noise (heavy noise makes only some frames
            // unsolvable, and 9 of 10 are needed).
            None => true,
        }
    }

    fn warn_framing(&self) {
        let as_read = if self.raw_f32 {
            ", that the capture is not a WAV file read with --raw-f32"
        } else {
            ""
        };
        eprintln!(
            "emtrack: {}: the framing looks wrong: {} of the first {} frames do not fit one carrier per slot or the model; check --slot-samples ({}) and --carrier-hz ({} Hz), --frame-offset ({}: the first frame must start with transmitter x), --channels ({}){as_read}, and that --gains matches the hardware",
            self.capture.name(),
            self.check.bad,
            self.check.seen,
            self.framing.slot_samples,
            self.framing.carrier_hz,
            self.framing.frame_offset_samples,
            self.capture.channels(),
        );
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
                eprintln!(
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
            if self.capture.raw_starts_like_wav() {
                // The surest misframing of all: one hint, and the check is done.
                self.check.done = true;
                eprintln!(
                    "emtrack: {}: the framing looks wrong: the capture starts with a WAV (RIFF/WAVE) header but is read with --raw-f32: drop --raw-f32 to read it as WAV",
                    self.capture.name()
                );
            }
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
            if self.check.finish() {
                self.warn_framing();
            }
            if got > 0 {
                eprintln!(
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
        let mut judged = None;
        let (record, pose) = match self.demod.demodulate(&self.buf, channels) {
            Ok(d) => {
                let (record, pose, residual) = match self.tracker.solve(&d.s) {
                    Ok(solved) => (
                        PoseRecord::solved(&self.out.solved(&solved)),
                        Some(self.out.pose(&solved.pose)),
                        Some(solved.residual),
                    ),
                    Err(e) => (PoseRecord::error(e.to_string()), None, None),
                };
                let silent = d.s.iter().all(|v| *v == 0.0);
                if self.check.wants(frame) && !silent && d.clipped_samples == 0 {
                    judged = Some(self.misframed(residual));
                }
                (record.with_clipped(d.clipped_samples), pose)
            }
            Err(e) => (PoseRecord::error(e.to_string()), None),
        };
        if self.check.record(judged) {
            self.warn_framing();
        }
        self.frame += 1;
        Ok(Some(Frame {
            record: record.at_frame(frame, t_s),
            pose,
            t_s,
        }))
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let capture = args
        .capture_arg
        .as_ref()
        .or(args.capture_flag.as_ref())
        .expect("clap requires the capture");
    crate::cli_args::check_input_file(capture)?;
    // The server first: a capture on standard input blocks until its header arrives,
    // and a client should be able to connect before that.
    let server = match args.igtl {
        Some(addr) => Some(
            IgtlServer::bind(args.igtl_options.config(addr))
                .with_context(|| format!("--igtl: cannot listen on {addr}"))?,
        ),
        None => None,
    };
    let mut poses = CapturePoses::open(capture, &args.source, &args.tracking)?;
    let stdout = std::io::stdout().lock();
    let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    let mut writer = PoseWriter::new(out, args.format.into());
    let result = (|| -> anyhow::Result<()> {
        while let Some(frame) = poses.next_frame()? {
            writer.write(&frame.record)?;
            if poses.is_live() || server.is_some() {
                writer.flush()?;
            }
            if let (Some(server), Some(pose)) = (&server, &frame.pose) {
                server.publish(pose, frame.t_s);
            }
        }
        Ok(())
    })();
    writer.flush()?;
    if let Some(server) = server {
        server.shutdown();
    }
    if result.is_ok() && poses.frames() == 0 {
        eprintln!("emtrack: {}", no_records_note(poses.name()));
    }
    result
}
