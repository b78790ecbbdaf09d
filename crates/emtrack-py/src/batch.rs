//! A batch of signal matrices solved into [`SolveColumns`], in parallel where the
//! records are independent.
//!
//! The records are those of `emtrack solve` (the same [`TrackingStage`]: tracker, output
//! frame, correction), solved with the batched closed form straight into the columns
//! ([`TrackingStage::solve_batch_columns`], the closed form's finish in SIMD lanes). With a fixed hemisphere and no calibrated
//! workspace a record does not depend on the ones before it, so the batch is cut into
//! blocks solved on a rayon pool, each block by its own copy of the stage: the same
//! numbers as one pass in order. The `auto` hemisphere (continuity) and a workspace's
//! warm start (the previous pose) follow the stream in order, so those run on one thread.

use std::sync::{Arc, Mutex};

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{ColumnsError, HemisphereMode, Method};
use emtrack_stream::TrackingStage;
use rayon::prelude::*;

use crate::columns::{ColumnsMut, SolveColumns};

/// Records per parallel block: large enough to amortize a stage clone and the task,
/// small enough to balance two to dozens of threads.
const BLOCK_RECORDS: usize = 8192;

/// Threads of a solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Threads {
    /// rayon's global pool (one thread per core, or `RAYON_NUM_THREADS`).
    #[default]
    All,
    /// Exactly this many (1: the calling thread, no pool).
    Count(usize),
}

/// Whether the records of a stage whose trackers use `hemisphere` are independent of
/// each other (no continuity state: a fixed hemisphere, no workspace warm start).
pub fn is_stateless(stage: &TrackingStage, hemisphere: &HemisphereMode) -> bool {
    matches!(hemisphere, HemisphereMode::Fixed(_))
        && stage.specs().all(|spec| spec.tracker.workspace().is_none())
}

/// Why a batch cannot be solved at all (a record that cannot be solved is an error
/// record instead).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BatchError {
    /// The input is not a whole number of 3×3 matrices.
    #[error("signal matrices: {len} numbers are not a whole number of 3×3 matrices")]
    Shape {
        /// Numbers given.
        len: usize,
    },
    /// A thread count of 0.
    #[error("threads must be at least 1")]
    NoThreads,
    /// The output columns do not fit the input (a defect of this layer, reported
    /// rather than panicking).
    #[error(transparent)]
    Columns(#[from] ColumnsError),
    /// The thread pool could not be started.
    #[error("cannot start {threads} threads: {reason}")]
    Pool {
        /// Threads asked for.
        threads: usize,
        /// Why not.
        reason: String,
    },
}

/// The matrix of 9 numbers `S[0][0] S[0][1] … S[2][2]` (row-major).
pub fn matrix_row_major(nine: &[f64]) -> Matrix3<f64> {
    Matrix3::from_row_slice(nine)
}

/// Solves the record-major, row-major matrices `s` (9 numbers per record) with the
/// stage's first sensor, continuing its stream state (the `auto` hemisphere);
/// `hemisphere` is the mode its tracker was built with.
pub fn solve_rows(
    stage: &mut TrackingStage,
    hemisphere: &HemisphereMode,
    s: &[f64],
    threads: Threads,
) -> Result<SolveColumns, BatchError> {
    if !s.len().is_multiple_of(9) {
        return Err(BatchError::Shape { len: s.len() });
    }
    let mut columns = SolveColumns::new(s.len() / 9, with_std(stage));
    let errors = solve_rows_into(stage, hemisphere, s, threads, columns.view())?;
    columns.errors = errors;
    Ok(columns)
}

/// Whether the records of `stage` have uncertainties (the refined method): the
/// columns `solve_rows_into` is given must then store them.
pub fn with_std(stage: &TrackingStage) -> bool {
    stage
        .specs()
        .any(|spec| spec.tracker.method() == Method::Refined)
}

