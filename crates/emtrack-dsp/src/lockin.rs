//! The lock-in sums of one detection window in a form the compiler vectorizes.
//!
//! `I_r = Σ_m x_r[m]·c[m]`, `Q_r = Σ_m x_r[m]·s[m]` and the peak `max |x_r[m]|` over
//! receiver channels `r = 0, 1, 2` of an interleaved window. A running sum per
//! channel is one long dependency chain (one add per FP-add latency, ~1.2 G
//! channel-samples/s); here four samples at a time go into twelve independent
//! accumulators (sample `k mod 4` × channel), plain arrays that LLVM keeps in vector
//! registers (SSE2 by default, AVX/AVX-512 with `target-cpu`), summed pairwise at the
//! end. The reordered sum differs from the sequential one by rounding only (a
//! relative 1e-15 for these windows; the tests hold it to 1e-12); the peak is exact.
//!
//! # Reference
//! Higham, *Accuracy and Stability of Numerical Algorithms* (2002) §4.2 (the error of a
//! sum in any order is bounded by `(n−1)u Σ|x|`).

use crate::demod::Sample;

/// Samples per step (the accumulators' lanes per channel).
const STEP: usize = 4;

/// Weights repeated once per channel (`w3[3m + r] = w[m]`), so that the sums of a
/// 3-channel interleaved window are plain elementwise products of two contiguous
/// streams ([`slot3`]).
pub(crate) fn tripled(w: &[f64]) -> alloc::vec::Vec<f64> {
    w.iter().flat_map(|&v| [v; 3]).collect()
}

/// The sums of the first three channels of an interleaved `window` of `channels`
/// channels, `wc.len().min(wsamples)` samples: `(I, Q, peak)`.
#[inline]
pub(crate) fn slot<T: Sample>(
    window: &[T],
    channels: usize,
    wc: &[f64],
    ws: &[f64],
) -> ([f64; 3], [f64; 3], f64) {
    let samples = (window.len() / channels).min(wc.len()).min(ws.len());
    let blocks = samples / STEP;
    let mut ai = [0.0f64; 3 * STEP];
    let mut aq = [0.0f64; 3 * STEP];
    let mut peak = [0.0f64; 3 * STEP];
    for b in 0..blocks {
        let base = b * STEP;
        for k in 0..STEP {
            let (c, s) = (wc[base + k], ws[base + k]);
            for r in 0..3 {
                let j = 3 * k + r;
                let x = window[(base + k) * channels + r].to_f64();
                ai[j] += x * c;
                aq[j] += x * s;
                let a = x.abs();
                peak[j] = if a > peak[j] { a } else { peak[j] };
            }
        }
    }
    finish(
        window,
        channels,
        wc,
        ws,
        blocks * STEP..samples,
        ai,
        aq,
        peak,
    )
}

/// [`slot`] of a window of exactly three channels, with the weights [`tripled`]: the
/// same accumulators in the same order (accumulator `j` of block `b` takes element
/// `12b + j`), so the same sums bit for bit, but every step is an elementwise
/// multiply-add of contiguous arrays, which LLVM vectorizes (the strided form kept a
/// scalar loop with its accumulators in memory).
#[inline]
pub(crate) fn slot3<T: Sample>(
    window: &[T],
    wc: &[f64],
    ws: &[f64],
    wc3: &[f64],
    ws3: &[f64],
) -> ([f64; 3], [f64; 3], f64) {
    T::lockin3(window, wc, ws, wc3, ws3)
}

/// [`slot3`]'s portable loop (`f32` windows have AVX2 copies, [`crate::dispatch`]).
#[inline(always)]
pub(crate) fn slot3_kernel<T: Sample>(
    window: &[T],
    wc: &[f64],
    ws: &[f64],
    wc3: &[f64],
    ws3: &[f64],
) -> ([f64; 3], [f64; 3], f64) {
    const W: usize = 3 * STEP;
    let samples = (window.len() / 3).min(wc.len()).min(ws.len());
    let blocks = samples / STEP;
    let mut ai = [0.0f64; W];
    let mut aq = [0.0f64; W];
    let mut peak = [0.0f64; W];
    let n = blocks * W;
    for ((x, c), s) in window[..n]
        .chunks_exact(W)
        .zip(wc3[..n].chunks_exact(W))
        .zip(ws3[..n].chunks_exact(W))
    {
        let x: &[T; W] = x.try_into().expect("W samples");
        let c: &[f64; W] = c.try_into().expect("W weights");
        let s: &[f64; W] = s.try_into().expect("W weights");
        for j in 0..W {
            let v = x[j].to_f64();
            ai[j] += v * c[j];
            aq[j] += v * s[j];
            let a = v.abs();
            peak[j] = if a > peak[j] { a } else { peak[j] };
        }
    }
    finish(window, 3, wc, ws, blocks * STEP..samples, ai, aq, peak)
}

