//! Issue 13: the multipole expansion of the loop against its elliptic form, and the
//! analytic gradients and Jacobian against central differences (on and near the axis
//! too).

use emtrack_core::{
    Coil, CoilModel, CoilShape, EulerAngles, FieldModel, Pose, SphericalPosition,
    central_difference_jacobian,
    field::{circular_loop_field, dipole_field, rectangular_loop_field},
    field_gradient::{
        circular_loop_field_and_gradient, dipole_field_gradient,
        rectangular_loop_field_and_gradient,
    },
    multipole::{MIN_RADII, loop_multipole},
    nalgebra::{Matrix3, Vector3},
};

/// Directions: the axis, the loop's plane, and assorted oblique ones (normal `n`).
fn directions(n: &Vector3<f64>) -> Vec<Vector3<f64>> {
    let mut v = vec![*n, -*n, n.cross(&Vector3::new(0.3, 0.1, -0.2)).normalize()];
    for k in 0..40 {
        let k = k as f64;
        v.push(
            Vector3::new(
                (1.3 * k).sin(),
                (0.7 * k + 1.0).cos(),
                (2.1 * k).sin() + 0.2,
            )
            .normalize(),
        );
    }
    // Within 1e-9 … 1e-3 rad of the axis.
    for e in [1e-9, 1e-6, 1e-3] {
        v.push((n + n.cross(&Vector3::new(0.0, 1.0, 0.5)).normalize() * e).normalize());
    }
    v
}

#[test]
fn issue13_multipole_matches_the_elliptic_loop_field_beyond_six_radii() {
    let n = Vector3::new(0.3, -0.5, 0.8).normalize();
    let (mut worst, mut worst_axis) = (0.0f64, 0.0f64);
    for a in [1e-3, 5e-3, 0.05] {
        for d in directions(&n) {
            for k in 0..=60 {
                // 6 to 1e4 radii, logarithmically.
                let radii = MIN_RADII
                    * (1.0 + 1e-12)
                    * 10f64.powf(k as f64 * (1e4f64 / MIN_RADII).log10() / 60.0);
                let r = radii * a;
                let x = d * r;
                let (f, _) = loop_multipole::<false>(a, &n, &x).unwrap();
                let e = circular_loop_field(a, &n, &x).unwrap();
                // Relative to 1/r³, the smallest dipole field at r (module bound).
                worst = worst.max((f - e).norm() * r * r * r);
                if d == n {
                    // On the axis: the closed form 2/(a² + z²)^{3/2}.
                    let exact = 2.0 / (a * a + r * r).powf(1.5);
                    worst_axis = worst_axis.max((f - n * exact).norm() / exact);
                }
            }
        }
    }
    println!(
        "multipole vs elliptic loop field, 6 to 1e4 radii: worst {worst:.2e} (× 1/r³); \
         on the axis vs the closed form {worst_axis:.2e}"
    );
    // The elliptic form's own error peaks at ~5e-14 where its F₂ series takes over
    // (m = 0.05, ~80 radii); the expansion's tail is below 1e-16.
    assert!(worst < 1e-13, "{worst}");
    assert!(worst_axis < 2e-15, "{worst_axis}");
    // Not used inside 6 radii.
    assert!(loop_multipole::<false>(1.0, &n, &(n * 5.99)).is_none());
}

/// Central difference of `field` at `x`, step `h`.
fn fd(field: impl Fn(&Vector3<f64>) -> Vector3<f64>, x: &Vector3<f64>, h: f64) -> Matrix3<f64> {
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let mut e = Vector3::zeros();
        e[k] = h;
        j.set_column(k, &((field(&(x + e)) - field(&(x - e))) / (2.0 * h)));
    }
    j
}

