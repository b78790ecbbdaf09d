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
        let c: &[f64; STEP] = wc[base..base + STEP].try_into().expect("STEP weights");
        let s: &[f64; STEP] = ws[base..base + STEP].try_into().expect("STEP weights");
        let mut x = [0.0f64; 3 * STEP];
        if channels == 3 {
            let w: &[T; 3 * STEP] = window[3 * base..3 * (base + STEP)]
                .try_into()
                .expect("3·STEP samples");
            for j in 0..3 * STEP {
                x[j] = w[j].to_f64();
            }
        } else {
            for k in 0..STEP {
                for r in 0..3 {
                    x[3 * k + r] = window[(base + k) * channels + r].to_f64();
                }
            }
        }
        for j in 0..3 * STEP {
            let k = j / 3;
            ai[j] += x[j] * c[k];
            aq[j] += x[j] * s[k];
            let a = libm::fabs(x[j]);
            peak[j] = if a > peak[j] { a } else { peak[j] };
        }
    }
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
    for m in blocks * STEP..samples {
        for r in 0..3 {
            let v = window[m * channels + r].to_f64();
            i[r] += v * wc[m];
            q[r] += v * ws[m];
            let a = libm::fabs(v);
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
            let mut state = seed | 1;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
            };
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
    }
}
