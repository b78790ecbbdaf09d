//! The built-in trajectory as an endless source of signal matrices (`serve` without an
//! input): `n` matrices per loop, again and again, and an error when a whole loop gave
//! no pose (it would stream nothing for ever).

use emtrack_core::nalgebra::Matrix3;

use crate::StreamError;

/// An endless loop of `n` signal matrices made by `signal(k)`, `k` in `0..n`.
pub struct DemoSource<F> {
    poses_per_loop: u64,
    signal: F,
    k: u64,
    posed_this_loop: bool,
}

impl<F: FnMut(u64) -> Matrix3<f64>> DemoSource<F> {
    /// A loop of `poses_per_loop` (at least 1) matrices from `signal`.
    pub fn new(poses_per_loop: u64, signal: F) -> Self {
        Self {
            poses_per_loop: poses_per_loop.max(1),
            signal,
            k: 0,
            posed_this_loop: false,
        }
    }

    /// The next matrix and its record number (from 1, counting across loops).
    pub fn next_matrix(&mut self) -> (u64, Matrix3<f64>) {
        let k = self.k;
        self.k += 1;
        (k + 1, (self.signal)(k % self.poses_per_loop))
    }

    /// Says whether the matrix last taken gave a pose; at the end of a loop none of
    /// whose matrices did, an error (e.g. gains far from the simulated hardware).
    pub fn solved(&mut self, got_pose: bool) -> Result<(), StreamError> {
        self.posed_this_loop |= got_pose;
        let n = self.poses_per_loop;
        if self.k.is_multiple_of(n) {
            if !self.posed_this_loop {
                return Err(StreamError::Input(format!(
                    "demo: none of the {n} poses of the trajectory could be solved with these gains (see the first errors above)"
                )));
            }
            self.posed_this_loop = false;
        }
        Ok(())
    }
}
