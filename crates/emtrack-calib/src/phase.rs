//! Phase offsets of the receiver channels and transmitter slots from the complex
//! signal matrices of a capture at any fixed pose (or any poses), recorded in a
//! calibration file beside its gains (`receiver_phase_deg`, `transmitter_phase_deg`).

use emtrack_dsp::PhaseFit;
use emtrack_io::{CalibrationFile, rfc3339_utc};

use crate::record::{Provenance, float, int, text};

/// A complex signal matrix of one frame, `Z[r][t]`.
pub type ComplexMatrix = [[emtrack_core::nalgebra::Complex<f64>; 3]; 3];

/// Why the phases could not be fitted.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PhaseError {
    /// Fewer than three usable frames.
    #[error(
        "{usable} usable frames of {total} (no error, no clipping, locked): the phase fit needs at least 3"
    )]
    TooFewFrames {
        /// The usable frames.
        usable: usize,
        /// All frames.
        total: u64,
    },
    /// The fit did not converge.
    #[error("the phase fit did not converge")]
    NoConvergence,
}

/// The phase offsets from the usable frames `z` (of `total` frames).
pub fn fit_phases(z: &[ComplexMatrix], total: u64) -> Result<PhaseFit, PhaseError> {
    if z.len() < 3 {
        return Err(PhaseError::TooFewFrames {
            usable: z.len(),
            total,
        });
    }
    emtrack_dsp::estimate_phases(z).ok_or(PhaseError::NoConvergence)
}

/// Records the phases in `cal` (whose gains are kept): the offsets in degrees, the
/// frames used, the quadrature left, the reference channel (or "none"), the capture
/// and the time.
pub fn insert_phases(
    cal: &mut CalibrationFile,
    fit: &PhaseFit,
    reference_channel: Option<usize>,
    provenance: &Provenance,
) {
    let deg = |v: [f64; 3]| toml::Value::Array(v.iter().map(|x| float(x.to_degrees())).collect());
    let c = fit.correction;
    let x = &mut cal.extra;
    x.insert("receiver_phase_deg".into(), deg(c.receiver_rad));
    x.insert("transmitter_phase_deg".into(), deg(c.transmitter_rad));
    x.insert("phase_frames".into(), int(fit.frames));
    x.insert("phase_quadrature_rms".into(), float(fit.quadrature_rms));
    x.insert(
        "phase_reference_channel".into(),
        match reference_channel {
            Some(r) => int(r),
            None => text("none"),
        },
    );
    x.insert("phase_source".into(), text(&provenance.source));
    x.insert(
        "phase_created".into(),
        text(&rfc3339_utc(provenance.created)),
    );
}
