//! `solve`: signal matrices → pose columns, the GIL released, parallel over the batch.

use emtrack_core::{HemisphereMode, PoseColumns};
use emtrack_stream::TrackingStage;
use numpy::{
    Element, PyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn,
};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use super::config::TrackingOptions;
use super::files::CoilModel;
use super::{array, bool_array, records, set, usage};
use crate::batch::{BatchError, Threads, solve_rows_into, with_std};
use crate::columns::{ColumnsMut, SolveColumns, angles_into};

/// `threads=`: None is every core.
pub(crate) fn threads_of(threads: Option<usize>) -> PyResult<Threads> {
    match threads {
        None => Ok(Threads::All),
        Some(0) => Err(usage(BatchError::NoThreads)),
        Some(k) => Ok(Threads::Count(k)),
    }
}

/// The columns as a dict of numpy arrays (no copy: each array owns its column), with
/// the errors as `error_index` (int64) and `error_message` (str) for the failed records
/// only; `position_std_m` and `attitude_std_rad` are None without uncertainties.
pub(crate) fn columns_dict<'py>(py: Python<'py>, c: SolveColumns) -> PyResult<Bound<'py, PyDict>> {
    let n = c.len();
    let d = PyDict::new(py);
    let (index, messages): (Vec<i64>, Vec<String>) =
        c.errors.into_iter().map(|(i, e)| (i as i64, e)).unzip();
    let with_std = n > 0 && !c.position_std_m.is_empty();
    set(&d, "position_m", array(py, c.position_m, &[n, 3])?)?;
    set(&d, "quat_wxyz", array(py, c.quat_wxyz, &[n, 4])?)?;
    set(&d, "attitude", array(py, c.attitude, &[n, 3, 3])?)?;
    set(&d, "residual", array(py, c.residual, &[n])?)?;
    if with_std {
        set(&d, "position_std_m", array(py, c.position_std_m, &[n, 3])?)?;
        set(
            &d,
            "attitude_std_rad",
            array(py, c.attitude_std_rad, &[n, 3])?,
        )?;
    } else {
        set(&d, "position_std_m", py.None())?;
        set(&d, "attitude_std_rad", py.None())?;
    }
    set(&d, "distortion", array(py, c.distortion, &[n])?)?;
    set(&d, "distorted", bool_array(py, c.distorted))?;
    set(&d, "error_mask", bool_array(py, c.error_mask))?;
    set(&d, "error_index", numpy::PyArray::from_vec(py, index))?;
    set(&d, "error_message", PyList::new(py, messages)?)?;
    Ok(d)
}

/// A zeroed array allocated by numpy (its allocator asks the kernel for huge pages
/// for a large array, `madvise(MADV_HUGEPAGE)`: first-touch page faults per 2 MiB
/// instead of per 4 KiB, which made up half of a closed-form record's time with
/// `Vec`-owned columns).
pub(crate) fn zeros<'py, T: Element>(
    py: Python<'py>,
    shape: &[usize],
) -> Bound<'py, PyArrayDyn<T>> {
    PyArray::zeros(py, shape, false)
}

/// The writable borrow of a fresh array (never refused: nothing else holds it).
fn borrow<'py, T: Element>(a: &Bound<'py, PyArrayDyn<T>>) -> PyResult<PyReadwriteArrayDyn<'py, T>> {
    a.try_readwrite()
        .map_err(|e| usage(format!("internal error: output array busy: {e}")))
}

/// The contiguous data of a writable borrow.
fn slice<'a, T: Element>(a: &'a mut PyReadwriteArrayDyn<'_, T>) -> PyResult<&'a mut [T]> {
    a.as_slice_mut()
        .map_err(|e| usage(format!("internal error: output array: {e}")))
}

