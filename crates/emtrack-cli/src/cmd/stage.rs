//! `emtrack calibrate stage`: the coils and both frames of a motion stage or robot, from
//! its records (docs/reference.md §4.11), and `calibrate simulate-stage`, a synthetic stage data set.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use emtrack_core::calibration::{
    FitError, STAGE_FIT_PARAMS, StageFit, StageFitResult, StageFrames, StageObservation, Weighting,
    gauge_fixed, stage_param, stage_residual,
};
use emtrack_core::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use emtrack_core::solver::Workspace;
use emtrack_core::{CoilModel, GainMatrix};
use emtrack_io::stage::{
    SignalKey, StageRecord, StageSection, insert_stage_section, read_stage_records,
    stage_from_toml_str,
};

use crate::cli_args::UsageError;

/// `--signal`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Default)]
pub enum Signal {
    /// `"s"`: the high-rate carrier.
    #[default]
    S,
    /// `"s_lr"`: the low-rate carrier.
    SLr,
}

impl From<Signal> for SignalKey {
    fn from(s: Signal) -> Self {
        match s {
            Signal::S => SignalKey::S,
            Signal::SLr => SignalKey::SLr,
        }
    }
}

/// `calibrate stage`.
#[derive(clap::Args, Debug)]
pub struct StageArgs {
    /// Stage records: JSON lines {"stage_from_mover": {"position_m", "quat_wxyz"}, "s"}
    /// (extra keys ignored); several files are fitted together.
    #[arg(required = true)]
    pub records: Vec<PathBuf>,
    /// Output coil file (TOML; - for stdout): the coils, [stage] frames, [workspace].
    #[arg(long, short)]
    pub output: PathBuf,
    /// Nominal start (TOML): a [stage] table with stage_from_transmitter and
    /// mover_from_sensor (position_m, and quat_wxyz or rotation_axis + rotation_deg),
    /// and optionally the coil tables of a coil file (default ideal point coils).
    /// Without it, the transmitter's place and orientation are searched.
    #[arg(long, value_name = "START.toml")]
    pub coils: Option<PathBuf>,
    /// Which signal matrix of the records.
    #[arg(long, value_enum, default_value = "s")]
    pub signal: Signal,
    /// Write the file even if the fit is poor or a parameter undetermined (with a
    /// warning).
    #[arg(long)]
    pub force: bool,
    /// Refuse a fit whose relative residual RMS exceeds this (after screening).
    #[arg(long, default_value_t = 0.01, value_parser = crate::cli_args::positive_f64)]
    pub max_residual: f64,
    /// Keep the records that do not fit (residual above 5× the median) instead of
    /// excluding them and refitting.
    #[arg(long)]
    pub keep_outliers: bool,
    /// Residual weights: relative (each record's residuals divided by its largest
    /// signal) or uniform (signal units).
    #[arg(long, value_enum, default_value = "relative")]
    pub weights: crate::cmd::calibrate::Weights,
    /// Do not fit the polynomial correction of the solved poses ([correction]).
    #[arg(long)]
    pub no_correction: bool,
    /// Margin of the calibrated workspace around the calibration positions, metres.
    #[arg(long, default_value_t = 0.02, value_parser = crate::cli_args::non_negative_f64)]
    pub workspace_margin_m: f64,
}

/// A record with where it came from.
pub(crate) struct Rec {
    source: String,
    line: u64,
    file: String,
    pub(crate) obs: StageObservation,
    /// `‖s_quadrature‖_F / ‖s‖_F`, where the record has `s_quadrature`.
    quadrature_ratio: Option<f64>,
}

pub(crate) fn read_all(paths: &[PathBuf], signal: SignalKey) -> anyhow::Result<Vec<Rec>> {
    let mut out = Vec::new();
    for path in paths {
        crate::cli_args::check_input_file(path)?;
        let name = path.display().to_string();
        let records: Vec<StageRecord> = if path.as_os_str() == "-" {
            read_stage_records(std::io::stdin().lock(), "<stdin>", signal)?
        } else {
            let f = std::fs::File::open(path).with_context(|| format!("cannot open {name}"))?;
            read_stage_records(std::io::BufReader::new(f), &name, signal)?
        };
        if records.is_empty() {
            bail!("{name}: no stage records");
        }
        for r in records {
            let quadrature_ratio = r
                .s_quadrature
                .map(|q| q.norm() / r.observation.s.norm())
                .filter(|v| v.is_finite());
            out.push(Rec {
                file: r.file.clone().unwrap_or_else(|| name.clone()),
                source: name.clone(),
                line: r.line,
                obs: r.observation,
                quadrature_ratio,
            });
        }
    }
    Ok(out)
}

