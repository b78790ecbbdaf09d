//! Issue 7: characterized coils, finite-size fields, model-exact tracking and the
//! distortion indicator.

use emtrack_core::{
    Coil, CoilModel, CoilShape, DipoleModel, EulerAngles, FieldModel, GainMatrix, Hemisphere,
    HemisphereMode, Method, NoiseLevel, Pose, Refine, Sphere, SphericalPosition, Tracker,
    central_difference_jacobian, coupling_matrix,
    field::{circular_loop_field, dipole_field, loop_field_cylindrical, rectangular_loop_field},
    nalgebra::{Matrix3, Rotation3, Vector3},
    signal_matrix,
    solver::model_and_jacobian,
};
use rand::{Rng, SeedableRng, rngs::StdRng};

fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn pose(r: f64, a: f64, b: f64, psi: f64, theta: f64, phi: f64) -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(r, a, b),
        EulerAngles::from_degrees(psi, theta, phi),
    )
}

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

#[test]
fn issue7_loop_field_on_axis_matches_the_closed_form_to_1e9() {
    // B_z = μ0 I a²/(2(a² + z²)^{3/2}); per unit moment μ0 I π a²/4π: 2/(a² + z²)^{3/2}.
    let mut worst = 0.0f64;
    for a in [1e-3, 5e-3, 0.05, 1.0] {
        // A tilted axis, so that the vector path is exercised too.
        let n = Vector3::new(0.3, -0.5, 0.8).normalize();
        for k in -400i32..=400 {
            // z from −1e4·a to 1e4·a, logarithmically, and zero.
            let z = if k == 0 {
                0.0
            } else {
                a * (k as f64).signum() * 10f64.powf((k.abs() as f64 - 200.0) / 50.0)
            };
            let exact = 2.0 / (a * a + z * z).powf(1.5);
            let (fz, fr) = loop_field_cylindrical(a, 0.0, z).unwrap();
            assert_eq!(fr, 0.0);
            worst = worst.max(rel(fz, exact));
            let b = circular_loop_field(a, &n, &(n * z)).unwrap();
            worst = worst.max((b - n * exact).norm() / exact);
        }
    }
    println!("loop on axis: worst relative error {worst:.2e}");
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn issue7_loop_field_approaches_the_dipole_as_a_over_r_squared() {
    let a = 0.005;
    let n = Vector3::new(0.0, 0.0, 1.0);
    // On the axis, in the plane of the loop and three generic directions.
    let directions = [
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.3, -0.5, 0.8),
        Vector3::new(-0.7, 0.2, 0.3),
        Vector3::new(0.1, 0.9, -0.6),
    ];
    for d in directions {
        let d = d.normalize();
        let diff = |radii: f64| {
            let x = d * (a * radii);
            let b = circular_loop_field(a, &n, &x).unwrap();
            let dip = dipole_field(&n, &x).unwrap();
            (b - dip).norm() / dip.norm()
        };
        let (d10, d100, d1000) = (diff(10.0), diff(100.0), diff(1000.0));
        println!(
            "direction {:?}: relative loop − dipole {d10:.3e} (10 a), {d100:.3e} (100 a), {d1000:.3e} (1000 a); ratios {:.2}, {:.2}",
            d.as_slice(),
            d10 / d100,
            d100 / d1000
        );
        // Leading correction of a loop is the octupole, (a/r)² relative.
        assert!((d10 / d100 - 100.0).abs() < 5.0, "{d10} {d100}");
        assert!((d100 / d1000 - 100.0).abs() < 0.5, "{d100} {d1000}");
        assert!(d10 < 0.05);
    }
}

