//! `emtrack simulate`: signal matrices of a pose or of the built-in trajectory.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use emtrack_core::{CoilModel, EulerAngles, Pose, Sphere, SphericalPosition, nalgebra::Vector3};
use emtrack_dsp::{Gaussian, Impairments, Synthesizer};
use emtrack_io::GainSource;
use rand::{SeedableRng, rngs::StdRng};

use crate::capture::{CaptureSink, DEFAULT_SAMPLE_RATE_HZ, FramingArgs, amplitude};
use crate::cli_args::UsageError;
use crate::cli_args::{
    finite_f64, gains_value, load_coil_model, load_gains, non_negative_f64, positive_f64,
    warn_if_implausible_distance, warn_if_radians,
};
use crate::sim::{Noise, demo_pose};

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
}

/// `simulate --capture … --plant`: the closed loop of real hardware.
#[derive(clap::Args, Debug)]
pub struct PlantArgs {
    /// Simulate the whole plant: the drive of `emtrack excite` (same --idle-slot and
    /// --ramp-samples) through the coils to receiver channels with their own phases and
    /// gains, a reference channel, a latency and a sample-clock offset the tracker does
    /// not know, driver-current drift, hum, noise and quantization (one pose per drive
    /// frame).
    #[arg(long, requires = "capture")]
    pub plant: bool,
    /// The drive has an idle slot per frame (`excite --idle-slot`).
    #[arg(long, requires = "plant")]
    pub idle_slot: bool,
    /// Raised-cosine ramps of the drive, samples (`excite --ramp-samples`).
    #[arg(long, value_name = "R", default_value_t = 0, requires = "plant")]
    pub ramp_samples: usize,
    /// Receiver channel phases x, y, z, degrees.
    #[arg(long, value_name = "A,B,C", allow_hyphen_values = true, value_parser = parse_triple, requires = "plant")]
    pub receiver_phase_deg: Option<[f64; 3]>,
    /// Receiver channel gains x, y, z.
    #[arg(long, value_name = "A,B,C", value_parser = parse_triple, requires = "plant")]
    pub receiver_gain: Option<[f64; 3]>,
    /// Coil current phases x, y, z (per slot), degrees.
    #[arg(long, value_name = "A,B,C", allow_hyphen_values = true, value_parser = parse_triple, requires = "plant")]
    pub slot_phase_deg: Option<[f64; 3]>,
    /// Latency between output and input, samples (fractional allowed).
    #[arg(long, value_name = "L", default_value_t = 0.0, value_parser = non_negative_f64, requires = "plant")]
    pub latency_samples: f64,
    /// Input sample clock offset from the output's, ppm.
    #[arg(long, value_name = "PPM", default_value_t = 0.0, allow_hyphen_values = true, value_parser = finite_f64, requires = "plant")]
    pub clock_ppm: f64,
    /// Relative driver-current drift (0.05: ±5 %, a slow sinusoid per coil).
    #[arg(long, value_name = "D", default_value_t = 0.0, value_parser = non_negative_f64, requires = "plant")]
    pub current_drift: f64,
    /// Receiver x, y, z on these input channels.
    #[arg(long, value_name = "A,B,C", value_parser = crate::cmd::track::parse_receiver_channels, requires = "plant")]
    pub receiver_channels: Option<[usize; 3]>,
    /// The sense-resistor voltage (the coil current, 1 at full drive) on this channel.
    #[arg(long, value_name = "N", requires = "plant")]
    pub reference_channel: Option<usize>,
    /// The reference channel's amplitude at full drive, signal units (default 40 % of
    /// --full-scale; `track --reference-amplitude` takes the same value).
    #[arg(long, value_name = "V", value_parser = positive_f64, requires = "reference_channel")]
    pub reference_amplitude: Option<f64>,
    /// Quantize to this many bits (24: a 24-bit converter at --full-scale).
    #[arg(long, value_name = "BITS", value_parser = clap::value_parser!(u32).range(8..=32), requires = "plant")]
    pub bits: Option<u32>,
    /// Drop COUNT input samples from sample START on (a lost block).
    #[arg(long, value_name = "START,COUNT", value_parser = parse_drop, requires = "plant")]
    pub drop_samples: Option<(u64, u64)>,
}

fn parse_triple(text: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected three numbers A,B,C"))?;
    match v[..] {
        [a, b, c] if v.iter().all(|x| x.is_finite()) => Ok([a, b, c]),
        _ => Err(format!("{text:?}: expected three finite numbers A,B,C")),
    }
}

