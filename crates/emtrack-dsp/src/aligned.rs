//! A fixed slice of `f64` that starts on a 64-byte boundary (a cache line), in safe
//! code: the buffer has up to seven spare elements in front and the slice starts at
//! the first aligned one.
//!
//! Why: the AVX2 lock-in loop ([`crate::dispatch`]) reads its tripled weights in
//! 32-byte loads; from an allocation that starts at 16 mod 64 (what the allocator
//! usually gives) every other load spans two cache lines, which costs Zen 3 about as
//! much as the peak of the window (docs/design.md "Lock-in sums on Zen 3").
//! Alignment changes no value, only the speed; a clone aligns its own buffer again.

use alloc::vec::Vec;

/// Elements of `f64` in 64 bytes.
const LINE: usize = 8;

/// `values`, stored so that [`Aligned64::as_slice`] starts on a 64-byte boundary.
#[derive(Debug)]
pub(crate) struct Aligned64 {
    buf: Vec<f64>,
    start: usize,
    len: usize,
}

impl Aligned64 {
    pub(crate) fn new(values: &[f64]) -> Self {
        let mut buf = alloc::vec![0.0f64; values.len() + LINE - 1];
        // The allocation of f64 is 8-byte aligned, so some start < LINE is 64-aligned.
        let start = (0..LINE)
            .find(|&k| buf[k..].as_ptr().align_offset(64) == 0)
            .unwrap_or(0);
        buf[start..start + values.len()].copy_from_slice(values);
        Self {
            buf,
            start,
            len: values.len(),
        }
    }

    pub(crate) fn as_slice(&self) -> &[f64] {
        &self.buf[self.start..self.start + self.len]
    }
}

impl Clone for Aligned64 {
    fn clone(&self) -> Self {
        Self::new(self.as_slice())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The slice is the values, starts on a cache line, and so does a clone's.
    #[test]
    fn aligned_slices_keep_their_values() {
        for n in [0usize, 1, 7, 8, 480] {
            let values: Vec<f64> = (0..n).map(|k| k as f64 * 0.5 - 3.0).collect();
            let a = Aligned64::new(&values);
            assert_eq!(a.as_slice(), &values[..]);
            let b = a.clone();
            assert_eq!(b.as_slice(), &values[..]);
            if n > 0 {
                assert_eq!(a.as_slice().as_ptr().align_offset(64), 0);
                assert_eq!(b.as_slice().as_ptr().align_offset(64), 0);
            }
        }
    }
}
