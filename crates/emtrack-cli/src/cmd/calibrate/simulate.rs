//! `calibrate simulate-three-point`, `simulate-points` and `study`: the arguments and
//! the output; the simulations are `emtrack_calib::{simulate, study}`.

use std::io::Write;
use std::path::PathBuf;

use emtrack_calib::simulate::{known_poses, three_point_matrices};
use emtrack_core::calibration::ThreePointSetup;
use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_io::GainSource;
use emtrack_io::points_input::point_line;
use emtrack_sim::Noise;

use super::{distance_a, distance_b, parse_vec3};
use crate::cli_args::{gains_value, load_coil_model, load_gains};

#[derive(clap::Args, Debug)]
pub struct SimThreePointArgs {
    /// a in metres.
    #[arg(long, allow_hyphen_values = true, value_parser = distance_a)]
    pub a: f64,
    /// b in metres.
    #[arg(long, allow_hyphen_values = true, value_parser = distance_b)]
    pub b: f64,
    /// Transmitter centre in the lab frame, dx,dy,dz in metres.
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true)]
    pub offset: Vector3<f64>,
    /// Gains: a named set or a calibration file.
    #[arg(long, short, value_parser = gains_value, default_value = "paper")]
    pub gains: GainSource,
    /// Noise on each signal matrix: SIGMA in signal units, or P% of each matrix's
    /// largest element. (--noise is the old name, same meaning.)
    #[arg(long = "matrix-noise", visible_alias = "noise", value_name = "SIGMA|P%", value_parser = Noise::parse, default_value = "0")]
    pub noise: Noise,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

#[derive(clap::Args, Debug)]
pub struct SimPointsArgs {
    /// Number of poses, at least 1.
    #[arg(long, default_value_t = 40, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub count: usize,
    /// Gains: a named set or a calibration file.
    #[arg(long, short, value_parser = gains_value, default_value = "paper")]
    pub gains: GainSource,
    /// Transmitter centre in the lab frame, dx,dy,dz in metres: positions are written
    /// in the lab frame (p + Δ).
    #[arg(long, value_parser = parse_vec3, allow_hyphen_values = true, default_value = "0,0,0")]
    pub offset: Vector3<f64>,
    /// Noise on each signal matrix: SIGMA in signal units, or P% of each matrix's
    /// largest element. (--noise is the old name, same meaning.)
    #[arg(long = "matrix-noise", visible_alias = "noise", value_name = "SIGMA|P%", value_parser = Noise::parse, default_value = "0")]
    pub noise: Noise,
    /// Seed of the pose and noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulate characterized coils (a coil file) instead of the dipole model with
    /// --gains (the input of `calibrate points --fit-coils`).
    #[arg(long, conflicts_with = "gains")]
    pub coils: Option<PathBuf>,
}

#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Seed (same seed, same table).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Trials per cell, 1 to 100000.
    #[arg(long, default_value_t = 20, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    pub trials: usize,
}

fn write_matrix(out: &mut impl Write, s: &Matrix3<f64>) -> std::io::Result<()> {
    let v: Vec<String> = (0..9).map(|i| format!("{}", s[(i / 3, i % 3)])).collect();
    writeln!(out, "{}", v.join(" "))
}

pub(super) fn run_sim_three_point(args: &SimThreePointArgs) -> anyhow::Result<()> {
    let gains = load_gains(&args.gains)?;
    let setup = ThreePointSetup::new(args.a, args.b);
    let s = three_point_matrices(&gains, &setup, &args.offset, args.noise, args.seed)?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    writeln!(
        out,
        "# three-point setup: P0 = (0, b, 0), P1 = (a, b, 0), P2 = (-a, b, 0); a = {} m, b = {} m, offset = ({}, {}, {}) m",
        args.a, args.b, args.offset.x, args.offset.y, args.offset.z
    )?;
    for m in &s {
        write_matrix(&mut out, m)?;
    }
    out.flush()?;
    Ok(())
}

pub(super) fn run_sim_points(args: &SimPointsArgs) -> anyhow::Result<()> {
    let coils = args.coils.as_deref().map(load_coil_model).transpose()?;
    let gains = load_gains(&args.gains)?;
    let points = known_poses(
        coils.as_ref(),
        &gains,
        args.count,
        &args.offset,
        args.noise,
        args.seed,
    )?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for obs in &points {
        writeln!(out, "{}", point_line(obs))?;
    }
    out.flush()?;
    Ok(())
}

pub(super) fn run_study(args: &StudyArgs) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "<!-- emtrack calibrate study --seed {} --trials {} -->",
        args.seed, args.trials
    )?;
    out.write_all(emtrack_calib::study::study(args.seed, args.trials).as_bytes())?;
    Ok(())
}
