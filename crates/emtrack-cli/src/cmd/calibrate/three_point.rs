//! `calibrate three-point` and `calibrate hardware`: the arguments, the input, the
//! summary; the calibrations are `emtrack_calib::{three_point, hardware}`.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, bail};
use emtrack_calib::Provenance;
use emtrack_calib::hardware::calibrate_hardware;
use emtrack_calib::three_point::{ThreePointCalError as E, calibrate_three_point};
use emtrack_core::calibration::{OffsetZSign, ThreePointError, ThreePointSetup};
use emtrack_io::MatrixReader;

use super::{ZSign, distance_a, distance_b, open_input, print_gains, summary_out};

#[derive(clap::Args, Debug)]
pub struct ThreePointArgs {
    /// a in metres: P1 and P2 are at x = ±a.
    #[arg(long, allow_hyphen_values = true, value_parser = distance_a)]
    pub a: f64,
    /// b in metres: the points are at y = b.
    #[arg(long, allow_hyphen_values = true, value_parser = distance_b)]
    pub b: f64,
    /// Sign of Δz. The signals cannot tell it when a z coil may be reversed (auto picks
    /// the sign with fewer negative gains and refuses a tie).
    #[arg(long, value_enum, default_value = "auto", allow_hyphen_values = true)]
    pub offset_z_sign: ZSign,
    /// Calibrate even when the offset's x coordinate is zero. The paper's eq. 20 divides
    /// by Δx and is undefined there, so emtrack refuses by default; P1 and P2 (x = ±a)
    /// still determine every gain, and with this flag the least-squares fit uses them.
    #[arg(long)]
    pub allow_zero_dx: bool,
    /// Input: three signal matrices (docs/reference.md §4.1), or - for standard input.
    #[arg(default_value = "-")]
    pub input: PathBuf,
    /// Calibration file to write (TOML, docs/reference.md §4.3), or - for standard output (the
    /// summary then goes to stderr). A regular file is replaced atomically; a symbolic
    /// link's target is written; a device or a named pipe is written in place.
    #[arg(long, short, value_name = "FILE|-")]
    pub output: PathBuf,
}

#[derive(clap::Args, Debug)]
pub struct HardwareArgs {
    /// Hardware file (TOML): carrier_hz, optional permeability_h_per_m, three
    /// [[transmitter]] tables (turns, area_m2, current_a) and three [[receiver]] tables
    /// (turns, area_m2, amplifier_gain), axes x, y, z in order; - for standard input.
    pub input: PathBuf,
    /// Calibration file to write, or - for standard output (see `three-point --help`).
    #[arg(long, short, value_name = "FILE|-")]
    pub output: PathBuf,
}

pub(super) fn run_three_point(args: &ThreePointArgs) -> anyhow::Result<()> {
    let (reader, name) = open_input(&args.input)?;
    let mut s = Vec::new();
    for item in MatrixReader::new(reader, name.clone()) {
        let (line, m) = item?;
        if s.len() == 3 {
            bail!("{name}: line {line}: more than three signal matrices (P0, P1, P2 expected)");
        }
        s.push(m);
    }
    if s.len() != 3 {
        bail!(
            "{name}: expected three signal matrices (P0, P1, P2), found {}",
            s.len()
        );
    }
    let s = [s[0], s[1], s[2]];
    let setup = ThreePointSetup {
        a_m: args.a,
        b_m: args.b,
        z_sign: match args.offset_z_sign {
            ZSign::Auto => OffsetZSign::Auto,
            ZSign::Positive => OffsetZSign::Positive,
            ZSign::Negative => OffsetZSign::Negative,
        },
    };
    let cal = calibrate_three_point(&s, &setup, args.allow_zero_dx).map_err(|e| match e {
        E::Fit(ThreePointError::ZSignAmbiguous) => {
            anyhow::anyhow!("{name}: {e} (--offset-z-sign + or -)")
        }
        E::ZeroDx { .. } => anyhow::anyhow!(
            "{name}: {e}; offset the transmitter along x, or pass --allow-zero-dx to fit the gains from P1 and P2 (x = ±a) alone"
        ),
        e => anyhow::anyhow!("{name}: {e}"),
    })?;
    let fit = &cal.result.fit;
    crate::cli_args::warn_if_implausible_distance(
        "three-point: fitted transmitter offset |Δ|",
        fit.offset_m.norm(),
    );
    let file = cal.to_calibration_file(&Provenance::now(&name));
    crate::output::write_text(&args.output, &file.to_toml_string())?;
    let worst = cal.worst_relative_std_err();
    if worst > 0.05 {
        eprintln!(
            "emtrack: warning: {name}: some gains are determined only to ±{:.0} % (relative standard error): the three points are noisy or the offset is small; see gain_std_err",
            100.0 * worst
        );
    }

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "three-point calibration (the paper, eq. 18–20, polished on 27 numbers): {}",
        crate::output::display_name(&args.output)
    )?;
    print_gains(&mut out, &fit.gains, Some(&fit.gain_std_err))?;
    let (o, e) = (fit.offset_m, fit.offset_std_err_m);
    writeln!(
        out,
        "transmitter offset (m): {:.6} ± {:.1e}, {:.6} ± {:.1e}, {:.6} ± {:.1e}",
        o.x, e.x, o.y, e.y, o.z, e.z
    )?;
    writeln!(
        out,
        "residual RMS {:.3e} (relative); noise sensitivity {:.2} (relative gain error per relative noise)",
        fit.residual_rms, fit.noise_sensitivity
    )?;
    Ok(())
}

pub(super) fn run_hardware(args: &HardwareArgs) -> anyhow::Result<()> {
    let (reader, name) = open_input(&args.input)?;
    let text_in =
        emtrack_io::text_file::read_text(reader).with_context(|| format!("cannot read {name}"))?;
    let hw = emtrack_io::hardware_file::parse_hardware(&text_in)
        .map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let hw = calibrate_hardware(hw).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let (c, k, mean) = (
        hw.transmitter_c_t_m3,
        hw.receiver_k_v_per_t,
        hw.gains.mean(),
    );
    let cal = hw.to_calibration_file(&Provenance::now(&name));
    crate::output::write_text(&args.output, &cal.to_toml_string())?;

    let mut out = summary_out(&args.output);
    writeln!(
        out,
        "gains from hardware (eq. 1–2): {}",
        crate::output::display_name(&args.output)
    )?;
    writeln!(
        out,
        "C_t = μ N I S / 4π (T·m³): {:.6e} {:.6e} {:.6e}",
        c.x, c.y, c.z
    )?;
    writeln!(
        out,
        "K_r = ω n g s (V/T):       {:.6e} {:.6e} {:.6e}",
        k.x, k.y, k.z
    )?;
    print_gains(&mut out, cal.gains.matrix(), None)?;
    writeln!(out, "isotropic (mean of the nine): {mean:.8e} V·m³")?;
    Ok(())
}
