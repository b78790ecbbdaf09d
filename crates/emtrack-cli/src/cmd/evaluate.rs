//! `emtrack evaluate`: an accuracy study over a workspace grid, in the spirit of the
//! standard assessment protocols for electromagnetic trackers (Hummel et al. 2005;
//! Frantz et al. 2003), with the Cramér–Rao bound beside every figure.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, ensure};
use emtrack_core::{
    ClosedForm, CoilModel, CramerRao, EulerAngles, GainMatrix, Hemisphere, Pose, Refine,
    nalgebra::Vector3,
};
use emtrack_io::GainSource;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{SeedableRng, rngs::StdRng};
use rayon::prelude::*;
use serde::Serialize;

use crate::cli_args::{ModelKind, UsageError, gains_value, load_coil_model, load_gains};
use crate::sim::Noise;

/// Accuracy study: a grid of positions over a workspace (default a 50 mm grid over
/// x 0.05–0.50 m, y and z −0.30–0.30 m), several orientations at each, noisy signal
/// matrices (iid Gaussian), N trials per point; for the isotropic model, the anisotropic
/// closed form and the refined (maximum-likelihood) solution: position and orientation
/// RMS, 95th percentile and max, error on the known grid distances, jitter, ratio to the
/// Cramér–Rao bound, and hemisphere flips. Markdown on stdout, or --json; SVG plots with
/// --plot DIR. Deterministic with --seed.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The hardware's true gains (the simulation's), a named set or a calibration file;
    /// the isotropic model uses their mean.
    #[arg(long, short, value_parser = gains_value, default_value = "paper")]
    pub gains: GainSource,
    /// Noise on each signal matrix: SIGMA in signal units, or P% of each matrix's
    /// largest element. (--noise is the old name, same meaning.)
    #[arg(long = "matrix-noise", visible_alias = "noise", value_name = "SIGMA|P%", value_parser = Noise::parse, default_value = "0.1%")]
    pub noise: Noise,
    /// Trials per point and orientation, 2 to 100000 (jitter needs two).
    #[arg(long, default_value_t = 50, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(2..=100_000))]
    pub trials: usize,
    /// Grid spacing in millimetres (also the "known distance"); positive.
    #[arg(long, default_value_t = 50.0, value_parser = crate::cli_args::positive_f64)]
    pub grid_mm: f64,
    /// Workspace box in metres: XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_box, default_value = "0.05,0.50,-0.30,0.30,-0.30,0.30")]
    pub workspace: [f64; 6],
    /// Orientations per point (a fixed set of awkward ones first: θ = ±90°, ψ = 180°, …),
    /// 1 to 10000.
    #[arg(long, default_value_t = 6, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10_000))]
    pub orientations: usize,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print JSON instead of Markdown.
    #[arg(long)]
    pub json: bool,
    /// Write SVG plots into this directory (error versus distance, error map on z = 0).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Simulated hardware: a coil characterization file (TOML) instead of point dipoles
    /// with --gains; its gain matrix is then the gains.
    #[arg(long, value_name = "FILE")]
    pub coils: Option<PathBuf>,
    /// Forward model of the refined method (and of the Cramér–Rao bound): dipole, or
    /// characterized (the --coils model, exact for the simulated hardware).
    #[arg(long, value_enum, default_value = "dipole")]
    pub model: ModelKind,
}

fn parse_box(text: &str) -> Result<[f64; 6], String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX in metres"))?;
    if v.len() != 6 || !v.iter().all(|x| x.is_finite()) {
        return Err(format!("{text:?}: expected six finite numbers"));
    }
    if v[0] > v[1] || v[2] > v[3] || v[4] > v[5] {
        return Err(format!(
            "{text:?}: each minimum must not exceed its maximum"
        ));
    }
    Ok([v[0], v[1], v[2], v[3], v[4], v[5]])
}

const METHODS: [&str; 3] = [
    "isotropic closed form",
    "anisotropic closed form",
    "refined (ML)",
];

