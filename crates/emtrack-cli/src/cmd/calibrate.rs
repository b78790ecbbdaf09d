//! `emtrack calibrate`: gains (and the transmitter offset) from three known points (the
//! paper, eq. 18–20), from hardware parameters (eq. 1–2), or from any number of known
//! poses by least squares; simulators for their inputs; and the accuracy study.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use emtrack_core::calibration::{
    CoilFit, FitResult, GainModel, Observation, OffsetZSign, PointsFit, ThreePointSetup, Weighting,
    point_residual, three_point, three_point_signals,
};
use emtrack_core::nalgebra::{Matrix3, Rotation3, Vector3};
use emtrack_core::{CoilModel, GainMatrix, Pose, signal_matrix};
use emtrack_io::points_input::{point_line, read_points};
use emtrack_io::{CalibrationFile, GainSource, MatrixReader, rfc3339_utc};
use rand::{Rng, SeedableRng, rngs::StdRng};

use crate::cli_args::{gains_value, load_coil_model, load_gains};
use crate::sim::Noise;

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
    ThreePoint(ThreePointArgs),
    /// Gains from the hardware parameters (eq. 1–2): turns, areas, currents, carrier
    /// frequency, amplifier gains.
    Hardware(HardwareArgs),
    /// Least squares from known poses: JSON lines {"position_m", "quat_wxyz", "s"}.
    ///
    /// Fits the nine gains (at least 2 points), the rank-one K·Cᵀ (at least 1), and with
    /// --fit-offset the transmitter offset (12 or 8 unknowns); writes the standard errors,
    /// the residual RMS and the points that do not fit (weighted residual above 5× the
    /// median; excluded and refitted unless --keep-outliers), with their line numbers.
    /// With --fit-coils: the gains and every coil's centre and axis (a coil file).
    Points(PointsArgs),
    /// Phase offsets of the receiver channels and transmitter slots from a capture at
    /// any fixed pose (or any poses): writes receiver_phase_deg and
    /// transmitter_phase_deg beside the gains of --gains, for `track --gains CAL.toml`.
    Phase(Box<PhaseArgs>),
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
    SimulateThreePoint(SimThreePointArgs),
    /// Known-pose records (the input of `calibrate points`): random poses 0.15–0.5 m
    /// from the transmitter, any direction and orientation.
    SimulatePoints(SimPointsArgs),
    /// Accuracy of the gains (and of the poses they give) from the three points vs N
    /// known poses, at 0.01 %, 0.1 % and 1 % noise: a Markdown table.
    Study(StudyArgs),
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

#[derive(clap::Args, Debug)]
pub struct ThreePointArgs {
    /// a in metres: P1 and P2 are at x = ±a.
    #[arg(long, allow_hyphen_values = true, value_parser = distance_a)]
    pub a: f64,
    /// b in metres: the points are at y = b.
    #[arg(long, allow_hyphen_values = true, value_parser = distance_b)]
    pub b: f64,
    /// Sign of Δz. The signals cannot tell it when a z coil may be reversed (auto picks
    /// the sign with fewer negative gains and refuses a tie).
    #[arg(long, value_enum, default_value = "auto", allow_hyphen_values = true)]
    pub offset_z_sign: ZSign,
    /// Calibrate even when the offset's x coordinate is zero. The paper's eq. 20 divides
    /// by Δx and is undefined there, so emtrack refuses by default; P1 and P2 (x = ±a)
    /// still determine every gain, and with this flag the least-squares fit uses them.
    #[arg(long)]
    pub allow_zero_dx: bool,
    /// Input: three signal matrices (docs/reference.md §4.1), or - for standard input.
    #[arg(default_value = "-")]
    pub input: PathBuf,
    /// Calibration file to write (TOML, docs/reference.md §4.3), or - for standard output (the
    /// summary then goes to stderr). A regular file is replaced atomically; a symbolic
    /// link's target is written; a device or a named pipe is written in place.
    #[arg(long, short, value_name = "FILE|-")]
    pub output: PathBuf,
}

/// Below this |Δx| (or three of its standard errors) the offset's x coordinate counts as
/// zero, as Δz does in the core's check.
const ZERO_DX_M: f64 = 1e-3;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ZSign {
    Auto,
    #[value(name = "+", alias = "positive")]
    Positive,
    #[value(name = "-", alias = "negative")]
    Negative,
}

