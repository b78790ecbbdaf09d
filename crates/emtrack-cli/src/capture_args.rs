//! The capture options shared by every command that tracks a capture (`track`, `serve
//! --capture`, `calibrate phase`, the demo's closed loop), and the pipeline they build
//! from them with `emtrack-stream`: the capture, its framing, and a tracking stage of
//! one sensor.

use std::path::{Path, PathBuf};

use emtrack_core::LabFrame;
use emtrack_dsp::PhaseCorrection;
use emtrack_io::TrackerConfig;
use emtrack_stream::source::capture::{self as lib, CaptureConfig, MAX_CHANNELS};
use emtrack_stream::tracker_setup::{SensorDefaults, stage_from_config};
use emtrack_stream::{SensorSpec, TrackingStage};

use crate::capture::{Capture, DetectorArg, FramingArgs, OpenOptions};
use crate::cli_args::{ModelKind, OutputFrame, TrackingArgs, UsageError};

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
    #[command(flatten)]
    pub rate: crate::multiplex_args::CaptureRateArgs,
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
    if a.max(b).max(c) >= MAX_CHANNELS {
        return Err(format!(
            "{text:?}: channels are numbered below {}",
            MAX_CHANNELS
        ));
    }
    Ok([a, b, c])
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

impl CaptureArgs {
    /// The pipeline's capture settings (a usage error for multiplexing flags that do
    /// not apply).
    pub fn config(&self) -> Result<CaptureConfig, UsageError> {
        self.framing.check_multiplex(
            self.rate.multiplex.multiplex == crate::multiplex_args::Multiplex::Fdm,
        )?;
        let (fdm, pose_rate) = self.rate.config(self.framing.config().slot_len())?;
        Ok(CaptureConfig {
            framing: self.framing.config(),
            detector: self.detector.into(),
            idle_slot: self.idle_slot,
            sync_auto: self.sync == SyncArg::Auto,
            reference_channel: self.reference_channel,
            reference_amplitude: self.reference_amplitude,
            raw_f32: self.raw_f32,
            fdm,
            pose_rate,
        })
    }
}

/// The one sensor of the command line: the tracker, output frame and phases of the
/// tracking options, on `--receiver-channels` (unnamed: records without `"sensor"`).
pub fn sensor_spec(tracking: &TrackingArgs, source: &CaptureArgs) -> anyhow::Result<SensorSpec> {
    let tracker = tracking.tracker()?;
    let out = tracking.frame_out()?;
    let phase = phase_correction(tracking, source.reference_channel)?;
    Ok(SensorSpec::new(tracker)
        .on_channels(source.receiver_channels.unwrap_or([0, 1, 2]))
        .with_frame_out(out)
        .with_phase(phase))
}

/// `--tracker-config FILE` (`track`, `serve --capture`).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct SensorsArgs {
    /// A tracker configuration (TOML, docs/reference.md §4.12): several sensors on
    /// their own channels, each with its calibration, hemisphere and workspace, tools
    /// with a tip, a reference sensor. One record per sensor per frame with "sensor"
    /// and "status"; OpenIGTLink streams the PLUS-named transforms and a STATUS
    /// message when a sensor's status changes. --gains and --hemisphere apply to the
    /// sensors that give none.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["receiver_channels", "coils"])]
    pub tracker_config: Option<PathBuf>,
}

/// The tracking stage of a command: the sensors of `tracker_config`, or the tracking
/// options' single sensor on `--receiver-channels`.
pub fn stage(
    tracking: &TrackingArgs,
    source: &CaptureArgs,
    tracker_config: Option<&Path>,
) -> anyhow::Result<TrackingStage> {
    let Some(path) = tracker_config else {
        return tracking
            .filter
            .apply_to_capture(TrackingStage::single(sensor_spec(tracking, source)?));
    };
    if tracking.output_frame == OutputFrame::Stage {
        return Err(UsageError(
            "--tracker-config: --output-frame stage is the frame of one sensor on a motion stage; use transmitter or lab".into(),
        )
        .into());
    }
    if tracking.registration.is_some() && tracking.output_frame != OutputFrame::Lab {
        return Err(UsageError("--registration applies with --output-frame lab".into()).into());
    }
    if tracking.model == ModelKind::Characterized {
        return Err(UsageError(
            "--tracker-config: a sensor's characterized model is its coils = FILE in the configuration; drop --model characterized".into(),
        )
        .into());
    }
    crate::cli_args::check_input_file(path).map_err(|e| anyhow::anyhow!("--tracker-config {e}"))?;
    let config = TrackerConfig::load(path).map_err(|e| anyhow::anyhow!("--tracker-config {e}"))?;
    let lab = match tracking.output_frame {
        OutputFrame::Lab => Some(config_lab_frame(
            &config,
            path,
            tracking.registration.as_deref(),
        )?),
        _ => None,
    };
    let defaults = SensorDefaults {
        lab,
        gains: tracking.gains.clone(),
        hemisphere: tracking.hemisphere,
        method: tracking.method.into(),
        noise: tracking.noise_sigma.into(),
        distortion_threshold: tracking.distortion_threshold,
    };
    let stage = stage_from_config(&config, &defaults)
        .map_err(|e| anyhow::anyhow!("--tracker-config {e}"))?;
    tracking.filter.apply_to_capture(stage)
}

