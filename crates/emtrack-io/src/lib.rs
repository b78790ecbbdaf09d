//! # emtrack-io
//!
//! emtrack's file formats (docs/reference.md §4): signal-matrix records in, pose records out,
//! calibration files, and the textual forms of gains and hemispheres used on the
//! command line.
//!
//! ```
//! use emtrack_io::matrix_input::parse_line;
//! let s = parse_line("1 2 3, 4 5 6, 7 8 9").unwrap().unwrap();
//! assert_eq!(s[(1, 2)], 6.0); // row-major: S[1][2]
//! assert!(parse_line("  # a comment").unwrap().is_none());
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod args;
pub mod calibration;
pub mod coils;
pub mod correction;
pub mod float_text;
pub mod hardware_file;
pub mod lines;
pub mod matrix_input;
mod matrix_scan;
pub mod points_input;
mod pose_encode;
pub mod pose_input;
pub mod pose_output;
pub mod pose_units;
pub mod registration;
pub mod sequence;
mod shortest;
pub mod stage;
pub mod text_file;
mod toml_shape;
pub mod tool_fields;
pub mod tracker_config;
pub mod wav;

pub use args::{GainSource, parse_hemisphere};
pub use calibration::{CalibrationError, CalibrationFile, rfc3339_utc};
pub use coils::{CoilsError, coils_from_toml_str, coils_to_toml_table, load_coils};
pub use matrix_input::{InputError, MatrixReader, parse_line};
pub use pose_output::{OutputFormat, PoseRecord, PoseWriter, ToolFields};
pub use pose_units::LengthUnit;
pub use tracker_config::{
    SensorCalibration, SensorConfig, SensorRole, TrackerConfig, TrackerConfigError,
};
