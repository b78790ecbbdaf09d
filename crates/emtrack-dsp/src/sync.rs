//! Frame lock from the data: the idle slot (every coil off) marks where a frame ends.
//!
//! A block of one frame's length (4 slots: x, y, z, idle) is reduced to its carrier
//! energy per sample position, `E[j] = Σ_c (x_c[j] − x_c[j−1])²` over the sync channels
//! (the reference channel, or the receivers; the first difference removes offsets and
//! mains hum), smoothed over half a carrier period (the ripple of `cos²`). The idle slot is the one long quiet run of `E` (below a
//! fraction of its mean; the block is read as circular, since the signal repeats from
//! frame to frame); the next frame starts where the quiet run ends, at the rising
//! edge of coil x. Every coil-on slot has energy (a dipole's column norms are within
//! a factor 2 of each other), so the quiet run is unique, and the slot order
//! x, y, z after it is what the drive wrote: a cyclic shift of the slots cannot be
//! mistaken for another order.

/// Fraction of the mean energy below which a position is quiet.
pub const QUIET_FRACTION: f64 = 0.02;

/// How a block was located.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeEstimate {
    /// Fractional position in the block of the rising edge that ends the quiet run (the
    /// start of coil x), in `[0, len)`.
    pub edge: f64,
    /// Length of the quiet run, samples.
    pub quiet_samples: usize,
}

/// Why no frame start was found in a block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SyncError {
    /// No carrier at all (a silent or disconnected input).
    #[error("no carrier on the sync channels")]
    Silent,
    /// No quiet run as long as a third of a slot.
    #[error("no idle slot found (longest quiet run {longest} samples, a slot is {slot_samples})")]
    NoIdleSlot {
        /// Longest quiet run.
        longest: usize,
        /// Slot length.
        slot_samples: usize,
    },
    /// More than one quiet run, or one much longer than a slot.
    #[error(
        "the quiet part of the frame is not one idle slot (runs of {longest} and {second} samples, a slot is {slot_samples})"
    )]
    Ambiguous {
        /// Longest quiet run.
        longest: usize,
        /// The next one.
        second: usize,
        /// Slot length.
        slot_samples: usize,
    },
}

/// The smoothed energy profile of a block: `out[j] = (1/P) Σ_{|i| ≤ P/2} E[(j+i) mod L]`
/// with `E[j] = Σ_{c ∈ channels} (x_c[j] − x_c[j−1])²` (`E[0] = E[1]`) and `P` =
/// `smooth` (odd).
pub fn energy_profile(
    block: &[f32],
    channels: usize,
    sync_channels: &[usize],
    smooth: usize,
    raw: &mut [f64],
    out: &mut [f64],
) {
    let len = out.len().min(raw.len()).min(block.len() / channels.max(1));
    let raw = &mut raw[..len];
    if len == 0 {
        return;
    }
    // The energy of the first difference: the carrier's is scaled by 4 sin²(ω/2) on
    // every channel alike, while DC offsets vanish and mains hum drops by
    // (sin(π f_h/fs) / sin(ω/2))² (−46 dB for 50 Hz against 10 kHz at 100 kHz).
    let first = &block[..channels];
    let mut prev: [f32; 8] = [0.0; 8];
    let few = sync_channels.len() <= 8;
    if few {
        for (p, &c) in prev.iter_mut().zip(sync_channels) {
            *p = first[c];
        }
    }
    match sync_channels {
        [c] => {
            let mut last = first[*c];
            for (e, x) in raw.iter_mut().zip(block.chunks_exact(channels)) {
                let v = (x[*c] - last) as f64;
                last = x[*c];
                *e = v * v;
            }
        }
        _ if few => {
            for (e, x) in raw.iter_mut().zip(block.chunks_exact(channels)) {
                let mut acc = 0.0;
                for (p, &c) in prev.iter_mut().zip(sync_channels) {
                    let v = (x[c] - *p) as f64;
                    *p = x[c];
                    acc += v * v;
                }
                *e = acc;
            }
        }
        _ => {
            for (j, e) in raw.iter_mut().enumerate() {
                let x = &block[j * channels..(j + 1) * channels];
                let before = if j == 0 {
                    x
                } else {
                    &block[(j - 1) * channels..j * channels]
                };
                *e = sync_channels
                    .iter()
                    .map(|&c| {
                        let v = (x[c] - before[c]) as f64;
                        v * v
                    })
                    .sum();
            }
        }
    }
    // The first sample has no predecessor in the block: its neighbour's value.
    if len > 1 {
        raw[0] = raw[1];
    }
    let half = smooth / 2;
    if len == 0 || 2 * half + 1 > len {
        out[..len].copy_from_slice(raw);
        return;
    }
    let p = (2 * half + 1) as f64;
    // A running sum over the circular window [j − half, j + half].
    let mut acc: f64 = raw[len - half..].iter().sum::<f64>() + raw[..=half].iter().sum::<f64>();
    let mut leave = len - half;
    for (enter, o) in (half + 1..).zip(out[..len].iter_mut()) {
        *o = acc / p;
        acc -= raw[leave];
        acc += raw[if enter >= len { enter - len } else { enter }];
        leave += 1;
        if leave == len {
            leave = 0;
        }
    }
}

