//! The fitted parameters of `calibrate stage` with their standard errors: both frames,
//! the gains, every coil's centre and axis, and the condition of the fit.

use std::io::Write;

use emtrack_core::calibration::{StageFitResult, gauge_fixed};
use emtrack_core::nalgebra::Vector3;

/// Prints the parameters of `fit`.
pub(super) fn print_parameters(out: &mut dyn Write, fit: &StageFitResult) -> std::io::Result<()> {
    let deg = 180.0 / std::f64::consts::PI;
    let se = &fit.std_err;
    for (name, f, base) in [
        (
            "stage_from_transmitter",
            &fit.frames.stage_from_transmitter,
            emtrack_core::calibration::COIL_FIT_UNKNOWNS,
        ),
        (
            "mover_from_sensor",
            &fit.frames.mover_from_sensor,
            emtrack_core::calibration::COIL_FIT_UNKNOWNS + 6,
        ),
    ] {
        let t = f.translation.vector * 1e3;
        let (ax, an) = f
            .rotation
            .axis_angle()
            .map_or((Vector3::x(), 0.0), |(a, an)| (a.into_inner(), an));
        writeln!(
            out,
            "{name}: position (mm) {:.3} ± {:.3}, {:.3} ± {:.3}, {:.3} ± {:.3}; rotation {:.3}° about [{:.4}, {:.4}, {:.4}] ± ({:.4}°, {:.4}°, {:.4}°)",
            t.x,
            se[base + 3] * 1e3,
            t.y,
            se[base + 4] * 1e3,
            t.z,
            se[base + 5] * 1e3,
            an * deg,
            ax.x,
            ax.y,
            ax.z,
            se[base] * deg,
            se[base + 1] * deg,
            se[base + 2] * deg
        )?;
    }
    let g = fit.model.gains().matrix();
    writeln!(
        out,
        "gains G[r][t] (rows receiver x, y, z; columns transmitter x, y, z):"
    )?;
    for r in 0..3 {
        writeln!(
            out,
            "   {:>11.6} ± {:<8.2e} {:>11.6} ± {:<8.2e} {:>11.6} ± {:<8.2e}",
            g[(r, 0)],
            se[3 * r],
            g[(r, 1)],
            se[3 * r + 1],
            g[(r, 2)],
            se[3 * r + 2]
        )?;
    }
    for (k, c) in fit
        .model
        .transmitter()
        .iter()
        .chain(fit.model.receiver())
        .enumerate()
    {
        let side = if k < 3 { "transmitter" } else { "receiver" };
        let b = 9 + 5 * k;
        let fixed = if gauge_fixed(b) {
            " (defines the frame)"
        } else {
            ""
        };
        let m = c.centre_m() * 1e3;
        writeln!(
            out,
            "{side} {}: centre (mm) {:.3} ± {:.3}, {:.3} ± {:.3}, {:.3} ± {:.3}; axis [{:.5}, {:.5}, {:.5}] ± ({:.3}°, {:.3}°){fixed}",
            ["x", "y", "z"][k % 3],
            m.x,
            se[b] * 1e3,
            m.y,
            se[b + 1] * 1e3,
            m.z,
            se[b + 2] * 1e3,
            c.axis().x,
            c.axis().y,
            c.axis().z,
            se[b + 3] * deg,
            se[b + 4] * deg
        )?;
    }
    writeln!(
        out,
        "condition: reciprocal condition {:.2e} of the scaled normal equations; worst-determined {} (variance inflation {:.2e})",
        fit.rcond, fit.worst.0, fit.worst.1
    )?;
    Ok(())
}
