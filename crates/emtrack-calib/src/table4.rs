//! The paper's Table 4 (`emtrack paper --real-data DIR`) comparison (isotropic vs
//! anisotropic gains, azimuth error at stations) repeated on a real stage data set, with
//! the characterized model beside it.
//!
//! The frames come first: `calibrate stage`'s joint fit on `DIR/calibration.jsonl` (from
//! `--real-start`, or the global search) gives `stage_from_transmitter` and
//! `mover_from_sensor`, hence every record's true pose in the transmitter frame. Then,
//! on the calibration records at those poses: the **isotropic** model (one gain
//! magnitude, each pair's polarity kept), the **anisotropic** gains from **three
//! records** (the ones nearest the paper's P0 = centre, P1, P2 = ±5 cm along the stage x
//! axis, sensor unturned; the paper's rank-one `G = K·Cᵀ` by least squares on those
//! three, as eq. 18–20 need its exact layout) and by **least squares** on all records, and the
//! **characterized** coils (and, for comparison, nine free gains by least squares) of the joint fit. Each solves `DIR/test.jsonl` (refined, in
//! the transmitter frame); the records are grouped into six stations by true azimuth α
//! (equal-count sextiles) as in Table 4.

use std::io::Write;

use emtrack_core::calibration::{GainModel, Observation, PointsFit, StageFit, StageFrames};
use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_core::solver::Workspace;
use emtrack_core::{CoilModel, GainMatrix, HemisphereMode, Pose, Tracker, coupling_matrix};

use crate::stage::{SourcedRecord, StageError, fit_with_search};

