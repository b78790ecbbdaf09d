//! The TDM capture of the demodulation bench (`benches/demod.rs`), shared with the
//! example `demod_count` (included by `#[path]`), so that a time and an instruction
//! count are over the same samples.

use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition, signal_matrix};
use emtrack_dsp::{Framing, Gaussian, Impairments, Synthesizer};

/// `frames` frames of `framing` with noise, hum and a carrier phase, three channels,
/// `f32` samples, the sensor moving through a circle of attitudes.
pub fn capture(framing: Framing, frames: usize) -> Vec<f32> {
    let gains = GainMatrix::paper_simulation();
    let imp = Impairments {
        phase_rad: 0.7,
        noise_rms: 20.0,
        hum_amplitude: 2500.0,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let mut rng = Gaussian::new(3);
    let mut frame = vec![0.0f64; framing.frame_samples() * 3];
    let mut out = Vec::with_capacity(frames * frame.len());
    for k in 0..frames {
        let a = k as f64 / frames as f64 * 360.0;
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 20.0 * a.to_radians().sin(), 80.0),
            EulerAngles::from_degrees(a - 180.0, 20.0, 10.0),
        );
        synth.frame(
            k as u64,
            &signal_matrix(&gains, &pose),
            3,
            &mut rng,
            &mut frame,
        );
        out.extend(frame.iter().map(|&v| v as f32));
    }
    out
}
