//! Hardware description files (TOML): the parameters of the paper's eq. 1–2, units in
//! the keys.
//!
//! ```toml
//! permeability_h_per_m = 1.2566370614359173e-6   # optional, default μ0
//! carrier_hz = 10000.0
//! [[transmitter]]            # x, then y, then z
//! turns = 100
//! area_m2 = 1e-3
//! current_a = 1.0
//! [[receiver]]               # x, then y, then z
//! turns = 500
//! area_m2 = 1e-4
//! amplifier_gain = 1000.0
//! ```

use emtrack_core::hardware::MU_0_H_PER_M;
use emtrack_core::{Hardware, ReceiverCoil, TransmitterCoil};

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    permeability_h_per_m: Option<f64>,
    carrier_hz: f64,
    transmitter: Vec<RawTx>,
    receiver: Vec<RawRx>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTx {
    turns: f64,
    area_m2: f64,
    current_a: f64,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRx {
    turns: f64,
    area_m2: f64,
    amplifier_gain: f64,
}

/// Parses a hardware file's text; errors are one line (TOML's line and column where it
/// knows them).
pub fn parse_hardware(text: &str) -> Result<Hardware, String> {
    let raw: Raw =
        toml::from_str(text).map_err(|e| e.to_string().trim_end().replace('\n', "\n    "))?;
    let count = |what: &str, n: usize| {
        if n == 3 {
            Ok(())
        } else {
            Err(format!(
                "expected three [[{what}]] tables (x, y, z), found {n}"
            ))
        }
    };
    count("transmitter", raw.transmitter.len())?;
    count("receiver", raw.receiver.len())?;
    Ok(Hardware {
        permeability_h_per_m: raw.permeability_h_per_m.unwrap_or(MU_0_H_PER_M),
        carrier_hz: raw.carrier_hz,
        transmitter: std::array::from_fn(|i| TransmitterCoil {
            turns: raw.transmitter[i].turns,
            area_m2: raw.transmitter[i].area_m2,
            current_a: raw.transmitter[i].current_a,
        }),
        receiver: std::array::from_fn(|i| ReceiverCoil {
            turns: raw.receiver[i].turns,
            area_m2: raw.receiver[i].area_m2,
            amplifier_gain: raw.receiver[i].amplifier_gain,
        }),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
carrier_hz = 10000.0
[[transmitter]]
turns = 100
area_m2 = 1e-3
current_a = 1.0
[[transmitter]]
turns = 110
area_m2 = 1e-3
current_a = 1.0
[[transmitter]]
turns = 100
area_m2 = 1.2e-3
current_a = 0.5
[[receiver]]
turns = 500
area_m2 = 1e-4
amplifier_gain = 1000
[[receiver]]
turns = 500
area_m2 = 1e-4
amplifier_gain = 1100
[[receiver]]
turns = 450
area_m2 = 1e-4
amplifier_gain = 1000
"#;

    #[test]
    fn parses_and_refuses() {
        let hw = parse_hardware(EXAMPLE).unwrap();
        assert_eq!(hw.permeability_h_per_m, MU_0_H_PER_M);
        assert_eq!(hw.transmitter[1].turns, 110.0);
        assert!(hw.gains().is_ok());
        let e = parse_hardware(&EXAMPLE.replace("carrier_hz", "carrier")).unwrap_err();
        assert!(e.contains("carrier"), "{e}");
        let two = EXAMPLE.rsplit_once("[[receiver]]").unwrap().0;
        assert!(parse_hardware(two).unwrap_err().contains("found 2"));
    }
}
