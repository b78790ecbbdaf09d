//! Runtime dispatch of the 3-channel `f32` lock-in sums ([`crate::lockin::slot3`],
//! the `track`/`serve` hot path) to AVX2 where the processor has it, so that the
//! default build (baseline x86-64 = SSE2) uses 256-bit registers.
//!
//! LLVM's SLP vectorizer regroups the twelve accumulators of the portable loop into
//! shuffles and spills whatever the target, so the AVX2 copy is written with
//! `core::arch` intrinsics: the twelve accumulators of each sum in three registers,
//! each `f32` sample converted exactly, `acc + x·w` exactly as the portable loop does
//! it (no fused multiply-add), `max(|x|, peak)` with `maxps`'s operand order on the
//! `f32` samples (the same peak: see `slot3_f32_avx2`), so the same sums bit for bit
//! on every machine
//! (`dispatched_lockin_copies_are_bit_identical`). Chosen per call by
//! `is_x86_feature_detected!` (std caches it), so only with the `std` feature on
//! x86-64; elsewhere (thumbv7em, `no_std`) the portable loop. The environment variable
//! `EMTRACK_SIMD=portable` forces the portable loop (for comparisons), read once.
//!
//! This is the crate's only `unsafe`: the call of the `#[target_feature]` copy after
//! the detection of its feature, and its unaligned loads and stores, each within a
//! slice whose length was checked.

use crate::fdm_kernel::{MOMENTS, moments_kernel};
use crate::lockin::slot3_kernel;

// The level is detected once, by the core (`EMTRACK_SIMD=portable` read there too).
pub(crate) use emtrack_core::{SimdLevel as Level, simd_level as detected};

/// [`crate::lockin::slot3`] of an `f32` window at the detected level.
#[inline]
pub(crate) fn slot3_f32(
    window: &[f32],
    wc: &[f64],
    ws: &[f64],
    wc3: &[f64],
    ws3: &[f64],
) -> ([f64; 3], [f64; 3], f64) {
    slot3_f32_at(detected(), window, wc, ws, wc3, ws3)
}

/// [`slot3_f32`] at `level`, or the portable loop if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn slot3_f32_at(
    level: Level,
    window: &[f32],
    wc: &[f64],
    ws: &[f64],
    wc3: &[f64],
    ws3: &[f64],
) -> ([f64; 3], [f64; 3], f64) {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    {
        if level.avx2() && std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 was detected on this machine just now.
            return unsafe { x86::slot3_f32_avx2(window, wc, ws, wc3, ws3) };
        }
    }
    let _ = level;
    slot3_kernel(window, wc, ws, wc3, ws3)
}

/// [`crate::fdm_kernel::moments_kernel`] of an `f32` block at the detected level.
#[inline]
pub(crate) fn fdm_moments_f32(
    block: &[f32],
    channels: usize,
    lane: usize,
    q: &[f64],
) -> ([f64; MOMENTS], f64) {
    fdm_moments_f32_at(detected(), block, channels, lane, q)
}

/// [`fdm_moments_f32`] at `level`, or the portable loop if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn fdm_moments_f32_at(
    level: Level,
    block: &[f32],
    channels: usize,
    lane: usize,
    q: &[f64],
) -> ([f64; MOMENTS], f64) {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    {
        if level.avx2() && std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 was detected on this machine just now.
            return unsafe { x86_moments::fdm_moments_f32_avx2(block, channels, lane, q) };
        }
    }
    let _ = level;
    moments_kernel(block, channels, lane, q)
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(unsafe_code)]
mod x86 {
    use crate::lockin::finish;
    use core::arch::x86_64::{
        __m128, __m256, __m256d, _mm_andnot_ps, _mm_cvtss_f32, _mm_loadu_ps, _mm_max_ps,
        _mm_movehl_ps, _mm_set1_ps, _mm_setzero_ps, _mm_shuffle_ps, _mm256_add_pd,
        _mm256_andnot_ps, _mm256_castps256_ps128, _mm256_cvtps_pd, _mm256_extractf128_ps,
        _mm256_loadu_pd, _mm256_loadu_ps, _mm256_max_ps, _mm256_mul_pd, _mm256_set1_ps,
        _mm256_setzero_pd, _mm256_setzero_ps, _mm256_storeu_pd,
    };

