//! `emtrack demo` (and plain `emtrack`): the paper's hardware simulated along the
//! built-in trajectory, tracked with the isotropic and the anisotropic model.

use std::time::Instant;

use emtrack_core::{GainMatrix, HemisphereMode, Tracker};
use rand::{SeedableRng, rngs::StdRng};

use crate::sim::{ErrorStats, Noise, demo_trajectory, simulate};

/// Simulate the paper's hardware (Table 1 gains) along a built-in trajectory with
/// measurement noise, track it with the isotropic and the anisotropic model, and print
/// an accuracy summary.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Number of poses along the trajectory.
    #[arg(long, default_value_t = 2000)]
    pub poses: usize,
    /// Measurement noise: SIGMA in signal units or P% of each matrix's largest element.
    #[arg(long, value_parser = Noise::parse, default_value = "0.1%")]
    pub noise: Noise,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

impl Default for Args {
    fn default() -> Self {
        Self {
            poses: 2000,
            noise: Noise::Relative(0.001),
            seed: 1,
        }
    }
}

/// Accuracy of one model along the trajectory.
#[derive(Debug, Clone, Copy, Default)]
pub struct Summary {
    pub position_m: ErrorStats,
    pub attitude_rad: ErrorStats,
    pub failures: usize,
}

/// Tracks the trajectory with `model_gains` from signals made with `true_gains`.
pub fn track(args: &Args, true_gains: &GainMatrix, model_gains: &GainMatrix) -> Summary {
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut tracker = Tracker::new(*model_gains, HemisphereMode::default());
    let mut summary = Summary::default();
    for truth in demo_trajectory(args.poses) {
        let s = simulate(true_gains, &truth, args.noise, &mut rng);
        match tracker.solve(&s) {
            Ok(solved) => {
                summary
                    .position_m
                    .push((solved.pose.position_m - truth.position_m).norm());
                summary
                    .attitude_rad
                    .push(solved.pose.attitude_error_rad(&truth));
            }
            Err(_) => summary.failures += 1,
        }
    }
    summary
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.poses > 0, "--poses must be at least 1");
    let start = Instant::now();
    let gains = GainMatrix::paper_simulation();
    let isotropic = GainMatrix::paper_simulation_isotropic();
    let iso = track(args, &gains, &isotropic);
    let aniso = track(args, &gains, &gains);
    let elapsed = start.elapsed();
    println!("emtrack demo: the paper's hardware (Table 1 gains), dipole model, simulated");
    println!(
        "  {} poses along a figure-eight 0.16–0.44 m in front of the transmitter,",
        args.poses
    );
    println!(
        "  turning ±60° yaw, ±40° pitch, ±90° roll; noise {}, seed {}",
        args.noise, args.seed
    );
    println!("  signal matrices → closed-form solver (paper eq. 7–17) → poses\n");
    println!(
        "  {:<34} {:>12} {:>12} {:>12} {:>12}",
        "model", "pos RMS mm", "pos max mm", "att RMS °", "att max °"
    );
    for (name, s) in [
        ("isotropic (362.36 on every pair)", &iso),
        ("anisotropic (Table 1 gains)", &aniso),
    ] {
        println!(
            "  {:<34} {:>12.3} {:>12.3} {:>12.3} {:>12.3}",
            name,
            s.position_m.rms() * 1e3,
            s.position_m.max() * 1e3,
            s.attitude_rad.rms().to_degrees(),
            s.attitude_rad.max().to_degrees()
        );
        if s.failures > 0 {
            println!("    ({} poses could not be solved)", s.failures);
        }
    }
    println!(
        "\n  The anisotropic model cuts the position RMS by {:.0}× and the attitude RMS by {:.0}×;",
        iso.position_m.rms() / aniso.position_m.rms(),
        iso.attitude_rad.rms() / aniso.attitude_rad.rms()
    );
    println!(
        "  what remains is measurement noise. ({:.2} s)",
        elapsed.as_secs_f64()
    );
    println!(
        "\n  Next: `emtrack paper` (Table 2), `emtrack simulate --help`, `emtrack solve --help`."
    );
    Ok(())
}
