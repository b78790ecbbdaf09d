//! Runtime dispatch of the vector kernels to the instruction set the machine has, so
//! that the default build (`cargo build --release`, baseline x86-64 = SSE2) runs AVX2
//! code where the processor has it (and the batched closed form eight lanes at a time
//! on AVX-512 machines, still in AVX2 registers: [`Level::Avx512`]).
//!
//! Each kernel is one generic, fully inlined function over plain arrays
//! ([`crate::lanes::V`]); the copies here differ only in the `#[target_feature]` they
//! are compiled with (and the lane count). The copies are chosen per call by
//! `is_x86_feature_detected!` (std caches the CPUID result: one atomic load), which
//! needs `std`: without the `std` feature (thumbv7em, any `no_std` user) and off
//! x86-64 only the portable copy exists. No copy uses fused multiply-add, so they all
//! give the same bits (`dispatched_copies_are_bit_identical`): `solve` prints the same
//! poses on every machine.
//!
//! This is the crate's only `unsafe`: calling a `#[target_feature]` function is
//! unsafe because the instructions must exist, and each call is preceded by the
//! detection of exactly the features it was compiled with.

use nalgebra::Matrix3;

use crate::solver::batch_kernel;
use crate::solver::{LANES, Unsigned};
use crate::{EigenvalueChoice, GainMatrix, Hemisphere, Pose, SolveError};

/// An instruction-set level the kernels are compiled for (also the DSP crate's
/// lock-in copies: one detection for both).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(dead_code)] // without std only `Portable` is ever chosen
pub enum Level {
    /// The build's baseline (SSE2 on x86-64), four lanes at a time.
    Portable,
    /// AVX2, four lanes in one register (eight measured slower on Zen 3: a 3×3
    /// matrix of eight lanes is 18 of the 16 ymm registers, and the spills cost more
    /// than the second dependency chain gains).
    Avx2,
    /// A machine with AVX-512 (F, DQ, VL; Intel's, so far): the batched closed form and
    /// its fused finish eight lanes at a time in pairs of AVX2 registers (two
    /// independent dependency chains: 5–8 % faster than four lanes on an Ice Lake Xeon,
    /// where eight spilled and ran slower on Zen 3 with an earlier kernel, hence not
    /// for every AVX2 machine). Not in 512-bit registers: the eight-lane `zmm` copy was
    /// about as fast, but after it the machine ran the scalar closed form ~12 % slower
    /// (the clock drops for heavy 512-bit work). Every other kernel as [`Level::Avx2`].
    Avx512,
}

impl Level {
    /// The AVX2 copies apply (AVX2 and above).
    #[inline]
    pub fn avx2(self) -> bool {
        self != Level::Portable
    }
}

/// The level the kernels run at: the best this machine has, or a lower one named by
/// the environment variable `EMTRACK_SIMD` (`portable` or `avx2`, for comparisons),
/// read once; any other value is reported once on standard error and ignored.
#[inline]
pub fn detected() -> Level {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    {
        use core::sync::atomic::{AtomicU8, Ordering};
        static LEVEL: AtomicU8 = AtomicU8::new(0);
        let code = match LEVEL.load(Ordering::Relaxed) {
            0 => {
                let best = if has_avx512() {
                    3
                } else if std::is_x86_feature_detected!("avx2") {
                    2
                } else {
                    1
                };
                let wanted = match std::env::var("EMTRACK_SIMD").as_deref() {
                    Ok("portable") => 1,
                    Ok("avx2") => 2,
                    Ok(other) => {
                        // Said once (the level is detected once): a misspelt value
                        // would otherwise pass for a comparison it is not.
                        std::eprintln!(
                            "emtrack: EMTRACK_SIMD={other:?} is not `portable` or `avx2`; \
                             using the best level this machine has"
                        );
                        3
                    }
                    Err(_) => 3,
                };
                let code = best.min(wanted);
                LEVEL.store(code, Ordering::Relaxed);
                code
            }
            code => code,
        };
        match code {
            3 => Level::Avx512,
            2 => Level::Avx2,
            _ => Level::Portable,
        }
    }
    #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
    Level::Portable
}

/// The features the AVX-512 copies are compiled with, all present.
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[inline]
fn has_avx512() -> bool {
    std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512vl")
}

