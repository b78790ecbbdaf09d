//! `emtrack calibrate register`: paired-point rigid registration of tracker points to
//! lab points, written as `lab_from_tracker` for `--output-frame lab`.

use std::io::Write;
use std::path::PathBuf;

use anyhow::bail;
use emtrack_core::calibration::{RegistrationError, register_points};
use emtrack_core::nalgebra::Vector3;
use emtrack_io::pose_input::read_point_list;

use super::pivot::{open_input, provenance};

/// `calibrate register`.
#[derive(clap::Args, Debug)]
pub struct RegisterArgs {
    /// Points measured by the tracker (tracker frame, metres), one per line: x y z
    /// (commas and/or blanks), a JSON array [x, y, z], or a pose record (its position_m);
    /// - for standard input.
    #[arg(long, value_name = "POINTS")]
    pub tracker: PathBuf,
    /// The same points in the lab frame, in the same order and format.
    #[arg(long, value_name = "POINTS")]
    pub lab: PathBuf,
    /// Registration file to write (TOML: [lab_from_tracker] and the FRE), or - for
    /// standard output (the report then goes to stderr).
    #[arg(long, short, value_name = "FILE.toml")]
    pub output: PathBuf,
    /// Print the report as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run_register(args: &RegisterArgs) -> anyhow::Result<()> {
    if args.tracker.as_os_str() == "-" && args.lab.as_os_str() == "-" {
        return Err(crate::cli_args::UsageError(
            "--tracker - and --lab -: only one input can be standard input".into(),
        )
        .into());
    }
    let (reader, tracker_name) = open_input(&args.tracker)?;
    let tracker = read_point_list(reader, &tracker_name)?;
    let (reader, lab_name) = open_input(&args.lab)?;
    let lab = read_point_list(reader, &lab_name)?;
    if tracker.len() != lab.len() {
        let (longer, name, other) = if tracker.len() > lab.len() {
            (&tracker, &tracker_name, &lab_name)
        } else {
            (&lab, &lab_name, &tracker_name)
        };
        let shorter = tracker.len().min(lab.len());
        bail!(
            "{name}: line {}: point {} has no partner in {other} ({} tracker and {} lab points; the points pair by order)",
            longer[shorter].0,
            shorter + 1,
            tracker.len(),
            lab.len()
        );
    }
    let a: Vec<Vector3<f64>> = tracker.iter().map(|(_, p)| *p).collect();
    let b: Vec<Vector3<f64>> = lab.iter().map(|(_, p)| *p).collect();
    let reg = register_points(&a, &b).map_err(|e| {
        let which = match e {
            RegistrationError::Collinear { set, .. }
            | RegistrationError::Coincident { set }
            | RegistrationError::NonFinite { set, .. } => match set {
                emtrack_core::calibration::PointSet::Tracker => tracker_name.as_str(),
                emtrack_core::calibration::PointSet::Lab => lab_name.as_str(),
            },
            _ => tracker_name.as_str(),
        };
        anyhow::anyhow!("{which}: register: {e}")
    })?;
    let fre_m: Vec<f64> = a.iter().zip(&b).map(|(p, q)| reg.fre_m(p, q)).collect();
    let mut table = emtrack_io::registration::registration_table(&reg, &fre_m);
    provenance(
        &mut table,
        "paired-point (Umeyama)",
        &format!("{tracker_name} → {lab_name}"),
    );
    crate::output::write_text(&args.output, &toml::to_string(&table)?)?;

    let to_stderr = crate::output::is_stdout(&args.output);
    let mut out: Box<dyn Write> = if to_stderr {
        Box::new(std::io::stderr())
    } else {
        Box::new(std::io::stdout().lock())
    };
    let f = &reg.lab_from_tracker;
    let t = f.translation.vector;
    let q = f.rotation;
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    let quat = [s * q.w, s * q.i, s * q.j, s * q.k];
    if args.json {
        let report = serde_json::json!({
            "lab_from_tracker": {"position_m": [t.x, t.y, t.z], "quat_wxyz": quat},
            "fre_rms_m": reg.fre_rms_m,
            "fre_max_m": reg.fre_max_m,
            "fre_m": fre_m,
            "points": reg.points,
        });
        writeln!(out, "{report}")?;
    } else {
        writeln!(
            out,
            "paired-point registration of {} points ({tracker_name} → {lab_name})",
            reg.points
        )?;
        writeln!(
            out,
            "lab_from_tracker: position_m = [{:.6}, {:.6}, {:.6}], quat_wxyz = [{:.6}, {:.6}, {:.6}, {:.6}] ({:.2}° rotation)",
            t.x,
            t.y,
            t.z,
            quat[0],
            quat[1],
            quat[2],
            quat[3],
            q.angle().to_degrees()
        )?;
        writeln!(
            out,
            "FRE: rms {:.4} mm, max {:.4} mm (point {}, {} line {})",
            reg.fre_rms_m * 1e3,
            reg.fre_max_m * 1e3,
            reg.max_index + 1,
            tracker_name,
            tracker[reg.max_index].0
        )?;
        for (i, e) in fre_m.iter().enumerate() {
            writeln!(out, "  point {:>3}: {:.4} mm", i + 1, e * 1e3)?;
        }
        writeln!(
            out,
            "written to {}",
            crate::output::display_name(&args.output)
        )?;
    }
    out.flush()?;
    Ok(())
}
