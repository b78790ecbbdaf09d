//! Real hardware: receiver channels anywhere in the capture, a reference channel that
//! carries the transmitter current, per-channel and per-slot phase offsets, and the
//! quadrature left after the phase fit.

use alloc::vec::Vec;

use nalgebra::{Complex, Matrix3};

use crate::demod::{Sample, common_phase, resolve_sign};
use crate::{Demodulator, FrameError};

fn polar(r: f64, theta: f64) -> Complex<f64> {
    let (s, c) = libm::sincos(theta);
    Complex::new(r * c, r * s)
}

fn arg(c: Complex<f64>) -> f64 {
    libm::atan2(c.im, c.re)
}

fn abs(c: &Complex<f64>) -> f64 {
    libm::hypot(c.re, c.im)
}

/// The complex amplitudes of one frame: `z[r][t] = I − iQ = A e^{iφ}` for a carrier
/// `A cos(ωm + φ)` (m from the start of the slot), and the reference channel's `z_t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IqFrame {
    /// In-phase amplitudes `I[r][t]`.
    pub i: Matrix3<f64>,
    /// Quadrature amplitudes `Q[r][t]`.
    pub q: Matrix3<f64>,
    /// The reference channel's complex amplitude per slot.
    pub reference: Option<[Complex<f64>; 3]>,
    /// Receiver (and reference) samples at the clip level in the detection windows.
    pub clipped_samples: u32,
}

/// Phase offsets of the receiver channels (`a_r`) and of the transmitter slots
/// (`b_t`): slot `t` on receiver `r` carries `A cos(ωm + φ0 + a_r + b_t)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseCorrection {
    /// `a_r`, radians.
    pub receiver_rad: [f64; 3],
    /// `b_t`, radians.
    pub transmitter_rad: [f64; 3],
}

/// Why a frame's amplitudes could not be normalized by the reference channel.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// The reference channel carries (next to) no carrier in a slot.
    #[error(
        "the reference channel carries no transmitter current in slot {slot} (amplitude {amplitude:.3e}): is it connected?"
    )]
    NoCurrent {
        /// Slot 0, 1, 2 (transmitter x, y, z).
        slot: usize,
        /// Its amplitude.
        amplitude: f64,
    },
}

/// One demodulated frame with phases corrected and, with a reference channel, every
/// column normalized by its slot's current.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corrected {
    /// The signed signal matrix.
    pub s: Matrix3<f64>,
    /// The quadrature left after the common phase: the part of each amplitude at 90°
    /// to the carrier (eddy currents, an uncalibrated phase).
    pub s_quadrature: Matrix3<f64>,
    /// The common phase that was removed, radians.
    pub phase_rad: f64,
    /// Reference amplitudes `|z_t|` per slot (with a reference channel).
    pub reference_amplitude: Option<[f64; 3]>,
}