/// The body of every `…_at` function: `$avx2` (a call of a function compiled with
/// `#[target_feature(enable = "avx2")]`) where `level` asks for AVX2 and this machine
/// has it, else `$portable`. The one place where the detection and the unsafe call
/// meet, so that no call of an AVX2 copy can go without its check.
macro_rules! at_level {
    ($level:expr, avx2: $avx2:expr, portable: $portable:expr $(,)?) => {{
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            if $level != Level::Portable && std::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 was detected on this machine just now, and `$avx2`
                // calls a copy compiled with exactly that feature.
                return unsafe { $avx2 };
            }
        }
        let _ = $level;
        $portable
    }};
}

/// The closed form of `chunk` (at most [`LANES`] records) into `out[..chunk.len()]`,
/// at the best level of this machine.
#[inline]
pub(crate) fn closed_form_lanes(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    out: &mut [Result<Unsigned, SolveError>; LANES],
) {
    closed_form_lanes_at(detected(), eigenvalue, chunk, gains, out);
}

/// The closed form of `chunk` (at most [`LANES`] records) in `hemisphere` into
/// `out[..chunk.len()]`, at the best level of this machine: the poses of
/// [`closed_form_lanes`]' results ([`Unsigned::pose`]), bit for bit.
#[inline]
pub(crate) fn closed_form_poses(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
    out: &mut [Result<Pose, SolveError>; LANES],
) {
    closed_form_poses_at(detected(), eigenvalue, chunk, gains, hemisphere, out);
}

/// [`closed_form_poses`] at `level`, or at the portable level if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn closed_form_poses_at(
    level: Level,
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
    out: &mut [Result<Pose, SolveError>; LANES],
) {
    at_level!(level,
        avx2: x86::closed_form_poses_avx2(level == Level::Avx512, eigenvalue, chunk, gains, hemisphere, out),
        portable: poses_portable(eigenvalue, chunk, gains, hemisphere, out),
    )
}

/// [`closed_form_poses`] four lanes at a time in the build's baseline instructions.
fn poses_portable(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
    out: &mut [Result<Pose, SolveError>; LANES],
) {
    for (c, o) in chunk.chunks(4).zip(out.chunks_mut(4)) {
        batch_kernel::solve_poses::<4>(eigenvalue, c, gains, hemisphere, o);
    }
}

/// [`closed_form_lanes`] at `level`, or at the portable level if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn closed_form_lanes_at(
    level: Level,
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    out: &mut [Result<Unsigned, SolveError>; LANES],
) {
    at_level!(level,
        avx2: x86::closed_form_avx2(level == Level::Avx512, eigenvalue, chunk, gains, out),
        portable: closed_form_portable(eigenvalue, chunk, gains, out),
    )
}

/// The closed form of one record (one lane) at the best level of this machine, in
/// `hemisphere`: [`ClosedForm::solve`](crate::ClosedForm::solve). The AVX2 copy is not
/// vectorized across records, but its three-operand (VEX) instructions spare the
/// register copies of SSE2's two-operand form that LLVM's pairing of the 3×3
/// products costs (a sixth of the baseline copy's instructions). The pose is made
/// inside the copy, so that the kernel's result is not written to memory and read
/// back (by wider loads than its stores: no store-to-load forwarding) on its way out.
#[inline]
pub(crate) fn closed_form_one(
    eigenvalue: EigenvalueChoice,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
) -> Result<Pose, SolveError> {
    closed_form_one_at(detected(), eigenvalue, s, gains, hemisphere)
}

/// [`closed_form_one`] at `level`, or at the portable level if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn closed_form_one_at(
    level: Level,
    eigenvalue: EigenvalueChoice,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
) -> Result<Pose, SolveError> {
    at_level!(level,
        avx2: x86::closed_form_one_avx2(eigenvalue, s, gains, hemisphere),
        portable: one_pose(eigenvalue, s, gains, hemisphere),
    )
}

/// The one-lane kernel and the pose in `hemisphere` ([`Unsigned::pose`]), inlined into
/// each copy.
#[inline(always)]
fn one_pose(
    eigenvalue: EigenvalueChoice,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
) -> Result<Pose, SolveError> {
    let mut out = [Err(SolveError::ZeroSignal)];
    batch_kernel::solve_lanes::<1>(eigenvalue, core::slice::from_ref(s), gains, &mut out);
    match out[0] {
        Ok(u) => {
            let position_m = hemisphere.choose(u.pointing) * u.distance_m;
            Ok(Pose::new(position_m, u.sensor_from_transmitter))
        }
        Err(e) => Err(e),
    }
}

