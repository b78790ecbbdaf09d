//! `emtrack calibrate`: gains (and the transmitter offset) from three known points (the
//! paper, eq. 18–20), from hardware parameters (eq. 1–2), or from any number of known
//! poses by least squares; simulators for their inputs; and the accuracy study.

//!
//! Each subcommand's arguments, input and summary are in a submodule; the workflows are
//! in `emtrack_calib`.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use anyhow::Context;
use emtrack_core::calibration::Weighting;
use emtrack_core::nalgebra::{Matrix3, Vector3};

mod phase;
mod points;
mod simulate;
mod three_point;

/// Measure the gains: three known points (the paper), hardware parameters, or known poses.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: Sub,
}

#[derive(clap::Subcommand, Debug)]
pub enum Sub {
    /// The paper's method (eq. 18–20): three signal matrices measured at P0 = (0, b, 0),
    /// P1 = (a, b, 0), P2 = (−a, b, 0) of the lab frame (in that order, sensor aligned
    /// with the lab axes) → all nine gains and the transmitter offset (Δx, Δy, Δz).
    ThreePoint(three_point::ThreePointArgs),
    /// Gains from the hardware parameters (eq. 1–2): turns, areas, currents, carrier
    /// frequency, amplifier gains.
    Hardware(three_point::HardwareArgs),
    /// Least squares from known poses: JSON lines {"position_m", "quat_wxyz", "s"}.
    ///
    /// Fits the nine gains (at least 2 points), the rank-one K·Cᵀ (at least 1), and with
    /// --fit-offset the transmitter offset (12 or 8 unknowns); writes the standard errors,
    /// the residual RMS and the points that do not fit (weighted residual above 5× the
    /// median; excluded and refitted unless --keep-outliers), with their line numbers.
    /// With --fit-coils: the gains and every coil's centre and axis (a coil file).
    Points(points::PointsArgs),
    /// Phase offsets of the receiver channels and transmitter slots from a capture at
    /// any fixed pose (or any poses): writes receiver_phase_deg and
    /// transmitter_phase_deg beside the gains of --gains, for `track --gains CAL.toml`.
    Phase(Box<phase::PhaseArgs>),
    /// From a motion stage or robot: records {"stage_from_mover", "s"} → the coils
    /// (gains, centres, axes) and both frames, stage_from_transmitter and
    /// mover_from_sensor, fitted jointly (docs/design.md, "Calibrating your own tracker
    /// on a stage or robot"). Reports the residual (overall, per file, worst records),
    /// the condition and the standard errors; refuses a poor or undetermined fit unless
    /// --force.
    Stage(super::stage::StageArgs),
    /// A tool's tip offset (tip_from_sensor_m) and the pivot point from poses of the tool
    /// pivoting about its tip (pose records of `solve`/`track`), with the RMS error;
    /// refuses a motion that does not determine the tip and says which range is missing.
    Pivot(super::pivot::PivotArgs),
    /// Pose records of a tool pivoting about a point (the input of `simulate --poses`).
    SimulatePivot(super::pivot::SimPivotArgs),
    /// Paired-point rigid registration (closed form): lab_from_tracker from the same
    /// points measured by the tracker and known in the lab, with the FRE per point and
    /// overall; for `--output-frame lab --registration FILE`.
    Register(super::register::RegisterArgs),
    /// Stage records of a known truth (a coil file with [stage] frames): the input of
    /// `calibrate stage`, on a grid like the ILEMT medium grid, three sensor fixtures.
    SimulateStage(super::stage::SimStageArgs),
    /// Signal matrices of the three-point setup (the input of `calibrate three-point`).
    SimulateThreePoint(simulate::SimThreePointArgs),
    /// Known-pose records (the input of `calibrate points`): random poses 0.15–0.5 m
    /// from the transmitter, any direction and orientation.
    SimulatePoints(simulate::SimPointsArgs),
    /// Accuracy of the gains (and of the poses they give) from the three points vs N
    /// known poses, at 0.01 %, 0.1 % and 1 % noise: a Markdown table.
    Study(simulate::StudyArgs),
}

