//! Phase-sensitive detection of the carrier in each slot, the common carrier phase,
//! the global sign, and clipping.

use alloc::vec;
use alloc::vec::Vec;
use core::f64::consts::TAU;

use emtrack_core::GainMatrix;
use nalgebra::Matrix3;

use crate::{ConfigError, Framing};

/// Largest polynomial degree of the interference model.
pub const MAX_POLY_DEGREE: u8 = 3;

/// Mains frequencies modelled explicitly when the window is long enough.
pub const MAINS_HZ: [f64; 2] = [50.0, 60.0];

/// Explicit mains terms are added only when the window lasts at least this long:
/// over a shorter window a 50/60 Hz sinusoid is indistinguishable from the low-order
/// polynomial (which then removes it), and the extra columns would only make the fit
/// ill-conditioned.
pub const MAINS_MIN_WINDOW_S: f64 = 0.005;

/// How the carrier's amplitude is detected in a slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detector {
    /// The textbook lock-in: `I = (2/L) Σ x[n] cos(ωm)`, `Q = (2/L) Σ x[n] sin(ωm)` over
    /// the `L` samples after the settle samples. Kept as the reference that the
    /// interference tests must beat: a ramp or 50 Hz hum within the slot leaks into it.
    PlainLockIn,
    /// Least squares: the window is fitted by `a cos(ωm) + b sin(ωm)` plus a polynomial
    /// of degree `poly_degree` in time (and, if `mains` and the window lasts at least
    /// [`MAINS_MIN_WINDOW_S`], cos/sin terms at 50 and 60 Hz); `(I, Q) = (a, −b)`.
    LeastSquares {
        /// Degree of the polynomial drift model (0 to [`MAX_POLY_DEGREE`]).
        poly_degree: u8,
        /// Model 50 and 60 Hz explicitly on long windows.
        mains: bool,
    },
}

impl Default for Detector {
    /// Least squares with a quadratic drift model and mains terms on long windows.
    fn default() -> Self {
        Self::LeastSquares {
            poly_degree: 2,
            mains: true,
        }
    }
}

/// Why a frame could not be demodulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Fewer than three channels: the receiver has x, y and z.
    #[error("{channels} channels: the receiver needs 3 (x, y, z)")]
    Channels {
        /// Channels given.
        channels: usize,
    },
    /// The frame buffer does not hold exactly one frame.
    #[error("frame buffer holds {got} values, a frame is {expected}")]
    Length {
        /// `3 · slot_samples · channels`.
        expected: usize,
        /// Given.
        got: usize,
    },
}

/// A sample type the demodulator reads.
pub trait Sample: Copy {
    /// The value as `f64`.
    fn to_f64(self) -> f64;

    /// The lock-in sums of a 3-channel window (`lockin::slot3`): the hook through
    /// which `f32` windows reach the dispatched AVX2 copy. Not meant to be overridden.
    #[doc(hidden)]
    #[inline]
    fn lockin3(
        window: &[Self],
        wc: &[f64],
        ws: &[f64],
        wc3: &[f64],
        ws3: &[f64],
    ) -> ([f64; 3], [f64; 3], f64) {
        crate::lockin::slot3_kernel(window, wc, ws, wc3, ws3)
    }

    /// The moments of one channel of a sub-block (`fdm_kernel::moments_kernel`): the
    /// hook through which `f32` blocks reach the dispatched AVX2 copy. Not meant to be
    /// overridden.
    #[doc(hidden)]
    #[inline]
    fn fdm_moments(
        block: &[Self],
        channels: usize,
        lane: usize,
        q: &[f64],
    ) -> ([f64; crate::fdm_kernel::MOMENTS], f64) {
        crate::fdm_kernel::moments_kernel(block, channels, lane, q)
    }
}

impl Sample for f32 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }

    #[inline]
    fn lockin3(
        window: &[Self],
        wc: &[f64],
        ws: &[f64],
        wc3: &[f64],
        ws3: &[f64],
    ) -> ([f64; 3], [f64; 3], f64) {
        crate::dispatch::slot3_f32(window, wc, ws, wc3, ws3)
    }

    #[inline]
    fn fdm_moments(
        block: &[Self],
        channels: usize,
        lane: usize,
        q: &[f64],
    ) -> ([f64; crate::fdm_kernel::MOMENTS], f64) {
        crate::dispatch::fdm_moments_f32(block, channels, lane, q)
    }
}

