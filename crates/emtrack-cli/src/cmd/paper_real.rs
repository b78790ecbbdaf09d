//! `emtrack paper --real-data DIR`: the paper's Table 4 comparison on a real stage data
//! set (`emtrack_calib::table4`): reads `DIR/calibration.jsonl`, `DIR/test.jsonl` and
//! the start.

use std::io::Write;
use std::path::Path;

use emtrack_calib::stage::StageError;
use emtrack_calib::table4::{Table4Error, table4};
use emtrack_io::stage::SignalKey;

use super::stage::{load_start, read_all};

pub fn run_real(dir: &Path, start: Option<&Path>, out: &mut impl Write) -> anyhow::Result<()> {
    let cal = read_all(&[dir.join("calibration.jsonl")], SignalKey::S)?;
    let test = read_all(&[dir.join("test.jsonl")], SignalKey::S)?;
    let (start_model, nominal) = load_start(start)?;
    let name = dir.display().to_string();
    table4(&name, &cal, &test, &start_model, nominal.as_ref(), out).map_err(|e| match e {
        // A closed pipe stays an I/O error in the chain.
        Table4Error::Io(io) | Table4Error::Stage(StageError::Log(io)) => io.into(),
        e => e.into(),
    })
}
