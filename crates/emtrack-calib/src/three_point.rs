//! Gains and the transmitter offset from three known points (the paper, eq. 18–20),
//! polished by least squares on the 27 numbers, and the calibration file it writes.
//!
//! # Reference
//! The paper (docs/design.md), eq. 18–20.

use emtrack_core::calibration::{ThreePointError, ThreePointResult, ThreePointSetup, three_point};
use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{GainError, GainMatrix};
use emtrack_io::CalibrationFile;

use crate::record::{Provenance, float, int, mat3, text, vec3};

/// Below this |Δx| (or three of its standard errors) the offset's x coordinate counts as
/// zero, as Δz does in the core's check.
pub const ZERO_DX_M: f64 = 1e-3;

/// Why three points give no calibration.
#[derive(Debug, thiserror::Error)]
pub enum ThreePointCalError {
    /// The fit itself.
    #[error("three-point: {0}")]
    Fit(ThreePointError),
    /// The offset's x coordinate is zero: eq. 20 divides by it.
    #[error(
        "three-point: transmitter offset Δx is zero or too small (Δx ≈ {dx_m:.2e} m): the paper's eq. 20 divides by Δx and is undefined"
    )]
    ZeroDx {
        /// The fitted Δx, metres.
        dx_m: f64,
    },
    /// The fitted gains are not a usable gain matrix.
    #[error("fitted {0}")]
    Gains(GainError),
}

/// A three-point calibration.
#[derive(Debug, Clone)]
pub struct ThreePointCalibration {
    /// The set-up (a, b, the sign of Δz).
    pub setup: ThreePointSetup,
    /// The fit.
    pub result: ThreePointResult,
    /// The gains.
    pub gains: GainMatrix,
}

/// Calibrates from the matrices at P0, P1, P2. Refuses `Δx ≈ 0` (below [`ZERO_DX_M`] or
/// three standard errors) unless `allow_zero_dx`: P1 and P2 then determine the gains.
pub fn calibrate_three_point(
    s: &[Matrix3<f64>; 3],
    setup: &ThreePointSetup,
    allow_zero_dx: bool,
) -> Result<ThreePointCalibration, ThreePointCalError> {
    let result = three_point(s, setup).map_err(ThreePointCalError::Fit)?;
    let fit = &result.fit;
    let dx = fit.offset_m.x;
    if !allow_zero_dx && (dx.abs() < ZERO_DX_M || dx.abs() < 3.0 * fit.offset_std_err_m.x) {
        return Err(ThreePointCalError::ZeroDx { dx_m: dx });
    }
    let gains = GainMatrix::new(fit.gains).map_err(ThreePointCalError::Gains)?;
    Ok(ThreePointCalibration {
        setup: *setup,
        result,
        gains,
    })
}

impl ThreePointCalibration {
    /// The largest relative standard error of a gain (`σ(G)/|G|`).
    pub fn worst_relative_std_err(&self) -> f64 {
        let fit = &self.result.fit;
        fit.gain_std_err.component_div(&fit.gains.abs()).max()
    }

    /// The calibration file (docs/reference.md §4.3): the gains, the offset, the
    /// standard errors and the closed-form values before polishing.
    pub fn to_calibration_file(&self, provenance: &Provenance) -> CalibrationFile {
        let fit = &self.result.fit;
        let mut cal = CalibrationFile::new(self.gains);
        cal.transmitter_offset_m = Some([fit.offset_m.x, fit.offset_m.y, fit.offset_m.z]);
        provenance.insert_into(&mut cal, "three-point");
        let x = &mut cal.extra;
        x.insert(
            "fitted".into(),
            toml::Value::Array(vec![text("gains"), text("transmitter_offset_m")]),
        );
        x.insert("model".into(), text("full"));
        x.insert("points".into(), int(3));
        x.insert("a_m".into(), float(self.setup.a_m));
        x.insert("b_m".into(), float(self.setup.b_m));
        x.insert("residual_rms".into(), float(fit.residual_rms));
        x.insert(
            "residual_unit".into(),
            text("relative to each matrix's largest element"),
        );
        x.insert("gain_std_err".into(), mat3(&fit.gain_std_err));
        x.insert("offset_std_err_m".into(), vec3(&fit.offset_std_err_m));
        x.insert("noise_sensitivity".into(), float(fit.noise_sensitivity));
        x.insert(
            "closed_form_gains".into(),
            mat3(&self.result.closed_form_gains),
        );
        x.insert(
            "closed_form_offset_m".into(),
            vec3(&self.result.closed_form_offset_m),
        );
        cal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::calibration::three_point_signals;
    use emtrack_core::nalgebra::Vector3;

    #[test]
    fn recovers_the_gains_and_refuses_a_zero_dx() {
        let g = *GainMatrix::paper_simulation().matrix();
        let setup = ThreePointSetup::new(0.2, 0.3);
        let s = three_point_signals(&g, &setup, &Vector3::new(0.05, 0.03, 0.04));
        let cal = calibrate_three_point(&s, &setup, false).unwrap();
        assert!((cal.gains.matrix() - g).amax() < 1e-9 * g.amax());
        let file = cal.to_calibration_file(&Provenance::now("test"));
        assert_eq!(file.extra["method"].as_str(), Some("three-point"));
        let s = three_point_signals(&g, &setup, &Vector3::new(0.0, 0.03, 0.04));
        assert!(matches!(
            calibrate_three_point(&s, &setup, false),
            Err(ThreePointCalError::ZeroDx { .. })
        ));
    }
}