/// The orientation set: awkward ones first, then a deterministic spread.
fn orientation(k: usize) -> EulerAngles {
    const FIXED: [(f64, f64, f64); 6] = [
        (0.0, 0.0, 0.0),
        (30.0, 90.0, -45.0),
        (180.0, -60.0, 120.0),
        (-100.0, -90.0, 10.0),
        (75.0, 20.0, 180.0),
        (-150.0, 45.0, -80.0),
    ];
    if k < FIXED.len() {
        let (a, b, c) = FIXED[k];
        EulerAngles::from_degrees(a, b, c)
    } else {
        let t = k as f64;
        EulerAngles::from_degrees(
            (t * 137.5) % 360.0 - 180.0,
            (t * 57.3) % 180.0 - 90.0,
            (t * 222.5) % 360.0 - 180.0,
        )
    }
}

/// Results at one (point, orientation).
struct Item {
    point: usize,
    distance_m: f64,
    crb_position_m: f64,
    crb_attitude_rad: f64,
    /// Per method, per trial: estimated position, position error, attitude error.
    estimates: [Vec<Vector3<f64>>; 3],
    position_err: [Vec<f64>; 3],
    attitude_err: [Vec<f64>; 3],
    flips: [usize; 3],
    failures: [usize; 3],
}

#[allow(clippy::too_many_arguments)]
fn run_item(
    args: &Args,
    hardware: &CoilModel,
    characterized: bool,
    gains: &GainMatrix,
    iso: &GainMatrix,
    hemisphere: &Hemisphere,
    point: usize,
    orientation_index: usize,
    position_m: Vector3<f64>,
) -> Item {
    let truth = Pose::new(
        position_m,
        orientation(orientation_index).sensor_from_transmitter(),
    );
    let Some(s) = hardware.signals(&truth) else {
        // A grid point on a coil: every trial fails.
        return Item {
            point,
            distance_m: position_m.norm(),
            crb_position_m: f64::NAN,
            crb_attitude_rad: f64::NAN,
            estimates: Default::default(),
            position_err: Default::default(),
            attitude_err: Default::default(),
            flips: [0; 3],
            failures: [args.trials; 3],
        };
    };
    let sigma = args.noise.sigma_for(&s).max(f64::MIN_POSITIVE);
    let crb = if characterized {
        CramerRao::from_model(hardware, &truth, sigma)
    } else {
        CramerRao::new(gains, &truth, sigma)
    };
    let mut rng = StdRng::seed_from_u64(
        args.seed
            ^ (point as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ ((orientation_index as u64) << 48),
    );
    let mut item = Item {
        point,
        distance_m: position_m.norm(),
        crb_position_m: crb.map_or(f64::NAN, |c| c.position_rms_m()),
        crb_attitude_rad: crb.map_or(f64::NAN, |c| c.attitude_rms_rad()),
        estimates: Default::default(),
        position_err: Default::default(),
        attitude_err: Default::default(),
        flips: [0; 3],
        failures: [0; 3],
    };
    let refine = Refine::default();
    for _ in 0..args.trials {
        let noisy = args.noise.apply(&s, &mut rng);
        let results = [
            ClosedForm::default().solve(&noisy, iso, hemisphere),
            ClosedForm::default().solve(&noisy, gains, hemisphere),
            if characterized {
                refine.solve_model(&noisy, hardware, gains, hemisphere)
            } else {
                refine.solve(&noisy, gains, hemisphere)
            }
            .map(|r| r.pose),
        ];
        for (m, r) in results.into_iter().enumerate() {
            match r {
                Ok(pose) => {
                    let e = (pose.position_m - truth.position_m).norm();
                    if (pose.position_m + truth.position_m).norm() < e {
                        item.flips[m] += 1;
                    }
                    item.estimates[m].push(pose.position_m);
                    item.position_err[m].push(e);
                    item.attitude_err[m].push(pose.attitude_error_rad(&truth));
                }
                Err(_) => item.failures[m] += 1,
            }
        }
    }
    item
}

/// Summary statistics of one method.
#[derive(Debug, Clone, Serialize)]
pub struct MethodStats {
    pub method: &'static str,
    pub position_rms_mm: f64,
    pub position_p95_mm: f64,
    pub position_max_mm: f64,
    pub attitude_rms_deg: f64,
    pub attitude_p95_deg: f64,
    pub attitude_max_deg: f64,
    /// RMS error of the measured distance between grid neighbours (the known spacing).
    pub distance_rms_mm: f64,
    /// Mean distance error (bias) between grid neighbours.
    pub distance_mean_mm: f64,
    /// RMS over points of the standard deviation of a static pose's position.
    pub jitter_mm: f64,
    /// √(mean over points of MSE/CRB²), position and attitude.
    pub position_rms_over_crb: f64,
    pub attitude_rms_over_crb: f64,
    pub hemisphere_flips: usize,
    pub failures: usize,
}

#[derive(Debug, Serialize)]
struct Report {
    gains: String,
    /// The simulated hardware (a coil file, or "point dipoles") and the refined model.
    hardware: String,
    model: String,
    noise: String,
    trials: usize,
    grid_mm: f64,
    workspace_m: [f64; 6],
    points: usize,
    orientations: usize,
    seed: u64,
    crb_position_rms_mm: f64,
    crb_attitude_rms_deg: f64,
    methods: Vec<MethodStats>,
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}

fn grid_axis(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi - lo) / step + 1e-9).floor() as usize;
    (0..=n).map(|i| lo + step * i as f64).collect()
}

