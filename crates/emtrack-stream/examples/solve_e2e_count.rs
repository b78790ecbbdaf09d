//! The path of `emtrack bench`'s `solve_*_poses_per_s` on one thread, for instruction
//! counts (`valgrind --tool=callgrind`): a JSONL matrix file read into memory ->
//! `MatrixReader` -> `pipeline::track_matrices` -> `PoseWriter` into a `Vec`.
//!
//!     emtrack simulate --count 100000 --matrix-noise 0.1% --format jsonl > m1e5.jsonl
//!     cargo build --release -p emtrack-stream --example solve_e2e_count
//!     valgrind --tool=callgrind target/release/examples/solve_e2e_count m1e5.jsonl closed-form jsonl
//!
//! Method `closed-form` or `refined`, format `jsonl` or `csv`; `none` as the file runs
//! the start-up alone (its count is the one to take off). The file is read before the
//! run; callgrind's per-function counts (`callgrind_annotate`) separate the two.

use std::hint::black_box;

use emtrack_core::{GainMatrix, HemisphereMode, Method, Tracker};
use emtrack_io::{MatrixReader, OutputFormat, PoseWriter};
use emtrack_stream::{SensorSpec, TrackingStage, pipeline::track_matrices};

fn main() {
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| "m1e5.jsonl".into());
    let method = match args.next().as_deref() {
        Some("refined") => Method::Refined,
        _ => Method::ClosedForm,
    };
    let format = match args.next().as_deref() {
        Some("csv") => OutputFormat::Csv,
        _ => OutputFormat::Jsonl,
    };
    let input = if path == "none" {
        Vec::new()
    } else {
        std::fs::read(&path).expect("read the matrix file")
    };
    let mut out: Vec<u8> = Vec::with_capacity(input.len() * 3);
    let tracker =
        Tracker::new(GainMatrix::paper_simulation(), HemisphereMode::default()).with_method(method);
    let reader = MatrixReader::new(std::io::Cursor::new(&input[..]), "<count>");
    let mut stage = TrackingStage::single(SensorSpec::new(tracker));
    let mut writer = PoseWriter::new(&mut out, format);
    track_matrices::<_, _, emtrack_stream::StreamError>(reader, &mut stage, &mut writer)
        .expect("solve");
    drop(writer);
    black_box(&out);
    eprintln!("{} bytes out", out.len());
}
