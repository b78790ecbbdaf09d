//! `--multiplex tdm|fdm`, `--carriers-hz F1,F2,F3` and `--window-samples W`
//! (docs/reference.md §4.9; SPEC §8).

use emtrack_dsp::{FdmFraming, SlotCorrection};
use emtrack_stream::source::capture::{FdmConfig, PoseRate, carriers_of};

use crate::cli_args::UsageError;

/// How the transmitter coils share the receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Multiplex {
    /// Time division: one coil at a time, three slots per frame.
    #[default]
    Tdm,
    /// Frequency division: every coil all the time, each on its own carrier.
    Fdm,
}

/// The multiplexing flags.
#[derive(clap::Args, Debug, Clone)]
pub struct MultiplexArgs {
    /// tdm (one coil per slot) or fdm (all coils at once, one carrier each:
    /// --carriers-hz, --window-samples).
    #[arg(long, value_enum, default_value_t = Multiplex::Tdm)]
    pub multiplex: Multiplex,
    /// The three FDM carriers, Hz (coil x, y, z; default 9000,10000,11000: whole cycles
    /// of every multiple of 100 samples at 100 kHz).
    #[arg(long, value_name = "F1,F2,F3", value_delimiter = ',')]
    pub carriers_hz: Option<Vec<f64>>,
    /// FDM window, samples (default: a TDM frame, 3 × --slot-samples); must hold whole
    /// cycles of every carrier.
    #[arg(long, value_name = "W")]
    pub window_samples: Option<usize>,
}

impl MultiplexArgs {
    /// `--carriers-hz` (three values) or the default carriers.
    pub fn carriers(&self) -> Result<[f64; 3], UsageError> {
        carriers_of(self.carriers_hz.as_deref()).map_err(|e| UsageError(e.to_string()))
    }

    /// The FDM configuration (`None` for time division), checked: a bad carrier set is
    /// a usage error naming the carriers and the nearest good window.
    pub fn fdm(
        &self,
        sample_rate_hz: f64,
        slot_samples: usize,
        frame_offset_samples: u64,
    ) -> Result<Option<FdmFraming>, UsageError> {
        if self.multiplex == Multiplex::Tdm {
            if self.carriers_hz.is_some() || self.window_samples.is_some() {
                return Err(UsageError(
                    "--carriers-hz and --window-samples apply with --multiplex fdm".into(),
                ));
            }
            return Ok(None);
        }
        let carriers_hz = self.carriers()?;
        let fdm = FdmFraming {
            sample_rate_hz,
            carriers_hz,
            window_samples: self
                .window_samples
                .unwrap_or(slot_samples.saturating_mul(3)),
            frame_offset_samples,
        };
        fdm.validate().map_err(|e| UsageError(e.to_string()))?;
        Ok(Some(fdm))
    }
}

/// `--pose-rate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum PoseRateArg {
    /// A pose per time-division frame (three slots).
    #[default]
    Frame,
    /// A pose per slot, from the latest three slots (--slot-correction).
    Slot,
}

/// `--slot-correction`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum SlotCorrectionArg {
    /// The latest column of each coil as measured (three instants mixed).
    None,
    /// Each older column extrapolated from that coil's last two slots to the newest
    /// slot's instant (a moving sensor's matrix belongs to one time).
    #[default]
    Linear,
}

/// How a capture becomes poses (`track`, `serve --capture`): time or frequency
/// division, and how often a pose comes (docs/reference.md §4.9).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct CaptureRateArgs {
    #[command(flatten)]
    pub multiplex: MultiplexArgs,
    /// Time division: frame (a pose per frame) or slot (a pose per slot, three times
    /// the rate, each from the latest three slots; the first comes at the sixth slot
    /// with --slot-correction linear, the third with none).
    #[arg(long, value_enum, default_value_t = PoseRateArg::Frame)]
    pub pose_rate: PoseRateArg,
    /// With --pose-rate slot: linear (default: the two older columns extrapolated to
    /// the newest slot's time from each coil's last two slots) or none.
    #[arg(long, value_enum)]
    pub slot_correction: Option<SlotCorrectionArg>,
    /// With --multiplex fdm: samples from one window's start to the next (default: the
    /// window, back to back; shorter hops overlap windows for a pose every hop).
    #[arg(long, value_name = "N")]
    pub hop_samples: Option<usize>,
}

impl Default for MultiplexArgs {
    fn default() -> Self {
        Self {
            multiplex: Multiplex::Tdm,
            carriers_hz: None,
            window_samples: None,
        }
    }
}

impl CaptureRateArgs {
    /// Whether these are time division with a pose per frame, as before them.
    pub fn is_default(&self) -> bool {
        self.multiplex.multiplex == Multiplex::Tdm
            && self.multiplex.carriers_hz.is_none()
            && self.multiplex.window_samples.is_none()
            && self.pose_rate == PoseRateArg::Frame
            && self.slot_correction.is_none()
            && self.hop_samples.is_none()
    }

    /// The pipeline's settings (the carriers and window are checked against the
    /// capture's sample rate when it is opened): a flag that does not apply is a usage
    /// error naming it.
    pub fn config(&self, slot_samples: usize) -> Result<(Option<FdmConfig>, PoseRate), UsageError> {
        if self.slot_correction.is_some() && self.pose_rate != PoseRateArg::Slot {
            return Err(UsageError(
                "--slot-correction applies with --pose-rate slot".into(),
            ));
        }
        let rate = match self.pose_rate {
            PoseRateArg::Frame => PoseRate::Frame,
            PoseRateArg::Slot => PoseRate::Slot(match self.slot_correction.unwrap_or_default() {
                SlotCorrectionArg::None => SlotCorrection::None,
                SlotCorrectionArg::Linear => SlotCorrection::Linear,
            }),
        };
        let fdm = self.multiplex.multiplex == Multiplex::Fdm;
        if fdm && self.pose_rate == PoseRateArg::Slot {
            return Err(UsageError(
                "--pose-rate slot does not apply with --multiplex fdm: a pose per slot is time division's; use --hop-samples for overlapping windows".into(),
            ));
        }
        let config = FdmConfig::from_options(
            fdm,
            self.multiplex.carriers_hz.as_deref(),
            self.multiplex.window_samples,
            self.hop_samples,
            slot_samples,
        )
        .map_err(|e| UsageError(e.to_string()))?;
        Ok((config, rate))
    }
}
