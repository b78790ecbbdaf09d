//! `emtrack simulate`: signal matrices of a pose or of the built-in trajectory.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use emtrack_core::{CoilModel, Pose, Sphere};
use emtrack_dsp::{Impairments, Synthesizer};
use emtrack_io::GainSource;
use emtrack_sim::{Noise, SignalError, demo_pose, render_capture};
use rand::{SeedableRng, rngs::StdRng};

use crate::capture::{CaptureSink, DEFAULT_SAMPLE_RATE_HZ, FramingArgs, amplitude};
use crate::cli_args::UsageError;
use crate::cli_args::{
    finite_f64, gains_value, load_coil_model, load_gains, non_negative_f64, positive_f64,
};

mod parse;
mod plant;
mod sensors;

use parse::{parse_pose, parse_sphere};
pub use plant::PlantArgs;

/// Signal matrices S (nine numbers row-major per line, the input of `solve`) of one pose,
/// or, without --pose, of the built-in trajectory (a figure-eight in front of the
/// transmitter), with optional Gaussian measurement noise.
///
/// With --capture, writes instead the raw receiver samples of those poses (docs/reference.md §4.7),
/// one frame per pose, the input of `track`: a WAV file (32-bit float, or 16-bit PCM
/// with --pcm16), or raw interleaved little-endian f32 with --raw-f32 (`-` for stdout).
/// Samples are in signal units (S as volts): in slot t channel r carries
/// S[r][t]·cos(2πF n/fs + φ0), plus --sample-noise (σ per sample), --hum, --drift and a
/// settle transient; samples saturate at ±--full-scale.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Pose as R,ALPHA,BETA,PSI,THETA,PHI (metres, degrees). A warning says what was
    /// understood when R exceeds 10 m or every angle lies within ±2π (radians?).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub pose: Option<Pose>,
    /// Poses from a file instead: pose records as `solve` writes them (JSON lines with
    /// position_m and quat_wxyz, transmitter frame), one matrix per record, in order (`-`:
    /// standard input). A record with "error" is refused with its line.
    #[arg(long, value_name = "FILE|-", conflicts_with_all = ["pose", "count"])]
    pub poses: Option<PathBuf>,
    /// Gains: a named set or a calibration file.
    #[arg(long, short, value_parser = gains_value, default_value = "paper")]
    pub gains: GainSource,
    /// Noise on each signal matrix (without --capture): SIGMA in signal units, or P% of
    /// each matrix's largest element.
    #[arg(long, value_name = "SIGMA|P%", value_parser = Noise::parse, conflicts_with_all = ["noise", "sample_noise", "capture"])]
    pub matrix_noise: Option<Noise>,
    /// Noise on each raw sample (with --capture): SIGMA in signal units, or P% of the
    /// full scale.
    #[arg(long, value_name = "SIGMA|P%", value_parser = Noise::parse, requires = "capture", conflicts_with = "noise")]
    pub sample_noise: Option<Noise>,
    /// Deprecated, kept with its old meaning: --matrix-noise without --capture,
    /// --sample-noise with --capture.
    #[arg(long, value_name = "SIGMA|P%", value_parser = Noise::parse)]
    pub noise: Option<Noise>,
    /// Seed of the noise generator (same seed, same output).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of matrices: repeats of --pose (default 1), or samples of the trajectory
    /// (default 200); at least 1.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub count: Option<usize>,
    /// Simulated hardware: a coil characterization file (TOML, docs/design.md) instead
    /// of the point-dipole model with --gains.
    #[arg(long, value_name = "FILE")]
    pub coils: Option<PathBuf>,
    /// A field distorter: a sphere at X,Y,Z (transmitter frame, m) of RADIUS_M, with
    /// response K = (μr−1)/(μr+2) (default 1, ferromagnetic; −0.5 for a conductor at
    /// high frequency), seen as the induced dipole of the transmitter's field. Repeatable.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_sphere, value_name = "X,Y,Z,RADIUS_M[,K]")]
    pub sphere: Vec<Sphere>,
    /// Output: text (nine numbers per line) or jsonl ({"s": [[…],[…],[…]]}).
    #[arg(long, value_enum, default_value = "text")]
    pub format: MatrixFormat,
    /// Write a raw capture to this file (`-`: stdout, with --raw-f32) instead of matrices.
    #[arg(long, value_name = "FILE|-")]
    pub capture: Option<PathBuf>,
    /// Capture as raw interleaved little-endian f32 instead of WAV.
    #[arg(long)]
    pub raw_f32: bool,
    /// Capture as 16-bit PCM WAV (32767 = --full-scale) instead of 32-bit float.
    #[arg(long)]
    pub pcm16: bool,
    /// Channels of the capture (3 receiver channels; more carry noise and hum only).
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = crate::capture::channels_value)]
    pub channels: usize,
    #[command(flatten)]
    pub framing: FramingArgs,
    /// Mains hum amplitude (peak) on each receiver channel: signal units or P% of the
    /// full scale.
    #[arg(long, value_parser = Noise::parse, default_value = "0")]
    pub hum: Noise,
    /// Mains frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 50.0, value_parser = positive_f64)]
    pub hum_hz: f64,
    /// Slow drift (a 0.5 Hz sinusoid) amplitude: signal units or P% of the full scale.
    #[arg(long, value_parser = Noise::parse, default_value = "0")]
    pub drift: Noise,
    /// Carrier phase φ0, degrees (the tracker does not know it).
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.0,
        allow_hyphen_values = true,
        value_parser = finite_f64
    )]
    pub phase_deg: f64,
    /// Settle transient: the previous slot's coil rings down as exp(−m/τ) at the start of
    /// each slot, τ in samples (0: none).
    #[arg(long, value_name = "TAU", default_value_t = 0.0, value_parser = non_negative_f64)]
    pub transient_tau: f64,
    #[command(flatten)]
    pub plant: PlantArgs,
    /// With --capture: time or frequency division (`--multiplex fdm --carriers-hz
    /// F1,F2,F3 --window-samples W`: every coil on its own carrier, one pose per window,
    /// through the plant as with --plant; --phase-deg shifts every carrier).
    #[command(flatten)]
    pub multiplex: crate::multiplex_args::MultiplexArgs,
    /// With --capture: every sensor of a tracker configuration (TOML, docs/reference.md
    /// §4.12) on its channels, with its gains or coils (--gains for those that give
    /// none), each at its --sensor-pose or moved by --motion; the input of `track
    /// --tracker-config`. Poses in the tracker (transmitter) frame.
    #[arg(long, value_name = "FILE", requires = "capture", conflicts_with_all = ["pose", "poses", "coils", "plant"])]
    pub tracker_config: Option<PathBuf>,
    /// With --tracker-config: the fixed pose of sensor NAME, R,ALPHA,BETA,PSI,THETA,PHI
    /// (metres, degrees; transmitter frame). Repeatable.
    #[arg(long, value_name = "NAME=R,A,B,PSI,THETA,PHI", allow_hyphen_values = true, value_parser = sensors::parse_sensor_pose, requires = "tracker_config")]
    pub sensor_pose: Vec<(String, Pose)>,
    /// With --tracker-config: how the sensors without --sensor-pose move. tools: the
    /// tools demo (`serve --demo tools`): the reference sensor static, one other sensor
    /// pivoting about its tip (its tip_from_sensor_m) at (0.30, 0.05, −0.06) m.
    #[arg(long, value_enum, requires = "tracker_config")]
    pub motion: Option<sensors::Motion>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatrixFormat {
    Text,
    Jsonl,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let model = match &args.coils {
        Some(path) => load_coil_model(path)?,
        None => CoilModel::ideal(load_gains(&args.gains)?),
    };
    let from_file = args.poses.as_deref().map(read_poses).transpose()?;
    // Poses are generated as they are written: any --count in bounded memory.
    let count = from_file.as_ref().map_or(
        args.count
            .unwrap_or(if args.pose.is_some() { 1 } else { 200 }),
        Vec::len,
    );
    let pose_at = |k: usize| match (&from_file, args.pose) {
        (Some(poses), _) => poses[k],
        (None, Some(p)) => p,
        (None, None) => demo_pose(k, count),
    };
    let poses = (0..count).map(pose_at);
    if let Some(path) = &args.capture {
        if crate::output::is_stdout(path) && !args.raw_f32 {
            return Err(UsageError(
                "--capture -: a WAV capture needs a file (it is finished by seeking); add --raw-f32 to write raw f32 samples to stdout".into(),
            )
            .into());
        }
        let fdm = args.multiplex.multiplex == crate::multiplex_args::Multiplex::Fdm;
        args.framing.check_multiplex(fdm)?;
        if fdm && (args.drift != Noise::Absolute(0.0) || args.transient_tau != 0.0) {
            return Err(UsageError(
                "--drift and --transient-tau describe the time-division synthesizer; with --multiplex fdm use --plant's --current-drift".into(),
            )
            .into());
        }
        if let Some(config) = &args.tracker_config {
            return sensors::write_sensors_capture(args, config, count, path);
        }
        if args.plant.plant || fdm {
            return plant::write_plant_capture(args, &model, count, &pose_at, path);
        }
        return write_capture(args, &model, poses, count, path);
    }
    if args.raw_f32
        || args.pcm16
        || args.hum != Noise::Absolute(0.0)
        || args.multiplex.multiplex != crate::multiplex_args::Multiplex::Tdm
        || args.multiplex.carriers_hz.is_some()
        || args.multiplex.window_samples.is_some()
    {
        return Err(UsageError(
            "--raw-f32, --pcm16, --hum and --multiplex describe a capture: add --capture FILE"
                .into(),
        )
        .into());
    }
    let noise = args
        .matrix_noise
        .or(args.noise)
        .unwrap_or(Noise::Absolute(0.0));
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for pose in poses {
        let s = noise.apply(&model_signals(args, &model, &pose)?, &mut rng);
        match args.format {
            MatrixFormat::Text => {
                let mut first = true;
                for r in 0..3 {
                    for t in 0..3 {
                        if !first {
                            out.write_all(b" ")?;
                        }
                        first = false;
                        write!(out, "{}", s[(r, t)])?;
                    }
                }
                out.write_all(b"\n")?;
            }
            MatrixFormat::Jsonl => {
                let rows: [[f64; 3]; 3] =
                    std::array::from_fn(|r| std::array::from_fn(|t| s[(r, t)]));
                serde_json::to_writer(&mut out, &serde_json::json!({ "s": rows }))?;
                out.write_all(b"\n")?;
            }
        }
    }
    out.flush()?;
    Ok(())
}