#[test]
fn loop_field_symmetries_and_continuity_off_axis() {
    let a = 0.01;
    for (rho, z) in [
        (0.003, 0.02),
        (0.02, -0.004),
        (0.5, 0.1),
        (1e-9, 0.01),
        (0.011, 0.0),
    ] {
        let (fz, fr) = loop_field_cylindrical(a, rho, z).unwrap();
        let (gz, gr) = loop_field_cylindrical(a, rho, -z).unwrap();
        // B_z even in z, B_ρ odd.
        assert!(rel(gz, fz) < 1e-14 && (gr + fr).abs() <= 1e-14 * fr.abs().max(1e-300));
    }
    // Near the axis the series branch meets the closed form's expansion:
    // B_ρ ≈ −(ρ/2) ∂B_z/∂z on the axis = 3ρz·(2)/(2 (a²+z²)^{5/2})·… per unit moment.
    let (rho, z) = (1e-7, 0.02);
    let (_, fr) = loop_field_cylindrical(a, rho, z).unwrap();
    let expected = 3.0 * rho * z / (a * a + z * z).powf(2.5);
    assert!(rel(fr, expected) < 1e-9, "{fr} vs {expected}");
    // Continuity across the series/closed-form switch (m = 0.05).
    let z = 0.0;
    let rho_switch = {
        // m = 4aρ/((a+ρ)² + z²) = 0.05 → solve for ρ < a.
        let c = 0.05;
        // c(a+ρ)² = 4aρ → cρ² + (2ac − 4a)ρ + ca² = 0
        let (qa, qb, qc) = (c, 2.0 * a * c - 4.0 * a, c * a * a);
        (-qb - (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa)
    };
    let lo = loop_field_cylindrical(a, rho_switch * (1.0 - 1e-12), z).unwrap();
    let hi = loop_field_cylindrical(a, rho_switch * (1.0 + 1e-12), z).unwrap();
    assert!(rel(lo.0, hi.0) < 1e-11);
    // Rotation about the axis: the field rotates with the point.
    let n = Vector3::new(0.0, 0.0, 1.0);
    let x = Vector3::new(0.013, 0.004, -0.007);
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), 1.1);
    let b = circular_loop_field(a, &n, &x).unwrap();
    let b_rot = circular_loop_field(a, &n, &(rot * x)).unwrap();
    assert!((rot * b - b_rot).norm() < 1e-13 * b.norm());
    // On the wire: undefined, not a panic.
    assert!(loop_field_cylindrical(a, a, 0.0).is_none());
    assert!(loop_field_cylindrical(-a, 0.0, 1.0).is_none());
    assert!(loop_field_cylindrical(a, f64::NAN, 1.0).is_none());
}

#[test]
fn square_loop_approaches_the_dipole_and_the_circle() {
    let n = Vector3::new(0.0, 0.0, 1.0);
    let u = Vector3::new(1.0, 0.0, 0.0);
    let d = Vector3::new(0.4, 0.3, 0.5).normalize();
    let side = 0.01;
    let diff = |r: f64| {
        let x = d * r;
        let b = rectangular_loop_field(side, side, &n, &u, &x).unwrap();
        let dip = dipole_field(&n, &x).unwrap();
        (b - dip).norm() / dip.norm()
    };
    let ratio = diff(0.1) / diff(1.0);
    assert!((ratio - 100.0).abs() < 5.0, "{ratio}");
    // On the axis, the closed form of a square loop: B_z = μ0 I s² / (2π (z² + s²/4) √(z² + s²/2)).
    for z in [0.0, 0.003, 0.05] {
        let b = rectangular_loop_field(side, side, &n, &u, &(n * z)).unwrap();
        let s2 = side * side;
        // per unit moment (μ0 I s²/4π): 4π/(μ0 I s²) · μ0 I s²/(2π(...)) = 2/(...)
        let exact = 2.0 / ((z * z + s2 / 4.0) * (z * z + s2 / 2.0).sqrt());
        assert!(rel(b.z, exact) < 1e-12, "{} vs {exact}", b.z);
    }
}

