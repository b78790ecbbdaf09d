//! `emtrack paper`: the paper's Table 2 reproduced with the dipole model.

use emtrack_core::{
    ClosedForm, Coil, CoilModel, CoilShape, EulerAngles, GainMatrix, Hemisphere, Pose,
    SphericalPosition, nalgebra::Vector3, signal_matrix,
};
use serde::Serialize;
use std::io::Write;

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

/// One row of Table 2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Row {
    pub station: u8,
    pub model: &'static str,
    pub source: &'static str,
    pub r_m: f64,
    pub alpha_deg: f64,
    pub beta_deg: f64,
    pub psi_deg: f64,
    pub theta_deg: f64,
    pub phi_deg: f64,
    /// For a printed row outside the atan2 convention (θ > 90°): the same rotation as
    /// (ψ, θ, φ) in emtrack's ranges.
    /// Shown in the text table only: the JSON rows keep exactly the keys of the issue.
    #[serde(skip)]
    pub equivalent_psi_theta_phi_deg: Option<[f64; 3]>,
}

/// The paper's Table 2, as printed: (station, model, R, α, β, ψ, θ, φ).
pub const PRINTED: [(u8, &str, [f64; 6]); 6] = [
    (1, "theoretical", [0.30, 30.00, 45.00, 10.00, 30.00, 45.00]),
    (1, "isotropic", [0.29, 37.61, 38.39, 13.42, 10.86, 49.79]),
    (1, "anisotropic", [0.30, 30.00, 46.28, 10.27, 29.19, 45.82]),
    (
        2,
        "theoretical",
        [0.40, 60.00, 130.00, -10.00, 120.00, 60.00],
    ),
    (2, "isotropic", [0.39, 65.95, 134.06, 2.01, 119.60, 89.57]),
    (
        2,
        "anisotropic",
        [0.39, 59.34, 130.56, -11.41, 118.74, 62.05],
    ),
];

fn truth(station: u8) -> Pose {
    let v = PRINTED
        .iter()
        .find(|(s, m, _)| *s == station && *m == "theoretical")
        .expect("two stations")
        .2;
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(v[0], v[1], v[2]),
        EulerAngles::from_degrees(v[3], v[4], v[5]),
    )
}

fn row(station: u8, model: &'static str, pose: &Pose) -> Row {
    let (r, a, b) = pose.spherical().to_degrees();
    let (psi, theta, phi) = pose.euler().to_degrees();
    Row {
        station,
        model,
        source: "emtrack",
        r_m: r,
        alpha_deg: a,
        beta_deg: b,
        psi_deg: psi,
        theta_deg: theta,
        phi_deg: phi,
        equivalent_psi_theta_phi_deg: None,
    }
}

/// The emtrack rows: the dipole-model matrix of each station with Table 1's gains,
/// solved by the paper's algorithm as printed (λ = 2w/3, eq. 11; then the projection
/// onto the nearest rotation) with the anisotropic and with the isotropic gains.
pub fn emtrack_rows(solver: ClosedForm) -> Vec<Row> {
    let gains = GainMatrix::paper_simulation();
    let isotropic = GainMatrix::paper_simulation_isotropic();
    let mut rows = Vec::new();
    for station in [1u8, 2] {
        let t = truth(station);
        let s = signal_matrix(&gains, &t);
        rows.push(row(station, "theoretical", &t));
        for (model, g) in [("isotropic", &isotropic), ("anisotropic", &gains)] {
            let pose = solver
                .solve(&s, g, &Hemisphere::PLUS_X)
                .expect("the paper's stations are regular poses");
            rows.push(row(station, model, &pose));
        }
    }
    rows
}

/// Table 1's gains with three circular transmitter loops of radius `radius_m` on the
/// coordinate axes at the origin, and a point receiver (point dipoles for radius 0).
pub fn finite_transmitter(radius_m: f64) -> Option<CoilModel> {
    if radius_m == 0.0 {
        return Some(CoilModel::ideal(GainMatrix::paper_simulation()));
    }
    let shape = CoilShape::Circle { radius_m };
    let mut tx = [Coil::ideal(0); 3];
    for (i, c) in tx.iter_mut().enumerate() {
        *c = Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), shape).ok()?;
    }
    Some(CoilModel::new(
        GainMatrix::paper_simulation(),
        tx,
        [0, 1, 2].map(Coil::ideal),
    ))
}

/// The emtrack rows from the finite-transmitter field: the signals of each station
/// under [`finite_transmitter`], solved by the paper's dipole-model algorithm with the
/// anisotropic and the isotropic gains (models "anisotropic-finite", "isotropic-finite").
pub fn finite_rows(solver: ClosedForm, radius_m: f64) -> Option<Vec<Row>> {
    let model = finite_transmitter(radius_m)?;
    let gains = GainMatrix::paper_simulation();
    let isotropic = GainMatrix::paper_simulation_isotropic();
    let mut rows = Vec::new();
    for station in [1u8, 2] {
        let s = model.signals(&truth(station))?;
        for (name, g) in [
            ("isotropic-finite", &isotropic),
            ("anisotropic-finite", &gains),
        ] {
            let pose = solver.solve(&s, g, &Hemisphere::PLUS_X).ok()?;
            rows.push(row(station, name, &pose));
        }
    }
    Some(rows)
}