/// The start: coils (ideal unless given) and frames.
pub(crate) fn load_start(path: Option<&Path>) -> anyhow::Result<(CoilModel, Option<StageFrames>)> {
    let ideal = CoilModel::ideal(GainMatrix::isotropic(1.0)?);
    let Some(path) = path else {
        return Ok((ideal, None));
    };
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("--coils {name}"))?;
    let has_coils = toml::from_str::<toml::Table>(&text)
        .map_err(|e| anyhow::anyhow!("--coils {name}: {e}"))?
        .contains_key("transmitter");
    let model = if has_coils {
        emtrack_io::coils_from_toml_str(&text, &name).map_err(|e| anyhow::anyhow!("--coils {e}"))?
    } else {
        ideal
    };
    let section = stage_from_toml_str(&text, &name).map_err(|e| anyhow::anyhow!("--coils {e}"))?;
    Ok((model, section.map(|s| s.frames)))
}

fn iso(p: Vector3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p), r)
}

/// The 24 rotations that map coordinate axes onto coordinate axes.
fn axis_rotations() -> Vec<UnitQuaternion<f64>> {
    let mut out: Vec<UnitQuaternion<f64>> = Vec::new();
    let h = std::f64::consts::FRAC_PI_2;
    for a in 0..4 {
        for b in 0..4 {
            for c in 0..4 {
                let q = UnitQuaternion::from_euler_angles(a as f64 * h, b as f64 * h, c as f64 * h);
                if !out.iter().any(|o| o.angle_to(&q) < 1e-6) {
                    out.push(q);
                }
            }
        }
    }
    out
}

