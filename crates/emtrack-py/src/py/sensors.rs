//! Several sensors of a tracker configuration (docs/reference.md §4.12) on arrays:
//! [`SensorTracker`] (`emtrack.SensorTracker`) tracks each sensor on its channels of
//! pushed raw samples, or on its own signal matrices, and gives per sensor the records
//! of `emtrack track --tracker-config`: the pose, `status` (OK, MISSING,
//! OUT_OF_VOLUME, DISTORTED) and the tool keys (`tip_position_m`, `to_reference_*`).

use std::path::PathBuf;

use emtrack_core::{LabFrame, Pose, SensorStatus};
use emtrack_io::{GainSource, PoseRecord, TrackerConfig};
use emtrack_sim::Noise;
use emtrack_stream::tools::sample_of;
use emtrack_stream::tracker_setup::{SensorDefaults, stage_from_config};
use emtrack_stream::{StreamError, TrackingStage};
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::capture::solved_of;
use super::config::{hemisphere_of, method_of};
use super::framing::{
    CaptureOptions, SampleQueue, check_channels, options_of_dict, py_err, queued_pipeline,
};
use super::solve::columns_dict;
use super::{array, failure, set, usage};
use crate::batch::matrix_row_major;
use crate::columns::SolveColumns;

/// One sensor's records of a push, column by column.
struct SensorColumns {
    columns: SolveColumns,
    status: Vec<Option<&'static str>>,
    tip_position_m: Vec<f64>,
    to_reference_position_m: Vec<f64>,
    to_reference_quat_wxyz: Vec<f64>,
    tip_to_reference_position_m: Vec<f64>,
    clipped: Vec<u32>,
    quadrature: Vec<f64>,
}

impl SensorColumns {
    fn new(n: usize, with_std: bool) -> Self {
        let nan = |k: usize| vec![f64::NAN; k * n];
        Self {
            columns: SolveColumns::new(n, with_std),
            status: vec![None; n],
            tip_position_m: nan(3),
            to_reference_position_m: nan(3),
            to_reference_quat_wxyz: nan(4),
            tip_to_reference_position_m: nan(3),
            clipped: vec![0; n],
            quadrature: nan(1),
        }
    }

    /// Frame `i`: the record the command line writes and the pose it streams.
    fn set(&mut self, i: usize, pose: Option<Pose>, record: &PoseRecord) {
        let mut view = self.columns.view();
        match solved_of(pose, record) {
            Ok(s) => view.set_solved(i, &s),
            Err(e) => view.set_error(i, e),
        }
        let errors = view.errors;
        self.columns.errors.extend(errors);
        self.status[i] = record.status;
        let put = |v: &mut Vec<f64>, x: Option<&[f64]>| {
            if let Some(x) = x {
                v[x.len() * i..x.len() * (i + 1)].copy_from_slice(x);
            }
        };
        let t = &record.tool;
        put(
            &mut self.tip_position_m,
            t.tip_position_m.as_ref().map(|v| &v[..]),
        );
        put(
            &mut self.to_reference_position_m,
            t.to_reference_position_m.as_ref().map(|v| &v[..]),
        );
        put(
            &mut self.to_reference_quat_wxyz,
            t.to_reference_quat_wxyz.as_ref().map(|v| &v[..]),
        );
        put(
            &mut self.tip_to_reference_position_m,
            t.tip_to_reference_position_m.as_ref().map(|v| &v[..]),
        );
        self.clipped[i] = record.clipped.unwrap_or(0);
        self.quadrature[i] = record.quadrature.unwrap_or(f64::NAN);
    }

    fn into_dict<'py>(self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyDict>> {
        let n = self.status.len();
        let d = columns_dict(py, self.columns)?;
        set(&d, "sensor", name)?;
        set(&d, "status", PyList::new(py, self.status)?)?;
        set(
            &d,
            "tip_position_m",
            array(py, self.tip_position_m, &[n, 3])?,
        )?;
        set(
            &d,
            "to_reference_position_m",
            array(py, self.to_reference_position_m, &[n, 3])?,
        )?;
        set(
            &d,
            "to_reference_quat_wxyz",
            array(py, self.to_reference_quat_wxyz, &[n, 4])?,
        )?;
        set(
            &d,
            "tip_to_reference_position_m",
            array(py, self.tip_to_reference_position_m, &[n, 3])?,
        )?;
        set(&d, "clipped", numpy::PyArray::from_vec(py, self.clipped))?;
        set(&d, "quadrature", array(py, self.quadrature, &[n])?)?;
        Ok(d)
    }
}