pub(crate) fn trio_coils(radius_m: f64) -> ([Coil; 3], [Coil; 3], GainMatrix) {
    let deg = std::f64::consts::PI / 180.0;
    // 0.5° axis errors in assorted directions, 0.1 mm centre offsets.
    let tilt = |i: usize, dir: Vector3<f64>| {
        let e = *Coil::ideal(i).axis();
        let perp = (dir - e * e.dot(&dir)).normalize();
        e * (0.5 * deg).cos() + perp * (0.5 * deg).sin()
    };
    let off = |v: [f64; 3]| Vector3::from(v) * 1e-4;
    let shape = CoilShape::Circle { radius_m };
    let tx = [
        Coil::new(
            0,
            tilt(0, Vector3::new(0.0, 1.0, 1.0)),
            off([1.0, 0.0, 0.0]),
            shape,
        )
        .unwrap(),
        Coil::new(
            1,
            tilt(1, Vector3::new(1.0, 0.0, -1.0)),
            off([0.0, -1.0, 0.0]),
            shape,
        )
        .unwrap(),
        Coil::new(
            2,
            tilt(2, Vector3::new(-1.0, 1.0, 0.0)),
            off([0.0, 0.6, 0.8]),
            shape,
        )
        .unwrap(),
    ];
    let rx = [
        Coil::new(
            0,
            tilt(0, Vector3::new(0.0, -1.0, 1.0)),
            off([0.0, 1.0, 0.0]),
            shape,
        )
        .unwrap(),
        Coil::new(
            1,
            tilt(1, Vector3::new(1.0, 0.0, 1.0)),
            off([0.0, 0.0, -1.0]),
            shape,
        )
        .unwrap(),
        Coil::new(
            2,
            tilt(2, Vector3::new(1.0, 1.0, 0.0)),
            off([-0.8, 0.6, 0.0]),
            shape,
        )
        .unwrap(),
    ];
    // 10 % area spread: C_t and K_r within ±5 % of their means.
    let c = Vector3::new(1.0, 1.05, 0.95);
    let k = Vector3::new(0.96, 1.05, 1.0);
    let gains = GainMatrix::from_factors(&(c * 1e-3), &(k * 1e3)).unwrap();
    (tx, rx, gains)
}

fn acceptance_poses() -> Vec<Pose> {
    let mut v = Vec::new();
    for r in [0.05, 0.08, 0.15, 0.3, 0.5] {
        v.push(pose(r, 20.0, 80.0, 10.0, 30.0, 45.0));
        v.push(pose(r, -60.0, 130.0, 170.0, -60.0, -120.0));
        v.push(pose(r, 0.0, 90.0, 0.0, 0.0, 0.0));
    }
    v
}

#[test]
fn issue7_characterized_model_is_exact_where_the_dipole_model_is_not() {
    let (tx, rx, gains) = trio_coils(0.005); // 1 cm coils (5 mm radius)
    let model = CoilModel::new(gains, tx, rx);
    let refine = Refine::default();
    let h = Hemisphere::PLUS_X;
    let (mut worst_p, mut worst_a) = (0.0f64, 0.0f64);
    let mut dipole_at_5cm = 0.0f64;
    for truth in acceptance_poses() {
        let s = model.signals(&truth).unwrap();
        let r = refine.solve_model(&s, &model, model.gains(), &h).unwrap();
        let ep = (r.pose.position_m - truth.position_m).norm();
        let ea = r.pose.attitude_error_rad(&truth);
        worst_p = worst_p.max(ep);
        worst_a = worst_a.max(ea);
        let d = refine.solve(&s, model.gains(), &h).unwrap().pose;
        let dp = (d.position_m - truth.position_m).norm();
        if (truth.position_m.norm() - 0.05).abs() < 1e-9 {
            dipole_at_5cm = dipole_at_5cm.max(dp);
        }
        println!(
            "R = {:.2} m: characterized {:.2e} m, {:.2e} rad ({} steps); dipole model {:.3} mm, {:.4}°",
            truth.position_m.norm(),
            ep,
            ea,
            r.iterations,
            dp * 1e3,
            d.attitude_error_rad(&truth).to_degrees()
        );
    }
    println!(
        "worst characterized: {worst_p:.2e} m, {worst_a:.2e} rad; dipole model at 5 cm: {:.3} mm",
        dipole_at_5cm * 1e3
    );
    assert!(worst_p <= 1e-6 && worst_a <= 1e-6);
    assert!(
        dipole_at_5cm > 1e-4,
        "the dipole model's error at 5 cm is sizeable"
    );
}

