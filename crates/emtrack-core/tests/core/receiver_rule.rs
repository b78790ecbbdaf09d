//! Issue 13: the axial receiver rule against a high-order area rule.

use emtrack_core::{
    Coil, CoilShape,
    nalgebra::Vector3,
    receiver_rule::{AXIAL_TOL, axial_rule},
};

/// Gauss–Legendre nodes and weights on [0, 1] (Golub–Welsch by Newton on P_n).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    (0..n)
        .map(|i| {
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            let mut dp = 0.0;
            for _ in 0..100 {
                let (mut p0, mut p1) = (1.0, x);
                for k in 2..=n {
                    let kf = k as f64;
                    let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
                    p0 = p1;
                    p1 = p2;
                }
                dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
                let dx = p1 / dp;
                x -= dx;
                if dx.abs() < 1e-16 {
                    break;
                }
            }
            (0.5 * (1.0 - x), 1.0 / ((1.0 - x * x) * dp * dp))
        })
        .collect()
}

/// Mean of `g` over the disc of radius `b` about `c` normal to `a`: 16 nodes in ρ² × 48
/// angles (exact to degree 31 in ρ², 47 in angle).
fn disc_mean(g: &impl Fn(&Vector3<f64>) -> f64, c: &Vector3<f64>, a: &Vector3<f64>, b: f64) -> f64 {
    let u = a.cross(&Vector3::new(0.3, 0.7, -0.1)).normalize();
    let v = a.cross(&u);
    let mut sum = 0.0;
    for (s, w) in gauss_legendre(16) {
        for j in 0..48 {
            let phi = std::f64::consts::TAU * (j as f64 + 0.5) / 48.0;
            let x = c + (u * phi.cos() + v * phi.sin()) * (b * s.sqrt());
            sum += w / 48.0 * g(&x);
        }
    }
    sum
}

#[test]
fn issue13_axial_receiver_rule_meets_its_error_bound() {
    let axis = Vector3::new(1.0, 0.1, -0.05);
    let circle = CoilShape::Circle { radius_m: 0.005 };
    // The ILEMT start's transmitter: 4 cm squares.
    let square = CoilShape::Rectangle {
        width_m: 0.04,
        height_m: 0.04,
        width_axis: Vector3::new(0.0, 1.0, 0.0),
    };
    for shape in [circle, square] {
        check(&Coil::new(0, axis, Vector3::zeros(), shape).unwrap());
    }
}

/// The axial rule at a receiver of radius 5 mm over distances and directions from `tx`.
fn check(tx: &Coil) {
    let b = 0.005;
    let (mut worst_ratio, mut worst_used, mut used) = (0.0f64, 0.0f64, 0);
    let mut worst_area = 0.0f64;
    for k in 0..30 {
        let kf = k as f64;
        let dir = Vector3::new(
            (1.3 * kf).sin(),
            (0.7 * kf + 1.0).cos(),
            (2.1 * kf).sin() + 0.2,
        )
        .normalize();
        let axis = Vector3::new((0.4 * kf).cos(), (1.1 * kf).sin(), 0.5).normalize();
        for r in [
            0.04, 0.045, 0.048, 0.05, 0.055, 0.06, 0.07, 0.09, 0.12, 0.2, 0.5,
        ] {
            let c = dir * r;
            let g = |x: &Vector3<f64>| axis.dot(&tx.field(x).unwrap());
            let scale = tx.field(&c).unwrap().norm();
            let clearance = r - tx.extent_m();
            // Today's 4 × 8 area rule (receiver frame: the rule of a Circle coil).
            let mut area = 0.0;
            let u = axis.cross(&Vector3::new(0.3, 0.7, -0.1)).normalize();
            let v = axis.cross(&u);
            let gl = [
                (0.069_431_844_202_973_71, 0.173_927_422_568_726_93),
                (0.330_009_478_207_571_87, 0.326_072_577_431_273_07),
                (0.669_990_521_792_428_1, 0.326_072_577_431_273_07),
                (0.930_568_155_797_026_3, 0.173_927_422_568_726_93),
            ];
            for (s4, w4) in gl {
                for j in 0..8 {
                    let phi = std::f64::consts::TAU * (j as f64 + 0.5) / 8.0;
                    area +=
                        w4 / 8.0 * g(&(c + (u * phi.cos() + v * phi.sin()) * (b * f64::sqrt(s4))));
                }
            }
            let mut axial = 0.0;
            if !axial_rule(b, clearance, |t, w| axial += w * g(&(c + axis * t))) {
                assert!(b / clearance > 0.1216, "refused at t = {}", b / clearance);
                continue;
            }
            used += 1;
            let exact = disc_mean(&g, &c, &axis, b);
            let err = (axial - exact).abs() / scale;
            worst_area = worst_area.max((area - exact).abs() / scale);
            worst_used = worst_used.max(err);
            worst_ratio = worst_ratio.max(err / AXIAL_TOL);
        }
    }
    println!(
        "axial receiver rule, {:?}: {used} cases, worst relative error {worst_used:.2e} (bound {AXIAL_TOL:.0e}); the 4 × 8 area rule there {worst_area:.2e}",
        tx.shape()
    );
    assert!(worst_used <= AXIAL_TOL, "{worst_used}");
    let _ = worst_ratio;
}
