//! Gains from the hardware parameters of the coils (the paper, eq. 1–2).

use core::f64::consts::PI;

use nalgebra::Vector3;

use crate::{GainError, GainMatrix};

/// Vacuum permeability `μ0 = 4π·10⁻⁷ H/m` (the SI value before 2019, within 1e-9 of
/// the current CODATA one).
pub const MU_0_H_PER_M: f64 = 4.0e-7 * PI;

/// One transmitter coil: the parameters of eq. 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransmitterCoil {
    /// Turns `N_i`.
    pub turns: f64,
    /// Coil area `S_i` in m².
    pub area_m2: f64,
    /// Excitation current amplitude `I_i` in A.
    pub current_a: f64,
}

/// One receiver coil and its channel: the parameters of eq. 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReceiverCoil {
    /// Turns `n_j`.
    pub turns: f64,
    /// Coil area `s_j` in m².
    pub area_m2: f64,
    /// Amplifier (system) gain `g_j`, dimensionless.
    pub amplifier_gain: f64,
}

/// The hardware of a tracker: three transmitter coils, three receiver coils, the
/// carrier frequency and the permeability of the medium.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hardware {
    /// Permeability `μ` in H/m (`MU_0_H_PER_M` in air).
    pub permeability_h_per_m: f64,
    /// Carrier frequency in Hz; eq. 2 uses `ω = 2π·carrier_hz`.
    pub carrier_hz: f64,
    /// Transmitter coils x, y, z.
    pub transmitter: [TransmitterCoil; 3],
    /// Receiver coils x, y, z.
    pub receiver: [ReceiverCoil; 3],
}

fn positive(value: f64, name: &'static str, axis: usize) -> Result<f64, GainError> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(GainError::Hardware { name, axis })
    }
}

impl Hardware {
    /// `C_i = μ N_i I_i S_i / 4π` for i = x, y, z.
    ///
    /// # Reference
    /// The paper, eq. 1.
    pub fn transmitter_factors(&self) -> Result<Vector3<f64>, GainError> {
        let mu = positive(self.permeability_h_per_m, "permeability_h_per_m", 0)?;
        let mut c = Vector3::zeros();
        for (i, coil) in self.transmitter.iter().enumerate() {
            c[i] = mu
                * positive(coil.turns, "turns", i)?
                * positive(coil.current_a, "current_a", i)?
                * positive(coil.area_m2, "area_m2", i)?
                / (4.0 * PI);
        }
        Ok(c)
    }

    /// `K_j = ω n_j g_j s_j` for j = x, y, z, with `ω = 2π·carrier_hz`.
    ///
    /// # Reference
    /// The paper, eq. 2.
    pub fn receiver_factors(&self) -> Result<Vector3<f64>, GainError> {
        let omega = 2.0 * PI * positive(self.carrier_hz, "carrier_hz", 0)?;
        let mut k = Vector3::zeros();
        for (j, coil) in self.receiver.iter().enumerate() {
            k[j] = omega
                * positive(coil.turns, "turns", j)?
                * positive(coil.amplifier_gain, "amplifier_gain", j)?
                * positive(coil.area_m2, "area_m2", j)?;
        }
        Ok(k)
    }

    /// `G = K Cᵀ` (`G[r][t] = K_r C_t`).
    ///
    /// # Reference
    /// The paper, eq. 1, 2 and 6.
    pub fn gains(&self) -> Result<GainMatrix, GainError> {
        GainMatrix::from_factors(&self.transmitter_factors()?, &self.receiver_factors()?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn example() -> Hardware {
        Hardware {
            permeability_h_per_m: MU_0_H_PER_M,
            carrier_hz: 10_000.0,
            transmitter: [
                TransmitterCoil {
                    turns: 100.0,
                    area_m2: 1e-3,
                    current_a: 1.0,
                },
                TransmitterCoil {
                    turns: 110.0,
                    area_m2: 1e-3,
                    current_a: 1.0,
                },
                TransmitterCoil {
                    turns: 100.0,
                    area_m2: 1.2e-3,
                    current_a: 0.5,
                },
            ],
            receiver: [
                ReceiverCoil {
                    turns: 500.0,
                    area_m2: 1e-4,
                    amplifier_gain: 1000.0,
                },
                ReceiverCoil {
                    turns: 500.0,
                    area_m2: 1e-4,
                    amplifier_gain: 1100.0,
                },
                ReceiverCoil {
                    turns: 450.0,
                    area_m2: 1e-4,
                    amplifier_gain: 1000.0,
                },
            ],
        }
    }

    #[test]
    fn eq1_eq2_by_hand() {
        let hw = example();
        let c = hw.transmitter_factors().unwrap();
        // μ0/4π = 1e-7 exactly: C_x = 1e-7 · 100 · 1 · 1e-3 = 1e-8.
        assert!((c[0] - 1e-8).abs() < 1e-20);
        assert!((c[1] - 1.1e-8).abs() < 1e-20);
        assert!((c[2] - 6e-9).abs() < 1e-20);
        let k = hw.receiver_factors().unwrap();
        let omega = 2.0 * PI * 1e4;
        assert!((k[1] - omega * 500.0 * 1100.0 * 1e-4).abs() < 1e-9);
        let g = hw.gains().unwrap();
        assert!((g.matrix()[(1, 2)] - k[1] * c[2]).abs() < 1e-18);
    }

    #[test]
    fn refuses_nonpositive_parameters() {
        let mut hw = example();
        hw.receiver[2].turns = 0.0;
        assert_eq!(
            hw.gains(),
            Err(GainError::Hardware {
                name: "turns",
                axis: 2
            })
        );
        let mut hw = example();
        hw.carrier_hz = f64::NAN;
        assert!(hw.gains().is_err());
    }
}
