//! Coil characterization from known poses (`calibrate points --fit-coils`): the nine
//! gains and every coil's centre and axis, written as a coil file with the standard
//! errors in its `[fit]` table.

use emtrack_core::calibration::{CoilFitResult, Weighting};
use emtrack_core::nalgebra::Vector3;

use crate::points::{residual_unit, weights_name};
use crate::record::{Provenance, float, int, mat3, text, vec3};

/// Why the fitted coils cannot be written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CoilFileError {
    /// TOML serialization failed.
    #[error("serializing the coil file: {0}")]
    Serialize(String),
    /// What would be written does not load back (a bug).
    #[error("internal: the fitted coil file does not load: {0}")]
    DoesNotLoad(String),
}

/// The coil file of a characterization fit: the coils, the provenance, the residual
/// and the `[fit]` table (start, weights, iterations, σ, standard errors). `start`
/// describes the starting coils; `output_name` names the file in a load error. The
/// text is checked to load as a coil file.
pub fn coil_file_text(
    fit: &CoilFitResult,
    weighting: Weighting,
    start: &str,
    provenance: &Provenance,
    output_name: &str,
) -> Result<String, CoilFileError> {
    let residual_unit = residual_unit(weighting);
    let mut t = emtrack_io::coils_to_toml_table(&fit.model);
    provenance.insert(&mut t, "points-coils");
    t.insert("points".into(), int(fit.points));
    t.insert("unknowns".into(), int(fit.unknowns));
    t.insert("residual_rms".into(), float(fit.residual_rms));
    t.insert("residual_unit".into(), text(residual_unit));
    let vecs = |v: &[Vector3<f64>; 3]| toml::Value::Array(v.iter().map(vec3).collect());
    let pairs = |v: &[emtrack_core::nalgebra::Vector2<f64>; 3]| {
        toml::Value::Array(
            v.iter()
                .map(|a| toml::Value::Array(vec![float(a.x), float(a.y)]))
                .collect(),
        )
    };
    let mut f = toml::Table::new();
    f.insert(
        "fitted".into(),
        toml::Value::Array(vec![text("gains"), text("centre_m"), text("axis")]),
    );
    f.insert("start".into(), text(start));
    f.insert("weights".into(), text(weights_name(weighting)));
    f.insert("iterations".into(), int(fit.iterations));
    f.insert("sigma".into(), float(fit.sigma));
    f.insert("gain_std_err".into(), mat3(&fit.gain_std_err));
    f.insert(
        "transmitter_centre_std_err_m".into(),
        vecs(&fit.transmitter_centre_std_err_m),
    );
    f.insert(
        "receiver_centre_std_err_m".into(),
        vecs(&fit.receiver_centre_std_err_m),
    );
    f.insert(
        "transmitter_axis_std_err_rad".into(),
        pairs(&fit.transmitter_axis_std_err_rad),
    );
    f.insert(
        "receiver_axis_std_err_rad".into(),
        pairs(&fit.receiver_axis_std_err_rad),
    );
    f.insert(
        "axis_std_err_basis".into(),
        text("angles along e1, e2 of each fitted axis n: e1 = the coordinate axis of n's smallest component made perpendicular to n, e2 = n × e1"),
    );
    t.insert("fit".into(), toml::Value::Table(f));
    let out_text = format!(
        "# Coil characterization: emtrack calibrate points --fit-coils (docs/design.md).\n{}",
        toml::to_string(&t).map_err(|e| CoilFileError::Serialize(e.to_string()))?
    );
    // What is written must load.
    emtrack_io::coils_from_toml_str(&out_text, output_name)
        .map_err(|e| CoilFileError::DoesNotLoad(e.to_string()))?;
    Ok(out_text)
}
