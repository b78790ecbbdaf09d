//! `emtrack view` and `serve --http` (issue 16, the live view): the event stream of each
//! source, levels from raw samples, garbage requests, usage errors. The page itself is
//! tested in a real browser by `tests/browser/` (run by `.ci/run`).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Shutdown, SocketAddr, TcpStream};
use std::process::{Child, Stdio};
use std::time::Duration;

use serde_json::Value;

use crate::common::{emtrack, run};

/// A running `emtrack ARGS` with the view's address from its stderr; killed on drop.
struct Running {
    child: Child,
    addr: SocketAddr,
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(args: &[&str]) -> Running {
    let child = emtrack()
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Killed and waited for on drop, whatever fails below.
    let mut running = Running {
        child,
        addr: SocketAddr::from(([127, 0, 0, 1], 0)),
    };
    let mut stderr = BufReader::new(running.child.stderr.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "{args:?}: no address"
        );
        if let Some(rest) = line.trim().strip_prefix("emtrack: view on http://") {
            running.addr = rest.trim_end_matches('/').parse().unwrap();
            // Keep draining stderr so that the logger never blocks.
            std::thread::spawn(move || {
                let mut sink = String::new();
                let _ = stderr.read_to_string(&mut sink);
            });
            return running;
        }
    }
}

