//! Frequency-division multiplexing (FDM): every transmitter coil driven all the time,
//! coil `t` on its own carrier `F_t`, and the window a capture is cut into
//! (docs/design.md "Moving sensors").
//!
//! A window of `W` samples must hold a whole number of cycles of every carrier
//! (`W·F_t/fs ∈ ℕ`): then the carriers' cosines and sines are exactly orthogonal to each
//! other over the window, the drive repeats every `W` samples, and a window may start at
//! any sample (the demodulator turns each carrier's phase back to sample 0 of the
//! capture). Mains hum is rejected as in time-division framing: by the polynomial of
//! the least-squares detector over windows shorter than [`crate::demod::MAINS_MIN_WINDOW_S`]
//! (where a 50/60 Hz sinusoid is a slow drift) and by explicit 50/60 Hz terms over
//! longer ones; a carrier may not sit within [`MIN_CARRIER_HZ`] of DC.
//!
//! The default carriers, 9, 10 and 11 kHz at 100 kHz, are whole cycles of any window
//! that is a multiple of 100 samples (1 ms), next to the time-division carrier of 10 kHz.
//!
//! # Reference
//! Frequency multiplexing of the transmitter coils: e.g. the Anser EMT open tracker
//! (Jaeger et al., IEEE TBME 64 (2017)); orthogonality of whole-cycle sinusoids.

/// The default carriers, Hz: x, y, z.
pub const DEFAULT_CARRIERS_HZ: [f64; 3] = [9_000.0, 10_000.0, 11_000.0];

/// The lowest carrier accepted, Hz: well above the mains frequencies and the drift that
/// the detector's polynomial absorbs.
pub const MIN_CARRIER_HZ: f64 = 500.0;

/// Longest window searched for whole cycles (and accepted), samples.
pub const MAX_WINDOW_SAMPLES: usize = 1 << 20;

/// Why a frequency-division configuration was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FdmError {
    /// The sample rate is not a finite positive number.
    #[error("sample rate {sample_rate_hz} Hz must be finite and positive")]
    SampleRate {
        /// The rate given.
        sample_rate_hz: f64,
    },
    /// A carrier outside `[MIN_CARRIER_HZ, Nyquist)`.
    #[error(
        "--carriers-hz {f1},{f2},{f3}: carrier {carrier_hz} Hz must lie between {MIN_CARRIER_HZ} Hz and the Nyquist frequency {nyquist_hz} Hz"
    )]
    Carrier {
        /// Carriers given.
        f1: f64,
        /// Second.
        f2: f64,
        /// Third.
        f3: f64,
        /// The bad one.
        carrier_hz: f64,
        /// Half the sample rate.
        nyquist_hz: f64,
    },
    /// Two coils on the same carrier.
    #[error("--carriers-hz {f1},{f2},{f3}: the three carriers must differ")]
    Repeated {
        /// Carriers given.
        f1: f64,
        /// Second.
        f2: f64,
        /// Third.
        f3: f64,
    },
    /// A window longer than [`MAX_WINDOW_SAMPLES`] (it held whole cycles, and was
    /// refused as if it did not; `u64::MAX` overflowed the nearest window's product).
    #[error(
        "--window-samples {window_samples}: at most {MAX_WINDOW_SAMPLES} samples ({sample_rate_hz} Hz)"
    )]
    WindowTooLong {
        /// The window.
        window_samples: usize,
        /// Sample rate.
        sample_rate_hz: f64,
    },
    /// The window does not hold whole cycles of every carrier.
    #[error(
        "--carriers-hz {f1},{f2},{f3} at {sample_rate_hz} Hz: a window of {window_samples} samples holds {cycles} cycles of {carrier_hz} Hz; a window must hold whole cycles of every carrier ({nearest})"
    )]
    NotWholeCycles {
        /// Carriers given.
        f1: f64,
        /// Second.
        f2: f64,
        /// Third.
        f3: f64,
        /// Sample rate.
        sample_rate_hz: f64,
        /// The window.
        window_samples: usize,
        /// The carrier that does not fit.
        carrier_hz: f64,
        /// Its cycles in the window.
        cycles: f64,
        /// The nearest good window, as a sentence.
        nearest: NearestWindow,
    },
}