impl Sample for f64 {
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}

/// One demodulated frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Demodulated {
    /// The signed signal matrix `S[r][t]` (sign resolved so that `det(S ⊘ G) ≥ 0`).
    pub s: Matrix3<f64>,
    /// The estimated carrier phase `φ0` (radians, in `(−π, π]`), relative to the start
    /// of each slot (so it absorbs `ωK` of the frame offset).
    pub phase_rad: f64,
    /// Receiver samples of the frame's detection windows at or beyond the clip level.
    pub clipped_samples: u32,
}

/// The per-configuration demodulator: the detector's weights are computed once, so the
/// work per slot is two dot products per channel; nothing is allocated per frame.
#[derive(Debug, Clone)]
pub struct Demodulator {
    framing: Framing,
    detector: Detector,
    w_cos: Vec<f64>,
    w_sin: Vec<f64>,
    /// The weights repeated per channel, for 3-channel frames (`lockin::slot3`).
    w_cos3: crate::aligned::Aligned64,
    w_sin3: crate::aligned::Aligned64,
    gains_reciprocal: Matrix3<f64>,
    clip_level: f64,
}

/// Modified Gram–Schmidt, applied twice: removes from `v` its components along the
/// orthonormal columns `q`.
pub(crate) fn orthogonalize(v: &mut [f64], q: &[Vec<f64>]) {
    for _ in 0..2 {
        for qj in q {
            let d: f64 = v.iter().zip(qj).map(|(a, b)| a * b).sum();
            for (a, b) in v.iter_mut().zip(qj) {
                *a -= d * b;
            }
        }
    }
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// An orthonormal basis of the interference model over an `l`-sample window: the
/// polynomial `1, τ, …, τ^degree` in `τ ∈ [−1, 1]` and, with `mains`, cos/sin at
/// [`MAINS_HZ`] (columns that add nothing new are dropped).
pub(crate) fn nuisance_basis(
    l: usize,
    poly_degree: u8,
    use_mains: bool,
    sample_rate_hz: f64,
) -> Vec<Vec<f64>> {
    let half = (l as f64 - 1.0) / 2.0;
    let mut nuisance: Vec<Vec<f64>> = Vec::new();
    for d in 0..=poly_degree as i32 {
        nuisance.push(
            (0..l)
                .map(|n| libm::pow((n as f64 - half) / half.max(1.0), d as f64))
                .collect(),
        );
    }
    if use_mains {
        for f in MAINS_HZ {
            let w = TAU * f / sample_rate_hz;
            nuisance.push((0..l).map(|n| libm::cos(w * n as f64)).collect());
            nuisance.push((0..l).map(|n| libm::sin(w * n as f64)).collect());
        }
    }
    let mut q: Vec<Vec<f64>> = Vec::new();
    for mut v in nuisance {
        let before = emtrack_core::math::sqrt(dot(&v, &v));
        orthogonalize(&mut v, &q);
        let after = emtrack_core::math::sqrt(dot(&v, &v));
        if after > 1e-9 * before && after > 0.0 {
            v.iter_mut().for_each(|x| *x /= after);
            q.push(v);
        }
    }
    q
}

impl Demodulator {
    /// Precomputes the detector for a framing.
    ///
    /// For [`Detector::LeastSquares`], with `c[n] = cos(ωm)`, `s[n] = sin(ωm)`,
    /// `m = M + n` the sample index within the slot and `Z` the nuisance columns
    /// (polynomial `1, τ, τ², …` in `τ ∈ [−1, 1]`, plus mains terms), the least-squares
    /// carrier coefficients are, by the Frisch–Waugh–Lovell theorem,
    ///
    /// `[a b]ᵀ = (C'ᵀC')⁻¹ C'ᵀ x`, `C' = (I − Z Z⁺)[c s]`,
    ///
    /// so the two rows of `(C'ᵀC')⁻¹C'ᵀ` are the weights: `a = Σ w_c[n] x[n]`,
    /// `b = Σ w_s[n] x[n]`. The weights are orthogonal to every nuisance column, so a
    /// constant, a ramp, a parabola (and 50/60 Hz on long windows) give exactly zero.
    ///
    /// # Reference
    /// Least-squares sinusoid fitting (IEEE Std 1057, four-parameter fit with a known
    /// frequency) with polynomial detrending; Frisch–Waugh–Lovell for the partialled-out
    /// regressors. docs/reference.md §4.7 for the framing.
    pub fn new(framing: Framing, detector: Detector) -> Result<Self, ConfigError> {
        framing.validate()?;
        let l = framing.window_samples();
        let omega = framing.omega_rad_per_sample();
        let m0 = framing.settle_samples as f64;
        let c: Vec<f64> = (0..l).map(|n| libm::cos(omega * (m0 + n as f64))).collect();
        let s: Vec<f64> = (0..l).map(|n| libm::sin(omega * (m0 + n as f64))).collect();
        let (w_cos, w_sin): (Vec<f64>, Vec<f64>) = match detector {
            Detector::PlainLockIn => {
                if l < 2 {
                    return Err(ConfigError::WindowTooShort {
                        slot_samples: framing.slot_samples,
                        settle_samples: framing.settle_samples,
                        window_samples: l,
                        needed: 2,
                    });
                }
                let k = 2.0 / l as f64;
                (
                    c.iter().map(|v| v * k).collect(),
                    s.iter().map(|v| v * k).collect(),
                )
            }
            Detector::LeastSquares { poly_degree, mains } => {
                if poly_degree > MAX_POLY_DEGREE {
                    return Err(ConfigError::PolynomialDegree {
                        degree: poly_degree,
                        max: MAX_POLY_DEGREE,
                    });
                }
                let window_s = l as f64 / framing.sample_rate_hz;
                let use_mains = mains && window_s >= MAINS_MIN_WINDOW_S;
                let columns = 2 + poly_degree as usize + 1 + if use_mains { 4 } else { 0 };
                let needed = columns + 2;
                if l < needed {
                    return Err(ConfigError::WindowTooShort {
                        slot_samples: framing.slot_samples,
                        settle_samples: framing.settle_samples,
                        window_samples: l,
                        needed,
                    });
                }
                let q = nuisance_basis(l, poly_degree, use_mains, framing.sample_rate_hz);
                let mut cp = c.clone();
                let mut sp = s.clone();
                orthogonalize(&mut cp, &q);
                orthogonalize(&mut sp, &q);
                let (a11, a12, a22) = (dot(&cp, &cp), dot(&cp, &sp), dot(&sp, &sp));
                let det = a11 * a22 - a12 * a12;
                let scale = dot(&c, &c) * dot(&s, &s);
                if det.is_nan() || det <= 1e-8 * scale {
                    return Err(ConfigError::IllConditioned { window_samples: l });
                }
                let (i11, i12, i22) = (a22 / det, -a12 / det, a11 / det);
                (
                    cp.iter().zip(&sp).map(|(x, y)| i11 * x + i12 * y).collect(),
                    cp.iter().zip(&sp).map(|(x, y)| i12 * x + i22 * y).collect(),
                )
            }
        };
        Ok(Self {
            framing,
            detector,
            w_cos3: crate::aligned::Aligned64::new(&crate::lockin::tripled(&w_cos)),
            w_sin3: crate::aligned::Aligned64::new(&crate::lockin::tripled(&w_sin)),
            w_cos,
            w_sin,
            gains_reciprocal: Matrix3::repeat(1.0),
            clip_level: f64::INFINITY,
        })
    }

    /// The same demodulator resolving the global sign with these gains
    /// (`det(S ⊘ G) > 0`); without, `det S > 0` (right for any gains close to rank one
    /// with positive factors, as every physical set is).
    pub fn with_gains(mut self, gains: &GainMatrix) -> Self {
        self.gains_reciprocal = *gains.reciprocal();
        self
    }

    /// The same demodulator counting samples with `|x| ≥ level` as clipped (in sample
    /// units; the default is no clip level).
    pub fn with_clip_level(mut self, level: f64) -> Self {
        self.clip_level = if level.is_nan() {
            f64::INFINITY
        } else {
            level.abs()
        };
        self
    }

    /// The clip level (sample units; infinite for none).
    pub fn clip_level(&self) -> f64 {
        self.clip_level
    }

    /// The reciprocal gains used for the global sign.
    pub fn gains_reciprocal(&self) -> &Matrix3<f64> {
        &self.gains_reciprocal
    }

    /// The framing.
    pub fn framing(&self) -> &Framing {
        &self.framing
    }

    /// The detector.
    pub fn detector(&self) -> Detector {
        self.detector
    }

    /// The weights `(w_c, w_s)` over the detection window (after the settle samples).
    pub fn weights(&self) -> (&[f64], &[f64]) {
        (&self.w_cos, &self.w_sin)
    }

    /// Values in one frame buffer of `channels` interleaved channels.
    pub fn frame_len(&self, channels: usize) -> usize {
        self.framing.frame_samples().saturating_mul(channels)
    }

    /// The in-phase and quadrature amplitudes `I[r][t]`, `Q[r][t]` of a frame, and the
    /// number of clipped samples in its detection windows. For a carrier
    /// `A cos(ωm + φ0)`, `I = A cos φ0`, `Q = −A sin φ0`.
    pub fn iq<T: Sample>(
        &self,
        frame: &[T],
        channels: usize,
    ) -> Result<(Matrix3<f64>, Matrix3<f64>, u32), FrameError> {
        if channels < 3 {
            return Err(FrameError::Channels { channels });
        }
        let expected = self.frame_len(channels);
        if frame.len() != expected {
            return Err(FrameError::Length {
                expected,
                got: frame.len(),
            });
        }
        let n = self.framing.slot_samples;
        let m = self.framing.settle_samples;
        let l = self.w_cos.len();
        let mut i = Matrix3::zeros();
        let mut q = Matrix3::zeros();
        let mut clipped = 0u32;
        for t in 0..3 {
            let start = (t * n + m) * channels;
            let window = &frame[start..start + l * channels];
            let (ci, cq, peak) = if channels == 3 {
                let (wc, ws) = (&self.w_cos, &self.w_sin);
                let (wc3, ws3) = (self.w_cos3.as_slice(), self.w_sin3.as_slice());
                crate::lockin::slot3(window, wc, ws, wc3, ws3)
            } else {
                crate::lockin::slot(window, channels, &self.w_cos, &self.w_sin)
            };
            if peak >= self.clip_level {
                clipped += count_clipped(window, channels, self.clip_level);
            }
            for r in 0..3 {
                i[(r, t)] = ci[r];
                q[(r, t)] = cq[r];
            }
        }
        Ok((i, q, clipped))
    }

    /// Demodulates one frame: the nine I/Q pairs, their common phase, the signed
    /// amplitudes with the global sign resolved, and the clipping count.
    pub fn demodulate<T: Sample>(
        &self,
        frame: &[T],
        channels: usize,
    ) -> Result<Demodulated, FrameError> {
        let (i, q, clipped_samples) = self.iq(frame, channels)?;
        let (s, phase_rad) = common_phase(&i, &q);
        let (s, flipped) = resolve_sign(&s, &self.gains_reciprocal);
        let phase_rad = if flipped {
            flipped_phase(phase_rad)
        } else {
            phase_rad
        };
        Ok(Demodulated {
            s,
            phase_rad,
            clipped_samples,
        })
    }
}

fn count_clipped<T: Sample>(window: &[T], channels: usize, level: f64) -> u32 {
    window
        .chunks_exact(channels)
        .map(|x| {
            x[..3]
                .iter()
                .filter(|v| libm::fabs(v.to_f64()) >= level)
                .count() as u32
        })
        .sum()
}

pub(crate) fn wrap_pi(a: f64) -> f64 {
    let w = libm::atan2(libm::sin(a), libm::cos(a));
    if w <= -core::f64::consts::PI {
        core::f64::consts::PI
    } else {
        w
    }
}

/// The phase of [`common_phase`] (in `[−π/2, π/2]`) after the sign flip of
/// [`resolve_sign`]: `φ + π` wrapped into `(−π, π]`, by one subtraction or addition
/// (exact where `wrap_pi(φ + π)` rounded `φ + π` and then went through atan2).
pub(crate) fn flipped_phase(phase_rad: f64) -> f64 {
    if phase_rad > 0.0 {
        phase_rad - core::f64::consts::PI
    } else {
        phase_rad + core::f64::consts::PI
    }
}

/// The signed amplitudes of nine I/Q pairs that share one unknown carrier phase.
///
/// With `I_k = A_k cos φ0`, `Q_k = −A_k sin φ0`, the points `(I_k, Q_k)` lie on a line
/// through the origin at angle `−φ0`. Its direction is the principal axis of the
/// scatter matrix `[ΣI² ΣIQ; ΣIQ ΣQ²]`, at angle `ϑ = ½ atan2(2ΣIQ, ΣI² − ΣQ²)`; the
/// amplitudes are the projections `A_k = I_k cos ϑ + Q_k sin ϑ` and `φ0 = −ϑ`. This is
/// the total-least-squares line, so noise in I and Q is treated alike. The result is
/// defined up to one global sign (`ϑ` and `ϑ + π`), which [`resolve_sign`] fixes.
///
/// # Reference
/// Principal component (orthogonal regression) of a 2-D point set through the origin;
/// docs/reference.md §4.7 for the signal form.
pub fn common_phase(i: &Matrix3<f64>, q: &Matrix3<f64>) -> (Matrix3<f64>, f64) {
    let sxx = i.iter().map(|v| v * v).sum::<f64>();
    let syy = q.iter().map(|v| v * v).sum::<f64>();
    let sxy = i.iter().zip(q.iter()).map(|(a, b)| a * b).sum::<f64>();
    let theta = 0.5 * libm::atan2(2.0 * sxy, sxx - syy);
    let (st, ct) = libm::sincos(theta);
    let s = i.zip_map(q, |a, b| a * ct + b * st);
    // ϑ ∈ [−π/2, π/2] (half an atan2, NaN aside), so −ϑ is already in (−π, π]:
    // exactly, where `wrap_pi`'s atan2(sin, cos) moved it by up to 2 ulp.
    (s, -theta)
}

/// Fixes the global sign of a signal matrix: a dipole field has
/// `det(S ⊘ G) = det(−P·M/R³) = −det P · det M / R⁹ = 2/R⁹ > 0` (det P = 1, det M = −2),
/// so `S` is negated when `det(S ∘ G⁻¹) < 0` (`G⁻¹` element-wise). Returns the matrix
/// and whether it was negated.
///
/// # Reference
/// The paper, eq. 6; docs/reference.md §4.7 (a sign flip of `S` shows up as `det P = −1`).
pub fn resolve_sign(s: &Matrix3<f64>, gains_reciprocal: &Matrix3<f64>) -> (Matrix3<f64>, bool) {
    let f = s.component_mul(gains_reciprocal);
    if f.determinant() < 0.0 {
        (-s, true)
    } else {
        (*s, false)
    }
}

/// A reusable frame buffer of the right size for a demodulator (allocated once).
pub fn frame_buffer<T: Sample + Default>(demod: &Demodulator, channels: usize) -> Vec<T> {
    vec![T::default(); demod.frame_len(channels)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    /// The common phase needs no wrapping: over every quadrant of the scatter
    /// matrix (2ΣIQ, ΣI² − ΣQ²), incl. the axes, −ϑ is in [−π/2, π/2] and equals the
    /// wrapped angle to 2 ulp; the flipped phase is `wrap_pi(φ + π)` to 1e-15 and in
    /// (−π, π] (φ = 0 gives π, the range's closed end).
    #[test]
    fn common_and_flipped_phases_are_in_range_without_atan2() {
        let mut next = crate::test_rng::uniform(0x2545_f491_4f6c_dd1du64);
        for k in 0..2000 {
            let (i, q) = if k < 4 {
                // On the axes: ΣIQ = 0 with ΣI² ≷ ΣQ², and ΣI² = ΣQ².
                let d = Matrix3::from_diagonal_element(1.0);
                [(d, d * 0.0), (d * 0.0, d), (d, d), (d, -d)][k]
            } else {
                (
                    Matrix3::from_fn(|_, _| next()),
                    Matrix3::from_fn(|_, _| next()),
                )
            };
            let (_, phase) = common_phase(&i, &q);
            assert!((-PI / 2.0..=PI / 2.0).contains(&phase), "{phase}");
            assert!(
                (wrap_pi(phase) - phase).abs() <= 2.0 * f64::EPSILON,
                "{phase}"
            );
            let flipped = flipped_phase(phase);
            assert!(flipped > -PI && flipped <= PI, "{flipped}");
            assert!((flipped - wrap_pi(phase + PI)).abs() <= 1e-15, "{phase}");
        }
        assert_eq!(flipped_phase(0.0), PI);
        assert_eq!(flipped_phase(-PI / 2.0), PI / 2.0);
        assert!(flipped_phase(f64::NAN).is_nan());
    }
}
