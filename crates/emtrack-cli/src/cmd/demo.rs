//! `emtrack demo` (and plain `emtrack`): the paper's hardware simulated end to end —
//! raw receiver samples along the built-in trajectory, demodulated and tracked with the
//! isotropic and the anisotropic model.

use std::io::Write;
use std::time::Instant;

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{GainMatrix, HemisphereMode, Pose, Tracker, signal_matrix};
use emtrack_dsp::{
    Demodulator, Detector, Excitation, Framing, Gaussian, Impairments, Plant, Synthesizer,
};

use crate::capture::{DEFAULT_FULL_SCALE, amplitude};
use crate::sim::{ErrorStats, Noise, demo_trajectory};

/// Simulate the paper's hardware (Table 1 gains) along a built-in trajectory down to
/// the receiver's raw samples (100 kHz, 16-bit, 10 kHz carrier with an unknown phase,
/// white noise, 50 Hz hum and a settle transient), demodulate them, track them with the
/// isotropic and the anisotropic model, and print an accuracy summary.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of poses (frames) along the trajectory, 1 to 50000 (the demo holds its
    /// whole capture in memory, 7.2 kB per pose).
    #[arg(long, default_value_t = 2000, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=MAX_POSES))]
    pub poses: usize,
    /// White noise per raw sample: SIGMA in signal units or P% of the full scale.
    /// (--noise is the old name, same meaning.)
    #[arg(long = "sample-noise", visible_alias = "noise", value_name = "SIGMA|P%", value_parser = Noise::parse, default_value = "0.02%")]
    pub noise: Noise,
    /// 50 Hz mains hum (peak): signal units or P% of the full scale.
    #[arg(long, value_parser = Noise::parse, default_value = "1%")]
    pub hum: Noise,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also run the closed loop of real hardware: `excite`'s drive through a plant with
    /// receiver and slot phases, latency, clock offset, current drift and a reference
    /// channel, tracked with frame lock, before and after the phase calibration (at most
    /// 1000 poses).
    #[arg(long)]
    pub closed_loop: bool,
}

/// Most poses of a demo run.
const MAX_POSES: u64 = 50_000;

impl Default for Args {
    fn default() -> Self {
        Self {
            poses: 2000,
            noise: Noise::Relative(0.0002),
            hum: Noise::Relative(0.01),
            seed: 1,
            closed_loop: false,
        }
    }
}

/// Accuracy of one model along the trajectory.
#[derive(Debug, Clone, Copy, Default)]
pub struct Summary {
    pub position_m: ErrorStats,
    pub attitude_rad: ErrorStats,
    pub failures: usize,
    pub clipped_frames: usize,
}

/// Carrier phase of the demo, degrees (the tracker does not know it).
const PHASE_DEG: f64 = 47.0;
/// Settle transient time constant of the demo, samples.
const TRANSIENT_TAU: f64 = 4.0;

/// The demo's capture: 16-bit samples (as f32 signal units), 3 channels.
pub fn capture(args: &Args, framing: Framing, true_gains: &GainMatrix, truth: &[Pose]) -> Vec<f32> {
    let fs = DEFAULT_FULL_SCALE;
    let imp = Impairments {
        phase_rad: PHASE_DEG.to_radians(),
        noise_rms: amplitude(args.noise, fs),
        hum_amplitude: amplitude(args.hum, fs),
        hum_hz: 50.0,
        transient_tau_samples: TRANSIENT_TAU,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).expect("the default framing is valid");
    let mut rng = Gaussian::new(args.seed);
    let mut frame = vec![0.0f64; framing.frame_samples() * 3];
    let mut out = Vec::with_capacity(truth.len() * frame.len());
    let step = fs / 32767.0;
    for (k, pose) in truth.iter().enumerate() {
        synth.frame(
            k as u64,
            &signal_matrix(true_gains, pose),
            3,
            &mut rng,
            &mut frame,
        );
        out.extend(
            frame
                .iter()
                .map(|&v| ((v / step).round().clamp(-32768.0, 32767.0) * step) as f32),
        );
    }
    out
}