/// The lab frame of `--output-frame lab` with `--tracker-config`: the configuration's
/// `lab_from_tracker`, or `--registration`'s; both, or neither, is a usage error (two
/// frames would be ambiguous; the transmitter offset of a calibration file is one
/// sensor's, not the tracker's).
fn config_lab_frame(
    config: &TrackerConfig,
    path: &Path,
    registration: Option<&Path>,
) -> anyhow::Result<LabFrame> {
    match (config.lab_from_tracker, registration) {
        (Some(_), Some(reg)) => Err(UsageError(format!(
            "--output-frame lab: {} has a [lab_from_tracker] and --registration {} gives another; drop one",
            path.display(),
            reg.display()
        ))
        .into()),
        (Some(f), None) => Ok(LabFrame::new(f)),
        (None, Some(reg)) => emtrack_io::registration::load_lab_from_tracker(reg)
            .map(LabFrame::new)
            .map_err(|e| anyhow::anyhow!("--registration {e}")),
        (None, None) => Err(UsageError(format!(
            "--output-frame lab with --tracker-config needs a [lab_from_tracker] in {} or --registration FILE (from `emtrack calibrate register`)",
            path.display()
        ))
        .into()),
    }
}

/// With several sensors, OpenIGTLink streams `<Name>ToTracker`: a lab pose under that
/// name would be a lie, so streaming stays in the tracker frame.
pub fn check_stream_frame(tracking: &TrackingArgs, sensors: &SensorsArgs) -> anyhow::Result<()> {
    if sensors.tracker_config.is_some() && tracking.output_frame != OutputFrame::Transmitter {
        return Err(UsageError(
            "--tracker-config: OpenIGTLink streams <Name>ToTracker in the tracker frame; --output-frame lab applies to `track` records without --igtl".into(),
        )
        .into());
    }
    Ok(())
}

/// Loads what the sensors need (the gains and coil files, or the tracker
/// configuration and every file it names) to report a bad one before a server binds.
pub fn check_sensors(
    tracking: &TrackingArgs,
    source: &CaptureArgs,
    sensors: &SensorsArgs,
) -> anyhow::Result<()> {
    match &sensors.tracker_config {
        None => tracking.tracker().map(drop),
        Some(path) => stage(tracking, source, Some(path)).map(drop),
    }
}

/// One sensor's part of a capture frame (the only one with the command line's single
/// sensor).
pub type Frame = lib::SensorFrame;

/// A capture tracked with the command line's single sensor, frame by frame.
pub struct CapturePoses(lib::CapturePoses);

impl CapturePoses {
    /// Opens the capture and sets up the demodulator and the tracker, for poses or
    /// matrices.
    pub fn open_with(
        path: &Path,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
        emit: Emit,
    ) -> anyhow::Result<Self> {
        Self::open_stage(path, source, tracking, None, emit)
    }

    /// Opens the capture and tracks the sensors of `tracker_config` (the tracking
    /// options' single sensor without one).
    pub fn open_stage(
        path: &Path,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
        tracker_config: Option<&Path>,
        emit: Emit,
    ) -> anyhow::Result<Self> {
        let config = source.config()?;
        config.check()?;
        let stage = stage(tracking, source, tracker_config)?;
        let capture = Capture::open(&OpenOptions {
            path,
            raw_f32: source.raw_f32,
            channels: source.channels,
            sample_rate_hz: source.framing.requested_sample_rate(),
            full_scale: source.framing.full_scale,
        })?;
        let solve = emit == Emit::Poses;
        let live = path.as_os_str() == "-";
        Ok(Self(lib::CapturePoses::new(
            capture, &config, stage, solve, live,
        )?))
    }

    /// Tracks an open capture (`live`: flush every record).
    pub fn from_capture(
        capture: Capture,
        source: &CaptureArgs,
        tracking: &TrackingArgs,
        emit: Emit,
        live: bool,
    ) -> anyhow::Result<Self> {
        let config = source.config()?;
        config.check()?;
        let stage = tracking
            .filter
            .apply_to_capture(TrackingStage::single(sensor_spec(tracking, source)?))?;
        let solve = emit == Emit::Poses;
        Ok(Self(lib::CapturePoses::new(
            capture, &config, stage, solve, live,
        )?))
    }

    /// Replaces the phase correction (of `--gains FILE`).
    pub fn set_phase_correction(&mut self, correction: PhaseCorrection) {
        self.0.stage_mut().set_phase(0, correction);
    }

    /// The next frame; `None` at the end of the capture.
    pub fn next_frame(&mut self) -> anyhow::Result<Option<Frame>> {
        Ok(self.0.next_frame()?.map(lib::Frame::into_first))
    }

    /// The capture's name in messages.
    pub fn name(&self) -> &str {
        self.0.name()
    }

    /// The pipeline itself (every sensor's part of each frame).
    pub fn into_inner(self) -> lib::CapturePoses {
        self.0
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
            emtrack_stream::log_line!(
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
