//! `solve`: signal matrices → pose columns, the GIL released, parallel over the batch.

use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::config::TrackingOptions;
use super::files::CoilModel;
use super::{array, bool_array, records, set, usage};
use crate::batch::{BatchError, Threads, solve_rows};
use crate::columns::SolveColumns;

/// `threads=`: None is every core.
pub(crate) fn threads_of(threads: Option<usize>) -> PyResult<Threads> {
    match threads {
        None => Ok(Threads::All),
        Some(0) => Err(usage(BatchError::NoThreads)),
        Some(k) => Ok(Threads::Count(k)),
    }
}

/// The columns as a dict of numpy arrays (no copy) and the error messages.
pub(crate) fn columns_dict<'py>(py: Python<'py>, c: SolveColumns) -> PyResult<Bound<'py, PyDict>> {
    let n = c.len();
    let d = PyDict::new(py);
    let mut errors = c.errors.into_iter().peekable();
    let messages: Vec<Option<String>> = (0..n)
        .map(|i| match errors.peek() {
            Some((k, _)) if *k == i => errors.next().map(|(_, e)| e),
            _ => None,
        })
        .collect();
    set(&d, "position_m", array(py, c.position_m, &[n, 3])?)?;
    set(&d, "quat_wxyz", array(py, c.quat_wxyz, &[n, 4])?)?;
    set(&d, "attitude", array(py, c.attitude, &[n, 3, 3])?)?;
    set(&d, "r_m", array(py, c.r_m, &[n])?)?;
    set(&d, "alpha_rad", array(py, c.alpha_rad, &[n])?)?;
    set(&d, "beta_rad", array(py, c.beta_rad, &[n])?)?;
    set(&d, "euler_rad", array(py, c.euler_rad, &[n, 3])?)?;
    set(&d, "residual", array(py, c.residual, &[n])?)?;
    set(&d, "position_std_m", array(py, c.position_std_m, &[n, 3])?)?;
    set(
        &d,
        "attitude_std_rad",
        array(py, c.attitude_std_rad, &[n, 3])?,
    )?;
    set(&d, "distortion", array(py, c.distortion, &[n])?)?;
    set(&d, "distorted", bool_array(py, c.distorted))?;
    set(&d, "error_mask", bool_array(py, c.error_mask))?;
    set(&d, "error", PyList::new(py, messages)?)?;
    Ok(d)
}

/// Solves signal matrices `s` of shape (N, 3, 3) or (3, 3); see the Python docstring.
#[pyfunction]
#[pyo3(signature = (s, gains, method, hemisphere, model, noise_sigma, distortion_threshold, output_frame, correction, threads))]
#[allow(clippy::too_many_arguments)]
pub fn solve<'py>(
    py: Python<'py>,
    s: PyReadonlyArrayDyn<'py, f64>,
    gains: &Bound<'py, PyAny>,
    method: &str,
    hemisphere: &str,
    model: Option<PyRef<'py, CoilModel>>,
    noise_sigma: &str,
    distortion_threshold: f64,
    output_frame: &str,
    correction: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let (_, data) = records(&s, &[3, 3], "s")?;
    let options = TrackingOptions {
        gains,
        method,
        hemisphere,
        model: model.as_deref(),
        noise_sigma,
        distortion_threshold,
        output_frame,
        correction,
    };
    let (mut stage, mode) = options.stage()?;
    let threads = threads_of(threads)?;
    let columns = py
        .detach(|| solve_rows(&mut stage, &mode, data, threads))
        .map_err(usage)?;
    columns_dict(py, columns)
}
