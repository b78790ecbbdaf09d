//! `emtrack simulate`: signal matrices of a pose or of the built-in trajectory.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use emtrack_core::{CoilModel, EulerAngles, Pose, Sphere, SphericalPosition, nalgebra::Vector3};
use emtrack_io::GainSource;
use rand::{SeedableRng, rngs::StdRng};

use crate::cli_args::{gains_value, load_coil_model, load_gains};
use crate::sim::{Noise, demo_trajectory};

/// Signal matrices S (nine numbers row-major per line, the input of `solve`) of one pose,
/// or, without --pose, of the built-in trajectory (a figure-eight in front of the
/// transmitter), with optional Gaussian measurement noise.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Pose as R,ALPHA,BETA,PSI,THETA,PHI (metres, degrees).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_pose)]
    pub pose: Option<Pose>,
    /// Gains: a named set or a calibration file.
    #[arg(long, short, value_parser = gains_value, default_value = "paper")]
    pub gains: GainSource,
    /// Noise: SIGMA in signal units, or P% of each matrix's largest element.
    #[arg(long, value_parser = Noise::parse, default_value = "0")]
    pub noise: Noise,
    /// Seed of the noise generator (same seed, same output).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Number of matrices: repeats of --pose (default 1), or samples of the trajectory
    /// (default 200).
    #[arg(long)]
    pub count: Option<usize>,
    /// Simulated hardware: a coil characterization file (TOML, docs/design.md) instead
    /// of the point-dipole model with --gains.
    #[arg(long, value_name = "FILE")]
    pub coils: Option<PathBuf>,
    /// A field distorter: a sphere at X,Y,Z (transmitter frame, m) of RADIUS_M, with
    /// response K = (μr−1)/(μr+2) (default 1, ferromagnetic; −0.5 for a conductor at
    /// high frequency), seen as the induced dipole of the transmitter's field. Repeatable.
    #[arg(long, allow_hyphen_values = true, value_parser = parse_sphere, value_name = "X,Y,Z,RADIUS_M[,K]")]
    pub sphere: Vec<Sphere>,
    /// Output: text (nine numbers per line) or jsonl ({"s": [[…],[…],[…]]}).
    #[arg(long, value_enum, default_value = "text")]
    pub format: MatrixFormat,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MatrixFormat {
    Text,
    Jsonl,
}

fn parse_sphere(text: &str) -> Result<Sphere, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected X,Y,Z,RADIUS_M[,K]"))?;
    if !(v.len() == 4 || v.len() == 5) || !v.iter().all(|x| x.is_finite()) {
        return Err(format!(
            "{text:?}: expected four or five finite numbers X,Y,Z,RADIUS_M[,K]"
        ));
    }
    if v[3] <= 0.0 {
        return Err(format!("{text:?}: the radius must be positive"));
    }
    let response = v.get(4).copied().unwrap_or(1.0);
    if !(-0.5..=1.0).contains(&response) {
        return Err(format!("{text:?}: K = (μr−1)/(μr+2) lies in [−0.5, 1]"));
    }
    Ok(Sphere {
        centre_m: Vector3::new(v[0], v[1], v[2]),
        radius_m: v[3],
        response,
    })
}

fn parse_pose(text: &str) -> Result<Pose, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{text:?}: expected six numbers R,ALPHA,BETA,PSI,THETA,PHI"))?;
    if v.len() != 6 {
        return Err(format!(
            "{text:?}: expected six numbers R,ALPHA,BETA,PSI,THETA,PHI, found {}",
            v.len()
        ));
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(format!("{text:?}: every value must be finite"));
    }
    if v[0] <= 0.0 {
        return Err(format!("{text:?}: R must be positive"));
    }
    Ok(Pose::from_spherical_euler(
        SphericalPosition::from_degrees(v[0], v[1], v[2]),
        EulerAngles::from_degrees(v[3], v[4], v[5]),
    ))
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let model = match &args.coils {
        Some(path) => load_coil_model(path)?,
        None => CoilModel::ideal(load_gains(&args.gains)?),
    };
    let poses = match args.pose {
        Some(p) => vec![p; args.count.unwrap_or(1)],
        None => demo_trajectory(args.count.unwrap_or(200)),
    };
    if poses.is_empty() {
        bail!("--count 0: nothing to simulate");
    }
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for pose in &poses {
        let mut s = model
            .signals(pose)
            .context("the simulated pose lies on a coil")?;
        for sphere in &args.sphere {
            s += sphere
                .scattered_signals(&model, pose)
                .context("a --sphere lies on a coil or the sensor")?;
        }
        let s = args.noise.apply(&s, &mut rng);
        match args.format {
            MatrixFormat::Text => {
                let mut first = true;
                for r in 0..3 {
                    for t in 0..3 {
                        if !first {
                            out.write_all(b" ")?;
                        }
                        first = false;
                        write!(out, "{}", s[(r, t)])?;
                    }
                }
                out.write_all(b"\n")?;
            }
            MatrixFormat::Jsonl => {
                let rows: [[f64; 3]; 3] =
                    std::array::from_fn(|r| std::array::from_fn(|t| s[(r, t)]));
                serde_json::to_writer(&mut out, &serde_json::json!({ "s": rows }))?;
                out.write_all(b"\n")?;
            }
        }
    }
    out.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_argument() {
        let p = parse_pose("0.3,30,45,10,30,45").unwrap();
        assert!((p.position_m.norm() - 0.3).abs() < 1e-15);
        assert!(parse_pose("0.3,30,45").is_err());
        assert!(parse_pose("-0.3,30,45,10,30,45").is_err());
        assert!(parse_pose("0.3,30,45,10,30,nan").is_err());
        assert!(parse_pose("0.3,-30,45,-10,-30,-45").is_ok());
        assert!(parse_sphere("0.3,0.05,-0.02,0.01").is_ok());
        assert_eq!(parse_sphere("0,0,0,0.01,-0.5").unwrap().response, -0.5);
        assert!(parse_sphere("0,0,0,0").is_err());
        assert!(parse_sphere("0,0,0,0.01,2").is_err());
        assert!(parse_sphere("0,0,0").is_err());
    }
}