/// The lab frame of `output_frame="lab"`: the configuration's `lab_from_tracker` or
/// the registration's; both or neither is a ValueError (as `track --tracker-config`).
fn lab_frame(
    config: &TrackerConfig,
    path: &std::path::Path,
    registration: Option<&PathBuf>,
) -> PyResult<LabFrame> {
    match (config.lab_from_tracker, registration) {
        (Some(_), Some(reg)) => Err(usage(format!(
            "output_frame=\"lab\": {} has a [lab_from_tracker] and registration {} gives another; drop one",
            path.display(),
            reg.display()
        ))),
        (Some(f), None) => Ok(LabFrame::new(f)),
        (None, Some(reg)) => emtrack_io::registration::load_lab_from_tracker(reg)
            .map(LabFrame::new)
            .map_err(|e| failure(format!("registration {e}"))),
        (None, None) => Err(usage(format!(
            "output_frame=\"lab\" with a tracker configuration needs a [lab_from_tracker] in {} or registration= a file (from `emtrack calibrate register`, `emtrack.register`)",
            path.display()
        ))),
    }
}

/// The stage of a tracker configuration, as `track --tracker-config` builds it.
#[allow(clippy::too_many_arguments)]
fn config_stage(
    path: &std::path::Path,
    gains: &str,
    method: &str,
    hemisphere: &str,
    noise_sigma: &str,
    distortion_threshold: f64,
    output_frame: &str,
    registration: Option<&PathBuf>,
) -> PyResult<TrackingStage> {
    let method = method_of(method)?;
    let hemisphere = hemisphere_of(hemisphere)?;
    let noise = Noise::parse(noise_sigma).map_err(|e| usage(format!("noise_sigma: {e}")))?;
    let t = distortion_threshold;
    if !(t.is_finite() && t > 0.0) {
        return Err(usage(format!(
            "distortion_threshold {t}: must be a finite positive number"
        )));
    }
    let lab_wanted = match output_frame {
        "transmitter" => false,
        "lab" => true,
        "stage" => {
            return Err(usage(
                "tracker_config: output_frame=\"stage\" is the frame of one sensor on a motion stage; use transmitter or lab",
            ));
        }
        other => {
            return Err(usage(format!(
                "output_frame {other:?}: expected \"transmitter\" or \"lab\""
            )));
        }
    };
    if registration.is_some() && !lab_wanted {
        return Err(usage("registration applies with output_frame=\"lab\""));
    }
    if path.is_dir() {
        return Err(failure(format!(
            "tracker_config {}: is a directory, expected a file",
            path.display()
        )));
    }
    let config = TrackerConfig::load(path).map_err(|e| failure(format!("tracker_config {e}")))?;
    let lab = match lab_wanted {
        true => Some(lab_frame(&config, path, registration)?),
        false => None,
    };
    let defaults = SensorDefaults {
        gains: GainSource::parse(gains),
        hemisphere,
        method,
        noise: noise.into(),
        distortion_threshold: t,
        lab,
    };
    stage_from_config(&config, &defaults).map_err(|e| failure(format!("tracker_config {e}")))
}

/// Sensor `k`'s pose and record of one frame of matrices, before the tool keys.
fn solve_frame(stage: &mut TrackingStage, s: &[f64]) -> Vec<(Option<Pose>, PoseRecord)> {
    let mut parts: Vec<(Option<Pose>, PoseRecord, Option<SensorStatus>)> = (0..stage.len())
        .map(|k| {
            let sp = stage.solve(k, &matrix_row_major(&s[9 * k..9 * k + 9]));
            (sp.pose(), sp.record(), sp.status)
        })
        .collect();
    if let Some(tools) = stage.tools() {
        let samples: Vec<_> = parts
            .iter()
            .map(|(pose, _, status)| sample_of(pose.as_ref(), *status))
            .collect();
        for (part, f) in parts.iter_mut().zip(tools.fields(&samples)) {
            if part.1.pose.is_some() {
                part.1.tool = f;
            }
        }
    }
    parts.into_iter().map(|(p, r, _)| (p, r)).collect()
}

/// The sensors of a tracker configuration, tracked frame by frame from pushed raw
/// samples or per-sensor signal matrices. Python: `emtrack.SensorTracker`.
#[pyclass(module = "emtrack", name = "_SensorTracker")]
pub struct SensorTracker {
    stage: TrackingStage,
    /// The stage as configured (for `reset`).
    initial: TrackingStage,
    capture: Option<(CaptureOptions, SampleQueue)>,
    names: Vec<String>,
    with_std: bool,
}

