//! Issue 11, item 6: coils with winding length and depth (`CoilShape::CircularWinding`,
//! `CoilShape::RectangularWinding`) — their field against the explicit sum of their
//! turns, the far field, the receiver mean, tracking with them, and the cost.

use emtrack_core::{
    Coil, CoilModel, CoilShape, EulerAngles, GainMatrix, Hemisphere, Pose, Refine,
    SphericalPosition,
    field::{circular_loop_field, dipole_field, rectangular_loop_field},
    nalgebra::Vector3,
};
use proptest::prelude::*;

fn pose(r: f64, a: f64, b: f64, psi: f64, theta: f64, phi: f64) -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(r, a, b),
        EulerAngles::from_degrees(psi, theta, phi),
    )
}

/// Positions of `n` members at the midpoints of `n` cells of `[−½, ½]`.
fn cells(n: u32) -> impl Iterator<Item = f64> {
    (0..n).map(move |k| (k as f64 + 0.5) / n as f64 - 0.5)
}

/// The explicit moment-weighted sum of every turn's field, per unit total moment.
fn explicit(shape: &CoilShape, n: &Vector3<f64>, d: &Vector3<f64>) -> Vector3<f64> {
    let mut b = Vector3::zeros();
    let mut area = 0.0;
    match *shape {
        CoilShape::CircularWinding {
            inner_radius_m,
            outer_radius_m,
            length_m,
            layers,
            turns_per_layer,
        } => {
            for tl in cells(layers) {
                let a = 0.5 * (inner_radius_m + outer_radius_m)
                    + tl * (outer_radius_m - inner_radius_m);
                for tt in cells(turns_per_layer) {
                    let f = circular_loop_field(a, n, &(d - n * (tt * length_m))).unwrap();
                    b += f * (std::f64::consts::PI * a * a);
                    area += std::f64::consts::PI * a * a;
                }
            }
        }
        CoilShape::RectangularWinding {
            inner_width_m,
            inner_height_m,
            depth_m,
            length_m,
            layers,
            turns_per_layer,
            width_axis,
        } => {
            for (i, _) in cells(layers).enumerate() {
                // Layer i: (w₀ + 2(i + ½)·depth/layers) × (h₀ + …).
                let grow = 2.0 * (i as f64 + 0.5) * depth_m / layers as f64;
                let (w, h) = (inner_width_m + grow, inner_height_m + grow);
                for tt in cells(turns_per_layer) {
                    let x = d - n * (tt * length_m);
                    b += rectangular_loop_field(w, h, n, &width_axis, &x).unwrap() * (w * h);
                    area += w * h;
                }
            }
        }
        _ => unreachable!(),
    }
    b / area
}

fn windings() -> Vec<(&'static str, CoilShape, f64)> {
    let u = Vector3::new(0.0, 1.0, 0.0);
    vec![
        (
            "solenoid 3 × 9",
            CoilShape::CircularWinding {
                inner_radius_m: 0.004,
                outer_radius_m: 0.006,
                length_m: 0.008,
                layers: 3,
                turns_per_layer: 9,
            },
            0.012,
        ),
        (
            "solenoid 6 × 40",
            CoilShape::CircularWinding {
                inner_radius_m: 0.003,
                outer_radius_m: 0.007,
                length_m: 0.02,
                layers: 6,
                turns_per_layer: 40,
            },
            0.02,
        ),
        (
            "pancake 20 × 1",
            CoilShape::CircularWinding {
                inner_radius_m: 0.002,
                outer_radius_m: 0.01,
                length_m: 0.0,
                layers: 20,
                turns_per_layer: 1,
            },
            0.02,
        ),
        (
            "stack of 9 rectangles",
            CoilShape::RectangularWinding {
                inner_width_m: 0.02,
                inner_height_m: 0.02,
                depth_m: 0.0,
                length_m: 0.00675,
                layers: 1,
                turns_per_layer: 9,
                width_axis: u,
            },
            0.02,
        ),
        (
            "rectangular 4 × 25",
            CoilShape::RectangularWinding {
                inner_width_m: 0.016,
                inner_height_m: 0.01,
                depth_m: 0.002,
                length_m: 0.012,
                layers: 4,
                turns_per_layer: 25,
                width_axis: u,
            },
            0.02,
        ),
        (
            "solenoid 100 × 100",
            CoilShape::CircularWinding {
                inner_radius_m: 0.005,
                outer_radius_m: 0.01,
                length_m: 0.015,
                layers: 100,
                turns_per_layer: 100,
            },
            0.02,
        ),
    ]
}