    /// Twelve lanes (four samples × three channels) per step, as `slot3_kernel`:
    /// the same twelve accumulators, each taking the same products in the same order
    /// (two steps per iteration), so the same sums bit for bit. The peak is taken on
    /// the `f32` samples, eight per instruction, before the conversion: converting
    /// `f32` to `f64` is exact and monotonic, and `max` of `|x|` ignoring NaN (the
    /// portable `a > p` keeps `p` for a NaN `a`, as `maxps(a, p)` does) does not
    /// depend on the grouping, so the peak is the portable one bit for bit too.
    #[allow(clippy::needless_range_loop)] // g indexes three accumulator arrays
    #[target_feature(enable = "avx2")]
    pub(super) fn slot3_f32_avx2(
        window: &[f32],
        wc: &[f64],
        ws: &[f64],
        wc3: &[f64],
        ws3: &[f64],
    ) -> ([f64; 3], [f64; 3], f64) {
        const W: usize = 12;
        let samples = (window.len() / 3).min(wc.len()).min(ws.len());
        let blocks = samples / 4;
        let n = blocks * W;
        // Slicing checks the lengths: every load below reads within x, c or s.
        let (x, c, s) = (&window[..n], &wc3[..n], &ws3[..n]);
        let mut ai: [__m256d; 3] = [_mm256_setzero_pd(); 3];
        let mut aq = ai;
        // |x| of f32 samples: clear the sign bit.
        let sign8 = _mm256_set1_ps(-0.0);
        let mut peak8: [__m256; 3] = [_mm256_setzero_ps(); 3];
        let step = |o: usize, ai: &mut [__m256d; 3], aq: &mut [__m256d; 3]| {
            for g in 0..3 {
                let k = o + 4 * g;
                // SAFETY: k + 4 ≤ n = x.len() = c.len() = s.len() (o ≤ n − 12, g ≤ 2).
                let (xv, cv, sv) = unsafe {
                    (
                        _mm256_cvtps_pd(_mm_loadu_ps(x.as_ptr().add(k))),
                        _mm256_loadu_pd(c.as_ptr().add(k)),
                        _mm256_loadu_pd(s.as_ptr().add(k)),
                    )
                };
                ai[g] = _mm256_add_pd(ai[g], _mm256_mul_pd(xv, cv));
                aq[g] = _mm256_add_pd(aq[g], _mm256_mul_pd(xv, sv));
            }
        };
        let pairs = blocks / 2;
        for b in 0..pairs {
            let o = b * 2 * W;
            step(o, &mut ai, &mut aq);
            step(o + W, &mut ai, &mut aq);
            for (h, p) in peak8.iter_mut().enumerate() {
                // SAFETY: o + 8 h + 8 ≤ o + 24 ≤ n = x.len() (b < blocks / 2).
                let xv = unsafe { _mm256_loadu_ps(x.as_ptr().add(o + 8 * h)) };
                // maxps(a, p) = a > p ? a : p, the portable loop's comparison.
                *p = _mm256_max_ps(_mm256_andnot_ps(sign8, xv), *p);
            }
        }
        let sign4 = _mm_set1_ps(-0.0);
        let mut peak4: __m128 = _mm_setzero_ps();
        if blocks % 2 == 1 {
            let o = pairs * 2 * W;
            step(o, &mut ai, &mut aq);
            for h in 0..3 {
                // SAFETY: o + 4 h + 4 ≤ o + 12 = n = x.len().
                let xv = unsafe { _mm_loadu_ps(x.as_ptr().add(o + 4 * h)) };
                peak4 = _mm_max_ps(_mm_andnot_ps(sign4, xv), peak4);
            }
        }
        // The largest of the 28 lanes (none is NaN).
        for p in peak8 {
            peak4 = _mm_max_ps(_mm256_castps256_ps128(p), peak4);
            peak4 = _mm_max_ps(_mm256_extractf128_ps::<1>(p), peak4);
        }
        peak4 = _mm_max_ps(_mm_movehl_ps(peak4, peak4), peak4);
        peak4 = _mm_max_ps(_mm_shuffle_ps::<0b01>(peak4, peak4), peak4);
        let mut peak = [0.0f64; W];
        peak[0] = f64::from(_mm_cvtss_f32(peak4));
        let store = |v: &[__m256d; 3]| {
            let mut out = [0.0f64; W];
            for (g, r) in v.iter().enumerate() {
                // SAFETY: out has 12 elements; 4 g + 4 ≤ 12.
                unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(4 * g), *r) };
            }
            out
        };
        finish(
            window,
            3,
            wc,
            ws,
            blocks * 4..samples,
            store(&ai),
            store(&aq),
            peak,
        )
    }
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(unsafe_code)]
mod x86_moments {
    use super::MOMENTS;
    use core::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
        _mm256_storeu_pd,
    };

    /// The twenty moments of one channel in five registers, one sample at a time
    /// (each register a sequential sum of four columns, as the portable loop).
    #[target_feature(enable = "avx2")]
    pub(in crate::dispatch) fn fdm_moments_f32_avx2(
        block: &[f32],
        channels: usize,
        lane: usize,
        q: &[f64],
    ) -> ([f64; MOMENTS], f64) {
        const V: usize = MOMENTS / 4;
        let mut acc: [__m256d; V] = [_mm256_setzero_pd(); V];
        let mut peak = 0.0f64;
        for (x, w) in block.chunks_exact(channels).zip(q.chunks_exact(MOMENTS)) {
            let v = f64::from(x[lane]);
            let vb = _mm256_set1_pd(v);
            for (g, a) in acc.iter_mut().enumerate() {
                // SAFETY: w has MOMENTS = 20 elements; 4 g + 4 ≤ 20.
                let wv = unsafe { _mm256_loadu_pd(w.as_ptr().add(4 * g)) };
                *a = _mm256_add_pd(*a, _mm256_mul_pd(vb, wv));
            }
            let a = v.abs();
            peak = if a > peak { a } else { peak };
        }
        let mut out = [0.0f64; MOMENTS];
        for (g, a) in acc.iter().enumerate() {
            // SAFETY: out has 20 elements; 4 g + 4 ≤ 20.
            unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(4 * g), *a) };
        }
        (out, peak)
    }
}