/// A row's pose (any Euler angles, also θ outside ±90°).
fn row_pose(r: &Row) -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(r.r_m, r.alpha_deg, r.beta_deg),
        EulerAngles::from_degrees(r.psi_deg, r.theta_deg, r.phi_deg),
    )
}

/// Deviation of a row from the station's theoretical pose: the angle between the
/// pointing vectors and the attitude error, degrees (independent of R, which the paper
/// prints to two decimals only).
pub fn deviation_deg(r: &Row) -> (f64, f64) {
    let t = truth(r.station);
    let p = row_pose(r);
    let cos = p.position_m.normalize().dot(&t.position_m.normalize());
    (
        cos.clamp(-1.0, 1.0).acos().to_degrees(),
        p.attitude_error_rad(&t).to_degrees(),
    )
}

/// RMS over both stations of (direction, attitude) differences between the finite-coil
/// anisotropic rows and the paper's anisotropic rows, degrees, as rotation angles
/// between the poses.
pub fn mismatch_to_paper_deg(finite: &[Row]) -> (f64, f64) {
    let printed = printed_rows();
    let (mut d2, mut a2) = (0.0, 0.0);
    for station in [1u8, 2] {
        let f = finite
            .iter()
            .find(|r| r.station == station && r.model == "anisotropic-finite")
            .expect("two stations");
        let p = printed
            .iter()
            .find(|r| r.station == station && r.model == "anisotropic")
            .expect("two stations");
        let (fp, pp) = (row_pose(f), row_pose(p));
        let cos = fp.position_m.normalize().dot(&pp.position_m.normalize());
        d2 += cos.clamp(-1.0, 1.0).acos().to_degrees().powi(2);
        a2 += fp.attitude_error_rad(&pp).to_degrees().powi(2);
    }
    ((d2 / 2.0).sqrt(), (a2 / 2.0).sqrt())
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
    let (best_mm, best) = (1..=100)
        .filter_map(|mm| {
            let r = finite_rows(ClosedForm::paper(), mm as f64 * 1e-3)?;
            Some((mm, mismatch_to_paper_deg(&r)))
        })
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))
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

/// The paper's printed rows.
pub fn printed_rows() -> Vec<Row> {
    PRINTED
        .iter()
        .map(|&(station, model, v)| {
            let equivalent = (v[4].abs() > 90.0).then(|| {
                let p = EulerAngles::from_degrees(v[3], v[4], v[5]).sensor_from_transmitter();
                let (a, b, c) = EulerAngles::from_sensor_from_transmitter(&p).to_degrees();
                [a, b, c]
            });
            Row {
                station,
                model,
                source: "paper",
                r_m: v[0],
                alpha_deg: v[1],
                beta_deg: v[2],
                psi_deg: v[3],
                theta_deg: v[4],
                phi_deg: v[5],
                equivalent_psi_theta_phi_deg: equivalent,
            }
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn anisotropic_rows_are_the_theoretical_pose() {
        for solver in [ClosedForm::paper(), ClosedForm::default()] {
            let rows = emtrack_rows(solver);
            for station in [1, 2] {
                let t = rows
                    .iter()
                    .find(|r| r.station == station && r.model == "theoretical")
                    .unwrap();
                let a = rows
                    .iter()
                    .find(|r| r.station == station && r.model == "anisotropic")
                    .unwrap();
                for (x, y) in [
                    (t.r_m, a.r_m),
                    (t.alpha_deg, a.alpha_deg),
                    (t.beta_deg, a.beta_deg),
                    (t.psi_deg, a.psi_deg),
                    (t.theta_deg, a.theta_deg),
                    (t.phi_deg, a.phi_deg),
                ] {
                    assert!((x - y).abs() < 1e-9, "station {station}: {x} vs {y}");
                }
            }
        }
    }

    #[test]
    fn station2_theoretical_is_reported_in_atan2_ranges() {
        let rows = emtrack_rows(ClosedForm::paper());
        let t = rows
            .iter()
            .find(|r| r.station == 2 && r.model == "theoretical")
            .unwrap();
        assert!((t.psi_deg - 170.0).abs() < 1e-9);
        assert!((t.theta_deg - 60.0).abs() < 1e-9);
        assert!((t.phi_deg + 120.0).abs() < 1e-9);
        let p = printed_rows();
        let eq = p
            .iter()
            .find(|r| r.station == 2 && r.model == "theoretical")
            .unwrap();
        let [a, b, c] = eq.equivalent_psi_theta_phi_deg.unwrap();
        assert!((a - 170.0).abs() < 1e-9 && (b - 60.0).abs() < 1e-9 && (c + 120.0).abs() < 1e-9);
    }
}