#[test]
fn ideal_characterized_model_reproduces_the_dipole_model_exactly() {
    for gains in [
        GainMatrix::paper_simulation(),
        GainMatrix::from_rows([[1.0, -2.0, 3.0], [4.0, 5.0, -6.0], [7.0, 8.0, 9.5]]).unwrap(),
    ] {
        let model = CoilModel::ideal(gains);
        assert!(model.is_ideal());
        // Coils built by hand on the axes, at the origin, are recognized as ideal too.
        let hand = CoilModel::new(
            gains,
            [0, 1, 2].map(|i| {
                Coil::new(
                    i,
                    *Coil::ideal(i).axis() * 3.0,
                    Vector3::zeros(),
                    CoilShape::Point,
                )
                .unwrap()
            }),
            [0, 1, 2].map(Coil::ideal),
        );
        assert!(hand.is_ideal());
        for p in acceptance_poses() {
            assert_eq!(model.signals(&p).unwrap(), signal_matrix(&gains, &p));
            assert_eq!(hand.signals(&p).unwrap(), signal_matrix(&gains, &p));
            // The general path (coil by coil) agrees to rounding.
            let f = model.coupling(&p).unwrap();
            let exact = coupling_matrix(&p);
            assert!((f - exact).amax() < 1e-13 * exact.amax());
            // solve_model on the ideal model equals solve.
            let s = signal_matrix(&gains, &p);
            let a = Refine::default()
                .solve(&s, &gains, &Hemisphere::PLUS_X)
                .unwrap();
            let b = Refine::default()
                .solve_model(&s, &model, &gains, &Hemisphere::PLUS_X)
                .unwrap();
            assert!((a.pose.position_m - b.pose.position_m).norm() < 1e-12);
        }
    }
}

#[test]
fn central_differences_match_the_analytic_dipole_jacobian() {
    let gains = GainMatrix::paper_simulation();
    for p in acceptance_poses() {
        let (s0, j) = model_and_jacobian(&gains, &p);
        let (s1, jf) = central_difference_jacobian(&DipoleModel(gains), &p).unwrap();
        assert!((s0 - s1).amax() < 1e-14 * s0.amax());
        let r = p.position_m.norm();
        for k in 0..6 {
            let scale = s0.amax() / if k < 3 { r } else { 1.0 };
            let err = (j.column(k) - jf.column(k)).amax() / scale;
            assert!(err < 1e-8, "column {k}: {err}");
        }
    }
    // And the characterized model's own Jacobian is consistent with its signals.
    let (tx, rx, g) = trio_coils(0.005);
    let model = CoilModel::new(g, tx, rx);
    let p = pose(0.1, 30.0, 60.0, 10.0, 20.0, 30.0);
    let (_, j) = model.signals_and_jacobian(&p).unwrap();
    let (_, jd) = model_and_jacobian(&g, &p);
    // Close to the dipole Jacobian (the coils are nearly ideal), not equal.
    let d = (j - jd).amax() / jd.amax();
    assert!(d > 1e-6 && d < 0.05, "{d}");
}

#[test]
fn receiver_quadrature_is_exact_for_a_uniform_gradient_and_converges() {
    // A receiver coil of radius b at the origin of the sensor frame, far transmitter:
    // its mean flux converges to the point value as b → 0, as (b/r)².
    let g = GainMatrix::isotropic(1.0).unwrap();
    let p = pose(0.1, 10.0, 70.0, 0.0, 0.0, 0.0);
    let point = CoilModel::ideal(g).signals(&p).unwrap();
    let diff = |b: f64| {
        let rx = [0, 1, 2].map(|i| {
            Coil::new(
                i,
                *Coil::ideal(i).axis(),
                Vector3::zeros(),
                CoilShape::Circle { radius_m: b },
            )
            .unwrap()
        });
        let m = CoilModel::new(g, [0, 1, 2].map(Coil::ideal), rx);
        (m.signals(&p).unwrap() - point).amax() / point.amax()
    };
    let ratio = diff(0.004) / diff(0.0004);
    assert!((ratio - 100.0).abs() < 2.0, "{ratio}");
}