#[test]
fn issue11_winding_field_is_the_sum_of_its_turns_to_1e9_from_2_to_100_sizes() {
    let n = Vector3::new(0.2, -0.3, 0.9).normalize();
    let directions = [
        n,
        n.cross(&Vector3::x()).normalize(),
        Vector3::new(1.0, 1.0, 1.0).normalize(),
        Vector3::new(-0.7, 0.1, 0.3).normalize(),
        (n + n.cross(&Vector3::z()).normalize() * 0.5).normalize(),
    ];
    for (name, shape, size_m) in windings() {
        let coil = Coil::new(2, n, Vector3::new(1e-3, 0.0, -2e-3), shape).unwrap();
        let mut worst = 0.0f64;
        for k in 0..=20 {
            // 2 to 100 sizes, logarithmically.
            let sizes = 2.0 * 50f64.powf(k as f64 / 20.0);
            for u in directions {
                let d = u * (sizes * size_m);
                let b = coil.field(&(d + coil.centre_m())).unwrap();
                let e = explicit(coil.shape(), coil.axis(), &d);
                worst = worst.max((b - e).norm() / e.norm());
            }
        }
        println!("{name}: worst relative difference from the explicit sum {worst:.2e}");
        assert!(worst < 1e-9, "{name}: {worst:e}");
    }
}

#[test]
fn issue11_winding_far_field_is_the_dipole_of_its_area_turns() {
    let n = Vector3::new(0.0, 0.6, 0.8);
    for (name, shape, size_m) in windings() {
        let coil = Coil::new(1, n, Vector3::zeros(), shape).unwrap();
        let d = Vector3::new(0.3, -0.5, 0.8).normalize();
        let diff = |r: f64| {
            let dip = dipole_field(coil.axis(), &(d * r)).unwrap();
            (coil.field(&(d * r)).unwrap() - dip).norm() / dip.norm()
        };
        let (d10, d100) = (diff(100.0 * size_m), diff(1000.0 * size_m));
        println!("{name}: relative winding − dipole {d10:.2e} at 100 sizes, {d100:.2e} at 1000");
        assert!(d10 < 1e-3 && d100 < 1e-5, "{name}");
        // The leading correction is the octupole: (size/r)².
        assert!((d10 / d100 - 100.0).abs() < 1.0, "{name}: {}", d10 / d100);
        // Area-turns: the sum of every turn's area (the moment per unit current).
        let sum = explicit_area(&shape);
        let at = coil.area_turns_m2().unwrap();
        assert!(((at - sum) / sum).abs() < 1e-12, "{name}: {at} vs {sum}");
    }
}

fn explicit_area(shape: &CoilShape) -> f64 {
    match *shape {
        CoilShape::CircularWinding {
            inner_radius_m,
            outer_radius_m,
            layers,
            turns_per_layer,
            ..
        } => cells(layers)
            .map(|tl| {
                let a = 0.5 * (inner_radius_m + outer_radius_m)
                    + tl * (outer_radius_m - inner_radius_m);
                std::f64::consts::PI * a * a * turns_per_layer as f64
            })
            .sum(),
        CoilShape::RectangularWinding {
            inner_width_m,
            inner_height_m,
            depth_m,
            layers,
            turns_per_layer,
            ..
        } => (0..layers)
            .map(|i| {
                let grow = 2.0 * (i as f64 + 0.5) * depth_m / layers as f64;
                (inner_width_m + grow) * (inner_height_m + grow) * turns_per_layer as f64
            })
            .sum(),
        _ => unreachable!(),
    }
}