fn parse_drop(text: &str) -> Result<(u64, u64), String> {
    let v: Vec<u64> = text
        .split(',')
        .map(|t| t.trim().parse::<u64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected START,COUNT (samples)"))?;
    match v[..] {
        [a, b] => Ok((a, b)),
        _ => Err(format!("{text:?}: expected START,COUNT (samples)")),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatrixFormat {
    Text,
    Jsonl,
}

fn parse_sphere(text: &str) -> Result<Sphere, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected X,Y,Z,RADIUS_M[,K]"))?;
    if !(v.len() == 4 || v.len() == 5) || !v.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "{text:?}: expected four or five finite numbers X,Y,Z,RADIUS_M[,K]"
        ));
    }
    if v[3] <= 0.0 {
        return Err(format!("{text:?}: the radius must be positive"));
    }
    let response = v.get(4).copied().unwrap_or(1.0);
    if !(-0.5..=1.0).contains(&response) {
        return Err(format!("{text:?}: K = (μr−1)/(μr+2) lies in [−0.5, 1]"));
    }
    Ok(Sphere {
        centre_m: Vector3::new(v[0], v[1], v[2]),
        radius_m: v[3],
        response,
    })
}

fn parse_pose(text: &str) -> Result<Pose, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected six numbers R,ALPHA,BETA,PSI,THETA,PHI"))?;
    if v.len() != 6 {
        return Err(format!(
            "{text:?}: expected six numbers R,ALPHA,BETA,PSI,THETA,PHI, found {}",
            v.len()
        ));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(format!("{text:?}: every value must be finite"));
    }
    if v[0] <= 0.0 {
        return Err(format!("{text:?}: R must be positive"));
    }
    warn_if_implausible_distance("--pose R", v[0]);
    warn_if_radians("--pose", text, &v[1..]);
    Ok(Pose::from_spherical_euler(
        SphericalPosition::from_degrees(v[0], v[1], v[2]),
        EulerAngles::from_degrees(v[3], v[4], v[5]),
    ))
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
        if args.plant.plant {
            return write_plant_capture(args, &model, count, &pose_at, path);
        }
        return write_capture(args, &model, poses, count, path);
    }
    if args.raw_f32 || args.pcm16 || args.hum != Noise::Absolute(0.0) {
        return Err(UsageError(
            "--raw-f32, --pcm16 and --hum describe a capture: add --capture FILE".into(),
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
fn model_signals(
    args: &Args,
    model: &CoilModel,
    pose: &Pose,
) -> anyhow::Result<emtrack_core::nalgebra::Matrix3<f64>> {
    let Some(mut s) = model.signals(pose) else {
        // Not finite: either the sensor sits on a coil (a characterized coil's
        // singularity, or R = 0), or the gains are so large that the field overflows.
        let largest_gain = model.gains().matrix().amax();
        let r_m = pose.position_m.norm();
        if r_m > 0.0 && model.is_ideal() || !largest_gain.is_finite() {
            bail!(
                "the simulated signals are not finite: gains up to {largest_gain:e} overflow at R = {r_m} m"
            );
        }
        bail!("the simulated pose lies on a coil");
    };
    for sphere in &args.sphere {
        s += sphere
            .scattered_signals(model, pose)
            .context("a --sphere lies on a coil or the sensor")?;
    }
    Ok(s)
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
    let fs = args
        .framing
        .requested_sample_rate()
        .unwrap_or(DEFAULT_SAMPLE_RATE_HZ);
    let framing = args.framing.framing(fs)?;
    args.framing.check_buffers(args.channels)?;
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
    let mut synth = Synthesizer::new(framing, imp)?;
    let mut rng = Gaussian::new(args.seed);
    let mut sink = CaptureSink::create(
        &path.to_path_buf(),
        args.raw_f32,
        args.pcm16,
        args.channels,
        fs,
        full_scale,
    )?;
    let channels = args.channels;
    let offset = framing.frame_offset_samples;
    let mut buf = vec![0.0f64; 4096 * channels];
    let mut done = 0u64;
    while done < offset {
        let n = (offset - done).min(4096) as usize;
        synth.offset(done, channels, &mut rng, &mut buf[..n * channels]);
        sink.write(&buf[..n * channels], full_scale)?;
        done += n as u64;
    }
    buf.resize(framing.frame_samples() * channels, 0.0);
    let mut peak = 0.0f64;
    for (k, pose) in poses.enumerate() {
        let s = model_signals(args, model, &pose)?;
        peak = peak.max(s.amax());
        synth.frame(k as u64, &s, channels, &mut rng, &mut buf);
        sink.write(&buf, full_scale)?;
    }
    sink.finish()?;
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
        eprintln!("emtrack: warning: amplitudes exceed --full-scale: samples saturate (clipped)");
    }
    Ok(())
}

/// `simulate --capture --plant`: the drive through the plant (see
/// [`emtrack_dsp::Plant`]), one pose per drive frame.
fn write_plant_capture(
    args: &Args,
    model: &CoilModel,
    count: usize,
    pose_at: &dyn Fn(usize) -> Pose,
    path: &Path,
) -> anyhow::Result<()> {
    let p = &args.plant;
    let fs = args
        .framing
        .requested_sample_rate()
        .unwrap_or(DEFAULT_SAMPLE_RATE_HZ);
    let framing = args.framing.framing(fs)?;
    let full_scale = args.framing.full_scale;
    let map = p.receiver_channels.unwrap_or([0, 1, 2]);
    let needed = map
        .iter()
        .chain(p.reference_channel.iter())
        .max()
        .map_or(3, |m| m + 1);
    if args.channels < needed {
        return Err(UsageError(format!(
            "--channels {}: the plant writes channel {} (add --channels {needed})",
            args.channels,
            needed - 1
        ))
        .into());
    }
    if let Some(r) = p.reference_channel
        && map.contains(&r)
    {
        return Err(UsageError(format!("--reference-channel {r} is a receiver channel")).into());
    }
    args.framing.check_buffers(args.channels)?;
    let drive = emtrack_dsp::Excitation::new(framing, p.idle_slot, p.ramp_samples, 1.0, 3, None)
        .map_err(|e| UsageError(e.to_string()))?;
    let noise = amplitude(
        args.sample_noise
            .or(args.noise)
            .unwrap_or(Noise::Absolute(0.0)),
        full_scale,
    );
    let plant = emtrack_dsp::Plant {
        receiver_phase_rad: p
            .receiver_phase_deg
            .unwrap_or([0.0; 3])
            .map(f64::to_radians),
        receiver_gain: p.receiver_gain.unwrap_or([1.0; 3]),
        slot_phase_rad: p.slot_phase_deg.unwrap_or([0.0; 3]).map(f64::to_radians),
        latency_samples: p.latency_samples,
        clock_ppm: p.clock_ppm,
        current_drift: p.current_drift,
        hum_amplitude: amplitude(args.hum, full_scale),
        hum_hz: args.hum_hz,
        noise_rms: noise,
        receiver_channels: map,
        reference: p
            .reference_channel
            .map(|c| (c, p.reference_amplitude.unwrap_or(0.4 * full_scale))),
        channels: args.channels,
        bits: p.bits,
        ..emtrack_dsp::Plant::ideal(drive, full_scale)
    };
    let mut sink = CaptureSink::create(
        &path.to_path_buf(),
        args.raw_f32,
        args.pcm16,
        args.channels,
        fs,
        full_scale,
    )?;
    let mut rng = Gaussian::new(args.seed);
    let mut peak = 0.0f64;
    let written = plant.render(
        count,
        &mut |k| -> anyhow::Result<_> {
            let s = model_signals(args, model, &pose_at(k))?;
            peak = peak.max(s.amax());
            Ok(s)
        },
        p.drop_samples,
        &mut rng,
        &mut |piece| sink.write(piece, full_scale),
    )?;
    sink.finish()?;
    eprintln!(
        "emtrack: wrote {count} drive frames through the plant ({written} samples × {} channels, {:.3} s at {fs} Hz) to {}; largest amplitude {:.0} = {:.0}% of full scale {}",
        args.channels,
        written as f64 / fs,
        crate::output::display_name(path),
        peak,
        peak / full_scale * 100.0,
        full_scale
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_argument() {
        let p = parse_pose("0.3,30,45,10,30,45").unwrap();
        assert!((p.position_m.norm() - 0.3).abs() < 1e-15);
        assert!(parse_pose("0.3,30,45").is_err());
        assert!(parse_pose("-0.3,30,45,10,30,45").is_err());
        assert!(parse_pose("0.3,30,45,10,30,nan").is_err());
        assert!(parse_pose("0.3,-30,45,-10,-30,-45").is_ok());
        assert!(parse_sphere("0.3,0.05,-0.02,0.01").is_ok());
        assert_eq!(parse_sphere("0,0,0,0.01,-0.5").unwrap().response, -0.5);
        assert!(parse_sphere("0,0,0,0").is_err());
        assert!(parse_sphere("0,0,0,0.01,2").is_err());
        assert!(parse_sphere("0,0,0").is_err());
    }
}