#[derive(clap::Args, Debug)]
pub struct HardwareArgs {
    /// Hardware file (TOML): carrier_hz, optional permeability_h_per_m, three
    /// [[transmitter]] tables (turns, area_m2, current_a) and three [[receiver]] tables
    /// (turns, area_m2, amplifier_gain), axes x, y, z in order; - for standard input.
    pub input: PathBuf,
    /// Calibration file to write, or - for standard output (see `three-point --help`).
    #[arg(long, short, value_name = "FILE|-")]
    pub output: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct PointsArgs {
    /// Fit the rank-one form G = K·Cᵀ (5 degrees of freedom) instead of nine gains.
    #[arg(long)]
    pub rank_one: bool,
    /// Fit the transmitter offset Δ too: positions are then lab positions, p = q − Δ.
    #[arg(long)]
    pub fit_offset: bool,
    /// Residual weights: relative (each matrix by its largest element; for noise
    /// proportional to the signal) or uniform (a constant noise floor).
    #[arg(long, value_enum, default_value = "relative")]
    pub weights: Weights,
    /// Keep points that do not fit in the fit (they are still reported).
    #[arg(long)]
    pub keep_outliers: bool,
    /// Characterize the coils: fit the nine gains and every coil's centre and axis
    /// direction (39 unknowns, at least 7 points, poses in the transmitter frame) and
    /// write a coil file for `--model characterized --coils OUT.toml`, with the standard
    /// errors in its [fit] table. No outlier screening.
    #[arg(long, conflicts_with_all = ["rank_one", "fit_offset", "keep_outliers"])]
    pub fit_coils: bool,
    /// Starting coils of --fit-coils (a coil file; its shapes are kept, not fitted).
    /// Default: ideal point coils.
    #[arg(long, requires = "fit_coils")]
    pub coils: Option<PathBuf>,
    /// Input: JSON lines {"position_m": [x,y,z], "quat_wxyz": [w,x,y,z], "s": [[…],[…],[…]]},
    /// or - for standard input.
    #[arg(default_value = "-")]
    pub input: PathBuf,
    /// Instead of the input: the signal matrices of a capture (`track --emit matrices`
    /// output), joined with --poses by frame number.
    #[arg(long, value_name = "M.jsonl", requires = "poses")]
    pub capture_matrices: Option<PathBuf>,
    /// Known poses per frame range, JSON lines {"frames": [FIRST, LAST], "position_m":
    /// [x,y,z], "quat_wxyz": [w,x,y,z]} (or "frame": K): each becomes one point, the mean
    /// of its frames' matrices (frames with an error, clipped samples or no lock are
    /// left out).
    #[arg(long, value_name = "P.jsonl", requires = "capture_matrices")]
    pub poses: Option<PathBuf>,
    /// Calibration file to write, or - for standard output (see `three-point --help`).
    #[arg(long, short, value_name = "FILE|-")]
    pub output: PathBuf,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Weights {
    Relative,
    Uniform,
}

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
        Sub::ThreePoint(a) => run_three_point(a),
        Sub::Hardware(a) => run_hardware(a),
        Sub::Points(a) => run_points(a),
        Sub::Phase(a) => run_phase(a),
        Sub::Stage(a) => super::stage::run_stage(a),
        Sub::SimulateStage(a) => super::stage::run_simulate_stage(a),
        Sub::Pivot(a) => super::pivot::run_pivot(a),
        Sub::SimulatePivot(a) => super::pivot::run_simulate_pivot(a),
        Sub::Register(a) => super::register::run_register(a),
        Sub::SimulateThreePoint(a) => run_sim_three_point(a),
        Sub::SimulatePoints(a) => run_sim_points(a),
        Sub::Study(a) => run_study(a),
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

fn float(v: f64) -> toml::Value {
    toml::Value::Float(v)
}

fn vec3(v: &Vector3<f64>) -> toml::Value {
    toml::Value::Array(v.iter().map(|&x| float(x)).collect())
}

fn mat3(m: &Matrix3<f64>) -> toml::Value {
    toml::Value::Array(
        (0..3)
            .map(|r| toml::Value::Array((0..3).map(|t| float(m[(r, t)])).collect()))
            .collect(),
    )
}

fn text(s: &str) -> toml::Value {
    toml::Value::String(s.to_string())
}

/// The keys every calibration file gets: method, when, by what.
fn provenance(cal: &mut CalibrationFile, method: &str, source: &str) {
    cal.extra.insert("method".into(), text(method));
    cal.extra.insert(
        "created".into(),
        text(&rfc3339_utc(std::time::SystemTime::now())),
    );
    cal.extra.insert(
        "created_by".into(),
        text(concat!("emtrack ", env!("CARGO_PKG_VERSION"))),
    );
    cal.extra.insert("source".into(), text(source));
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

fn gains_of(m: &Matrix3<f64>, what: &str) -> anyhow::Result<GainMatrix> {
    GainMatrix::new(*m).map_err(|e| anyhow::anyhow!("{what}: fitted {e}"))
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

fn run_three_point(args: &ThreePointArgs) -> anyhow::Result<()> {
    let (reader, name) = open_input(&args.input)?;
    let mut s = Vec::new();
    for item in MatrixReader::new(reader, name.clone()) {
        let (line, m) = item?;
        if s.len() == 3 {
            bail!("{name}: line {line}: more than three signal matrices (P0, P1, P2 expected)");
        }
        s.push(m);
    }
    if s.len() != 3 {
        bail!(
            "{name}: expected three signal matrices (P0, P1, P2), found {}",
            s.len()
        );
    }
    let s = [s[0], s[1], s[2]];
    let setup = ThreePointSetup {
        a_m: args.a,
        b_m: args.b,
        z_sign: match args.offset_z_sign {
            ZSign::Auto => OffsetZSign::Auto,
            ZSign::Positive => OffsetZSign::Positive,
            ZSign::Negative => OffsetZSign::Negative,
        },
    };
    let res = three_point(&s, &setup).map_err(|e| match e {
        emtrack_core::calibration::ThreePointError::ZSignAmbiguous => {
            anyhow::anyhow!("{name}: three-point: {e} (--offset-z-sign + or -)")
        }
        e => anyhow::anyhow!("{name}: three-point: {e}"),
    })?;
    let fit = &res.fit;
    let dx = fit.offset_m.x;
    if !args.allow_zero_dx && (dx.abs() < ZERO_DX_M || dx.abs() < 3.0 * fit.offset_std_err_m.x) {
        bail!(
            "{name}: three-point: transmitter offset Δx is zero or too small (Δx ≈ {dx:.2e} m): \
             the paper's eq. 20 divides by Δx and is undefined; offset the transmitter along x, \
             or pass --allow-zero-dx to fit the gains from P1 and P2 (x = ±a) alone"
        );
    }
    crate::cli_args::warn_if_implausible_distance(
        "three-point: fitted transmitter offset |Δ|",
        fit.offset_m.norm(),
    );
    let mut cal = CalibrationFile::new(gains_of(&fit.gains, &name)?);
    cal.transmitter_offset_m = Some([fit.offset_m.x, fit.offset_m.y, fit.offset_m.z]);
    provenance(&mut cal, "three-point", &name);
    let x = &mut cal.extra;
    x.insert(
        "fitted".into(),
        toml::Value::Array(vec![text("gains"), text("transmitter_offset_m")]),
    );
    x.insert("model".into(), text("full"));
    x.insert("points".into(), toml::Value::Integer(3));
    x.insert("a_m".into(), float(args.a));
    x.insert("b_m".into(), float(args.b));
    x.insert("residual_rms".into(), float(fit.residual_rms));
    x.insert(
        "residual_unit".into(),
        text("relative to each matrix's largest element"),
    );
    x.insert("gain_std_err".into(), mat3(&fit.gain_std_err));
    x.insert("offset_std_err_m".into(), vec3(&fit.offset_std_err_m));
    x.insert("noise_sensitivity".into(), float(fit.noise_sensitivity));
    x.insert("closed_form_gains".into(), mat3(&res.closed_form_gains));
    x.insert(
        "closed_form_offset_m".into(),
        vec3(&res.closed_form_offset_m),
    );
    crate::output::write_text(&args.output, &cal.to_toml_string())?;
    let worst = fit.gain_std_err.component_div(&fit.gains.abs()).max();
    if worst > 0.05 {
        eprintln!(
            "emtrack: warning: {name}: some gains are determined only to ±{:.0} % (relative standard error): the three points are noisy or the offset is small; see gain_std_err",
            100.0 * worst
        );
    }

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "three-point calibration (the paper, eq. 18–20, polished on 27 numbers): {}",
        crate::output::display_name(&args.output)
    )?;
    print_gains(&mut out, &fit.gains, Some(&fit.gain_std_err))?;
    let (o, e) = (fit.offset_m, fit.offset_std_err_m);
    writeln!(
        out,
        "transmitter offset (m): {:.6} ± {:.1e}, {:.6} ± {:.1e}, {:.6} ± {:.1e}",
        o.x, e.x, o.y, e.y, o.z, e.z
    )?;
    writeln!(
        out,
        "residual RMS {:.3e} (relative); noise sensitivity {:.2} (relative gain error per relative noise)",
        fit.residual_rms, fit.noise_sensitivity
    )?;
    Ok(())
}

fn run_hardware(args: &HardwareArgs) -> anyhow::Result<()> {
    let (reader, name) = open_input(&args.input)?;
    let text_in =
        emtrack_io::text_file::read_text(reader).with_context(|| format!("cannot read {name}"))?;
    let hw = emtrack_io::hardware_file::parse_hardware(&text_in)
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let err = |e: emtrack_core::GainError| anyhow::anyhow!("{name}: {e}");
    let c = hw.transmitter_factors().map_err(err)?;
    let k = hw.receiver_factors().map_err(err)?;
    let gains = hw.gains().map_err(err)?;
    let mean = gains.mean();
    let mut cal = CalibrationFile::new(gains);
    provenance(&mut cal, "hardware", &name);
    let x = &mut cal.extra;
    x.insert("fitted".into(), toml::Value::Array(vec![text("gains")]));
    x.insert("model".into(), text("rank-one"));
    x.insert(
        "gains_unit".into(),
        text("V·m³ (S in volts for R in metres)"),
    );
    x.insert("transmitter_c_t_m3".into(), vec3(&c));
    x.insert("receiver_k_v_per_t".into(), vec3(&k));
    x.insert("isotropic_mean_v_m3".into(), float(mean));
    x.insert("carrier_hz".into(), float(hw.carrier_hz));
    x.insert(
        "permeability_h_per_m".into(),
        float(hw.permeability_h_per_m),
    );
    crate::output::write_text(&args.output, &cal.to_toml_string())?;

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "gains from hardware (eq. 1–2): {}",
        crate::output::display_name(&args.output)
    )?;
    writeln!(
        out,
        "C_t = μ N I S / 4π (T·m³): {:.6e} {:.6e} {:.6e}",
        c.x, c.y, c.z
    )?;
    writeln!(
        out,
        "K_r = ω n g s (V/T):       {:.6e} {:.6e} {:.6e}",
        k.x, k.y, k.z
    )?;
    print_gains(&mut out, cal.gains.matrix(), None)?;
    writeln!(out, "isotropic (mean of the nine): {mean:.8e} V·m³")?;
    Ok(())
}

/// Outliers: points whose weighted residual is above 5× the median one (and above
/// rounding level), by 0-based index.
fn outliers(fit: &FitResult, obs: &[Observation], weighting: Weighting) -> Vec<usize> {
    if obs.len() < 5 {
        return Vec::new();
    }
    let e: Vec<f64> = obs
        .iter()
        .map(|o| point_residual(&fit.gains, &fit.offset_m, o, weighting))
        .collect();
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    (0..obs.len())
        .filter(|&i| {
            let w = match weighting {
                Weighting::Relative => 1.0 / obs[i].s.amax(),
                Weighting::Uniform => 1.0,
            };
            e[i] > 5.0 * median && e[i] > 1e-9 * w * obs[i].s.norm()
        })
        .collect()
}

fn run_points(args: &PointsArgs) -> anyhow::Result<()> {
    let (records, name) = match (&args.capture_matrices, &args.poses) {
        (Some(m), Some(p)) => (
            join_capture_poses(m, p)?,
            format!("{} + {}", p.display(), m.display()),
        ),
        _ => {
            let (reader, name) = open_input(&args.input)?;
            (read_points(reader, &name)?, name)
        }
    };
    let lines: Vec<u64> = records.iter().map(|r| r.0).collect();
    let all: Vec<Observation> = records.iter().map(|r| r.1).collect();
    let weighting = match args.weights {
        Weights::Relative => Weighting::Relative,
        Weights::Uniform => Weighting::Uniform,
    };
    if args.fit_coils {
        return run_fit_coils(args, &lines, &all, weighting, &name);
    }
    let fitter = PointsFit {
        model: if args.rank_one {
            GainModel::RankOne
        } else {
            GainModel::Full
        },
        fit_offset: args.fit_offset,
        weighting,
        ..PointsFit::default()
    };
    let fit_err = |e: emtrack_core::calibration::FitError, idx: &[usize]| {
        use emtrack_core::calibration::FitError as F;
        match e {
            F::NonFinite { point, .. } | F::ZeroSignal { point } | F::AtCentre { point } => {
                anyhow::anyhow!("{name}: line {}: {e}", lines[idx[point]])
            }
            _ => anyhow::anyhow!("{name}: {e}"),
        }
    };
    // Fit, drop the points that do not fit, refit (until the set is stable).
    let mut used: Vec<usize> = (0..all.len()).collect();
    let subset = |used: &[usize]| used.iter().map(|&i| all[i]).collect::<Vec<_>>();
    let mut fit = fitter.fit(&subset(&used)).map_err(|e| fit_err(e, &used))?;
    let mut flagged = outliers(&fit, &all, weighting);
    if !args.keep_outliers {
        for _ in 0..5 {
            let next: Vec<usize> = (0..all.len()).filter(|i| !flagged.contains(i)).collect();
            if next == used {
                break;
            }
            if next.len() < fitter.min_points() {
                bail!(
                    "{name}: only {} of {} points fit the model (outliers on lines {}); the {} fit needs at least {}",
                    next.len(),
                    all.len(),
                    flagged
                        .iter()
                        .map(|&i| lines[i].to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                    fitter.model.name(),
                    fitter.min_points()
                );
            }
            used = next;
            fit = fitter.fit(&subset(&used)).map_err(|e| fit_err(e, &used))?;
            flagged = outliers(&fit, &all, weighting);
        }
    }
    let outlier_lines: Vec<u64> = flagged.iter().map(|&i| lines[i]).collect();

    let mut cal = CalibrationFile::new(gains_of(&fit.gains, &name)?);
    if args.fit_offset {
        cal.transmitter_offset_m = Some([fit.offset_m.x, fit.offset_m.y, fit.offset_m.z]);
    }
    provenance(&mut cal, "points", &name);
    let x = &mut cal.extra;
    let mut fitted = vec![text("gains")];
    if args.fit_offset {
        fitted.push(text("transmitter_offset_m"));
    }
    x.insert("fitted".into(), toml::Value::Array(fitted));
    x.insert(
        "model".into(),
        text(if args.rank_one { "rank-one" } else { "full" }),
    );
    x.insert(
        "weights".into(),
        text(if weighting == Weighting::Relative {
            "relative"
        } else {
            "uniform"
        }),
    );
    x.insert("points".into(), toml::Value::Integer(fit.points as i64));
    x.insert(
        "points_in_file".into(),
        toml::Value::Integer(all.len() as i64),
    );
    x.insert(
        "outlier_lines".into(),
        toml::Value::Array(
            outlier_lines
                .iter()
                .map(|&l| toml::Value::Integer(l as i64))
                .collect(),
        ),
    );
    x.insert(
        "outliers_excluded".into(),
        toml::Value::Boolean(!args.keep_outliers),
    );
    x.insert("unknowns".into(), toml::Value::Integer(fit.unknowns as i64));
    x.insert("residual_rms".into(), float(fit.residual_rms));
    x.insert(
        "residual_unit".into(),
        text(if weighting == Weighting::Relative {
            "relative to each matrix's largest element"
        } else {
            "signal units"
        }),
    );
    x.insert("gain_std_err".into(), mat3(&fit.gain_std_err));
    if args.fit_offset {
        x.insert("offset_std_err_m".into(), vec3(&fit.offset_std_err_m));
    }
    if let Some((k, c)) = fit.factors {
        x.insert("receiver_k".into(), vec3(&k));
        x.insert("transmitter_c".into(), vec3(&c));
        x.insert(
            "factor_scale".into(),
            text("C_x = 1 (only K·Cᵀ is observable)"),
        );
    }
    crate::output::write_text(&args.output, &cal.to_toml_string())?;

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "least squares, {} gains{}, {} of {} points: {}",
        fitter.model.name(),
        if args.fit_offset {
            " and transmitter offset"
        } else {
            ""
        },
        fit.points,
        all.len(),
        crate::output::display_name(&args.output)
    )?;
    print_gains(&mut out, &fit.gains, Some(&fit.gain_std_err))?;
    if args.fit_offset {
        let (o, e) = (fit.offset_m, fit.offset_std_err_m);
        writeln!(
            out,
            "transmitter offset (m): {:.6} ± {:.1e}, {:.6} ± {:.1e}, {:.6} ± {:.1e}",
            o.x, e.x, o.y, e.y, o.z, e.z
        )?;
    }
    report_residual(
        &mut out,
        &name,
        fit.residual_rms,
        weighting,
        "the model does not fit these points well (an unfitted transmitter offset? wrong poses? --fit-offset, --rank-one)",
    )?;
    if !outlier_lines.is_empty() {
        let l: Vec<String> = outlier_lines.iter().map(|l| l.to_string()).collect();
        writeln!(
            out,
            "points that do not fit (residual > 5× the median), {}: lines {}",
            if args.keep_outliers {
                "kept"
            } else {
                "excluded"
            },
            l.join(", ")
        )?;
        eprintln!(
            "emtrack: warning: {name}: points that do not fit on lines {}",
            l.join(", ")
        );
    }
    Ok(())
}

/// `calibrate points --fit-coils`: the characterization fit, written as a coil file.
fn run_fit_coils(
    args: &PointsArgs,
    lines: &[u64],
    all: &[Observation],
    weighting: Weighting,
    name: &str,
) -> anyhow::Result<()> {
    let start = match &args.coils {
        Some(p) => load_coil_model(p)?,
        None => CoilModel::ideal(GainMatrix::isotropic(1.0)?),
    };
    let fitter = CoilFit {
        weighting,
        ..CoilFit::default()
    };
    let fit = fitter.fit(&start, all).map_err(|e| {
        use emtrack_core::calibration::FitError as F;
        match e {
            F::NonFinite { point, .. } | F::ZeroSignal { point } | F::AtCentre { point } => {
                anyhow::anyhow!("{name}: line {}: {e}", lines[point])
            }
            _ => anyhow::anyhow!("{name}: --fit-coils: {e}"),
        }
    })?;
    let residual_unit = if weighting == Weighting::Relative {
        "relative to each matrix's largest element"
    } else {
        "signal units"
    };
    let mut t = emtrack_io::coils_to_toml_table(&fit.model);
    t.insert("method".into(), text("points-coils"));
    t.insert(
        "created".into(),
        text(&rfc3339_utc(std::time::SystemTime::now())),
    );
    t.insert(
        "created_by".into(),
        text(concat!("emtrack ", env!("CARGO_PKG_VERSION"))),
    );
    t.insert("source".into(), text(name));
    t.insert("points".into(), toml::Value::Integer(fit.points as i64));
    t.insert("unknowns".into(), toml::Value::Integer(fit.unknowns as i64));
    t.insert("residual_rms".into(), float(fit.residual_rms));
    t.insert("residual_unit".into(), text(residual_unit));
    let vecs = |v: &[Vector3<f64>; 3]| toml::Value::Array(v.iter().map(vec3).collect());
    let pairs = |v: &[emtrack_core::nalgebra::Vector2<f64>; 3]| {
        toml::Value::Array(
            v.iter()
                .map(|a| toml::Value::Array(vec![float(a.x), float(a.y)]))
                .collect(),
        )
    };
    let mut f = toml::Table::new();
    f.insert(
        "fitted".into(),
        toml::Value::Array(vec![text("gains"), text("centre_m"), text("axis")]),
    );
    f.insert(
        "start".into(),
        text(&match &args.coils {
            Some(p) => p.display().to_string(),
            None => "ideal point coils".into(),
        }),
    );
    f.insert(
        "weights".into(),
        text(if weighting == Weighting::Relative {
            "relative"
        } else {
            "uniform"
        }),
    );
    f.insert(
        "iterations".into(),
        toml::Value::Integer(fit.iterations as i64),
    );
    f.insert("sigma".into(), float(fit.sigma));
    f.insert("gain_std_err".into(), mat3(&fit.gain_std_err));
    f.insert(
        "transmitter_centre_std_err_m".into(),
        vecs(&fit.transmitter_centre_std_err_m),
    );
    f.insert(
        "receiver_centre_std_err_m".into(),
        vecs(&fit.receiver_centre_std_err_m),
    );
    f.insert(
        "transmitter_axis_std_err_rad".into(),
        pairs(&fit.transmitter_axis_std_err_rad),
    );
    f.insert(
        "receiver_axis_std_err_rad".into(),
        pairs(&fit.receiver_axis_std_err_rad),
    );
    f.insert(
        "axis_std_err_basis".into(),
        text("angles along e1, e2 of each fitted axis n: e1 = the coordinate axis of n's smallest component made perpendicular to n, e2 = n × e1"),
    );
    t.insert("fit".into(), toml::Value::Table(f));
    let out_text = format!(
        "# Coil characterization: emtrack calibrate points --fit-coils (docs/design.md).\n{}",
        toml::to_string(&t).context("serializing the coil file")?
    );
    // What is written must load.
    emtrack_io::coils_from_toml_str(&out_text, &args.output.display().to_string())
        .map_err(|e| anyhow::anyhow!("internal: the fitted coil file does not load: {e}"))?;
    crate::output::write_text(&args.output, &out_text)?;

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "coil characterization (gains, centres, axes; 39 unknowns), {} points, {} iterations: {}",
        fit.points,
        fit.iterations,
        crate::output::display_name(&args.output)
    )?;
    print_gains(
        &mut out,
        fit.model.gains().matrix(),
        Some(&fit.gain_std_err),
    )?;
    let deg = 180.0 / std::f64::consts::PI;
    for (side, coils, ce, ae) in [
        (
            "transmitter",
            fit.model.transmitter(),
            &fit.transmitter_centre_std_err_m,
            &fit.transmitter_axis_std_err_rad,
        ),
        (
            "receiver",
            fit.model.receiver(),
            &fit.receiver_centre_std_err_m,
            &fit.receiver_axis_std_err_rad,
        ),
    ] {
        for (i, c) in coils.iter().enumerate() {
            let (m, e) = (c.centre_m() * 1e3, ce[i] * 1e3);
            let tilt = c.axis()[i].clamp(-1.0, 1.0).acos() * deg;
            writeln!(
                out,
                "{side} {}: centre (mm) {:.4} ± {:.1e}, {:.4} ± {:.1e}, {:.4} ± {:.1e}; axis [{:.6}, {:.6}, {:.6}], {:.4}° off the coordinate axis, ± {:.1e}°, {:.1e}°",
                ["x", "y", "z"][i],
                m.x,
                e.x,
                m.y,
                e.y,
                m.z,
                e.z,
                c.axis().x,
                c.axis().y,
                c.axis().z,
                tilt,
                ae[i].x * deg,
                ae[i].y * deg
            )?;
        }
    }
    report_residual(
        &mut out,
        name,
        fit.residual_rms,
        weighting,
        "the coil model does not fit these points well (wrong poses? a transmitter offset?)",
    )?;
    Ok(())
}

fn write_matrix(out: &mut impl Write, s: &Matrix3<f64>) -> std::io::Result<()> {
    let v: Vec<String> = (0..9).map(|i| format!("{}", s[(i / 3, i % 3)])).collect();
    writeln!(out, "{}", v.join(" "))
}

fn run_sim_three_point(args: &SimThreePointArgs) -> anyhow::Result<()> {
    let gains = load_gains(&args.gains)?;
    let setup = ThreePointSetup::new(args.a, args.b);
    for (k, q) in setup.lab_points().iter().enumerate() {
        if (q - args.offset).norm() == 0.0 {
            bail!("P{k} is at the transmitter centre: the field is singular there");
        }
    }
    let s = three_point_signals(gains.matrix(), &setup, &args.offset);
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    writeln!(
        out,
        "# three-point setup: P0 = (0, b, 0), P1 = (a, b, 0), P2 = (-a, b, 0); a = {} m, b = {} m, offset = ({}, {}, {}) m",
        args.a, args.b, args.offset.x, args.offset.y, args.offset.z
    )?;
    for m in &s {
        write_matrix(&mut out, &args.noise.apply(m, &mut rng))?;
    }
    out.flush()?;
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

/// Random poses, 0.15–0.5 m from the transmitter in any direction, any orientation.
pub fn random_poses(n: usize, rng: &mut impl Rng) -> Vec<Pose> {
    (0..n)
        .map(|_| {
            let d = loop {
                let v = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                let n: f64 = v.norm();
                if n > 0.1 && n <= 1.0 {
                    break v / n;
                }
            };
            let r = rng.random_range(0.15..0.5);
            let rot = Rotation3::from_euler_angles(
                rng.random_range(-3.1..3.1),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.1..3.1),
            );
            Pose::new(d * r, rot)
        })
        .collect()
}

#[derive(serde::Deserialize)]
struct KnownPose {
    #[serde(default)]
    frames: Option<[u64; 2]>,
    #[serde(default)]
    frame: Option<u64>,
    position_m: [f64; 3],
    quat_wxyz: [f64; 4],
}

#[derive(serde::Deserialize)]
struct CaptureMatrix {
    frame: u64,
    #[serde(default)]
    s: Option<[[f64; 3]; 3]>,
    #[serde(default)]
    clipped: u32,
    #[serde(default)]
    lock: Option<String>,
    #[serde(default)]
    error: Option<String>,
}

/// `calibrate points --capture-matrices M --poses P`: one known-pose observation per
/// pose record, the mean of the usable matrices of its frames; numbered by the line
/// of the pose record.
fn join_capture_poses(matrices: &Path, poses: &Path) -> anyhow::Result<Vec<(u64, Observation)>> {
    use emtrack_io::lines::BoundedLines;
    let read = |path: &Path| -> anyhow::Result<Vec<(u64, String)>> {
        let (reader, name) = open_input(path)?;
        let mut lines = BoundedLines::new(reader);
        let mut out = Vec::new();
        while let Some(item) = lines.next_line() {
            let (n, line) = item.map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
            let t = line.trim();
            if !(t.is_empty() || t.starts_with('#')) {
                out.push((n, t.to_string()));
            }
        }
        Ok(out)
    };
    let mname = matrices.display().to_string();
    let pname = poses.display().to_string();
    let mut by_frame = std::collections::BTreeMap::new();
    for (line, text) in read(matrices)? {
        let m: CaptureMatrix = serde_json::from_str(&text).map_err(|e| {
            anyhow::anyhow!("{mname}: line {line}: expected a `track --emit matrices` record {{\"frame\", \"s\", …}}: {e}")
        })?;
        let usable =
            m.error.is_none() && m.clipped == 0 && m.lock.as_deref().is_none_or(|l| l == "locked");
        if let (true, Some(s)) = (usable, m.s) {
            by_frame.insert(m.frame, Matrix3::from_fn(|r, t| s[r][t]));
        }
    }
    let mut out = Vec::new();
    for (line, text) in read(poses)? {
        let p: KnownPose = serde_json::from_str(&text).map_err(|e| {
            anyhow::anyhow!("{pname}: line {line}: expected {{\"frames\": [FIRST, LAST], \"position_m\": [x,y,z], \"quat_wxyz\": [w,x,y,z]}}: {e}")
        })?;
        let [first, last] = match (p.frames, p.frame) {
            (Some(r), None) => r,
            (None, Some(k)) => [k, k],
            _ => {
                bail!("{pname}: line {line}: give either \"frames\": [FIRST, LAST] or \"frame\": K")
            }
        };
        if first > last {
            bail!("{pname}: line {line}: frames [{first}, {last}]: FIRST after LAST");
        }
        let found: Vec<&Matrix3<f64>> = by_frame.range(first..=last).map(|(_, s)| s).collect();
        if found.is_empty() {
            bail!(
                "{pname}: line {line}: no usable matrix in frames {first}..={last} of {mname} (errors, clipped, not locked, or beyond the capture)"
            );
        }
        let mean = found.iter().fold(Matrix3::zeros(), |a, s| a + **s) / found.len() as f64;
        // The same checks as a points file: a unit quaternion.
        let record = serde_json::json!({
            "position_m": p.position_m,
            "quat_wxyz": p.quat_wxyz,
            "s": rows_of(&mean),
        });
        let obs = emtrack_io::points_input::parse_point_line(&record.to_string())
            .map_err(|e| anyhow::anyhow!("{pname}: line {line}: {e}"))?
            .expect("a record");
        out.push((line, obs));
    }
    if out.is_empty() {
        bail!("{pname}: no known poses");
    }
    Ok(out)
}

fn rows_of(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|t| m[(r, t)]))
}