#[test]
fn issue13_loop_gradient_matches_central_differences_on_near_and_off_axis() {
    let n = Vector3::new(0.3, -0.5, 0.8).normalize();
    let a = 0.01;
    let (mut worst, mut worst_mp) = (0.0f64, 0.0f64);
    for d in directions(&n) {
        // 0.1 to 40 radii (the elliptic form inside 6, the expansion beyond), away from
        // the wire.
        for radii in [0.1, 0.5, 0.9, 1.3, 2.0, 3.0, 5.9, 6.1, 10.0, 40.0] {
            let x = d * (a * radii);
            if ((x - n * n.dot(&x)).norm() - a).abs() < 0.05 * a && n.dot(&x).abs() < 0.05 * a {
                continue; // too near the wire for a finite difference
            }
            let (f, j) = circular_loop_field_and_gradient(a, &n, &x).unwrap();
            let e = circular_loop_field(a, &n, &x).unwrap();
            assert!((f - e).norm() <= 1e-13 * e.norm(), "{radii} radii: field");
            let h = 1e-5 * a * radii.min(1.0);
            let jf = fd(|y| circular_loop_field(a, &n, y).unwrap(), &x, h);
            let err = (j - jf).norm() / j.norm();
            assert!(err < 1e-7, "{radii} radii, direction {d:?}: {err:.2e}");
            assert!(
                (j - j.transpose()).norm() <= 1e-12 * j.norm(),
                "not symmetric"
            );
            assert!(j.trace().abs() <= 1e-12 * j.norm(), "not traceless");
            if radii > 6.0 {
                worst_mp = worst_mp.max(err);
            } else {
                worst = worst.max(err);
            }
        }
    }
    // Exactly on the axis and the centre.
    for z in [0.0, 1e-12, 0.3 * a, 3.0 * a, 100.0 * a] {
        let x = n * z;
        let (f, j) = circular_loop_field_and_gradient(a, &n, &x).unwrap();
        let jf = fd(|y| circular_loop_field(a, &n, y).unwrap(), &x, 1e-6 * a);
        // (At the centre the gradient vanishes: the scale is |f|/a there.)
        let scale = j.norm().max(f.norm() / a);
        assert!((j - jf).norm() < 1e-7 * scale, "on the axis at z = {z}");
    }
    println!(
        "loop gradient vs central differences: elliptic worst {worst:.2e}, multipole {worst_mp:.2e}"
    );
}

#[test]
fn issue13_multipole_gradient_meets_the_elliptic_gradient_at_the_switch() {
    let n = Vector3::new(0.0, 0.6, 0.8);
    let a = 0.005;
    for d in directions(&n) {
        let x = d * (MIN_RADII * a * 1.000001);
        let (_, j) = loop_multipole::<true>(a, &n, &x).unwrap();
        // The elliptic gradient just inside the switch.
        let (_, je) =
            circular_loop_field_and_gradient(a, &n, &(d * (MIN_RADII * a * 0.999999))).unwrap();
        assert!((j - je).norm() < 1e-5 * j.norm(), "{d:?}"); // the points differ by 2e-6 r
    }
}

#[test]
fn issue13_dipole_and_rectangle_gradients_match_central_differences() {
    let n = Vector3::new(0.3, -0.5, 0.8).normalize();
    let u = n.cross(&Vector3::new(1.0, 0.0, 0.0)).normalize();
    for d in directions(&n) {
        for r in [0.003, 0.02, 0.3] {
            let x = d * r;
            let j = dipole_field_gradient(&n, &x).unwrap();
            let jf = fd(|y| dipole_field(&n, y).unwrap(), &x, 1e-5 * r);
            assert!((j - jf).norm() < 1e-8 * j.norm(), "dipole {r}");
            let (f, j) = rectangular_loop_field_and_gradient(0.02, 0.01, &n, &u, &x).unwrap();
            let e = rectangular_loop_field(0.02, 0.01, &n, &u, &x).unwrap();
            assert!((f - e).norm() <= 1e-14 * e.norm());
            let jf = fd(
                |y| rectangular_loop_field(0.02, 0.01, &n, &u, y).unwrap(),
                &x,
                1e-6 * r,
            );
            assert!(
                (j - jf).norm() < 1e-7 * j.norm(),
                "rectangle {r} {d:?}: {:.2e}",
                (j - jf).norm() / j.norm()
            );
        }
    }
}

fn pose(r: f64, a: f64, b: f64, psi: f64, theta: f64, phi: f64) -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(r, a, b),
        EulerAngles::from_degrees(psi, theta, phi),
    )
}

