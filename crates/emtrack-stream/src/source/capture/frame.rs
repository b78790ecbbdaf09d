//! What a capture frame gives: per sensor, its pose record (and pose), its
//! signal-matrix record and its complex amplitudes.

use std::sync::Arc;

use emtrack_core::nalgebra::{Complex, Matrix3};
use emtrack_core::{Pose, SensorStatus};
use emtrack_dsp::{Corrected, IqFrame, PhaseCorrection, normalized};
use emtrack_io::PoseRecord;

/// One frame of a capture: one [`SensorFrame`] per sensor of the stage, in its order.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Frame number (from 0; per slot the slot's, with frequency division the
    /// window's).
    pub frame: u64,
    /// The centre of the frame's measurement window, seconds (docs/reference.md §4.7).
    pub t_s: f64,
    /// Per sensor.
    pub sensors: Vec<SensorFrame>,
    /// The frame's named transforms for OpenIGTLink (empty for the single unnamed
    /// sensor): the tools' ([`crate::tools::ToolSet`]), or each named sensor's
    /// `<Name>ToTracker` without a tool set.
    pub transforms: Vec<crate::FrameTransform>,
    /// Every input channel's level over the frame's samples, in channel order.
    pub levels: Vec<ChannelLevel>,
    /// From the centre of the measurement window to the last sample the frame needed,
    /// seconds: how long before a live frame is complete its `t_s` lies (OpenIGTLink
    /// header timestamps are set back by it, so that they are window centres too).
    pub stamp_lag_s: f64,
}

/// One input channel's level over a frame: what a person building a tracker looks at
/// first (is there a signal, does it clip).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ChannelLevel {
    /// Largest `|x|` of the frame's samples, as a fraction of the full scale.
    pub peak_fs: f64,
    /// RMS of the frame's samples, as a fraction of the full scale.
    pub rms_fs: f64,
    /// Samples at or beyond the clip level (the full scale).
    pub clipped: u32,
}

/// Every channel's level over `block` (`channels` interleaved values per sample):
/// peak and RMS relative to `full_scale`, and the samples with `|x| ≥ clip_level`.
pub fn channel_levels(
    block: &[f32],
    channels: usize,
    full_scale: f64,
    clip_level: f64,
) -> Vec<ChannelLevel> {
    let mut peak = vec![0.0f64; channels];
    let mut sum2 = vec![0.0f64; channels];
    let mut clipped = vec![0u32; channels];
    let mut n = 0usize;
    for sample in block.chunks_exact(channels.max(1)) {
        n += 1;
        for (c, &x) in sample.iter().enumerate() {
            let a = f64::from(x).abs();
            peak[c] = peak[c].max(a);
            sum2[c] += a * a;
            if a >= clip_level {
                clipped[c] = clipped[c].saturating_add(1);
            }
        }
    }
    let scale = if full_scale > 0.0 { full_scale } else { 1.0 };
    (0..channels)
        .map(|c| ChannelLevel {
            peak_fs: peak[c] / scale,
            rms_fs: (sum2[c] / n.max(1) as f64).sqrt() / scale,
            clipped: clipped[c],
        })
        .collect()
}

impl Frame {
    /// The first sensor's part (the only one of a single-sensor stage).
    pub fn into_first(self) -> SensorFrame {
        self.sensors
            .into_iter()
            .next()
            .expect("a stage has at least one sensor")
    }
}

/// One sensor's part of a frame: its record, and the pose to stream if it has one.
#[derive(Debug, Clone)]
pub struct SensorFrame {
    /// The sensor's name (`None`: the unnamed sensor).
    pub sensor: Option<Arc<str>>,
    /// The output record.
    pub record: PoseRecord,
    /// The solved pose in the sensor's output frame (`None` for an error record, and
    /// for a `MISSING` sensor).
    pub pose: Option<Pose>,
    /// The sensor's status, when the stage classifies it ([`crate::SensorSpec::rules`]):
    /// a frame without matrices (misframed, no lock) is `MISSING` for every sensor.
    pub status: Option<SensorStatus>,
    /// The centre of the frame's measurement window, seconds.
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
    /// The centre of the frame's measurement window, seconds.
    pub t_s: f64,
    /// The sensor's name, when the tracker names its sensors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor: Option<String>,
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
    /// The common carrier phase removed, degrees (frequency division: the strongest
    /// carrier's).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase_deg: Option<f64>,
    /// Frequency division: each carrier's phase removed (coil x, y, z), degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub carrier_phase_deg: Option<[f64; 3]>,
    /// Why the frame has no matrix.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The error of a frame whose demodulated matrix is not finite.
pub const NON_FINITE: &str =
    "the demodulated signal matrix is not finite: NaN or infinite samples in the frame's windows";

/// A matrix's rows as arrays.
pub(super) fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|t| m[(r, t)]))
}