impl Demodulator {
    /// `I`, `Q` of receiver channels `map` (x, y, z) and of the `reference` channel
    /// over the first three slots of `frame` (which may be longer: an idle slot
    /// follows). `frame` holds `channels` interleaved values per sample.
    pub fn iq_mapped<T: Sample>(
        &self,
        frame: &[T],
        channels: usize,
        map: [usize; 3],
        reference: Option<usize>,
    ) -> Result<IqFrame, FrameError> {
        let n = self.framing().slot_samples;
        let m = self.framing().settle_samples;
        let needed = 3 * n * channels;
        if map.iter().chain(reference.iter()).any(|&c| c >= channels) {
            return Err(FrameError::Channels { channels });
        }
        if frame.len() < needed {
            return Err(FrameError::Length {
                expected: needed,
                got: frame.len(),
            });
        }
        let (wc, ws) = self.weights();
        let clip = self.clip_level();
        let mut i = Matrix3::zeros();
        let mut q = Matrix3::zeros();
        let mut zref = [Complex::new(0.0, 0.0); 3];
        let mut clipped = 0u32;
        for t in 0..3 {
            let start = (t * n + m) * channels;
            let window = &frame[start..start + wc.len() * channels];
            let mut acc = [0.0f64; 8];
            let mut peak = 0.0f64;
            match reference {
                Some(rc) => {
                    for ((x, &c), &s) in window.chunks_exact(channels).zip(wc).zip(ws) {
                        let (a, b, d) =
                            (x[map[0]].to_f64(), x[map[1]].to_f64(), x[map[2]].to_f64());
                        let v = x[rc].to_f64();
                        acc[0] += a * c;
                        acc[1] += b * c;
                        acc[2] += d * c;
                        acc[6] += v * c;
                        acc[3] += a * s;
                        acc[4] += b * s;
                        acc[5] += d * s;
                        acc[7] += v * s;
                        let p = libm::fabs(a)
                            .max(libm::fabs(b))
                            .max(libm::fabs(d))
                            .max(libm::fabs(v));
                        peak = peak.max(p);
                    }
                }
                None => {
                    for ((x, &c), &s) in window.chunks_exact(channels).zip(wc).zip(ws) {
                        let (a, b, d) =
                            (x[map[0]].to_f64(), x[map[1]].to_f64(), x[map[2]].to_f64());
                        acc[0] += a * c;
                        acc[1] += b * c;
                        acc[2] += d * c;
                        acc[3] += a * s;
                        acc[4] += b * s;
                        acc[5] += d * s;
                        let p = libm::fabs(a).max(libm::fabs(b)).max(libm::fabs(d));
                        peak = peak.max(p);
                    }
                }
            }
            if peak >= clip {
                for x in window.chunks_exact(channels) {
                    for &ch in map.iter().chain(reference.iter()) {
                        if libm::fabs(x[ch].to_f64()) >= clip {
                            clipped += 1;
                        }
                    }
                }
            }
            for r in 0..3 {
                i[(r, t)] = acc[r];
                q[(r, t)] = acc[3 + r];
            }
            zref[t] = Complex::new(acc[6], -acc[7]);
        }
        Ok(IqFrame {
            i,
            q,
            reference: reference.map(|_| zref),
            clipped_samples: clipped,
        })
    }
}

/// The complex amplitudes `z[r][t]` after the phase correction and the reference
/// normalization: `z' = V · z · e^{−i(a_r + b_t)} / z_ref,t` (without a reference,
/// `V / z_ref,t = 1`), `V` = `reference_scale` (the reference amplitude at nominal
/// current, so that `z'` keeps the units of an unnormalized capture). With a reference channel in series with the coils, its phase in
/// slot `t` is `φ0 + b_t` and its amplitude the current `I_t`, so `z'` is
/// `S[r][t] / I_t · e^{i(a_r − a_ref)}`: the carrier phase, the slot phases and the
/// current drift cancel, and what is left is the receiver's phase relative to the
/// reference channel.
///
/// # Reference
/// Ratiometric (reference-normalized) synchronous detection, e.g. Meade, "Lock-in
/// amplifiers: principles and applications" (1983), ch. 2; docs/reference.md §4.3.
pub fn normalized(
    iq: &IqFrame,
    correction: &PhaseCorrection,
    reference_scale: f64,
) -> Result<[[Complex<f64>; 3]; 3], ReferenceError> {
    let mut z = [[Complex::new(0.0, 0.0); 3]; 3];
    let mut scale = [Complex::new(1.0, 0.0); 3];
    if let Some(zr) = iq.reference {
        let biggest = zr.iter().map(abs).fold(0.0, f64::max);
        for (t, c) in zr.iter().enumerate() {
            let a = abs(c);
            if !a.is_finite() || a <= 1e-9 * biggest.max(f64::MIN_POSITIVE) || a < 1e-30 {
                return Err(ReferenceError::NoCurrent {
                    slot: t,
                    amplitude: a,
                });
            }
            scale[t] = c.inv() * reference_scale;
        }
    }
    for (r, row) in z.iter_mut().enumerate() {
        for (t, v) in row.iter_mut().enumerate() {
            let raw = Complex::new(iq.i[(r, t)], -iq.q[(r, t)]);
            let rot = polar(
                1.0,
                -(correction.receiver_rad[r] + correction.transmitter_rad[t]),
            );
            *v = raw * rot * scale[t];
        }
    }
    Ok(z)
}

