//! The raw chain for a moving sensor: a [`Trajectory`] through the plant
//! ([`Plant::render_moving`]) with a time- or frequency-division drive, demodulated per
//! frame, per slot or per (sliding) window, solved, and each pose stamped at the
//! centre of its measurement window, so its truth is `trajectory.pose_at(t_s)`.
//!
//! Same total drive power: time division drives one coil at a time at amplitude `A`
//! (power `A²/2`), frequency division all three at `A/√3` (power `3·A²/6 = A²/2`).
//!
//! # Reference
//! docs/design.md "Moving sensors" (the comparisons and their figures).

use emtrack_core::{CoilModel, GainMatrix, HemisphereMode, Pose, SolveError, Tracker, Uncertainty};
use emtrack_dsp::{
    Demodulator, Detector, Excitation, ExciteError, FdmDemodError, FdmDemodulator, FdmFraming,
    FdmSliding, Framing, Gaussian, Plant, SlotCorrection, SlotPoses,
};

use crate::motion::Trajectory;
use crate::signals::SignalError;
use crate::stats::ErrorStats;

/// How the coils share the receiver, and how often a pose comes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Multiplexing {
    /// Time division, a pose per frame (three slots).
    TdmFrame(Framing),
    /// Time division, a pose per slot from the latest three slots.
    TdmSlot(Framing, SlotCorrection),
    /// Frequency division, windows every `hop_samples`.
    Fdm {
        /// Carriers and window.
        fdm: FdmFraming,
        /// Samples between window starts (the window length for back-to-back windows).
        hop_samples: usize,
    },
}

/// A run of the chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovingChain {
    /// The transmitter–receiver gains (ideal dipole coils), also the tracker's.
    pub gains: GainMatrix,
    /// The drive and the pose rate.
    pub multiplexing: Multiplexing,
    /// Time-division coil amplitude `A` (peak, ≤ 1); frequency division uses `A/√3`.
    pub tdm_amplitude: f64,
    /// White noise per receiver sample, signal units.
    pub noise_rms: f64,
    /// 50 Hz hum amplitude per receiver, signal units.
    pub hum_amplitude: f64,
    /// Converter full scale, signal units.
    pub full_scale: f64,
    /// Noise seed.
    pub seed: u64,
    /// Capture length, seconds.
    pub duration_s: f64,
}

