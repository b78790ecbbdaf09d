//! The sums of one frequency-division window in a single pass.
//!
//! The least-squares detector of [`crate::FdmDemodulator`] is linear: its six carrier
//! coefficients (cos and sin of three carriers) on receiver `r` are
//! `β_{k,r} = Σ_m w_k[m]·x_r[m]`, with the weight rows `w_k` (the rows of
//! `(C'ᵀC')⁻¹C'ᵀ`, fixed per window length) precomputed. Here the six rows are stored
//! interleaved per sample (`w6[6m + k] = w_k[m]`), so one pass over the window reads
//! each sample once (converted to `f64` once) and the six weights of that sample from
//! one contiguous run, and does the 18 multiply-adds `acc[r][k] += x_r[m]·w6[6m + k]`:
//! per receiver three vectors of two (SSE2) or one and a half of four (AVX) lanes,
//! nine independent accumulator chains, no strided weight loads. The previous form
//! made three passes (one per carrier), each re-reading and re-converting the window
//! and reading 48 bytes of tripled weights per value; this one reads 16 bytes of
//! weights per value.
//!
//! The sums are the sequential ones in the sequential order (one accumulator per
//! coefficient and receiver), so they differ from any reordered sum by rounding only.
//!
//! # Reference
//! Higham, *Accuracy and Stability of Numerical Algorithms* (2002) §4.2 (the error of a
//! sum in any order is bounded by `(n−1)u Σ|x|`).

use alloc::vec::Vec;

use crate::demod::Sample;

/// Coefficients per receiver: cos and sin of three carriers.
pub(crate) const ROWS: usize = 6;

/// The six weight rows interleaved per sample: `w6[6m + k] = rows[k][m]`.
pub(crate) fn interleave(rows: &[Vec<f64>; ROWS]) -> Vec<f64> {
    let n = rows.iter().map(Vec::len).min().unwrap_or(0);
    (0..n)
        .flat_map(|m| core::array::from_fn::<f64, ROWS, _>(|k| rows[k][m]))
        .collect()
}

/// `(acc, peak)`: `acc[r][k] = Σ_m x_{map[r]}[m]·w_k[m]` over channels `map` of an
/// interleaved `window` of `channels` channels (`w6.len()/6` samples; every channel
/// of `map` below `channels`), and `max |x|` over those channels.
#[inline]
pub(crate) fn sums<T: Sample>(
    window: &[T],
    channels: usize,
    map: [usize; 3],
    w6: &[f64],
) -> ([[f64; ROWS]; 3], f64) {
    let mut acc = [[0.0f64; ROWS]; 3];
    let mut peak = [0.0f64; 3];
    if channels == 3 && map == [0, 1, 2] {
        for (x, w) in window.chunks_exact(3).zip(w6.chunks_exact(ROWS)) {
            step([x[0], x[1], x[2]], w, &mut acc, &mut peak);
        }
    } else {
        for (x, w) in window.chunks_exact(channels).zip(w6.chunks_exact(ROWS)) {
            step([x[map[0]], x[map[1]], x[map[2]]], w, &mut acc, &mut peak);
        }
    }
    (acc, peak[0].max(peak[1]).max(peak[2]))
}

#[inline(always)]
fn step<T: Sample>(x: [T; 3], w: &[f64], acc: &mut [[f64; ROWS]; 3], peak: &mut [f64; 3]) {
    let w: &[f64; ROWS] = w.try_into().expect("six weights");
    for r in 0..3 {
        let v = x[r].to_f64();
        for k in 0..ROWS {
            acc[r][k] += v * w[k];
        }
        let a = v.abs();
        peak[r] = if a > peak[r] { a } else { peak[r] };
    }
}

/// Columns of a sub-block's moments ([`crate::FdmSliding`]: at most 20 local basis
/// columns, padded with zero columns to 20 = five 4-lane vectors).
pub(crate) const MOMENTS: usize = 20;

/// `(m, peak)`: `m[f] = Σ_j x[j]·q[20j + f]` of channel `lane` of an interleaved
/// `block` of `channels` channels (`q.len()/20` samples), each a sequential sum in
/// sample order, and `max |x|` over those samples.
#[inline(always)]
pub(crate) fn moments_kernel<T: Sample>(
    block: &[T],
    channels: usize,
    lane: usize,
    q: &[f64],
) -> ([f64; MOMENTS], f64) {
    let mut acc = [0.0f64; MOMENTS];
    let mut peak = 0.0f64;
    for (x, w) in block.chunks_exact(channels).zip(q.chunks_exact(MOMENTS)) {
        let w: &[f64; MOMENTS] = w.try_into().expect("20 columns");
        let v = x[lane].to_f64();
        for f in 0..MOMENTS {
            acc[f] += v * w[f];
        }
        let a = v.abs();
        peak = if a > peak { a } else { peak };
    }
    (acc, peak)
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use proptest::prelude::*;

    proptest! {
        /// Random windows (3 to 5 channels, any length, random weights): the one-pass
        /// sums equal the per-row sequential sums to 1e-12 of Σ|x·w|, the peak exactly.
        #[test]
        fn one_pass_sums_equal_the_per_row_sums(
            channels in 3usize..6,
            samples in 0usize..200,
            seed in any::<u64>(),
        ) {
            let mut next = crate::test_rng::uniform(seed);
            let window: Vec<f32> = (0..samples * channels).map(|_| (next() * 3e5) as f32).collect();
            let rows: [Vec<f64>; ROWS] = core::array::from_fn(|_| (0..samples).map(|_| next()).collect());
            let (acc, peak) = sums(&window, channels, [0, 1, 2], &interleave(&rows));
            let mut top = 0.0f64;
            for r in 0..3 {
                for (k, row) in rows.iter().enumerate() {
                    let mut want = 0.0;
                    let mut scale = f64::MIN_POSITIVE;
                    for (m, w) in row.iter().enumerate() {
                        let v = f64::from(window[m * channels + r]);
                        want += v * w;
                        scale += (v * w).abs();
                        top = top.max(v.abs());
                    }
                    prop_assert!((acc[r][k] - want).abs() <= 1e-12 * scale);
                }
            }
            prop_assert_eq!(peak, top);
        }
    }

    #[test]
    fn interleave_puts_a_samples_weights_together() {
        let rows: [Vec<f64>; ROWS] = core::array::from_fn(|k| vec![k as f64, 10.0 + k as f64]);
        assert_eq!(
            interleave(&rows),
            [
                0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0
            ]
        );
    }
}
