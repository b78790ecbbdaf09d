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

/// Runs `emtrack COMMAND` (`command`: the arguments separated by spaces, no stdin) and
/// checks that it is a usage error (exit 2, no panic) whose message holds every one of
/// `wanted`; returns the message.
pub fn usage_error(command: &str, wanted: &[&str]) -> String {
    let args: Vec<&str> = command.split_whitespace().collect();
    let o = run(&args, "");
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{command}: {err}");
    assert!(!err.contains("panicked"), "{command}: {err}");
    for w in wanted {
        assert!(err.contains(w), "{command}: {w:?} not in {err}");
    }
    err
}

/// The three matrices of a well-conditioned three-point setup (a = 0.2 m, b = 0.3 m,
/// transmitter offset (0.05, 0.03, 0.04) m), as `calibrate simulate-three-point` writes
/// them.
pub fn three_point_input() -> String {
    let args = [
        "calibrate",
        "simulate-three-point",
        "--a",
        "0.2",
        "--b",
        "0.3",
        "--offset",
        "0.05,0.03,0.04",
    ];
    let o = run(&args, "");
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}
