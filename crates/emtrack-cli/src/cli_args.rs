//! Argument types shared by several commands.

use clap::ValueEnum;
use emtrack_core::{GainMatrix, HemisphereMode};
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
}

/// The default `--method` of `solve` (and later `track`, `serve`).
pub const DEFAULT_METHOD: &str = "closed-form";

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
