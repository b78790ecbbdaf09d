//! Where records go: pose records (JSON lines or CSV, metres or millimetres; the
//! writer is `emtrack-io`'s [`PoseWriter`]), signal-matrix records (`--emit matrices`),
//! the OpenIGTLink server ([`crate::igtl`]), and recordings in PLUS sequence files
//! ([`record`]).

mod matrices;
pub mod record;

pub use emtrack_io::{LengthUnit, OutputFormat, PoseWriter};
pub use matrices::MatrixWriter;
pub use record::Recorder;
