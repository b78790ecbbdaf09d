//! `--filter none|adaptive|kalman` and its settings (docs/reference.md, "Pose filters"),
//! shared by every command with a tracker (through [`crate::cli_args::TrackingArgs`]).

use clap::ValueEnum;
use emtrack_core::filter::{AdaptiveParams, FilterConfig, FilterKind, KalmanParams};
use emtrack_stream::TrackingStage;

use crate::cli_args::UsageError;

/// `--filter`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum FilterArg {
    /// The solver's poses as they are.
    #[default]
    None,
    /// The Polhemus-style adaptive single-pole filter (F, FLow, FHigh, Factor).
    Adaptive,
    /// A constant-velocity Kalman filter on position and attitude.
    Kalman,
}

impl FilterArg {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Adaptive => "adaptive",
            Self::Kalman => "kalman",
        }
    }
}

/// The pose filter options.
#[derive(clap::Args, Debug, Clone)]
pub struct FilterArgs {
    /// Pose filter, per sensor, in the transmitter frame: none, adaptive (Polhemus-style
    /// single pole with an adaptive pole) or kalman (constant velocity, noise from each
    /// pose's uncertainty). A filter restarts on a frame without a valid OK pose, a gap
    /// in time, or a hemisphere flip.
    #[arg(long, value_enum, default_value_t = FilterArg::None)]
    pub filter: FilterArg,
    /// Adaptive filter of the position: F,FLOW,FHIGH,FACTOR (Polhemus's medium
    /// filtering 0.2,0.2,0.8,0.95 by default).
    #[arg(long, value_name = "F,FLOW,FHIGH,FACTOR", value_parser = adaptive_value)]
    pub adaptive_position: Option<[f64; 4]>,
    /// Adaptive filter of the attitude: F,FLOW,FHIGH,FACTOR (default 0.2,0.2,0.8,0.95).
    #[arg(long, value_name = "F,FLOW,FHIGH,FACTOR", value_parser = adaptive_value)]
    pub adaptive_attitude: Option<[f64; 4]>,
    /// Kalman process noise: white-acceleration densities of the position (m/s²/√Hz)
    /// and attitude (rad/s²/√Hz) (default 0.002,0.02; with --filter kalman only).
    #[arg(long, value_name = "POS,ATT", value_parser = process_noise_value)]
    pub process_noise: Option<[f64; 2]>,
    /// Report the Kalman filter's pose this many milliseconds ahead of the measurement
    /// (to make up for the pipeline's latency), 0 to 1000.
    #[arg(long, value_name = "MS", value_parser = predict_ms_value, default_value_t = 0.0)]
    pub predict_ms: f64,
    /// Time between records that carry no time of their own (signal-matrix input),
    /// milliseconds, for the filter's clock (default 6; `solve` only, with --filter
    /// adaptive or kalman: the other commands' records carry their own times).
    #[arg(long, value_name = "MS", value_parser = crate::cli_args::positive_f64)]
    pub record_period_ms: Option<f64>,
}

fn numbers<const N: usize>(text: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected {N} comma-separated numbers"))?;
    v.try_into()
        .map_err(|_| format!("{text:?}: expected {N} comma-separated numbers"))
}

fn adaptive_value(text: &str) -> Result<[f64; 4], String> {
    let v = numbers::<4>(text)?;
    let p = AdaptiveParams {
        f: v[0],
        f_low: v[1],
        f_high: v[2],
        factor: v[3],
        full_rate: 1.0,
    };
    if p.is_valid() {
        Ok(v)
    } else {
        Err(format!(
            "{text:?}: needs 0 < F < 1, 0 < FLOW < FHIGH < 1 and 0 < FACTOR < 1"
        ))
    }
}

fn process_noise_value(text: &str) -> Result<[f64; 2], String> {
    let v = numbers::<2>(text)?;
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(v)
    } else {
        Err(format!(
            "{text:?}: both densities must be finite and positive"
        ))
    }
}

fn adaptive(values: Option<[f64; 4]>, default: AdaptiveParams) -> AdaptiveParams {
    match values {
        None => default,
        Some([f, f_low, f_high, factor]) => AdaptiveParams {
            f,
            f_low,
            f_high,
            factor,
            ..default
        },
    }
}

