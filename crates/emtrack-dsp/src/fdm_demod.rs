//! Demodulation of frequency-division windows: each receiver channel correlated with
//! each coil's carrier over a window of whole cycles of every carrier, at any start
//! sample (so windows may overlap: a pose at any hop).

use alloc::vec::Vec;

use emtrack_core::GainMatrix;
use nalgebra::{Complex, Matrix3, SMatrix};

use crate::demod::{
    MAINS_MIN_WINDOW_S, MAX_POLY_DEGREE, dot, nuisance_basis, orthogonalize, wrap_pi,
};
use crate::{
    ConfigError, Detector, FdmError, FdmFraming, FrameError, IqFrame, Sample, resolve_sign,
};

/// Why a frequency-division demodulator could not be built.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FdmDemodError {
    /// The carriers and window.
    #[error(transparent)]
    Fdm(#[from] FdmError),
    /// The detector's configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// One demodulated window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FdmDemodulated {
    /// The signed signal matrix `S[r][t]` (column `t` from carrier `F_t`; global sign
    /// resolved so that `det(S ⊘ G) ≥ 0`).
    pub s: Matrix3<f64>,
    /// Each carrier's phase at sample 0 of the capture, radians in `(−π, π]`.
    pub phase_rad: [f64; 3],
    /// Receiver samples of the window at or beyond the clip level.
    pub clipped_samples: u32,
}

/// The per-configuration FDM demodulator: six weight vectors (cos and sin of each
/// carrier) computed once; per window 18 dot products in one pass
/// ([`crate::fdm_kernel`]), nothing allocated.
#[derive(Debug, Clone)]
pub struct FdmDemodulator {
    fdm: FdmFraming,
    detector: Detector,
    /// The six weight rows `w_c0, w_s0, w_c1, w_s1, w_c2, w_s2`, interleaved per
    /// sample (`w6[6m + k]`).
    w6: Vec<f64>,
    gains_reciprocal: Matrix3<f64>,
    clip_level: f64,
}