/// The nearest window holding whole cycles of every carrier (for error messages).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NearestWindow {
    /// The nearest good window, and the shortest.
    Samples {
        /// Nearest good window length.
        nearest: usize,
        /// Shortest good window length.
        shortest: usize,
    },
    /// No window up to [`MAX_WINDOW_SAMPLES`] holds whole cycles of all three.
    None,
}

impl core::fmt::Display for NearestWindow {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Samples { nearest, shortest } => write!(
                f,
                "nearest good window: {nearest} samples; every good window is a multiple of {shortest}"
            ),
            Self::None => write!(
                f,
                "no window up to {MAX_WINDOW_SAMPLES} samples holds whole cycles of all three: choose carriers that are multiples of fs/W for a short W"
            ),
        }
    }
}

/// How a frequency-division capture is cut into windows.
///
/// Coil `t` is driven with `A cos(2π F_t n/fs)` from sample `K` (`frame_offset_samples`)
/// on; window `k` (for the drive and the plant, a "frame") covers samples
/// `K + kW … K + (k+1)W − 1`. The demodulator may also slide windows of `W` samples by
/// any hop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FdmFraming {
    /// Sampling rate `fs`, Hz.
    pub sample_rate_hz: f64,
    /// Carriers `F_x, F_y, F_z`, Hz.
    pub carriers_hz: [f64; 3],
    /// Samples per window `W`.
    pub window_samples: usize,
    /// Samples before the drive starts (`K`).
    pub frame_offset_samples: u64,
}

impl Default for FdmFraming {
    /// 100 kHz, [`DEFAULT_CARRIERS_HZ`], 600-sample windows (6 ms: the measurement time
    /// of one default time-division frame), no offset.
    fn default() -> Self {
        Self {
            sample_rate_hz: 100_000.0,
            carriers_hz: DEFAULT_CARRIERS_HZ,
            window_samples: 600,
            frame_offset_samples: 0,
        }
    }
}

fn cycles(window: usize, f_hz: f64, fs: f64) -> f64 {
    window as f64 * f_hz / fs
}

fn whole(c: f64) -> bool {
    libm::fabs(c - libm::round(c)) <= 1e-9 * c.max(1.0) && c >= 0.5
}

impl FdmFraming {
    /// The carriers' phase advance per sample, `ω_t = 2πF_t/fs`.
    pub fn omega_rad_per_sample(&self) -> [f64; 3] {
        self.carriers_hz
            .map(|f| core::f64::consts::TAU * f / self.sample_rate_hz)
    }

    /// The shortest window holding whole cycles of every carrier, if one up to
    /// [`MAX_WINDOW_SAMPLES`] does.
    pub fn shortest_window(sample_rate_hz: f64, carriers_hz: [f64; 3]) -> Option<usize> {
        (1..=MAX_WINDOW_SAMPLES).find(|&w| {
            carriers_hz
                .iter()
                .all(|&f| whole(cycles(w, f, sample_rate_hz)))
        })
    }

    /// Start of window `k` (not sliding) in seconds: `(K + kW)/fs`.
    pub fn frame_start_s(&self, frame: u64) -> f64 {
        (self.frame_offset_samples as f64 + frame as f64 * self.window_samples as f64)
            / self.sample_rate_hz
    }

