//! # emtrack-dsp
//!
//! The signal chain of emtrack (docs/reference.md §4.7), `no_std` (with `alloc` for the detector's
//! precomputed weights): raw receiver samples of a time-division capture in, signal
//! matrices out.
//!
//! A frame is three slots, transmitter x then y then z; in slot `t` receiver channel
//! `r` carries `S[r][t] · cos(2πF n/fs + φ0)` plus noise, mains hum and drift, with a
//! carrier phase `φ0` that the tracker does not know. Per slot and channel the
//! [`Demodulator`] fits the carrier's cosine and sine together with a low-order
//! polynomial (and, on long windows, 50/60 Hz terms) by least squares, with the
//! projection precomputed once per configuration; the nine `(I, Q)` pairs give the
//! common phase ([`common_phase`]) and the signed amplitudes, and the global sign is
//! fixed by `det(S ⊘ G) > 0` ([`resolve_sign`]). Samples at the clip level are counted.
//!
//! ```
//! use emtrack_core::{signal_matrix, EulerAngles, GainMatrix, Pose, SphericalPosition};
//! use emtrack_dsp::{Demodulator, Detector, Framing, Gaussian, Impairments, Synthesizer};
//!
//! let gains = GainMatrix::paper_simulation();
//! let truth = Pose::from_spherical_euler(
//!     SphericalPosition::from_degrees(0.30, 30.0, 45.0),
//!     EulerAngles::from_degrees(10.0, 30.0, 45.0),
//! );
//! let s = signal_matrix(&gains, &truth);
//! let framing = Framing::default();
//! let imp = Impairments { phase_rad: 2.0, ..Impairments::default() };
//! let mut synth = Synthesizer::new(framing, imp).unwrap();
//! let mut frame = vec![0.0f64; framing.frame_samples() * 3];
//! synth.frame(0, &s, 3, &mut Gaussian::new(1), &mut frame);
//! let demod = Demodulator::new(framing, Detector::default()).unwrap().with_gains(&gains);
//! let out = demod.demodulate(&frame, 3).unwrap();
//! assert!((out.s - s).norm() < 1e-9 * s.norm());
//! ```
#![no_std]
// `unsafe` only in `dispatch` (calls of `#[target_feature]` copies after detection).
#![deny(unsafe_code)]
#![warn(missing_docs)]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

mod aligned;
pub mod demod;
mod dispatch;
pub mod excite;
pub mod fdm;
pub mod fdm_demod;
mod fdm_kernel;
pub mod fdm_phase;
pub mod fdm_sliding;
pub mod framing;
mod lockin;
pub mod moving;
pub mod phase;
pub mod plant;
pub mod sensors;
pub mod slots;
pub mod sync;
pub mod synth;
#[cfg(test)]
mod test_rng;

pub use demod::{
    Demodulated, Demodulator, Detector, FrameError, Sample, common_phase, frame_buffer,
    resolve_sign,
};
pub use excite::{Excitation, ExciteError, Preset};
pub use fdm::{DEFAULT_CARRIERS_HZ, FdmError, FdmFraming};
pub use fdm_demod::{FdmDemodError, FdmDemodulated, FdmDemodulator};
pub use fdm_phase::{FdmCorrected, carrier_phases, fdm_corrected};
pub use fdm_sliding::{FdmSliding, SlidingError};
pub use framing::{ConfigError, Framing, MAX_SLOT_SAMPLES};
pub use phase::{
    Corrected, IqFrame, PhaseCorrection, PhaseFit, ReferenceError, corrected, estimate_phases,
    normalized,
};
pub use plant::Plant;
pub use sensors::{ChannelMapError, SensorSignal, check_channel_map, gather_channels};
pub use slots::{SlotCorrection, SlotIq, SlotMatrix, SlotPoses};
pub use sync::{EdgeEstimate, SyncError, energy_profile, idle_ratio, locate_edge};
pub use synth::{Gaussian, Impairments, Synthesizer};