impl FdmDemodulator {
    /// Precomputes the detector for a window.
    ///
    /// With `c_t[m] = cos(ω_t m)`, `s_t[m] = sin(ω_t m)` and the nuisance columns `Z`
    /// of [`Detector::LeastSquares`] (polynomial, and 50/60 Hz on windows of at least
    /// [`MAINS_MIN_WINDOW_S`]) and the carriers' slopes `(m − m_c)/m_c·{cos, sin}(ω_t m)`
    /// (a coupling that changes linearly within the window, i.e. a moving sensor; fitted
    /// as nuisance, the amplitudes are the window centre's), the least-squares coefficients of all six carrier
    /// columns are `β = (C'ᵀC')⁻¹C'ᵀx`, `C' = (I − ZZ⁺)C` (Frisch–Waugh–Lovell), so the
    /// six rows of `(C'ᵀC')⁻¹C'ᵀ` are the weights. Over whole cycles of every carrier
    /// the carriers are orthogonal to each other, so another coil's carrier gives exactly
    /// zero, as does any polynomial (and mains) component. [`Detector::PlainLockIn`]
    /// is `(2/W)·cos`, `(2/W)·sin`.
    ///
    /// # Reference
    /// IEEE Std 1057 (sine fitting with known frequency), extended to three known
    /// frequencies; [`crate::Demodulator::new`] for the single-carrier form.
    pub fn new(fdm: FdmFraming, detector: Detector) -> Result<Self, FdmDemodError> {
        fdm.validate()?;
        let l = fdm.window_samples;
        let omega = fdm.omega_rad_per_sample();
        let cols: Vec<Vec<f64>> = (0..6)
            .map(|k| {
                let w = omega[k / 2];
                (0..l)
                    .map(|m| {
                        if k % 2 == 0 {
                            libm::cos(w * m as f64)
                        } else {
                            libm::sin(w * m as f64)
                        }
                    })
                    .collect()
            })
            .collect();
        let rows: Vec<Vec<f64>> = match detector {
            Detector::PlainLockIn => {
                let k = 2.0 / l as f64;
                cols.iter()
                    .map(|c| c.iter().map(|v| v * k).collect())
                    .collect()
            }
            Detector::LeastSquares { poly_degree, mains } => {
                if poly_degree > MAX_POLY_DEGREE {
                    return Err(ConfigError::PolynomialDegree {
                        degree: poly_degree,
                        max: MAX_POLY_DEGREE,
                    }
                    .into());
                }
                let use_mains = mains && l as f64 / fdm.sample_rate_hz >= MAINS_MIN_WINDOW_S;
                let needed = 12 + poly_degree as usize + 1 + if use_mains { 4 } else { 0 } + 2;
                if l < needed {
                    return Err(ConfigError::WindowTooShort {
                        slot_samples: l,
                        settle_samples: 0,
                        window_samples: l,
                        needed,
                    }
                    .into());
                }
                let mut q = nuisance_basis(l, poly_degree, use_mains, fdm.sample_rate_hz);
                // The carriers' slopes: a coil whose coupling changes linearly within
                // the window (a moving sensor) adds `(m − m_c)·cos(ω_u m)`, which is
                // not orthogonal to the other carriers' sines; fitted as nuisance, the
                // amplitudes are those at the window's centre.
                let half = (l as f64 - 1.0) / 2.0;
                for c in &cols {
                    let mut v: Vec<f64> = c
                        .iter()
                        .enumerate()
                        .map(|(m, x)| x * (m as f64 - half) / half.max(1.0))
                        .collect();
                    let before = emtrack_core::math::sqrt(dot(&v, &v));
                    orthogonalize(&mut v, &q);
                    let after = emtrack_core::math::sqrt(dot(&v, &v));
                    if after > 1e-9 * before && after > 0.0 {
                        v.iter_mut().for_each(|x| *x /= after);
                        q.push(v);
                    }
                }
                let cp: Vec<Vec<f64>> = cols
                    .iter()
                    .map(|c| {
                        let mut v = c.clone();
                        orthogonalize(&mut v, &q);
                        v
                    })
                    .collect();
                let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| dot(&cp[i], &cp[j]));
                let scale = dot(&cols[0], &cols[0]);
                let inv = a
                    .try_inverse()
                    .filter(|inv| {
                        let cond = a.norm() * inv.norm();
                        cond.is_finite() && cond < 1e8 && scale > 0.0
                    })
                    .ok_or(ConfigError::IllConditioned { window_samples: l })?;
                (0..6)
                    .map(|i| {
                        (0..l)
                            .map(|m| (0..6).map(|j| inv[(i, j)] * cp[j][m]).sum())
                            .collect()
                    })
                    .collect()
            }
        };
        let rows: [Vec<f64>; 6] = core::array::from_fn(|k| rows[k].clone());
        Ok(Self {
            fdm,
            detector,
            w6: crate::fdm_kernel::interleave(&rows),
            gains_reciprocal: Matrix3::repeat(1.0),
            clip_level: f64::INFINITY,
        })
    }

    /// The same demodulator resolving the global sign with these gains.
    pub fn with_gains(mut self, gains: &GainMatrix) -> Self {
        self.gains_reciprocal = *gains.reciprocal();
        self
    }

    /// The same demodulator counting samples with `|x| ≥ level` as clipped.
    pub fn with_clip_level(mut self, level: f64) -> Self {
        self.clip_level = if level.is_nan() {
            f64::INFINITY
        } else {
            level.abs()
        };
        self
    }

    /// The carriers and window.
    pub fn fdm(&self) -> &FdmFraming {
        &self.fdm
    }

    /// The detector.
    pub fn detector(&self) -> Detector {
        self.detector
    }

    /// Values in one window buffer of `channels` interleaved channels.
    pub fn window_len(&self, channels: usize) -> usize {
        self.fdm.window_samples.saturating_mul(channels)
    }

    /// `I[r][t]`, `Q[r][t]` of carrier `t` on receiver `r` over a window that starts at
    /// capture sample `start_sample`, turned back to sample 0 (for a carrier
    /// `A cos(ω_t n + φ)`, `I = A cos φ`, `Q = −A sin φ` wherever the window starts),
    /// and the clipped samples.
    pub fn iq<T: Sample>(
        &self,
        window: &[T],
        channels: usize,
        start_sample: u64,
    ) -> Result<(Matrix3<f64>, Matrix3<f64>, u32), FrameError> {
        let f = self.iq_mapped(window, channels, [0, 1, 2], None, start_sample)?;
        Ok((f.i, f.q, f.clipped_samples))
    }

    /// [`FdmDemodulator::iq`] of receiver channels `map` (x, y, z) and of the
    /// `reference` channel (the transmitter current: with a sense resistor common to
    /// the three coils, its component at carrier `t` is coil `t`'s current, so
    /// [`crate::normalized`] divides column `t` by it as it divides slot `t` in time
    /// division), as an [`IqFrame`] (`z = I − iQ`).
    pub fn iq_mapped<T: Sample>(
        &self,
        window: &[T],
        channels: usize,
        map: [usize; 3],
        reference: Option<usize>,
        start_sample: u64,
    ) -> Result<IqFrame, FrameError> {
        if channels < 3 || map.iter().chain(reference.iter()).any(|&c| c >= channels) {
            return Err(FrameError::Channels { channels });
        }
        let expected = self.window_len(channels);
        if window.len() != expected {
            return Err(FrameError::Length {
                expected,
                got: window.len(),
            });
        }
        let (sums, mut peak) = crate::fdm_kernel::sums(window, channels, map, &self.w6);
        let (i, q) = self.turned_back(&sums, start_sample);
        let zref = match reference {
            Some(rc) => {
                let (sums, p) = crate::fdm_kernel::sums(window, channels, [rc; 3], &self.w6);
                peak = peak.max(p);
                let (i, q) = self.turned_back(&sums, start_sample);
                Some(core::array::from_fn(|t| {
                    Complex::new(i[(0, t)], -q[(0, t)])
                }))
            }
            None => None,
        };
        let mut clipped = 0u32;
        if peak >= self.clip_level {
            for x in window.chunks_exact(channels) {
                clipped += map
                    .iter()
                    .chain(reference.iter())
                    .filter(|&&c| libm::fabs(x[c].to_f64()) >= self.clip_level)
                    .count() as u32;
            }
        }
        Ok(IqFrame {
            i,
            q,
            reference: zref,
            clipped_samples: clipped,
        })
    }

    /// The window's coefficients turned back to sample 0: the window repeats every W
    /// samples, so the start phase modulo W is exact.
    pub(crate) fn turned_back(
        &self,
        sums: &[[f64; 6]; 3],
        start_sample: u64,
    ) -> (Matrix3<f64>, Matrix3<f64>) {
        let n0 = (start_sample % self.fdm.window_samples as u64) as f64;
        let omega = self.fdm.omega_rad_per_sample();
        let mut i = Matrix3::zeros();
        let mut q = Matrix3::zeros();
        for t in 0..3 {
            let (sn, cs) = libm::sincos(omega[t] * n0);
            for r in 0..3 {
                // The fit a cos + b sin of A cos(ω_t m + ψ) has a = A cos ψ, b = −A sin ψ,
                // ψ = φ + ω_t n0: turned back by ω_t n0.
                let (i0, q0) = (sums[r][2 * t], sums[r][2 * t + 1]);
                i[(r, t)] = i0 * cs - q0 * sn;
                q[(r, t)] = i0 * sn + q0 * cs;
            }
        }
        (i, q)
    }

    /// Demodulates one window starting at capture sample `start_sample`: per carrier
    /// its own phase ([`crate::carrier_phases`]), then the global sign by
    /// `det(S ⊘ G) > 0`.
    pub fn demodulate<T: Sample>(
        &self,
        window: &[T],
        channels: usize,
        start_sample: u64,
    ) -> Result<FdmDemodulated, FrameError> {
        let (i, q, clipped_samples) = self.iq(window, channels, start_sample)?;
        Ok(self.demodulated(&i, &q, clipped_samples))
    }

    /// The per-carrier phases and the global sign of a window's `I`, `Q`.
    pub(crate) fn demodulated(
        &self,
        i: &Matrix3<f64>,
        q: &Matrix3<f64>,
        clipped_samples: u32,
    ) -> FdmDemodulated {
        let (s, theta) = crate::fdm_phase::carrier_phases(i, q);
        let (s, flipped) = resolve_sign(&s, &self.gains_reciprocal);
        let extra = if flipped { core::f64::consts::PI } else { 0.0 };
        FdmDemodulated {
            s,
            phase_rad: theta.map(|th| wrap_pi(-th + extra)),
            clipped_samples,
        }
    }

    /// Weight row `k` (`w_k[m]`, the window's samples in order).
    pub(crate) fn row(&self, k: usize) -> impl Iterator<Item = f64> + '_ {
        self.w6.iter().skip(k).step_by(6).copied()
    }

    /// The clip level (`∞` if none).
    pub(crate) fn clip_level(&self) -> f64 {
        self.clip_level
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Excitation, Gaussian, Plant};
    use alloc::vec;

    fn s0() -> Matrix3<f64> {
        // det > 0 with unit gains.
        Matrix3::new(2e3, 3e2, -1e2, 1e2, 1.5e3, 2e2, -2e2, 1e2, 1e3)
    }

    /// Noise-free windows at any start (overlapping) give back the matrix to 1e-9,
    /// with hum, drift, receiver phases and a latency of 3.7 samples.
    #[test]
    fn windows_at_any_start_give_back_the_matrix() {
        let fdm = FdmFraming::default();
        let drive = Excitation::fdm(fdm, 0, 1.0, 3).unwrap();
        let plant = Plant {
            hum_amplitude: 500.0,
            latency_samples: 3.7,
            receiver_phase_rad: [0.4; 3],
            ..Plant::ideal(drive, 1e9)
        };
        let mut cap = vec![0.0f64; 3 * 3000];
        plant.fill(0, &s0(), &mut Gaussian::new(1), &mut cap);
        let d = FdmDemodulator::new(fdm, Detector::default()).unwrap();
        let mut phases = None;
        for start in [100usize, 137, 1000, 2399] {
            let w = &cap[3 * start..3 * (start + 600)];
            let out = d.demodulate(w, 3, start as u64).unwrap();
            assert!(
                (out.s - s0()).norm() < 1e-9 * s0().norm(),
                "{start}: {}",
                out.s - s0()
            );
            let p = *phases.get_or_insert(out.phase_rad);
            for (a, b) in out.phase_rad.iter().zip(p) {
                assert!((a - b).abs() < 1e-9);
            }
        }
        let plain = FdmDemodulator::new(fdm, Detector::PlainLockIn).unwrap();
        let clean = Plant {
            hum_amplitude: 0.0,
            ..plant
        };
        clean.fill(0, &s0(), &mut Gaussian::new(1), &mut cap);
        let out = plain.demodulate(&cap[300..300 + 1800], 3, 100).unwrap();
        assert!((out.s - s0()).norm() < 1e-9 * s0().norm());
        assert!(matches!(
            d.demodulate(&cap[..5], 3, 0),
            Err(FrameError::Length { .. })
        ));
        assert!(matches!(
            d.demodulate(&cap[..1200], 2, 0),
            Err(FrameError::Channels { .. })
        ));
    }

    /// Hum of 50 Hz at 5× the signal leaks less than 1e-9 of it into the matrix with
    /// the least-squares detector (mains terms over the 6-ms window).
    #[test]
    fn hum_is_rejected() {
        let fdm = FdmFraming::default();
        let drive = Excitation::fdm(fdm, 0, 1.0, 3).unwrap();
        let plant = Plant {
            hum_amplitude: 1e4,
            ..Plant::ideal(drive, 1e9)
        };
        let mut cap = vec![0.0f64; 3 * 600];
        plant.fill(1234, &s0(), &mut Gaussian::new(1), &mut cap);
        let d = FdmDemodulator::new(fdm, Detector::default()).unwrap();
        let out = d.demodulate(&cap, 3, 1234).unwrap();
        assert!((out.s - s0()).norm() < 1e-9 * 1e4, "{}", out.s - s0());
        // A 1-ms window relies on the polynomial alone: still well below the hum.
        let short = FdmFraming {
            window_samples: 200,
            ..fdm
        };
        let d = FdmDemodulator::new(short, Detector::default()).unwrap();
        let out = d.demodulate(&cap[..600], 3, 1234).unwrap();
        assert!((out.s - s0()).norm() < 1e-2 * 1e4, "{}", out.s - s0());
    }
}