/// Demodulates and tracks the capture with `model_gains`.
pub fn track(
    samples: &[f32],
    framing: Framing,
    detector: Detector,
    model_gains: &GainMatrix,
    truth: &[Pose],
) -> Summary {
    let demod = Demodulator::new(framing, detector)
        .expect("the default framing is valid")
        .with_gains(model_gains)
        .with_clip_level(DEFAULT_FULL_SCALE * (1.0 - 1e-6));
    let mut tracker = Tracker::new(*model_gains, HemisphereMode::default());
    let mut summary = Summary::default();
    for (frame, truth) in samples.chunks_exact(demod.frame_len(3)).zip(truth) {
        let Ok(d) = demod.demodulate(frame, 3) else {
            summary.failures += 1;
            continue;
        };
        if d.clipped_samples > 0 {
            summary.clipped_frames += 1;
        }
        match tracker.solve(&d.s) {
            Ok(solved) => {
                summary
                    .position_m
                    .push((solved.pose.position_m - truth.position_m).norm());
                summary
                    .attitude_rad
                    .push(solved.pose.attitude_error_rad(truth));
            }
            Err(_) => summary.failures += 1,
        }
    }
    summary
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let start = Instant::now();
    let framing = Framing::default();
    let gains = GainMatrix::paper_simulation();
    let isotropic = GainMatrix::paper_simulation_isotropic();
    let truth = demo_trajectory(args.poses);
    let samples = capture(args, framing, &gains, &truth);
    let iso = track(&samples, framing, Detector::default(), &isotropic, &truth);
    let aniso = track(&samples, framing, Detector::default(), &gains, &truth);
    let plain = track(&samples, framing, Detector::PlainLockIn, &gains, &truth);
    let elapsed = start.elapsed();
    let fs = DEFAULT_FULL_SCALE;
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "emtrack demo: the paper's hardware (Table 1 gains), dipole model, simulated"
    )?;
    writeln!(
        out,
        "  {} poses along a figure-eight 0.16–0.44 m in front of the transmitter,",
        args.poses
    )?;
    writeln!(
        out,
        "  turning ±60° yaw, ±40° pitch, ±90° roll, one pose per 6 ms frame;"
    )?;
    writeln!(
        out,
        "  receiver sampled at {} kHz, 16-bit (full scale {fs}), {} kHz carrier, slots of {} samples",
        framing.sample_rate_hz / 1e3,
        framing.carrier_hz / 1e3,
        framing.slot_samples
    )?;
    writeln!(
        out,
        "  ({} settle), carrier phase {PHASE_DEG}° unknown to the tracker; noise σ = {:.0} per sample,",
        framing.settle_samples,
        amplitude(args.noise, fs)
    )?;
    writeln!(
        out,
        "  50 Hz hum {:.0} peak, settle transient τ = {TRANSIENT_TAU} samples; seed {}",
        amplitude(args.hum, fs),
        args.seed
    )?;
    writeln!(
        out,
        "  {} raw samples → least-squares lock-in → signal matrices → closed form (eq. 7–17) → poses\n",
        samples.len()
    )?;
    writeln!(
        out,
        "  {:<34} {:>12} {:>12} {:>12} {:>12}",
        "model", "pos RMS mm", "pos max mm", "att RMS °", "att max °"
    )?;
    for (name, s) in [
        ("isotropic (362.36 on every pair)", &iso),
        ("anisotropic (Table 1 gains)", &aniso),
        ("  same, plain lock-in (hum leaks)", &plain),
    ] {
        writeln!(
            out,
            "  {:<34} {:>12.3} {:>12.3} {:>12.3} {:>12.3}",
            name,
            s.position_m.rms() * 1e3,
            s.position_m.max() * 1e3,
            s.attitude_rad.rms().to_degrees(),
            s.attitude_rad.max().to_degrees()
        )?;
        if s.failures > 0 {
            writeln!(out, "    ({} poses could not be solved)", s.failures)?;
        }
        if s.clipped_frames > 0 {
            writeln!(out, "    ({} frames had clipped samples)", s.clipped_frames)?;
        }
    }
    writeln!(
        out,
        "\n  The anisotropic model cuts the position RMS by {:.0}× and the attitude RMS by {:.0}×;",
        iso.position_m.rms() / aniso.position_m.rms(),
        iso.attitude_rad.rms() / aniso.attitude_rad.rms()
    )?;
    writeln!(
        out,
        "  what remains is measurement noise. ({:.2} s)",
        elapsed.as_secs_f64()
    )?;
    if args.closed_loop {
        closed_loop(args, &mut out)?;
    }
    writeln!(
        out,
        "\n  Next: `emtrack paper` (Table 2), `emtrack simulate --capture c.wav && emtrack track c.wav`."
    )?;
    Ok(())
}

