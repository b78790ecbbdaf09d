//! Whether a capture is cut into frames in the right places: a look at the first
//! frames (their detection windows and model residuals), and one hint on stderr when
//! nearly all of them are misframed.

use emtrack_core::nalgebra::Matrix3;
use emtrack_dsp::Framing;

/// Frames looked at before the framing is judged.
pub(super) const FRAMING_CHECK_FRAMES: u32 = 10;

/// Of those, this many bad frames (distorted or unsolvable) make the framing suspect.
pub(super) const FRAMING_CHECK_BAD: u32 = 9;

/// Looks at the first frames of a capture: when nearly all are distorted or cannot be
/// solved, the slots are most likely cut in the wrong places (slot length, offset,
/// channel count, a WAV header read as samples) rather than the field being wrong, and
/// the user gets one hint on stderr instead of a stream of "distorted" poses.
#[derive(Debug, Default)]
pub(super) struct FramingCheck {
    pub(super) seen: u32,
    pub(super) bad: u32,
    pub(super) done: bool,
}

impl FramingCheck {
    /// Whether frame `frame` should be judged.
    pub(super) fn wants(&self, frame: u64) -> bool {
        !self.done && frame < FRAMING_CHECK_MAX_FRAME
    }

    /// Counts a frame (`None`: a frame that says nothing about framing, such as a
    /// silent or clipped one); true when it is time to warn.
    pub(super) fn record(&mut self, bad: Option<bool>) -> bool {
        if self.done {
            return false;
        }
        if let Some(bad) = bad {
            self.seen += 1;
            self.bad += u32::from(bad);
        }
        if self.seen >= FRAMING_CHECK_FRAMES {
            self.done = true;
            return self.bad >= FRAMING_CHECK_BAD;
        }
        false
    }

    /// At the end of a short capture: true when every frame (at least 3) was bad.
    pub(super) fn finish(&mut self) -> bool {
        let warn = !self.done && self.seen >= 3 && self.bad == self.seen;
        self.done = true;
        warn
    }
}

/// A frame counts as misframed when more than this fraction of its windows' energy is
/// structured misfit (a window straddling a slot boundary gives 0.1 to 0.4; noise and
/// hum below 0.01)…
pub(super) const FRAMING_CHECK_STRUCTURED: f64 = 0.05;

/// …or when its relative residual exceeds this and this factor times what the
/// measured noise explains (slots in the wrong order, channels rotated: residuals of
/// 0.02 to 0.4 on noise-free data).
pub(super) const FRAMING_CHECK_RESIDUAL: f64 = 0.01;
pub(super) const FRAMING_CHECK_NOISE_FACTOR: f64 = 3.0;

/// Frames after which the check gives up waiting for frames it can judge (a silent or
/// clipped capture).
pub(super) const FRAMING_CHECK_MAX_FRAME: u64 = 100;

/// How well a frame's detection windows fit one steady carrier each.
#[derive(Debug, Clone, Copy)]
pub(super) struct WindowFit {
    /// Energy of the windows (about a straight line) that is neither the fitted
    /// carrier nor white noise, as a fraction of all of it: near 0 when every window
    /// holds one steady carrier, large when windows straddle a slot boundary (the
    /// misfit is then carrier-shaped, not white).
    pub(super) structured: f64,
    /// The relative residual that white noise of the measured level explains.
    pub(super) expected_residual: f64,
}

/// Fits each window with its carrier amplitudes `(I, Q)` and splits what is left
/// into white noise (estimated from sample-to-sample differences, which white noise
/// has at twice its power and a carrier-shaped misfit at a small fraction of it) and
/// the rest.
pub(super) fn window_fit(
    frame: &[f32],
    channels: usize,
    map: [usize; 3],
    f: &Framing,
    i: &Matrix3<f64>,
    q: &Matrix3<f64>,
) -> WindowFit {
    let (n, m) = (f.slot_samples, f.settle_samples);
    let l = n.saturating_sub(m);
    let omega = f.omega_rad_per_sample();
    let (mut explained, mut left, mut noise, mut amp2) = (0.0, 0.0, 0.0, 0.0);
    let mut r = vec![0.0; l];
    for t in 0..3 {
        for ch in 0..3 {
            let (a, b) = (i[(ch, t)], q[(ch, t)]);
            amp2 += a * a + b * b;
            for (k, rk) in r.iter_mut().enumerate() {
                let phase = omega * (m + k) as f64;
                let fit = a * phase.cos() + b * phase.sin();
                explained += fit * fit;
                *rk = frame[(t * n + m + k) * channels + map[ch]] as f64 - fit;
            }
            // Remove the window's line (offset and drift; slow hum is nearly one).
            let lf = l as f64;
            let kmean = (lf - 1.0) / 2.0;
            let rmean = r.iter().sum::<f64>() / lf;
            let skk: f64 = (0..l).map(|k| (k as f64 - kmean).powi(2)).sum();
            let skr: f64 = r
                .iter()
                .enumerate()
                .map(|(k, v)| (k as f64 - kmean) * (v - rmean))
                .sum();
            let slope = if skk > 0.0 { skr / skk } else { 0.0 };
            for (k, rk) in r.iter_mut().enumerate() {
                *rk -= rmean + slope * (k as f64 - kmean);
            }
            left += r.iter().map(|v| v * v).sum::<f64>();
            let d: f64 = r.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / 2.0;
            noise += if l > 1 { d * lf / (lf - 1.0) } else { 0.0 };
        }
    }
    let total = explained + left;
    if !(total > 0.0 && amp2 > 0.0) || l < 2 {
        return WindowFit {
            structured: 0.0,
            expected_residual: f64::INFINITY,
        };
    }
    let noise = noise.min(left);
    // Each amplitude's noise is σ·√(2/L) with σ² = noise / 9L; nine of them relative
    // to ‖S‖ = √(Σ A²).
    let sigma2 = noise / (9.0 * l as f64);
    WindowFit {
        structured: (left - noise).max(0.0) / total,
        expected_residual: 3.0 * (sigma2 * 2.0 / l as f64).sqrt() / amp2.sqrt(),
    }
}
