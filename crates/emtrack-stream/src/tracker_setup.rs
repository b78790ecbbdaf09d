//! A tracking stage from a tracker configuration (docs/reference.md §4.12): one
//! tracker per sensor with its own calibration, coil model, hemisphere, channel phases
//! and workspace, every sensor classified (OK, MISSING, OUT_OF_VOLUME, DISTORTED), and
//! the sensors as tools relative to the reference ([`ToolSet`]).

use emtrack_core::{HemisphereMode, LabFrame, Method, NoiseLevel};
use emtrack_dsp::PhaseCorrection;
use emtrack_io::{GainSource, TrackerConfig};

use crate::{FrameOut, SensorSpec, StreamError, ToolSet, TrackingStage};

/// What the command line gives every sensor, where its configuration gives nothing
/// (`gains`, `hemisphere`) or has no key (the solver's settings).
#[derive(Debug, Clone)]
pub struct SensorDefaults {
    /// `--gains`.
    pub gains: GainSource,
    /// `--hemisphere`.
    pub hemisphere: HemisphereMode,
    /// `--method`.
    pub method: Method,
    /// `--noise-sigma` of the distortion indicator.
    pub noise: NoiseLevel,
    /// `--distortion-threshold`.
    pub distortion_threshold: f64,
    /// The output frame of every sensor's pose (`--output-frame lab`: the
    /// configuration's `lab_from_tracker` or a registration's), `None`: the tracker
    /// frame. The tool keys follow: they are computed from the output poses.
    pub lab: Option<LabFrame>,
}

/// The stage of a configuration: every sensor named, on its channels, with its
/// calibration (and the phases of its calibration file), classified with its
/// workspace, and the tools of the configuration. Every file is loaded here, so that
/// a bad one is reported before anything runs.
pub fn stage_from_config(
    config: &TrackerConfig,
    defaults: &SensorDefaults,
) -> Result<TrackingStage, StreamError> {
    let mut specs = Vec::with_capacity(config.sensors.len());
    for s in &config.sensors {
        let cal = s
            .load_calibration(&defaults.gains)
            .map_err(|e| StreamError::Input(e.to_string()))?;
        let tracker = cal
            .tracker(s.hemisphere.unwrap_or(defaults.hemisphere))
            .with_method(defaults.method)
            .with_noise(defaults.noise)
            .with_distortion_threshold(defaults.distortion_threshold);
        let phase = match cal.phases_deg {
            Some([r, t]) => PhaseCorrection {
                receiver_rad: r.map(f64::to_radians),
                transmitter_rad: t.map(f64::to_radians),
            },
            None => PhaseCorrection::default(),
        };
        specs.push(
            SensorSpec::new(tracker)
                .named(s.name.clone())
                .on_channels(s.channels)
                .with_phase(phase)
                .with_frame_out(FrameOut {
                    lab: defaults.lab,
                    ..FrameOut::default()
                })
                .with_status_rules(cal.status_rules()),
        );
    }
    TrackingStage::new(specs)?.with_tools(ToolSet::from_config(config))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn defaults() -> SensorDefaults {
        SensorDefaults {
            gains: GainSource::parse("paper"),
            hemisphere: HemisphereMode::default(),
            method: Method::Refined,
            noise: NoiseLevel::Relative(0.001),
            distortion_threshold: emtrack_core::DEFAULT_DISTORTION_THRESHOLD,
            lab: None,
        }
    }

    #[test]
    fn every_sensor_gets_its_channels_rules_and_tool() {
        let text = r#"
            reference = "Reference"
            [[sensor]]
            name = "Stylus"
            channels = [3, 4, 5]
            tip_from_sensor_m = [0, 0, 0.12]
            [sensor.workspace]
            min_m = [0.1, -0.2, -0.2]
            max_m = [0.5, 0.2, 0.2]
            [[sensor]]
            name = "Reference"
            channels = [0, 1, 2]
            hemisphere = "-x"
        "#;
        let config = TrackerConfig::from_toml_str(text, "cfg.toml", Path::new("")).unwrap();
        let stage = stage_from_config(&config, &defaults()).unwrap();
        assert_eq!(stage.len(), 2);
        assert_eq!(stage.spec(0).receiver_channels, [3, 4, 5]);
        assert!(stage.spec(0).rules.unwrap().workspace.is_some());
        assert!(stage.spec(1).rules.unwrap().workspace.is_none());
        assert_eq!(stage.name(1).map(|n| &**n), Some("Reference"));
        assert_eq!(stage.tools().unwrap().len(), 2);
    }

    #[test]
    fn a_sensor_calibration_that_cannot_be_read_names_the_sensor() {
        let text = "[[sensor]]\nname = \"Stylus\"\nchannels = [0, 1, 2]\ngains = \"nope.toml\"\n";
        let config = TrackerConfig::from_toml_str(text, "cfg.toml", Path::new("/x")).unwrap();
        let e = stage_from_config(&config, &defaults())
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("sensor Stylus: gains"), "{e}");
        assert!(e.contains("nope.toml"), "{e}");
    }
}
