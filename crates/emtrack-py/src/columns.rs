//! Solved records as columns: one flat array per field, record `i` at `[k·i, k·i + k)`,
//! the layout numpy arrays of shape `(N, k)` share without a copy. A record that could
//! not be solved has NaN in every numeric column, `error_mask[i] = true` and its
//! message (the CLI's `"error"`, [`emtrack_core::SolveError`]'s text) in `errors`, the
//! only per-record allocation, for failed records only.
//!
//! The columns are written once: they start as zeroed allocations (`calloc`, pages the
//! kernel maps on first write) and every record writes each of its values exactly
//! once. Only what the solver produces is stored (position, `Pᵀ`, its quaternion,
//! residual, distortion, the uncertainties of the refined method); the angles
//! (`R, α, β`, `ψ, θ, φ`) are functions of position and attitude that cost more than
//! the closed form itself (five `atan2`s), so [`angles`] computes them from the stored
//! columns when asked, the same f64 as the command line's `PoseFields`.

use emtrack_core::nalgebra::{Matrix3, Rotation3, Vector3};
use emtrack_core::{ColumnsError, EulerAngles, PoseColumns, SolveError, Solved, SphericalPosition};

/// Solved records, column by column (radians and metres, docs/reference.md §1).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SolveColumns {
    /// `[x, y, z]` per record, metres (`position_m`).
    pub position_m: Vec<f64>,
    /// The attitude `Pᵀ` as `[w, x, y, z]`, `w ≥ 0` (`quat_wxyz`).
    pub quat_wxyz: Vec<f64>,
    /// The attitude `Pᵀ` (sensor to transmitter frame), 3×3 row-major per record.
    pub attitude: Vec<f64>,
    /// `‖S − Ŝ‖/‖S‖`.
    pub residual: Vec<f64>,
    /// One-sigma position uncertainty `[x, y, z]`: the refined method only (empty
    /// otherwise, the command line writes no such key).
    pub position_std_m: Vec<f64>,
    /// One-sigma attitude uncertainty about the transmitter axes (as `position_std_m`).
    pub attitude_std_rad: Vec<f64>,
    /// The distortion indicator `√(χ²/3)` (NaN without one).
    pub distortion: Vec<f64>,
    /// Whether `distortion` exceeds the threshold.
    pub distorted: Vec<bool>,
    /// Whether the record has an error instead of a pose.
    pub error_mask: Vec<bool>,
    /// The error of each record that has one, `(index, message)`, in index order.
    pub errors: Vec<(usize, String)>,
}

impl SolveColumns {
    /// `n` records, to be set one by one (each exactly once); `with_std`: the
    /// uncertainty columns (the refined method).
    pub fn new(n: usize, with_std: bool) -> Self {
        // Zeroed: `calloc`, no pass over the memory before the records are written.
        let zero = |k: usize| vec![0.0; k * n];
        let std = |k: usize| if with_std { zero(k) } else { Vec::new() };
        Self {
            position_m: zero(3),
            quat_wxyz: zero(4),
            attitude: zero(9),
            residual: zero(1),
            position_std_m: std(3),
            attitude_std_rad: std(3),
            distortion: zero(1),
            distorted: vec![false; n],
            error_mask: vec![false; n],
            errors: Vec::new(),
        }
    }

    /// Records held.
    pub fn len(&self) -> usize {
        self.error_mask.len()
    }

    /// Whether there is no record.
    pub fn is_empty(&self) -> bool {
        self.error_mask.is_empty()
    }

    /// Mutable views of every column, to be split between threads.
    pub fn view(&mut self) -> ColumnsMut<'_> {
        let Self {
            position_m,
            quat_wxyz,
            attitude,
            residual,
            position_std_m,
            attitude_std_rad,
            distortion,
            distorted,
            error_mask,
            errors: _,
        } = self;
        ColumnsMut {
            columns: PoseColumns {
                position_m,
                quat_wxyz,
                attitude,
                residual,
                position_std_m,
                attitude_std_rad,
                distortion,
                distorted,
                error_mask,
            },
            errors: Vec::new(),
            offset: 0,
        }
    }
}

/// A window of records of a [`SolveColumns`], written by one thread: the core's
/// [`PoseColumns`] and the messages of the window's error records.
#[derive(Debug)]
pub struct ColumnsMut<'a> {
    /// The window's columns.
    pub columns: PoseColumns<'a>,
    /// Errors of this window, indices relative to the whole columns.
    pub errors: Vec<(usize, String)>,
    offset: usize,
}

impl<'a> ColumnsMut<'a> {
    /// All records of `columns` (the first at index 0), no error yet.
    pub fn new(columns: PoseColumns<'a>) -> Self {
        Self {
            columns,
            errors: Vec::new(),
            offset: 0,
        }
    }

    /// Records in the window.
    pub fn len(&self) -> usize {
        self.columns.error_mask.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.columns.error_mask.is_empty()
    }

    /// Index of the window's first record in the whole columns.
    pub fn offset(&self) -> usize {
        self.offset
    }

