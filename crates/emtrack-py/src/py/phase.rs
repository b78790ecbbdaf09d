//! The phase calibration of `emtrack calibrate phase` on raw samples: the capture's
//! frames demodulated as `track` does, the receiver-channel and transmitter-slot phase
//! offsets fitted to the complex signal matrices of the usable frames
//! (`emtrack_calib::phase`), and the calibration file written beside the gains.

use emtrack_calib::Provenance;
use emtrack_calib::phase::{fit_phases, insert_phases};
use emtrack_io::{CalibrationFile, GainSource};
use emtrack_stream::StreamError;
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::capture::demod_stage;
use super::files::Calibration;
use super::framing::{capture_bytes, capture_options, pipeline, py_err};
use super::{array, failure, set};

/// The calibration file the phases are written into: `gains`' own file (a
/// Calibration, a calibration file path), else a new one with the gains.
fn base_file(gains: &Bound<'_, PyAny>) -> PyResult<CalibrationFile> {
    if let Ok(c) = gains.cast::<Calibration>() {
        return Ok(c.get().file.clone());
    }
    if let Ok(text) = gains.extract::<String>()
        && let GainSource::File(path) = GainSource::parse(&text)
    {
        return CalibrationFile::load(&path).map_err(|e| failure(format!("gains {e}")));
    }
    Ok(CalibrationFile::new(super::config::gains_of(gains)?))
}

/// Phase offsets from a capture at a fixed pose (`emtrack calibrate phase`).
#[pyfunction]
#[pyo3(signature = (samples, sample_rate, carrier_hz, slot_samples, settle_samples, frame_offset, full_scale, idle_slot, sync, receiver_channels, reference_channel, reference_amplitude, detector, gains, source))]
#[allow(clippy::too_many_arguments)]
pub fn calibrate_phase<'py>(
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
    gains: &Bound<'py, PyAny>,
    source: &str,
) -> PyResult<Bound<'py, PyDict>> {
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
        None,
        None,
    )?;
    let mut cal = base_file(gains)?;
    let (bytes, channels) = capture_bytes(&samples)?;
    let stage = demod_stage(&o, cal.gains);
    let (z, total) = py
        .detach(|| {
            let mut frames = pipeline(source, bytes, channels, &o, stage, false)?;
            let (mut z, mut total) = (Vec::new(), 0u64);
            while let Some(f) = frames.next_frame()? {
                total += 1;
                let f = f.into_first();
                if f.matrices.error.is_none()
                    && f.matrices.clipped == 0
                    && let Some(v) = f.z
                {
                    z.push(v);
                }
            }
            Ok::<_, StreamError>((z, total))
        })
        .map_err(py_err)?;
    let fit = py
        .detach(|| fit_phases(&z, total))
        .map_err(|e| failure(format!("{source}: {e}")))?;
    insert_phases(&mut cal, &fit, reference_channel, &Provenance::now(source));
    let c = fit.correction;
    let d = PyDict::new(py);
    let deg = |v: [f64; 3]| v.map(f64::to_degrees).to_vec();
    set(
        &d,
        "receiver_phase_deg",
        array(py, deg(c.receiver_rad), &[3])?,
    )?;
    set(
        &d,
        "transmitter_phase_deg",
        array(py, deg(c.transmitter_rad), &[3])?,
    )?;
    set(&d, "frames", fit.frames)?;
    set(&d, "total_frames", total)?;
    set(&d, "quadrature_rms", fit.quadrature_rms)?;
    set(&d, "toml", cal.to_toml_string())?;
    set(&d, "calibration", Calibration { file: cal })?;
    Ok(d)
}