#[test]
fn models_never_panic_on_odd_input() {
    let (tx, rx, g) = trio_coils(0.005);
    let model = CoilModel::new(g, tx, rx);
    for p in [
        Vector3::zeros(),
        Vector3::new(0.005, 0.0, 0.0),
        Vector3::new(f64::NAN, 0.0, 0.0),
        Vector3::new(1e300, 1e300, 0.0),
        Vector3::new(1e-300, 0.0, 0.0),
    ] {
        let pose = Pose::new(p, Rotation3::identity());
        let _ = model.signals(&pose);
        let _ = model.signals_and_jacobian(&pose);
    }
    let s = Matrix3::repeat(f64::NAN);
    assert!(
        Refine::default()
            .solve_model(&s, &model, &g, &Hemisphere::PLUS_X)
            .is_err()
    );
    assert!(Coil::new(0, Vector3::zeros(), Vector3::zeros(), CoilShape::Point).is_err());
    assert!(
        Coil::new(
            0,
            Vector3::x(),
            Vector3::zeros(),
            CoilShape::Circle { radius_m: -1.0 }
        )
        .is_err()
    );
    assert!(
        Coil::new(
            0,
            Vector3::x(),
            Vector3::new(f64::INFINITY, 0.0, 0.0),
            CoilShape::Point
        )
        .is_err()
    );
}

/// Clean simulated data at 0.1 % noise: the fraction of records flagged.
#[test]
fn issue7_distortion_false_alarm_rate_on_clean_data() {
    let gains = GainMatrix::paper_simulation();
    let mut rng = StdRng::seed_from_u64(7);
    let mut tracker = Tracker::new(gains, HemisphereMode::Fixed(Hemisphere::PLUS_X))
        .with_method(Method::Refined)
        .with_noise(NoiseLevel::Relative(1e-3));
    let (mut flagged, mut n, mut sum_d2) = (0usize, 0usize, 0.0);
    for i in 0..20_000 {
        let t = i as f64;
        let truth = pose(
            0.1 + 0.4 * ((t * 0.37) % 1.0),
            (t * 37.0) % 180.0 - 90.0,
            20.0 + (t * 13.0) % 140.0,
            (t * 77.0) % 360.0 - 180.0,
            (t * 23.0) % 180.0 - 90.0,
            (t * 51.0) % 360.0 - 180.0,
        );
        let s = signal_matrix(&gains, &truth);
        let sigma = 1e-3 * s.amax();
        let noisy = s.map(|v| v + sigma * gaussian(&mut rng));
        let r = tracker.solve(&noisy).unwrap();
        let d = r.distortion.unwrap();
        sum_d2 += d * d;
        n += 1;
        flagged += r.distorted as usize;
    }
    let rate = flagged as f64 / n as f64;
    println!(
        "clean data, 0.1 % noise: {flagged} of {n} flagged ({:.3} %), mean distortion² {:.3}",
        rate * 100.0,
        sum_d2 / n as f64
    );
    assert!(rate < 0.003, "{rate}");
    assert!((sum_d2 / n as f64 - 1.0).abs() < 0.1);
    // The indicator is scale-free: the same at 0.01 % noise, and for the characterized
    // model on characterized hardware.
    let (tx, rx, g) = trio_coils(0.005);
    let model = CoilModel::new(g, tx, rx);
    let mut tracker = Tracker::new(g, HemisphereMode::Fixed(Hemisphere::PLUS_X))
        .with_model(model)
        .with_noise(NoiseLevel::Relative(1e-4));
    let (mut flagged, mut sum_d2) = (0usize, 0.0);
    let n = 1000;
    for i in 0..n {
        let t = i as f64;
        let truth = pose(
            0.08 + 0.3 * ((t * 0.37) % 1.0),
            (t * 37.0) % 180.0 - 90.0,
            20.0 + (t * 13.0) % 140.0,
            (t * 77.0) % 360.0 - 180.0,
            (t * 23.0) % 180.0 - 90.0,
            (t * 51.0) % 360.0 - 180.0,
        );
        let s = model.signals(&truth).unwrap();
        let sigma = 1e-4 * s.amax();
        let noisy = s.map(|v| v + sigma * gaussian(&mut rng));
        let r = tracker.solve(&noisy).unwrap();
        sum_d2 += r.distortion.unwrap().powi(2);
        flagged += r.distorted as usize;
    }
    println!(
        "characterized model on characterized coils, 0.01 % noise: {flagged} of {n} flagged, mean distortion² {:.3}",
        sum_d2 / n as f64
    );
    assert!(flagged <= 5);
    assert!((sum_d2 / n as f64 - 1.0).abs() < 0.2);
}

