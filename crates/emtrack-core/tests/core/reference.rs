//! The closed form against a reference implementation built from nalgebra's general
//! routines (inverse for the adjugate, `SymmetricEigen`, SVD for the polar factor),
//! on the paper's Table 2 stations with isotropic gains, where the raw `P` of eq. 16 is
//! far from orthogonal and the choice of `λ` matters.
//!
//! The reference is the generator of the pinned isotropic rows in the command line's
//! tests (`paper_isotropic_rows_are_pinned`).

use emtrack_core::{
    ClosedForm, EulerAngles, GainMatrix, Hemisphere, Pose, SphericalPosition,
    nalgebra::{Matrix3, SymmetricEigen, Vector3},
    signal_matrix,
};

/// Reference: eq. 7–16 with general-purpose routines.
fn reference(s: &Matrix3<f64>, g: &GainMatrix, paper_lambda: bool) -> Pose {
    let f = s.component_div(g.matrix());
    let y = f.transpose() * f;
    let w = y.trace();
    let u = if paper_lambda {
        // adj(A) = det(A)·A⁻¹; the row of largest norm (eq. 12).
        let a = y - Matrix3::identity() * (2.0 * w / 3.0);
        let adj = a.try_inverse().unwrap() * a.determinant();
        let best = (0..3)
            .max_by(|&i, &j| adj.row(i).norm().total_cmp(&adj.row(j).norm()))
            .unwrap();
        adj.row(best).transpose().normalize()
    } else {
        let eig = SymmetricEigen::new(y);
        let i = eig.eigenvalues.imax(); // unsorted: search for the largest
        eig.eigenvectors.column(i).into_owned()
    };
    let u: Vector3<f64> = if u.x < 0.0 { -u } else { u };
    let r = (6.0 / w).powf(1.0 / 6.0);
    let p_raw = -(6.0 / w).sqrt() * f * (Matrix3::identity() * 3.0 - y * (6.0 / w)) / 2.0;
    let svd = p_raw.svd(true, true);
    let p = svd.u.unwrap() * svd.v_t.unwrap();
    assert!(p.determinant() > 0.0);
    Pose::new(
        u * r,
        emtrack_core::nalgebra::Rotation3::from_matrix_unchecked(p),
    )
}

fn stations() -> [Pose; 2] {
    [
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.30, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        ),
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.40, 60.0, 130.0),
            EulerAngles::from_degrees(-10.0, 120.0, 60.0),
        ),
    ]
}

#[test]
fn isotropic_rows_match_a_reference() {
    let true_gains = GainMatrix::paper_simulation();
    let iso = GainMatrix::paper_simulation_isotropic();
    for truth in stations() {
        let s = signal_matrix(&true_gains, &truth);
        for (solver, paper_lambda) in [(ClosedForm::paper(), true), (ClosedForm::default(), false)]
        {
            let ours = solver.solve(&s, &iso, &Hemisphere::PLUS_X).unwrap();
            let want = reference(&s, &iso, paper_lambda);
            assert!((ours.position_m - want.position_m).norm() < 1e-12);
            assert!(ours.attitude_error_rad(&want) < 1e-12);
            // The isotropic model is centimetres off at these stations (Table 2).
            assert!((ours.position_m - truth.position_m).norm() > 0.01);
        }
    }
}

#[test]
fn station1_isotropic_values() {
    // emtrack's isotropic row for station 1 (see `emtrack paper`): with the reference
    // above, R = 0.29830 m, α = 37.735°, β = 37.375°, ψ = 15.467°, θ = 11.973°,
    // φ = 44.684°. The paper printed 0.29, 37.61, 38.39, 13.42, 10.86, 49.79 from its
    // FDTD field.
    let s = signal_matrix(&GainMatrix::paper_simulation(), &stations()[0]);
    let p = reference(&s, &GainMatrix::paper_simulation_isotropic(), true);
    let (r, a, b) = p.spherical().to_degrees();
    let (psi, theta, phi) = p.euler().to_degrees();
    for (got, want) in [
        (r, 0.29830),
        (a, 37.735),
        (b, 37.375),
        (psi, 15.467),
        (theta, 11.973),
        (phi, 44.684),
    ] {
        assert!((got - want).abs() < 1e-3, "{got} vs {want}");
    }
}
