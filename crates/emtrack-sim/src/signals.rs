//! Simulated signal matrices: the dipole model with noise, a coil model with field
//! distorters, and the raw samples of a capture (one frame per pose).

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{CoilModel, GainMatrix, Pose, Sphere, signal_matrix};
use emtrack_dsp::{Gaussian, Synthesizer};
use rand::Rng;

use crate::Noise;

/// Noise-free or noisy signal matrices of poses.
pub fn simulate(gains: &GainMatrix, pose: &Pose, noise: Noise, rng: &mut impl Rng) -> Matrix3<f64> {
    noise.apply(&signal_matrix(gains, pose), rng)
}

/// Why a pose has no simulated signals.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SignalError {
    /// The field overflows (enormous gains).
    #[error(
        "the simulated signals are not finite: gains up to {largest_gain:e} overflow at R = {r_m} m"
    )]
    Overflow {
        /// The largest gain.
        largest_gain: f64,
        /// The distance of the pose from the transmitter, metres.
        r_m: f64,
    },
    /// The sensor sits on a coil (a characterized coil's singularity, or R = 0).
    #[error("the simulated pose lies on a coil")]
    OnCoil,
    /// A distorter sphere sits on a coil or on the sensor.
    #[error("a sphere lies on a coil or the sensor")]
    SphereOnCoil,
}

/// The noise-free signal matrix of a pose: the coil model's, plus the field scattered
/// by every sphere (each seen as the induced dipole of the transmitter's field).
pub fn model_signals(
    model: &CoilModel,
    spheres: &[Sphere],
    pose: &Pose,
) -> Result<Matrix3<f64>, SignalError> {
    let Some(mut s) = model.signals(pose) else {
        // Not finite: either the sensor sits on a coil (a characterized coil's
        // singularity, or R = 0), or the gains are so large that the field overflows.
        let largest_gain = model.gains().matrix().amax();
        let r_m = pose.position_m.norm();
        if r_m > 0.0 && model.is_ideal() || !largest_gain.is_finite() {
            return Err(SignalError::Overflow { largest_gain, r_m });
        }
        return Err(SignalError::OnCoil);
    };
    for sphere in spheres {
        s += sphere
            .scattered_signals(model, pose)
            .ok_or(SignalError::SphereOnCoil)?;
    }
    Ok(s)
}

/// Renders a capture: the samples before the first frame (`framing.frame_offset_samples`),
/// then one frame per signal matrix of `signals` (`count` of them), handed to `sink`
/// in pieces (interleaved, `channels` per sample). Returns the largest `|S|` element
/// seen. The generator is the seed's, so a capture is reproducible.
pub fn render_capture<E>(
    synth: &mut Synthesizer,
    channels: usize,
    seed: u64,
    count: usize,
    signals: &mut dyn FnMut(usize) -> Result<Matrix3<f64>, E>,
    sink: &mut dyn FnMut(&[f64]) -> Result<(), E>,
) -> Result<f64, E> {
    let framing = *synth.framing();
    let mut rng = Gaussian::new(seed);
    let offset = framing.frame_offset_samples;
    let mut buf = vec![0.0f64; 4096 * channels];
    let mut done = 0u64;
    while done < offset {
        let n = (offset - done).min(4096) as usize;
        synth.offset(done, channels, &mut rng, &mut buf[..n * channels]);
        sink(&buf[..n * channels])?;
        done += n as u64;
    }
    buf.resize(framing.frame_samples() * channels, 0.0);
    let mut peak = 0.0f64;
    for k in 0..count {
        let s = signals(k)?;
        peak = peak.max(s.amax());
        synth.frame(k as u64, &s, channels, &mut rng, &mut buf);
        sink(&buf)?;
    }
    Ok(peak)
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::nalgebra::Vector3;

    #[test]
    fn a_pose_on_the_centre_and_a_sphere_on_the_sensor_are_errors() {
        let model = CoilModel::ideal(GainMatrix::paper_simulation());
        let at = |x: f64| {
            Pose::new(
                Vector3::new(x, 0.0, 0.0),
                emtrack_core::nalgebra::Rotation3::identity(),
            )
        };
        assert!(model_signals(&model, &[], &at(0.3)).is_ok());
        assert_eq!(
            model_signals(&model, &[], &at(0.0)),
            Err(SignalError::OnCoil)
        );
        let sphere = Sphere {
            centre_m: Vector3::zeros(),
            radius_m: 0.01,
            response: 1.0,
        };
        assert_eq!(
            model_signals(&model, &[sphere], &at(0.3)),
            Err(SignalError::SphereOnCoil)
        );
    }
}