#[pymethods]
impl SensorTracker {
    #[new]
    #[pyo3(signature = (tracker_config, gains, method, hemisphere, noise_sigma, distortion_threshold, output_frame, registration, capture))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        tracker_config: PathBuf,
        gains: &str,
        method: &str,
        hemisphere: &str,
        noise_sigma: &str,
        distortion_threshold: f64,
        output_frame: &str,
        registration: Option<PathBuf>,
        capture: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let stage = config_stage(
            &tracker_config,
            gains,
            method,
            hemisphere,
            noise_sigma,
            distortion_threshold,
            output_frame,
            registration.as_ref(),
        )?;
        let capture = capture.map(options_of_dict).transpose()?;
        let names = (0..stage.len())
            .map(|k| stage.name(k).map_or(String::new(), |n| n.to_string()))
            .collect();
        Ok(Self {
            with_std: method_of(method)? == emtrack_core::Method::Refined,
            initial: stage.clone(),
            stage,
            capture: capture.map(|o| {
                let q = SampleQueue::new(&o);
                (o, q)
            }),
            names,
        })
    }

    /// The sensors' names, in the configuration's order.
    #[getter]
    fn sensors(&self) -> Vec<String> {
        self.names.clone()
    }

    /// The receiver channels of every sensor, in order (x, y, z of each).
    #[getter]
    fn channels(&self) -> Vec<usize> {
        self.stage.receiver_channels()
    }

    /// Frames tracked so far by `push_samples`.
    #[getter]
    fn frames(&self) -> u64 {
        self.capture.as_ref().map_or(0, |(_, q)| q.frames)
    }

    /// Tracks the next frames of per-sensor signal matrices, (N, K, 3, 3) float64 for
    /// K sensors: one list entry per sensor.
    fn push_matrices<'py>(
        &mut self,
        py: Python<'py>,
        s: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyList>> {
        let k = self.stage.len();
        let (n, data) = super::records(&s, &[k, 3, 3], "s")?;
        let mut out: Vec<SensorColumns> = (0..k)
            .map(|_| SensorColumns::new(n, self.with_std))
            .collect();
        let stage = &mut self.stage;
        py.detach(|| {
            for i in 0..n {
                let frame = &data[9 * k * i..9 * k * (i + 1)];
                for (c, (pose, record)) in out.iter_mut().zip(solve_frame(stage, frame)) {
                    c.set(i, pose, &record);
                }
            }
        });
        self.dicts(py, out, None)
    }

    /// Tracks the next raw samples (n, channels): per sensor, the records of the frames
    /// completed, with `frame` and `t_s`; the rest waits for the next push.
    fn push_samples<'py>(
        &mut self,
        py: Python<'py>,
        samples: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyList>> {
        let Some((o, queue)) = self.capture.as_mut() else {
            return Err(usage(
                "push_samples: this SensorTracker has no capture settings (pass sample_rate= and the framing)",
            ));
        };
        let k = self.stage.len();
        check_channels(o, &self.stage, &samples)?;
        let pushed = queue.push(o, &samples)?;
        let whole = pushed.as_ref().map_or(0, |p| p.3);
        let mut out: Vec<SensorColumns> = (0..k)
            .map(|_| SensorColumns::new(whole, self.with_std))
            .collect();
        let (mut frames, mut times) = (Vec::with_capacity(whole), Vec::with_capacity(whole));
        if let Some((bytes, ch, first, _)) = pushed {
            let stage = self.stage.clone();
            let o = &*o;
            let result = py.detach(|| {
                let mut poses = queued_pipeline(bytes, ch, o, first, stage)?;
                let mut i = 0;
                while let Some(frame) = poses.next_frame()? {
                    let n = first + frame.frame;
                    for (c, part) in out.iter_mut().zip(&frame.sensors) {
                        c.set(i, part.pose, &part.record);
                    }
                    frames.push(n);
                    times.push(o.frame_time_s(n));
                    i += 1;
                }
                Ok::<_, StreamError>(poses.stage_mut().clone())
            });
            self.stage = result.map_err(py_err)?;
        }
        self.dicts(py, out, Some((frames, times)))
    }

    /// Forgets the stream: the sensors' trackers start again as configured.
    fn reset(&mut self) {
        self.stage = self.initial.clone();
        if let Some((o, q)) = self.capture.as_mut() {
            q.reset(o);
        }
    }
}

impl SensorTracker {
    fn dicts<'py>(
        &self,
        py: Python<'py>,
        out: Vec<SensorColumns>,
        frames: Option<(Vec<u64>, Vec<f64>)>,
    ) -> PyResult<Bound<'py, PyList>> {
        let list = PyList::empty(py);
        for (c, name) in out.into_iter().zip(&self.names) {
            let d = c.into_dict(py, name)?;
            match &frames {
                Some((frame, t_s)) => {
                    set(&d, "frame", numpy::PyArray::from_vec(py, frame.clone()))?;
                    set(&d, "t_s", array(py, t_s.clone(), &[t_s.len()])?)?;
                }
                None => {
                    set(&d, "frame", py.None())?;
                    set(&d, "t_s", py.None())?;
                }
            }
            list.append(d)?;
        }
        Ok(list)
    }
}
