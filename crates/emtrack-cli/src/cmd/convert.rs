//! `emtrack convert`: a sequence file (ours or PLUS's) as pose records, one per frame
//! and transform (docs/reference.md §3), and the pose records of one transform for
//! `calibrate pivot FILE.igs.mha`.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::bail;
use emtrack_io::pose_input::PoseLine;
use emtrack_io::sequence::{Sequence, SequenceFormat, read_sequence};

use crate::cli_args::Format;

/// A PLUS sequence file (.igs.mha/.seq.mha MetaIO, .igs.nrrd/.seq.nrrd NRRD) as pose
/// records: one per frame and transform, {"frame", "t_s", "sensor" (the transform's
/// name, e.g. StylusToTracker), "status", "position_m", "quat_wxyz", "matrix_mm"}, or
/// "error" instead of the pose where the status is not OK or the matrix is not a rigid
/// transform. The records are the ones `calibrate pivot` and `register` read.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The sequence file.
    pub input: PathBuf,
    /// Output format (csv: frame, t_s, sensor, status, x_m, y_m, z_m, qw, qx, qy, qz,
    /// error).
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub format: Format,
    /// Only this transform (its name without "Transform", e.g. StylusToReference).
    #[arg(long, value_name = "NAME")]
    pub transform: Option<String>,
}

/// Whether a path names a sequence file (by its extension).
pub fn is_sequence_file(path: &Path) -> bool {
    SequenceFormat::from_path(path).is_some()
}

fn open(path: &Path) -> anyhow::Result<(Sequence, String)> {
    crate::cli_args::check_input_file(path)?;
    Ok((read_sequence(path)?, path.display().to_string()))
}

/// The name of the transform to use: `--transform NAME` as given, `--sensor NAME` as
/// `NAMEToTracker` (or `NAME` itself when the file has a transform of that name), or
/// the file's only transform.
fn choose(
    seq: &Sequence,
    transform: Option<&str>,
    sensor: Option<&str>,
    name: &str,
) -> anyhow::Result<String> {
    let names = seq.transform_names();
    let list = names.join(", ");
    let wanted = match (transform, sensor) {
        (Some(t), _) => t.to_string(),
        (None, Some(s)) if names.contains(&s) => s.to_string(),
        (None, Some(s)) => format!("{s}ToTracker"),
        (None, None) => match names[..] {
            [one] => one.to_string(),
            [] => bail!("{name}: the file has no transform"),
            _ => bail!(
                "{name}: the file has several transforms ({list}): choose one with --transform NAME"
            ),
        },
    };
    if !names.contains(&wanted.as_str()) {
        bail!("{name}: no transform {wanted} in the file (found: {list})");
    }
    Ok(wanted)
}

/// The poses of one transform of a sequence file, as pose records: "line" is the frame
/// index, a frame whose status is not OK (or whose matrix is not rigid) an error record.
pub fn pose_records(
    path: &Path,
    transform: Option<&str>,
    sensor: Option<&str>,
) -> anyhow::Result<(Vec<PoseLine>, String, String)> {
    let (seq, name) = open(path)?;
    let chosen = choose(&seq, transform, sensor, &name)?;
    let records = seq
        .frames
        .iter()
        .filter_map(|f| {
            let t = f.transform(&chosen)?;
            let pose = if t.is_ok() {
                t.pose()
            } else {
                Err(format!("status {}", t.status.as_deref().unwrap_or("")))
            };
            Some(PoseLine {
                line: f.index,
                sensor: Some(chosen.clone()),
                pose,
            })
        })
        .collect();
    Ok((records, name, chosen))
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let (seq, name) = open(&args.input)?;
    if let Some(t) = &args.transform {
        choose(&seq, Some(t), None, &name)?;
    }
    let stdout = std::io::stdout().lock();
    let mut out = std::io::BufWriter::new(stdout);
    if args.format == Format::Csv {
        writeln!(out, "frame,t_s,sensor,status,x_m,y_m,z_m,qw,qx,qy,qz,error")?;
    }
    for f in &seq.frames {
        for t in &f.transforms {
            if args.transform.as_ref().is_some_and(|w| *w != t.name) {
                continue;
            }
            let status = t.status.as_deref().unwrap_or("OK");
            let pose = if t.is_ok() {
                t.pose()
            } else {
                Err(format!("status {status}"))
            };
            match args.format {
                Format::Jsonl => {
                    let mut r = serde_json::json!({
                        "frame": f.index,
                        "t_s": f.timestamp_s,
                        "sensor": t.name,
                        "status": status,
                        "matrix_mm": t.matrix,
                    });
                    match &pose {
                        Ok(p) => {
                            let v = p.position_m;
                            r["position_m"] = serde_json::json!([v.x, v.y, v.z]);
                            r["quat_wxyz"] = serde_json::json!(p.quat_wxyz());
                        }
                        Err(e) => r["error"] = serde_json::json!(e),
                    }
                    writeln!(out, "{r}")?;
                }
                Format::Csv => {
                    write!(out, "{},{},{},{status},", f.index, f.timestamp_s, t.name)?;
                    match &pose {
                        Ok(p) => {
                            let v = p.position_m;
                            let [w, x, y, z] = p.quat_wxyz();
                            writeln!(out, "{},{},{},{w},{x},{y},{z},", v.x, v.y, v.z)?;
                        }
                        Err(e) => writeln!(out, ",,,,,,,\"{}\"", e.replace('"', "\"\""))?,
                    }
                }
            }
        }
    }
    out.flush()?;
    Ok(())
}
