//! Gains from the hardware parameters (eq. 1–2): turns, areas, currents, the carrier
//! frequency and the amplifier gains, `G = K·Cᵀ` with `C_t = μ N I S / 4π` and
//! `K_r = ω n g s`.
//!
//! # Reference
//! The paper (docs/design.md), eq. 1–2.

use emtrack_core::nalgebra::Vector3;
use emtrack_core::{GainError, GainMatrix, Hardware};
use emtrack_io::CalibrationFile;

use crate::record::{Provenance, float, text, vec3};

/// The gains of a hardware description.
#[derive(Debug, Clone)]
pub struct HardwareCalibration {
    /// The description.
    pub hardware: Hardware,
    /// `C_t = μ N I S / 4π`, T·m³.
    pub transmitter_c_t_m3: Vector3<f64>,
    /// `K_r = ω n g s`, V/T.
    pub receiver_k_v_per_t: Vector3<f64>,
    /// `G = K·Cᵀ`, V·m³.
    pub gains: GainMatrix,
}

/// The gains of `hardware`.
pub fn calibrate_hardware(hardware: Hardware) -> Result<HardwareCalibration, GainError> {
    Ok(HardwareCalibration {
        transmitter_c_t_m3: hardware.transmitter_factors()?,
        receiver_k_v_per_t: hardware.receiver_factors()?,
        gains: hardware.gains()?,
        hardware,
    })
}

impl HardwareCalibration {
    /// The calibration file: the rank-one gains with both factors.
    pub fn to_calibration_file(&self, provenance: &Provenance) -> CalibrationFile {
        let mut cal = CalibrationFile::new(self.gains);
        provenance.insert_into(&mut cal, "hardware");
        let x = &mut cal.extra;
        x.insert("fitted".into(), toml::Value::Array(vec![text("gains")]));
        x.insert("model".into(), text("rank-one"));
        x.insert(
            "gains_unit".into(),
            text("V·m³ (S in volts for R in metres)"),
        );
        x.insert("transmitter_c_t_m3".into(), vec3(&self.transmitter_c_t_m3));
        x.insert("receiver_k_v_per_t".into(), vec3(&self.receiver_k_v_per_t));
        x.insert("isotropic_mean_v_m3".into(), float(self.gains.mean()));
        x.insert("carrier_hz".into(), float(self.hardware.carrier_hz));
        x.insert(
            "permeability_h_per_m".into(),
            float(self.hardware.permeability_h_per_m),
        );
        cal
    }
}