#[derive(clap::Args, Debug)]
pub struct PhaseArgs {
    /// The capture (WAV or raw f32, - for standard input), at any fixed pose.
    #[arg(value_name = "CAPTURE")]
    pub capture: PathBuf,
    #[command(flatten)]
    pub source: crate::cmd::track::CaptureArgs,
    #[command(flatten)]
    pub tracking: crate::cli_args::TrackingArgs,
    /// Calibration file to write (the gains of --gains with the phases beside them), or
    /// - for standard output.
    #[arg(long, short, value_name = "FILE|-")]
    pub output: PathBuf,
}

/// `calibrate phase`.
fn run_phase(args: &PhaseArgs) -> anyhow::Result<()> {
    use crate::cmd::track::{CapturePoses, Emit};
    crate::cli_args::check_input_file(&args.capture)?;
    let mut frames =
        CapturePoses::open_with(&args.capture, &args.source, &args.tracking, Emit::Matrices)?;
    let mut z = Vec::new();
    let mut total = 0u64;
    while let Some(f) = frames.next_frame()? {
        total += 1;
        if f.matrices.error.is_none()
            && f.matrices.clipped == 0
            && let Some(v) = f.z
        {
            z.push(v);
        }
    }
    let name = frames.name().to_string();
    if z.len() < 3 {
        bail!(
            "{name}: {} usable frames of {total} (no error, no clipping, locked): the phase fit needs at least 3",
            z.len()
        );
    }
    let fit = emtrack_dsp::estimate_phases(&z)
        .ok_or_else(|| anyhow::anyhow!("{name}: the phase fit did not converge"))?;
    let mut cal = match &args.tracking.gains {
        GainSource::File(p) => {
            CalibrationFile::load(p).map_err(|e| anyhow::anyhow!("--gains {e}"))?
        }
        GainSource::Named(_) => CalibrationFile::new(load_gains(&args.tracking.gains)?),
    };
    let deg = |v: [f64; 3]| toml::Value::Array(v.iter().map(|x| float(x.to_degrees())).collect());
    let c = fit.correction;
    let x = &mut cal.extra;
    x.insert("receiver_phase_deg".into(), deg(c.receiver_rad));
    x.insert("transmitter_phase_deg".into(), deg(c.transmitter_rad));
    x.insert(
        "phase_frames".into(),
        toml::Value::Integer(fit.frames as i64),
    );
    x.insert("phase_quadrature_rms".into(), float(fit.quadrature_rms));
    x.insert(
        "phase_reference_channel".into(),
        match args.source.reference_channel {
            Some(r) => toml::Value::Integer(r as i64),
            None => text("none"),
        },
    );
    x.insert("phase_source".into(), text(&name));
    x.insert(
        "phase_created".into(),
        text(&rfc3339_utc(std::time::SystemTime::now())),
    );
    crate::output::write_text(&args.output, &cal.to_toml_string())?;
    let mut out = summary_out(&args.output);
    let d = |v: [f64; 3]| {
        format!(
            "{:.3}°, {:.3}°, {:.3}°",
            v[0].to_degrees(),
            v[1].to_degrees(),
            v[2].to_degrees()
        )
    };
    writeln!(
        out,
        "phases from {} of {total} frames of {name}{}: {}",
        fit.frames,
        match args.source.reference_channel {
            Some(r) => format!(" (relative to reference channel {r})"),
            None => String::new(),
        },
        crate::output::display_name(&args.output)
    )?;
    writeln!(out, "receiver x, y, z:    {}", d(c.receiver_rad))?;
    writeln!(out, "transmitter x, y, z: {}", d(c.transmitter_rad))?;
    writeln!(
        out,
        "quadrature left: {:.2e} of the amplitude (RMS){}",
        fit.quadrature_rms,
        if fit.quadrature_rms > 0.01 {
            " — more than 1 %: eddy currents near the coils, or phases that vary with the pose?"
        } else {
            ""
        }
    )?;
    Ok(())
}

