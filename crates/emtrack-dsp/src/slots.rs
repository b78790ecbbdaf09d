//! A pose per slot in time division (`--pose-rate slot`): every slot gives a signal
//! matrix from the latest slot of each coil, with a moving-sensor correction that
//! brings the two older columns to the newest slot's instant.
//!
//! Column `t` of `S` is measured only in coil `t`'s slots, one frame (`T = S·N/fs`, `S`
//! slots per frame) apart. When slot `k` of coil `c` ends at time `t_k` (its detection
//! window's centre), the matrix at `t_k` takes column `c` as measured and, for every other
//! coil `u`, extrapolates its last two measurements `(t₁, q₁)`, `(t₂, q₂)` (I and Q
//! columns alike; the carrier phase is constant) linearly:
//!
//! `q_u(t_k) = q₂ + (q₂ − q₁)·(t_k − t₂)/(t₂ − t₁)`.
//!
//! The extrapolation spans at most two slots of a frame (`(t_k − t₂)/(t₂ − t₁) ≤ 2/3`),
//! so its error is second order in the motion over a frame, and it multiplies the noise
//! of an extrapolated column by at most `√((5/3)² + (2/3)²) ≈ 1.8`. Without the
//! correction ([`SlotCorrection::None`]) the matrix mixes three instants, as a frame's does.
//!
//! # Reference
//! Linear (first-order hold) extrapolation of sampled signals; docs/design.md "Moving
//! sensors" for the figures.

use nalgebra::Matrix3;

use crate::demod::{Demodulator, FrameError, Sample, common_phase, flipped_phase, resolve_sign};

/// How the older columns are brought to the newest slot's time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SlotCorrection {
    /// The latest column of each coil as measured.
    None,
    /// Linear extrapolation from each coil's last two slots (needs two frames).
    Linear,
}

/// One matrix of the latest three slots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotMatrix {
    /// The signed signal matrix at `t_s`.
    pub s: Matrix3<f64>,
    /// The common carrier phase, radians.
    pub phase_rad: f64,
    /// The centre of the newest slot's detection window, seconds from sample 0.
    pub t_s: f64,
    /// The absolute slot index (from the frame offset) of the newest slot.
    pub slot: u64,
    /// Clipped samples in the newest slot's detection window.
    pub clipped_samples: u32,
}

/// The amplitudes of the latest three slots before the phase and sign
/// ([`SlotPoses::push_iq`]; [`crate::corrected`] takes them on, with a phase
/// calibration).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotIq {
    /// In-phase and quadrature amplitudes, `I[r][t]`, `Q[r][t]` (older columns brought to `t_s`).
    pub iq: crate::IqFrame,
    /// The centre of the newest slot's detection window, seconds from sample 0.
    pub t_s: f64,
    /// The absolute slot index of the newest slot.
    pub slot: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Column {
    t_s: f64,
    i: [f64; 3],
    q: [f64; 3],
}

/// The per-slot combiner: feed it every slot of the capture in order.
#[derive(Debug, Clone)]
pub struct SlotPoses {
    demod: Demodulator,
    slots_per_frame: u64,
    correction: SlotCorrection,
    /// Per coil: the previous and the latest column.
    history: [[Option<Column>; 2]; 3],
    last_slot: Option<u64>,
}

impl SlotPoses {
    /// A combiner for a demodulator's framing, with `idle_slot` (4 slots per frame, the
    /// fourth ignored) and a correction.
    pub fn new(demod: Demodulator, idle_slot: bool, correction: SlotCorrection) -> Self {
        Self {
            demod,
            slots_per_frame: if idle_slot { 4 } else { 3 },
            correction,
            history: [[None; 2]; 3],
            last_slot: None,
        }
    }

    /// The demodulator.
    pub fn demodulator(&self) -> &Demodulator {
        &self.demod
    }

    /// The centre of slot `k`'s detection window, seconds:
    /// `(K + kN + M + (N − M − 1)/2)/fs`.
    pub fn slot_centre_s(&self, slot: u64) -> f64 {
        let f = self.demod.framing();
        (f.frame_offset_samples as f64
            + slot as f64 * f.slot_samples as f64
            + f.settle_samples as f64
            + (f.window_samples() as f64 - 1.0) / 2.0)
            / f.sample_rate_hz
    }

    /// Forgets every column (after a gap or a loss of lock).
    pub fn reset(&mut self) {
        self.history = [[None; 2]; 3];
        self.last_slot = None;
    }

    /// Takes slot `slot` (absolute index from the frame offset; its coil is
    /// `slot mod S`), `slot_samples × channels` interleaved values. A slot that does not
    /// follow the previous one resets the history. Returns the matrix at the slot's
    /// centre once every coil has enough history (one slot each without the
    /// correction, two with it); `None` for the idle slot and before that.
    pub fn push<T: Sample>(
        &mut self,
        slot: u64,
        samples: &[T],
        channels: usize,
    ) -> Result<Option<SlotMatrix>, FrameError> {
        let Some(m) = self.push_iq(slot, samples, channels)? else {
            return Ok(None);
        };
        let (s, phase) = common_phase(&m.iq.i, &m.iq.q);
        let (s, flipped) = resolve_sign(&s, self.demod.gains_reciprocal());
        Ok(Some(SlotMatrix {
            s,
            phase_rad: if flipped { flipped_phase(phase) } else { phase },
            t_s: m.t_s,
            slot,
            clipped_samples: m.iq.clipped_samples,
        }))
    }