/// The global search over the transmitter's place and orientation (and the sensor's
/// orientation on the mover): candidates scored with linear gains, the best refined.
fn global_search(
    fitter: &StageFit,
    model: &CoilModel,
    nominal: Option<&StageFrames>,
    obs: &[StageObservation],
) -> Vec<StageFrames> {
    let rotations = axis_rotations();
    let centre = nominal.map_or(Vector3::zeros(), |f| {
        f.stage_from_transmitter.translation.vector
    });
    let base_sensor = nominal.map_or(Isometry3::identity(), |f| f.mover_from_sensor);
    // Positions: the nominal place ± 10 cm, or without one a shell of 0.15–0.3 m.
    let mut places = Vec::new();
    if nominal.is_some() {
        for i in 0..27 {
            let d = Vector3::new(
                (i % 3) as f64 - 1.0,
                ((i / 3) % 3) as f64 - 1.0,
                (i / 9) as f64 - 1.0,
            );
            places.push(centre + d * 0.1);
        }
    } else {
        for r in [0.15, 0.25] {
            for i in 0..27 {
                let d = Vector3::new(
                    (i % 3) as f64 - 1.0,
                    ((i / 3) % 3) as f64 - 1.0,
                    (i / 9) as f64 - 1.0,
                );
                if d.norm() > 0.0 {
                    places.push(d.normalize() * r);
                }
            }
        }
    }
    // Subsample the records for scoring.
    let step = (obs.len() / 60).max(1);
    let sample: Vec<StageObservation> = obs.iter().step_by(step).copied().collect();
    let mut scored = Vec::new();
    for rt in &rotations {
        for rs in &rotations {
            for p in &places {
                let frames = StageFrames {
                    stage_from_transmitter: iso(*p, *rt),
                    mover_from_sensor: iso(base_sensor.translation.vector, *rs),
                };
                if let Some(score) = fitter.start_score(model, &frames, &sample) {
                    scored.push((score, frames));
                }
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored.into_iter().take(12).map(|(_, f)| f).collect()
}

fn fit_error(e: FitError, recs: &[Rec]) -> anyhow::Error {
    match e {
        FitError::NonFinite { point, .. }
        | FitError::ZeroSignal { point }
        | FitError::AtCentre { point } => {
            let r = &recs[point];
            anyhow::anyhow!("{}: line {}: {e}", r.source, r.line)
        }
        e => anyhow::anyhow!("calibrate stage: {e}"),
    }
}

/// The fit from the nominal start, or from the global search where that is not enough.
pub(crate) fn fit_with_search(
    fitter: &StageFit,
    start: &CoilModel,
    nominal: Option<&StageFrames>,
    obs: &[StageObservation],
    recs: &[Rec],
    good: f64,
    log: &mut impl Write,
) -> anyhow::Result<(StageFitResult, &'static str)> {
    let mut best: Option<StageFitResult> = None;
    if let Some(f) = nominal {
        match fitter.fit(start, f, obs) {
            Ok(r) => best = Some(r),
            Err(
                e @ (FitError::NonFinite { .. }
                | FitError::ZeroSignal { .. }
                | FitError::TooFewPoints { .. }),
            ) => {
                return Err(fit_error(e, recs));
            }
            Err(e) => writeln!(log, "fit from the nominal start failed: {e}")?,
        }
        if let Some(b) = &best {
            if b.residual_rms <= good {
                return Ok((best.unwrap(), "nominal start"));
            }
            writeln!(
                log,
                "fit from the nominal start leaves {:.2} % residual: searching the transmitter's place and orientation",
                100.0 * b.residual_rms
            )?;
        }
    }
    if obs.len() < fitter.min_points() {
        return Err(fit_error(
            FitError::TooFewPoints {
                points: obs.len(),
                needed: fitter.min_points(),
                unknowns: emtrack_core::calibration::STAGE_FIT_UNKNOWNS,
                model: "stage calibration (frames, gains, centres, axes)",
            },
            recs,
        ));
    }
    for frames in global_search(fitter, start, nominal, obs) {
        if let Ok(r) = fitter.fit(start, &frames, obs) {
            let better = best
                .as_ref()
                .is_none_or(|b| r.residual_rms < b.residual_rms);
            if better {
                best = Some(r);
            }
            if best.as_ref().is_some_and(|b| b.residual_rms <= good) {
                break;
            }
        }
    }
    best.map(|b| (b, "global search"))
        .ok_or_else(|| anyhow::anyhow!("calibrate stage: no start converged"))
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    if s.is_empty() {
        f64::NAN
    } else {
        s[s.len() / 2]
    }
}

pub fn run_stage(args: &StageArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let mut recs = read_all(&args.records, args.signal.into())?;
    let (start, nominal) = load_start(args.coils.as_deref())?;
    if let (Some(path), None) = (&args.coils, &nominal) {
        return Err(UsageError(format!(
            "--coils {}: no [stage] table with the nominal frames (see docs/stage-9_15-start.toml)",
            path.display()
        ))
        .into());
    }
    let mut out: Box<dyn Write> = if crate::output::is_stdout(&args.output) {
        Box::new(std::io::stderr())
    } else {
        Box::new(std::io::stdout().lock())
    };
    // Duplicated records (same pose and signals) count once.
    let before = recs.len();
    let mut seen = std::collections::HashSet::new();
    recs.retain(|r| {
        let key: Vec<u64> = r
            .obs
            .s
            .iter()
            .chain(r.obs.stage_from_mover.translation.vector.iter())
            .chain(r.obs.stage_from_mover.rotation.coords.iter())
            .map(|v| v.to_bits())
            .collect();
        seen.insert(key)
    });
    if recs.len() < before {
        writeln!(
            out,
            "screening: {} duplicated record(s) (same pose and signals) counted once",
            before - recs.len()
        )?;
    }
    let fitter = StageFit {
        weighting: match args.weights {
            crate::cmd::calibrate::Weights::Relative => Weighting::Relative,
            crate::cmd::calibrate::Weights::Uniform => Weighting::Uniform,
        },
        ..StageFit::default()
    };
    let obs: Vec<StageObservation> = recs.iter().map(|r| r.obs).collect();
    let (mut fit, how) = fit_with_search(
        &fitter,
        &start,
        nominal.as_ref(),
        &obs,
        &recs,
        args.max_residual,
        &mut out,
    )?;
    // Screening: records whose residual is above 5× the median are excluded, refitted.
    let mut excluded: Vec<(usize, f64)> = Vec::new();
    let mut used: Vec<usize> = (0..recs.len()).collect();
    if !args.keep_outliers {
        for _ in 0..3 {
            let res: Vec<f64> = used
                .iter()
                .map(|&i| {
                    stage_residual(&fit.model, &fit.frames, &obs[i], fitter.weighting)
                        .unwrap_or(f64::INFINITY)
                })
                .collect();
            let limit = 5.0 * median(&res);
            let bad: Vec<(usize, f64)> = used
                .iter()
                .zip(&res)
                .filter(|(_, r)| r.is_nan() || **r > limit)
                .map(|(&i, &r)| (i, r))
                .collect();
            if bad.is_empty() {
                break;
            }
            excluded.extend(&bad);
            used.retain(|i| !bad.iter().any(|(b, _)| b == i));
            let sub: Vec<StageObservation> = used.iter().map(|&i| obs[i]).collect();
            fit = fitter
                .fit(&fit.model, &fit.frames, &sub)
                .map_err(|e| fit_error(e, &recs))?;
        }
    }
    let elapsed = t0.elapsed().as_secs_f64();

    // Report.
    let pct = |v: f64| 100.0 * v;
    writeln!(
        out,
        "stage calibration ({} records used of {}, {} unknowns, start: {how}, {} iterations, {:.2} s): {}",
        fit.points,
        recs.len(),
        emtrack_core::calibration::STAGE_FIT_UNKNOWNS,
        fit.iterations,
        elapsed,
        crate::output::display_name(&args.output)
    )?;
    writeln!(
        out,
        "residual RMS {:.4} % of each record's largest signal (σ̂ {:.4} %)",
        pct(fit.residual_rms),
        pct(fit.sigma)
    )?;
    if !excluded.is_empty() {
        writeln!(
            out,
            "screening: {} record(s) excluded (residual above 5× the median):",
            excluded.len()
        )?;
        for (i, r) in &excluded {
            writeln!(
                out,
                "  {}: line {} ({}): residual {:.3} %",
                recs[*i].source,
                recs[*i].line,
                recs[*i].file,
                pct(*r)
            )?;
        }
    }
    let residuals: Vec<(usize, f64)> = used
        .iter()
        .map(|&i| {
            (
                i,
                stage_residual(&fit.model, &fit.frames, &obs[i], fitter.weighting)
                    .unwrap_or(f64::NAN),
            )
        })
        .collect();
    let mut files: Vec<String> = Vec::new();
    for r in &recs {
        if !files.contains(&r.file) {
            files.push(r.file.clone());
        }
    }
    writeln!(out, "per-file residual RMS:")?;
    for f in &files {
        let v: Vec<f64> = residuals
            .iter()
            .filter(|(i, _)| &recs[*i].file == f)
            .map(|(_, r)| *r)
            .collect();
        let q: Vec<f64> = residuals
            .iter()
            .filter(|(i, _)| &recs[*i].file == f)
            .filter_map(|(i, _)| recs[*i].quadrature_ratio)
            .collect();
        let quad = if q.is_empty() {
            String::new()
        } else {
            format!(
                "; quadrature ratio ‖s_quadrature‖/‖s‖ median {:.3} %, max {:.3} %",
                pct(median(&q)),
                pct(q.iter().fold(0.0, |a: f64, b| a.max(*b)))
            )
        };
        writeln!(
            out,
            "  {f}: {:.4} % ({} records){quad}",
            pct(rms(&v)),
            v.len()
        )?;
    }
    // Does the quadrature (eddy currents, phase errors) explain the misfit?
    let pairs: Vec<(f64, f64)> = residuals
        .iter()
        .filter_map(|(i, r)| recs[*i].quadrature_ratio.map(|q| (q, *r)))
        .collect();
    if pairs.len() > 2 {
        let n = pairs.len() as f64;
        let (mq, mr) = (
            pairs.iter().map(|p| p.0).sum::<f64>() / n,
            pairs.iter().map(|p| p.1).sum::<f64>() / n,
        );
        let cov: f64 = pairs.iter().map(|p| (p.0 - mq) * (p.1 - mr)).sum();
        let vq: f64 = pairs.iter().map(|p| (p.0 - mq).powi(2)).sum();
        let vr: f64 = pairs.iter().map(|p| (p.1 - mr).powi(2)).sum();
        writeln!(
            out,
            "quadrature: correlation of the per-record quadrature ratio with the residual {:.2} ({} records)",
            cov / (vq * vr).sqrt(),
            pairs.len()
        )?;
    }
    let mut worst = residuals.clone();
    worst.sort_by(|a, b| b.1.total_cmp(&a.1));
    writeln!(out, "worst records:")?;
    for (i, r) in worst.iter().take(5) {
        let q = recs[*i].quadrature_ratio.map_or(String::new(), |q| {
            format!(", quadrature ratio {:.3} %", pct(q))
        });
        writeln!(
            out,
            "  {}: line {} ({}): {:.4} %{q}",
            recs[*i].source,
            recs[*i].line,
            recs[*i].file,
            pct(*r)
        )?;
    }
    let deg = 180.0 / std::f64::consts::PI;
    let se = &fit.std_err;
    for (name, f, base) in [
        (
            "stage_from_transmitter",
            &fit.frames.stage_from_transmitter,
            emtrack_core::calibration::COIL_FIT_UNKNOWNS,
        ),
        (
            "mover_from_sensor",
            &fit.frames.mover_from_sensor,
            emtrack_core::calibration::COIL_FIT_UNKNOWNS + 6,
        ),
    ] {
        let t = f.translation.vector * 1e3;
        let (ax, an) = f
            .rotation
            .axis_angle()
            .map_or((Vector3::x(), 0.0), |(a, an)| (a.into_inner(), an));
        writeln!(
            out,
            "{name}: position (mm) {:.3} ± {:.3}, {:.3} ± {:.3}, {:.3} ± {:.3}; rotation {:.3}° about [{:.4}, {:.4}, {:.4}] ± ({:.4}°, {:.4}°, {:.4}°)",
            t.x,
            se[base + 3] * 1e3,
            t.y,
            se[base + 4] * 1e3,
            t.z,
            se[base + 5] * 1e3,
            an * deg,
            ax.x,
            ax.y,
            ax.z,
            se[base] * deg,
            se[base + 1] * deg,
            se[base + 2] * deg
        )?;
    }
    let g = fit.model.gains().matrix();
    writeln!(
        out,
        "gains G[r][t] (rows receiver x, y, z; columns transmitter x, y, z):"
    )?;
    for r in 0..3 {
        writeln!(
            out,
            "   {:>11.6} ± {:<8.2e} {:>11.6} ± {:<8.2e} {:>11.6} ± {:<8.2e}",
            g[(r, 0)],
            se[3 * r],
            g[(r, 1)],
            se[3 * r + 1],
            g[(r, 2)],
            se[3 * r + 2]
        )?;
    }
    for (k, c) in fit
        .model
        .transmitter()
        .iter()
        .chain(fit.model.receiver())
        .enumerate()
    {
        let side = if k < 3 { "transmitter" } else { "receiver" };
        let b = 9 + 5 * k;
        let fixed = if gauge_fixed(b) {
            " (defines the frame)"
        } else {
            ""
        };
        let m = c.centre_m() * 1e3;
        writeln!(
            out,
            "{side} {}: centre (mm) {:.3} ± {:.3}, {:.3} ± {:.3}, {:.3} ± {:.3}; axis [{:.5}, {:.5}, {:.5}] ± ({:.3}°, {:.3}°){fixed}",
            ["x", "y", "z"][k % 3],
            m.x,
            se[b] * 1e3,
            m.y,
            se[b + 1] * 1e3,
            m.z,
            se[b + 2] * 1e3,
            c.axis().x,
            c.axis().y,
            c.axis().z,
            se[b + 3] * deg,
            se[b + 4] * deg
        )?;
    }
    writeln!(
        out,
        "condition: reciprocal condition {:.2e} of the scaled normal equations; worst-determined {} (variance inflation {:.2e})",
        fit.rcond, fit.worst.0, fit.worst.1
    )?;

    // Verdict.
    let mut problems = Vec::new();
    if let Some(p) = fit.undetermined() {
        problems.push(format!(
            "the records do not determine {p} (variance inflation {:.1e}): add poses that vary it, or fix it in the start",
            fit.worst.1
        ));
    }
    if fit.residual_rms.is_nan() || fit.residual_rms > args.max_residual {
        problems.push(format!(
            "the residual RMS {:.3} % is above --max-residual {:.3} %: wrong start frames (a local minimum), wrong records, or a field the model does not describe",
            pct(fit.residual_rms),
            pct(args.max_residual)
        ));
    }
    if !problems.is_empty() {
        if !args.force {
            bail!(
                "calibrate stage: {} (no file written; --force writes it anyway)",
                problems.join("; ")
            );
        }
        for p in &problems {
            eprintln!("emtrack: WARNING: calibrate stage: {p} (written anyway: --force)");
        }
    }

    // The file.
    let positions: Vec<Vector3<f64>> = used
        .iter()
        .map(|&i| fit.frames.pose(&obs[i].stage_from_mover).position_m)
        .collect();
    let workspace = Workspace::around(positions, args.workspace_margin_m);
    let mut t = emtrack_io::coils_to_toml_table(&fit.model);
    t.insert("method".into(), "stage".into());
    t.insert(
        "created".into(),
        emtrack_io::rfc3339_utc(std::time::SystemTime::now()).into(),
    );
    t.insert(
        "created_by".into(),
        concat!("emtrack ", env!("CARGO_PKG_VERSION")).into(),
    );
    let sources: Vec<String> = args
        .records
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    t.insert("source".into(), sources.join(", ").into());
    t.insert("points".into(), (fit.points as i64).into());
    t.insert(
        "unknowns".into(),
        (emtrack_core::calibration::STAGE_FIT_UNKNOWNS as i64).into(),
    );
    t.insert("residual_rms".into(), fit.residual_rms.into());
    t.insert(
        "residual_unit".into(),
        "relative to each matrix's largest element".into(),
    );
    insert_stage_section(
        &mut t,
        &StageSection {
            frames: fit.frames,
            workspace,
        },
    );
    let mut f = toml::Table::new();
    f.insert("signal".into(), SignalKey::from(args.signal).key().into());
    f.insert("start".into(), how.into());
    f.insert("iterations".into(), (fit.iterations as i64).into());
    f.insert("sigma".into(), fit.sigma.into());
    f.insert("rcond".into(), fit.rcond.into());
    f.insert("excluded_records".into(), (excluded.len() as i64).into());
    f.insert(
        "std_err".into(),
        toml::Value::Array(se.iter().map(|&v| v.into()).collect()),
    );
    f.insert(
        "std_err_order".into(),
        toml::Value::Array(
            (0..STAGE_FIT_PARAMS)
                .map(|i| stage_param(i).to_string().into())
                .collect(),
        ),
    );
    f.insert(
        "gauge".into(),
        "transmitter frame: origin at the transmitter x coil's centre, x along its axis, y axis in the plane of the x and y coils' axes; sensor frame likewise from the receiver coils".into(),
    );
    if workspace.is_some() {
        f.insert("workspace_margin_m".into(), args.workspace_margin_m.into());
    }
    t.insert("fit".into(), toml::Value::Table(f));
    // The correction beyond the model, from the calibration records solved with it.
    if let (Some(w), false) = (&workspace, args.no_correction) {
        let mut tracker = emtrack_core::Tracker::new(*fit.model.gains(), Default::default())
            .with_model(fit.model)
            .with_workspace(*w);
        let mut pairs = Vec::new();
        for &i in &used {
            if let Ok(solved) = tracker.solve(&obs[i].s) {
                pairs.push((fit.frames.pose(&obs[i].stage_from_mover), solved.pose));
            }
        }
        match crate::correction::Correction::fit(w, &pairs) {
            Some((c, table)) => {
                writeln!(
                    out,
                    "correction beyond the model (5-fold cross-validation on {} solved calibration records; order 0 = none, 1 = affine):",
                    pairs.len()
                )?;
                for (n, p, r) in &table {
                    let show = |v: &Option<f64>, k: f64| {
                        v.map_or("-".to_string(), |v| format!("{:.4}", v * k))
                    };
                    writeln!(
                        out,
                        "  order {n}: position {} mm, orientation {}°",
                        show(p, 1e3),
                        show(r, deg)
                    )?;
                }
                writeln!(
                    out,
                    "  chosen: position order {}, orientation order {}",
                    c.position_order, c.rotation_order
                )?;
                t.insert("correction".into(), toml::Value::Table(c.to_toml()));
            }
            None => writeln!(out, "correction: too few solved records to fit one")?,
        }
    }
    let text = format!(
        "# Coil characterization and stage frames: emtrack calibrate stage (docs/design.md).\n{}",
        toml::to_string(&t).context("serializing the coil file")?
    );
    emtrack_io::coils_from_toml_str(&text, "output")
        .map_err(|e| anyhow::anyhow!("internal: the fitted coil file does not load: {e}"))?;
    crate::output::write_text(&args.output, &text)?;
    Ok(())
}

/// `calibrate simulate-stage`.
#[derive(clap::Args, Debug)]
pub struct SimStageArgs {
    /// The truth: a coil file with a [stage] table (the frames), e.g. written by
    /// `calibrate stage`.
    #[arg(long, value_name = "FILE")]
    pub coils: PathBuf,
    /// Noise added to each signal: SIGMA (signal units) or P% of each matrix's largest
    /// element.
    #[arg(long, value_parser = crate::sim::Noise::parse, default_value = "0")]
    pub noise: crate::sim::Noise,
    /// Random seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Grid nodes per axis (x, y ±50 mm, z ±48 mm, like the ILEMT medium grid).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(2..=50))]
    pub grid: u64,
    /// Output file (- for stdout).
    #[arg(long, short, default_value = "-")]
    pub output: PathBuf,
}

/// The stage poses of the synthetic set: a grid of x, y, z, three sensor fixtures
/// (identity, 90° about x, −90° about y) and stage yaw 0, ±45°, ±90°.
pub fn stage_grid(n: usize) -> Vec<Isometry3<f64>> {
    let h = std::f64::consts::FRAC_PI_2;
    let fixtures = [
        UnitQuaternion::identity(),
        UnitQuaternion::from_scaled_axis(Vector3::x() * h),
        UnitQuaternion::from_scaled_axis(Vector3::y() * -h),
    ];
    let mut out = Vec::new();
    for (f, fixture) in fixtures.iter().enumerate() {
        for i in 0..n * n * n {
            let c = |k: usize| ((i / n.pow(k as u32)) % n) as f64 / (n - 1) as f64 * 2.0 - 1.0;
            let yaw = ((i * 7 + f) % 5) as f64 - 2.0;
            out.push(iso(
                Vector3::new(0.05 * c(0), 0.05 * c(1), 0.048 * c(2)),
                UnitQuaternion::from_scaled_axis(Vector3::z() * yaw * h / 2.0) * fixture,
            ));
        }
    }
    out
}

pub fn run_simulate_stage(args: &SimStageArgs) -> anyhow::Result<()> {
    use rand::SeedableRng;
    let model = crate::cli_args::load_coil_model(&args.coils)?;
    let text = std::fs::read_to_string(&args.coils)?;
    let Some(section) = stage_from_toml_str(&text, &args.coils.display().to_string())
        .map_err(|e| anyhow::anyhow!("--coils {e}"))?
    else {
        return Err(UsageError(format!(
            "--coils {}: needs a [stage] table with the true frames",
            args.coils.display()
        ))
        .into());
    };
    let mut rng = rand::rngs::StdRng::seed_from_u64(args.seed);
    let mut text = String::new();
    for (k, m) in stage_grid(args.grid as usize).iter().enumerate() {
        let pose = section.frames.pose(m);
        let Some(s) = model.signals(&pose) else {
            bail!("the model is undefined at stage pose {k} (a receiver on a transmitter coil)");
        };
        let s = args.noise.apply(&s, &mut rng);
        let q = m.rotation;
        let rows: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|t| s[(r, t)]));
        text.push_str(
            &serde_json::json!({
                "file": "simulate-stage",
                "line": k + 1,
                "stage_from_mover": {
                    "position_m": [m.translation.x, m.translation.y, m.translation.z],
                    "quat_wxyz": [q.w, q.i, q.j, q.k],
                },
                "s": rows,
            })
            .to_string(),
        );
        text.push('\n');
    }
    crate::output::write_text(&args.output, &text)
}