/// Why the chain could not run.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// The drive.
    #[error(transparent)]
    Excite(#[from] ExciteError),
    /// The time-division demodulator.
    #[error(transparent)]
    Config(#[from] emtrack_dsp::ConfigError),
    /// The frequency-division demodulator.
    #[error(transparent)]
    Fdm(#[from] FdmDemodError),
    /// A pose of the trajectory has no signals.
    #[error("trajectory at t = {t_s} s: {error}")]
    Signals {
        /// When.
        t_s: f64,
        /// Why.
        error: SignalError,
    },
    /// A window or frame buffer (not expected: the chain sizes them).
    #[error(transparent)]
    Frame(#[from] emtrack_dsp::FrameError),
    /// A hop of 0 samples.
    #[error("--hop-samples must be at least 1")]
    Hop,
}

/// One pose of the chain.
#[derive(Debug, Clone, Copy)]
pub struct StampedPose {
    /// The centre of its measurement window, seconds from the first sample.
    pub t_s: f64,
    /// The pose, or why not.
    pub pose: Result<Pose, SolveError>,
    /// The solver's one-sigma uncertainty of the pose (the refined method's), for the
    /// pose filters of the dynamic evaluation.
    pub uncertainty: Option<Uncertainty>,
}

/// Ramp of the drives, samples (inside the time-division settle samples).
const RAMP_SAMPLES: usize = 20;

impl MovingChain {
    /// Renders, demodulates and solves.
    pub fn run(&self, trajectory: &Trajectory) -> Result<Vec<StampedPose>, ChainError> {
        let model = CoilModel::ideal(self.gains);
        let (drive, fs) = match self.multiplexing {
            Multiplexing::TdmFrame(f) | Multiplexing::TdmSlot(f, _) => (
                Excitation::new(f, false, RAMP_SAMPLES, self.tdm_amplitude, 3, None)?,
                f.sample_rate_hz,
            ),
            Multiplexing::Fdm { fdm, .. } => (
                Excitation::fdm(fdm, RAMP_SAMPLES, self.tdm_amplitude / 3f64.sqrt(), 3)?,
                fdm.sample_rate_hz,
            ),
        };
        let plant = Plant {
            noise_rms: self.noise_rms,
            hum_amplitude: self.hum_amplitude,
            ..Plant::ideal(drive, self.full_scale)
        };
        let samples = (self.duration_s * fs).round().max(0.0) as u64;
        let mut cap: Vec<f32> = Vec::with_capacity(samples as usize * 3);
        plant.render_moving(
            samples,
            1,
            &mut |t_s| {
                trajectory
                    .signals_at(&model, &[], t_s)
                    .map_err(|error| ChainError::Signals { t_s, error })
            },
            &mut Gaussian::new(self.seed),
            &mut |p| {
                cap.extend(p.iter().map(|&v| v as f32));
                Ok(())
            },
        )?;
        let amplitude = drive.amplitude();
        let mut tracker = Tracker::new(self.gains, HemisphereMode::default());
        let mut solve = |t_s: f64, s: &emtrack_core::nalgebra::Matrix3<f64>| {
            let solved = tracker.solve(&(s / amplitude));
            StampedPose {
                t_s,
                uncertainty: solved.as_ref().ok().and_then(|x| x.uncertainty),
                pose: solved.map(|x| x.pose),
            }
        };
        let clip = self.full_scale * (1.0 - 1e-6);
        let mut out = Vec::new();
        match self.multiplexing {
            Multiplexing::TdmFrame(f) => {
                let demod = Demodulator::new(f, Detector::default())?
                    .with_gains(&self.gains)
                    .with_clip_level(clip);
                let start = f.frame_offset_samples as usize * 3;
                for (k, frame) in cap[start.min(cap.len())..]
                    .chunks_exact(demod.frame_len(3))
                    .enumerate()
                {
                    let d = demod.demodulate(frame, 3)?;
                    out.push(solve(frame_centre_s(&f, k as u64), &d.s));
                }
            }
            Multiplexing::TdmSlot(f, correction) => {
                let demod = Demodulator::new(f, Detector::default())?
                    .with_gains(&self.gains)
                    .with_clip_level(clip);
                let mut slots = SlotPoses::new(demod, false, correction);
                let start = f.frame_offset_samples as usize * 3;
                for (k, slot) in cap[start.min(cap.len())..]
                    .chunks_exact(f.slot_samples * 3)
                    .enumerate()
                {
                    if let Some(m) = slots.push(k as u64, slot, 3)? {
                        out.push(solve(m.t_s, &m.s));
                    }
                }
            }
            Multiplexing::Fdm { fdm, hop_samples } => {
                if hop_samples == 0 {
                    return Err(ChainError::Hop);
                }
                let demod = FdmDemodulator::new(fdm, Detector::default())?
                    .with_gains(&self.gains)
                    .with_clip_level(clip);
                let w = fdm.window_samples;
                // The first window starts after the drive's ramp.
                let first = fdm.frame_offset_samples as usize + RAMP_SAMPLES;
                // Overlapping windows from each hop's sub-block moments where the hop
                // divides the window and that is less work, the direct sums otherwise.
                let sliding = FdmSliding::pays_off(w, hop_samples)
                    .then(|| FdmSliding::new(&demod, hop_samples, 3, [0, 1, 2], None).ok())
                    .flatten();
                if let Some(mut sliding) = sliding {
                    let mut at = first;
                    while (at + hop_samples) * 3 <= cap.len() {
                        let block = &cap[at * 3..(at + hop_samples) * 3];
                        if let Some(d) = sliding.push_hop_demodulated(block, at as u64)? {
                            let start = (at + hop_samples - w) as u64;
                            out.push(solve(window_centre_s(start, w, fs), &d.s));
                        }
                        at += hop_samples;
                    }
                } else {
                    let mut at = first;
                    while (at + w) * 3 <= cap.len() {
                        let d = demod.demodulate(&cap[at * 3..(at + w) * 3], 3, at as u64)?;
                        out.push(solve(window_centre_s(at as u64, w, fs), &d.s));
                        at += hop_samples;
                    }
                }
            }
        }
        Ok(out)
    }
}

/// The centre of a time-division frame's measurement (from the first detection
/// sample of slot x to the last of slot z): `(K + 3Nk + (3N + M − 1)/2)/fs`.
pub fn frame_centre_s(f: &Framing, frame: u64) -> f64 {
    (f.frame_offset_samples as f64
        + frame as f64 * f.frame_samples() as f64
        + (3.0 * f.slot_samples as f64 + f.settle_samples as f64 - 1.0) / 2.0)
        / f.sample_rate_hz
}

/// The centre of a window of `w` samples from sample `start`: `(start + (w − 1)/2)/fs`.
pub fn window_centre_s(start: u64, w: usize, sample_rate_hz: f64) -> f64 {
    (start as f64 + (w as f64 - 1.0) / 2.0) / sample_rate_hz
}

/// Position (metres) and attitude (radians) errors of stamped poses against the
/// trajectory's truth at their stamps, and the poses that failed.
pub fn errors(poses: &[StampedPose], trajectory: &Trajectory) -> (ErrorStats, ErrorStats, usize) {
    let mut p = ErrorStats::default();
    let mut a = ErrorStats::default();
    let mut failed = 0;
    for s in poses {
        match &s.pose {
            Ok(pose) => {
                let truth = trajectory.pose_at(s.t_s);
                p.push((pose.position_m - truth.position_m).norm());
                a.push(pose.attitude_error_rad(&truth));
            }
            Err(_) => failed += 1,
        }
    }
    (p, a, failed)
}

#[cfg(test)]
#[path = "moving_chain_tests.rs"]
mod tests;