/// [`solve_rows`] into columns the caller allocated (the Python module's numpy
/// arrays): record `i` of `s` into record `i` of `out`, each value written once.
/// Returns the errors `(index, message)` in index order. The columns must hold
/// `s.len() / 9` records, with the uncertainty columns exactly when
/// [`with_std`]`(stage)` (either way for no records).
pub fn solve_rows_into(
    stage: &mut TrackingStage,
    hemisphere: &HemisphereMode,
    s: &[f64],
    threads: Threads,
    out: ColumnsMut<'_>,
) -> Result<Vec<(usize, String)>, BatchError> {
    if !s.len().is_multiple_of(9) {
        return Err(BatchError::Shape { len: s.len() });
    }
    let n = s.len() / 9;
    let records = out.columns.records()?;
    if records != n {
        return Err(ColumnsError::Records { records, inputs: n }.into());
    }
    // (No records: no uncertainty numbers either way.)
    if n > 0 && out.columns.with_std() != with_std(stage) {
        let expected = if with_std(stage) { 3 * n } else { 0 };
        return Err(ColumnsError::Length {
            column: "position_std_m",
            len: out.columns.position_std_m.len(),
            expected,
            records: n,
        }
        .into());
    }
    let view = out;
    let parallel =
        is_stateless(stage, hemisphere) && n > BLOCK_RECORDS && threads != Threads::Count(1);
    if !parallel {
        if let Threads::Count(0) = threads {
            return Err(BatchError::NoThreads);
        }
        return solve_block(stage, s, view);
    }
    let mut blocks = Vec::with_capacity(n.div_ceil(BLOCK_RECORDS));
    let mut rest = view;
    let mut input = s;
    while !rest.is_empty() {
        let k = rest.len().min(BLOCK_RECORDS);
        let (head, tail) = rest.split_at(k)?;
        let (sh, st) = input.split_at(9 * k);
        blocks.push((head, sh));
        rest = tail;
        input = st;
    }
    let template: &TrackingStage = stage;
    let run = || {
        blocks
            .into_par_iter()
            .map(|(view, input)| solve_block(&mut template.clone(), input, view))
            .collect::<Vec<_>>()
    };
    let per_block = match threads {
        Threads::All => run(),
        Threads::Count(k) => pool(k)?.install(run),
    };
    let mut all = Vec::new();
    for block in per_block {
        all.extend(block?);
    }
    Ok(all)
}

/// Matrices converted at a time: row-major `f64`s to nalgebra's column-major
/// `Matrix3`, in a buffer on the stack that stays in the L1 cache (no allocation, one
/// pass over the input).
const CHUNK_RECORDS: usize = 64;

/// One block in order: the batched solve of its matrices straight into its window
/// ([`TrackingStage::solve_batch_columns`]).
fn solve_block(
    stage: &mut TrackingStage,
    s: &[f64],
    mut view: ColumnsMut<'_>,
) -> Result<Vec<(usize, String)>, BatchError> {
    let mut buffer = [Matrix3::<f64>::zeros(); CHUNK_RECORDS];
    let offset = view.offset();
    for (c, rows) in s.chunks(9 * CHUNK_RECORDS).enumerate() {
        let k = rows.len() / 9;
        for (m, nine) in buffer.iter_mut().zip(rows.chunks_exact(9)) {
            *m = matrix_row_major(nine);
        }
        let base = c * CHUNK_RECORDS;
        let errors = &mut view.errors;
        let mut window = view.columns.window(base, k)?;
        stage.solve_batch_columns(0, &buffer[..k], &mut window, |i, e| {
            errors.push((offset + base + i, e.to_string()))
        })?;
    }
    Ok(view.errors)
}