/// A finite, non-zero distance in metres (`a = 0` would put P1 and P2 on P0).
fn nonzero_distance(text: &str) -> Result<f64, String> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a distance in metres"))?;
    if v.is_finite() && v != 0.0 {
        Ok(v)
    } else {
        Err(format!(
            "{text:?}: must be a finite non-zero distance (a = 0 puts P1 and P2 on P0)"
        ))
    }
}

/// `--a`: [`nonzero_distance`], with a warning when implausibly large (mm for m?).
fn distance_a(text: &str) -> Result<f64, String> {
    let v = nonzero_distance(text)?;
    crate::cli_args::warn_if_implausible_distance("--a", v);
    Ok(v)
}

/// `--b`: as [`distance_a`].
fn distance_b(text: &str) -> Result<f64, String> {
    let v = nonzero_distance(text)?;
    crate::cli_args::warn_if_implausible_distance("--b", v);
    Ok(v)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ZSign {
    Auto,
    #[value(name = "+", alias = "positive")]
    Positive,
    #[value(name = "-", alias = "negative")]
    Negative,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Weights {
    Relative,
    Uniform,
}

fn parse_vec3(text: &str) -> Result<Vector3<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected three numbers x,y,z (metres)"))?;
    if v.len() != 3 || !v.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "{text:?}: expected three finite numbers x,y,z (metres)"
        ));
    }
    for x in &v {
        crate::cli_args::warn_if_implausible_distance("--offset", *x);
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    match &args.command {
        Sub::ThreePoint(a) => three_point::run_three_point(a),
        Sub::Hardware(a) => three_point::run_hardware(a),
        Sub::Points(a) => points::run_points(a),
        Sub::Phase(a) => phase::run_phase(a),
        Sub::Stage(a) => super::stage::run_stage(a),
        Sub::SimulateStage(a) => super::stage::run_simulate_stage(a),
        Sub::Pivot(a) => super::pivot::run_pivot(a),
        Sub::SimulatePivot(a) => super::pivot::run_simulate_pivot(a),
        Sub::Register(a) => super::register::run_register(a),
        Sub::SimulateThreePoint(a) => simulate::run_sim_three_point(a),
        Sub::SimulatePoints(a) => simulate::run_sim_points(a),
        Sub::Study(a) => simulate::run_study(a),
    }
}

fn open_input(path: &Path) -> anyhow::Result<(Box<dyn BufRead>, String)> {
    crate::cli_args::check_input_file(path)?;
    if path.as_os_str() == "-" {
        Ok((Box::new(BufReader::new(std::io::stdin())), "<stdin>".into()))
    } else {
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        Ok((Box::new(BufReader::new(file)), path.display().to_string()))
    }
}

/// Where the human summary of a calibration goes: stdout, or stderr when the file
/// itself is written to stdout (`--output -`), so that stdout is the file alone.
fn summary_out(output: &Path) -> Box<dyn Write> {
    if crate::output::is_stdout(output) {
        Box::new(std::io::stderr())
    } else {
        Box::new(std::io::stdout().lock())
    }
}

fn print_gains(
    out: &mut impl Write,
    g: &Matrix3<f64>,
    err: Option<&Matrix3<f64>>,
) -> std::io::Result<()> {
    writeln!(
        out,
        "gains G[r][t] (rows receiver x, y, z; columns transmitter x, y, z):"
    )?;
    for r in 0..3 {
        write!(out, " ")?;
        for t in 0..3 {
            match err {
                Some(e) => write!(out, "  {:>12.6} ± {:<9.3e}", g[(r, t)], e[(r, t)])?,
                None => write!(out, "  {:>14.8e}", g[(r, t)])?,
            }
        }
        writeln!(out)?;
    }
    Ok(())
}

/// Prints a fit's residual line, and warns on stderr (with `hint`) when a relative
/// residual above 2 % says the model does not describe the points.
fn report_residual(
    out: &mut impl Write,
    name: &str,
    residual_rms: f64,
    weighting: Weighting,
    hint: &str,
) -> std::io::Result<()> {
    let relative = weighting == Weighting::Relative;
    writeln!(
        out,
        "residual RMS {residual_rms:.3e} ({})",
        if relative { "relative" } else { "signal units" }
    )?;
    if relative && residual_rms > 0.02 {
        eprintln!(
            "emtrack: warning: {name}: residual RMS {residual_rms:.1e} of the signal: {hint}"
        );
    }
    Ok(())
}