/// A winding of one turn and one layer is its loop, bit for bit up to rounding.
#[test]
fn issue11_single_turn_windings_are_the_loop_and_the_rectangle() {
    let n = Vector3::new(0.0, 0.0, 1.0);
    let u = Vector3::new(1.0, 0.0, 0.0);
    let circle = Coil::new(2, n, Vector3::zeros(), CoilShape::Circle { radius_m: 0.01 }).unwrap();
    let w1 = Coil::new(
        2,
        n,
        Vector3::zeros(),
        CoilShape::CircularWinding {
            inner_radius_m: 0.01,
            outer_radius_m: 0.01,
            length_m: 0.0,
            layers: 1,
            turns_per_layer: 1,
        },
    )
    .unwrap();
    let rect = Coil::new(
        2,
        n,
        Vector3::zeros(),
        CoilShape::Rectangle {
            width_m: 0.02,
            height_m: 0.01,
            width_axis: u,
        },
    )
    .unwrap();
    let w2 = Coil::new(
        2,
        n,
        Vector3::zeros(),
        CoilShape::RectangularWinding {
            inner_width_m: 0.02,
            inner_height_m: 0.01,
            depth_m: 0.0,
            length_m: 0.001,
            layers: 1,
            turns_per_layer: 1,
            width_axis: u,
        },
    )
    .unwrap();
    for x in [
        Vector3::new(0.03, 0.01, 0.02),
        Vector3::new(0.0, 0.0, 0.005),
        Vector3::new(-0.2, 0.1, 0.0),
    ] {
        let (a, b) = (circle.field(&x).unwrap(), w1.field(&x).unwrap());
        assert!((a - b).norm() <= 1e-15 * a.norm(), "{a} {b}");
        let (a, b) = (rect.field(&x).unwrap(), w2.field(&x).unwrap());
        assert!((a - b).norm() <= 1e-15 * a.norm(), "{a} {b}");
    }
    // A receiver winding of one turn is the loop receiver.
    let g = GainMatrix::paper_experiment();
    let tx = [0, 1, 2].map(Coil::ideal);
    let p = pose(0.1, 20.0, 70.0, 10.0, 20.0, 30.0);
    let on = |c: &Coil| {
        let rx = [0, 1, 2]
            .map(|i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), *c.shape()).unwrap());
        CoilModel::new(g, tx, rx).signals(&p).unwrap()
    };
    let (a, b) = (on(&circle), on(&w1));
    assert!((a - b).amax() <= 1e-14 * a.amax());
}

/// A receiver winding's signal is the area-weighted mean of its turns' fluxes: an
/// explicit sum of single-loop receivers (each with the loop receiver's quadrature),
/// weighted by their areas, agrees with the winding receiver to the quadrature's order.
#[test]
fn issue11_receiver_winding_is_the_area_weighted_mean_of_its_turns() {
    let g = GainMatrix::isotropic(1.0).unwrap();
    let tx = [0, 1, 2].map(|i| {
        Coil::new(
            i,
            *Coil::ideal(i).axis(),
            Vector3::zeros(),
            CoilShape::Circle { radius_m: 0.01 },
        )
        .unwrap()
    });
    let (inner, outer, length, layers, turns) = (0.002, 0.004, 0.006, 3u32, 4u32);
    let winding = CoilShape::CircularWinding {
        inner_radius_m: inner,
        outer_radius_m: outer,
        length_m: length,
        layers,
        turns_per_layer: turns,
    };
    let rx =
        [0, 1, 2].map(|i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), winding).unwrap());
    let model = CoilModel::new(g, tx, rx);
    for p in [
        pose(0.06, 30.0, 60.0, 10.0, 20.0, 30.0),
        pose(0.2, -50.0, 100.0, 150.0, -70.0, 5.0),
    ] {
        let s = model.signals(&p).unwrap();
        let mut sum = emtrack_core::nalgebra::Matrix3::zeros();
        let mut area = 0.0;
        for tl in cells(layers) {
            let a = 0.5 * (inner + outer) + tl * (outer - inner);
            for tt in cells(turns) {
                let rx = [0, 1, 2].map(|i| {
                    let axis = *Coil::ideal(i).axis();
                    Coil::new(
                        i,
                        axis,
                        axis * (tt * length),
                        CoilShape::Circle { radius_m: a },
                    )
                    .unwrap()
                });
                sum += CoilModel::new(g, tx, rx).signals(&p).unwrap() * (a * a);
                area += a * a;
            }
        }
        let e = (s - sum / area).amax() / s.amax();
        println!(
            "receiver winding vs its 12 loops at {:.2} m: {e:.1e}",
            p.position_m.norm()
        );
        assert!(e < 1e-12, "{e}");
    }
}

