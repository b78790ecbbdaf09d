//! `calibrate points` (and `--fit-coils`): the arguments, the input, the summary; the
//! fits are `emtrack_calib::{points, coils}`.

use std::io::Write;
use std::path::{Path, PathBuf};

use emtrack_calib::Provenance;
use emtrack_calib::capture_join::{join_known_poses, read_capture_matrices};
use emtrack_calib::coils::coil_file_text;
use emtrack_calib::points::{PointsError, calibrate_points};
use emtrack_core::calibration::{CoilFit, GainModel, Observation, PointsFit, Weighting};
use emtrack_core::{CoilModel, GainMatrix};
use emtrack_io::points_input::read_points;

use super::{Weights, open_input, print_gains, report_residual, summary_out};
use crate::cli_args::load_coil_model;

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

pub(super) fn run_points(args: &PointsArgs) -> anyhow::Result<()> {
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
    let line_list = |idx: &[usize]| {
        idx.iter()
            .map(|&i| lines[i].to_string())
            .collect::<Vec<_>>()
    };
    let cal = calibrate_points(&all, fitter, args.keep_outliers).map_err(|e| match e {
        PointsError::Fit {
            error,
            point: Some(p),
        } => anyhow::anyhow!("{name}: line {}: {error}", lines[p]),
        PointsError::TooFewFit {
            used,
            total,
            outliers,
            model,
            needed,
        } => anyhow::anyhow!(
            "{name}: only {used} of {total} points fit the model (outliers on lines {}); the {model} fit needs at least {needed}",
            line_list(&outliers).join(", ")
        ),
        e => anyhow::anyhow!("{name}: {e}"),
    })?;
    let fit = &cal.fit;
    let file = cal.to_calibration_file(&Provenance::now(&name), &lines);
    crate::output::write_text(&args.output, &file.to_toml_string())?;
    let outlier_lines: Vec<u64> = cal.outliers.iter().map(|&i| lines[i]).collect();

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "least squares, {} gains{}, {} of {} points: {}",
        cal.fitter.model.name(),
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
    let start_name = match &args.coils {
        Some(p) => p.display().to_string(),
        None => "ideal point coils".into(),
    };
    let out_text = coil_file_text(
        &fit,
        weighting,
        &start_name,
        &Provenance::now(name),
        &args.output.display().to_string(),
    )?;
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

/// `calibrate points --capture-matrices M --poses P`: one known-pose observation per
/// pose record (`emtrack_calib::capture_join`).
fn join_capture_poses(matrices: &Path, poses: &Path) -> anyhow::Result<Vec<(u64, Observation)>> {
    let (mname, pname) = (matrices.display().to_string(), poses.display().to_string());
    let (reader, read_name) = open_input(matrices)?;
    let by_frame = read_capture_matrices(reader, &read_name, &mname)?;
    let (reader, read_name) = open_input(poses)?;
    Ok(join_known_poses(
        reader, &read_name, &pname, &by_frame, &mname,
    )?)
}
