//! The capture chain on arrays: raw receiver samples → signal matrices
//! ([`demodulate`], `emtrack track --emit matrices`), and the streaming tracker
//! ([`StreamTracker`], `emtrack.Tracker`): push matrices or samples, get poses.

use emtrack_core::{HemisphereMode, Method, Solved, Uncertainty};
use emtrack_io::PoseRecord;
use emtrack_stream::{StreamError, TrackingStage};
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::config::TrackingOptions;
use super::files::CoilModel;
use super::framing::{
    CaptureOptions, SampleQueue, capture_bytes, capture_options, check_channels, fdm_of,
    options_of_dict, pipeline, py_err, queued_pipeline,
};
use super::solve::{columns_dict, solve_to_dict, threads_of};
use super::{array, set, usage};
use crate::columns::SolveColumns;

/// A stage for the demodulator alone (its gains only fix the sign convention).
pub(crate) fn demod_stage(o: &CaptureOptions, gains: emtrack_core::GainMatrix) -> TrackingStage {
    let tracker = emtrack_core::Tracker::new(gains, HemisphereMode::default());
    TrackingStage::single(
        emtrack_stream::SensorSpec::new(tracker)
            .on_channels(o.receiver_channels)
            .with_phase(o.phase),
    )
}

/// Demodulates raw receiver samples into signal matrices, frame by frame (with
/// `multiplex = "fdm"`, window by window: every coil on its own carrier).
#[pyfunction]
#[pyo3(signature = (samples, sample_rate, carrier_hz, slot_samples, settle_samples, frame_offset, full_scale, idle_slot, sync, receiver_channels, reference_channel, reference_amplitude, detector, phase, gains, multiplex="tdm", carriers_hz=None, window_samples=None, hop_samples=None))]
#[allow(clippy::too_many_arguments)]
pub fn demodulate<'py>(
    py: Python<'py>,
    samples: PyReadonlyArrayDyn<'py, f64>,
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
    phase: Option<Bound<'py, PyAny>>,
    gains: &Bound<'py, PyAny>,
    multiplex: &str,
    carriers_hz: Option<Vec<f64>>,
    window_samples: Option<usize>,
    hop_samples: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let fdm = fdm_of(
        multiplex,
        carriers_hz.as_deref(),
        window_samples,
        hop_samples,
        slot_samples,
    )?;
    let o = capture_options(
        sample_rate,
        carrier_hz,
        slot_samples,
        settle_samples,
        frame_offset,
        full_scale,
        idle_slot,
        sync,
        receiver_channels,
        reference_channel,
        reference_amplitude,
        detector,
        phase.as_ref(),
        fdm,
    )?;
    let gains = super::config::gains_of(gains)?;
    let (bytes, channels) = capture_bytes(&samples)?;
    let stage = demod_stage(&o, gains);
    let records = py
        .detach(|| {
            let mut poses = pipeline("samples", bytes, channels, &o, stage, false)?;
            let mut out = Vec::new();
            while let Some(frame) = poses.next_frame()? {
                out.push(frame.into_first().matrices);
            }
            Ok::<_, StreamError>(out)
        })
        .map_err(py_err)?;
    let n = records.len();
    let nan9 = [[f64::NAN; 3]; 3];
    let flat = |m: Option<[[f64; 3]; 3]>| m.unwrap_or(nan9).concat();
    let d = PyDict::new(py);
    set(
        &d,
        "frame",
        numpy::PyArray::from_vec(py, records.iter().map(|r| r.frame).collect()),
    )?;
    set(
        &d,
        "t_s",
        array(py, records.iter().map(|r| r.t_s).collect(), &[n])?,
    )?;
    set(
        &d,
        "s",
        array(
            py,
            records.iter().flat_map(|r| flat(r.s)).collect(),
            &[n, 3, 3],
        )?,
    )?;
    set(
        &d,
        "s_quadrature",
        array(
            py,
            records.iter().flat_map(|r| flat(r.s_quadrature)).collect(),
            &[n, 3, 3],
        )?,
    )?;
    set(
        &d,
        "clipped",
        numpy::PyArray::from_vec(py, records.iter().map(|r| r.clipped).collect()),
    )?;
    set(
        &d,
        "phase_deg",
        array(
            py,
            records
                .iter()
                .map(|r| r.phase_deg.unwrap_or(f64::NAN))
                .collect(),
            &[n],
        )?,
    )?;
    set(
        &d,
        "carrier_phase_deg",
        array(
            py,
            records
                .iter()
                .flat_map(|r| r.carrier_phase_deg.unwrap_or([f64::NAN; 3]))
                .collect(),
            &[n, 3],
        )?,
    )?;
    set(&d, "lock", PyList::new(py, records.iter().map(|r| r.lock))?)?;
    set(
        &d,
        "error_mask",
        super::bool_array(py, records.iter().map(|r| r.s.is_none()).collect()),
    )?;
    set(
        &d,
        "error",
        PyList::new(py, records.iter().map(|r| r.error.clone()))?,
    )?;
    Ok(d)
}