/// Sphere configurations (sensor pose × sphere offset × radius × response) that move the
/// noise-free pose by more than 1 mm, and how often the flag catches them under noise.
/// Returns (configurations, caught, trials, largest shift missed in m).
fn sphere_study(relative_noise: f64, seed: u64, verbose: bool) -> (usize, usize, usize, f64) {
    let gains = GainMatrix::paper_simulation();
    let model = CoilModel::ideal(gains);
    let mut rng = StdRng::seed_from_u64(seed);
    let mut tracker = Tracker::new(gains, HemisphereMode::Fixed(Hemisphere::PLUS_X))
        .with_noise(NoiseLevel::Relative(relative_noise));
    let (mut over_1mm, mut caught, mut trials) = (0usize, 0usize, 0usize);
    let mut missed_worst = 0.0f64;
    for truth in [
        pose(0.3, 20.0, 80.0, 10.0, 30.0, 45.0),
        pose(0.2, -40.0, 100.0, 100.0, -20.0, 10.0),
        pose(0.4, 60.0, 60.0, -10.0, 60.0, 60.0),
    ] {
        for (dx, dy, dz) in [
            (0.05, 0.0, 0.0),
            (0.0, 0.06, 0.0),
            (0.0, 0.0, -0.05),
            (-0.04, 0.03, 0.03),
            (0.03, -0.03, 0.05),
            (-0.1, 0.0, 0.0),
        ] {
            for (radius_m, response) in [(0.007, 1.0), (0.01, 1.0), (0.015, -0.5), (0.02, 1.0)] {
                let sphere = Sphere {
                    centre_m: truth.position_m + Vector3::new(dx, dy, dz),
                    radius_m,
                    response,
                };
                let s = model.signals(&truth).unwrap()
                    + sphere.scattered_signals(&model, &truth).unwrap();
                let Ok(clean) = tracker.solve(&s) else {
                    continue; // not even a dipole field: an error record, caught
                };
                let shift = (clean.pose.position_m - truth.position_m).norm();
                if shift <= 1e-3 {
                    continue;
                }
                over_1mm += 1;
                if verbose {
                    println!(
                        "  R {:.1} m, sphere at +{:?} m, radius {radius_m} m, K {response}: shift {:.2} mm, noise-free distortion {:.2}",
                        truth.position_m.norm(),
                        (dx, dy, dz),
                        shift * 1e3,
                        clean.distortion.unwrap(),
                    );
                }
                for _ in 0..20 {
                    let sigma = relative_noise * s.amax();
                    let noisy = s.map(|v| v + sigma * gaussian(&mut rng));
                    trials += 1;
                    let Ok(r) = tracker.solve(&noisy) else {
                        caught += 1; // an error record
                        continue;
                    };
                    if r.distorted {
                        caught += 1;
                    } else {
                        missed_worst = missed_worst.max(shift);
                    }
                }
            }
        }
    }
    (over_1mm, caught, trials, missed_worst)
}

/// A ferromagnetic or conducting sphere near the sensor: at 0.01 % noise every
/// configuration that moves the pose by more than 1 mm is flagged (≥ 99 % of noisy
/// trials); at 0.1 % noise, where a 1 mm shift at 0.4 m is within a few standard
/// deviations of the noise itself, most are, and the misses are reported.
#[test]
fn issue7_distortion_flag_catches_a_sphere_that_moves_the_pose() {
    for (noise, seed) in [(1e-4, 11), (1e-3, 12)] {
        let (over, caught, trials, missed) = sphere_study(noise, seed, noise == 1e-3);
        println!(
            "noise {} %: {over} sphere configurations move the pose > 1 mm; flagged in {caught} of {trials} noisy trials ({:.1} %); largest shift missed {:.2} mm",
            noise * 100.0,
            100.0 * caught as f64 / trials as f64,
            missed * 1e3
        );
        assert!(over >= 40);
        if noise == 1e-4 {
            assert!(caught as f64 >= 0.99 * trials as f64);
        } else {
            assert!(caught as f64 >= 0.85 * trials as f64);
        }
    }
}

