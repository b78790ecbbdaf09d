//! Time-division framing of a capture (docs/reference.md §4.7) and its validation.

/// Why a framing or detector configuration was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// The sample rate is not a finite positive number.
    #[error("sample rate {sample_rate_hz} Hz must be finite and positive")]
    SampleRate {
        /// The rate given.
        sample_rate_hz: f64,
    },
    /// The carrier is not strictly between 0 and the Nyquist frequency.
    #[error(
        "carrier {carrier_hz} Hz must lie strictly between 0 and the Nyquist frequency {nyquist_hz} Hz"
    )]
    Carrier {
        /// The carrier given.
        carrier_hz: f64,
        /// Half the sample rate.
        nyquist_hz: f64,
    },
    /// A slot does not hold an integer number of carrier cycles.
    #[error(
        "a slot of {slot_samples} samples holds {cycles} carrier cycles; it must hold a whole number (slot_samples · carrier_hz / sample_rate_hz)"
    )]
    NotIntegerCycles {
        /// Slot length.
        slot_samples: usize,
        /// Carrier cycles per slot.
        cycles: f64,
    },
    /// The settle samples leave too few samples in a slot for the detector.
    #[error(
        "slot of {slot_samples} samples with {settle_samples} settle samples leaves {window_samples} samples; the detector needs at least {needed}"
    )]
    WindowTooShort {
        /// Slot length.
        slot_samples: usize,
        /// Settle length.
        settle_samples: usize,
        /// What is left.
        window_samples: usize,
        /// What the detector needs.
        needed: usize,
    },
    /// The carrier cannot be told apart from the interference model over the window.
    #[error(
        "the carrier cannot be separated from the interference model over a {window_samples}-sample window (ill-conditioned fit)"
    )]
    IllConditioned {
        /// Window length.
        window_samples: usize,
    },
    /// A slot longer than [`MAX_SLOT_SAMPLES`].
    #[error("slot of {slot_samples} samples is longer than the maximum {max}")]
    SlotTooLong {
        /// Slot length.
        slot_samples: usize,
        /// [`MAX_SLOT_SAMPLES`].
        max: usize,
    },
    /// The polynomial degree of the interference model is above the supported maximum.
    #[error("polynomial degree {degree} of the interference model is above the maximum {max}")]
    PolynomialDegree {
        /// Requested degree.
        degree: u8,
        /// Largest supported degree.
        max: u8,
    },
}

/// Longest slot accepted, samples (about 168 s at 100 kHz): keeps every buffer size
/// representable.
pub const MAX_SLOT_SAMPLES: usize = 1 << 24;

/// How a capture is cut into frames (docs/reference.md §4.7): a frame is three slots (transmitter
/// x, y, z), each `slot_samples` long, starting `frame_offset_samples` into the
/// capture; the first `settle_samples` of each slot are transient and not used.
///
/// The defaults are emtrack's documented defaults, shared by `simulate --capture` and
/// `track`: 100 kHz sampling, 10 kHz carrier, 200-sample slots (2 ms, 20 carrier cycles,
/// so a frame is 6 ms and the pose rate 166.7 Hz), 40 settle samples, no offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Framing {
    /// Sampling rate `fs`, Hz.
    pub sample_rate_hz: f64,
    /// Carrier frequency `F`, Hz.
    pub carrier_hz: f64,
    /// Samples per slot `N`.
    pub slot_samples: usize,
    /// Transient samples at the start of each slot, not used (`M`).
    pub settle_samples: usize,
    /// Samples before the first frame (`K`).
    pub frame_offset_samples: u64,
}

impl Default for Framing {
    fn default() -> Self {
        Self {
            sample_rate_hz: 100_000.0,
            carrier_hz: 10_000.0,
            slot_samples: 200,
            settle_samples: 40,
            frame_offset_samples: 0,
        }
    }
}

impl Framing {
    /// Samples (per channel) in one frame: `3N`.
    pub fn frame_samples(&self) -> usize {
        self.slot_samples.saturating_mul(3)
    }

    /// Samples of a slot used by the detector: `N − M`.
    pub fn window_samples(&self) -> usize {
        self.slot_samples.saturating_sub(self.settle_samples)
    }

    /// Carrier cycles per slot, `N·F/fs`.
    pub fn cycles_per_slot(&self) -> f64 {
        self.slot_samples as f64 * self.carrier_hz / self.sample_rate_hz
    }

    /// The carrier's phase advance per sample, `ω = 2πF/fs` (radians).
    pub fn omega_rad_per_sample(&self) -> f64 {
        core::f64::consts::TAU * self.carrier_hz / self.sample_rate_hz
    }

    /// Start of frame `k` in seconds: `(K + 3Nk)/fs`.
    pub fn frame_start_s(&self, frame: u64) -> f64 {
        (self.frame_offset_samples as f64 + frame as f64 * self.frame_samples() as f64)
            / self.sample_rate_hz
    }

    /// Checks the sample rate, the carrier (below Nyquist) and that a slot holds a
    /// whole number of carrier cycles (to 1e-9 of a cycle).
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.slot_samples > MAX_SLOT_SAMPLES {
            return Err(ConfigError::SlotTooLong {
                slot_samples: self.slot_samples,
                max: MAX_SLOT_SAMPLES,
            });
        }
        let fs = self.sample_rate_hz;
        if !(fs.is_finite() && fs > 0.0) {
            return Err(ConfigError::SampleRate { sample_rate_hz: fs });
        }
        let nyquist_hz = fs / 2.0;
        let f = self.carrier_hz;
        if !(f.is_finite() && f > 0.0 && f < nyquist_hz) {
            return Err(ConfigError::Carrier {
                carrier_hz: f,
                nyquist_hz,
            });
        }
        let cycles = self.cycles_per_slot();
        if self.slot_samples == 0
            || libm::fabs(cycles - libm::round(cycles)) > 1e-9 * cycles.max(1.0)
            || cycles < 0.5
        {
            return Err(ConfigError::NotIntegerCycles {
                slot_samples: self.slot_samples,
                cycles,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        let f = Framing::default();
        f.validate().unwrap();
        assert_eq!(f.frame_samples(), 600);
        assert_eq!(f.window_samples(), 160);
        assert!((f.cycles_per_slot() - 20.0).abs() < 1e-12);
        assert!((f.frame_start_s(2) - 0.012).abs() < 1e-15);
    }

    #[test]
    fn refused_framings() {
        let bad = |f: Framing| f.validate().is_err();
        let d = Framing::default();
        assert!(bad(Framing {
            sample_rate_hz: 0.0,
            ..d
        }));
        assert!(bad(Framing {
            sample_rate_hz: f64::NAN,
            ..d
        }));
        assert!(bad(Framing {
            carrier_hz: 50_000.0,
            ..d
        }));
        assert!(bad(Framing {
            carrier_hz: -1.0,
            ..d
        }));
        assert!(bad(Framing {
            slot_samples: 205,
            ..d
        }));
        assert!(bad(Framing {
            slot_samples: 0,
            ..d
        }));
    }
}