/// Every shape, as transmitter and receiver.
fn models() -> Vec<(&'static str, CoilModel)> {
    let (tx, rx, gains) = super::coils::trio_coils(0.005);
    let example = CoilModel::new(gains, tx, rx);
    let with = |t: CoilShape, r: CoilShape| {
        let c = |i: usize, s: CoilShape| {
            let e = *Coil::ideal(i).axis();
            Coil::new(
                i,
                e + Vector3::new(0.004, -0.003, 0.002),
                Vector3::new(1e-4, 0.0, -5e-5) * (i as f64 + 1.0),
                s,
            )
            .unwrap()
        };
        CoilModel::new(
            gains,
            [0, 1, 2].map(|i| c(i, t)),
            [0, 1, 2].map(|i| c(i, r)),
        )
    };
    let rect = CoilShape::Rectangle {
        width_m: 0.02,
        height_m: 0.015,
        width_axis: Vector3::new(0.0, 1.0, 1.0),
    };
    let stack = CoilShape::RectangularWinding {
        inner_width_m: 0.02,
        inner_height_m: 0.02,
        depth_m: 0.0,
        length_m: 0.00675,
        layers: 1,
        turns_per_layer: 9,
        width_axis: Vector3::new(0.0, 1.0, 1.0),
    };
    let solenoid = CoilShape::CircularWinding {
        inner_radius_m: 0.001,
        outer_radius_m: 0.0016,
        length_m: 0.003,
        layers: 2,
        turns_per_layer: 10,
    };
    let tx_solenoid = CoilShape::CircularWinding {
        inner_radius_m: 0.008,
        outer_radius_m: 0.011,
        length_m: 0.01,
        layers: 3,
        turns_per_layer: 9,
    };
    vec![
        ("docs/coils-example.toml trio", example),
        ("points", with(CoilShape::Point, CoilShape::Point)),
        (
            "rectangles",
            with(rect, CoilShape::Circle { radius_m: 0.004 }),
        ),
        ("docs/coils-windings.toml", with(stack, solenoid)),
        ("solenoid transmitter", with(tx_solenoid, CoilShape::Point)),
    ]
}

#[test]
fn issue13_analytic_jacobian_of_the_characterized_model_matches_central_differences() {
    let mut poses = Vec::new();
    for r in [0.03, 0.05, 0.12, 0.5] {
        poses.push(pose(r, 20.0, 80.0, 10.0, 30.0, 45.0));
        poses.push(pose(r, -60.0, 130.0, 170.0, -60.0, -120.0));
        // On the transmitter axes, aligned (receiver centres near the coil axes).
        poses.push(pose(r, 0.0, 90.0, 0.0, 0.0, 0.0));
        poses.push(pose(r, 90.0, 90.0, 0.0, 0.0, 0.0));
        poses.push(pose(r, 0.0, 0.0, 0.0, 0.0, 0.0));
    }
    for (name, model) in models() {
        let mut worst = 0.0f64;
        for p in &poses {
            let (s, j) = model.signals_and_jacobian(p).unwrap();
            let (s_fd, j_fd) = central_difference_jacobian(&model, p).unwrap();
            assert!((s - s_fd).norm() <= 1e-13 * s.norm(), "{name}: signals");
            for k in 0..6 {
                let col = j.column(k);
                let err = (col - j_fd.column(k)).norm() / col.norm();
                worst = worst.max(err);
                assert!(err < 1e-6, "{name}, pose {p:?}, column {k}: {err:.2e}");
            }
        }
        println!("{name}: analytic Jacobian vs central differences, worst column {worst:.2e}");
    }
}

#[test]
fn issue13_multipole_gradient_matches_richardson_differences() {
    // Fourth-order differences (error ~ h⁴) of the elliptic field resolve the expansion's
    // gradient to ~1e-11.
    let n = Vector3::new(0.3, -0.5, 0.8).normalize();
    let a = 0.005;
    let mut worst = 0.0f64;
    for d in directions(&n) {
        for radii in [6.5, 10.0, 40.0, 300.0] {
            let r = a * radii;
            let x = d * r;
            let (_, j) = loop_multipole::<true>(a, &n, &x).unwrap();
            let field = |y: &Vector3<f64>| circular_loop_field(a, &n, y).unwrap();
            let h = 1e-3 * r;
            let j4 = (fd(field, &x, h) * 4.0 - fd(field, &x, 2.0 * h)) / 3.0;
            worst = worst.max((j - j4).norm() * r * r * r * r);
        }
    }
    println!("multipole gradient vs Richardson differences: worst {worst:.2e} (× 1/r⁴)");
    assert!(worst < 1e-9, "{worst}");
}
