//! Paired-point rigid registration: the rotation and translation `lab_from_tracker` that
//! map points measured by the tracker onto the same points known in a lab (or image)
//! frame, in closed form.
//!
//! With the pairs `(a_i, b_i)` (tracker, lab) and their centroids `ā, b̄`, the
//! least-squares rotation `R = argmin Σ |R (a_i − ā) − (b_i − b̄)|²` comes from the SVD
//! of the cross-covariance `H = Σ (a_i − ā)(b_i − b̄)ᵀ = U Σ Vᵀ`:
//!
//! ```text
//! R = V · diag(1, 1, det(V Uᵀ)) · Uᵀ,    t = b̄ − R ā,
//! ```
//!
//! the diagonal fix keeping `R` a rotation (never a reflection) also for coplanar or
//! noisy points. The fiducial registration error of point `i` is `FRE_i = |R a_i + t −
//! b_i|`, and the overall FRE their RMS. With isotropic noise `σ` per axis on the points
//! of one set, `E[Σ FRE_i²] = σ² (3N − 6)` (the fit takes 6 of the `3N` degrees of
//! freedom), so the expected RMS is `σ √(3(N − 2)/N)` (with noise on both sets `σ²` is
//! the sum of their variances).
//!
//! The rotation is undetermined when the points lie on a line (or coincide): each set's
//! scatter `Σ (a_i − ā)(a_i − ā)ᵀ` must have a second eigenvalue of at least
//! [`MIN_OFF_LINE_RATIO`]² times its first.
//!
//! # Reference
//! S. Umeyama, "Least-squares estimation of transformation parameters between two point
//! patterns", IEEE TPAMI 13(4), 1991 (eq. 39–42, without scale); B. K. P. Horn, "Closed-form
//! solution of absolute orientation using unit quaternions", JOSA A 4(4), 1987; the FRE
//! expectation: J. M. Fitzpatrick, J. B. West, C. R. Maurer, "Predicting error in
//! rigid-body point-based registration", IEEE TMI 17(5), 1998, eq. 10.

use core::fmt;

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, SymmetricEigen, Translation3, UnitQuaternion, Vector3,
};

/// Smallest ratio of the rms distance of the points from their best line to their rms
/// extent along it (1 %): below it the points count as collinear.
pub const MIN_OFF_LINE_RATIO: f64 = 0.01;

/// Which point set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointSet {
    /// The tracker's points.
    Tracker,
    /// The lab's points.
    Lab,
}

impl fmt::Display for PointSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Tracker => "tracker",
            Self::Lab => "lab",
        })
    }
}

/// Why a registration was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RegistrationError {
    /// The two sets have different sizes.
    #[error("{tracker} tracker point(s) but {lab} lab point(s): the points pair by order")]
    CountMismatch {
        /// Tracker points.
        tracker: usize,
        /// Lab points.
        lab: usize,
    },
    /// Fewer than three pairs.
    #[error("{points} point pair(s): a rigid registration needs at least 3 (not on one line)")]
    TooFewPoints {
        /// Pairs given.
        points: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{set} point {index}: not finite")]
    NonFinite {
        /// The set.
        set: PointSet,
        /// 0-based index.
        index: usize,
    },
    /// Every point of a set is at the same place.
    #[error("the {set} points all coincide: the rotation is undetermined")]
    Coincident {
        /// The set.
        set: PointSet,
    },
    /// The points of a set lie on (or near) one line.
    #[error(
        "the {set} points are collinear: they lie within {:.3} mm (rms) of a line along which they spread {:.3} mm (rms), so the rotation about that line is undetermined; use at least 3 points not on one line",
        .off_line_m * 1e3,
        .along_m * 1e3
    )]
    Collinear {
        /// The set.
        set: PointSet,
        /// RMS distance from the best line, metres.
        off_line_m: f64,
        /// RMS extent along it, metres.
        along_m: f64,
    },
}

