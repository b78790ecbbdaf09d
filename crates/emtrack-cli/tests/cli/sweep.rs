//! Regressions from the hostile-input acceptance sweep of issue 10
//! (`scripts/hostile_sweep.py`), one test per defect it found, and the sweep itself
//! (quick form) as an ignored test: `cargo test -p emtrack --test cli sweep:: -- --ignored`.

use std::path::PathBuf;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{emtrack, run};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-sweep-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(name: &str, text: impl AsRef<[u8]>) -> String {
    let p = dir().join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// Runs `emtrack ARGS` (stdin empty) and kills it after `timeout`: `None` if it had to.
fn run_with_timeout(args: &[&str], timeout: Duration) -> Option<Output> {
    let mut child = emtrack()
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + timeout;
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Some(child.wait_with_output().unwrap())
}

const HUGE_GAINS: &str =
    "gains = [[1e308, 1e308, 1e308], [1e308, 1e308, 1e308], [1e308, 1e308, 1e308]]\n";
const TINY_GAINS: &str =
    "gains = [[1e-308, 1e-308, 1e-308], [1e-308, 1e-308, 1e-308], [1e-308, 1e-308, 1e-308]]\n";

/// `serve --gains G` with gains far from the demo's simulated hardware solved no demo
/// pose, skipped them all and looped for ever (even with `--count`): a silent hang.
#[test]
fn issue10_sweep_serve_demo_with_unsolvable_gains_fails_instead_of_hanging() {
    for (name, text) in [("huge.toml", HUGE_GAINS), ("tiny.toml", TINY_GAINS)] {
        let gains = write(name, text);
        for rate in ["0", "1000"] {
            let args = [
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--rate-hz",
                rate,
                "--count",
                "3",
                "--demo-poses",
                "50",
                "--gains",
                &gains,
            ];
            let o = run_with_timeout(&args, Duration::from_secs(30))
                .unwrap_or_else(|| panic!("serve {args:?} hung"));
            assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
            let err = stderr(&o);
            assert!(
                err.contains("none of the 50 poses of the trajectory could be solved"),
                "{err}"
            );
        }
    }
}

/// `serve --input FILE --loop` and `serve --capture FILE --loop` where no record gives
/// a pose replayed the file for ever, streaming nothing (and spinning at --rate-hz 0).
#[test]
fn issue10_sweep_serve_loop_without_any_pose_fails_instead_of_spinning() {
    let zeros = write("zeros.txt", "0 0 0 0 0 0 0 0 0\n1 1 1 1 1 1 1 1 1\n");
    let o = run_with_timeout(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--rate-hz",
            "0",
            "--input",
            &zeros,
            "--loop",
        ],
        Duration::from_secs(30),
    )
    .expect("serve --input --loop hung");
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--loop: no record of the file could be solved"),
        "{}",
        stderr(&o)
    );

    // A WAV of silence: every frame is an all-zero matrix.
    let samples = 600 * 3 * 5;
    let mut wav = Vec::new();
    wav.extend_from_slice(b"RIFF");
    wav.extend_from_slice(&(36 + 4 * samples as u32).to_le_bytes());
    wav.extend_from_slice(b"WAVEfmt ");
    wav.extend_from_slice(&16u32.to_le_bytes()); // fmt chunk size
    wav.extend_from_slice(&3u16.to_le_bytes()); // IEEE float
    wav.extend_from_slice(&3u16.to_le_bytes()); // channels
    wav.extend_from_slice(&100_000u32.to_le_bytes());
    wav.extend_from_slice(&1_200_000u32.to_le_bytes());
    wav.extend_from_slice(&12u16.to_le_bytes());
    wav.extend_from_slice(&32u16.to_le_bytes());
    wav.extend_from_slice(b"data");
    wav.extend_from_slice(&(4 * samples as u32).to_le_bytes());
    wav.resize(wav.len() + 4 * samples, 0);
    let silence = write("silence.wav", wav);
    for rate in ["0", "10000"] {
        let o = run_with_timeout(
            &[
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--rate-hz",
                rate,
                "--capture",
                &silence,
                "--loop",
            ],
            Duration::from_secs(30),
        )
        .expect("serve --capture --loop hung");
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("--loop: no frame of the capture gave a pose"),
            "{}",
            stderr(&o)
        );
    }
    // A loop with poses still plays until --count.
    let good = run(&["simulate", "--count", "2"], b"");
    let good = write("good.txt", good.stdout);
    let o = run_with_timeout(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--rate-hz",
            "0",
            "--input",
            &good,
            "--loop",
            "--count",
            "7",
        ],
        Duration::from_secs(30),
    )
    .expect("serve --loop --count hung");
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("stopped: 7 poses"), "{}", stderr(&o));
}