/// Solves `data` (`solve_rows_into`) straight into numpy arrays allocated here (no
/// `Vec` handed over: numpy's allocation, see [`zeros`]), the GIL released while
/// solving; the dict of [`columns_dict`].
pub(crate) fn solve_to_dict<'py>(
    py: Python<'py>,
    stage: &mut TrackingStage,
    mode: &HemisphereMode,
    data: &[f64],
    threads: Threads,
) -> PyResult<Bound<'py, PyDict>> {
    if !data.len().is_multiple_of(9) {
        return Err(usage(BatchError::Shape { len: data.len() }));
    }
    let n = data.len() / 9;
    let std_rows = if with_std(stage) { n } else { 0 };
    let position = zeros::<f64>(py, &[n, 3]);
    let quat = zeros::<f64>(py, &[n, 4]);
    let attitude = zeros::<f64>(py, &[n, 3, 3]);
    let residual = zeros::<f64>(py, &[n]);
    let position_std = zeros::<f64>(py, &[std_rows, 3]);
    let attitude_std = zeros::<f64>(py, &[std_rows, 3]);
    let distortion = zeros::<f64>(py, &[n]);
    let distorted = zeros::<bool>(py, &[n]);
    let error_mask = zeros::<bool>(py, &[n]);
    let errors = {
        let (mut p, mut q, mut a, mut r) = (
            borrow(&position)?,
            borrow(&quat)?,
            borrow(&attitude)?,
            borrow(&residual)?,
        );
        let (mut ps, mut at, mut d) = (
            borrow(&position_std)?,
            borrow(&attitude_std)?,
            borrow(&distortion)?,
        );
        let (mut x, mut e) = (borrow(&distorted)?, borrow(&error_mask)?);
        let columns = PoseColumns {
            position_m: slice(&mut p)?,
            quat_wxyz: slice(&mut q)?,
            attitude: slice(&mut a)?,
            residual: slice(&mut r)?,
            position_std_m: slice(&mut ps)?,
            attitude_std_rad: slice(&mut at)?,
            distortion: slice(&mut d)?,
            distorted: slice(&mut x)?,
            error_mask: slice(&mut e)?,
        };
        py.detach(|| solve_rows_into(stage, mode, data, threads, ColumnsMut::new(columns)))
            .map_err(usage)?
    };
    let d = PyDict::new(py);
    let (index, messages): (Vec<i64>, Vec<String>) =
        errors.into_iter().map(|(i, e)| (i as i64, e)).unzip();
    set(&d, "position_m", position)?;
    set(&d, "quat_wxyz", quat)?;
    set(&d, "attitude", attitude)?;
    set(&d, "residual", residual)?;
    if std_rows > 0 {
        set(&d, "position_std_m", position_std)?;
        set(&d, "attitude_std_rad", attitude_std)?;
    } else {
        set(&d, "position_std_m", py.None())?;
        set(&d, "attitude_std_rad", py.None())?;
    }
    set(&d, "distortion", distortion)?;
    set(&d, "distorted", distorted)?;
    set(&d, "error_mask", error_mask)?;
    set(&d, "error_index", numpy::PyArray::from_vec(py, index))?;
    set(&d, "error_message", PyList::new(py, messages)?)?;
    Ok(d)
}

/// The angles of solved records: `r_m`, `alpha_rad`, `beta_rad` (N,) and `euler_rad`
/// (N, 3) from `position_m` (N, 3) and `attitude` (N, 3, 3), the f64 of the command
/// line's records (`crate::columns::angles`), the GIL released.
#[pyfunction]
pub fn pose_angles<'py>(
    py: Python<'py>,
    position_m: PyReadonlyArrayDyn<'py, f64>,
    attitude: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (n, p) = records(&position_m, &[3], "position_m")?;
    let (m, a) = records(&attitude, &[3, 3], "attitude")?;
    if n != m {
        return Err(usage(format!("position_m has {n} records, attitude {m}")));
    }
    let (r, al, be, e) = (
        zeros::<f64>(py, &[n]),
        zeros::<f64>(py, &[n]),
        zeros::<f64>(py, &[n]),
        zeros::<f64>(py, &[n, 3]),
    );
    {
        let (mut rw, mut alw, mut bew, mut ew) =
            (borrow(&r)?, borrow(&al)?, borrow(&be)?, borrow(&e)?);
        let (rs, als, bes, es) = (
            slice(&mut rw)?,
            slice(&mut alw)?,
            slice(&mut bew)?,
            slice(&mut ew)?,
        );
        py.detach(|| angles_into(p, a, [rs, als, bes], es));
    }
    let d = PyDict::new(py);
    set(&d, "r_m", r)?;
    set(&d, "alpha_rad", al)?;
    set(&d, "beta_rad", be)?;
    set(&d, "euler_rad", e)?;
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
    solve_to_dict(py, &mut stage, &mode, data, threads)
}