/// A frame's signal matrix from its complex amplitudes: the common phase
/// ([`common_phase`]) and the global sign ([`resolve_sign`]), with the quadrature that
/// is left `q⊥ = I sin φ + Q cos φ` (zero for nine carriers of one phase).
pub fn corrected(
    iq: &IqFrame,
    correction: &PhaseCorrection,
    reference_scale: f64,
    gains_reciprocal: &Matrix3<f64>,
) -> Result<Corrected, ReferenceError> {
    let z = normalized(iq, correction, reference_scale)?;
    let i = Matrix3::from_fn(|r, t| z[r][t].re);
    let q = Matrix3::from_fn(|r, t| -z[r][t].im);
    let (s, phase) = common_phase(&i, &q);
    let (s, flipped) = resolve_sign(&s, gains_reciprocal);
    let phase_rad = if flipped {
        phase + core::f64::consts::PI
    } else {
        phase
    };
    let (sp, cp) = libm::sincos(phase_rad);
    let s_quadrature = i.zip_map(&q, |a, b| a * sp + b * cp);
    Ok(Corrected {
        s,
        s_quadrature,
        phase_rad,
        reference_amplitude: iq.reference.map(|zr| zr.map(|c| abs(&c))),
    })
}

/// What [`estimate_phases`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseFit {
    /// The offsets (`a_0 = b_0 = 0`: the common phase is not observable).
    pub correction: PhaseCorrection,
    /// RMS of the quadrature left after the fit, relative to the RMS amplitude.
    pub quadrature_rms: f64,
    /// Frames used.
    pub frames: usize,
}

