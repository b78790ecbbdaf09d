//! Argument types shared by several commands.

use clap::ValueEnum;
use emtrack_core::{GainMatrix, HemisphereMode, Tracker};
use emtrack_io::{GainSource, OutputFormat, parse_hemisphere};

/// `--gains G`: a named set or a calibration file.
pub fn gains_value(text: &str) -> Result<GainSource, String> {
    Ok(GainSource::parse(text))
}

/// Loads gains with the source named in the error.
pub fn load_gains(source: &GainSource) -> anyhow::Result<GainMatrix> {
    source
        .load()
        .map_err(|e| anyhow::anyhow!("--gains {source}: {e}"))
}

/// `--hemisphere H`.
pub fn hemisphere_value(text: &str) -> Result<HemisphereMode, String> {
    parse_hemisphere(text)
}

/// `--method`. The default lives in one place: [`DEFAULT_METHOD`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// The paper's closed form (eq. 7–17), attitude projected onto the nearest rotation.
    ClosedForm,
    /// The closed form refined to the maximum-likelihood pose (Levenberg–Marquardt on
    /// the six pose parameters); adds position_std_m and attitude_std_rad.
    Refined,
}

impl From<Method> for emtrack_core::Method {
    fn from(m: Method) -> Self {
        match m {
            Method::ClosedForm => Self::ClosedForm,
            Method::Refined => Self::Refined,
        }
    }
}

/// The default `--method` of `solve`, `track` and `serve`.
pub const DEFAULT_METHOD: &str = "refined";

/// The options every pose-producing command shares (`solve`, and the commands that
/// track captures or stream): gains, hemisphere, method.
#[derive(clap::Args, Debug, Clone)]
pub struct TrackingArgs {
    /// Gains: paper, paper-isotropic, paper-experiment, paper-experiment-isotropic, or
    /// a calibration file (TOML, SPEC §5.2).
    #[arg(long, short, value_parser = gains_value, default_value = "paper")]
    pub gains: GainSource,
    /// Hemisphere of the sensor: +x -x +y -y +z -z, auto (continuity, from +x),
    /// auto:H, or a vector x,y,z.
    #[arg(long, value_parser = hemisphere_value, default_value = "+x", allow_hyphen_values = true)]
    pub hemisphere: HemisphereMode,
    /// Solver.
    #[arg(long, value_enum, default_value = DEFAULT_METHOD)]
    pub method: Method,
}

impl TrackingArgs {
    /// The tracker these options describe.
    pub fn tracker(&self) -> anyhow::Result<Tracker> {
        let gains = load_gains(&self.gains)?;
        Ok(Tracker::new(gains, self.hemisphere).with_method(self.method.into()))
    }
}

/// `--format` of pose output.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum Format {
    /// One JSON object per line.
    #[default]
    Jsonl,
    /// CSV with a header line.
    Csv,
}

impl From<Format> for OutputFormat {
    fn from(f: Format) -> Self {
        match f {
            Format::Jsonl => OutputFormat::Jsonl,
            Format::Csv => OutputFormat::Csv,
        }
    }
}
