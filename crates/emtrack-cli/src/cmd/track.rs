//! `emtrack track`: poses from raw receiver samples (docs/reference.md §3, §5.3).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use emtrack_core::nalgebra::{Complex, Matrix3};
use emtrack_core::{Pose, Tracker};
use emtrack_dsp::{
    Demodulator, Framing, IqFrame, PhaseCorrection, corrected, energy_profile, idle_ratio,
    locate_edge,
};
use emtrack_io::matrix_input::no_records_note;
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
    /// A frame has a fourth, idle slot with every coil off (`excite --idle-slot`):
    /// frame = x, y, z, idle. A frame whose idle slot carries the carrier is reported
    /// as misframed (a cyclic shift of the slots, a wrong --frame-offset).
    #[arg(long)]
    pub idle_slot: bool,
    /// Frame lock: none (frames start at --frame-offset) or auto (found from the idle
    /// slot, followed through sample-clock offsets, re-found after dropped samples;
    /// needs --idle-slot). Records then carry "lock".
    #[arg(long, value_enum, default_value_t = SyncArg::None)]
    pub sync: SyncArg,
    /// Input channels of receiver x, y, z (default 0,1,2).
    #[arg(long, value_name = "A,B,C", value_parser = parse_receiver_channels)]
    pub receiver_channels: Option<[usize; 3]>,
    /// Input channel carrying the transmitter current (the voltage across a sense
    /// resistor in series with the coils): each slot's column of S is divided by that
    /// slot's complex current amplitude (driver drift, temperature and the slot phases
    /// cancel), and with --sync auto it is the sync signal.
    #[arg(long, value_name = "N")]
    pub reference_channel: Option<usize>,
    /// The reference channel's amplitude at nominal current (signal units): the
    /// normalized columns are multiplied by it, so that S keeps the units of the
    /// gains (calibrate with the same value).
    #[arg(long, value_name = "V", default_value_t = 1.0, value_parser = crate::cli_args::positive_f64, requires = "reference_channel")]
    pub reference_amplitude: f64,
}

/// `--sync`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum SyncArg {
    /// Frames start at --frame-offset, one every frame length.
    #[default]
    None,
    /// Frames are found in the data (the idle slot).
    Auto,
}

