//! Capture settings from Python arguments (the framing and capture flags of `track`,
//! docs/reference.md §4.7), the capture chain of `emtrack-stream` over samples held in
//! memory, and the queue that cuts pushed samples into whole frames for the streaming
//! trackers.

use emtrack_dsp::{Detector, PhaseCorrection};
use emtrack_stream::source::capture::{Capture, CaptureConfig, FdmConfig, FramingConfig};
use emtrack_stream::{CapturePoses, StreamError, TrackingStage};
use numpy::PyReadonlyArrayDyn;
use numpy::PyUntypedArrayMethods;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::files::Calibration;
use super::{failure, usage};

/// Framing and capture options (docs/reference.md §4.7), as `track`'s flags.
#[derive(Debug, Clone)]
pub(crate) struct CaptureOptions {
    pub config: CaptureConfig,
    pub receiver_channels: [usize; 3],
    pub phase: PhaseCorrection,
    pub sample_rate_hz: f64,
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn capture_options(
    sample_rate: f64,
    carrier_hz: f64,
    slot_samples: usize,
    settle_samples: usize,
    frame_offset: u64,
    full_scale: f64,
    idle_slot: bool,
    sync: &str,
    receiver_channels: [usize; 3],
    reference_channel: Option<usize>,
    reference_amplitude: f64,
    detector: &str,
    phase: Option<&Bound<'_, PyAny>>,
    fdm: Option<FdmConfig>,
) -> PyResult<CaptureOptions> {
    if !(sample_rate.is_finite() && sample_rate > 0.0) {
        return Err(usage(format!(
            "sample_rate {sample_rate}: must be a finite positive number"
        )));
    }
    let sync_auto = match sync {
        "none" => false,
        "auto" => true,
        _ => {
            return Err(usage(format!(
                "sync {sync:?}: expected \"none\" or \"auto\""
            )));
        }
    };
    let detector = match detector {
        "least-squares" => Detector::default(),
        "plain-lock-in" => Detector::PlainLockIn,
        _ => {
            return Err(usage(format!(
                "detector {detector:?}: expected \"least-squares\" or \"plain-lock-in\""
            )));
        }
    };
    let phase = match phase {
        None => PhaseCorrection::default(),
        Some(p) => match p.cast::<Calibration>() {
            Ok(c) => match c.get().file.phases_deg("calibration").map_err(failure)? {
                Some([r, t]) => PhaseCorrection {
                    receiver_rad: r.map(f64::to_radians),
                    transmitter_rad: t.map(f64::to_radians),
                },
                None => PhaseCorrection::default(),
            },
            Err(_) => {
                let (r, t): ([f64; 3], [f64; 3]) = p.extract().map_err(|_| {
                    usage("phase: a Calibration (from calibrate phase) or (receiver_phase_deg, transmitter_phase_deg), three numbers each")
                })?;
                PhaseCorrection {
                    receiver_rad: r.map(f64::to_radians),
                    transmitter_rad: t.map(f64::to_radians),
                }
            }
        },
    };
    let config = CaptureConfig {
        framing: FramingConfig {
            preset: None,
            sample_rate_hz: Some(sample_rate),
            carrier_hz,
            slot_samples,
            settle_samples,
            frame_offset_samples: frame_offset,
            full_scale,
        },
        detector,
        idle_slot,
        sync_auto,
        reference_channel,
        reference_amplitude,
        raw_f32: false,
        fdm,
        ..CaptureConfig::default()
    };
    config.check().map_err(usage)?;
    if let Some(f) = &fdm {
        // The carriers and window against the sample rate, before any sample is read
        // (the message `track` gives, after the capture's name).
        f.framing(sample_rate, frame_offset).map_err(py_err)?;
    }
    Ok(CaptureOptions {
        config,
        receiver_channels,
        phase,
        sample_rate_hz: sample_rate,
    })
}

/// The frequency-division settings of `multiplex` (`"tdm"` or `"fdm"`),
/// `carriers_hz`, `window_samples` and `hop_samples` (`None`: not given; defaults and
/// messages as `track`'s `--multiplex fdm`, `--carriers-hz`, `--window-samples` and
/// `--hop-samples`, docs/reference.md §4.9); `None` for time division.
pub(crate) fn fdm_of(
    multiplex: &str,
    carriers_hz: Option<&[f64]>,
    window_samples: Option<usize>,
    hop_samples: Option<usize>,
    slot_samples: usize,
) -> PyResult<Option<FdmConfig>> {
    let fdm = match multiplex {
        "tdm" => false,
        "fdm" => true,
        _ => {
            return Err(usage(format!(
                "multiplex {multiplex:?}: expected \"tdm\" or \"fdm\""
            )));
        }
    };
    FdmConfig::from_options(fdm, carriers_hz, window_samples, hop_samples, slot_samples)
        .map_err(py_err)
}

/// Samples (n, channels) as the little-endian f32 bytes of a raw capture, and the
/// channel count.
pub(crate) fn capture_bytes(samples: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<(Vec<u8>, usize)> {
    let shape = samples.shape();
    if shape.len() != 2 || shape[1] == 0 {
        return Err(usage(format!(
            "samples: expected an array of shape (n_samples, channels), got {shape:?}"
        )));
    }
    let data = samples
        .as_slice()
        .map_err(|_| usage("samples: the array must be C-contiguous"))?;
    let bytes: Vec<u8> = data
        .iter()
        .flat_map(|&v| (v as f32).to_le_bytes())
        .collect();
    Ok((bytes, shape[1]))
}

/// The capture chain over `bytes` (raw f32, `channels` interleaved), `name` naming
/// the capture in messages.
pub(crate) fn pipeline(
    name: &str,
    bytes: Vec<u8>,
    channels: usize,
    o: &CaptureOptions,
    stage: TrackingStage,
    solve: bool,
) -> Result<CapturePoses, StreamError> {
    let capture = Capture::from_raw_bytes(name, bytes, channels, o.sample_rate_hz);
    CapturePoses::new(capture, &o.config, stage, solve, false)
}

/// [`pipeline`] over the whole blocks a [`SampleQueue`] cut, block `first` of the
/// stream being the first (frequency division's carrier phases count from the
/// stream's start).
pub(crate) fn queued_pipeline(
    bytes: Vec<u8>,
    channels: usize,
    o: &CaptureOptions,
    first: u64,
    stage: TrackingStage,
) -> Result<CapturePoses, StreamError> {
    let origin = o.block_start(first);
    Ok(
        pipeline("samples", bytes, channels, &o.without_offset(), stage, true)?
            .starting_at_sample(origin),
    )
}

/// A stream error as a Python exception: usage errors are ValueError.
pub(crate) fn py_err(e: StreamError) -> PyErr {
    match e {
        StreamError::Usage(m) => usage(m),
        e => failure(e),
    }
}

/// The capture options of a streaming tracker's `capture` dict (fixed framing), as
/// `emtrack.Tracker` passes them.
pub(crate) fn options_of_dict(c: &Bound<'_, PyDict>) -> PyResult<CaptureOptions> {
    let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        c.get_item(k)?
            .ok_or_else(|| usage(format!("capture: missing {k:?}")))
    };
    capture_options(
        get("sample_rate")?.extract()?,
        get("carrier_hz")?.extract()?,
        get("slot_samples")?.extract()?,
        get("settle_samples")?.extract()?,
        get("frame_offset")?.extract()?,
        get("full_scale")?.extract()?,
        get("idle_slot")?.extract()?,
        "none",
        get("receiver_channels")?.extract()?,
        get("reference_channel")?.extract()?,
        get("reference_amplitude")?.extract()?,
        &get("detector")?.extract::<String>()?,
        c.get_item("phase")?.filter(|p| !p.is_none()).as_ref(),
        fdm_of_dict(c)?,
    )
}

/// The frequency-division settings of a streaming tracker's `capture` dict (keys
/// `multiplex`, `carriers_hz`, `window_samples`, `hop_samples`; time division without
/// them).
fn fdm_of_dict(c: &Bound<'_, PyDict>) -> PyResult<Option<FdmConfig>> {
    let opt = |k: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
        Ok(c.get_item(k)?.filter(|v| !v.is_none()))
    };
    let multiplex: String = match opt("multiplex")? {
        Some(m) => m.extract()?,
        None => "tdm".into(),
    };
    let carriers: Option<Vec<f64>> = opt("carriers_hz")?.map(|v| v.extract()).transpose()?;
    let window: Option<usize> = opt("window_samples")?.map(|v| v.extract()).transpose()?;
    let hop: Option<usize> = opt("hop_samples")?.map(|v| v.extract()).transpose()?;
    let slot: usize = c
        .get_item("slot_samples")?
        .ok_or_else(|| usage("capture: missing \"slot_samples\""))?
        .extract()?;
    fdm_of(&multiplex, carriers.as_deref(), window, hop, slot)
}