/// The issue's figure: a transmitter of stacks of nine 20 mm × 20 mm rectangles 0.75 mm
/// apart, tracked with (i) one nominal 20 mm rectangle, (ii) the rectangle of equal
/// second moment, (iii) the stack as a `rectangular-winding`.
#[test]
fn issue11_stack_of_nine_rectangles_tracked_with_three_models() {
    let (side, pitch, count) = (0.02, 0.00075, 9u32);
    let stack = CoilShape::RectangularWinding {
        inner_width_m: side,
        inner_height_m: side,
        depth_m: 0.0,
        length_m: pitch * count as f64,
        layers: 1,
        turns_per_layer: count,
        width_axis: Vector3::zeros(),
    };
    // Equal second moment: the octupole of a C4-symmetric planar loop is set by
    // ⟨ρ²⟩ over its area (w²/6 for a square); shifting a turn by z along the axis adds
    // −2z² to it, so a stack equals one square of side √(w² − 12⟨z²⟩).
    let mean_z2 = cells(count)
        .map(|t| (t * pitch * count as f64).powi(2))
        .sum::<f64>()
        / count as f64;
    let side_eq = (side * side - 12.0 * mean_z2).sqrt();
    let rect = |w: f64| CoilShape::Rectangle {
        width_m: w,
        height_m: w,
        width_axis: Vector3::zeros(),
    };
    let trio = |shape: CoilShape| {
        let tx = [0, 1, 2]
            .map(|i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), shape).unwrap());
        CoilModel::new(
            GainMatrix::paper_experiment(),
            tx,
            [0, 1, 2].map(Coil::ideal),
        )
    };
    let truth_model = trio(stack);
    // The far-field check of the equivalence: stack − equal-moment rectangle falls as
    // (size/r)⁴, stack − nominal as (size/r)².
    let (st, eq, nom) = (
        truth_model.transmitter()[2],
        trio(rect(side_eq)).transmitter()[2],
        trio(rect(side)).transmitter()[2],
    );
    let d = Vector3::new(0.3, -0.5, 0.8).normalize();
    let rel = |c: &Coil, r: f64| {
        (c.field(&(d * r)).unwrap() - st.field(&(d * r)).unwrap()).norm()
            / st.field(&(d * r)).unwrap().norm()
    };
    assert!((rel(&nom, 0.1) / rel(&nom, 1.0) - 100.0).abs() < 2.0);
    let ratio = rel(&eq, 0.1) / rel(&eq, 1.0);
    assert!((ratio - 1e4).abs() < 300.0, "{ratio}");

    let mut poses = Vec::new();
    for x in [0.08, 0.12, 0.16, 0.2] {
        for y in [-0.06, 0.0, 0.06] {
            for z in [-0.06, 0.0, 0.06] {
                for (k, e) in [(10.0, 20.0, 30.0), (-40.0, 60.0, 120.0)]
                    .iter()
                    .enumerate()
                {
                    let att = EulerAngles::from_degrees(e.0 + 7.0 * k as f64, e.1, e.2);
                    let p = Pose::from_spherical_euler(
                        SphericalPosition::from_cartesian(&Vector3::new(x, y, z)),
                        att,
                    );
                    poses.push(p);
                }
            }
        }
    }
    let mut report = Vec::new();
    for (name, model) in [
        ("(i) nominal 20 mm rectangle", trio(rect(side))),
        ("(ii) equal-second-moment rectangle", trio(rect(side_eq))),
        ("(iii) rectangular-winding of 9 turns", truth_model),
    ] {
        let mut sum2 = 0.0;
        let mut worst = 0.0f64;
        for truth in &poses {
            let s = truth_model.signals(truth).unwrap();
            let r = Refine::default()
                .solve_model(&s, &model, model.gains(), &Hemisphere::PLUS_X)
                .unwrap();
            let e = (r.pose.position_m - truth.position_m).norm();
            sum2 += e * e;
            worst = worst.max(e);
        }
        let rms = (sum2 / poses.len() as f64).sqrt();
        println!(
            "{name}: position RMS {:.3e} mm, worst {:.3e} mm over {} poses",
            rms * 1e3,
            worst * 1e3,
            poses.len()
        );
        report.push(rms);
    }
    println!("equal-second-moment side {:.4} mm", side_eq * 1e3);
    assert!(report[0] > 20.0 * report[1], "{report:?}");
    assert!(report[1] > 1e3 * report[2], "{report:?}");
    assert!(report[2] < 1e-9, "{report:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn winding_never_panics(
        v in prop::array::uniform6(prop_oneof![
            any::<f64>(),
            -1.0f64..1.0,
            1e-6f64..0.05,
            Just(0.0),
        ]),
        layers in prop_oneof![any::<u32>(), 0u32..5, 1u32..200],
        turns in prop_oneof![any::<u32>(), 0u32..5, 1u32..200],
        rectangular in any::<bool>(),
        receiver in any::<bool>(),
    ) {
        let shape = if rectangular {
            CoilShape::RectangularWinding {
                inner_width_m: v[0],
                inner_height_m: v[1],
                depth_m: v[2],
                length_m: v[3],
                layers,
                turns_per_layer: turns,
                width_axis: Vector3::new(v[4], v[5], 1.0),
            }
        } else {
            CoilShape::CircularWinding {
                inner_radius_m: v[0],
                outer_radius_m: v[0] + v[1],
                length_m: v[3],
                layers,
                turns_per_layer: turns,
            }
        };
        if let Ok(c) = Coil::new(0, Vector3::new(1.0, v[4], 0.0), Vector3::zeros(), shape) {
            for x in [Vector3::new(v[4], v[5], v[2]), Vector3::new(0.1, 0.0, 0.0), Vector3::zeros()] {
                if let Some(b) = c.field(&x) {
                    prop_assert!(b.iter().all(|v| v.is_finite()));
                }
            }
            let _ = c.area_turns_m2();
            let tx = [0, 1, 2].map(Coil::ideal);
            let rx = [0, 1, 2].map(|i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), shape).unwrap());
            let g = GainMatrix::paper_experiment();
            let m = if receiver { CoilModel::new(g, tx, rx) } else {
                CoilModel::new(g, rx, [0, 1, 2].map(Coil::ideal))
            };
            if let Some(s) = m.signals(&pose(0.3, 20.0, 70.0, 1.0, 2.0, 3.0)) {
                prop_assert!(s.iter().all(|v| v.is_finite()));
            }
        }
    }
}

