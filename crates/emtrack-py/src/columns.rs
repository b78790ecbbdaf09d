//! Solved records as columns: one flat array per field, record `i` at `[k·i, k·i + k)`,
//! the layout numpy arrays of shape `(N, k)` share without a copy. A record that could
//! not be solved has NaN in every numeric column, `error_mask[i] = true` and its
//! message (the CLI's `"error"`, [`emtrack_core::SolveError`]'s text).

use emtrack_core::{SolveError, Solved};

/// Solved records, column by column (radians and metres, docs/reference.md §1).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SolveColumns {
    /// `[x, y, z]` per record, metres (`position_m`).
    pub position_m: Vec<f64>,
    /// The attitude `Pᵀ` as `[w, x, y, z]`, `w ≥ 0` (`quat_wxyz`).
    pub quat_wxyz: Vec<f64>,
    /// The attitude `Pᵀ` (sensor to transmitter frame), 3×3 row-major per record.
    pub attitude: Vec<f64>,
    /// Distance `R`, metres.
    pub r_m: Vec<f64>,
    /// Azimuth `α ∈ (−π, π]`, radians.
    pub alpha_rad: Vec<f64>,
    /// Elevation `β ∈ [0, π]`, radians.
    pub beta_rad: Vec<f64>,
    /// `[ψ, θ, φ]` (yaw, pitch, roll of `P`, eq. 17), radians.
    pub euler_rad: Vec<f64>,
    /// `‖S − Ŝ‖/‖S‖`.
    pub residual: Vec<f64>,
    /// One-sigma position uncertainty `[x, y, z]` (refined method; NaN otherwise).
    pub position_std_m: Vec<f64>,
    /// One-sigma attitude uncertainty about the transmitter axes (refined; NaN otherwise).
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

/// Field widths, in the order of [`SolveColumns`]'s numeric fields.
const WIDTHS: [usize; 11] = [3, 4, 9, 1, 1, 1, 3, 1, 3, 3, 1];

impl SolveColumns {
    /// `n` records, every one an error until set.
    pub fn new(n: usize) -> Self {
        let nan = |k: usize| vec![f64::NAN; k * n];
        Self {
            position_m: nan(3),
            quat_wxyz: nan(4),
            attitude: nan(9),
            r_m: nan(1),
            alpha_rad: nan(1),
            beta_rad: nan(1),
            euler_rad: nan(3),
            residual: nan(1),
            position_std_m: nan(3),
            attitude_std_rad: nan(3),
            distortion: nan(1),
            distorted: vec![false; n],
            error_mask: vec![true; n],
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
            r_m,
            alpha_rad,
            beta_rad,
            euler_rad,
            residual,
            position_std_m,
            attitude_std_rad,
            distortion,
            distorted,
            error_mask,
            errors: _,
        } = self;
        ColumnsMut {
            f: [
                position_m,
                quat_wxyz,
                attitude,
                r_m,
                alpha_rad,
                beta_rad,
                euler_rad,
                residual,
                position_std_m,
                attitude_std_rad,
                distortion,
            ]
            .map(|v| v.as_mut_slice()),
            distorted,
            error_mask,
            errors: Vec::new(),
            offset: 0,
        }
    }

    /// Appends the records of `other` after these.
    pub fn append(&mut self, mut other: SolveColumns) {
        let n = self.len();
        self.position_m.append(&mut other.position_m);
        self.quat_wxyz.append(&mut other.quat_wxyz);
        self.attitude.append(&mut other.attitude);
        self.r_m.append(&mut other.r_m);
        self.alpha_rad.append(&mut other.alpha_rad);
        self.beta_rad.append(&mut other.beta_rad);
        self.euler_rad.append(&mut other.euler_rad);
        self.residual.append(&mut other.residual);
        self.position_std_m.append(&mut other.position_std_m);
        self.attitude_std_rad.append(&mut other.attitude_std_rad);
        self.distortion.append(&mut other.distortion);
        self.distorted.append(&mut other.distorted);
        self.error_mask.append(&mut other.error_mask);
        self.errors
            .extend(other.errors.into_iter().map(|(i, e)| (i + n, e)));
    }
}