/// The closed loop's plant: latency (samples), clock offset (ppm).
const LOOP_LATENCY: f64 = 333.3;
const LOOP_PPM: f64 = 100.0;
const LOOP_REFERENCE: f64 = 100_000.0;

#[derive(clap::Parser)]
struct LoopOptions {
    #[command(flatten)]
    source: crate::cmd::track::CaptureArgs,
    #[command(flatten)]
    tracking: crate::cli_args::TrackingArgs,
}

/// Renders a plant capture to raw f32 bytes.
fn render(plant: &Plant, signals: &[Matrix3<f64>], seed: u64) -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut rng = Gaussian::new(seed);
    let _ = plant.render::<std::convert::Infallible>(
        signals.len(),
        &mut |k| Ok(signals[k]),
        None,
        &mut rng,
        &mut |piece| {
            bytes.extend(piece.iter().flat_map(|&v| (v as f32).to_le_bytes()));
            Ok(())
        },
    );
    bytes
}

/// Tracks a plant capture as `track` does; for each solved record, the drive frame it
/// belongs to (from its start time, the plant's latency and clock) and the pose.
fn track_plant(
    bytes: Vec<u8>,
    flags: &[&str],
    correction: Option<emtrack_dsp::PhaseCorrection>,
    emit: crate::cmd::track::Emit,
) -> anyhow::Result<(
    Vec<crate::cmd::track::Frame>,
    crate::cmd::track::CapturePoses,
)> {
    use clap::Parser;
    let mut argv = vec!["demo"];
    argv.extend_from_slice(flags);
    let o = LoopOptions::try_parse_from(argv)?;
    let fs = Framing::default().sample_rate_hz;
    let capture = crate::capture::Capture::from_raw_bytes("<closed loop>", bytes, 4, fs);
    let mut poses = crate::cmd::track::CapturePoses::from_capture(
        capture,
        &o.source,
        &o.tracking,
        emit,
        false,
    )?;
    if let Some(c) = correction {
        poses.set_phase_correction(c);
    }
    let mut frames = Vec::new();
    while let Some(f) = poses.next_frame()? {
        frames.push(f);
    }
    Ok((frames, poses))
}

fn loop_errors(frames: &[crate::cmd::track::Frame], truth: &[Pose], plant: &Plant) -> Summary {
    let fs = Framing::default().sample_rate_hz;
    let frame_len = plant.drive.frame_samples() as f64;
    let mut s = Summary::default();
    for f in frames {
        let Some(pose) = &f.pose else {
            s.failures += 1;
            continue;
        };
        let k = (plant.transmitter_position((f.t_s * fs).round() as u64) / frame_len).round();
        if let Some(t) = truth.get(k.max(0.0) as usize) {
            s.position_m.push((pose.position_m - t.position_m).norm());
            s.attitude_rad.push(pose.attitude_error_rad(t));
        }
    }
    s
}

