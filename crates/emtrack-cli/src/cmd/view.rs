//! `emtrack view`: the live view in a browser (docs/reference.md §4.15). The sources and
//! the stream are `serve`'s ([`super::serve::run_to`]) without OpenIGTLink; the demo is
//! simulated down to raw samples, so the page's levels, clipping and signal matrices are
//! the demodulator's own. The server and the page are `emtrack_stream::http`'s.

use std::net::SocketAddr;

use clap::Parser;
use emtrack_sim::Noise;
use emtrack_sim::demo::DemoReceiver;

use super::serve::{self, Outputs};
use crate::capture::DEFAULT_FULL_SCALE;
use crate::cli_args::listen_value;

/// Show the tracker live in a web browser: the sensors and tools in 3D with a trail,
/// the pose readout, per-channel signal levels and clipping, the signal-matrix heat
/// map, lock, status, residual and quadrature per sensor, and plots of position and
/// jitter, updated by server-sent events. The page is served by emtrack itself (no
/// network access needed). The source is the demo, simulated down to the receiver's raw
/// samples (100 kHz, 16-bit, noise and hum) and demodulated and tracked live (by
/// default the figure-eight; --demo tools: a pivoting stylus and a reference), a raw
/// capture (--capture), a file of signal matrices (--input) or a recording (--replay).
/// Stops at the end of the source, after --count frames, or on SIGINT/SIGTERM.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Address of the page: HOST:PORT, or a port (loopback). 0.0.0.0:PORT serves every
    /// interface; port 0 picks a free port (printed on stderr).
    #[arg(long, value_name = "ADDR", value_parser = listen_value, default_value = "127.0.0.1:18945")]
    pub http: SocketAddr,
    /// The pose source and what is done with it (`serve`'s).
    #[command(flatten)]
    pub source: serve::SourceArgs,
    /// Demo: white noise per raw sample, SIGMA (signal units) or P% of the full scale.
    #[arg(long, value_name = "SIGMA|P%", value_parser = Noise::parse, default_value = "0.02%")]
    pub sample_noise: Noise,
    /// Demo: 50 Hz mains hum (peak), signal units or P% of the full scale.
    #[arg(long, value_parser = Noise::parse, default_value = "1%")]
    pub hum: Noise,
}

/// `serve`'s defaults, to be filled in from `view`'s flags.
#[derive(Parser)]
struct ServeDefaults {
    #[command(flatten)]
    serve: serve::Args,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let mut s = ServeDefaults::try_parse_from(["serve"])
        .map_err(|e| anyhow::anyhow!("serve's defaults: {e}"))?
        .serve;
    s.http = Some(args.http);
    s.source = args.source.clone();
    let receiver = DemoReceiver {
        noise: args.sample_noise,
        hum: args.hum,
        seed: args.source.seed,
        full_scale: DEFAULT_FULL_SCALE,
    };
    serve::run_to(
        &s,
        Outputs {
            igtl: false,
            raw_demo: Some(receiver),
        },
    )
}