/// Estimates the receiver phases `a_r` and slot phases `b_t` from the complex
/// amplitudes of frames at a fixed pose (or any poses: only phases are fitted), each
/// frame with its own common phase `φ_f`:
///
/// `z[r][t][f] = A[r][t][f] · e^{i(φ_f + a_r + b_t)}`, `A` real with either sign.
///
/// The sign of `A` is removed by doubling the angles (`w = z²`), and the phases are
/// found by alternating maximization of `Re Σ w · e^{−2i(φ_f + a_r + b_t)}` (each
/// update is closed form: half the argument of a weighted sum), with `a_0 = b_0 = 0`
/// fixed (the common phase absorbs them). Each phase is thus known modulo π and given
/// in `(−90°, 90°]`.
///
/// # Reference
/// Maximum-likelihood phase estimation of a sinusoid with a sign ambiguity by angle
/// doubling (the "squaring loop" of carrier recovery), e.g. Proakis & Salehi, Digital
/// Communications, §6.2; coordinate ascent (block relaxation) for the joint fit.
pub fn estimate_phases(frames: &[[[Complex<f64>; 3]; 3]]) -> Option<PhaseFit> {
    if frames.is_empty() {
        return None;
    }
    let w: Vec<[[Complex<f64>; 3]; 3]> = frames
        .iter()
        .map(|z| z.map(|row| row.map(|c| c * c)))
        .collect();
    let mut a = [0.0f64; 3];
    let mut b = [0.0f64; 3];
    let mut phi: Vec<f64> = alloc::vec![0.0; frames.len()];
    let e = |x: f64| polar(1.0, -2.0 * x);
    for _ in 0..100 {
        for (f, wf) in w.iter().enumerate() {
            let mut acc = Complex::new(0.0, 0.0);
            for r in 0..3 {
                for t in 0..3 {
                    acc += wf[r][t] * e(a[r] + b[t]);
                }
            }
            phi[f] = 0.5 * arg(acc);
        }
        let (old_a, old_b) = (a, b);
        for r in 1..3 {
            let mut acc = Complex::new(0.0, 0.0);
            for (f, wf) in w.iter().enumerate() {
                for t in 0..3 {
                    acc += wf[r][t] * e(phi[f] + b[t]);
                }
            }
            a[r] = 0.5 * arg(acc);
        }
        for t in 1..3 {
            let mut acc = Complex::new(0.0, 0.0);
            for (f, wf) in w.iter().enumerate() {
                for r in 0..3 {
                    acc += wf[r][t] * e(phi[f] + a[r]);
                }
            }
            b[t] = 0.5 * arg(acc);
        }
        let change = a
            .iter()
            .zip(&old_a)
            .chain(b.iter().zip(&old_b))
            .map(|(x, y)| libm::fabs(x - y))
            .fold(0.0, f64::max);
        if change < 1e-12 {
            break;
        }
    }
    if !a.iter().chain(&b).all(|v| v.is_finite()) {
        return None;
    }
    let wrap = |x: f64| {
        let h = core::f64::consts::FRAC_PI_2;
        let mut y = x;
        while y > h {
            y -= core::f64::consts::PI;
        }
        while y <= -h {
            y += core::f64::consts::PI;
        }
        y
    };
    let a = a.map(wrap);
    let b = b.map(wrap);
    let (mut quad, mut amp) = (0.0, 0.0);
    for (f, z) in frames.iter().enumerate() {
        for r in 0..3 {
            for t in 0..3 {
                let v = z[r][t] * polar(1.0, -(phi[f] + a[r] + b[t]));
                quad += v.im * v.im;
                amp += v.norm_sqr();
            }
        }
    }
    Some(PhaseFit {
        correction: PhaseCorrection {
            receiver_rad: a,
            transmitter_rad: b,
        },
        quadrature_rms: if amp > 0.0 {
            emtrack_core::math::sqrt(quad / amp)
        } else {
            f64::NAN
        },
        frames: frames.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Gaussian;

    #[test]
    fn estimate_phases_recovers_receiver_and_slot_phases_with_any_signs() {
        let a = [0.0, 0.17, 0.35];
        let b = [0.0, 0.09, -0.09];
        let mut rng = Gaussian::new(4);
        let frames: Vec<[[Complex<f64>; 3]; 3]> = (0..20)
            .map(|f| {
                let phi = 0.37 * f as f64;
                core::array::from_fn(|r| {
                    core::array::from_fn(|t| {
                        let amp =
                            if (r + t) % 3 == 0 { -1.0 } else { 1.0 } * (1.0 + rng.normal() * 0.1);
                        polar(amp, phi + a[r] + b[t])
                    })
                })
            })
            .collect();
        let fit = estimate_phases(&frames).unwrap();
        for k in 0..3 {
            assert!((fit.correction.receiver_rad[k] - a[k]).abs() < 1e-9);
            assert!((fit.correction.transmitter_rad[k] - b[k]).abs() < 1e-9);
        }
        assert!(fit.quadrature_rms < 1e-9);
        assert!(estimate_phases(&[]).is_none());
    }

    #[test]
    fn reference_normalization_cancels_current_and_slot_phase() {
        let iq = IqFrame {
            i: Matrix3::new(2.0, 4.0, 6.0, 1.0, 1.0, 1.0, 3.0, 3.0, 3.0),
            q: Matrix3::zeros(),
            reference: Some([polar(0.5, 0.0), polar(2.0, 0.0), polar(1.0, 0.0)]),
            clipped_samples: 0,
        };
        let z = normalized(&iq, &PhaseCorrection::default(), 1.0).unwrap();
        assert!((z[0][0].re - 4.0).abs() < 1e-12 && (z[0][1].re - 2.0).abs() < 1e-12);
        let dead = IqFrame {
            reference: Some([polar(1.0, 0.0), polar(0.0, 0.0), polar(1.0, 0.0)]),
            ..iq
        };
        assert!(matches!(
            normalized(&dead, &PhaseCorrection::default(), 1.0),
            Err(ReferenceError::NoCurrent { slot: 1, .. })
        ));
    }
}