/// The solution of a capture's pose record (the record `track` writes).
pub(crate) fn solved_of(
    pose: Option<emtrack_core::Pose>,
    record: &PoseRecord,
) -> Result<Solved, String> {
    match (pose, &record.pose, &record.error) {
        (Some(pose), Some(f), None) => Ok(Solved {
            pose,
            residual: f.residual,
            uncertainty: f
                .position_std_m
                .zip(f.attitude_std_rad)
                .map(|(p, a)| Uncertainty {
                    position_std_m: p,
                    attitude_std_rad: a,
                }),
            distortion: f.distortion,
            distorted: f.distorted.unwrap_or(false),
        }),
        (_, _, Some(e)) => Err(e.clone()),
        _ => Err("no pose".into()),
    }
}

/// A live tracker: matrices or raw samples pushed in, poses out, the stream's state
/// (the `auto` hemisphere, a workspace's warm start, the frame count) kept between
/// pushes. Python: `emtrack.Tracker`.
#[pyclass(module = "emtrack", name = "_Tracker")]
pub struct StreamTracker {
    stage: TrackingStage,
    hemisphere: HemisphereMode,
    capture: Option<(CaptureOptions, SampleQueue)>,
}

#[pymethods]
impl StreamTracker {
    #[new]
    #[pyo3(signature = (gains, method, hemisphere, model, noise_sigma, distortion_threshold, output_frame, correction, capture))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        gains: &Bound<'_, PyAny>,
        method: &str,
        hemisphere: &str,
        model: Option<PyRef<'_, CoilModel>>,
        noise_sigma: &str,
        distortion_threshold: f64,
        output_frame: &str,
        correction: bool,
        capture: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let (mut stage, mode) = TrackingOptions {
            gains,
            method,
            hemisphere,
            model: model.as_deref(),
            noise_sigma,
            distortion_threshold,
            output_frame,
            correction,
        }
        .stage()?;
        let capture = capture.map(options_of_dict).transpose()?;
        if let Some(o) = &capture {
            let spec = stage
                .spec(0)
                .clone()
                .on_channels(o.receiver_channels)
                .with_phase(o.phase);
            stage = TrackingStage::single(spec);
        }
        Ok(Self {
            stage,
            hemisphere: mode,
            capture: capture.map(|o| {
                let q = SampleQueue::new(&o);
                (o, q)
            }),
        })
    }

    /// Solves the next matrices of the stream, (N, 3, 3) float64.
    fn push_matrices<'py>(
        &mut self,
        py: Python<'py>,
        s: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (_, data) = super::records(&s, &[3, 3], "s")?;
        let (stage, mode) = (&mut self.stage, &self.hemisphere);
        let threads = threads_of(Some(1))?;
        solve_to_dict(py, stage, mode, data, threads)
    }

    /// Tracks the next raw samples (n, channels): the poses of the frames completed,
    /// with `frame` and `t_s`; the rest is kept for the next push.
    fn push_samples<'py>(
        &mut self,
        py: Python<'py>,
        samples: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let Some((o, queue)) = self.capture.as_mut() else {
            return Err(usage(
                "push_samples: this Tracker has no capture settings (pass sample_rate= and the framing to Tracker)",
            ));
        };
        let with_std = self.stage.spec(0).tracker.method() == Method::Refined;
        let mut frames = Vec::new();
        let mut columns = SolveColumns::new(0, with_std);
        check_channels(o, &self.stage, &samples)?;
        if let Some((bytes, ch, first, whole)) = queue.push(o, &samples)? {
            columns = SolveColumns::new(whole, with_std);
            let stage = self.stage.clone();
            let mut view = columns.view();
            let o = &*o;
            let result = py.detach(|| {
                let mut poses = queued_pipeline(bytes, ch, o, first, stage)?;
                let mut i = 0;
                while let Some(frame) = poses.next_frame()? {
                    let k = first + frame.frame;
                    let part = frame.into_first();
                    match solved_of(part.pose, &part.record) {
                        Ok(s) => view.set_solved(i, &s),
                        Err(e) => view.set_error(i, e),
                    }
                    frames.push((k, o.frame_time_s(k)));
                    i += 1;
                }
                Ok::<_, StreamError>((view.errors, poses.stage_mut().clone()))
            });
            let (errors, stage) = result.map_err(py_err)?;
            self.stage = stage;
            columns.errors = errors;
        }
        let n = frames.len();
        let d = columns_dict(py, columns)?;
        set(
            &d,
            "frame",
            numpy::PyArray::from_vec(py, frames.iter().map(|f| f.0).collect()),
        )?;
        set(
            &d,
            "t_s",
            array(py, frames.iter().map(|f| f.1).collect(), &[n])?,
        )?;
        Ok(d)
    }

    /// Forgets the stream (the next record starts from the configured hemisphere).
    fn reset(&mut self) {
        let mut spec = self.stage.spec(0).clone();
        spec.tracker.reset();
        self.stage = TrackingStage::single(spec);
        if let Some((o, q)) = self.capture.as_mut() {
            q.reset(o);
        }
    }

    /// Frames tracked so far (push_samples).
    #[getter]
    fn frames(&self) -> u64 {
        self.capture.as_ref().map_or(0, |(_, q)| q.frames)
    }
}