/// Four lanes at a time in the build's baseline instructions.
fn closed_form_portable(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    out: &mut [Result<Unsigned, SolveError>; LANES],
) {
    for (c, o) in chunk.chunks(4).zip(out.chunks_mut(4)) {
        batch_kernel::solve_lanes::<4>(eigenvalue, c, gains, o);
    }
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod x86 {
    use super::*;

    /// Four lanes in one AVX2 register, twice per [`LANES`] chunk; or, `eight` (on
    /// [`Level::Avx512`] machines), all eight at once in pairs of registers.
    #[target_feature(enable = "avx2")]
    pub(super) fn closed_form_avx2(
        eight: bool,
        eigenvalue: EigenvalueChoice,
        chunk: &[Matrix3<f64>],
        gains: &GainMatrix,
        out: &mut [Result<Unsigned, SolveError>; LANES],
    ) {
        if eight {
            batch_kernel::solve_lanes::<8>(eigenvalue, chunk, gains, out);
        } else {
            for (c, o) in chunk.chunks(4).zip(out.chunks_mut(4)) {
                batch_kernel::solve_lanes::<4>(eigenvalue, c, gains, o);
            }
        }
    }

    /// [`super::closed_form_poses`] as [`closed_form_avx2`] lays out the lanes.
    #[target_feature(enable = "avx2")]
    pub(super) fn closed_form_poses_avx2(
        eight: bool,
        eigenvalue: EigenvalueChoice,
        chunk: &[Matrix3<f64>],
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        out: &mut [Result<Pose, SolveError>; LANES],
    ) {
        if eight {
            batch_kernel::solve_poses::<8>(eigenvalue, chunk, gains, hemisphere, out);
        } else {
            for (c, o) in chunk.chunks(4).zip(out.chunks_mut(4)) {
                batch_kernel::solve_poses::<4>(eigenvalue, c, gains, hemisphere, o);
            }
        }
    }

    /// One lane, AVX2 (VEX) instructions.
    #[target_feature(enable = "avx2")]
    pub(super) fn closed_form_one_avx2(
        eigenvalue: EigenvalueChoice,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
    ) -> Result<Pose, SolveError> {
        one_pose(eigenvalue, s, gains, hemisphere)
    }
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod x86_finish {
    use super::*;

    /// The fused closed form and finish compiled for AVX2: four lanes at a time, or,
    /// `eight` (on [`Level::Avx512`] machines), eight in pairs of registers.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx2")]
    pub(super) fn solve_finish_avx2(
        eight: bool,
        eigenvalue: EigenvalueChoice,
        params: &crate::tracker::FinishParams,
        chunk: &[Matrix3<f64>],
        gains: &GainMatrix,
        starts: &mut [Result<Unsigned, SolveError>; LANES],
        out: &mut crate::PoseColumns<'_>,
        base: usize,
    ) -> u32 {
        if eight {
            crate::tracker::solve_finish_lanes::<8>(
                eigenvalue, params, chunk, gains, starts, out, base,
            )
        } else {
            solve_finish_by_four(eigenvalue, params, chunk, gains, starts, out, base)
        }
    }
}

/// The closed form of a chunk and its vector finish fused (tracker/finish_lanes.rs,
/// `solve_finish_lanes`) into the columns, at the best level of this machine: the
/// bits of the lanes left to the scalar finish, their kernel results in `starts`.
/// Four lanes at a time in both copies (eight at a time on [`Level::Avx512`] machines).
#[inline]
pub(crate) fn solve_finish_lanes(
    eigenvalue: EigenvalueChoice,
    params: &crate::tracker::FinishParams,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    starts: &mut [Result<Unsigned, SolveError>; LANES],
    out: &mut crate::PoseColumns<'_>,
    base: usize,
) -> u32 {
    solve_finish_lanes_at(
        detected(),
        eigenvalue,
        params,
        chunk,
        gains,
        starts,
        out,
        base,
    )
}

/// [`solve_finish_lanes`] at `level`, or at the portable level if this machine lacks
/// it.
#[inline]
#[allow(unsafe_code, clippy::too_many_arguments)]
pub(crate) fn solve_finish_lanes_at(
    level: Level,
    eigenvalue: EigenvalueChoice,
    params: &crate::tracker::FinishParams,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    starts: &mut [Result<Unsigned, SolveError>; LANES],
    out: &mut crate::PoseColumns<'_>,
    base: usize,
) -> u32 {
    let eight = level == Level::Avx512;
    at_level!(level,
        avx2: x86_finish::solve_finish_avx2(eight, eigenvalue, params, chunk, gains, starts, out, base),
        portable: solve_finish_by_four(eigenvalue, params, chunk, gains, starts, out, base),
    )
}

/// The fused closed form and finish four lanes at a time, inlined into each copy.
#[inline(always)]
fn solve_finish_by_four(
    eigenvalue: EigenvalueChoice,
    params: &crate::tracker::FinishParams,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    starts: &mut [Result<Unsigned, SolveError>; LANES],
    out: &mut crate::PoseColumns<'_>,
    base: usize,
) -> u32 {
    let mut scalar = 0;
    for (q, (c, s)) in chunk.chunks(4).zip(starts.chunks_mut(4)).enumerate() {
        let bits = crate::tracker::solve_finish_lanes::<4>(
            eigenvalue,
            params,
            c,
            gains,
            s,
            out,
            base + 4 * q,
        );
        scalar |= bits << (4 * q);
    }
    scalar
}

/// [`Refine::refine_from`](crate::Refine::refine_from) at the best level of this
/// machine (the refinement is one record at a time; AVX2's wider registers and VEX
/// forms serve its normal equations, `JᵀJ` as 36 sums side by side).
#[inline]
pub(crate) fn refine_from(
    refine: &crate::Refine,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &crate::Hemisphere,
    start: crate::Pose,
) -> crate::Refined {
    refine_from_at(detected(), refine, s, gains, hemisphere, start)
}

/// [`refine_from`] at `level`, or at the portable level if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn refine_from_at(
    level: Level,
    refine: &crate::Refine,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &crate::Hemisphere,
    start: crate::Pose,
) -> crate::Refined {
    at_level!(level,
        avx2: x86_refine::refine_from_avx2(refine, s, gains, hemisphere, start),
        portable: refine.refine_from_inline(s, gains, hemisphere, start),
    )
}

/// [`Refine::refine_std_from`](crate::Refine::refine_std_from) at the best level of
/// this machine.
#[inline]
pub(crate) fn refine_std_from(
    refine: &crate::Refine,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &crate::Hemisphere,
    start: crate::Pose,
) -> (crate::Pose, [f64; 3], [f64; 3]) {
    refine_std_from_at(detected(), refine, s, gains, hemisphere, start)
}

/// [`refine_std_from`] at `level`, or at the portable level if this machine lacks it.
#[inline]
#[allow(unsafe_code)]
pub(crate) fn refine_std_from_at(
    level: Level,
    refine: &crate::Refine,
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &crate::Hemisphere,
    start: crate::Pose,
) -> (crate::Pose, [f64; 3], [f64; 3]) {
    at_level!(level,
        avx2: x86_refine::refine_std_from_avx2(refine, s, gains, hemisphere, start),
        portable: refine.refine_std_from_inline(s, gains, hemisphere, start),
    )
}

#[cfg(all(feature = "std", target_arch = "x86_64"))]
mod x86_refine {
    use super::*;

    /// The refinement compiled for AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) fn refine_from_avx2(
        refine: &crate::Refine,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &crate::Hemisphere,
        start: crate::Pose,
    ) -> crate::Refined {
        refine.refine_from_inline(s, gains, hemisphere, start)
    }

    /// [`super::refine_std_from`] compiled for AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) fn refine_std_from_avx2(
        refine: &crate::Refine,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &crate::Hemisphere,
        start: crate::Pose,
    ) -> (crate::Pose, [f64; 3], [f64; 3]) {
        refine.refine_std_from_inline(s, gains, hemisphere, start)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ClosedForm, EulerAngles, Hemisphere, Pose, SphericalPosition, signal_matrix};
    use nalgebra::Vector3;
    use std::vec::Vec;

    fn closed_form_at(
        level: Level,
        eigenvalue: EigenvalueChoice,
        inputs: &[Matrix3<f64>],
    ) -> Vec<Result<Unsigned, SolveError>> {
        let gains = GainMatrix::paper_simulation();
        let mut all = Vec::new();
        for chunk in inputs.chunks(LANES) {
            let mut out = [Err(SolveError::ZeroSignal); LANES];
            closed_form_lanes_at(level, eigenvalue, chunk, &gains, &mut out);
            all.extend_from_slice(&out[..chunk.len()]);
        }
        all
    }

    /// Every dispatched copy (those this machine runs), eight, four or one lane at a
    /// time, gives the portable copy's results bit for bit, and the scalar reference
    /// solve's (`ClosedForm::solve_reference`), on noisy poses mixed with hostile
    /// records in every lane position.
    #[test]
    fn dispatched_copies_are_bit_identical() {
        let gains = GainMatrix::paper_simulation();
        let mut inputs = Vec::new();
        for k in 0..203 {
            let k = f64::from(k);
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(0.05 + 0.007 * k, -170.0 + 1.7 * k, 3.0 + 0.8 * k),
                EulerAngles::from_degrees(1.7 * k - 180.0, 0.87 * k - 88.0, 179.0 - 1.6 * k),
            );
            let s = signal_matrix(&gains, &truth).map_with_location(|r, c, v| {
                v * (1.0 + 1e-3 * (k * 7.1 + 3.0 * r as f64 + c as f64).sin())
            });
            inputs.push(s);
            if k as usize % 17 == 3 {
                let mut bad = s;
                bad[(2, 1)] = f64::NAN;
                inputs.extend([bad, Matrix3::zeros(), -s, s * 1e300, s * 1e-300]);
            }
            // Far from any dipole field: the closed-form projection does not apply
            // (or applies badly), the iterations on P take over.
            if k as usize % 5 == 1 {
                inputs.push(Matrix3::from_fn(|r, c| {
                    (k * 1.3 + 3.7 * r as f64 + 0.9 * c as f64).sin() * 10f64.powf(k % 3.0)
                }));
                let mut skewed = s;
                skewed[(0, 1)] += 0.6 * s[(0, 0)];
                skewed[(2, 2)] *= 3.0;
                inputs.push(skewed);
            }
        }
        // Noise-free records on the y and z axes: pointing vectors whose dot with the
        // x axis is ±0 (the hemisphere's boundary).
        for position_m in [
            Vector3::new(0.0, 0.3, 0.0),
            Vector3::new(0.0, -0.2, 0.0),
            Vector3::new(0.0, 0.0, 0.25),
            Vector3::new(0.0, 0.0, -0.4),
        ] {
            inputs.push(signal_matrix(
                &gains,
                &Pose::new(position_m, nalgebra::Rotation3::identity()),
            ));
        }
        let oblique = Hemisphere::new(Vector3::new(0.3, -1.0, 0.2)).unwrap();
        for eigenvalue in [EigenvalueChoice::Polished, EigenvalueChoice::Paper] {
            let portable = closed_form_at(Level::Portable, eigenvalue, &inputs);
            // The poses with the hemisphere chosen in the lanes, every level, are the
            // poses of the lanes' results.
            for h in [Hemisphere::PLUS_X, Hemisphere::MINUS_Z, oblique] {
                for level in [Level::Portable, Level::Avx2, Level::Avx512] {
                    let gains = GainMatrix::paper_simulation();
                    for (chunk, expected) in inputs.chunks(LANES).zip(portable.chunks(LANES)) {
                        let mut out = [Err(SolveError::ZeroSignal); LANES];
                        closed_form_poses_at(level, eigenvalue, chunk, &gains, &h, &mut out);
                        for (got, e) in out.iter().zip(expected) {
                            let want = e.map(|u| u.pose(&h));
                            assert_eq!(*got, want, "{level:?} {h:?}");
                            // Bit for bit (±0 included), not only equal.
                            if let (Ok(a), Ok(b)) = (got, want) {
                                let bits = |p: &Pose| {
                                    let m = p.sensor_from_transmitter.matrix();
                                    p.position_m
                                        .iter()
                                        .chain(m.iter())
                                        .map(|x| x.to_bits())
                                        .collect::<Vec<_>>()
                                };
                                assert_eq!(bits(a), bits(&b), "{level:?} {h:?}");
                            }
                        }
                    }
                }
            }
            let solver = ClosedForm { eigenvalue };
            for (p, s) in portable.iter().zip(&inputs) {
                let scalar = solver.solve_reference(s, &gains, &Hemisphere::PLUS_X);
                assert_eq!(p.map(|u| u.pose(&Hemisphere::PLUS_X)), scalar);
            }
            let avx2 = closed_form_at(Level::Avx2, eigenvalue, &inputs);
            assert_eq!(avx2, portable);
            // (The AVX2 copy where this machine lacks AVX-512.)
            let avx512 = closed_form_at(Level::Avx512, eigenvalue, &inputs);
            assert_eq!(avx512, portable);
            // One lane at a time (`ClosedForm::solve`), every level.
            for level in [Level::Portable, Level::Avx2, Level::Avx512] {
                for (p, s) in portable.iter().zip(&inputs) {
                    assert_eq!(
                        closed_form_one_at(level, eigenvalue, s, &gains, &Hemisphere::PLUS_X),
                        p.map(|u| u.pose(&Hemisphere::PLUS_X))
                    );
                }
            }
        }
    }

    /// The refinement's AVX2 copy gives the portable copy's poses, covariances and
    /// standard deviations bit for bit, on noisy poses from 5 cm to 1.5 m and hostile
    /// starts (a NaN signal, a zero matrix, a start far from the optimum).
    #[test]
    fn refine_copies_are_bit_identical() {
        let gains = GainMatrix::paper_simulation();
        let refine = crate::Refine::default();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for k in 0..300 {
            let k = f64::from(k);
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(0.05 + 0.005 * k, -170.0 + 1.1 * k, 3.0 + 0.6 * k),
                EulerAngles::from_degrees(1.2 * k - 180.0, 0.6 * k - 88.0, 179.0 - 1.1 * k),
            );
            let level = 1e-4 * 10f64.powf((k * 0.37) % 2.5);
            let s = signal_matrix(&gains, &truth).map_with_location(|r, c, v| {
                v * (1.0 + level * (k * 7.1 + 3.0 * r as f64 + c as f64).sin())
            });
            let far = Pose::new(truth.position_m * 1.7, truth.sensor_from_transmitter);
            let mut nan = s;
            nan[(1, 2)] = f64::NAN;
            for (s, start) in [
                (s, truth),
                (s, far),
                (nan, truth),
                (Matrix3::zeros(), truth),
            ] {
                let h = Hemisphere::PLUS_X;
                let [p, a] = [Level::Portable, Level::Avx2]
                    .map(|l| refine_from_at(l, &refine, &s, &gains, &h, start));
                assert_eq!(
                    bits(p.pose.position_m.as_slice()),
                    bits(a.pose.position_m.as_slice())
                );
                assert_eq!(
                    bits(p.pose.sensor_from_transmitter.matrix().as_slice()),
                    bits(a.pose.sensor_from_transmitter.matrix().as_slice())
                );
                assert_eq!(bits(p.covariance.as_slice()), bits(a.covariance.as_slice()));
                assert_eq!(p.iterations, a.iterations);
                assert_eq!(
                    [p.cost, p.cost_start].map(f64::to_bits),
                    [a.cost, a.cost_start].map(f64::to_bits)
                );
                let [(pp, pps, pas), (ap, aps, aas)] = [Level::Portable, Level::Avx2]
                    .map(|l| refine_std_from_at(l, &refine, &s, &gains, &h, start));
                assert_eq!(
                    bits(pp.position_m.as_slice()),
                    bits(ap.position_m.as_slice())
                );
                assert_eq!(bits(&pps), bits(&aps));
                assert_eq!(bits(&pas), bits(&aas));
                // The standard deviations are those of the full covariance.
                assert_eq!(bits(&pps), bits(&p.position_std_m()));
                assert_eq!(bits(&pas), bits(&p.attitude_std_rad()));
            }
        }
    }

    proptest::proptest! {
        /// `ClosedForm::solve` (one lane through the kernel, at this machine's level)
        /// is the scalar reference bit for bit, poses and errors, on random poses with
        /// random noise, distances from 1 mm to 100 m.
        #[test]
        fn solve_is_the_scalar_reference_bit_for_bit(
            r in -3.0f64..2.0, alpha in -180.0f64..180.0, beta in -90.0f64..90.0,
            yaw in -180.0f64..180.0, pitch in -90.0f64..90.0, roll in -180.0f64..180.0,
            noise in proptest::array::uniform9(-1e-2f64..1e-2),
            paper in proptest::bool::ANY,
        ) {
            let gains = GainMatrix::paper_simulation();
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(10f64.powf(r), alpha, beta),
                EulerAngles::from_degrees(yaw, pitch, roll),
            );
            let s = signal_matrix(&gains, &truth)
                .map_with_location(|row, col, v| v * (1.0 + noise[3 * row + col]));
            let solver = if paper { ClosedForm::paper() } else { ClosedForm::default() };
            proptest::prop_assert_eq!(
                solver.solve(&s, &gains, &Hemisphere::PLUS_X),
                solver.solve_reference(&s, &gains, &Hemisphere::PLUS_X)
            );
        }
    }
}