/// `demo --closed-loop`.
fn closed_loop(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    use crate::cmd::track::Emit;
    let framing = Framing::default();
    let drive = Excitation::new(framing, true, 20, 1.0, 3, None)?;
    let fs = DEFAULT_FULL_SCALE;
    let deg = |v: [f64; 3]| v.map(f64::to_radians);
    let ideal = Plant {
        hum_amplitude: amplitude(args.hum, fs),
        noise_rms: amplitude(args.noise, fs),
        reference: Some((3, LOOP_REFERENCE)),
        channels: 4,
        bits: Some(24),
        ..Plant::ideal(drive, fs)
    };
    let real = Plant {
        receiver_phase_rad: deg([0.0, 10.0, 20.0]),
        slot_phase_rad: deg([0.0, 5.0, -5.0]),
        latency_samples: LOOP_LATENCY,
        clock_ppm: LOOP_PPM,
        current_drift: 0.05,
        ..ideal.clone()
    };
    let gains = GainMatrix::paper_simulation();
    let truth = demo_trajectory(args.poses.min(1000));
    let signals: Vec<Matrix3<f64>> = truth.iter().map(|p| signal_matrix(&gains, p)).collect();
    let reference = LOOP_REFERENCE.to_string();
    let fixed = [
        "--idle-slot",
        "--reference-channel",
        "3",
        "--reference-amplitude",
        &reference,
    ];
    let auto = [&fixed[..], &["--sync", "auto"]].concat();
    // The phase calibration: 50 frames at one fixed pose.
    let still = vec![signals[0]; 50];
    let (cal, _) = track_plant(
        render(&real, &still, args.seed + 1),
        &auto,
        None,
        Emit::Matrices,
    )?;
    let z: Vec<_> = cal.iter().filter_map(|f| f.z).collect();
    let fit = emtrack_dsp::estimate_phases(&z)
        .ok_or_else(|| anyhow::anyhow!("closed loop: the phase fit failed"))?;
    let (ideal_frames, _) = track_plant(
        render(&ideal, &signals, args.seed),
        &fixed,
        None,
        Emit::Poses,
    )?;
    let real_bytes = render(&real, &signals, args.seed);
    let (raw_frames, _) = track_plant(real_bytes.clone(), &auto, None, Emit::Poses)?;
    let (cal_frames, _) = track_plant(real_bytes, &auto, Some(fit.correction), Emit::Poses)?;
    let first_locked = cal_frames
        .iter()
        .position(|f| f.record.lock == Some("locked"));
    let d = |v: [f64; 3]| {
        format!(
            "{:.2}/{:.2}/{:.2}°",
            v[0].to_degrees(),
            v[1].to_degrees(),
            v[2].to_degrees()
        )
    };
    writeln!(
        out,
        "\n  Closed loop (excite → plant → track), {} poses: the drive with an idle slot and 20-sample",
        truth.len()
    )?;
    writeln!(
        out,
        "  ramps; receiver phases 0/10/20°, slot phases 0/+5/−5°, latency {LOOP_LATENCY} samples, {LOOP_PPM:+} ppm,"
    )?;
    writeln!(
        out,
        "  5 % driver-current drift, the current on reference channel 3, 24-bit; tracked with"
    )?;
    writeln!(
        out,
        "  --idle-slot --sync auto --reference-channel 3: lock at record {} (the records before it",
        first_locked.map_or("none".to_string(), |k| k.to_string())
    )?;
    writeln!(
        out,
        "  are flagged); `calibrate phase` on 50 frames at one pose: receivers {}, slots {}",
        d(fit.correction.receiver_rad),
        d(fit.correction.transmitter_rad)
    )?;
    writeln!(
        out,
        "  (relative to the reference; quadrature left {:.1e}).\n",
        fit.quadrature_rms
    )?;
    writeln!(
        out,
        "  {:<34} {:>12} {:>12} {:>12} {:>12}",
        "plant", "pos RMS mm", "pos max mm", "att RMS °", "att max °"
    )?;
    for (name, frames, plant) in [
        ("ideal (no phases, known framing)", &ideal_frames, &ideal),
        ("real, phases not calibrated", &raw_frames, &real),
        ("real, phases calibrated", &cal_frames, &real),
    ] {
        let s = loop_errors(frames, &truth, plant);
        writeln!(
            out,
            "  {:<34} {:>12.3} {:>12.3} {:>12.3} {:>12.3}",
            name,
            s.position_m.rms() * 1e3,
            s.position_m.max() * 1e3,
            s.attitude_rad.rms().to_degrees(),
            s.attitude_rad.max().to_degrees()
        )?;
    }
    Ok(())
}