/// Most grid points of a study (the neighbour search is quadratic in them).
const MAX_POINTS: f64 = 200_000.0;
/// Most pose evaluations of a study (points × orientations × trials × 3 methods): about
/// ten minutes on one core; more is a typo (millimetres for metres), not a study.
const MAX_EVALUATIONS: f64 = 1e8;

/// Refuses a study whose size is absurd before allocating anything for it, saying what
/// was understood; warns about implausible workspace units.
fn check_size(args: &Args) -> anyhow::Result<()> {
    let w = args.workspace;
    let farthest = w.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if farthest > crate::cli_args::PLAUSIBLE_DISTANCE_M {
        eprintln!(
            "emtrack: warning: --workspace: understood as x {}–{} m, y {}–{} m, z {}–{} m, implausibly far for an electromagnetic tracker (metres: did you give millimetres?)",
            w[0], w[1], w[2], w[3], w[4], w[5]
        );
    }
    let step = args.grid_mm / 1000.0;
    let axis = |lo: f64, hi: f64| ((hi - lo) / step + 1e-9).floor() + 1.0;
    let points = axis(w[0], w[1]) * axis(w[2], w[3]) * axis(w[4], w[5]);
    let evaluations = points * args.orientations as f64 * args.trials as f64 * 3.0;
    let understood = format!(
        "a {} mm grid over x {}–{} m, y {}–{} m, z {}–{} m is {points:.3e} points",
        args.grid_mm, w[0], w[1], w[2], w[3], w[4], w[5]
    );
    if points.is_nan() || points > MAX_POINTS {
        return Err(UsageError(format!(
            "--workspace/--grid-mm: {understood}, more than {MAX_POINTS:.0}: use a coarser --grid-mm or a smaller --workspace (metres)"
        ))
        .into());
    }
    if evaluations.is_nan() || evaluations > MAX_EVALUATIONS {
        return Err(UsageError(format!(
            "{understood} × {} orientations × {} trials × 3 methods = {evaluations:.3e} pose evaluations, more than {MAX_EVALUATIONS:.0e}: use fewer --trials, --orientations or points",
            args.orientations, args.trials
        ))
        .into());
    }
    Ok(())
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    if args.model == ModelKind::Characterized && args.coils.is_none() {
        return Err(UsageError("--model characterized needs --coils FILE".into()).into());
    }
    check_size(args)?;
    let hardware = match &args.coils {
        Some(path) => load_coil_model(path)?,
        None => CoilModel::ideal(load_gains(&args.gains)?),
    };
    let characterized = args.model == ModelKind::Characterized;
    let gains = *hardware.gains();
    let iso = gains
        .isotropic_mean()
        .context("isotropic mean of the gains")?;
    let hemisphere = Hemisphere::PLUS_X;
    let step = args.grid_mm / 1000.0;
    let w = args.workspace;
    let (xs, ys, zs) = (
        grid_axis(w[0], w[1], step),
        grid_axis(w[2], w[3], step),
        grid_axis(w[4], w[5], step),
    );
    let mut points = Vec::new();
    for &x in &xs {
        for &y in &ys {
            for &z in &zs {
                let p = Vector3::new(x, y, z);
                if p.norm() > 1e-3 {
                    points.push(p);
                }
            }
        }
    }
    ensure!(
        points.len() <= 200_000,
        "{} grid points: use a coarser --grid-mm",
        points.len()
    );
    let index_of = |p: &Vector3<f64>| points.iter().position(|q| (q - p).norm() < 1e-9);
    let work: Vec<(usize, usize)> = (0..points.len())
        .flat_map(|i| (0..args.orientations).map(move |o| (i, o)))
        .collect();
    let bar = if std::io::stderr().is_terminal() && work.len() * args.trials > 200_000 {
        let b = ProgressBar::new(work.len() as u64);
        b.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} poses")
                .expect("static template")
                .progress_chars("=> "),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let items: Vec<Item> = work
        .par_iter()
        .map(|&(i, o)| {
            let item = run_item(
                args,
                &hardware,
                characterized,
                &gains,
                &iso,
                &hemisphere,
                i,
                o,
                points[i],
            );
            bar.inc(1);
            item
        })
        .collect();
    bar.finish_and_clear();

    // Known distances: each grid neighbour in +x, +y, +z, same orientation and trial.
    let lookup = |i: usize, o: usize| &items[i * args.orientations + o];
    let mut methods = Vec::new();
    for (m, &method) in METHODS.iter().enumerate() {
        let mut pos: Vec<f64> = items
            .iter()
            .flat_map(|it| it.position_err[m].iter().copied())
            .collect();
        let mut att: Vec<f64> = items
            .iter()
            .flat_map(|it| it.attitude_err[m].iter().copied())
            .collect();
        let mut dist_err = Vec::new();
        for (i, p) in points.iter().enumerate() {
            for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
                let Some(j) = index_of(&(p + d * step)) else {
                    continue;
                };
                for o in 0..args.orientations {
                    let (a, b) = (lookup(i, o), lookup(j, o));
                    if a.failures[m] == 0 && b.failures[m] == 0 {
                        for (pa, pb) in a.estimates[m].iter().zip(&b.estimates[m]) {
                            dist_err.push((pa - pb).norm() - step);
                        }
                    }
                }
            }
        }
        let jitter: Vec<f64> = items
            .iter()
            .filter(|it| it.estimates[m].len() >= 2)
            .map(|it| {
                let n = it.estimates[m].len() as f64;
                let mean = it.estimates[m].iter().sum::<Vector3<f64>>() / n;
                (it.estimates[m]
                    .iter()
                    .map(|e| (e - mean).norm_squared())
                    .sum::<f64>()
                    / (n - 1.0))
                    .sqrt()
            })
            .collect();
        let ratio = |err: &dyn Fn(&Item) -> &Vec<f64>, crb: &dyn Fn(&Item) -> f64| {
            let r: Vec<f64> = items
                .iter()
                .filter(|it| !err(it).is_empty() && crb(it) > 0.0)
                .map(|it| rms(err(it)) / crb(it))
                .collect();
            rms(&r)
        };
        methods.push(MethodStats {
            method,
            position_rms_mm: rms(&pos) * 1e3,
            position_p95_mm: percentile(&mut pos, 0.95) * 1e3,
            position_max_mm: pos.last().copied().unwrap_or(f64::NAN) * 1e3,
            attitude_rms_deg: rms(&att).to_degrees(),
            attitude_p95_deg: percentile(&mut att, 0.95).to_degrees(),
            attitude_max_deg: att.last().copied().unwrap_or(f64::NAN).to_degrees(),
            distance_rms_mm: rms(&dist_err) * 1e3,
            distance_mean_mm: if dist_err.is_empty() {
                f64::NAN
            } else {
                dist_err.iter().sum::<f64>() / dist_err.len() as f64 * 1e3
            },
            jitter_mm: rms(&jitter) * 1e3,
            position_rms_over_crb: ratio(&|it| &it.position_err[m], &|it| it.crb_position_m),
            attitude_rms_over_crb: ratio(&|it| &it.attitude_err[m], &|it| it.crb_attitude_rad),
            hemisphere_flips: items.iter().map(|it| it.flips[m]).sum(),
            failures: items.iter().map(|it| it.failures[m]).sum(),
        });
    }
    let crb_pos: Vec<f64> = items
        .iter()
        .map(|it| it.crb_position_m)
        .filter(|v| v.is_finite())
        .collect();
    let crb_att: Vec<f64> = items
        .iter()
        .map(|it| it.crb_attitude_rad)
        .filter(|v| v.is_finite())
        .collect();
    let report = Report {
        gains: match &args.coils {
            Some(p) => format!("{} (coil file)", p.display()),
            None => args.gains.to_string(),
        },
        hardware: match &args.coils {
            Some(p) => p.display().to_string(),
            None => "point dipoles".into(),
        },
        model: if characterized {
            "characterized".into()
        } else {
            "dipole".into()
        },
        noise: args.noise.to_string(),
        trials: args.trials,
        grid_mm: args.grid_mm,
        workspace_m: w,
        points: points.len(),
        orientations: args.orientations,
        seed: args.seed,
        crb_position_rms_mm: rms(&crb_pos) * 1e3,
        crb_attitude_rms_deg: rms(&crb_att).to_degrees(),
        methods,
    };
    if let Some(dir) = &args.plot {
        plots(dir, &items, &points, step)?;
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
    } else {
        print_markdown(&mut out, &report)?;
        if let Some(dir) = &args.plot {
            writeln!(
                out,
                "\nPlots: {}, {}",
                dir.join("error_vs_distance.svg").display(),
                dir.join("error_map_z0.svg").display()
            )?;
        }
    }
    Ok(())
}