/// Whole blocks cut by [`SampleQueue::push`]: the raw f32 bytes, the channel count,
/// the first block's number in the stream and the number of blocks.
pub(crate) type Pushed = (Vec<u8>, usize, u64, usize);

/// Pushed samples cut into whole frames: the frame offset skipped once, the partial
/// frame kept for the next push, frames numbered across pushes.
#[derive(Debug, Clone)]
pub(crate) struct SampleQueue {
    /// Samples not yet in a whole frame, interleaved.
    pending: Vec<f64>,
    /// Channels of the stream (0 before the first push).
    channels: usize,
    /// Samples of the frame offset still to skip.
    skip: u64,
    /// Frames delivered so far.
    pub frames: u64,
}

impl SampleQueue {
    /// An empty queue for a capture with these options.
    pub fn new(o: &CaptureOptions) -> Self {
        Self {
            pending: Vec::new(),
            channels: 0,
            skip: o.config.framing.frame_offset_samples,
            frames: 0,
        }
    }

    /// Forgets the stream.
    pub fn reset(&mut self, o: &CaptureOptions) {
        *self = Self::new(o);
    }

    /// Appends `samples` (n, channels): the whole frames (frequency division: windows)
    /// now complete as the raw f32 bytes of a capture, with its channel count, the
    /// first frame's number and the number of frames (`None` when no frame is
    /// complete). A channel count other than the stream's is
    /// a ValueError.
    pub fn push(
        &mut self,
        o: &CaptureOptions,
        samples: &PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<Option<Pushed>> {
        let shape = samples.shape();
        if shape.len() != 2 || shape[1] == 0 {
            return Err(usage(format!(
                "samples: expected an array of shape (n_samples, channels), got {shape:?}"
            )));
        }
        if self.channels != 0 && shape[1] != self.channels {
            return Err(usage(format!(
                "samples: {} channels, the stream has {}",
                shape[1], self.channels
            )));
        }
        self.channels = shape[1];
        let ch = self.channels;
        let data = samples
            .as_slice()
            .map_err(|_| usage("samples: the array must be C-contiguous"))?;
        let skip = (self.skip as usize).min(data.len() / ch);
        self.skip -= skip as u64;
        self.pending.extend_from_slice(&data[skip * ch..]);
        // Blocks (frames, FDM windows) of `len` samples every `hop` samples: those
        // wholly received go out, the samples of the next ones stay.
        let (len, hop) = (o.block_samples(), o.hop_samples());
        let have = self.pending.len() / ch;
        if have < len {
            return Ok(None);
        }
        let whole = (have - len) / hop + 1;
        let used = (whole - 1) * hop + len;
        let bytes: Vec<u8> = self.pending[..used * ch]
            .iter()
            .flat_map(|v| (*v as f32).to_le_bytes())
            .collect();
        let next = whole * hop;
        if next <= have {
            self.pending.drain(..next * ch);
        } else {
            // Hops longer than a window: the gap before the next window is skipped.
            self.pending.clear();
            self.skip += (next - have) as u64;
        }
        let first = self.frames;
        self.frames += whole as u64;
        Ok(Some((bytes, ch, first, whole)))
    }
}

/// Refuses samples of `channels` channels that the stage's sensors or the reference
/// channel do not fit, before a push consumes them (the capture chain's own check and
/// message, on an empty capture).
pub(crate) fn check_channels(
    o: &CaptureOptions,
    stage: &TrackingStage,
    samples: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<()> {
    let shape = samples.shape();
    if shape.len() == 2 && shape[1] > 0 {
        pipeline("samples", Vec::new(), shape[1], o, stage.clone(), false).map_err(py_err)?;
    }
    Ok(())
}

impl CaptureOptions {
    /// Samples of one block: a frame (three or four slots), or a frequency-division
    /// window.
    pub fn block_samples(&self) -> usize {
        match &self.config.fdm {
            Some(f) => f.window_samples,
            None => {
                let slots = if self.config.idle_slot { 4 } else { 3 };
                slots * self.config.framing.slot_samples
            }
        }
    }

    /// Samples from one block's start to the next's (a frame; the hop with frequency
    /// division).
    pub fn hop_samples(&self) -> usize {
        match &self.config.fdm {
            Some(f) => f.hop_samples,
            None => self.block_samples(),
        }
    }

    /// The same options for frames cut by a [`SampleQueue`] (no offset left to skip).
    pub fn without_offset(&self) -> Self {
        let mut o = self.clone();
        o.config.framing.frame_offset_samples = 0;
        o
    }

    /// Stream sample index of block `k`'s first sample.
    pub fn block_start(&self, k: u64) -> u64 {
        self.config.framing.frame_offset_samples + k * self.hop_samples() as u64
    }

    /// Time of frame `k` of the stream, seconds, as `track` stamps it: the centre of
    /// its measurement window (from the first used sample of slot x, after the settle
    /// samples, to the last sample of slot z; a frequency-division window's centre,
    /// `(W − 1)/2` after its start; docs/reference.md §4.7), computed as the capture
    /// source does so that the values are the same bits.
    pub fn frame_time_s(&self, k: u64) -> f64 {
        let framing = &self.config.framing;
        let at = self.block_start(k);
        let centre = match &self.config.fdm {
            Some(f) => (f.window_samples as f64 - 1.0) / 2.0,
            None => {
                let (n, m) = (framing.slot_samples as f64, framing.settle_samples as f64);
                (m + 3.0 * n - 1.0) / 2.0
            }
        };
        (at as f64 + centre) / self.sample_rate_hz
    }
}