/// The longest `--predict-ms`: a latency, not an extrapolation (a huge lead made the
/// reported poses non-finite, so that `serve --record` stopped at the second frame).
pub const MAX_PREDICT_MS: f64 = 1000.0;

/// `--predict-ms`: a finite number of milliseconds, 0 to [`MAX_PREDICT_MS`].
fn predict_ms_value(text: &str) -> Result<f64, String> {
    let v = crate::cli_args::non_negative_f64(text)?;
    if v <= MAX_PREDICT_MS {
        Ok(v)
    } else {
        Err(format!(
            "{text:?}: at most {MAX_PREDICT_MS} ms (the lead that makes up for the pipeline's latency)"
        ))
    }
}

impl FilterArgs {
    /// The filter these options describe; a setting of another filter (or of a filter
    /// with `--filter none`) is a usage error naming the flag and the filter it needs.
    pub fn config(&self) -> anyhow::Result<FilterConfig> {
        let needs = |flag: &str, needed: &str| -> anyhow::Result<FilterConfig> {
            Err(UsageError(format!(
                "{flag} applies with {needed}, not with --filter {}: it would be ignored",
                self.filter.name()
            ))
            .into())
        };
        if self.filter != FilterArg::Adaptive {
            if self.adaptive_position.is_some() {
                return needs("--adaptive-position", "--filter adaptive");
            }
            if self.adaptive_attitude.is_some() {
                return needs("--adaptive-attitude", "--filter adaptive");
            }
        }
        if self.filter != FilterArg::Kalman {
            if self.process_noise.is_some() {
                return needs("--process-noise", "--filter kalman");
            }
            if self.predict_ms > 0.0 {
                return needs(
                    "--predict-ms",
                    "--filter kalman (the filter that estimates velocities)",
                );
            }
        }
        if self.filter == FilterArg::None && self.record_period_ms.is_some() {
            return needs(
                "--record-period-ms",
                "--filter adaptive or kalman (the clock of a filter)",
            );
        }
        let kind = match self.filter {
            FilterArg::None => FilterKind::None,
            FilterArg::Adaptive => FilterKind::Adaptive {
                position: adaptive(self.adaptive_position, AdaptiveParams::POSITION_DEFAULT),
                attitude: adaptive(self.adaptive_attitude, AdaptiveParams::ATTITUDE_DEFAULT),
            },
            FilterArg::Kalman => FilterKind::Kalman(match self.process_noise {
                Some([position_accel, attitude_accel]) => KalmanParams {
                    position_accel,
                    attitude_accel,
                    ..KalmanParams::default()
                },
                None => KalmanParams::default(),
            }),
        };
        Ok(FilterConfig {
            kind,
            predict_s: self.predict_ms * 1e-3,
        })
    }

    /// [`Self::config`] for records that carry their own times (a capture's frames,
    /// `serve`'s stream clock): `--record-period-ms` would be ignored, so it is a usage
    /// error naming `source`.
    pub fn timed_config(&self, source: &str) -> anyhow::Result<FilterConfig> {
        let config = self.config()?;
        if self.record_period_ms.is_some() {
            return Err(UsageError(format!(
                "--record-period-ms applies to records without a time (`solve`), not to {source}: it would be ignored"
            ))
            .into());
        }
        Ok(config)
    }

    /// Seconds between records without a time of their own.
    pub fn record_period_s(&self) -> f64 {
        self.record_period_ms
            .map_or(emtrack_stream::stage::DEFAULT_RECORD_PERIOD_S, |ms| {
                ms * 1e-3
            })
    }

    /// `stage` (a capture's sensors, whose frames carry their times) with these
    /// options' filter on every sensor ([`Self::timed_config`]).
    pub fn apply_to_capture(&self, stage: TrackingStage) -> anyhow::Result<TrackingStage> {
        let config = self.timed_config("a capture (its frames carry their times)")?;
        Ok(stage.with_filter(config, self.record_period_s()))
    }

    /// `stage` with these options' filter on every sensor.
    pub fn apply(&self, stage: TrackingStage) -> anyhow::Result<TrackingStage> {
        Ok(stage.with_filter(self.config()?, self.record_period_s()))
    }
}
