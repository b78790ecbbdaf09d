//! Tracking options from Python arguments, as `TrackingArgs` builds them from the
//! command line (`--gains`, `--method`, `--hemisphere`, `--model characterized --coils`,
//! `--noise-sigma`, `--distortion-threshold`, `--output-frame`, `--no-correction`).

use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_core::{GainMatrix, HemisphereMode, LabFrame, Method, Tracker};
use emtrack_io::{GainSource, parse_hemisphere};
use emtrack_sim::Noise;
use emtrack_stream::{FrameOut, SensorSpec, TrackingStage};
use numpy::PyReadonlyArrayDyn;
use numpy::PyUntypedArrayMethods;
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use super::files::{Calibration, CoilModel};
use super::{failure, usage};

/// The gains of `gains=`: a named set or a calibration file path (str), a
/// [`Calibration`], a [`CoilModel`] (its gain matrix) or a (3, 3) array.
pub(crate) fn gains_of(obj: &Bound<'_, PyAny>) -> PyResult<GainMatrix> {
    if let Ok(c) = obj.cast::<Calibration>() {
        return Ok(c.get().file.gains);
    }
    if let Ok(c) = obj.cast::<CoilModel>() {
        return Ok(*c.get().model.gains());
    }
    if let Ok(text) = obj.extract::<String>() {
        let source = GainSource::parse(&text);
        return source
            .load()
            .map_err(|e| failure(format!("gains {source}: {e}")));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        if a.shape() != [3, 3] {
            return Err(usage(format!(
                "gains: expected a (3, 3) array, got shape {:?}",
                a.shape()
            )));
        }
        let g = a.as_array();
        let m = Matrix3::from_fn(|r, t| g[[r, t]]);
        return GainMatrix::new(m).map_err(|e| usage(format!("gains: {e}")));
    }
    Err(PyTypeError::new_err(
        "gains: expected a named set or calibration file path (str), a Calibration, a CoilModel or a (3, 3) float array",
    ))
}

/// `method=`.
pub(crate) fn method_of(text: &str) -> PyResult<Method> {
    match text {
        "refined" => Ok(Method::Refined),
        "closed-form" | "closed_form" => Ok(Method::ClosedForm),
        _ => Err(usage(format!(
            "method {text:?}: expected \"refined\" or \"closed-form\""
        ))),
    }
}

/// `hemisphere=`.
pub(crate) fn hemisphere_of(text: &str) -> PyResult<HemisphereMode> {
    parse_hemisphere(text).map_err(|e| usage(format!("hemisphere: {e}")))
}

/// Every option of a tracked sensor.
pub(crate) struct TrackingOptions<'a, 'py> {
    pub gains: &'a Bound<'py, PyAny>,
    pub method: &'a str,
    pub hemisphere: &'a str,
    pub model: Option<&'a CoilModel>,
    pub noise_sigma: &'a str,
    pub distortion_threshold: f64,
    pub output_frame: &'a str,
    pub correction: bool,
}

impl TrackingOptions<'_, '_> {
    /// The stage of one unnamed sensor these options describe, and its hemisphere mode.
    pub fn stage(&self) -> PyResult<(TrackingStage, HemisphereMode)> {
        let hemisphere = hemisphere_of(self.hemisphere)?;
        let method = method_of(self.method)?;
        let noise =
            Noise::parse(self.noise_sigma).map_err(|e| usage(format!("noise_sigma: {e}")))?;
        let t = self.distortion_threshold;
        if !(t.is_finite() && t > 0.0) {
            return Err(usage(format!(
                "distortion_threshold {t}: must be a finite positive number"
            )));
        }
        let gains = match self.model {
            Some(m) => *m.model.gains(),
            None => gains_of(self.gains)?,
        };
        let mut tracker = Tracker::new(gains, hemisphere)
            .with_method(method)
            .with_noise(noise.into())
            .with_distortion_threshold(t);
        let mut frame = FrameOut::default();
        if let Some(m) = self.model {
            tracker = tracker.with_model(m.model);
            if let Some(w) = m.section.and_then(|s| s.workspace) {
                tracker = tracker.with_workspace(w);
            }
            if self.correction {
                frame.correction = m.correction.clone();
            }
        }
        match self.output_frame {
            "transmitter" => {}
            "stage" => match self.model.and_then(|m| m.section) {
                Some(s) => frame.stage = Some(s.frames),
                None => {
                    return Err(usage(
                        "output_frame=\"stage\" needs model= a coil model with the [stage] frames (written by calibrate_stage, `emtrack calibrate stage`)",
                    ));
                }
            },
            "lab" => {
                let offset = self
                    .gains
                    .cast::<Calibration>()
                    .ok()
                    .and_then(|c| c.get().file.transmitter_offset_m);
                match (offset, self.model) {
                    (Some(o), None) => {
                        frame.lab = Some(LabFrame::from_transmitter_offset(Vector3::from(o)))
                    }
                    _ => {
                        return Err(usage(
                            "output_frame=\"lab\" needs gains= a Calibration with transmitter_offset_m (and no model)",
                        ));
                    }
                }
            }
            other => {
                return Err(usage(format!(
                    "output_frame {other:?}: expected \"transmitter\", \"stage\" or \"lab\""
                )));
            }
        }
        let stage = TrackingStage::single(SensorSpec::new(tracker).with_frame_out(frame));
        Ok((stage, hemisphere))
    }
}