/// A sensor's part of a frame that has no matrix: `message` in both records.
pub(super) fn error_part(
    sensor: Option<&Arc<str>>,
    frame: u64,
    t_s: f64,
    clipped: u32,
    lock: Option<&'static str>,
    message: &str,
    status: Option<SensorStatus>,
) -> SensorFrame {
    let mut record = PoseRecord::error(message)
        .with_clipped(clipped)
        .at_frame(frame, t_s)
        .for_sensor(sensor.map(|s| &**s));
    record.lock = lock;
    record.status = status.map(SensorStatus::name);
    SensorFrame {
        sensor: sensor.cloned(),
        record,
        pose: None,
        status,
        t_s,
        matrices: MatrixRecord {
            frame,
            t_s,
            sensor: sensor.map(|s| s.to_string()),
            s: None,
            s_quadrature: None,
            clipped,
            lock,
            reference_amplitude: None,
            phase_deg: None,
            carrier_phase_deg: None,
            error: Some(message.to_string()),
        },
        z: None,
    }
}

impl super::CapturePoses {
    /// Sensor `k`'s part of a frame from its demodulated and corrected amplitudes, with
    /// whether the framing check should pass it over (its matrix is silent, or not
    /// finite) and its residual (for the framing check). A matrix that is not finite
    /// (NaN or infinite samples in the windows) is an error part ([`NON_FINITE`]), not
    /// a matrix record of nulls without an error.
    pub(super) fn sensor_part(
        &mut self,
        k: usize,
        iq: &IqFrame,
        c: &Corrected,
        frame: u64,
        t_s: f64,
        lock: Option<&'static str>,
    ) -> (SensorFrame, bool, Option<f64>) {
        let sensor = self.stage.name(k).cloned();
        let finite = |m: &Matrix3<f64>| m.iter().all(|v| v.is_finite());
        if !(finite(&c.s) && finite(&c.s_quadrature)) {
            let status = self.stage.spec(k).rules.map(|_| SensorStatus::Missing);
            let part = error_part(
                sensor.as_ref(),
                frame,
                t_s,
                iq.clipped_samples,
                lock,
                NON_FINITE,
                status,
            );
            return (part, true, None);
        }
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
            sensor: sensor.as_deref().map(str::to_string),
            s: Some(rows(&c.s)),
            s_quadrature: Some(rows(&c.s_quadrature)),
            clipped: iq.clipped_samples,
            lock,
            reference_amplitude: c.reference_amplitude,
            phase_deg: Some(c.phase_rad.to_degrees()),
            carrier_phase_deg: None,
            error: None,
        };
        let z = normalized(iq, &PhaseCorrection::default(), self.reference_scale).ok();
        let silent = c.s.iter().all(|v| *v == 0.0);
        if !self.solve {
            let mut record = PoseRecord::error("not solved (--emit matrices)");
            record.error = None;
            let record = record.at_frame(frame, t_s).for_sensor(sensor.as_deref());
            let part = SensorFrame {
                sensor,
                record,
                pose: None,
                status: None,
                t_s,
                matrices,
                z,
            };
            return (part, silent, None);
        }
        let noise = self.amplitude_noise(k, iq, c);
        let solved = self.stage.solve_at(k, &c.s, noise, Some(t_s));
        let residual = solved.solved.as_ref().ok().map(|s| s.residual);
        let mut record = solved
            .record()
            .with_clipped(iq.clipped_samples)
            .at_frame(frame, t_s);
        record.lock = lock;
        record.quadrature = Some(quadrature);
        let part = SensorFrame {
            sensor,
            record,
            pose: solved.pose(),
            status: solved.status,
            t_s,
            matrices,
            z,
        };
        (part, silent, residual)
    }

    /// The measured noise of one element of sensor `k`'s signal matrix, for a
    /// classified sensor ([`super::noise`]): the amplitude noise of its windows, scaled
    /// as the phase and reference correction scaled its amplitudes.
    fn amplitude_noise(&self, k: usize, iq: &IqFrame, c: &Corrected) -> Option<f64> {
        let spec = self.stage.spec(k);
        spec.rules?;
        // The measured noise is the time-division frame's (nine slot windows).
        if !matches!(self.mode, super::multiplex::Mode::Frame) {
            return None;
        }
        let len = self.frame_samples() * self.capture.channels();
        let sigma = super::noise::amplitude_noise(
            &self.window.buf[..len],
            self.capture.channels(),
            spec.receiver_channels,
            &self.framing,
        )?;
        let raw = (iq.i.norm_squared() + iq.q.norm_squared()).sqrt();
        let out = (c.s.norm_squared() + c.s_quadrature.norm_squared()).sqrt();
        let scale = if raw > 0.0 && out.is_finite() {
            out / raw
        } else {
            1.0
        };
        Some(sigma * scale)
    }

    /// A frame without matrices: `message` for every sensor (`clipped`: per sensor, or
    /// empty for none).
    pub(super) fn error_frame(
        &self,
        frame: u64,
        t_s: f64,
        clipped: &[u32],
        lock: Option<&'static str>,
        message: &str,
    ) -> Frame {
        let sensors = (0..self.stage.len())
            .map(|k| {
                let n = clipped.get(k).copied().unwrap_or(0);
                let status = self.stage.spec(k).rules.map(|_| SensorStatus::Missing);
                error_part(self.stage.name(k), frame, t_s, n, lock, message, status)
            })
            .collect();
        Frame {
            frame,
            t_s,
            sensors,
            transforms: Vec::new(),
            levels: Vec::new(),
            stamp_lag_s: self.stamp_lag_s(),
        }
    }
}