fn print_markdown(out: &mut impl Write, r: &Report) -> std::io::Result<()> {
    writeln!(out, "# emtrack accuracy study\n")?;
    writeln!(
        out,
        "Gains `{}`; noise {}; {} grid points ({} mm grid over x {:.2}–{:.2} m, y {:.2}–{:.2} m, z {:.2}–{:.2} m) × {} orientations × {} trials; seed {}; hemisphere +x.",
        r.gains,
        r.noise,
        r.points,
        r.grid_mm,
        r.workspace_m[0],
        r.workspace_m[1],
        r.workspace_m[2],
        r.workspace_m[3],
        r.workspace_m[4],
        r.workspace_m[5],
        r.orientations,
        r.trials,
        r.seed
    )?;
    writeln!(
        out,
        "Simulated hardware: {}; refined (ML) and the bound use the {} model.",
        r.hardware, r.model
    )?;
    writeln!(
        out,
        "Cramér–Rao bound (RMS over the grid): position {:.3} mm, attitude {:.4}°.\n",
        r.crb_position_rms_mm, r.crb_attitude_rms_deg
    )?;
    writeln!(
        out,
        "| method | pos RMS mm | pos p95 mm | pos max mm | att RMS ° | att p95 ° | att max ° | {0} mm dist RMS mm | {0} mm dist bias mm | jitter mm | pos/CRB | att/CRB | flips | failed |",
        r.grid_mm
    )?;
    writeln!(
        out,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    )?;
    for m in &r.methods {
        writeln!(
            out,
            "| {} | {:.3} | {:.3} | {:.3} | {:.4} | {:.4} | {:.4} | {:.3} | {:+.3} | {:.3} | {:.3} | {:.3} | {} | {} |",
            m.method,
            m.position_rms_mm,
            m.position_p95_mm,
            m.position_max_mm,
            m.attitude_rms_deg,
            m.attitude_p95_deg,
            m.attitude_max_deg,
            m.distance_rms_mm,
            m.distance_mean_mm,
            m.jitter_mm,
            m.position_rms_over_crb,
            m.attitude_rms_over_crb,
            m.hemisphere_flips,
            m.failures
        )?;
    }
    Ok(())
}