/// A pool of `threads` threads, kept for the next call with the same count.
fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>, BatchError> {
    static POOL: Mutex<Option<(usize, Arc<rayon::ThreadPool>)>> = Mutex::new(None);
    if threads == 0 {
        return Err(BatchError::NoThreads);
    }
    let mut cached = POOL.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((k, p)) = cached.as_ref()
        && *k == threads
    {
        return Ok(p.clone());
    }
    let p = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| BatchError::Pool {
            threads,
            reason: e.to_string(),
        })?;
    let p = Arc::new(p);
    *cached = Some((threads, p.clone()));
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::{EulerAngles, GainMatrix, Hemisphere, Pose, SphericalPosition, Tracker};
    use emtrack_stream::SensorSpec;

    fn inputs(n: usize) -> Vec<f64> {
        let gains = GainMatrix::paper_simulation();
        let mut out = Vec::with_capacity(9 * n);
        for k in 0..n {
            let pose = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    0.2 + 0.001 * (k % 200) as f64,
                    (k % 360) as f64 - 179.0,
                    (k % 170) as f64 + 5.0,
                ),
                EulerAngles::from_degrees((k % 50) as f64, -((k % 80) as f64), (k % 33) as f64),
            );
            let s = emtrack_core::signal_matrix(&gains, &pose);
            if k % 997 == 3 {
                out.extend([0.0; 9]); // an all-zero record: an error
            } else {
                for r in 0..3 {
                    for t in 0..3 {
                        out.push(s[(r, t)]);
                    }
                }
            }
        }
        out
    }

    fn stage(method: Method, hemisphere: HemisphereMode) -> TrackingStage {
        let tracker = Tracker::new(GainMatrix::paper_simulation(), hemisphere).with_method(method);
        TrackingStage::single(SensorSpec::new(tracker))
    }

    /// The parallel blocks give the records of one pass of `Tracker::solve` in order.
    #[test]
    fn parallel_blocks_equal_the_records_solved_one_by_one() {
        let s = inputs(3 * BLOCK_RECORDS + 17);
        for method in [Method::ClosedForm, Method::Refined] {
            let fixed = HemisphereMode::Fixed(Hemisphere::PLUS_X);
            let par = solve_rows(&mut stage(method, fixed), &fixed, &s, Threads::Count(2)).unwrap();
            let mut one = stage(method, fixed);
            let mut expected = SolveColumns::new(s.len() / 9, method == Method::Refined);
            let mut view = expected.view();
            for (i, nine) in s.chunks_exact(9).enumerate() {
                view.set(i, &one.solve(0, &matrix_row_major(nine)).solved);
            }
            let errors = std::mem::take(&mut view.errors);
            expected.errors = errors;
            assert_eq!(par.errors.len(), s.len() / 9 / 997 + 1);
            // NaN != NaN: compare the bits.
            let bits = |c: &SolveColumns| -> Vec<u64> {
                c.position_m
                    .iter()
                    .chain(&c.quat_wxyz)
                    .chain(&c.attitude)
                    .chain(&c.residual)
                    .chain(&c.position_std_m)
                    .chain(&c.distortion)
                    .map(|v| v.to_bits())
                    .collect()
            };
            assert_eq!(bits(&par), bits(&expected), "{method:?}");
            assert_eq!(par.error_mask, expected.error_mask);
            assert_eq!(par.errors, expected.errors);
        }
    }

    /// Columns the caller allocated get the records of `solve_rows`; columns that do
    /// not fit the batch are an error, not a panic.
    #[test]
    fn solve_rows_into_given_columns_equals_solve_rows_and_checks_their_size() {
        let s = inputs(BLOCK_RECORDS + 5);
        let n = s.len() / 9;
        let fixed = HemisphereMode::Fixed(Hemisphere::PLUS_X);
        for method in [Method::ClosedForm, Method::Refined] {
            let expected = solve_rows(&mut stage(method, fixed), &fixed, &s, Threads::All).unwrap();
            let mut given = SolveColumns::new(n, method == Method::Refined);
            let errors = solve_rows_into(
                &mut stage(method, fixed),
                &fixed,
                &s,
                Threads::Count(2),
                given.view(),
            )
            .unwrap();
            given.errors = errors;
            // NaN != NaN: the error records' NaNs compare through their text.
            assert_eq!(format!("{given:?}"), format!("{expected:?}"), "{method:?}");
            assert!(!given.errors.is_empty());

            let mut short = SolveColumns::new(n - 1, method == Method::Refined);
            assert_eq!(
                solve_rows_into(
                    &mut stage(method, fixed),
                    &fixed,
                    &s,
                    Threads::Count(1),
                    short.view()
                ),
                Err(BatchError::Columns(ColumnsError::Records {
                    records: n - 1,
                    inputs: n
                }))
            );
            let mut other_std = SolveColumns::new(n, method != Method::Refined);
            assert!(matches!(
                solve_rows_into(
                    &mut stage(method, fixed),
                    &fixed,
                    &s,
                    Threads::Count(1),
                    other_std.view()
                ),
                Err(BatchError::Columns(ColumnsError::Length {
                    column: "position_std_m",
                    ..
                }))
            ));
        }
    }

    #[test]
    fn auto_hemisphere_runs_in_order_and_bad_shapes_are_errors() {
        let s = inputs(2 * BLOCK_RECORDS);
        let auto = HemisphereMode::Auto(Hemisphere::PLUS_X);
        assert!(!is_stateless(&stage(Method::ClosedForm, auto), &auto));
        let a = solve_rows(
            &mut stage(Method::ClosedForm, auto),
            &auto,
            &s,
            Threads::All,
        )
        .unwrap();
        let b = solve_rows(
            &mut stage(Method::ClosedForm, auto),
            &auto,
            &s,
            Threads::Count(1),
        )
        .unwrap();
        assert_eq!(a.error_mask, b.error_mask);
        assert_eq!(
            solve_rows(
                &mut stage(Method::ClosedForm, auto),
                &auto,
                &s[..10],
                Threads::All
            ),
            Err(BatchError::Shape { len: 10 })
        );
        assert_eq!(
            solve_rows(
                &mut stage(Method::ClosedForm, auto),
                &auto,
                &s[..9],
                Threads::Count(0)
            ),
            Err(BatchError::NoThreads)
        );
    }
}