/// A paired-point registration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// The transform from the tracker frame to the lab frame: `b = R a + t`.
    pub lab_from_tracker: Isometry3<f64>,
    /// RMS of the fiducial registration errors, metres.
    pub fre_rms_m: f64,
    /// The largest of them, metres.
    pub fre_max_m: f64,
    /// 0-based index of the pair with the largest error.
    pub max_index: usize,
    /// Pairs used.
    pub points: usize,
}

impl Registration {
    /// The fiducial registration error `|R a + t − b|` of one pair, metres.
    pub fn fre_m(&self, tracker_m: &Vector3<f64>, lab_m: &Vector3<f64>) -> f64 {
        (self.lab_from_tracker * Point3::from(*tracker_m) - Point3::from(*lab_m)).norm()
    }
}

fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    points.iter().sum::<Vector3<f64>>() / points.len() as f64
}

/// Refuses a set whose points coincide or lie on one line.
fn check_spread(points: &[Vector3<f64>], set: PointSet) -> Result<(), RegistrationError> {
    let c = centroid(points);
    let scatter: Matrix3<f64> = points.iter().map(|p| (p - c) * (p - c).transpose()).sum();
    let mut ev = SymmetricEigen::new(scatter).eigenvalues;
    ev.as_mut_slice().sort_unstable_by(|a, b| b.total_cmp(a));
    let n = points.len() as f64;
    let along_m = libm::sqrt(ev[0].max(0.0) / n);
    let off_line_m = libm::sqrt(ev[1].max(0.0) / n);
    // Far below any tracker's resolution: the points are the same point.
    if !(along_m > 1e-12) {
        return Err(RegistrationError::Coincident { set });
    }
    if !(off_line_m >= MIN_OFF_LINE_RATIO * along_m) {
        return Err(RegistrationError::Collinear {
            set,
            off_line_m,
            along_m,
        });
    }
    Ok(())
}

/// The rigid transform `lab_from_tracker` that best maps `tracker_m[i]` onto `lab_m[i]`
/// (least squares, closed form; module docs), with the fiducial registration errors.
///
/// # Reference
/// Umeyama (1991), eq. 39–42; module docs.
pub fn register_points(
    tracker_m: &[Vector3<f64>],
    lab_m: &[Vector3<f64>],
) -> Result<Registration, RegistrationError> {
    if tracker_m.len() != lab_m.len() {
        return Err(RegistrationError::CountMismatch {
            tracker: tracker_m.len(),
            lab: lab_m.len(),
        });
    }
    let n = tracker_m.len();
    if n < 3 {
        return Err(RegistrationError::TooFewPoints { points: n });
    }
    for (set, points) in [(PointSet::Tracker, tracker_m), (PointSet::Lab, lab_m)] {
        if let Some(index) = points.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(RegistrationError::NonFinite { set, index });
        }
        check_spread(points, set)?;
    }
    let a_mean = centroid(tracker_m);
    let b_mean = centroid(lab_m);
    let h: Matrix3<f64> = tracker_m
        .iter()
        .zip(lab_m)
        .map(|(a, b)| (a - a_mean) * (b - b_mean).transpose())
        .sum();
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        unreachable!("svd(true, true) computes U and Vᵀ")
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = b_mean - rotation * a_mean;
    let mut reg = Registration {
        lab_from_tracker: Isometry3::from_parts(Translation3::from(t), rotation),
        fre_rms_m: 0.0,
        fre_max_m: 0.0,
        max_index: 0,
        points: n,
    };
    let mut sum_sq = 0.0;
    for (i, (a, b)) in tracker_m.iter().zip(lab_m).enumerate() {
        let e = reg.fre_m(a, b);
        sum_sq += e * e;
        if e > reg.fre_max_m {
            reg.fre_max_m = e;
            reg.max_index = i;
        }
    }
    reg.fre_rms_m = libm::sqrt(sum_sq / n as f64);
    Ok(reg)
}