/// The accumulators summed pairwise, then the samples of `tail` sequentially.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn finish<T: Sample>(
    window: &[T],
    channels: usize,
    wc: &[f64],
    ws: &[f64],
    tail: core::ops::Range<usize>,
    ai: [f64; 3 * STEP],
    aq: [f64; 3 * STEP],
    peak: [f64; 3 * STEP],
) -> ([f64; 3], [f64; 3], f64) {
    let mut i = [0.0f64; 3];
    let mut q = [0.0f64; 3];
    let mut top = 0.0f64;
    for r in 0..3 {
        i[r] = (ai[r] + ai[3 + r]) + (ai[6 + r] + ai[9 + r]);
        q[r] = (aq[r] + aq[3 + r]) + (aq[6 + r] + aq[9 + r]);
    }
    for p in peak {
        if p > top {
            top = p;
        }
    }
    for m in tail {
        for r in 0..3 {
            let v = window[m * channels + r].to_f64();
            i[r] += v * wc[m];
            q[r] += v * ws[m];
            let a = v.abs();
            if a > top {
                top = a;
            }
        }
    }
    (i, q, top)
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec::Vec;
    use proptest::prelude::*;

    /// The sequential sums, as the demodulator computed them before.
    fn reference(
        window: &[f32],
        channels: usize,
        wc: &[f64],
        ws: &[f64],
    ) -> ([f64; 3], [f64; 3], f64) {
        let mut i = [0.0; 3];
        let mut q = [0.0; 3];
        let mut peak = 0.0f64;
        for ((x, &c), &s) in window.chunks_exact(channels).zip(wc).zip(ws) {
            for r in 0..3 {
                let v = f64::from(x[r]);
                i[r] += v * c;
                q[r] += v * s;
                if v.abs() > peak {
                    peak = v.abs();
                }
            }
        }
        (i, q, peak)
    }

    proptest! {
        /// Random windows (3 to 5 channels, any length, random weights): the
        /// vectorized sums equal the sequential ones to 1e-12 of Σ|x·w|, the peak exactly.
        #[test]
        fn lockin_sums_equal_the_sequential_reference(
            channels in 3usize..6,
            samples in 0usize..200,
            seed in any::<u64>(),
        ) {
            let mut next = crate::test_rng::uniform(seed);
            let window: Vec<f32> = (0..samples * channels).map(|_| (next() * 3e5) as f32).collect();
            let wc: Vec<f64> = (0..samples).map(|_| next()).collect();
            let ws: Vec<f64> = (0..samples).map(|_| next()).collect();
            let (i, q, peak) = slot(&window, channels, &wc, &ws);
            let (ri, rq, rpeak) = reference(&window, channels, &wc, &ws);
            for r in 0..3 {
                let scale: f64 = window.chunks_exact(channels).zip(&wc).zip(&ws)
                    .map(|((x, c), s)| f64::from(x[r]).abs() * (c.abs() + s.abs()))
                    .sum::<f64>()
                    .max(f64::MIN_POSITIVE);
                prop_assert!((i[r] - ri[r]).abs() <= 1e-12 * scale);
                prop_assert!((q[r] - rq[r]).abs() <= 1e-12 * scale);
            }
            prop_assert_eq!(peak, rpeak);
        }

        /// The 3-channel form with tripled weights gives the strided form's sums bit
        /// for bit (same accumulators, same order), on windows of any length.
        #[test]
        fn slot3_is_bit_identical_to_slot(samples in 0usize..200, seed in any::<u64>()) {
            let mut next = crate::test_rng::uniform(seed);
            let window: Vec<f32> = (0..samples * 3).map(|_| (next() * 3e5) as f32).collect();
            let wc: Vec<f64> = (0..samples).map(|_| next()).collect();
            let ws: Vec<f64> = (0..samples).map(|_| next()).collect();
            let (wc3, ws3) = (tripled(&wc), tripled(&ws));
            let (i, q, peak) = slot(&window, 3, &wc, &ws);
            let (i3, q3, peak3) = slot3(&window, &wc, &ws, &wc3, &ws3);
            for r in 0..3 {
                prop_assert_eq!(i[r].to_bits(), i3[r].to_bits());
                prop_assert_eq!(q[r].to_bits(), q3[r].to_bits());
            }
            prop_assert_eq!(peak.to_bits(), peak3.to_bits());
        }
    }
}
