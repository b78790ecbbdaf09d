//! `emtrack paper`: the paper's Table 2 reproduced with the dipole model (the rows are
//! `emtrack_sim::paper`'s; this module prints them).

use std::io::Write;

use emtrack_core::{ClosedForm, EulerAngles, Pose, SphericalPosition};
use emtrack_sim::paper::{
    Row, best_fitting_radius_mm, deviation_deg, emtrack_rows, finite_rows, mismatch_to_paper_deg,
    printed_rows, truth,
};

/// Reproduce the paper's Table 2: for its two stations, the theoretical pose, and the
/// poses the closed form finds from the dipole-model signals of Table 1's gains with the
/// isotropic (362.36) and the anisotropic model, beside the paper's printed rows.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print a JSON array of rows instead of tables.
    #[arg(long)]
    pub json: bool,
    /// Also compute the table with finite transmitter coils: circular loops of this
    /// radius (metres) on the three axes, instead of point dipoles, and compare the
    /// deviations with the paper's anisotropic rows (plus a scan of radii).
    /// The radius must lie between 0 and 0.25 m (inside the stations).
    #[arg(long, value_name = "RADIUS_M", value_parser = loop_radius)]
    pub finite_coils: Option<f64>,
    /// Instead: the Table 4 comparison (isotropic vs anisotropic gains, azimuth error at
    /// six stations) on a real stage data set, a folder with calibration.jsonl and
    /// test.jsonl (e.g. ../shared/data/ilemt/cal_9_15_premo_cmu), with the characterized
    /// model beside it.
    #[arg(long, value_name = "DIR")]
    pub real_data: Option<std::path::PathBuf>,
    /// Nominal start of the stage fit for --real-data (default: the global search).
    #[arg(long, value_name = "START.toml", requires = "real_data")]
    pub real_start: Option<std::path::PathBuf>,
}

/// `--finite-coils RADIUS_M`: a loop radius in (0, 0.25) m, inside both stations.
fn loop_radius(text: &str) -> Result<f64, String> {
    let r = crate::cli_args::positive_f64(text)?;
    if r < 0.25 {
        Ok(r)
    } else {
        Err(format!(
            "{text:?}: the loop radius must be between 0 and 0.25 m (inside the stations; metres, not millimetres)"
        ))
    }
}

fn print_finite(out: &mut impl Write, radius_m: f64) -> anyhow::Result<()> {
    let rows = finite_rows(ClosedForm::paper(), radius_m)
        .ok_or_else(|| anyhow::anyhow!("--finite-coils {radius_m}: not a usable radius"))?;
    let printed = printed_rows();
    writeln!(
        out,
        "\nWith finite transmitter coils (circular loops of radius {:.1} mm, exact loop field;\n\
         point receiver; solved with the dipole-model closed form as printed):\n",
        radius_m * 1e3
    )?;
    for station in [1u8, 2] {
        writeln!(
            out,
            "Station {station}                      {:>6} {:>8} {:>8} {:>8} {:>8} {:>8}   dir. dev.  att. dev.",
            "R (m)", "α (°)", "β (°)", "ψ (°)", "θ (°)", "φ (°)"
        )?;
        for (label, r) in [
            (
                "isotropic, finite coils",
                rows.iter()
                    .find(|r| r.station == station && r.model == "isotropic-finite"),
            ),
            (
                "isotropic (paper)",
                printed
                    .iter()
                    .find(|r| r.station == station && r.model == "isotropic"),
            ),
            (
                "anisotropic, finite coils",
                rows.iter()
                    .find(|r| r.station == station && r.model == "anisotropic-finite"),
            ),
            (
                "anisotropic (paper)",
                printed
                    .iter()
                    .find(|r| r.station == station && r.model == "anisotropic"),
            ),
        ] {
            let r = r.expect("both stations");
            let (d, a) = deviation_deg(r);
            writeln!(
                out,
                "  {label:<26} {:>6.3} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}   {d:>7.3}°  {a:>7.3}°",
                r.r_m, r.alpha_deg, r.beta_deg, r.psi_deg, r.theta_deg, r.phi_deg
            )?;
        }
        writeln!(out)?;
    }
    writeln!(
        out,
        "Deviation from the theoretical pose (pointing direction, attitude) of the anisotropic"
    )?;
    writeln!(
        out,
        "rows versus the loop radius (the paper's: station 1 and 2 above):"
    )?;
    writeln!(
        out,
        "  radius mm   st.1 dir °  st.1 att °   st.2 dir °  st.2 att °   RMS mismatch to paper dir °, att °"
    )?;
    for radius in [
        0.0, 0.01, 0.02, 0.025, 0.03, 0.035, 0.04, 0.05, 0.075, 0.1, radius_m,
    ] {
        let Some(r) = finite_rows(ClosedForm::paper(), radius) else {
            continue;
        };
        let dev = |st: u8| {
            deviation_deg(
                r.iter()
                    .find(|x| x.station == st && x.model == "anisotropic-finite")
                    .expect("two stations"),
            )
        };
        let ((d1, a1), (d2, a2)) = (dev(1), dev(2));
        let (md, ma) = mismatch_to_paper_deg(&r);
        writeln!(
            out,
            "  {:>9.1}   {d1:>10.3}  {a1:>10.3}   {d2:>10.3}  {a2:>10.3}   {md:>10.3}  {ma:>7.3}",
            radius * 1e3
        )?;
    }
    let (best_mm, best) = best_fitting_radius_mm(ClosedForm::paper())
        .ok_or_else(|| anyhow::anyhow!("no usable radius"))?;
    let point = mismatch_to_paper_deg(
        &finite_rows(ClosedForm::paper(), 0.0).ok_or_else(|| anyhow::anyhow!("point dipoles"))?,
    );
    writeln!(
        out,
        "\nBest-fitting loop radius for the pointing direction (1 mm steps): {best_mm} mm, RMS direction\n\
         mismatch to the paper's anisotropic rows {:.3}° (point dipoles: {:.3}°); attitude mismatch\n\
         {:.3}° (point dipoles: {:.3}°).",
        best.0, point.0, best.1, point.1
    )?;
    Ok(())
}