fn run_sim_points(args: &SimPointsArgs) -> anyhow::Result<()> {
    let coils = args.coils.as_deref().map(load_coil_model).transpose()?;
    let gains = load_gains(&args.gains)?;
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for pose in random_poses(args.count, &mut rng) {
        let clean = match &coils {
            Some(m) => m.signals(&pose).ok_or_else(|| {
                anyhow::anyhow!("the coil model is undefined at a simulated pose")
            })?,
            None => signal_matrix(&gains, &pose),
        };
        let s = args.noise.apply(&clean, &mut rng);
        let obs = Observation {
            position_m: pose.position_m + args.offset,
            sensor_from_transmitter: pose.sensor_from_transmitter,
            s,
        };
        writeln!(out, "{}", point_line(&obs))?;
    }
    out.flush()?;
    Ok(())
}

// ---------------------------------------------------------------------------------
// The study.

/// The three-point geometry of the study.
pub const STUDY_A_M: f64 = 0.2;
/// The three-point geometry of the study.
pub const STUDY_B_M: f64 = 0.3;
/// The transmitter offset of the study's three-point setup, metres.
pub const STUDY_OFFSET_M: [f64; 3] = [0.05, 0.03, 0.04];
/// The larger Δz of the study's second three-point row, metres.
pub const STUDY_FAR_DZ_M: f64 = 0.15;