    /// [`SlotPoses::push`] before the common phase and the sign: the amplitudes.
    pub fn push_iq<T: Sample>(
        &mut self,
        slot: u64,
        samples: &[T],
        channels: usize,
    ) -> Result<Option<SlotIq>, FrameError> {
        if channels < 3 {
            return Err(FrameError::Channels { channels });
        }
        let f = *self.demod.framing();
        let expected = f.slot_samples * channels;
        if samples.len() != expected {
            return Err(FrameError::Length {
                expected,
                got: samples.len(),
            });
        }
        if self.last_slot.is_some_and(|l| l + 1 != slot) {
            self.reset();
        }
        self.last_slot = Some(slot);
        let coil = (slot % self.slots_per_frame) as usize;
        if coil > 2 {
            return Ok(None);
        }
        let (wc, ws) = self.demod.weights();
        let m = f.settle_samples;
        let window = &samples[m * channels..];
        let (i, q, peak) = crate::lockin::slot(window, channels, wc, ws);
        let level = self.demod.clip_level();
        let clipped_samples = if peak >= level {
            window
                .chunks_exact(channels)
                .map(|x| {
                    x[..3]
                        .iter()
                        .filter(|v| libm::fabs(v.to_f64()) >= level)
                        .count() as u32
                })
                .sum()
        } else {
            0
        };
        let t_s = self.slot_centre_s(slot);
        let h = &mut self.history[coil];
        h[0] = h[1];
        h[1] = Some(Column { t_s, i, q });
        let mut im = Matrix3::zeros();
        let mut qm = Matrix3::zeros();
        for (u, h) in self.history.iter().enumerate() {
            let Some(latest) = h[1] else {
                return Ok(None);
            };
            let (ci, cq) = match (self.correction, h[0]) {
                (SlotCorrection::None, _) => (latest.i, latest.q),
                _ if u == coil => (latest.i, latest.q),
                (SlotCorrection::Linear, None) => return Ok(None),
                (SlotCorrection::Linear, Some(prev)) => {
                    let a = (t_s - latest.t_s) / (latest.t_s - prev.t_s);
                    (
                        core::array::from_fn(|r| latest.i[r] + (latest.i[r] - prev.i[r]) * a),
                        core::array::from_fn(|r| latest.q[r] + (latest.q[r] - prev.q[r]) * a),
                    )
                }
            };
            for r in 0..3 {
                im[(r, u)] = ci[r];
                qm[(r, u)] = cq[r];
            }
        }
        Ok(Some(SlotIq {
            iq: crate::IqFrame {
                i: im,
                q: qm,
                reference: None,
                clipped_samples,
            },
            t_s,
            slot,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Detector, Excitation, Framing, Gaussian, Plant};
    use alloc::vec;
    use alloc::vec::Vec;

    /// A matrix that changes linearly in time is exact at every slot with the linear
    /// correction (to rounding), and mixes instants without it.
    #[test]
    fn linear_motion_is_exact_with_the_correction() {
        let framing = Framing::default();
        let drive = Excitation::new(framing, false, 20, 1.0, 3, None).unwrap();
        let plant = Plant::ideal(drive, 1e9);
        let s0 = Matrix3::new(2e3, 3e2, -1e2, 1e2, 1.5e3, 2e2, -2e2, 1e2, 1e3);
        let ds = Matrix3::new(1e4, -2e3, 3e3, 4e3, 1e4, -1e3, 2e3, 1e3, -5e3);
        let s_at = |t: f64| s0 + ds * t;
        let slots = 30usize;
        let mut cap: Vec<f64> = Vec::new();
        plant
            .render_moving::<()>(
                (slots * 200) as u64,
                1,
                &mut |t| Ok(s_at(t)),
                &mut Gaussian::new(1),
                &mut |p| {
                    cap.extend_from_slice(p);
                    Ok(())
                },
            )
            .unwrap();
        let demod = Demodulator::new(framing, Detector::default()).unwrap();
        for (correction, first) in [(SlotCorrection::Linear, 5u64), (SlotCorrection::None, 2)] {
            let mut sp = SlotPoses::new(demod.clone(), false, correction);
            let mut got = vec![];
            for k in 0..slots {
                let out = sp.push(k as u64, &cap[k * 600..(k + 1) * 600], 3).unwrap();
                if let Some(m) = out {
                    got.push(m);
                }
            }
            assert_eq!(got[0].slot, first);
            assert_eq!(got.len(), slots - first as usize);
            for m in &got {
                let want = s_at(m.t_s);
                let err = (m.s - want).norm() / want.norm();
                // With the correction, what is left is the detector's response to an
                // amplitude that changes within the window (2.8e-5 here); without, the
                // columns' instants differ by up to two slots (~1e-2).
                if correction == SlotCorrection::Linear {
                    assert!(err < 5e-5, "slot {}: {err}", m.slot);
                } else {
                    assert!(err > 1e-3, "slot {}: {err}", m.slot);
                }
            }
        }
        // A gap resets the history.
        let mut sp = SlotPoses::new(demod, false, SlotCorrection::None);
        for k in 0..3u64 {
            sp.push(k, &cap[..600], 3).unwrap();
        }
        assert!(sp.push(7, &cap[..600], 3).unwrap().is_none());
    }
}