/// Cost of one characterized model evaluation (`CoilModel::signals`) per transmitter
/// shape, point receivers, at 0.1–0.3 m. A timed loop; run in release:
/// `cargo test --release -p emtrack-core --test core windings::cost -- --ignored --nocapture`.
#[test]
#[ignore = "timing; run in release"]
fn issue11_cost_of_a_model_evaluation_per_shape() {
    let u = Vector3::zeros();
    let shapes = [
        ("circle r 5 mm", CoilShape::Circle { radius_m: 0.005 }),
        (
            "rectangle 20 mm",
            CoilShape::Rectangle {
                width_m: 0.02,
                height_m: 0.02,
                width_axis: u,
            },
        ),
        (
            "rectangular-winding 1 × 9 (stack of nine)",
            CoilShape::RectangularWinding {
                inner_width_m: 0.02,
                inner_height_m: 0.02,
                depth_m: 0.0,
                length_m: 0.00675,
                layers: 1,
                turns_per_layer: 9,
                width_axis: u,
            },
        ),
        (
            "circular-winding 3 × 9",
            CoilShape::CircularWinding {
                inner_radius_m: 0.004,
                outer_radius_m: 0.006,
                length_m: 0.008,
                layers: 3,
                turns_per_layer: 9,
            },
        ),
        (
            "circular-winding 100 × 100",
            CoilShape::CircularWinding {
                inner_radius_m: 0.005,
                outer_radius_m: 0.01,
                length_m: 0.015,
                layers: 100,
                turns_per_layer: 100,
            },
        ),
    ];
    let poses: Vec<Pose> = (0..64)
        .map(|k| {
            pose(
                0.1 + 0.2 * (k as f64 / 63.0),
                10.0 + k as f64,
                40.0 + 2.0 * k as f64,
                5.0,
                6.0,
                7.0,
            )
        })
        .collect();
    let g = GainMatrix::paper_experiment();
    for (receiver, label) in [(false, "transmitter"), (true, "transmitter and receiver")] {
        for (name, shape) in shapes {
            let coils = [0, 1, 2]
                .map(|i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), shape).unwrap());
            let rx = if receiver {
                coils
            } else {
                [0, 1, 2].map(Coil::ideal)
            };
            let model = CoilModel::new(g, coils, rx);
            let reps = if receiver { 20 } else { 400 };
            let start = std::time::Instant::now();
            let mut acc = 0.0;
            for _ in 0..reps {
                for p in &poses {
                    acc += model.signals(p).unwrap()[(0, 0)];
                }
            }
            let per = start.elapsed().as_secs_f64() / (reps * poses.len()) as f64;
            println!(
                "{label} {name}: {:.2} µs per model evaluation ({acc:.1e})",
                per * 1e6
            );
        }
    }
}
