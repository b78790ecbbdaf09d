//! The paper's Table 2 reproduced with the dipole model: the two stations, the poses
//! the closed form finds from Table 1's gains (isotropic and anisotropic), the paper's
//! printed rows, and the same with finite transmitter coils (circular loops).
//!
//! # Reference
//! The paper (docs/design.md), Table 1 (gains) and Table 2 (stations), eq. 7–17.

use emtrack_core::{
    ClosedForm, Coil, CoilModel, CoilShape, EulerAngles, GainMatrix, Hemisphere, Pose,
    SphericalPosition, nalgebra::Vector3, signal_matrix,
};
use serde::Serialize;

/// One row of Table 2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Row {
    /// Station 1 or 2.
    pub station: u8,
    /// "theoretical", "isotropic", "anisotropic", or with "-finite".
    pub model: &'static str,
    /// "emtrack" or "paper".
    pub source: &'static str,
    /// Distance R, metres.
    pub r_m: f64,
    /// Azimuth α, degrees.
    pub alpha_deg: f64,
    /// Elevation β, degrees.
    pub beta_deg: f64,
    /// ψ, degrees.
    pub psi_deg: f64,
    /// θ, degrees.
    pub theta_deg: f64,
    /// φ, degrees.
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

/// The theoretical pose of station 1 or 2.
pub fn truth(station: u8) -> Pose {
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
pub fn row_pose(r: &Row) -> Pose {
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

/// The loop radius (1 mm steps, 1–100 mm) whose anisotropic rows best match the
/// paper's pointing directions: `(radius mm, (direction, attitude) RMS mismatch °)`.
pub fn best_fitting_radius_mm(solver: ClosedForm) -> Option<(u32, (f64, f64))> {
    (1..=100)
        .filter_map(|mm| {
            let r = finite_rows(solver, mm as f64 * 1e-3)?;
            Some((mm, mismatch_to_paper_deg(&r)))
        })
        .min_by(|a, b| a.1.0.total_cmp(&b.1.0))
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