    /// The first `k` records and the rest (`k` past the window: an error).
    pub fn split_at(self, k: usize) -> Result<(ColumnsMut<'a>, ColumnsMut<'a>), ColumnsError> {
        let (a, b) = self.columns.split_at(k)?;
        Ok((
            ColumnsMut {
                columns: a,
                errors: Vec::new(),
                offset: self.offset,
            },
            ColumnsMut {
                columns: b,
                errors: Vec::new(),
                offset: self.offset + k,
            },
        ))
    }

    /// Record `i` of the window: the pose fields of `solved` (as the CLI's pose records
    /// compute them, `emtrack_io::pose_output::PoseFields`), or its error.
    #[inline]
    pub fn set(&mut self, i: usize, solved: &Result<Solved, SolveError>) {
        match solved {
            Ok(s) => self.set_solved(i, s),
            Err(e) => self.set_error(i, e.to_string()),
        }
    }

    /// Record `i` is an error with this message: NaN in every numeric column.
    pub fn set_error(&mut self, i: usize, message: String) {
        self.columns.set_error(i);
        self.errors.push((self.offset + i, message));
    }

    /// Record `i` is this solution.
    #[inline]
    pub fn set_solved(&mut self, i: usize, s: &Solved) {
        self.columns.set_solved(i, s);
    }
}

/// The angles of record `i` from its position and attitude `Pᵀ` (row-major):
/// `[R, α, β]` and `[ψ, θ, φ]`, the f64 the command line's pose records hold
/// ([`SphericalPosition::from_cartesian`], [`EulerAngles::from_sensor_from_transmitter`]);
/// NaN for a NaN record (an error).
///
/// # Reference
/// The paper, eq. 17 (the Euler angles of `P`).
pub fn angles(position_m: &[f64; 3], attitude: &[f64; 9]) -> ([f64; 3], [f64; 3]) {
    if position_m[0].is_nan() {
        return ([f64::NAN; 3], [f64::NAN; 3]);
    }
    let sph = SphericalPosition::from_cartesian(&Vector3::from(*position_m));
    // The stored row-major Pᵀ is P column-major: the same nine f64, no arithmetic.
    let p = Rotation3::from_matrix_unchecked(Matrix3::from_column_slice(attitude));
    let e = EulerAngles::from_sensor_from_transmitter(&p);
    (
        [sph.distance_m, sph.azimuth_rad, sph.elevation_rad],
        [e.yaw_rad, e.pitch_rad, e.roll_rad],
    )
}

/// [`angles`] of every record: `r_m`, `alpha_rad`, `beta_rad` (N) and `euler_rad`
/// (3N) into the given slices.
pub fn angles_into(
    position_m: &[f64],
    attitude: &[f64],
    r_alpha_beta: [&mut [f64]; 3],
    euler_rad: &mut [f64],
) {
    let [r, a, b] = r_alpha_beta;
    let records = position_m
        .chunks_exact(3)
        .zip(attitude.chunks_exact(9))
        .zip(euler_rad.chunks_exact_mut(3));
    for (i, ((p, m), e)) in records.enumerate() {
        let (sph, euler) = angles(
            p.try_into().expect("3 numbers"),
            m.try_into().expect("9 numbers"),
        );
        (r[i], a[i], b[i]) = (sph[0], sph[1], sph[2]);
        e.copy_from_slice(&euler);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::{Pose, SphericalPosition};

    /// The lazily computed angles are the f64 the command line's records hold.
    #[test]
    fn angles_of_the_stored_columns_equal_the_pose_fields() {
        let mut columns = SolveColumns::new(3, false);
        let mut view = columns.view();
        let poses: Vec<Pose> = (0..2)
            .map(|k| {
                Pose::from_spherical_euler(
                    SphericalPosition::from_degrees(0.3, -170.0 + 90.0 * k as f64, 33.0),
                    EulerAngles::from_degrees(10.0, -20.0 - k as f64, 170.0),
                )
            })
            .collect();
        for (i, pose) in poses.iter().enumerate() {
            view.set_solved(
                i,
                &Solved {
                    pose: *pose,
                    residual: 0.0,
                    uncertainty: None,
                    distortion: None,
                    distorted: false,
                },
            );
        }
        view.set_error(2, "no".into());
        let errors = view.errors;
        assert_eq!(errors, vec![(2, "no".to_string())]);
        let mut r = vec![0.0; 3];
        let (mut a, mut b, mut e) = (vec![0.0; 3], vec![0.0; 3], vec![0.0; 9]);
        angles_into(
            &columns.position_m,
            &columns.attitude,
            [&mut r, &mut a, &mut b],
            &mut e,
        );
        for (i, pose) in poses.iter().enumerate() {
            let (sph, euler) = (pose.spherical(), pose.euler());
            assert_eq!(r[i].to_bits(), sph.distance_m.to_bits());
            assert_eq!(a[i].to_bits(), sph.azimuth_rad.to_bits());
            assert_eq!(b[i].to_bits(), sph.elevation_rad.to_bits());
            assert_eq!(
                e[3 * i..3 * i + 3],
                [euler.yaw_rad, euler.pitch_rad, euler.roll_rad]
            );
            assert_eq!(columns.quat_wxyz[4 * i..4 * i + 4], pose.quat_wxyz());
        }
        assert!(r[2].is_nan() && e[6..].iter().all(|v| v.is_nan()));
        assert!(columns.error_mask[2] && !columns.error_mask[0]);
        assert!(columns.position_std_m.is_empty());
    }
}
