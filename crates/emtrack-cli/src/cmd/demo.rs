//! `emtrack demo` (and plain `emtrack`): the paper's hardware simulated end to end —
//! raw receiver samples along the built-in trajectory, demodulated and tracked with the
//! isotropic and the anisotropic model.

use std::io::Write;
use std::time::Instant;

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{GainMatrix, signal_matrix};
use emtrack_dsp::{Detector, Framing};
use emtrack_sim::demo::{
    DemoReceiver, LOOP_LATENCY, LOOP_PPM, LOOP_REFERENCE, PHASE_DEG, TRANSIENT_TAU, loop_errors,
    render_plant,
};
use emtrack_sim::{Noise, demo_trajectory};

use crate::capture::{DEFAULT_FULL_SCALE, amplitude};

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

impl Args {
    /// The demo's receiver for these arguments.
    fn receiver(&self) -> DemoReceiver {
        DemoReceiver {
            noise: self.noise,
            hum: self.hum,
            seed: self.seed,
            full_scale: DEFAULT_FULL_SCALE,
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let start = Instant::now();
    let framing = Framing::default();
    let gains = GainMatrix::paper_simulation();
    let isotropic = GainMatrix::paper_simulation_isotropic();
    let truth = demo_trajectory(args.poses);
    let rx = args.receiver();
    let samples = rx.capture(framing, &gains, &truth)?;
    let iso = rx.track(&samples, framing, Detector::default(), &isotropic, &truth)?;
    let aniso = rx.track(&samples, framing, Detector::default(), &gains, &truth)?;
    let plain = rx.track(&samples, framing, Detector::PlainLockIn, &gains, &truth)?;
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

#[derive(clap::Parser)]
struct LoopOptions {
    #[command(flatten)]
    source: crate::cmd::track::CaptureArgs,
    #[command(flatten)]
    tracking: crate::cli_args::TrackingArgs,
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

/// `demo --closed-loop`.
fn closed_loop(args: &Args, out: &mut impl Write) -> anyhow::Result<()> {
    use crate::cmd::track::Emit;
    let framing = Framing::default();
    let (ideal, real) = args.receiver().closed_loop_plants(framing)?;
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
        render_plant(&real, &still, args.seed + 1),
        &auto,
        None,
        Emit::Matrices,
    )?;
    let z: Vec<_> = cal.iter().filter_map(|f| f.z).collect();
    let fit = emtrack_dsp::estimate_phases(&z)
        .ok_or_else(|| anyhow::anyhow!("closed loop: the phase fit failed"))?;
    let (ideal_frames, _) = track_plant(
        render_plant(&ideal, &signals, args.seed),
        &fixed,
        None,
        Emit::Poses,
    )?;
    let real_bytes = render_plant(&real, &signals, args.seed);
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
        let s = loop_errors(
            frames.iter().map(|f| (f.t_s, f.pose)),
            &truth,
            plant,
            framing.sample_rate_hz,
        );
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