fn print_row(out: &mut impl Write, label: &str, r: &Row) -> std::io::Result<()> {
    writeln!(
        out,
        "  {label:<26} {:>6.3} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}",
        r.r_m, r.alpha_deg, r.beta_deg, r.psi_deg, r.theta_deg, r.phi_deg
    )?;
    Ok(())
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if let Some(dir) = &args.real_data {
        return super::paper_real::run_real(dir, args.real_start.as_deref(), &mut out);
    }
    let ours = emtrack_rows(ClosedForm::paper());
    let printed = printed_rows();
    if args.json {
        let finite = match args.finite_coils {
            Some(radius) => finite_rows(ClosedForm::paper(), radius)
                .ok_or_else(|| anyhow::anyhow!("--finite-coils {radius}: not a usable radius"))?,
            None => Vec::new(),
        };
        let mut all: Vec<&Row> = Vec::new();
        for station in [1u8, 2] {
            for model in ["theoretical", "isotropic", "anisotropic"] {
                for rows in [&ours, &printed] {
                    all.extend(
                        rows.iter()
                            .filter(|r| r.station == station && r.model == model),
                    );
                }
            }
            all.extend(finite.iter().filter(|r| r.station == station));
        }
        writeln!(out, "{}", serde_json::to_string_pretty(&all)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "The paper's Table 2, reproduced with the dipole model and Table 1's gains"
    )?;
    writeln!(
        out,
        "(closed form as printed: λ = 2w/3, eq. 11; attitude projected onto the nearest rotation)\n"
    )?;
    for station in [1u8, 2] {
        writeln!(
            out,
            "Station {station}                      {:>6} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "R (m)", "α (°)", "β (°)", "ψ (°)", "θ (°)", "φ (°)"
        )?;
        for model in ["theoretical", "isotropic", "anisotropic"] {
            let o = ours
                .iter()
                .find(|r| r.station == station && r.model == model)
                .unwrap();
            let p = printed
                .iter()
                .find(|r| r.station == station && r.model == model)
                .unwrap();
            print_row(&mut out, &format!("{model} (emtrack)"), o)?;
            print_row(&mut out, &format!("{model} (paper)"), p)?;
            if let Some([a, b, c]) = p.equivalent_psi_theta_phi_deg {
                writeln!(
                    out,
                    "  {:<26} {:>6} {:>8} {:>8} {:>8.2} {:>8.2} {:>8.2}",
                    "  ≡ in emtrack's ranges", "", "", "", a, b, c
                )?;
            }
        }
        let t = truth(station);
        let iso = ours
            .iter()
            .find(|r| r.station == station && r.model == "isotropic")
            .unwrap();
        let iso_pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(iso.r_m, iso.alpha_deg, iso.beta_deg),
            EulerAngles::from_degrees(iso.psi_deg, iso.theta_deg, iso.phi_deg),
        );
        writeln!(
            out,
            "  isotropic error (emtrack): {:.1} mm in position, {:.2}° in attitude; anisotropic: exact\n",
            (iso_pose.position_m - t.position_m).norm() * 1e3,
            iso_pose.attitude_error_rad(&t).to_degrees()
        )?;
    }
    writeln!(
        out,
        "Station 2's θ = 120° lies outside the atan2 convention (θ ∈ [−90°, 90°]); the same\n\
         rotation is (ψ, θ, φ) = (170°, 60°, −120°), which is what emtrack reports.\n\n\
         Why the rows differ: the paper's isotropic and anisotropic rows come from a field\n\
         computed by parallel FDTD (finite coils), not from the dipole model. With dipole\n\
         signals the anisotropic model is exact, and the isotropic rows show the cost of\n\
         replacing Table 1's unequal gains by their mean alone. That cost is most of the\n\
         paper's isotropic error (α and β agree within about 1°); the rest, and the paper's\n\
         anisotropic deviations (up to 1.3° in β and θ), are the FDTD field's departure from\n\
         the dipole model."
    )?;
    let polished = emtrack_rows(ClosedForm::default());
    writeln!(
        out,
        "\nWith emtrack's default solver (λ polished to the exact largest eigenvalue of Y), the"
    )?;
    writeln!(out, "isotropic rows are:")?;
    for r in polished.iter().filter(|r| r.model == "isotropic") {
        print_row(&mut out, &format!("station {} isotropic", r.station), r)?;
    }
    if let Some(radius) = args.finite_coils {
        print_finite(&mut out, radius)?;
    }
    Ok(())
}