/// The poses of `simulate --poses FILE`: every record must carry a pose.
fn read_poses(path: &Path) -> anyhow::Result<Vec<Pose>> {
    let (reader, name) = crate::cmd::pivot::open_input(path)?;
    emtrack_io::pose_input::read_pose_records(reader, &name)?
        .into_iter()
        .map(|r| {
            r.pose.map_err(|e| {
                anyhow::anyhow!("{name}: line {}: a record without a pose: {e}", r.line)
            })
        })
        .collect()
}

/// The impairments of a capture from the command line.
pub fn impairments(
    noise: Noise,
    hum: Noise,
    hum_hz: f64,
    drift: Noise,
    phase_deg: f64,
    transient_tau: f64,
    full_scale: f64,
) -> anyhow::Result<Impairments> {
    if !(hum_hz.is_finite() && hum_hz > 0.0) {
        bail!("--hum-hz {hum_hz}: must be finite and positive");
    }
    if !phase_deg.is_finite() {
        bail!("--phase-deg {phase_deg}: must be finite");
    }
    if !(transient_tau.is_finite() && transient_tau >= 0.0) {
        bail!("--transient-tau {transient_tau}: must be finite and non-negative");
    }
    Ok(Impairments {
        phase_rad: phase_deg.to_radians(),
        noise_rms: amplitude(noise, full_scale),
        hum_amplitude: amplitude(hum, full_scale),
        hum_hz,
        hum_phase_rad: 0.3,
        drift_amplitude: amplitude(drift, full_scale),
        transient_tau_samples: transient_tau,
    })
}

