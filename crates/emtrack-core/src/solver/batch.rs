//! The closed form over many matrices at once: [`LANES`] records side by side in a
//! structure of arrays, one SIMD lane each ([`batch_kernel`](super::batch_kernel)),
//! compiled for the vector unit the machine has ([`crate::dispatch`]: twice four
//! lanes in an AVX2 register, or twice four in SSE2 halves).
//!
//! Every lane runs the scalar algorithm of [`ClosedForm::solve`] operation for
//! operation (same products in the same order, no fused multiply-add), so every
//! machine and every dispatched copy gives the scalar poses bit for bit (the tests hold
//! the batch to the scalar path within 1e-12 and the copies to each other exactly).
//! A lane that fails a check keeps its first error (in the scalar order) and never
//! disturbs the others. The distance's cube root is libm's correctly rounded one,
//! computed in the lanes ([`cbrt4`](crate::math::cbrt4)'s algorithm).

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::{ClosedForm, GainMatrix, Hemisphere, Pose, SolveError};

/// Records per chunk of the batch (both copies solve them four at a time: one AVX2
/// register, or two SSE2 halves, per value).
pub const LANES: usize = 8;

/// A closed-form solution before the hemisphere picks the sign of the position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unsigned {
    /// The pointing vector, either sign (the largest cofactor row, normalized).
    pub pointing: Vector3<f64>,
    /// `R`, metres.
    pub distance_m: f64,
    /// `P`.
    pub sensor_from_transmitter: Rotation3<f64>,
}

impl Unsigned {
    /// The pose in `hemisphere`: exactly what [`ClosedForm::solve`] returns for it.
    pub fn pose(&self, hemisphere: &Hemisphere) -> Pose {
        Pose::new(
            hemisphere.choose(self.pointing) * self.distance_m,
            self.sensor_from_transmitter,
        )
    }
}

/// [`ClosedForm::solve_batch`] with the default options: [`closed_form`](crate::closed_form)
/// of every matrix of `inputs`, in order.
///
/// # Reference
/// The paper, eq. 7–16.
pub fn closed_form_batch<'a>(
    inputs: &'a [Matrix3<f64>],
    gains: &'a GainMatrix,
    hemisphere: &'a Hemisphere,
) -> impl Iterator<Item = Result<Pose, SolveError>> + 'a {
    ClosedForm::default().solve_batch(inputs, gains, hemisphere)
}

impl ClosedForm {
    /// [`ClosedForm::solve`] of every matrix of `inputs` in `hemisphere`, in order:
    /// the same poses to rounding and the same errors, a fraction of the cost per
    /// record. Lazy, chunk by chunk; no allocation.
    ///
    /// # Reference
    /// The paper, eq. 7–16 (as [`ClosedForm::solve`]).
    pub fn solve_batch<'a>(
        self,
        inputs: &'a [Matrix3<f64>],
        gains: &'a GainMatrix,
        hemisphere: &'a Hemisphere,
    ) -> impl Iterator<Item = Result<Pose, SolveError>> + 'a {
        let eigenvalue = self.eigenvalue;
        Chunks::new(inputs, move |chunk, buf| {
            crate::dispatch::closed_form_poses(eigenvalue, chunk, gains, hemisphere, buf);
        })
    }

    /// The batch solve before the hemisphere, record by record in order, so that a
    /// caller choosing each record's hemisphere from the previous pose (`auto`) gets
    /// exactly the scalar results ([`Unsigned::pose`]).
    pub fn solve_batch_unsigned<'a>(
        self,
        inputs: &'a [Matrix3<f64>],
        gains: &'a GainMatrix,
    ) -> impl Iterator<Item = Result<Unsigned, SolveError>> + 'a {
        let eigenvalue = self.eigenvalue;
        Chunks::new(inputs, move |chunk, buf| {
            crate::dispatch::closed_form_lanes(eigenvalue, chunk, gains, buf);
        })
    }

    /// The batch solve of up to [`LANES`] records side by side (lane `i` is
    /// `chunk[i]`), for callers that walk the records themselves: no iterator state is
    /// moved per record. The results of the lanes beyond `chunk.len()` are meaningless.
    #[inline]
    pub fn solve_lanes(
        &self,
        chunk: &[Matrix3<f64>],
        gains: &GainMatrix,
    ) -> [Result<Unsigned, SolveError>; LANES] {
        let mut out = [const { Err(SolveError::ZeroSignal) }; LANES];
        let chunk = &chunk[..chunk.len().min(LANES)];
        crate::dispatch::closed_form_lanes(self.eigenvalue, chunk, gains, &mut out);
        out
    }
}

/// The lazy iterators of [`ClosedForm::solve_batch`] and
/// [`ClosedForm::solve_batch_unsigned`]: one chunk of [`LANES`] results at a time,
/// solved in place by `solve` (the chunk, its results), handed out in order.
struct Chunks<'a, T, F> {
    rest: &'a [Matrix3<f64>],
    solve: F,
    buf: [Result<T, SolveError>; LANES],
    next: usize,
    len: usize,
}

impl<'a, T: Copy, F: FnMut(&[Matrix3<f64>], &mut [Result<T, SolveError>; LANES])> Chunks<'a, T, F> {
    fn new(inputs: &'a [Matrix3<f64>], solve: F) -> Self {
        Self {
            rest: inputs,
            solve,
            buf: [const { Err(SolveError::ZeroSignal) }; LANES],
            next: 0,
            len: 0,
        }
    }
}

impl<T: Copy, F: FnMut(&[Matrix3<f64>], &mut [Result<T, SolveError>; LANES])> Iterator
    for Chunks<'_, T, F>
{
    type Item = Result<T, SolveError>;

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        if self.next == self.len {
            if self.rest.is_empty() {
                return None;
            }
            let (chunk, rest) = self.rest.split_at(self.rest.len().min(LANES));
            self.rest = rest;
            (self.solve)(chunk, &mut self.buf);
            self.next = 0;
            self.len = chunk.len();
        }
        let r = self.buf[self.next];
        self.next += 1;
        Some(r)
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.len - self.next + self.rest.len();
        (n, Some(n))
    }
}
