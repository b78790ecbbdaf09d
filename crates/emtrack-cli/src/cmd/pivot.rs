//! `emtrack calibrate pivot`: a tool's tip offset from a recording of it pivoting about a
//! fixed point, and `calibrate simulate-pivot`, the poses of such a recording.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use emtrack_core::Pose;
use emtrack_core::calibration::{PivotResult, PivotSweep, SensorDirection, pivot_calibration};
use emtrack_core::nalgebra::{Rotation3, Vector3};
use emtrack_io::pose_input::{PoseLine, read_pose_records};

use crate::cli_args::{UsageError, positive_f64};

/// `calibrate pivot`.
#[derive(clap::Args, Debug)]
pub struct PivotArgs {
    /// Poses of the tool's sensor while its tip rests in a divot: pose records as `solve`
    /// and `track` write them (JSON lines with position_m and quat_wxyz; records with
    /// "error" are skipped and counted), or - for standard input.
    #[arg(default_value = "-")]
    pub input: PathBuf,
    /// Use only the records of this sensor ("sensor" key); needed when the records name
    /// several sensors. In a sequence file: the transform NAMEToTracker.
    #[arg(long, value_name = "NAME")]
    pub sensor: Option<String>,
    /// A sequence file (FILE.igs.mha, FILE.seq.nrrd, ours or PLUS's): use this transform
    /// (its name without "Transform", e.g. StylusToReference); frames whose status is not
    /// OK are skipped and counted.
    #[arg(long, value_name = "NAME", conflicts_with = "sensor")]
    pub transform: Option<String>,
    /// Smallest rms swing, degrees, that counts as determining the tip (docs/design.md,
    /// "Pivot calibration"); a recording that turned less in some direction is refused.
    #[arg(long, value_name = "DEG", default_value_t = 5.0, value_parser = positive_f64)]
    pub min_swing_deg: f64,
    /// Write tip_from_sensor_m, pivot_m and rms_m (TOML) to this file (- for standard
    /// output; the report then goes to stderr).
    #[arg(long, short, value_name = "FILE.toml")]
    pub output: Option<PathBuf>,
    /// Print the report as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// `calibrate simulate-pivot`: pose records of a tool pivoting about a point.
#[derive(clap::Args, Debug)]
pub struct SimPivotArgs {
    /// The pivot point (tracker frame), x,y,z in metres.
    #[arg(long, value_parser = vec3_value, allow_hyphen_values = true, default_value = "0.3,0,0")]
    pub pivot: Vector3<f64>,
    /// The tip in the sensor frame, x,y,z in metres (the shaft points from the tip to
    /// the sensor).
    #[arg(long, value_parser = vec3_value, allow_hyphen_values = true, default_value = "0,0,-0.15")]
    pub tip: Vector3<f64>,
    /// Half-angle of the cone the shaft sweeps, degrees (about the sensor attitude
    /// --neutral).
    #[arg(long, value_name = "DEG", default_value_t = 30.0, value_parser = positive_f64)]
    pub cone_deg: f64,
    /// Amplitude of the spin about the shaft, degrees.
    #[arg(long, value_name = "DEG", default_value_t = 0.0, value_parser = crate::cli_args::non_negative_f64)]
    pub spin_deg: f64,
    /// The sensor's attitude at the cone's axis, as a rotation vector x,y,z in degrees
    /// (axis × angle; default none).
    #[arg(long, value_parser = vec3_value, allow_hyphen_values = true, default_value = "0,0,0")]
    pub neutral_deg: Vector3<f64>,
    /// Number of poses.
    #[arg(long, default_value_t = 200, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    pub count: usize,
}

fn vec3_value(text: &str) -> Result<Vector3<f64>, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected three numbers x,y,z"))?;
    match v[..] {
        [x, y, z] if v.iter().all(|a| a.is_finite()) => Ok(Vector3::new(x, y, z)),
        _ => Err(format!("{text:?}: expected three finite numbers x,y,z")),
    }
}

/// Opens an input file or standard input, with its name for messages.
pub(crate) fn open_input(path: &Path) -> anyhow::Result<(Box<dyn BufRead>, String)> {
    crate::cli_args::check_input_file(path)?;
    if path.as_os_str() == "-" {
        Ok((Box::new(BufReader::new(std::io::stdin())), "<stdin>".into()))
    } else {
        let file =
            std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        Ok((Box::new(BufReader::new(file)), path.display().to_string()))
    }
}