/// The noise-free signal matrix of a pose: the coil model's, plus the field scattered by
/// every `--sphere`.
pub(crate) fn model_signals(
    args: &Args,
    model: &CoilModel,
    pose: &Pose,
) -> anyhow::Result<emtrack_core::nalgebra::Matrix3<f64>> {
    emtrack_sim::model_signals(model, &args.sphere, pose).map_err(|e| match e {
        SignalError::SphereOnCoil => anyhow::anyhow!("a --sphere lies on a coil or the sensor"),
        e => e.into(),
    })
}

/// An open capture output: the synthesizer of the framing and impairments of the
/// command line, and the sink.
pub(super) struct CaptureOut {
    pub synth: Synthesizer,
    pub sink: CaptureSink,
    pub fs: f64,
    pub framing: emtrack_dsp::Framing,
    pub channels: usize,
}

impl CaptureOut {
    pub fn open(args: &Args, channels: usize, path: &Path) -> anyhow::Result<Self> {
        let fs = args
            .framing
            .requested_sample_rate()
            .unwrap_or(DEFAULT_SAMPLE_RATE_HZ);
        let framing = args.framing.framing(fs)?;
        args.framing.check_buffers(channels)?;
        let full_scale = args.framing.full_scale;
        let imp = impairments(
            args.sample_noise
                .or(args.noise)
                .unwrap_or(Noise::Absolute(0.0)),
            args.hum,
            args.hum_hz,
            args.drift,
            args.phase_deg,
            args.transient_tau,
            full_scale,
        )?;
        let synth = Synthesizer::new(framing, imp)?;
        let sink = CaptureSink::create(
            &path.to_path_buf(),
            args.raw_f32,
            args.pcm16,
            channels,
            fs,
            full_scale,
        )?;
        Ok(Self {
            synth,
            sink,
            fs,
            framing,
            channels,
        })
    }

