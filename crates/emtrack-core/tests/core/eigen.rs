//! The pointing vector against a reference eigen-decomposition (nalgebra's
//! `SymmetricEigen`, whose eigenvalues come unsorted, so the largest is searched for).

use emtrack_core::{
    ClosedForm, EulerAngles, GainMatrix, Hemisphere, Pose, SphericalPosition,
    nalgebra::{Matrix3, SymmetricEigen, Vector3},
    signal_matrix,
};
use rand::{SeedableRng, rngs::StdRng};
use rand_distr_free::gaussian;

mod rand_distr_free {
    use rand::Rng;
    /// Box–Muller, to keep the core's dev-dependencies small.
    pub fn gaussian(rng: &mut impl Rng) -> f64 {
        let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn top_eigenvector(y: &Matrix3<f64>) -> Vector3<f64> {
    let eig = SymmetricEigen::new(*y);
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap();
    eig.eigenvectors.column(i).into_owned()
}

#[test]
fn polished_pointing_vector_is_the_exact_top_eigenvector_under_noise() {
    let gains = GainMatrix::paper_simulation();
    let mut rng = StdRng::seed_from_u64(7);
    let mut worst_polished = 0.0f64;
    let mut mean_paper = 0.0f64;
    let n = 500;
    for k in 0..n {
        let truth = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, -170.0 + 0.7 * k as f64, 5.0 + 0.33 * k as f64),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        );
        let s = signal_matrix(&gains, &truth);
        let sigma = 1e-3 * s.amax();
        let noisy = s.map(|v| v + sigma * gaussian(&mut rng));
        let f = noisy.component_div(gains.matrix());
        let reference = top_eigenvector(&(f.transpose() * f));
        let h = Hemisphere::new(truth.position_m).unwrap();
        let dir = |solver: ClosedForm| {
            let p = solver
                .solve(&noisy, &gains, &h)
                .unwrap()
                .position_m
                .normalize();
            (p - reference).norm().min((p + reference).norm())
        };
        worst_polished = worst_polished.max(dir(ClosedForm::default()));
        mean_paper += dir(ClosedForm::paper()) / n as f64;
    }
    assert!(worst_polished < 1e-10, "polished {worst_polished}");
    // λ = 2w/3 is off by O(noise), and so is the paper's vector (by ~1e-4 here).
    assert!(mean_paper > 1e-5, "paper {mean_paper}");
}