    /// Checks the sample rate, the carriers (distinct, in `[MIN_CARRIER_HZ, fs/2)`) and
    /// that a window holds whole cycles of each (to 1e-9 of a cycle); the error names
    /// the carriers and the nearest good window.
    pub fn validate(&self) -> Result<(), FdmError> {
        let fs = self.sample_rate_hz;
        if !(fs.is_finite() && fs > 0.0) {
            return Err(FdmError::SampleRate { sample_rate_hz: fs });
        }
        let [f1, f2, f3] = self.carriers_hz;
        let nyquist_hz = fs / 2.0;
        for &f in &self.carriers_hz {
            if !(f.is_finite() && f >= MIN_CARRIER_HZ && f < nyquist_hz) {
                return Err(FdmError::Carrier {
                    f1,
                    f2,
                    f3,
                    carrier_hz: f,
                    nyquist_hz,
                });
            }
        }
        if f1 == f2 || f1 == f3 || f2 == f3 {
            return Err(FdmError::Repeated { f1, f2, f3 });
        }
        let w = self.window_samples;
        if w > MAX_WINDOW_SAMPLES {
            return Err(FdmError::WindowTooLong {
                window_samples: w,
                sample_rate_hz: fs,
            });
        }
        for &f in &self.carriers_hz {
            let c = cycles(w, f, fs);
            if w == 0 || !whole(c) {
                let nearest = match Self::shortest_window(fs, self.carriers_hz) {
                    // Within 1..=MAX_WINDOW_SAMPLES: no overflow.
                    Some(s) => NearestWindow::Samples {
                        nearest: (libm::round(w as f64 / s as f64) as usize)
                            .clamp(1, MAX_WINDOW_SAMPLES / s)
                            * s,
                        shortest: s,
                    },
                    None => NearestWindow::None,
                };
                return Err(FdmError::NotWholeCycles {
                    f1,
                    f2,
                    f3,
                    sample_rate_hz: fs,
                    window_samples: w,
                    carrier_hz: f,
                    cycles: c,
                    nearest,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::string::ToString;

    /// Regression: `--window-samples 18446744073709551615` panicked (overflow of the
    /// nearest window), and a long window of whole cycles (10¹¹ samples) was refused as
    /// "not whole cycles"; both are now "at most MAX_WINDOW_SAMPLES".
    #[test]
    fn fdm_window_too_long_is_an_error_naming_the_limit_not_a_panic() {
        for w in [usize::MAX, 100_000_000_000, MAX_WINDOW_SAMPLES + 100] {
            let f = FdmFraming {
                window_samples: w,
                ..FdmFraming::default()
            };
            let e = f.validate().unwrap_err();
            assert!(matches!(e, FdmError::WindowTooLong { .. }), "{w}: {e:?}");
            let text = e.to_string();
            assert!(
                text.contains("--window-samples") && text.contains("at most 1048576"),
                "{text}"
            );
        }
        let longest = FdmFraming {
            window_samples: MAX_WINDOW_SAMPLES / 100 * 100,
            ..FdmFraming::default()
        };
        longest.validate().unwrap();
        // Near the limit, the nearest good window stays within it.
        let e = FdmFraming {
            window_samples: MAX_WINDOW_SAMPLES - 1,
            ..FdmFraming::default()
        }
        .validate()
        .unwrap_err();
        match e {
            FdmError::NotWholeCycles {
                nearest: NearestWindow::Samples { nearest, .. },
                ..
            } => assert!(
                nearest <= MAX_WINDOW_SAMPLES && nearest % 100 == 0,
                "{nearest}"
            ),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn default_carriers_give_a_one_millisecond_window() {
        let f = FdmFraming::default();
        f.validate().unwrap();
        assert_eq!(
            FdmFraming::shortest_window(100_000.0, DEFAULT_CARRIERS_HZ),
            Some(100)
        );
    }

    #[test]
    fn bad_carrier_sets_name_the_carriers_and_the_nearest_window() {
        let f = FdmFraming {
            carriers_hz: [9_000.0, 10_000.0, 10_700.0],
            window_samples: 600,
            ..FdmFraming::default()
        };
        let e = f.validate().unwrap_err().to_string();
        assert!(e.contains("9000,10000,10700"), "{e}");
        assert!(e.contains("nearest good window: 1000 samples"), "{e}");
        assert!(e.contains("multiple of 1000"), "{e}");
        let rep = FdmFraming {
            carriers_hz: [9_000.0, 9_000.0, 11_000.0],
            ..FdmFraming::default()
        };
        assert!(matches!(rep.validate(), Err(FdmError::Repeated { .. })));
        for bad in [0.0, 100.0, 50_000.0, f64::NAN] {
            let f = FdmFraming {
                carriers_hz: [bad, 10_000.0, 11_000.0],
                ..FdmFraming::default()
            };
            assert!(
                matches!(f.validate(), Err(FdmError::Carrier { .. })),
                "{bad}"
            );
        }
        let odd = FdmFraming {
            carriers_hz: [9_000.0, 10_000.0, 11_000.0],
            window_samples: 650,
            ..FdmFraming::default()
        };
        let e = odd.validate().unwrap_err().to_string();
        assert!(e.contains("nearest good window: 700 samples"), "{e}");
    }
}
