//! Where records go: pose records (JSON lines or CSV, metres or millimetres; the
//! writer is `emtrack-io`'s [`PoseWriter`]), signal-matrix records (`--emit matrices`),
//! and the OpenIGTLink server ([`crate::igtl`]).

mod matrices;

pub use emtrack_io::{LengthUnit, OutputFormat, PoseWriter};
pub use matrices::MatrixWriter;
