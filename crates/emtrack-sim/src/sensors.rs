//! Several sensors in one raw capture (`simulate --capture --tracker-config`): each
//! sensor's signal matrix of its own pose with its own coil model, on its own three
//! capture channels, every frame.
//!
//! A sensor's pose at frame `k` (time `t = k · T_frame`) is a fixed pose, or the tools
//! demo's motion ([`PivotMotion`]): the stylus pivoting about its tip (`p(t) = pivot −
//! R(t)·tip_from_sensor_m`) or the static reference sensor.
//!
//! # Reference
//! docs/reference.md §3 (`simulate --tracker-config`), §4.12 (the channel map);
//! [`emtrack_core::pivot_motion`] (the motion).

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::pivot_motion::{PivotMotion, pivot_trajectory};
use emtrack_core::tool::pose_of;
use emtrack_core::{CoilModel, Pose, Sphere};
use emtrack_dsp::{ChannelMapError, Gaussian, SensorSignal, Synthesizer, check_channel_map};

use crate::signals::{SignalError, model_signals};

/// Where a simulated sensor is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SensorMotion {
    /// The same pose in every frame (transmitter frame).
    Fixed(Pose),
    /// The stylus of the tools demo, pivoting about its tip.
    Stylus(PivotMotion),
    /// The static reference sensor of the tools demo.
    Reference(PivotMotion),
}

impl SensorMotion {
    /// The pose at `t_s` seconds (transmitter frame).
    pub fn pose_at(&self, t_s: f64) -> Pose {
        match self {
            Self::Fixed(p) => *p,
            Self::Stylus(m) => pose_of(&pivot_trajectory(m, t_s).tracker_from_stylus),
            Self::Reference(m) => pose_of(&m.tracker_from_reference),
        }
    }
}

/// One simulated sensor: its hardware, its channels and its motion.
#[derive(Debug, Clone)]
pub struct SimSensor {
    /// Its name, for errors.
    pub name: String,
    /// The sensor's coils (the model its signal matrices come from).
    pub model: CoilModel,
    /// Capture channels of its receiver x, y, z.
    pub channels: [usize; 3],
    /// Where it is.
    pub motion: SensorMotion,
}

/// What a multi-sensor capture sees: the sensors and the field distorters.
#[derive(Debug, Clone, Copy)]
pub struct SensorScene<'a> {
    /// The sensors, in the configuration's order.
    pub sensors: &'a [SimSensor],
    /// Spheres scattering the transmitter's field.
    pub spheres: &'a [Sphere],
}

/// Why a multi-sensor capture could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum SensorsCaptureError {
    /// The channel map does not fit the capture.
    #[error(transparent)]
    Channels(#[from] ChannelMapError),
    /// A sensor's signal matrix could not be computed.
    #[error("sensor {sensor}, frame {frame}: {error}")]
    Signals {
        /// Sensor name.
        sensor: String,
        /// Frame.
        frame: usize,
        /// Why.
        error: SignalError,
    },
}

/// The noise-free signal matrices of frame `k` (at `t_s`): one [`SensorSignal`] per
/// sensor, with the field scattered by every sphere.
pub fn sensor_signals(
    scene: &SensorScene<'_>,
    frame: usize,
    t_s: f64,
) -> Result<Vec<SensorSignal>, SensorsCaptureError> {
    scene
        .sensors
        .iter()
        .map(|s| {
            let pose = s.motion.pose_at(t_s);
            let m: Matrix3<f64> =
                model_signals(&s.model, scene.spheres, &pose).map_err(|error| {
                    SensorsCaptureError::Signals {
                        sensor: s.name.clone(),
                        frame,
                        error,
                    }
                })?;
            Ok(SensorSignal {
                s: m,
                channels: s.channels,
            })
        })
        .collect()
}

/// Renders a capture of several sensors as [`crate::render_capture`] renders one: the
/// samples before the first frame, then `count` frames, frame `k` at
/// `t = k · frame_samples / sample_rate_hz`, handed to `sink` in pieces. Returns the
/// largest `|S|` element seen. The channel map is checked before anything is written.
pub fn render_sensors_capture<E: From<SensorsCaptureError>>(
    synth: &mut Synthesizer,
    channels: usize,
    seed: u64,
    count: usize,
    sample_rate_hz: f64,
    scene: &SensorScene<'_>,
    sink: &mut dyn FnMut(&[f64]) -> Result<(), E>,
) -> Result<f64, E> {
    check_channel_map(scene.sensors.iter().map(|s| s.channels), channels)
        .map_err(SensorsCaptureError::from)?;
    let framing = *synth.framing();
    let frame_s = framing.frame_samples() as f64 / sample_rate_hz;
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
        let signals = sensor_signals(scene, k, k as f64 * frame_s)?;
        for s in &signals {
            peak = peak.max(s.s.amax());
        }
        synth
            .frame_sensors(k as u64, &signals, channels, &mut rng, &mut buf)
            .map_err(SensorsCaptureError::from)?;
        sink(&buf)?;
    }
    Ok(peak)
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::GainMatrix;
    use emtrack_core::nalgebra::Vector3;

    #[test]
    fn the_stylus_tip_stays_on_the_pivot_and_the_reference_is_still() {
        let m = PivotMotion::demo();
        let (s, r) = (SensorMotion::Stylus(m), SensorMotion::Reference(m));
        for k in 0..50 {
            let t = k as f64 * 0.137;
            let p = s.pose_at(t);
            let tip = p.position_m + p.transmitter_from_sensor() * m.tip_from_sensor_m;
            assert!((tip - m.pivot_m).norm() < 1e-12, "{tip}");
            assert_eq!(r.pose_at(t), r.pose_at(0.0));
        }
        assert_ne!(s.pose_at(0.0), s.pose_at(1.0));
    }

    #[test]
    fn a_sensor_on_the_transmitter_is_an_error_naming_it() {
        let model = CoilModel::ideal(GainMatrix::paper_simulation());
        let at = |x: f64| {
            SensorMotion::Fixed(Pose::new(
                Vector3::new(x, 0.0, 0.0),
                emtrack_core::nalgebra::Rotation3::identity(),
            ))
        };
        let sensors = [
            SimSensor {
                name: "A".into(),
                model,
                channels: [0, 1, 2],
                motion: at(0.3),
            },
            SimSensor {
                name: "B".into(),
                model,
                channels: [3, 4, 5],
                motion: at(0.0),
            },
        ];
        let e = sensor_signals(
            &SensorScene {
                sensors: &sensors,
                spheres: &[],
            },
            7,
            0.0,
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("sensor B, frame 7"), "{e}");
    }
}