mod props {
    use super::*;
    use emtrack_core::elliptic::{ellip_cos2, ellip_d, ellip_e, ellip_k};
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn loop_field_never_panics(a in any::<f64>(), rho in any::<f64>(), z in any::<f64>()) {
            if let Some((fz, fr)) = loop_field_cylindrical(a, rho, z) {
                prop_assert!(fz.is_finite() && fr.is_finite());
            }
        }

        #[test]
        fn elliptic_never_panic(m in any::<f64>()) {
            let _ = (ellip_k(m), ellip_e(m), ellip_d(m), ellip_cos2(m));
        }

        #[test]
        fn loop_matches_the_dipole_far_away(x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0) {
            let d = Vector3::new(x, y, z);
            prop_assume!(d.norm() > 0.1);
            let a = 1e-3;
            let n = Vector3::new(0.0, 0.0, 1.0);
            let b = circular_loop_field(a, &n, &d).unwrap();
            let dip = dipole_field(&n, &d).unwrap();
            // Octupole correction (a/r)² times a factor of order one.
            let tol = 4.0 * (a / d.norm()).powi(2);
            prop_assert!((b - dip).norm() <= tol * dip.norm(), "{} vs {}", b, dip);
        }

        #[test]
        fn distortion_never_panics(v in prop::array::uniform9(any::<f64>()), sigma in any::<f64>()) {
            let s = Matrix3::from_column_slice(&v);
            let _ = emtrack_core::distortion(&s, &Matrix3::zeros(), sigma);
        }
    }
}

#[test]
fn rectangular_coils_are_tracked_exactly_too() {
    let tx_shape = CoilShape::Rectangle {
        width_m: 0.02,
        height_m: 0.012,
        width_axis: Vector3::new(0.0, 1.0, 1.0),
    };
    let rx_shape = CoilShape::Rectangle {
        width_m: 0.006,
        height_m: 0.004,
        width_axis: Vector3::new(1.0, 1.0, 0.0),
    };
    let tx = [0, 1, 2].map(|i| {
        Coil::new(
            i,
            *Coil::ideal(i).axis() + Vector3::new(0.004, -0.003, 0.002),
            Vector3::zeros(),
            tx_shape,
        )
        .unwrap()
    });
    let rx = [0, 1, 2].map(|i| {
        Coil::new(
            i,
            *Coil::ideal(i).axis(),
            Vector3::new(0.0, 1e-4, 0.0),
            rx_shape,
        )
        .unwrap()
    });
    let model = CoilModel::new(GainMatrix::paper_experiment(), tx, rx);
    for truth in [
        pose(0.06, 30.0, 60.0, 10.0, 20.0, 30.0),
        pose(0.4, -20.0, 100.0, 150.0, -70.0, 5.0),
    ] {
        let s = model.signals(&truth).unwrap();
        let r = Refine::default()
            .solve_model(&s, &model, model.gains(), &Hemisphere::PLUS_X)
            .unwrap();
        assert!((r.pose.position_m - truth.position_m).norm() < 1e-9);
        assert!(r.pose.attitude_error_rad(&truth) < 1e-9);
    }
    // The receiver's rectangle quadrature converges to the point receiver as (size/r)².
    let g = GainMatrix::isotropic(1.0).unwrap();
    let p = pose(0.1, 10.0, 70.0, 0.0, 0.0, 0.0);
    let point = CoilModel::ideal(g).signals(&p).unwrap();
    let diff = |w: f64| {
        let shape = CoilShape::Rectangle {
            width_m: w,
            height_m: 0.7 * w,
            width_axis: Vector3::x(),
        };
        let rx = [0, 1, 2]
            .map(|i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), shape).unwrap());
        let m = CoilModel::new(g, [0, 1, 2].map(Coil::ideal), rx);
        (m.signals(&p).unwrap() - point).amax() / point.amax()
    };
    let ratio = diff(0.008) / diff(0.0008);
    assert!((ratio - 100.0).abs() < 2.0, "{ratio}");
}