    /// Finishes the file and says what was written.
    pub fn finish(self, args: &Args, count: usize, peak: f64, path: &Path) -> anyhow::Result<()> {
        let Self {
            sink,
            fs,
            framing,
            channels,
            ..
        } = self;
        sink.finish()?;
        let full_scale = args.framing.full_scale;
        let offset = framing.frame_offset_samples;
        let samples = offset as f64 + (count as f64) * framing.frame_samples() as f64;
        eprintln!(
            "emtrack: wrote {} frames ({samples} samples × {channels} channels, {:.3} s at {fs} Hz) to {}; largest amplitude {:.0} = {:.0}% of full scale {}",
            count,
            samples / fs,
            crate::output::display_name(path),
            peak,
            peak / full_scale * 100.0,
            full_scale
        );
        if peak > full_scale {
            eprintln!(
                "emtrack: warning: amplitudes exceed --full-scale: samples saturate (clipped)"
            );
        }
        Ok(())
    }
}

fn write_capture(
    args: &Args,
    model: &CoilModel,
    poses: impl Iterator<Item = Pose>,
    count: usize,
    path: &Path,
) -> anyhow::Result<()> {
    if args.channels < 3 {
        bail!(
            "--channels {}: the receiver needs 3 (x, y, z)",
            args.channels
        );
    }
    let mut capture = CaptureOut::open(args, args.channels, path)?;
    let full_scale = args.framing.full_scale;
    let mut poses = poses;
    let peak = render_capture(
        &mut capture.synth,
        args.channels,
        args.seed,
        count,
        &mut |_| -> anyhow::Result<_> {
            let pose = poses.next().context("fewer poses than frames")?;
            model_signals(args, model, &pose)
        },
        &mut |piece| capture.sink.write(piece, full_scale),
    )?;
    capture.finish(args, count, peak, path)
}