/// Why the comparison cannot run.
#[derive(Debug, thiserror::Error)]
pub enum Table4Error {
    /// The stage fit of the frames.
    #[error(transparent)]
    Stage(#[from] StageError),
    /// A gain fit.
    #[error(transparent)]
    Fit(#[from] emtrack_core::calibration::FitError),
    /// Fitted gains that are not a gain matrix.
    #[error(transparent)]
    Gains(#[from] emtrack_core::GainError),
    /// The calibration positions span no volume.
    #[error("the calibration positions span no volume")]
    NoVolume,
    /// The workspace is centred on the transmitter.
    #[error("the workspace is centred on the transmitter")]
    Centred,
    /// Writing the table.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// Least-squares gains of the dipole model at known poses, per element,
/// `G[r][t] = Σ w²S·F / Σ w²F²` (`w = 1/max|S|`), or with `isotropic` one magnitude
/// `g = Σ w²|S·F| / Σ w²F²` with each element's sign.
fn gains(poses: &[Pose], s: &[Matrix3<f64>], isotropic: bool) -> Result<GainMatrix, Table4Error> {
    let mut num = Matrix3::zeros();
    let mut den = Matrix3::zeros();
    for (p, s) in poses.iter().zip(s) {
        let f = coupling_matrix(p);
        let w = 1.0 / s.amax();
        num += s.component_mul(&f) * (w * w);
        den += f.component_mul(&f) * (w * w);
    }
    let g = num.component_div(&den);
    let g = if isotropic {
        let mag = num.iter().map(|v| v.abs()).sum::<f64>() / den.sum();
        g.map(|v| mag * v.signum())
    } else {
        g
    };
    Ok(GainMatrix::new(g)?)
}

/// The paper's anisotropic gains `G = K·Cᵀ` (rank one, eq. 1–2) by least squares at
/// known poses (`PointsFit`, rank-one).
fn rank_one(poses: &[Pose], s: &[Matrix3<f64>]) -> Result<GainMatrix, Table4Error> {
    let obs: Vec<Observation> = poses
        .iter()
        .zip(s)
        .map(|(p, s)| Observation {
            position_m: p.position_m,
            sensor_from_transmitter: p.sensor_from_transmitter,
            s: *s,
        })
        .collect();
    let fit = PointsFit {
        model: GainModel::RankOne,
        ..PointsFit::default()
    }
    .fit(&obs)?;
    Ok(GainMatrix::new(fit.gains)?)
}

struct Errors {
    alpha_deg: Vec<Option<f64>>,
    position_m: Vec<f64>,
    orientation_deg: Vec<f64>,
    refused: usize,
}

fn evaluate(mut tracker: Tracker, truth: &[Pose], s: &[Matrix3<f64>]) -> Errors {
    let mut e = Errors {
        alpha_deg: Vec::new(),
        position_m: Vec::new(),
        orientation_deg: Vec::new(),
        refused: 0,
    };
    for (t, s) in truth.iter().zip(s) {
        match tracker.solve(s) {
            Ok(r) => {
                let mut d =
                    (r.pose.spherical().azimuth_rad - t.spherical().azimuth_rad).to_degrees();
                d = (d + 540.0) % 360.0 - 180.0;
                e.alpha_deg.push(Some(d));
                e.position_m.push((r.pose.position_m - t.position_m).norm());
                e.orientation_deg
                    .push(r.pose.attitude_error_rad(t).to_degrees());
            }
            Err(_) => {
                e.alpha_deg.push(None);
                e.refused += 1;
            }
        }
    }
    e
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// The paper's Table 4: (station, true α, isotropic, anisotropic) in degrees.
const TABLE4: [(u32, f64, f64, f64); 6] = [
    (1, 10.0, 6.75, 9.1),
    (2, 20.0, 15.6, 18.0),
    (3, 30.0, 24.8, 30.1),
    (4, 40.0, 34.2, 41.0),
    (5, 50.0, 54.1, 50.3),
    (6, 60.0, 64.3, 61.0),
];

/// The comparison as Markdown on `out`: the frames by the stage fit of `cal` (from
/// `nominal`, or the global search), then each model solving `test`. `name` names the
/// data set in the heading.
pub fn table4(
    name: &str,
    cal: &[SourcedRecord],
    test: &[SourcedRecord],
    start_model: &CoilModel,
    nominal: Option<&StageFrames>,
    out: &mut impl Write,
) -> Result<(), Table4Error> {
    let fitter = StageFit::default();
    let obs: Vec<_> = cal.iter().map(|r| r.obs).collect();
    let (fit, how) = fit_with_search(&fitter, start_model, nominal, &obs, cal, 0.01, &mut |_| {
        Ok(())
    })?;
    let frames = fit.frames;
    let cal_truth: Vec<Pose> = obs
        .iter()
        .map(|o| frames.pose(&o.stage_from_mover))
        .collect();
    let cal_s: Vec<Matrix3<f64>> = obs.iter().map(|o| o.s).collect();
    let workspace = Workspace::around(cal_truth.iter().map(|p| p.position_m), 0.02)
        .ok_or(Table4Error::NoVolume)?;
    let hemisphere = workspace.hemisphere().ok_or(Table4Error::Centred)?;
    // The three records of the paper's layout: nearest the stage centre and ±5 cm along
    // stage x, mover unturned.
    let near = |q: Vector3<f64>| {
        (0..obs.len())
            .min_by(|&a, &b| {
                let d = |i: usize| {
                    let m = &obs[i].stage_from_mover;
                    (m.translation.vector - q).norm() + 0.1 * m.rotation.angle()
                };
                d(a).total_cmp(&d(b))
            })
            .unwrap_or(0)
    };
    let three: Vec<usize> = [0.0, 0.05, -0.05]
        .iter()
        .map(|x| near(Vector3::new(*x, 0.0, 0.0)))
        .collect();
    let pick = |v: &[Pose]| three.iter().map(|&i| v[i]).collect::<Vec<_>>();
    let pick_s = three.iter().map(|&i| cal_s[i]).collect::<Vec<_>>();
    let models: Vec<(&str, Tracker)> = vec![
        (
            "isotropic gain",
            Tracker::new(
                gains(&cal_truth, &cal_s, true)?,
                HemisphereMode::Fixed(hemisphere),
            ),
        ),
        (
            "anisotropic K·Cᵀ, three records",
            Tracker::new(
                rank_one(&pick(&cal_truth), &pick_s)?,
                HemisphereMode::Fixed(hemisphere),
            ),
        ),
        (
            "anisotropic K·Cᵀ, least squares",
            Tracker::new(
                rank_one(&cal_truth, &cal_s)?,
                HemisphereMode::Fixed(hemisphere),
            ),
        ),
        (
            "nine gains, least squares",
            Tracker::new(
                gains(&cal_truth, &cal_s, false)?,
                HemisphereMode::Fixed(hemisphere),
            ),
        ),
        (
            "characterized coils",
            Tracker::new(*fit.model.gains(), HemisphereMode::Fixed(hemisphere))
                .with_model(fit.model)
                .with_workspace(workspace),
        ),
    ];
    let truth: Vec<Pose> = test
        .iter()
        .map(|r| frames.pose(&r.obs.stage_from_mover))
        .collect();
    let test_s: Vec<Matrix3<f64>> = test.iter().map(|r| r.obs.s).collect();
    let results: Vec<(&str, Errors)> = models
        .into_iter()
        .map(|(name, t)| (name, evaluate(t, &truth, &test_s)))
        .collect();
    // Stations: sextiles of the true azimuth, unwrapped around the workspace centre's.
    let centre_deg = workspace
        .centre()
        .y
        .atan2(workspace.centre().x)
        .to_degrees();
    let azimuth = |p: &Pose| {
        let a = p.spherical().azimuth_rad.to_degrees() - centre_deg;
        (a + 540.0) % 360.0 - 180.0 + centre_deg
    };
    let mut order: Vec<usize> = (0..truth.len()).collect();
    order.sort_by(|&a, &b| azimuth(&truth[a]).total_cmp(&azimuth(&truth[b])));
    writeln!(
        out,
        "# The paper's Table 4 on real data: {} (frames by `calibrate stage`, start: {how}; {} calibration, {} test records)\n",
        name,
        cal.len(),
        test.len()
    )?;
    write!(out, "| station | true α (mean) |")?;
    for (name, _) in &results {
        write!(out, " {name}: α error RMS |")?;
    }
    writeln!(out, " error reduction (isotropic → K·Cᵀ least squares) |")?;
    writeln!(out, "| --- | --- |{}", " --- |".repeat(results.len() + 1))?;
    let n = order.len();
    for k in 0..6 {
        let idx = &order[k * n / 6..(k + 1) * n / 6];
        let alpha = idx.iter().map(|&i| azimuth(&truth[i])).sum::<f64>() / idx.len().max(1) as f64;
        write!(out, "| {} | {alpha:.2}° |", k + 1)?;
        let mut errs = Vec::new();
        for (_, e) in &results {
            let r = rms(idx.iter().filter_map(|&i| e.alpha_deg[i]));
            errs.push(r);
            write!(out, " {r:.3}° |")?;
        }
        writeln!(out, " {:.1} % |", 100.0 * (errs[0] - errs[2]) / errs[0])?;
    }
    writeln!(
        out,
        "\n| model | α error RMS | position RMS | orientation RMS | refused |"
    )?;
    writeln!(out, "| --- | --- | --- | --- | --- |")?;
    for (name, e) in &results {
        writeln!(
            out,
            "| {name} | {:.3}° | {:.3} mm | {:.3}° | {} of {} |",
            rms(e.alpha_deg.iter().flatten().copied()),
            1e3 * rms(e.position_m.iter().copied()),
            rms(e.orientation_deg.iter().copied()),
            e.refused,
            truth.len()
        )?;
    }
    writeln!(
        out,
        "\nThe paper's Table 4 (its own hardware; azimuth α at six stations, degrees):\n"
    )?;
    writeln!(
        out,
        "| station | theoretical | isotropic | anisotropic | increased accuracy (paper: error difference / α) | error reduction |"
    )?;
    writeln!(out, "| --- | --- | --- | --- | --- | --- |")?;
    for (st, t, iso, an) in TABLE4 {
        let (ei, ea) = ((iso - t).abs(), (an - t).abs());
        writeln!(
            out,
            "| {st} | {t} | {iso} (error {ei:.2}) | {an} (error {ea:.2}) | {:.1} % | {:.0} % |",
            100.0 * (ei - ea) / t,
            100.0 * (ei - ea) / ei
        )?;
    }
    Ok(())
}