/// The provenance keys of a file a calibration writes: method, when, by what, from what.
pub(crate) fn provenance(t: &mut toml::Table, method: &str, source: &str) {
    let text = |s: &str| toml::Value::String(s.to_string());
    t.insert("method".into(), text(method));
    t.insert(
        "created".into(),
        text(&emtrack_io::rfc3339_utc(std::time::SystemTime::now())),
    );
    t.insert(
        "created_by".into(),
        text(concat!("emtrack ", env!("CARGO_PKG_VERSION"))),
    );
    t.insert("source".into(), text(source));
}

pub(crate) fn toml_vec3(v: &Vector3<f64>) -> toml::Value {
    toml::Value::Array(v.iter().map(|&x| toml::Value::Float(x)).collect())
}

/// The poses of the chosen sensor, the lines they came from and the number skipped (with
/// an error).
fn select(
    records: Vec<PoseLine>,
    sensor: Option<&str>,
    name: &str,
) -> anyhow::Result<(Vec<Pose>, Vec<u64>, usize)> {
    let mut names: Vec<&str> = records.iter().filter_map(|r| r.sensor.as_deref()).collect();
    names.sort_unstable();
    names.dedup();
    let list = names.join(", ");
    match sensor {
        None if names.len() > 1 => bail!(
            "{name}: the records name several sensors ({list}): choose one with --sensor NAME"
        ),
        Some(s) if !names.contains(&s) => {
            if names.is_empty() {
                bail!("{name}: --sensor {s}: the records carry no \"sensor\" key");
            }
            bail!("{name}: --sensor {s}: no record of that sensor (found: {list})")
        }
        _ => {}
    }
    let mut poses = Vec::new();
    let mut lines = Vec::new();
    let mut skipped = 0;
    for r in records {
        if sensor.is_some() && r.sensor.as_deref() != sensor {
            continue;
        }
        match r.pose {
            Ok(p) => {
                poses.push(p);
                lines.push(r.line);
            }
            Err(_) => skipped += 1,
        }
    }
    Ok((poses, lines, skipped))
}

fn report_json(r: &PivotResult, max_line: u64, skipped: usize, name: &str) -> serde_json::Value {
    let v = |x: &Vector3<f64>| [x.x, x.y, x.z];
    serde_json::json!({
        "input": name,
        "tip_from_sensor_m": v(&r.tip_from_sensor_m),
        "pivot_m": v(&r.pivot_m),
        "rms_m": r.rms_m,
        "max_m": r.max_m,
        "max_line": max_line,
        "poses": r.poses,
        "skipped": skipped,
        "max_tilt_deg": r.max_tilt_rad.to_degrees(),
        "swing_deg": r.swing_rad.map(f64::to_degrees),
        "weakest_direction": v(&r.swing_directions[0]),
    })
}

fn report_text(
    out: &mut dyn Write,
    r: &PivotResult,
    max_line: u64,
    skipped: usize,
    name: &str,
) -> std::io::Result<()> {
    let mm = |x: f64| x * 1e3;
    let t = &r.tip_from_sensor_m;
    let c = &r.pivot_m;
    let skipped_note = if skipped > 0 {
        format!(" ({skipped} record(s) with an error skipped)")
    } else {
        String::new()
    };
    writeln!(
        out,
        "pivot calibration of {} poses from {name}{skipped_note}",
        r.poses
    )?;
    writeln!(
        out,
        "tip_from_sensor_m = [{:.6}, {:.6}, {:.6}]   (|t| = {:.3} mm)",
        t.x,
        t.y,
        t.z,
        mm(t.norm())
    )?;
    writeln!(
        out,
        "pivot_m           = [{:.6}, {:.6}, {:.6}]   (tracker frame)",
        c.x, c.y, c.z
    )?;
    writeln!(
        out,
        "residual |R·t + p − pivot|: rms {:.4} mm, max {:.4} mm (line {max_line})",
        mm(r.rms_m),
        mm(r.max_m)
    )?;
    let d = r.swing_directions[0];
    writeln!(
        out,
        "rotation range used: up to {:.1}° from the mean attitude; rms swing {:.1}° (weakest, along {}) to {:.1}°",
        r.max_tilt_rad.to_degrees(),
        r.swing_rad[0].to_degrees(),
        SensorDirection([d.x, d.y, d.z]),
        r.swing_rad[2].to_degrees()
    )
}