/// Finds the idle slot's quiet run in a circular energy profile of one frame and the
/// rising edge after it. With `at_start` (the first block of a capture, where the
/// drive may not have begun: the output-to-input latency) a quiet run longer than a
/// slot is accepted too: its end is still where coil x starts.
pub fn locate_edge(
    profile: &[f64],
    slot_samples: usize,
    at_start: bool,
) -> Result<EdgeEstimate, SyncError> {
    let len = profile.len();
    let mean = profile.iter().sum::<f64>() / len.max(1) as f64;
    if !(mean > 0.0 && mean.is_finite()) {
        return Err(SyncError::Silent);
    }
    let threshold = QUIET_FRACTION * mean;
    let quiet = |j: usize| profile[if j >= len { j - len } else { j }] < threshold;
    // Start scanning just after a loud sample, so that no run wraps.
    let Some(loud) = (0..len).find(|&j| !quiet(j)) else {
        return Err(SyncError::Silent);
    };
    let (mut best, mut second, mut best_end) = (0usize, 0usize, 0usize);
    let mut run = 0usize;
    for k in 1..=len {
        let j = loud + k;
        if quiet(j) {
            run += 1;
        } else {
            if run > best {
                second = best;
                best = run;
                best_end = j % len;
            } else if run > second {
                second = run;
            }
            run = 0;
        }
    }
    if best < slot_samples / 3 {
        return Err(SyncError::NoIdleSlot {
            longest: best,
            slot_samples,
        });
    }
    if second > slot_samples / 4 || (best > slot_samples + slot_samples / 2 && !at_start) {
        return Err(SyncError::Ambiguous {
            longest: best,
            second,
            slot_samples,
        });
    }
    // Sub-sample: where the profile crosses the threshold between the last quiet
    // sample and the first loud one.
    let lo = profile[(best_end + len - 1) % len];
    let hi = profile[best_end];
    let frac = if hi > lo {
        ((threshold - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut edge = best_end as f64 - 1.0 + frac;
    if edge < 0.0 {
        edge += len as f64;
    }
    Ok(EdgeEstimate {
        edge,
        quiet_samples: best,
    })
}

/// Energy in the idle slot's detection window relative to the coil slots' windows of
/// a block that starts at a frame start: near 0 when the framing is right (noise
/// only), near 1 or more when a coil is on in the "idle" slot (a cyclic shift of the
/// slots, a lost lock).
pub fn idle_ratio(profile: &[f64], slot_samples: usize, settle_samples: usize) -> f64 {
    let n = slot_samples;
    let m = settle_samples;
    if profile.len() < 4 * n || m >= n {
        return f64::NAN;
    }
    let window = |t: usize| profile[t * n + m..(t + 1) * n].iter().sum::<f64>();
    let active = (window(0) + window(1) + window(2)) / 3.0;
    let idle = window(3);
    if active > 0.0 {
        idle / active
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Excitation, Framing, Gaussian, Plant};
    use alloc::vec;
    use alloc::vec::Vec;
    use nalgebra::Matrix3;

    #[test]
    fn energy_profile_is_the_circular_moving_average() {
        let block: Vec<f32> = (0..40 * 2)
            .map(|k| ((k * 7919) % 13) as f32 - 6.0)
            .collect();
        let (mut raw, mut out) = (vec![0.0; 40], vec![0.0; 40]);
        energy_profile(&block, 2, &[0, 1], 5, &mut raw, &mut out);
        let e = |k: usize| -> f64 {
            let k = k.max(1);
            (0..2)
                .map(|c| (block[2 * k + c] as f64 - block[2 * (k - 1) + c] as f64).powi(2))
                .sum()
        };
        for (j, o) in out.iter().enumerate() {
            let mut want = 0.0;
            for i in 0..5 {
                want += e((j + 40 + i - 2) % 40);
            }
            assert!((o - want / 5.0).abs() < 1e-9, "{j}");
        }
    }

    #[test]
    fn locates_coil_x_after_any_latency_and_detects_a_shifted_idle_slot() {
        let framing = Framing::default();
        let drive = Excitation::new(framing, true, 20, 1.0, 3, None).unwrap();
        let s = Matrix3::new(1.0, 0.5, 0.2, 0.3, 1.2, 0.4, 0.1, 0.6, 0.9) * 1e4;
        for latency in [0.0, 1.0, 123.4, 650.0, 799.0] {
            let plant = Plant {
                latency_samples: latency,
                noise_rms: 1.0,
                ..Plant::ideal(drive, 1e6)
            };
            // The second frame of the capture (the first may start in silence).
            let mut block = vec![0.0f64; 800 * 3];
            plant.fill(800, &s, &mut Gaussian::new(1), &mut block);
            let block: Vec<f32> = block.iter().map(|&v| v as f32).collect();
            let (mut raw, mut p) = (vec![0.0; 800], vec![0.0; 800]);
            energy_profile(&block, 3, &[0, 1, 2], 5, &mut raw, &mut p);
            let e = locate_edge(&p, 200, false).unwrap();
            // Coil x starts at 800 + latency − 800 = latency (mod 800) in the block; the
            // edge lies within the first samples of its ramp.
            let want = latency % 800.0;
            let mut d = e.edge - want;
            if d > 400.0 {
                d -= 800.0;
            }
            if d < -400.0 {
                d += 800.0;
            }
            assert!(
                (-3.0..=6.0).contains(&d),
                "latency {latency}: edge {} ({d})",
                e.edge
            );
            // Aligned on the frame start, the idle slot is quiet; one slot off, it is not.
            let shift = |k: usize| -> Vec<f64> { (0..800).map(|j| p[(j + k) % 800]).collect() };
            let start = want.round() as usize;
            assert!(idle_ratio(&shift(start), 200, 40) < 0.01);
            assert!(idle_ratio(&shift(start + 200), 200, 40) > 0.5);
        }
        assert_eq!(locate_edge(&[0.0; 800], 200, false), Err(SyncError::Silent));
    }
}