#[derive(Default)]
struct Cell {
    gain_sq: f64,
    gain_n: usize,
    gain_max: f64,
    pos_sq: f64,
    att_sq: f64,
    pose_n: usize,
    offset_sq: f64,
    offset_n: usize,
    failures: usize,
}

fn rms(sum: f64, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Pose errors on the study's test trajectory with estimated gains.
fn pose_errors(truth: &GainMatrix, est: &GainMatrix, test: &[Pose], cell: &mut Cell) {
    for pose in test {
        let s = signal_matrix(truth, pose);
        match emtrack_core::closed_form(&s, est, &emtrack_core::Hemisphere::PLUS_X) {
            Ok(p) => {
                cell.pos_sq += (p.position_m - pose.position_m).norm_squared();
                cell.att_sq += p.attitude_error_rad(pose).powi(2);
                cell.pose_n += 1;
            }
            Err(_) => cell.failures += 1,
        }
    }
}

fn gain_errors(truth: &Matrix3<f64>, est: &Matrix3<f64>, cell: &mut Cell) {
    for (e, t) in est.iter().zip(truth.iter()) {
        let rel = (e - t) / t;
        cell.gain_sq += rel * rel;
        cell.gain_max = cell.gain_max.max(rel.abs());
        cell.gain_n += 1;
    }
}

/// The study as Markdown (deterministic for a seed).
pub fn study(seed: u64, trials: usize) -> String {
    let truth = GainMatrix::paper_simulation();
    let g = *truth.matrix();
    let test = crate::sim::demo_trajectory(200);
    let setup = ThreePointSetup::new(STUDY_A_M, STUDY_B_M);
    let offset = Vector3::from(STUDY_OFFSET_M);
    let mut md = String::new();
    md.push_str(&format!(
        "Gains of Table 1; noise Gaussian, σ = the given fraction of each matrix's largest element; {trials} trials per row (seed {seed}).\n\
         Three points: a = {STUDY_A_M} m, b = {STUDY_B_M} m, offset ({}, {}, {}) m (and Δz = {STUDY_FAR_DZ_M} m). Known poses: random, 0.15–0.5 m, any direction and orientation, full 3×3 fit.\n\
         Pose errors: the 200 noise-free poses of the demo trajectory solved with the estimated gains (closed form).\n\n",
        offset.x, offset.y, offset.z
    ));
    md.push_str("| noise | method | gain error RMS (%) | gain error max (%) | offset error RMS (mm) | position RMS (mm) | attitude RMS (°) | failed |\n");
    md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for (ni, noise) in [1e-4, 1e-3, 1e-2].into_iter().enumerate() {
        let far = Vector3::new(offset.x, offset.y, STUDY_FAR_DZ_M);
        let methods: [(&str, Option<Vector3<f64>>, usize); 5] = [
            ("three points", Some(offset), 0),
            ("three points, Δz = 150 mm", Some(far), 0),
            ("10 poses", None, 10),
            ("40 poses", None, 40),
            ("200 poses", None, 200),
        ];
        for (mi, &(method, three, n)) in methods.iter().enumerate() {
            let mut rng = StdRng::seed_from_u64(
                seed.wrapping_mul(1000)
                    .wrapping_add(10 * ni as u64 + mi as u64),
            );
            let mut cell = Cell::default();
            let mut failed_fits = 0;
            for _ in 0..trials {
                let est = if let Some(off) = three {
                    let s = three_point_signals(&g, &setup, &off)
                        .map(|m| Noise::Relative(noise).apply(&m, &mut rng));
                    match three_point(&s, &setup) {
                        Ok(r) => {
                            cell.offset_sq += (r.fit.offset_m - off).norm_squared();
                            cell.offset_n += 1;
                            r.fit.gains
                        }
                        Err(_) => {
                            failed_fits += 1;
                            continue;
                        }
                    }
                } else {
                    let obs: Vec<Observation> = random_poses(n, &mut rng)
                        .into_iter()
                        .map(|p| Observation {
                            position_m: p.position_m,
                            sensor_from_transmitter: p.sensor_from_transmitter,
                            s: Noise::Relative(noise).apply(&signal_matrix(&truth, &p), &mut rng),
                        })
                        .collect();
                    match PointsFit::default().fit(&obs) {
                        Ok(r) => r.gains,
                        Err(_) => {
                            failed_fits += 1;
                            continue;
                        }
                    }
                };
                gain_errors(&g, &est, &mut cell);
                match GainMatrix::new(est) {
                    Ok(e) => pose_errors(&truth, &e, &test, &mut cell),
                    Err(_) => failed_fits += 1,
                }
            }
            let offset_text = if three.is_some() {
                format!("{:.3}", 1e3 * rms(cell.offset_sq, cell.offset_n))
            } else {
                "—".into()
            };
            md.push_str(&format!(
                "| {}% | {} | {:.4} | {:.4} | {} | {:.3} | {:.4} | {} |\n",
                noise * 100.0,
                method,
                100.0 * rms(cell.gain_sq, cell.gain_n),
                100.0 * cell.gain_max,
                offset_text,
                1e3 * rms(cell.pos_sq, cell.pose_n),
                rms(cell.att_sq, cell.pose_n).to_degrees(),
                match (failed_fits, cell.failures) {
                    (0, 0) => "0".to_string(),
                    (f, 0) => format!("{f} of {trials} fits refused"),
                    (f, p) => format!("{f} of {trials} fits refused, {p} poses unsolved"),
                }
            ));
        }
    }

    md.push_str(
        "\nThree points, noise-free: how the determinacy degrades as the offset shrinks. \
                 Sensitivity = largest relative gain standard error per unit relative noise \
                 (so the gain error at 0.1 % noise ≈ sensitivity × 0.1 %); Δ in mm.\n\n",
    );
    md.push_str(
        "| Δx | Δy | Δz | sensitivity | gain error at 0.1 % noise (%) | weakest gain | result |\n",
    );
    md.push_str("| --- | --- | --- | --- | --- | --- | --- |\n");
    for d in [
        [50.0, 30.0, 150.0],
        [50.0, 30.0, 80.0],
        [50.0, 30.0, 40.0],
        [50.0, 30.0, 20.0],
        [50.0, 30.0, 10.0],
        [50.0, 30.0, 5.0],
        [50.0, 30.0, 1.0],
        [50.0, 30.0, 0.1],
        [50.0, 30.0, 0.0],
        [10.0, 30.0, 40.0],
        [1.0, 30.0, 40.0],
        [0.0, 30.0, 40.0],
        [50.0, 0.0, 40.0],
        [50.0, 200.0, 40.0],
        [50.0, 300.0, 40.0],
    ] {
        let off = Vector3::new(d[0], d[1], d[2]) / 1e3;
        let s = three_point_signals(&g, &setup, &off);
        let row = match three_point(&s, &setup) {
            Ok(r) => format!(
                "{:.3e} | {:.3} | G[{}][{}] | ok",
                r.fit.noise_sensitivity,
                r.fit.noise_sensitivity * 0.1,
                r.fit.weakest_gain.0,
                r.fit.weakest_gain.1
            ),
            Err(e) => {
                let msg = e.to_string();
                let short = msg.split(':').next().unwrap_or(&msg).to_string();
                format!("— | — | — | refused: {short}")
            }
        };
        md.push_str(&format!("| {} | {} | {} | {row} |\n", d[0], d[1], d[2]));
    }
    md
}

fn run_study(args: &StudyArgs) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "<!-- emtrack calibrate study --seed {} --trials {} -->",
        args.seed, args.trials
    )?;
    out.write_all(study(args.seed, args.trials).as_bytes())?;
    Ok(())
}
