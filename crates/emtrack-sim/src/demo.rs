//! The demo: the paper's hardware simulated down to raw receiver samples along the
//! built-in trajectory, demodulated and tracked; and the closed loop of real hardware
//! (the drive through a plant with unknown phases, latency and clock offset).

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{GainMatrix, HemisphereMode, Pose, Tracker, signal_matrix};
use emtrack_dsp::{
    ConfigError, Demodulator, Detector, Excitation, ExciteError, Framing, Gaussian, Impairments,
    Plant, Synthesizer,
};

use crate::{ErrorStats, Noise};

/// Carrier phase of the demo, degrees (the tracker does not know it).
pub const PHASE_DEG: f64 = 47.0;
/// Settle transient time constant of the demo, samples.
pub const TRANSIENT_TAU: f64 = 4.0;
/// The closed loop's plant: latency, samples.
pub const LOOP_LATENCY: f64 = 333.3;
/// The closed loop's plant: clock offset, ppm.
pub const LOOP_PPM: f64 = 100.0;
/// The closed loop's reference channel amplitude at full drive, signal units.
pub const LOOP_REFERENCE: f64 = 100_000.0;

/// The demo's receiver: noise and hum levels, seed, and the converter's full scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemoReceiver {
    /// White noise per raw sample (relative levels are of the full scale).
    pub noise: Noise,
    /// 50 Hz mains hum, peak.
    pub hum: Noise,
    /// Seed of the noise generator.
    pub seed: u64,
    /// The full scale of the 16-bit converter, signal units.
    pub full_scale: f64,
}

/// Accuracy of one model along the trajectory.
#[derive(Debug, Clone, Copy, Default)]
pub struct Summary {
    /// Position errors, metres.
    pub position_m: ErrorStats,
    /// Attitude errors, radians.
    pub attitude_rad: ErrorStats,
    /// Frames without a pose.
    pub failures: usize,
    /// Frames with clipped samples.
    pub clipped_frames: usize,
}

impl DemoReceiver {
    /// The demo's capture: 16-bit samples (as f32 signal units), 3 channels, one frame
    /// per pose of `truth` with the signals of `true_gains`.
    pub fn capture(
        &self,
        framing: Framing,
        true_gains: &GainMatrix,
        truth: &[Pose],
    ) -> Result<Vec<f32>, ConfigError> {
        let fs = self.full_scale;
        let imp = Impairments {
            phase_rad: PHASE_DEG.to_radians(),
            noise_rms: self.noise.amplitude(fs),
            hum_amplitude: self.hum.amplitude(fs),
            hum_hz: 50.0,
            transient_tau_samples: TRANSIENT_TAU,
            ..Impairments::default()
        };
        let mut synth = Synthesizer::new(framing, imp)?;
        let mut rng = Gaussian::new(self.seed);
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
        Ok(out)
    }

    /// Demodulates and tracks the capture with `model_gains`; errors against `truth`.
    pub fn track(
        &self,
        samples: &[f32],
        framing: Framing,
        detector: Detector,
        model_gains: &GainMatrix,
        truth: &[Pose],
    ) -> Result<Summary, ConfigError> {
        let demod = Demodulator::new(framing, detector)?
            .with_gains(model_gains)
            .with_clip_level(self.full_scale * (1.0 - 1e-6));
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
        Ok(summary)
    }

    /// The closed loop's plants: ideal (no phases, known framing) and real (receiver
    /// phases 0/10/20°, slot phases 0/+5/−5°, [`LOOP_LATENCY`], [`LOOP_PPM`], 5 %
    /// driver-current drift), both with an idle slot, 20-sample ramps, the current on
    /// reference channel 3 and a 24-bit converter.
    pub fn closed_loop_plants(&self, framing: Framing) -> Result<(Plant, Plant), ExciteError> {
        let drive = Excitation::new(framing, true, 20, 1.0, 3, None)?;
        let fs = self.full_scale;
        let deg = |v: [f64; 3]| v.map(f64::to_radians);
        let ideal = Plant {
            hum_amplitude: self.hum.amplitude(fs),
            noise_rms: self.noise.amplitude(fs),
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
        Ok((ideal, real))
    }
}

/// Renders a plant capture of `signals` (one drive frame each) to raw little-endian
/// f32 bytes.
pub fn render_plant(plant: &Plant, signals: &[Matrix3<f64>], seed: u64) -> Vec<u8> {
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

/// The errors of poses tracked from a plant capture: each pose `(start time s, pose)`
/// (`None`: not solved) is matched with the drive frame it belongs to (from its start
/// time, the plant's latency and clock) and compared with that frame's `truth`.
pub fn loop_errors(
    frames: impl IntoIterator<Item = (f64, Option<Pose>)>,
    truth: &[Pose],
    plant: &Plant,
    sample_rate_hz: f64,
) -> Summary {
    let frame_len = plant.drive.frame_samples() as f64;
    let mut s = Summary::default();
    for (t_s, pose) in frames {
        let Some(pose) = pose else {
            s.failures += 1;
            continue;
        };
        let k =
            (plant.transmitter_position((t_s * sample_rate_hz).round() as u64) / frame_len).round();
        if let Some(t) = truth.get(k.max(0.0) as usize) {
            s.position_m.push((pose.position_m - t.position_m).norm());
            s.attitude_rad.push(pose.attitude_error_rad(t));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_anisotropic_model_beats_the_isotropic_one_on_the_demo_capture() {
        let rx = DemoReceiver {
            noise: Noise::Relative(0.0002),
            hum: Noise::Relative(0.01),
            seed: 1,
            full_scale: 250_000.0,
        };
        let framing = Framing::default();
        let gains = GainMatrix::paper_simulation();
        let truth = crate::demo_trajectory(40);
        let samples = rx.capture(framing, &gains, &truth).unwrap();
        let iso = GainMatrix::paper_simulation_isotropic();
        let a = rx
            .track(&samples, framing, Detector::default(), &gains, &truth)
            .unwrap();
        let i = rx
            .track(&samples, framing, Detector::default(), &iso, &truth)
            .unwrap();
        assert_eq!(a.failures, 0);
        assert!(i.position_m.rms() > 10.0 * a.position_m.rms());
    }
}