/// `simulate --gains G` whose signals overflow said "the simulated pose lies on a
/// coil": name the gains instead.
#[test]
fn issue10_sweep_simulate_overflowing_gains_names_the_gains_not_a_coil() {
    let gains = write("huge-sim.toml", HUGE_GAINS);
    for args in [
        vec!["simulate", "--gains", &gains],
        vec![
            "simulate",
            "--gains",
            &gains,
            "--pose",
            "0.3,30,45,10,30,45",
        ],
    ] {
        let o = run(&args, b"");
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let err = stderr(&o);
        assert!(!err.contains("lies on a coil"), "{err}");
        assert!(err.contains("not finite") && err.contains("1e308"), "{err}");
    }
}

/// `calibrate points` kept every record of its input: an endless stream (or a 1 GB
/// file) took unbounded memory (530 bytes a point). At most 100 000 points now.
#[test]
fn issue10_sweep_calibrate_points_refuses_an_endless_input() {
    let one = run(&["calibrate", "simulate-points", "--count", "1"], b"");
    assert!(one.status.success(), "{}", stderr(&one));
    let line = String::from_utf8(one.stdout).unwrap();
    let line = line
        .lines()
        .find(|l| l.starts_with('{'))
        .unwrap()
        .to_string()
        + "\n";
    let o = run(
        &["calibrate", "points", "--output", "-", "-"],
        line.repeat(100_001),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("<stdin>: line 100001: more than 100000 records"),
        "{}",
        stderr(&o)
    );
}

/// TOML inputs were read whole: `calibrate hardware -` took 12 GB for a 2 GB stream and
/// `--gains /dev/zero` never ended. Every TOML reader stops at 16 MiB with an error.
#[test]
fn issue10_sweep_toml_inputs_are_read_in_bounded_memory() {
    let o = run(
        &["calibrate", "hardware", "--output", "-", "-"],
        vec![b'a'; 17 << 20],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("<stdin>: larger than the limit of 16777216 bytes (16 MiB)"),
        "{}",
        stderr(&o)
    );
    for args in [
        vec!["solve", "--gains", "/dev/zero", "-"],
        vec![
            "solve",
            "--model",
            "characterized",
            "--coils",
            "/dev/zero",
            "-",
        ],
        vec!["calibrate", "hardware", "--output", "-", "/dev/zero"],
        vec!["simulate", "--gains", "/dev/zero"],
    ] {
        let o = run_with_timeout(&args, Duration::from_secs(30))
            .unwrap_or_else(|| panic!("{args:?} hung"));
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("/dev/zero") && stderr(&o).contains("16 MiB"),
            "{args:?}: {}",
            stderr(&o)
        );
    }
}

/// The sweep itself, quick form (a few minutes; the multi-GB streams and the memory
/// figures are left to `scripts/hostile_sweep.py` without `--quick`).
#[test]
#[ignore]
fn hostile_sweep_quick() {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scripts/hostile_sweep.py");
    let o = Command::new("python3")
        .arg(&script)
        .args(["--quick", "--bin", env!("CARGO_BIN_EXE_emtrack")])
        .output()
        .expect("python3");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
