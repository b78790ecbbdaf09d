//! `simulate --capture FILE --tracker-config CFG`: a raw capture of every sensor of a
//! tracker configuration, each on its own channels with its own gains or coils, at the
//! pose of `--sensor-pose NAME=…` or moved by `--motion tools` (docs/reference.md §3).

use std::path::Path;

use emtrack_core::nalgebra::Vector3;
use emtrack_core::pivot_motion::PivotMotion;
use emtrack_core::{CoilModel, Pose};
use emtrack_io::{SensorRole, TrackerConfig};
use emtrack_sim::{SensorMotion, SensorScene, SimSensor, render_sensors_capture};

use super::Args;
use crate::cli_args::UsageError;

/// `--motion`: how the sensors without `--sensor-pose` move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Motion {
    /// The tools demo (`serve --demo tools`): the reference sensor static, one other
    /// sensor (the stylus) pivoting about its tip.
    Tools,
}

/// `--sensor-pose NAME=R,ALPHA,BETA,PSI,THETA,PHI`.
pub(super) fn parse_sensor_pose(text: &str) -> Result<(String, Pose), String> {
    let Some((name, pose)) = text.split_once('=') else {
        return Err(format!(
            "{text:?}: expected NAME=R,ALPHA,BETA,PSI,THETA,PHI"
        ));
    };
    Ok((name.trim().to_string(), super::parse::parse_pose(pose)?))
}

/// Every sensor of the configuration with its hardware, channels and motion.
fn sim_sensors(args: &Args, config: &TrackerConfig, name: &str) -> anyhow::Result<Vec<SimSensor>> {
    for (k, (n, _)) in args.sensor_pose.iter().enumerate() {
        if !config.sensors.iter().any(|s| &s.name == n) {
            return Err(UsageError(format!("--sensor-pose {n}: {name} has no sensor {n}")).into());
        }
        if args.sensor_pose[..k].iter().any(|(m, _)| m == n) {
            return Err(UsageError(format!("--sensor-pose {n}: given twice")).into());
        }
    }
    let mut stylus: Option<&str> = None;
    let mut out = Vec::with_capacity(config.sensors.len());
    for s in &config.sensors {
        let cal = s
            .load_calibration(&args.gains)
            .map_err(|e| anyhow::anyhow!("--tracker-config {e}"))?;
        let model = cal.coils.unwrap_or_else(|| CoilModel::ideal(cal.gains));
        let fixed = args.sensor_pose.iter().find(|(n, _)| n == &s.name);
        let motion = match (fixed, args.motion) {
            (Some((_, pose)), _) => SensorMotion::Fixed(*pose),
            (None, Some(Motion::Tools)) if s.role == SensorRole::Reference => {
                SensorMotion::Reference(PivotMotion::demo())
            }
            (None, Some(Motion::Tools)) => {
                if let Some(other) = stylus {
                    return Err(UsageError(format!(
                        "--motion tools moves one stylus ({other}): give --sensor-pose {}=… too",
                        s.name
                    ))
                    .into());
                }
                stylus = Some(&s.name);
                let mut m = PivotMotion::demo();
                if let Some(tip) = s.tip_from_sensor_m {
                    m.tip_from_sensor_m = Vector3::from(tip);
                }
                SensorMotion::Stylus(m)
            }
            (None, None) => {
                return Err(UsageError(format!(
                    "sensor {} of {name} has no pose: give --sensor-pose {}=R,ALPHA,BETA,PSI,THETA,PHI or --motion tools",
                    s.name, s.name
                ))
                .into());
            }
        };
        out.push(SimSensor {
            name: s.name.clone(),
            model,
            channels: s.channels,
            motion,
        });
    }
    Ok(out)
}

/// Writes the capture of every sensor of `--tracker-config`, `count` frames.
pub(super) fn write_sensors_capture(
    args: &Args,
    config_path: &Path,
    count: usize,
    path: &Path,
) -> anyhow::Result<()> {
    crate::cli_args::check_input_file(config_path)
        .map_err(|e| anyhow::anyhow!("--tracker-config {e}"))?;
    let config =
        TrackerConfig::load(config_path).map_err(|e| anyhow::anyhow!("--tracker-config {e}"))?;
    let sensors = sim_sensors(args, &config, &config_path.display().to_string())?;
    let channels = args.channels.max(config.channels_needed());
    if channels > args.channels && args.channels != 3 {
        return Err(UsageError(format!(
            "--channels {}: {} uses channel {} (add --channels {channels})",
            args.channels,
            config_path.display(),
            channels - 1
        ))
        .into());
    }
    let mut capture = super::CaptureOut::open(args, channels, path)?;
    let peak = render_sensors_capture::<anyhow::Error>(
        &mut capture.synth,
        channels,
        args.seed,
        count,
        capture.fs,
        &SensorScene {
            sensors: &sensors,
            spheres: &args.sphere,
        },
        &mut |piece| capture.sink.write(piece, args.framing.full_scale),
    )?;
    capture.finish(args, count, peak, path)
}
