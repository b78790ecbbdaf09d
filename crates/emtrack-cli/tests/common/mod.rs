//! Helpers shared by the command-line integration tests.
#![allow(dead_code)] // each test binary uses its own subset

use std::io::Write;
use std::process::{Command, Output, Stdio};

/// The `emtrack` binary under test.
pub fn emtrack() -> Command {
    Command::new(env!("CARGO_BIN_EXE_emtrack"))
}

/// Runs `emtrack ARGS` with `stdin` fed from a thread (so a large input cannot deadlock
/// against a large output) and returns everything it printed.
pub fn run(args: &[&str], stdin: impl AsRef<[u8]>) -> Output {
    let mut child = emtrack()
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = child.stdin.take().unwrap();
    let data = stdin.as_ref().to_vec();
    let writer = std::thread::spawn(move || {
        let _ = input.write_all(&data);
    });
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap();
    out
}