fn plots(dir: &Path, items: &[Item], points: &[Vector3<f64>], step: f64) -> anyhow::Result<()> {
    use plotters::prelude::*;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let svg_err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot: {e}");

    // 1. Position RMS error versus distance, per method, with the bound.
    let path = dir.join("error_vs_distance.svg");
    {
        let root = SVGBackend::new(&path, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| svg_err(&e))?;
        // One dot per grid point: RMS over its orientations and trials.
        let per_point = |f: &dyn Fn(&Item) -> Vec<f64>| -> Vec<(f64, f64)> {
            (0..points.len())
                .filter_map(|i| {
                    let its: Vec<&Item> = items.iter().filter(|it| it.point == i).collect();
                    let v: Vec<f64> = its.iter().flat_map(|it| f(it)).collect();
                    (!v.is_empty()).then(|| (its[0].distance_m, rms(&v) * 1e3))
                })
                .collect()
        };
        let series: Vec<(usize, Vec<(f64, f64)>)> = (1..3)
            .map(|m| (m, per_point(&|it| it.position_err[m].clone())))
            .collect();
        let bound = per_point(&|it| vec![it.crb_position_m]);
        let all_y = series
            .iter()
            .flat_map(|(_, v)| v.iter().map(|p| p.1))
            .chain(bound.iter().map(|p| p.1));
        let y_max = all_y.fold(0.0f64, f64::max).max(1e-6) * 1.1;
        let x_max = items.iter().map(|it| it.distance_m).fold(0.0f64, f64::max) * 1.05;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Position error versus distance (RMS per grid point)",
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(|e| svg_err(&e))?;
        chart
            .configure_mesh()
            .max_light_lines(1)
            .x_desc("distance from the transmitter R (m)")
            .y_desc("position RMS error (mm)")
            .draw()
            .map_err(|e| svg_err(&e))?;
        let colours = [RED, BLUE, GREEN];
        for (m, pts) in &series {
            let c = colours[*m];
            chart
                .draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 2, c.filled())))
                .map_err(|e| svg_err(&e))?
                .label(METHODS[*m])
                .legend(move |(x, y)| Circle::new((x, y), 4, c.filled()));
        }
        chart
            .draw_series(bound.iter().map(|&(x, y)| Cross::new((x, y), 3, BLACK)))
            .map_err(|e| svg_err(&e))?
            .label("Cramér–Rao bound")
            .legend(|(x, y)| Cross::new((x, y), 4, BLACK));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| svg_err(&e))?;
        root.present().map_err(|e| svg_err(&e))?;
    }

    // 2. Error map on the z = 0 plane: refined position RMS over orientations.
    let path = dir.join("error_map_z0.svg");
    {
        let on_plane: Vec<(f64, f64, f64, f64)> = points
            .iter()
            .enumerate()
            .filter(|(_, p)| p.z.abs() < 1e-9)
            .map(|(i, p)| {
                let errs: Vec<f64> = items
                    .iter()
                    .filter(|it| it.point == i)
                    .flat_map(|it| it.position_err[2].iter().copied())
                    .collect();
                let iso: Vec<f64> = items
                    .iter()
                    .filter(|it| it.point == i)
                    .flat_map(|it| it.position_err[0].iter().copied())
                    .collect();
                (p.x, p.y, rms(&errs) * 1e3, rms(&iso) * 1e3)
            })
            .collect();
        let root = SVGBackend::new(&path, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| svg_err(&e))?;
        let (left, right) = root.split_horizontally(450);
        for (panel, (area, col, title)) in [
            (left, 2usize, "refined (ML)"),
            (right, 3usize, "isotropic closed form"),
        ]
        .into_iter()
        .enumerate()
        {
            let _ = panel;
            if on_plane.is_empty() {
                continue;
            }
            let value = |t: &(f64, f64, f64, f64)| if col == 2 { t.2 } else { t.3 };
            let vmax = on_plane.iter().map(value).fold(0.0f64, f64::max).max(1e-9);
            let vmin = on_plane.iter().map(value).fold(f64::INFINITY, f64::min);
            let (x0, x1) = on_plane
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |a, t| {
                    (a.0.min(t.0), a.1.max(t.0))
                });
            let (y0, y1) = on_plane
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |a, t| {
                    (a.0.min(t.1), a.1.max(t.1))
                });
            let h = step / 2.0;
            let mut chart = ChartBuilder::on(&area)
                .caption(
                    format!("{title}: position RMS on z = 0, {vmin:.2}–{vmax:.2} mm"),
                    ("sans-serif", 16),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(50)
                .build_cartesian_2d((x0 - h)..(x1 + h), (y0 - h)..(y1 + h))
                .map_err(|e| svg_err(&e))?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("x (m)")
                .y_desc("y (m)")
                .draw()
                .map_err(|e| svg_err(&e))?;
            chart
                .draw_series(on_plane.iter().map(|t| {
                    // Blue (low) to red (high), linear in the error.
                    let f = ((value(t) - vmin) / (vmax - vmin).max(1e-12)).clamp(0.0, 1.0);
                    let colour = RGBColor(
                        (255.0 * f) as u8,
                        (80.0 * (1.0 - f)) as u8,
                        (255.0 * (1.0 - f)) as u8,
                    );
                    Rectangle::new([(t.0 - h, t.1 - h), (t.0 + h, t.1 + h)], colour.filled())
                }))
                .map_err(|e| svg_err(&e))?;
        }
        root.present().map_err(|e| svg_err(&e))?;
    }
    Ok(())
}