/// A window of records of a [`SolveColumns`], written by one thread.
#[derive(Debug)]
pub struct ColumnsMut<'a> {
    f: [&'a mut [f64]; 11],
    distorted: &'a mut [bool],
    error_mask: &'a mut [bool],
    /// Errors of this window, indices relative to the whole columns.
    pub errors: Vec<(usize, String)>,
    offset: usize,
}

impl<'a> ColumnsMut<'a> {
    /// Records in the window.
    pub fn len(&self) -> usize {
        self.error_mask.len()
    }

    /// Whether the window is empty.
    pub fn is_empty(&self) -> bool {
        self.error_mask.is_empty()
    }

    /// The first `k` records and the rest.
    pub fn split_at(self, k: usize) -> (ColumnsMut<'a>, ColumnsMut<'a>) {
        let mut left: [&'a mut [f64]; 11] = Default::default();
        let mut right: [&'a mut [f64]; 11] = Default::default();
        for (j, column) in self.f.into_iter().enumerate() {
            let (a, b) = column.split_at_mut(k * WIDTHS[j]);
            left[j] = a;
            right[j] = b;
        }
        let (da, db) = self.distorted.split_at_mut(k);
        let (ea, eb) = self.error_mask.split_at_mut(k);
        (
            ColumnsMut {
                f: left,
                distorted: da,
                error_mask: ea,
                errors: Vec::new(),
                offset: self.offset,
            },
            ColumnsMut {
                f: right,
                distorted: db,
                error_mask: eb,
                errors: Vec::new(),
                offset: self.offset + k,
            },
        )
    }

    /// Record `i` of the window: the pose fields of `solved` (as the CLI's pose records
    /// compute them, `emtrack_io::pose_output::PoseFields`), or its error.
    pub fn set(&mut self, i: usize, solved: &Result<Solved, SolveError>) {
        match solved {
            Ok(s) => self.set_solved(i, s),
            Err(e) => self.set_error(i, e.to_string()),
        }
    }

    /// Record `i` is an error with this message.
    pub fn set_error(&mut self, i: usize, message: String) {
        self.error_mask[i] = true;
        self.errors.push((self.offset + i, message));
    }

    /// Record `i` is this solution.
    pub fn set_solved(&mut self, i: usize, s: &Solved) {
        let pose = &s.pose;
        let put = |column: &mut [f64], width: usize, values: &[f64]| {
            column[width * i..width * (i + 1)].copy_from_slice(values);
        };
        let p = pose.position_m;
        put(self.f[0], 3, &[p.x, p.y, p.z]);
        put(self.f[1], 4, &pose.quat_wxyz());
        // Pᵀ row-major: row r of Pᵀ is column r of P.
        let m = pose.sensor_from_transmitter.matrix();
        let att: [f64; 9] = core::array::from_fn(|k| m[(k % 3, k / 3)]);
        put(self.f[2], 9, &att);
        let sph = pose.spherical();
        put(self.f[3], 1, &[sph.distance_m]);
        put(self.f[4], 1, &[sph.azimuth_rad]);
        put(self.f[5], 1, &[sph.elevation_rad]);
        let e = pose.euler();
        put(self.f[6], 3, &[e.yaw_rad, e.pitch_rad, e.roll_rad]);
        put(self.f[7], 1, &[s.residual]);
        if let Some(u) = &s.uncertainty {
            put(self.f[8], 3, &u.position_std_m);
            put(self.f[9], 3, &u.attitude_std_rad);
        }
        if let Some(d) = s.distortion {
            put(self.f[10], 1, &[d]);
        }
        self.distorted[i] = s.distorted;
        self.error_mask[i] = false;
    }
}