/// `--receiver-channels A,B,C`: three distinct channel numbers.
pub fn parse_receiver_channels(text: &str) -> Result<[usize; 3], String> {
    let v: Vec<usize> = text
        .split(',')
        .map(|t| t.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected three channel numbers A,B,C"))?;
    let [a, b, c] = v[..] else {
        return Err(format!(
            "{text:?}: expected three channel numbers A,B,C (receiver x, y, z), found {}",
            v.len()
        ));
    };
    if a == b || b == c || a == c {
        return Err(format!("{text:?}: the three receiver channels must differ"));
    }
    if a.max(b).max(c) >= crate::capture::MAX_CHANNELS {
        return Err(format!(
            "{text:?}: channels are numbered below {}",
            crate::capture::MAX_CHANNELS
        ));
    }
    Ok([a, b, c])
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
///
/// Real hardware (`emtrack excite` driving the coils): --idle-slot (frames of x, y, z and
/// an idle slot) with --sync auto finds the frames in the data and follows the clock;
/// --reference-channel N divides each slot by the transmitter current; --receiver-channels
/// A,B,C reads the receivers anywhere; --gains CAL.toml from `calibrate phase` corrects
/// the channel and slot phases; --emit matrices writes signal matrices instead of poses.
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
    /// What to write per frame: poses, or the demodulated signal matrices as JSON lines
    /// {"frame", "t_s", "s", "s_quadrature", "clipped", …} (the records `solve` reads,
    /// and with known poses `calibrate points --capture-matrices`).
    #[arg(long, value_enum, default_value_t = Emit::Poses)]
    pub emit: Emit,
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

/// `--emit`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum Emit {
    /// Pose records.
    #[default]
    Poses,
    /// Signal-matrix records.
    Matrices,
}

/// One frame of a capture: its record, and the pose to stream if it has one.
pub struct Frame {
    /// The output record.
    pub record: PoseRecord,
    /// The solved pose (`None` for an error record).
    pub pose: Option<Pose>,
    /// Start of the frame, seconds.
    pub t_s: f64,
    /// The frame's signal-matrix record.
    pub matrices: MatrixRecord,
    /// The complex amplitudes before any phase correction (reference-normalized with
    /// a reference channel), for the phase calibration; `None` for an error frame.
    pub z: Option<[[Complex<f64>; 3]; 3]>,
}

/// A demodulated frame (`track --emit matrices`, docs/reference.md §4.8).
#[derive(Debug, Clone, serde::Serialize)]
pub struct MatrixRecord {
    /// Frame number.
    pub frame: u64,
    /// Start of the frame, seconds.
    pub t_s: f64,
    /// The signed signal matrix, rows receiver.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub s: Option<[[f64; 3]; 3]>,
    /// What is left at 90° to the common phase.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub s_quadrature: Option<[[f64; 3]; 3]>,
    /// Saturated samples of the frame's windows.
    pub clipped: u32,
    /// `searching`, `locked`, `lost` (with --sync auto).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lock: Option<&'static str>,
    /// The reference channel's amplitude per slot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference_amplitude: Option<[f64; 3]>,
    /// The common carrier phase removed, degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase_deg: Option<f64>,
    /// Why the frame has no matrix.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|t| m[(r, t)]))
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
    map: [usize; 3],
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
                *rk = frame[(t * n + m + k) * channels + map[ch]] as f64 - fit;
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

/// Samples of a capture kept in memory around the frame being read: a window that
/// can start anywhere at or after the previous one (frame lock moves it by fractions
/// of a frame), in bounded memory.
struct Stream {
    buf: Vec<f32>,
    /// Stream sample index of `buf[0]`.
    start: u64,
    /// Samples held.
    held: usize,
    channels: usize,
    eof: bool,
}

impl Stream {
    fn new(channels: usize, frame_samples: usize) -> Self {
        Self {
            buf: vec![0.0; 2 * frame_samples * channels],
            start: 0,
            held: 0,
            channels,
            eof: false,
        }
    }

    /// Samples `at .. at + len` (fewer at the end of the capture); `at` must not lie
    /// before an earlier window's start.
    fn window(
        &mut self,
        capture: &mut Capture,
        at: u64,
        len: usize,
    ) -> Result<&[f32], CaptureError> {
        let c = self.channels;
        debug_assert!(at >= self.start);
        let drop = (at.saturating_sub(self.start)).min(self.held as u64) as usize;
        self.buf.copy_within(drop * c..self.held * c, 0);
        self.held -= drop;
        self.start += drop as u64;
        // Skip samples not yet read that lie before `at`.
        while self.start < at && !self.eof {
            let n = ((at - self.start) as usize).min(self.buf.len() / c);
            let got = capture.fill(&mut self.buf[..n * c])? / c;
            self.start += got as u64;
            if got < n {
                self.eof = true;
            }
        }
        if self.buf.len() < len * c {
            self.buf.resize(len * c, 0.0);
        }
        while self.held < len && !self.eof {
            let got = capture.fill(&mut self.buf[self.held * c..len * c])? / c;
            if got < len - self.held {
                self.eof = true;
            }
            self.held += got;
        }
        let n = if self.start == at {
            self.held.min(len)
        } else {
            0
        };
        Ok(&self.buf[..n * c])
    }
}

/// Idle-slot energy (relative to the coil slots') above which a frame is misframed
/// (fixed framing) or the lock is lost: clean data gives the noise-to-signal energy
/// ratio (below 0.01 at any usable signal-to-noise ratio), a coil in the idle slot
/// about 1.
pub const IDLE_RATIO_MAX: f64 = 0.25;

/// Frame lock (`--sync auto`).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Lock {
    Searching,
    Locked {
        /// Where the rising edge of coil x lies in a frame, samples from its start,
        /// measured when the lock was found.
        edge_ref: f64,
        /// Smoothed timing error (samples).
        error_avg: f64,
    },
}

/// A capture turned into pose records frame by frame, in bounded memory.
pub struct CapturePoses {
    capture: Capture,
    demod: Demodulator,
    tracker: Tracker,
    /// `--output-frame` and the coil file's correction.
    out: crate::cli_args::FrameOut,
    framing: Framing,
    stream: Stream,
    frame: u64,
    /// Stream sample index of the next frame's start.
    next_start: u64,
    done: bool,
    live: bool,
    check: FramingCheck,
    raw_f32: bool,
    slots: usize,
    map: [usize; 3],
    reference: Option<usize>,
    sync: Option<Lock>,
    correction: PhaseCorrection,
    reference_scale: f64,
    emit: Emit,
    profile_raw: Vec<f64>,
    profile: Vec<f64>,
    /// The first frame's offset check and WAV sniff are done.
    started: bool,
    /// Consecutive frames without lock (for the one-time hint).
    searching: u32,
}

/// Frames searched without lock before the hint on stderr.
const SEARCH_HINT_FRAMES: u32 = 10;

/// Frames of timing error (smoothed) before the frame start is moved by a sample.
const LOCK_SMOOTHING: f64 = 0.2;

impl CapturePoses {
    /// Opens the capture and sets up the demodulator and the tracker.
    pub fn open(
        path: &Path,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
    ) -> anyhow::Result<Self> {
        Self::open_with(path, source, tracking, Emit::Poses)
    }

    /// [`CapturePoses::open`], for poses or matrices.
    pub fn open_with(
        path: &Path,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
        emit: Emit,
    ) -> anyhow::Result<Self> {
        if source.sync == SyncArg::Auto && !source.idle_slot {
            return Err(crate::cli_args::UsageError(
                "--sync auto finds frames by their idle slot: add --idle-slot (and drive with `emtrack excite --idle-slot`)".into(),
            )
            .into());
        }
        let capture = Capture::open(&OpenOptions {
            path,
            raw_f32: source.raw_f32,
            channels: source.channels,
            sample_rate_hz: source.framing.requested_sample_rate(),
            full_scale: source.framing.full_scale,
        })?;
        Self::from_capture(capture, source, tracking, emit, path.as_os_str() == "-")
    }

    /// Tracks an open capture (`live`: flush every record).
    pub fn from_capture(
        capture: Capture,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
        emit: Emit,
        live: bool,
    ) -> anyhow::Result<Self> {
        if source.sync == SyncArg::Auto && !source.idle_slot {
            return Err(crate::cli_args::UsageError(
                "--sync auto finds frames by their idle slot: add --idle-slot (and drive with `emtrack excite --idle-slot`)".into(),
            )
            .into());
        }
        let tracker = tracking.tracker()?;
        let out = tracking.frame_out()?;
        let gains = *tracker.gains();
        let correction = phase_correction(tracking, source.reference_channel)?;
        let channels = capture.channels();
        let map = source.receiver_channels.unwrap_or([0, 1, 2]);
        for (what, c) in map
            .iter()
            .map(|c| ("--receiver-channels", *c))
            .chain(source.reference_channel.map(|c| ("--reference-channel", c)))
        {
            if c >= channels {
                return Err(crate::cli_args::UsageError(format!(
                    "{what}: channel {c} does not exist in {} ({channels} channels, numbered from 0)",
                    capture.name()
                ))
                .into());
            }
        }
        if let Some(r) = source.reference_channel
            && map.contains(&r)
        {
            return Err(crate::cli_args::UsageError(format!(
                "--reference-channel {r} is also a receiver channel ({},{},{})",
                map[0], map[1], map[2]
            ))
            .into());
        }
        let framing = source
            .framing
            .framing(capture.sample_rate_hz())
            .with_context(|| capture.name().to_string())?;
        source
            .framing
            .check_buffers(channels)
            .with_context(|| capture.name().to_string())?;
        let demod = Demodulator::new(framing, source.detector.into())
            .with_context(|| format!("{}: framing", capture.name()))?
            .with_gains(&gains)
            .with_clip_level(source.framing.clip_level());
        let slots = if source.idle_slot { 4 } else { 3 };
        let frame_samples = slots * framing.slot_samples;
        Ok(Self {
            stream: Stream::new(channels, frame_samples),
            capture,
            demod,
            tracker,
            out,
            framing,
            frame: 0,
            next_start: framing.frame_offset_samples,
            done: false,
            live,
            check: FramingCheck::default(),
            raw_f32: source.raw_f32,
            slots,
            map,
            reference: source.reference_channel,
            sync: (source.sync == SyncArg::Auto).then_some(Lock::Searching),
            correction,
            reference_scale: source.reference_amplitude,
            emit,
            profile_raw: vec![0.0; frame_samples],
            profile: vec![0.0; frame_samples],
            started: false,
            searching: 0,
        })
    }

    /// Replaces the phase correction (of `--gains FILE`).
    pub fn set_phase_correction(&mut self, correction: PhaseCorrection) {
        self.correction = correction;
    }

    /// Frames delivered so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    /// The capture's name in messages.
    pub fn name(&self) -> &str {
        self.capture.name()
    }

    fn frame_samples(&self) -> usize {
        self.slots * self.framing.slot_samples
    }

    /// Whether the frame in `block` looks misframed, given its solved residual
    /// (`None`: not solvable): windows that do not hold one steady carrier, or a model
    /// misfit far beyond what the measured noise explains, or no solution.
    fn misframed(&self, block: &[f32], iq: &IqFrame, residual: Option<f64>) -> bool {
        let n3 = 3 * self.framing.slot_samples * self.capture.channels();
        let w = window_fit(
            &block[..n3],
            self.capture.channels(),
            self.map,
            &self.framing,
            &iq.i,
            &iq.q,
        );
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
        log_line!(
            "emtrack: {}: the framing looks wrong: {} of the first {} frames do not fit one carrier per slot or the model; check --slot-samples ({}) and --carrier-hz ({} Hz), --frame-offset ({}: the first frame must start with transmitter x), --channels ({}){as_read}, and that --gains matches the hardware; with an idle slot in the drive, --idle-slot --sync auto finds the frames itself",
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

    /// The frame rate of the capture (frames per second).
    pub fn frame_rate_hz(&self) -> f64 {
        self.framing.sample_rate_hz / self.frame_samples() as f64
    }

    /// The channels whose energy marks the idle slot: the reference, or the receivers.
    fn sync_channels(&self) -> Vec<usize> {
        match self.reference {
            Some(r) => vec![r],
            None => self.map.to_vec(),
        }
    }

    /// Half a carrier period, odd: the smoothing of the energy profile.
    fn smoothing(&self) -> usize {
        let half_period = self.framing.sample_rate_hz / self.framing.carrier_hz / 2.0;
        (half_period.round() as usize) | 1
    }

    /// Samples by which a lock places the frame start before the measured edge of
    /// coil x: the detection windows then end that much before their slot does, and
    /// start that much later than the settle samples allow for.
    fn guard_samples(&self) -> f64 {
        ((self.framing.settle_samples / 8).max(2) + self.smoothing() / 2) as f64
    }

    fn fill_profile(&mut self, block_len: usize) {
        let sync = self.sync_channels();
        let smooth = self.smoothing();
        let channels = self.capture.channels();
        let block = &self.stream.buf[..block_len];
        energy_profile(
            block,
            channels,
            &sync,
            smooth,
            &mut self.profile_raw,
            &mut self.profile,
        );
    }

    /// The next frame: its record (`frame`, `t_s`, the pose or an error, `clipped`) and,
    /// when solved, its pose; `None` at the end of the capture (a trailing partial frame
    /// is reported on stderr). Truncated or unreadable data is an error naming the
    /// capture and sample offset.
    pub fn next_frame(&mut self) -> anyhow::Result<Option<Frame>> {
        if self.done {
            return Ok(None);
        }
        if !self.started {
            self.started = true;
            if self.capture.raw_starts_like_wav() {
                // The surest misframing of all: one hint, and the check is done.
                self.check.done = true;
                log_line!(
                    "emtrack: {}: the framing looks wrong: the capture starts with a WAV (RIFF/WAVE) header but is read with --raw-f32: drop --raw-f32 to read it as WAV",
                    self.capture.name()
                );
            }
        }
        let frame = self.frame;
        let channels = self.capture.channels();
        let len = self.frame_samples();
        let at = self.next_start;
        let got = self
            .stream
            .window(&mut self.capture, at, len)
            .map_err(|mut e| {
                e.frame = format!(" (frame {frame})");
                e
            })?
            .len();
        if got < len * channels {
            self.done = true;
            if self.check.finish() {
                self.warn_framing();
            }
            if self.stream.start < at {
                log_line!(
                    "emtrack: {}: the capture ends at sample {} within the frame offset of {}: no frame",
                    self.capture.name(),
                    self.stream.start,
                    self.framing.frame_offset_samples
                );
            } else if got > 0 {
                log_line!(
                    "emtrack: {}: trailing partial frame {frame} ({} of {} samples from sample offset {}) is not a pose",
                    self.capture.name(),
                    got / channels,
                    len,
                    at,
                );
            }
            return Ok(None);
        }
        let t_s = at as f64 / self.framing.sample_rate_hz;
        self.frame += 1;
        self.next_start = at + len as u64;
        let lock_state = self.sync.map(|_| self.follow_lock(at, len * channels));
        if let Some(Err((state, _))) = &lock_state {
            self.searching += u32::from(*state == "searching");
            if self.searching == SEARCH_HINT_FRAMES {
                log_line!(
                    "emtrack: {}: no frame lock after {SEARCH_HINT_FRAMES} frames: is the drive written with `emtrack excite --idle-slot`, with the same --slot-samples ({}) and --carrier-hz ({} Hz)? Is the {} connected?",
                    self.capture.name(),
                    self.framing.slot_samples,
                    self.framing.carrier_hz,
                    match self.reference {
                        Some(r) => format!("reference channel {r}"),
                        None => "receiver".to_string(),
                    }
                );
            }
        } else {
            self.searching = 0;
        }
        if let Some(Err(why)) = &lock_state {
            let (lock, message) = why;
            return Ok(Some(self.error_frame(
                frame,
                t_s,
                0,
                Some(lock),
                message.clone(),
            )));
        }
        let lock = lock_state.map(|_| "locked");
        let block = &self.stream.buf[..len * channels];
        let iq = match self
            .demod
            .iq_mapped(block, channels, self.map, self.reference)
        {
            Ok(iq) => iq,
            Err(e) => return Ok(Some(self.error_frame(frame, t_s, 0, lock, e.to_string()))),
        };
        if self.sync.is_none() && self.slots == 4 {
            self.fill_profile(len * channels);
            let ratio = idle_ratio(
                &self.profile,
                self.framing.slot_samples,
                self.framing.settle_samples,
            );
            if ratio.is_nan() || ratio > IDLE_RATIO_MAX {
                return Ok(Some(self.error_frame(
                    frame,
                    t_s,
                    iq.clipped_samples,
                    lock,
                    format!(
                        "misframed: the idle slot carries {:.0}% of a coil slot's energy (the slots are shifted: check --frame-offset, or use --sync auto)",
                        ratio * 100.0
                    ),
                )));
            }
        }
        let c = match corrected(
            &iq,
            &self.correction,
            self.reference_scale,
            self.demod.gains_reciprocal(),
        ) {
            Ok(c) => c,
            Err(e) => {
                return Ok(Some(self.error_frame(
                    frame,
                    t_s,
                    iq.clipped_samples,
                    lock,
                    format!("reference channel {}: {e}", self.reference.unwrap_or(0)),
                )));
            }
        };
        let quadrature = {
            let n = c.s.norm();
            if n > 0.0 {
                c.s_quadrature.norm() / n
            } else {
                0.0
            }
        };
        let matrices = MatrixRecord {
            frame,
            t_s,
            s: Some(rows(&c.s)),
            s_quadrature: Some(rows(&c.s_quadrature)),
            clipped: iq.clipped_samples,
            lock,
            reference_amplitude: c.reference_amplitude,
            phase_deg: Some(c.phase_rad.to_degrees()),
            error: None,
        };
        let z =
            emtrack_dsp::normalized(&iq, &PhaseCorrection::default(), self.reference_scale).ok();
        if self.emit == Emit::Matrices {
            let mut record = PoseRecord::error("not solved (--emit matrices)");
            record.error = None;
            return Ok(Some(Frame {
                record: record.at_frame(frame, t_s),
                pose: None,
                t_s,
                matrices,
                z,
            }));
        }
        let mut judged = None;
        let (record, residual, pose) = match self.tracker.solve(&c.s) {
            Ok(solved) => (
                PoseRecord::solved(&self.out.solved(&solved)),
                Some(solved.residual),
                Some(self.out.pose(&solved.pose)),
            ),
            Err(e) => (PoseRecord::error(e.to_string()), None, None),
        };
        let silent = c.s.iter().all(|v| *v == 0.0);
        if self.sync.is_none()
            && self.slots == 3
            && self.check.wants(frame)
            && !silent
            && iq.clipped_samples == 0
        {
            let block = &self.stream.buf[..len * channels];
            judged = Some(self.misframed(block, &iq, residual));
        }
        if self.check.record(judged) {
            self.warn_framing();
        }
        let mut record = record.with_clipped(iq.clipped_samples).at_frame(frame, t_s);
        record.lock = lock;
        record.quadrature = Some(quadrature);
        Ok(Some(Frame {
            record,
            pose,
            t_s,
            matrices,
            z,
        }))
    }

    fn error_frame(
        &self,
        frame: u64,
        t_s: f64,
        clipped: u32,
        lock: Option<&'static str>,
        message: String,
    ) -> Frame {
        let mut record = PoseRecord::error(message.clone())
            .with_clipped(clipped)
            .at_frame(frame, t_s);
        record.lock = lock;
        Frame {
            record,
            pose: None,
            t_s,
            matrices: MatrixRecord {
                frame,
                t_s,
                s: None,
                s_quadrature: None,
                clipped,
                lock,
                reference_amplitude: None,
                phase_deg: None,
                error: Some(message),
            },
            z: None,
        }
    }

    /// Frame lock on the block just read (at stream sample `at`): keeps the lock
    /// (moving the next frame's start to follow the clock), or finds it (the next
    /// frame then starts at the measured frame start); `Err((state, why))` for a frame
    /// that is not locked.
    fn follow_lock(&mut self, at: u64, values: usize) -> Result<(), (&'static str, String)> {
        let len = self.frame_samples();
        self.fill_profile(values);
        let n = self.framing.slot_samples;
        let guard = self.guard_samples();
        let at_start = at == self.framing.frame_offset_samples;
        let edge = locate_edge(&self.profile, n, at_start);
        let name = self.capture.name().to_string();
        match (self.sync.expect("sync"), edge) {
            (
                Lock::Locked {
                    edge_ref,
                    error_avg,
                },
                Ok(e),
            ) => {
                let ratio = idle_ratio(&self.profile, n, self.framing.settle_samples);
                let mut pos = e.edge;
                if pos > len as f64 / 2.0 {
                    pos -= len as f64;
                }
                let error = pos - edge_ref;
                if ratio <= IDLE_RATIO_MAX && error.abs() <= guard / 2.0 {
                    let avg = (1.0 - LOCK_SMOOTHING) * error_avg + LOCK_SMOOTHING * error;
                    let shift = avg.round();
                    if shift != 0.0 {
                        self.next_start =
                            (self.next_start as i64 + shift as i64).max(at as i64 + 1) as u64;
                    }
                    self.sync = Some(Lock::Locked {
                        edge_ref,
                        error_avg: avg - shift,
                    });
                    return Ok(());
                }
                log_line!(
                    "emtrack: {name}: lost frame lock at frame {} (sample {at}): the coil-x edge moved by {error:.1} samples, idle slot at {:.0}% of a coil slot's energy; searching",
                    self.frame - 1,
                    ratio * 100.0
                );
                self.sync = Some(Lock::Searching);
                // Search in this very block: the next frame is locked again.
                self.acquire(at, e, guard);
                Err((
                    "lost",
                    "frame lock lost (dropped samples?): not a pose".into(),
                ))
            }
            (Lock::Locked { .. }, Err(why)) => {
                log_line!(
                    "emtrack: {name}: lost frame lock at frame {} (sample {at}): {why}; searching",
                    self.frame - 1
                );
                self.sync = Some(Lock::Searching);
                Err(("lost", format!("frame lock lost: {why}")))
            }
            (Lock::Searching, Ok(e)) => {
                self.acquire(at, e, guard);
                Err((
                    "searching",
                    "no frame lock yet (found: the next frame is locked)".into(),
                ))
            }
            (Lock::Searching, Err(why)) => Err(("searching", format!("no frame lock yet: {why}"))),
        }
    }

    /// Sets the next frame's start from an edge found in the block at `at`, and the
    /// lock's reference edge position.
    fn acquire(&mut self, at: u64, e: emtrack_dsp::EdgeEstimate, guard: f64) {
        let len = self.frame_samples() as u64;
        // Frame start = edge − guard, as a stream sample; the window can only move
        // forwards, so a start before this block moves one frame on.
        let target = at as f64 + e.edge - guard;
        let mut start = target.round().max(0.0) as u64;
        if start <= at {
            start += len;
        }
        let edge_ref = e.edge - (start as f64 - at as f64);
        let edge_ref = edge_ref.rem_euclid(len as f64);
        let edge_ref = if edge_ref > len as f64 / 2.0 {
            edge_ref - len as f64
        } else {
            edge_ref
        };
        self.next_start = start;
        self.sync = Some(Lock::Locked {
            edge_ref,
            error_avg: 0.0,
        });
        log_line!(
            "emtrack: {}: frame lock: frames start at sample {start} (idle slot of {} quiet samples)",
            self.capture.name(),
            e.quiet_samples
        );
    }
}

/// The phase calibration of `--gains FILE` (`receiver_phase_deg`,
/// `transmitter_phase_deg`), or none.
pub fn phase_correction(
    tracking: &TrackingArgs,
    reference: Option<usize>,
) -> anyhow::Result<PhaseCorrection> {
    let emtrack_io::GainSource::File(path) = &tracking.gains else {
        return Ok(PhaseCorrection::default());
    };
    if tracking.coils.is_some() {
        return Ok(PhaseCorrection::default());
    }
    let name = path.display().to_string();
    let cal =
        emtrack_io::CalibrationFile::load(path).map_err(|e| anyhow::anyhow!("--gains {e}"))?;
    if let Some(v) = cal.extra.get("phase_reference_channel") {
        let calibrated = v.as_integer().map(|c| c as usize);
        if calibrated != reference {
            let say = |r: Option<usize>| {
                r.map_or("no reference channel".to_string(), |c| {
                    format!("reference channel {c}")
                })
            };
            log_line!(
                "emtrack: warning: --gains {name}: the phases were calibrated with {}, this capture is read with {}: they do not apply as they are (recalibrate, or use the same --reference-channel)",
                say(calibrated),
                say(reference)
            );
        }
    }
    Ok(
        match cal
            .phases_deg(&name)
            .map_err(|e| anyhow::anyhow!("--gains {e}"))?
        {
            Some([r, t]) => PhaseCorrection {
                receiver_rad: r.map(f64::to_radians),
                transmitter_rad: t.map(f64::to_radians),
            },
            None => PhaseCorrection::default(),
        },
    )
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let capture = args
        .capture_arg
        .as_ref()
        .or(args.capture_flag.as_ref())
        .expect("clap requires the capture");
    crate::cli_args::check_input_file(capture)?;
    if args.emit == Emit::Matrices && args.format == Format::Csv {
        return Err(crate::cli_args::UsageError(
            "--emit matrices writes JSON lines: drop --format csv".into(),
        )
        .into());
    }
    let Some(addr) = args.igtl else {
        return track(args, capture);
    };
    if args.emit == Emit::Matrices {
        return Err(crate::cli_args::UsageError(
            "--emit matrices writes signal matrices, not poses: drop --igtl".into(),
        )
        .into());
    }
    let result = track_and_stream(args, capture, addr);
    // Last words (the error) come after the queued log lines, not before them.
    crate::log::flush(Duration::from_secs(1));
    result
}

/// Records only: as fast as the capture is read.
fn track(args: &Args, capture: &Path) -> anyhow::Result<()> {
    let mut poses = CapturePoses::open_with(capture, &args.source, &args.tracking, args.emit)?;
    let stdout = std::io::stdout().lock();
    let mut out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    if args.emit == Emit::Matrices {
        use std::io::Write;
        let result = (|| -> anyhow::Result<()> {
            while let Some(frame) = poses.next_frame()? {
                serde_json::to_writer(&mut out, &frame.matrices)?;
                out.write_all(b"\n")?;
                if poses.is_live() {
                    out.flush()?;
                }
            }
            Ok(())
        })();
        out.flush()?;
        if result.is_ok() && poses.frames() == 0 {
            log_line!("emtrack: {}", no_records_note(poses.name()));
        }
        return result;
    }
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
    if result.is_ok() && poses.frames() == 0 {
        log_line!("emtrack: {}", no_records_note(poses.name()));
    }
    result
}

/// Records and an OpenIGTLink stream, paced and stopped as `serve` streams a capture.
fn track_and_stream(args: &Args, path: &Path, addr: SocketAddr) -> anyhow::Result<()> {
    crate::streaming::check_wait_clients(args.wait_clients, &args.igtl_options)?;
    let live = path.as_os_str() == "-";
    let stop = install_signal_handlers()?;
    // The gains and coil files are checked before binding, even when the capture's
    // header is read later.
    args.tracking.tracker()?;
    let capture = CaptureSource::spawn(path, &args.source, &args.tracking, false)?;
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
        let mut frames = 0u64;
        while let Some(frame) = stream.recv(&capture.frames) {
            let frame = frame?;
            frames += 1;
            let Some(t_s) = stream.due(Some(frame.t_s)) else {
                break;
            };
            writer.write(&frame.record)?;
            writer.flush()?;
            if let Some(pose) = &frame.pose {
                stream.publish(pose, t_s);
            }
        }
        if frames == 0 && !stream.stopped() {
            let name = if live {
                "<stdin>".to_string()
            } else {
                path.display().to_string()
            };
            log_line!("emtrack: {}", no_records_note(&name));
        }
        Ok(())
    })();
    let flushed = writer.flush();
    crate::streaming::shut_down(server, &stop);
    result.and(flushed.map_err(Into::into))
}
