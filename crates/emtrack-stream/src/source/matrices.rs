//! Signal matrices from a file or standard input (docs/reference.md §5.1), as `solve`
//! reads them: nine numbers per line or JSON lines `{"s": …}`.

use std::fs::File;
use std::io::BufReader;
use std::iter::Peekable;
use std::path::Path;
use std::sync::mpsc::{Receiver, sync_channel};

use emtrack_core::nalgebra::Matrix3;
use emtrack_io::{InputError, MatrixReader};

use crate::StreamError;

/// A matrix file, opened and its first record read.
pub type MatrixFile = Peekable<MatrixReader<BufReader<File>>>;

/// Opens a matrix file and reads its first record, so that a file that cannot be
/// opened or starts with a malformed line is reported at once (before a server binds);
/// `None` when it has no record.
pub fn open_matrix_file(path: &Path) -> Result<Option<MatrixFile>, StreamError> {
    let name = path.display().to_string();
    let file = File::open(path).map_err(|e| StreamError::io(format!("cannot open {name}"), e))?;
    let mut records = MatrixReader::new(BufReader::with_capacity(64 * 1024, file), name).peekable();
    match records.peek() {
        None => return Ok(None),
        Some(Err(_)) => {
            if let Some(Err(e)) = records.next() {
                return Err(e.into());
            }
        }
        Some(Ok(_)) => {}
    }
    Ok(Some(records))
}

/// A record of a matrix stream: its line and matrix, or why the stream stopped.
pub type MatrixItem = Result<(u64, Matrix3<f64>), InputError>;

/// Reads standard input's matrices on their own thread (so that a consumer that waits
/// on the queue with a timeout notices a stop signal while the producer is silent);
/// the queue ends after the first malformed line or at the end of the input.
pub fn spawn_stdin_matrices() -> Result<Receiver<MatrixItem>, StreamError> {
    let (tx, rx) = sync_channel(256);
    std::thread::Builder::new()
        .name("stdin".into())
        .spawn(move || {
            let stdin = std::io::stdin().lock();
            for item in MatrixReader::new(stdin, "<stdin>") {
                let last = item.is_err();
                if tx.send(item).is_err() || last {
                    break;
                }
            }
        })
        .map_err(|e| StreamError::io("cannot start the input thread", e))?;
    Ok(rx)
}