/// The first `n` events of the running view.
fn events(r: &Running, n: usize) -> Vec<Value> {
    let s = TcpStream::connect(r.addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    (&s).write_all(b"GET /events HTTP/1.1\r\nHost: t\r\n\r\n")
        .unwrap();
    BufReader::new(&s)
        .lines()
        .map_while(Result::ok)
        .filter_map(|l| {
            l.strip_prefix("data: ")
                .map(|d| serde_json::from_str(d).unwrap())
        })
        .take(n)
        .collect()
}

fn get(addr: SocketAddr, request: &[u8]) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(request).unwrap();
    let _ = s.shutdown(Shutdown::Write);
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

#[test]
fn the_demo_is_tracked_from_raw_samples_with_real_levels() {
    let r = start(&["view", "--http", "0"]);
    let ev = events(&r, 40);
    assert_eq!(ev.len(), 40);
    let first = &ev[0];
    assert_eq!(first["schema"], "emtrack.view/1");
    assert_eq!(first["source"], "demo (simulated raw samples)");
    let channels = first["channels"].as_array().unwrap();
    assert_eq!(channels.len(), 3);
    for c in channels {
        let peak = c["peak_fs"].as_f64().unwrap();
        let rms = c["rms_fs"].as_f64().unwrap();
        assert!(peak > 0.0 && peak < 1.0 && rms > 0.0 && rms < peak, "{c}");
        assert_eq!(c["clipped"], 0);
    }
    let sensor = &first["sensors"][0];
    assert_eq!(sensor["status"], "OK");
    assert!(sensor["residual"].as_f64().unwrap() < 0.01);
    assert_eq!(sensor["s"].as_array().unwrap().len(), 3);
    // Moving along the figure-eight: the position changes, frame numbers increase.
    let x = |e: &Value| e["sensors"][0]["position_m"][0].as_f64().unwrap();
    assert!((x(&ev[39]) - x(&ev[0])).abs() > 1e-4);
    let frames: Vec<u64> = ev.iter().map(|e| e["frame"].as_u64().unwrap()).collect();
    assert!(frames.windows(2).all(|w| w[1] > w[0]), "{frames:?}");
    // The page, its script: served by emtrack (no CDN).
    let page = get(r.addr, b"GET / HTTP/1.1\r\n\r\n");
    assert!(page.starts_with("HTTP/1.1 200") && page.contains("/view.js"));
    assert!(!page.contains("https://"), "no external resource");
}

#[test]
fn the_tools_demo_shows_two_sensors_on_six_channels_and_the_plus_transforms() {
    let r = start(&["view", "--http", "0", "--demo", "tools"]);
    let e = &events(&r, 3)[2];
    assert_eq!(e["channels"].as_array().unwrap().len(), 6);
    let names: Vec<&str> = e["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["Stylus", "Reference"]);
    let devices: Vec<&str> = e["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["device"].as_str().unwrap())
        .collect();
    assert_eq!(
        devices,
        [
            "StylusToTracker",
            "StylusToReference",
            "StylusTipToReference",
            "ReferenceToTracker"
        ]
    );
}

/// The figure-eight's position at `s` of a loop (emtrack-sim's `demo_pose`).
fn demo_position(s: f64) -> [f64; 3] {
    let a = std::f64::consts::TAU * s;
    [
        0.30 + 0.14 * a.sin(),
        0.15 * (2.0 * a).sin(),
        0.10 * a.cos(),
    ]
}

/// `view --multiplex fdm --hop-samples 150`: the live demo rendered in frequency
/// division (all coils at once on 9, 10, 11 kHz, 600-sample windows) and tracked by the
/// pipeline's FDM path: real levels on three channels, poses on the
/// figure-eight at each window's time, and a pose every hop (150 samples = 1.5 ms, four
/// per window), paced at that rate.
#[test]
fn the_live_demo_renders_and_tracks_frequency_division_at_the_hops_rate() {
    let r = start(&[
        "view",
        "--http",
        "0",
        "--multiplex",
        "fdm",
        "--hop-samples",
        "150",
    ]);
    let ev = events(&r, 30);
    assert_eq!(ev.len(), 30);
    let (fs, window, hop) = (100_000.0, 600.0, 150.0);
    // The demo's loop: 500 poses at 50/s = 10 s, a pose per rendered window of 6 ms.
    let n = (10.0f64 / (window / fs)).round();
    for e in &ev {
        assert_eq!(e["source"], "demo (simulated raw samples)");
        let channels = e["channels"].as_array().unwrap();
        assert_eq!(channels.len(), 3);
        for c in channels {
            let peak = c["peak_fs"].as_f64().unwrap();
            assert!(peak > 0.0 && peak < 1.0, "{c}");
            assert_eq!(c["clipped"], 0);
        }
        let frame = e["frame"].as_u64().unwrap() as f64;
        let sensor = &e["sensors"][0];
        assert_eq!(sensor["status"], "OK", "{sensor}");
        // The rendered window under the centre carries the pose; a window that
        // straddles two of them is within a window's travel (under 1 mm) of it.
        let k = ((frame * hop + (window - 1.0) / 2.0) / window).floor();
        let truth = demo_position((k % n) / n);
        let p: Vec<f64> = sensor["position_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let err = (0..3)
            .map(|i| (p[i] - truth[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(err < 3e-3, "frame {frame}: {p:?} vs {truth:?} ({err} m)");
    }
    let frames: Vec<u64> = ev.iter().map(|e| e["frame"].as_u64().unwrap()).collect();
    assert!(frames.windows(2).all(|w| w[1] > w[0]), "{frames:?}");
    // Paced at the capture's own rate: the stream time advances a hop (1.5 ms) per
    // window number (the view shows at most 60 events/s, so numbers skip).
    let t = |e: &Value| e["t_s"].as_f64().unwrap();
    let per_window_s = (t(&ev[29]) - t(&ev[0])) / (frames[29] - frames[0]) as f64;
    assert!(
        (per_window_s / (hop / fs) - 1.0).abs() < 0.25,
        "{per_window_s} s per window, want {}",
        hop / fs
    );
    // Time division's flags that do not apply stay usage errors.
    let o = run(
        &[
            "view",
            "--http",
            "0",
            "--multiplex",
            "fdm",
            "--pose-rate",
            "slot",
        ],
        b"",
    );
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_matrix_file_has_no_levels_and_says_so() {
    let sim = run(&["simulate", "--count", "20"], b"");
    assert!(sim.status.success());
    let dir = std::env::temp_dir().join(format!("emtrack-view-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("m.txt");
    std::fs::write(&file, &sim.stdout).unwrap();
    let r = start(&[
        "view",
        "--http",
        "0",
        "--input",
        file.to_str().unwrap(),
        "--loop",
    ]);
    let e = &events(&r, 2)[1];
    assert_eq!(e["channels"], Value::Null);
    assert!(
        e["note"].as_str().unwrap().contains("no raw samples"),
        "{e}"
    );
    assert_eq!(e["sensors"][0]["s"].as_array().unwrap().len(), 3);
    drop(r);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn garbage_requests_get_a_4xx_and_the_view_goes_on() {
    let r = start(&["view", "--http", "0"]);
    for garbage in [
        b"\x00\x01\x02\xff\xfe\r\n\r\n".as_slice(),
        b"NOT HTTP AT ALL\r\n\r\n",
        b"GET /../../etc/passwd HTTP/1.1\r\n\r\n",
        b"POST /events HTTP/1.1\r\nContent-Length: 3\r\n\r\nabc",
    ] {
        let answer = get(r.addr, garbage);
        let status: u16 = answer.get(9..12).and_then(|s| s.parse().ok()).unwrap_or(0);
        assert!((400..500).contains(&status), "{garbage:?}: {answer:?}");
    }
    assert_eq!(events(&r, 2).len(), 2, "still streaming");
}

#[test]
fn serve_http_shows_what_serve_streams() {
    let r = start(&["serve", "--listen", "0", "--http", "0", "--demo", "tools"]);
    let e = &events(&r, 2)[1];
    assert_eq!(e["source"], "demo tools (signal matrices)");
    assert_eq!(e["transforms"].as_array().unwrap().len(), 4);
    assert_eq!(e["channels"], Value::Null);
}

/// `serve --demo tools --filter kalman` (refused before issue 15's follow-up): the
/// tools demo's sensors are filtered per sensor and streamed as before, the four PLUS
/// transforms per frame (the jitter it removes: `emtrack-stream`'s tools-demo tests).
#[test]
fn serve_tools_demo_takes_a_filter() {
    let r = start(&[
        "serve", "--listen", "0", "--http", "0", "--demo", "tools", "--filter", "kalman",
    ]);
    let e = &events(&r, 3)[2];
    let t = e["transforms"].as_array().unwrap();
    assert_eq!(t.len(), 4);
    assert!(t.iter().all(|t| t["status"] == "OK"), "{t:?}");
    let o = run(
        &[
            "serve",
            "--demo",
            "tools",
            "--filter",
            "none",
            "--predict-ms",
            "5",
        ],
        b"",
    );
    assert_eq!(
        o.status.code(),
        Some(2),
        "a setting of another filter stays refused"
    );
}

#[test]
fn conflicting_sources_are_usage_errors() {
    let o = run(&["view", "--demo", "tools", "--capture", "x.wav"], b"");
    assert_eq!(o.status.code(), Some(2));
    let o = run(&["view", "--http", "not-an-address"], b"");
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_captures_levels_are_its_samples_peak_and_rms_per_channel() {
    let dir = std::env::temp_dir().join(format!("emtrack-view-cap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("c.f32");
    let path = file.to_str().unwrap();
    let sim = run(
        &["simulate", "--count", "40", "--capture", path, "--raw-f32"],
        b"",
    );
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let samples: Vec<f32> = std::fs::read(&file)
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let r = start(&[
        "view",
        "--http",
        "0",
        "--capture",
        path,
        "--raw-f32",
        "--loop",
    ]);
    let ev = events(&r, 5);
    // Frames of 3 slots × 200 samples × 3 channels from sample 0 (the defaults); the
    // loop's second pass numbers its frames on.
    let full_scale = 250_000.0;
    for e in &ev {
        let k = (e["frame"].as_u64().unwrap() % 40) as usize;
        let frame = &samples[k * 1800..(k + 1) * 1800];
        let channels = e["channels"].as_array().unwrap();
        assert_eq!(channels.len(), 3);
        for (c, level) in channels.iter().enumerate() {
            let x: Vec<f64> = frame
                .iter()
                .skip(c)
                .step_by(3)
                .map(|v| f64::from(*v))
                .collect();
            let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs())) / full_scale;
            let rms = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt() / full_scale;
            assert!(
                (level["peak_fs"].as_f64().unwrap() - peak).abs() < 1e-12,
                "{level} vs {peak}"
            );
            assert!(
                (level["rms_fs"].as_f64().unwrap() - rms).abs() < 1e-9,
                "{level} vs {rms}"
            );
            assert_eq!(level["clipped"], 0);
        }
        assert_eq!(e["sensors"][0]["status"], Value::Null, "unclassified");
        assert!(e["sensors"][0]["position_m"].is_array());
    }
    drop(r);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_clipping_capture_shows_its_clipped_samples() {
    // A full scale below the signal: every channel clips.
    let r = start(&["view", "--http", "0", "--full-scale", "2000"]);
    let e = &events(&r, 3)[2];
    let channels = e["channels"].as_array().unwrap();
    assert!(
        channels.iter().all(|c| c["clipped"].as_u64().unwrap() > 0),
        "{channels:?}"
    );
    assert!(e["sensors"][0]["clipped"].as_u64().unwrap() > 0);
}

#[test]
fn a_plus_recording_is_shown_as_its_transforms_without_levels() {
    // Written by PLUS (PlusLibData): ToolToTracker at (10, 20, z) mm, z a whole number of
    // millimetres from 30 to 39.
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../emtrack-io/tests/data/SyntheticTrackerBuffer20.igs.mha"
    );
    let r = start(&["view", "--http", "0", "--replay", file, "--loop"]);
    for e in events(&r, 4) {
        assert_eq!(e["channels"], Value::Null);
        let tool = &e["sensors"][0];
        assert_eq!(tool["name"], "Tool");
        let p = tool["position_m"].as_array().unwrap();
        let z_mm = p[2].as_f64().unwrap() * 1000.0;
        assert!((p[0].as_f64().unwrap() - 0.010).abs() < 1e-12, "{p:?}");
        assert!((p[1].as_f64().unwrap() - 0.020).abs() < 1e-12, "{p:?}");
        assert!(
            (z_mm - z_mm.round()).abs() < 1e-9 && (30.0..=39.0).contains(&z_mm),
            "{z_mm}"
        );
        assert_eq!(e["transforms"][0]["device"], "ToolToTracker");
    }
}

/// Regression (robustness leftovers, defect 4): `serve` and `view` declared their
/// source flags twice and had drifted (`serve --demo … --replay F` streamed the
/// replay and ignored the demo; `view` refused it). One shared struct: the same flags,
/// the same help lines, the same conflicts.
#[test]
fn serve_and_view_share_their_source_flags() {
    let help = |cmd: &str| {
        let o = crate::common::run(&[cmd, "--help"], "");
        assert!(o.status.success());
        String::from_utf8(o.stdout).unwrap()
    };
    let (serve, view) = (help("serve"), help("view"));
    let flag_lines = |h: &str, flag: &str| -> Vec<String> {
        let lines: Vec<&str> = h.lines().collect();
        let start = lines
            .iter()
            .position(|l| {
                let t = l.trim_start();
                t == flag || t.starts_with(&format!("{flag} "))
            })
            .unwrap_or_else(|| panic!("{flag}"));
        lines[start..]
            .iter()
            .take_while(|l| !l.trim().is_empty())
            .map(|l| l.to_string())
            .collect()
    };
    for flag in [
        "--demo",
        "--input",
        "--capture",
        "--replay",
        "--record",
        "--rate-hz",
        "--loop",
        "--count",
        "--demo-poses",
        "--seed",
        "--filter",
        "--multiplex",
    ] {
        assert_eq!(flag_lines(&serve, flag), flag_lines(&view, flag), "{flag}");
    }
    for cmd in ["serve", "view"] {
        let o = crate::common::run(&[cmd, "--demo", "tools", "--replay", "x.igs.mha"], "");
        assert_eq!(o.status.code(), Some(2), "{cmd}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("--demo") && err.contains("--replay"),
            "{cmd}: {err}"
        );
    }
}