#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::lockin::tripled;
    use alloc::vec::Vec;

    /// The AVX2 copy of the FDM sub-block moments (where this machine has it) gives
    /// the portable sums bit for bit, on blocks of any length and 3 or 4 channels,
    /// with NaN, infinite and −0 samples too.
    #[test]
    fn dispatched_fdm_copies_are_bit_identical() {
        let mut next = crate::test_rng::uniform(0x2545_f491_4f6c_dd1du64);
        for (samples, channels) in [(0, 3), (1, 3), (5, 4), (150, 3), (151, 4), (600, 3)] {
            let mut block: Vec<f32> = (0..samples * channels)
                .map(|_| (next() * 3e5) as f32)
                .collect();
            let q: Vec<f64> = (0..samples * MOMENTS).map(|_| next()).collect();
            for poison in [None, Some(f32::NAN), Some(f32::INFINITY), Some(-0.0)] {
                if let (Some(p), true) = (poison, samples > 4) {
                    block[channels + 1] = p;
                }
                for lane in 0..channels {
                    let bits = |(m, p): ([f64; MOMENTS], f64)| (m.map(f64::to_bits), p.to_bits());
                    let portable = bits(fdm_moments_f32_at(
                        Level::Portable,
                        &block,
                        channels,
                        lane,
                        &q,
                    ));
                    let got = bits(fdm_moments_f32_at(Level::Avx2, &block, channels, lane, &q));
                    assert_eq!(got, portable, "{samples} samples, lane {lane}, {poison:?}");
                }
            }
        }
    }

    /// The AVX2 copy (where this machine has it) gives the portable sums bit for bit,
    /// on windows of any length, with NaN and infinite samples too.
    #[test]
    fn dispatched_lockin_copies_are_bit_identical() {
        let mut next = crate::test_rng::uniform(0x9e37_79b9_7f4a_7c15u64);
        // 13 and 29 samples: pairs of steps and one step more (the AVX2 copy takes
        // two steps at a time, the peak eight f32 at a time).
        for samples in [0, 1, 3, 4, 5, 13, 17, 29, 160, 203] {
            let mut window: Vec<f32> = (0..samples * 3).map(|_| (next() * 3e5) as f32).collect();
            let wc: Vec<f64> = (0..samples).map(|_| next()).collect();
            let ws: Vec<f64> = (0..samples).map(|_| next()).collect();
            let (wc3, ws3) = (tripled(&wc), tripled(&ws));
            let bits = |r: ([f64; 3], [f64; 3], f64)| {
                (r.0.map(f64::to_bits), r.1.map(f64::to_bits), r.2.to_bits())
            };
            for poison in [None, Some(f32::NAN), Some(f32::INFINITY), Some(-0.0)] {
                if let (Some(p), true) = (poison, samples > 4) {
                    window[7] = p;
                    // One in the last full step as well (the odd step when there is one).
                    window[(samples / 4 * 4 - 1) * 3 + 2] = -p;
                }
                let portable = bits(slot3_f32_at(Level::Portable, &window, &wc, &ws, &wc3, &ws3));
                let got = bits(slot3_f32_at(Level::Avx2, &window, &wc, &ws, &wc3, &ws3));
                assert_eq!(got, portable, "{samples} samples, {poison:?}");
                let strided = bits(crate::lockin::slot(&window, 3, &wc, &ws));
                assert_eq!(portable, strided, "{samples} samples, {poison:?}");
            }
        }
    }
}
