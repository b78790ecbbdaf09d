//! What the commands that stream poses over OpenIGTLink share (`serve`, and `track`
//! with `--igtl`): option values and checks, and a capture read on its own thread with
//! the command line's single sensor. Pacing, timestamps, signals and the stream itself
//! are `emtrack-stream`'s ([`emtrack_stream::clock`], [`emtrack_stream::pose_stream`]).

use std::path::Path;

pub use emtrack_stream::Pace;
pub use emtrack_stream::pose_stream::{PoseStream, install_signal_handlers, shut_down};
use emtrack_stream::source::capture_thread;

use crate::capture_args::{CaptureArgs, CapturePoses, Emit, SensorsArgs};
use crate::cli_args::TrackingArgs;

/// A capture tracked on its own thread, errors as the binary reports them.
pub type CaptureSource = capture_thread::CaptureSource<anyhow::Error>;

/// `--rate-hz R`: a finite number ≥ 0 (0: as fast as possible).
pub fn rate_value(text: &str) -> Result<f64, String> {
    let r: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a rate in Hz"))?;
    if !(r.is_finite() && r >= 0.0) {
        return Err(format!(
            "{text:?}: a rate must be a finite number ≥ 0 (0: as fast as possible)"
        ));
    }
    Ok(r)
}

/// `--wait-clients` beyond `--max-clients` would wait for ever.
pub fn check_wait_clients(
    wait_clients: usize,
    igtl: &crate::cli_args::IgtlArgs,
) -> anyhow::Result<()> {
    if wait_clients > igtl.max_clients {
        return Err(crate::cli_args::UsageError(format!(
            "--wait-clients {wait_clients}: more than --max-clients {}",
            igtl.max_clients
        ))
        .into());
    }
    Ok(())
}

/// Starts reading `path` (`-`: standard input) on its own thread, opened (header,
/// gains and coil files, the tracker configuration) there. With `repeat`, the file is played again and again,
/// frame times going on from the end of the previous pass.
pub fn spawn_capture(
    path: &Path,
    options: &CaptureArgs,
    tracking: &TrackingArgs,
    sensors: &SensorsArgs,
    repeat: bool,
) -> anyhow::Result<CaptureSource> {
    let path = path.to_path_buf();
    let options = options.clone();
    let tracking = tracking.clone();
    let config = sensors.tracker_config.clone();
    let name = path.display().to_string();
    let open = move || {
        CapturePoses::open_stage(&path, &options, &tracking, config.as_deref(), Emit::Poses)
            .map(CapturePoses::into_inner)
    };
    Ok(CaptureSource::spawn(name, open, repeat)?)
}
