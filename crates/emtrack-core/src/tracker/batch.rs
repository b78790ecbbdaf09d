//! A tracker over a slice of matrices: the start of every record from the batched
//! closed form ([`ClosedForm::solve_batch_unsigned`]), the rest record by record, so
//! that the results are those of [`Tracker::solve`] called in order.

use nalgebra::Matrix3;

use super::columns::{ColumnsError, PoseColumns};
use super::finish_lanes::FinishParams;
use super::{HemisphereMode, Method, Solved, Tracker, Uncertainty};
use crate::SolveError;
use crate::solver::{LANES, Unsigned};

impl Tracker {
    /// [`Tracker::solve`] of every matrix of `inputs` in order, `emit(index, result)`
    /// for each: the same records (poses to rounding, errors, the `auto` hemisphere's
    /// continuity), with the closed form of four records at a time. A characterized
    /// model has no batched solve: its records are solved one by one.
    ///
    /// # Reference
    /// The paper, eq. 7–17 (the closed form); [`crate::Refine`] (the refinement).
    pub fn solve_batch(
        &mut self,
        inputs: &[Matrix3<f64>],
        mut emit: impl FnMut(usize, Result<Solved, SolveError>),
    ) {
        if self.model.is_some() {
            for (i, s) in inputs.iter().enumerate() {
                emit(i, self.solve(s));
            }
            return;
        }
        let gains = self.gains;
        for (c, chunk) in inputs.chunks(LANES).enumerate() {
            let starts = self.refine.start.solve_lanes(chunk, &gains);
            for (lane, (s, start)) in chunk.iter().zip(starts).enumerate() {
                emit(c * LANES + lane, self.solve_from(s, start));
            }
        }
    }

    /// [`Tracker::solve_batch`] written straight into columns: record `i` of `inputs`
    /// into record `i` of `out` ([`PoseColumns::set_solved`]'s values), an error record
    /// as NaN with `error_mask` set and `on_error(i, error)`. The same records, bit for
    /// bit. The closed form with a fixed hemisphere and the dipole model (no
    /// characterized model) is vectorized end to end: the batched kernel, then the
    /// finish of [`LANES`] records side by side (the forward model, residual,
    /// distortion, checks and quaternion), writing the columns with no per-record
    /// struct; any other configuration runs [`Tracker::solve_batch`] and writes each
    /// record.
    ///
    /// Errors only if the columns do not hold `inputs.len()` records.
    ///
    /// # Reference
    /// The paper, eq. 6 (the residual's forward model) and eq. 7–17 (the closed form).
    pub fn solve_batch_columns(
        &mut self,
        inputs: &[Matrix3<f64>],
        out: &mut PoseColumns<'_>,
        mut on_error: impl FnMut(usize, SolveError),
    ) -> Result<(), ColumnsError> {
        let records = out.records()?;
        if records != inputs.len() {
            return Err(ColumnsError::Records {
                records,
                inputs: inputs.len(),
            });
        }
        let hemisphere = match (self.method, &self.model, self.hemisphere) {
            (Method::ClosedForm, None, HemisphereMode::Fixed(h)) => h,
            _ => {
                self.solve_batch(inputs, |i, r| match r {
                    Ok(s) => out.set_solved(i, &s),
                    Err(e) => {
                        out.set_error(i);
                        on_error(i, e);
                    }
                });
                return Ok(());
            }
        };
        let gains = self.gains;
        let params = FinishParams::new(&gains, &hemisphere, self.noise, self.distortion_threshold);
        let eigenvalue = self.refine.start.eigenvalue;
        for (c, chunk) in inputs.chunks(LANES).enumerate() {
            let base = c * LANES;
            let mut starts = [const { Err(SolveError::ZeroSignal) }; LANES];
            // The kernel's lanes straight into the finish; `starts` holds only the
            // lanes left to the scalar finish.
            let mut scalar = crate::dispatch::solve_finish_lanes(
                eigenvalue,
                &params,
                chunk,
                &gains,
                &mut starts,
                out,
                base,
            );
            // The lanes the vector finish did not write: errors, and records the
            // checks refuse, worded by the scalar finish.
            while scalar != 0 {
                let lane = scalar.trailing_zeros() as usize;
                scalar &= scalar - 1;
                let i = base + lane;
                match starts[lane]
                    .and_then(|u| self.finish(&chunk[lane], u.pose(&hemisphere), None))
                {
                    Ok(s) => out.set_solved(i, &s),
                    Err(e) => {
                        out.set_error(i);
                        on_error(i, e);
                    }
                }
            }
        }
        // The continuity state, as after `solve` of each record: the last valid pose.
        if let Some(last) = out.error_mask.iter().rposition(|e| !e) {
            self.previous = Some(out.pose(last));
        }
        Ok(())
    }

    /// The rest of [`Tracker::solve`] from a batched closed-form start.
    #[inline]
    fn solve_from(
        &mut self,
        s: &Matrix3<f64>,
        start: Result<Unsigned, SolveError>,
    ) -> Result<Solved, SolveError> {
        let gains = self.gains;
        // The hemisphere follows the records solved so far, as in `solve`.
        let hemisphere = self.current_hemisphere();
        let start = start?.pose(&hemisphere);
        match self.method {
            Method::ClosedForm => self.finish(s, start, None),
            Method::Refined => {
                let (pose, position_std_m, attitude_std_rad) =
                    self.refine.refine_std_from(s, &gains, &hemisphere, start);
                let u = Uncertainty {
                    position_std_m,
                    attitude_std_rad,
                };
                self.finish(s, pose, Some(u))
            }
        }
    }
}