pub fn run_pivot(args: &PivotArgs) -> anyhow::Result<()> {
    let (poses, lines, skipped, name) = if crate::cmd::convert::is_sequence_file(&args.input) {
        let (records, name, chosen) = crate::cmd::convert::pose_records(
            &args.input,
            args.transform.as_deref(),
            args.sensor.as_deref(),
        )?;
        let (poses, lines, skipped) = select(records, Some(&chosen), &name)?;
        (poses, lines, skipped, format!("{name} ({chosen})"))
    } else {
        if args.transform.is_some() {
            return Err(UsageError(
                "--transform NAME is for sequence files (FILE.igs.mha, FILE.seq.nrrd)".into(),
            )
            .into());
        }
        let (reader, name) = open_input(&args.input)?;
        let records = read_pose_records(reader, &name)?;
        let (poses, lines, skipped) = select(records, args.sensor.as_deref(), &name)?;
        (poses, lines, skipped, name)
    };
    let result = pivot_calibration(&poses, args.min_swing_deg.to_radians()).map_err(|e| {
        let skipped = if skipped > 0 {
            format!(" ({skipped} record(s) with an error skipped)")
        } else {
            String::new()
        };
        anyhow::anyhow!("{name}: pivot: {} pose(s){skipped}: {e}", poses.len())
    })?;
    let max_line = lines[result.max_index];
    if let Some(path) = &args.output {
        let mut t = toml::Table::new();
        t.insert(
            "tip_from_sensor_m".into(),
            toml_vec3(&result.tip_from_sensor_m),
        );
        t.insert("pivot_m".into(), toml_vec3(&result.pivot_m));
        t.insert("rms_m".into(), toml::Value::Float(result.rms_m));
        t.insert("max_m".into(), toml::Value::Float(result.max_m));
        t.insert("poses".into(), toml::Value::Integer(result.poses as i64));
        t.insert("skipped".into(), toml::Value::Integer(skipped as i64));
        t.insert(
            "max_tilt_deg".into(),
            toml::Value::Float(result.max_tilt_rad.to_degrees()),
        );
        provenance(&mut t, "pivot", &name);
        crate::output::write_text(path, &toml::to_string(&t)?)?;
    }
    let to_stderr = args.output.as_deref().is_some_and(crate::output::is_stdout);
    let mut out: Box<dyn Write> = if to_stderr {
        Box::new(std::io::stderr())
    } else {
        Box::new(std::io::stdout().lock())
    };
    if args.json {
        writeln!(out, "{}", report_json(&result, max_line, skipped, &name))?;
    } else {
        report_text(&mut out, &result, max_line, skipped, &name)?;
        if let Some(path) = &args.output {
            writeln!(out, "written to {}", crate::output::display_name(path))?;
        }
    }
    out.flush()?;
    Ok(())
}

pub fn run_simulate_pivot(args: &SimPivotArgs) -> anyhow::Result<()> {
    crate::cli_args::warn_if_implausible_distance("--pivot", args.pivot.norm());
    crate::cli_args::warn_if_implausible_distance("--tip", args.tip.norm());
    if args.cone_deg >= 90.0 {
        return Err(UsageError(format!(
            "--cone-deg {}: a pivoting tool tilts less than 90°",
            args.cone_deg
        ))
        .into());
    }
    let motion = PivotSweep {
        neutral_tracker_from_sensor: Rotation3::new(args.neutral_deg.map(f64::to_radians)),
        spin_rad: args.spin_deg.to_radians(),
        ..PivotSweep::new(args.pivot, args.tip, args.cone_deg.to_radians(), args.count)
    };
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for pose in motion.poses() {
        let p = pose.position_m;
        let record = serde_json::json!({
            "position_m": [p.x, p.y, p.z],
            "quat_wxyz": pose.quat_wxyz(),
        });
        writeln!(out, "{record}")?;
    }
    out.flush()?;
    Ok(())
}
