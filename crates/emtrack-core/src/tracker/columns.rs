//! Solved records written as columns: one flat slice per field, record `i` at
//! `[k·i, k·i + k)` (the layout of a numpy array of shape `(N, k)`), so that a batch
//! is solved straight into its output without a per-record struct
//! ([`Tracker::solve_batch_columns`](super::Tracker::solve_batch_columns)).
//!
//! A record that could not be solved has NaN in every numeric column and
//! `error_mask[i] = true`; its [`SolveError`](crate::SolveError) goes to the caller.

use super::Solved;

/// Why output columns do not fit a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ColumnsError {
    /// A column's length is not its width times the records.
    #[error("output column {column}: {len} numbers, {expected} expected for {records} records")]
    Length {
        /// The column's name.
        column: &'static str,
        /// Its length.
        len: usize,
        /// Width × records.
        expected: usize,
        /// Records (the length of `error_mask`).
        records: usize,
    },
    /// The columns hold another number of records than the batch has matrices.
    #[error("output columns hold {records} records for {inputs} signal matrices")]
    Records {
        /// Records of the columns.
        records: usize,
        /// Matrices of the batch.
        inputs: usize,
    },
    /// A split or window reaches past the records held.
    #[error("records {start}..{end} asked of output columns holding {records}")]
    Range {
        /// First record asked.
        start: usize,
        /// One past the last record asked.
        end: usize,
        /// Records held.
        records: usize,
    },
}

/// Mutable output columns of solved records (radians and metres, docs/reference.md §1).
#[derive(Debug)]
pub struct PoseColumns<'a> {
    /// `[x, y, z]` per record, metres.
    pub position_m: &'a mut [f64],
    /// The attitude `Pᵀ` as `[w, x, y, z]`, `w ≥ 0` ([`crate::Pose::quat_wxyz`]).
    pub quat_wxyz: &'a mut [f64],
    /// The attitude `Pᵀ` (sensor to transmitter frame), 3×3 row-major per record.
    pub attitude: &'a mut [f64],
    /// `‖S − Ŝ‖/‖S‖`.
    pub residual: &'a mut [f64],
    /// One-sigma position uncertainty `[x, y, z]` (NaN without one); empty: not stored.
    pub position_std_m: &'a mut [f64],
    /// One-sigma attitude uncertainty about the transmitter axes; empty with
    /// `position_std_m`.
    pub attitude_std_rad: &'a mut [f64],
    /// The distortion indicator `√(χ²/3)` (NaN without one).
    pub distortion: &'a mut [f64],
    /// Whether `distortion` exceeds the threshold.
    pub distorted: &'a mut [bool],
    /// Whether the record has an error instead of a pose.
    pub error_mask: &'a mut [bool],
}

impl<'a> PoseColumns<'a> {
    /// Records held (the length of `error_mask`), once every column is checked to
    /// have its width times that many numbers (the uncertainties may be empty).
    pub fn records(&self) -> Result<usize, ColumnsError> {
        let n = self.error_mask.len();
        let with_std = !self.position_std_m.is_empty();
        let widths: [(&'static str, usize, usize); 8] = [
            ("position_m", self.position_m.len(), 3),
            ("quat_wxyz", self.quat_wxyz.len(), 4),
            ("attitude", self.attitude.len(), 9),
            ("residual", self.residual.len(), 1),
            ("position_std_m", self.position_std_m.len(), 3),
            (
                "attitude_std_rad",
                self.attitude_std_rad.len(),
                if with_std { 3 } else { 0 },
            ),
            ("distortion", self.distortion.len(), 1),
            ("distorted", self.distorted.len(), 1),
        ];
        for (column, len, width) in widths {
            let expected = width * n;
            if len != expected && !(column == "position_std_m" && len == 0) {
                return Err(ColumnsError::Length {
                    column,
                    len,
                    expected,
                    records: n,
                });
            }
        }
        Ok(n)
    }

    /// Whether the uncertainty columns are stored.
    pub fn with_std(&self) -> bool {
        !self.position_std_m.is_empty()
    }

    /// The first `k` records and the rest; `k` above [`Self::records`] (or columns of
    /// inconsistent lengths) is an error, not a panic.
    pub fn split_at(self, k: usize) -> Result<(PoseColumns<'a>, PoseColumns<'a>), ColumnsError> {
        let records = self.records()?;
        if k > records {
            return Err(ColumnsError::Range {
                start: 0,
                end: k,
                records,
            });
        }
        let with_std = self.with_std();
        let std_k = if with_std { 3 * k } else { 0 };
        let (pa, pb) = self.position_m.split_at_mut(3 * k);
        let (qa, qb) = self.quat_wxyz.split_at_mut(4 * k);
        let (aa, ab) = self.attitude.split_at_mut(9 * k);
        let (ra, rb) = self.residual.split_at_mut(k);
        let (sa, sb) = self.position_std_m.split_at_mut(std_k);
        let (ta, tb) = self.attitude_std_rad.split_at_mut(std_k);
        let (da, db) = self.distortion.split_at_mut(k);
        let (xa, xb) = self.distorted.split_at_mut(k);
        let (ea, eb) = self.error_mask.split_at_mut(k);
        Ok((
            PoseColumns {
                position_m: pa,
                quat_wxyz: qa,
                attitude: aa,
                residual: ra,
                position_std_m: sa,
                attitude_std_rad: ta,
                distortion: da,
                distorted: xa,
                error_mask: ea,
            },
            PoseColumns {
                position_m: pb,
                quat_wxyz: qb,
                attitude: ab,
                residual: rb,
                position_std_m: sb,
                attitude_std_rad: tb,
                distortion: db,
                distorted: xb,
                error_mask: eb,
            },
        ))
    }

    /// Records `[start, start + len)` as columns of their own (a reborrow). A window past the records held (or columns of inconsistent lengths) is an
    /// error, not a panic.
    pub fn window(&mut self, start: usize, len: usize) -> Result<PoseColumns<'_>, ColumnsError> {
        let records = self.records()?;
        let end = start.checked_add(len).filter(|&end| end <= records);
        let Some(end) = end else {
            return Err(ColumnsError::Range {
                start,
                end: start.saturating_add(len),
                records,
            });
        };
        let std = |k: usize| if self.position_std_m.is_empty() { 0 } else { k };
        let (s0, s1) = (std(3 * start), std(3 * end));
        Ok(PoseColumns {
            position_m: &mut self.position_m[3 * start..3 * end],
            quat_wxyz: &mut self.quat_wxyz[4 * start..4 * end],
            attitude: &mut self.attitude[9 * start..9 * end],
            residual: &mut self.residual[start..end],
            position_std_m: &mut self.position_std_m[s0..s1],
            attitude_std_rad: &mut self.attitude_std_rad[s0..s1],
            distortion: &mut self.distortion[start..end],
            distorted: &mut self.distorted[start..end],
            error_mask: &mut self.error_mask[start..end],
        })
    }

    #[inline(always)]
    fn put<const W: usize>(column: &mut [f64], i: usize, values: &[f64; W]) {
        column[W * i..W * (i + 1)].copy_from_slice(values);
    }

    /// Record `i` is an error: NaN in every numeric column, `error_mask` set.
    pub fn set_error(&mut self, i: usize) {
        let nan = f64::NAN;
        Self::put(self.position_m, i, &[nan; 3]);
        Self::put(self.quat_wxyz, i, &[nan; 4]);
        Self::put(self.attitude, i, &[nan; 9]);
        Self::put(self.residual, i, &[nan]);
        Self::put(self.distortion, i, &[nan]);
        if self.with_std() {
            Self::put(self.position_std_m, i, &[nan; 3]);
            Self::put(self.attitude_std_rad, i, &[nan; 3]);
        }
        self.distorted[i] = false;
        self.error_mask[i] = true;
    }

    /// Record `i` is this solution: the pose fields as the command line's records
    /// compute them (`emtrack_io::pose_output::PoseFields`).
    #[inline]
    pub fn set_solved(&mut self, i: usize, s: &Solved) {
        let pose = &s.pose;
        let p = pose.position_m;
        Self::put(self.position_m, i, &[p.x, p.y, p.z]);
        Self::put(self.quat_wxyz, i, &pose.quat_wxyz());
        // Pᵀ row-major: row r of Pᵀ is column r of P, and nalgebra stores P column-major.
        let m = pose.sensor_from_transmitter.matrix();
        let column_major: [f64; 9] = core::array::from_fn(|k| m[(k % 3, k / 3)]);
        Self::put(self.attitude, i, &column_major);
        Self::put(self.residual, i, &[s.residual]);
        if self.with_std() {
            let nan = [f64::NAN; 3];
            let (ps, at) = match &s.uncertainty {
                Some(u) => (u.position_std_m, u.attitude_std_rad),
                None => (nan, nan),
            };
            Self::put(self.position_std_m, i, &ps);
            Self::put(self.attitude_std_rad, i, &at);
        }
        Self::put(self.distortion, i, &[s.distortion.unwrap_or(f64::NAN)]);
        self.distorted[i] = s.distorted;
        self.error_mask[i] = false;
    }

    /// The pose of record `i` as stored (exactly: the columns hold its f64).
    pub fn pose(&self, i: usize) -> crate::Pose {
        let p = &self.position_m[3 * i..3 * i + 3];
        let m = &self.attitude[9 * i..9 * i + 9];
        crate::Pose::new(
            nalgebra::Vector3::new(p[0], p[1], p[2]),
            // The stored row-major Pᵀ is P column-major.
            nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_column_slice(m)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;
    use std::vec;
    use std::vec::Vec;

    /// Owned storage for `n` records (`with_std`: the uncertainty columns).
    struct Store {
        f: [Vec<f64>; 7],
        b: [Vec<bool>; 2],
    }

    impl Store {
        fn new(n: usize, with_std: bool) -> Self {
            let s = if with_std { 3 * n } else { 0 };
            Self {
                f: [
                    vec![0.0; 3 * n],
                    vec![0.0; 4 * n],
                    vec![0.0; 9 * n],
                    vec![0.0; n],
                    vec![0.0; s],
                    vec![0.0; s],
                    vec![0.0; n],
                ],
                b: [vec![false; n], vec![false; n]],
            }
        }

        fn columns(&mut self) -> PoseColumns<'_> {
            let [p, q, a, r, ps, at, d] = &mut self.f;
            let [x, e] = &mut self.b;
            PoseColumns {
                position_m: p,
                quat_wxyz: q,
                attitude: a,
                residual: r,
                position_std_m: ps,
                attitude_std_rad: at,
                distortion: d,
                distorted: x,
                error_mask: e,
            }
        }
    }

    /// Out-of-range splits and windows were slice-index panics: now errors naming the
    /// records asked and held.
    #[test]
    fn columns_split_at_and_window_out_of_range_are_errors_not_panics() {
        for with_std in [false, true] {
            let mut store = Store::new(5, with_std);
            let mut c = store.columns();
            assert_eq!(
                c.window(3, 3).err(),
                Some(ColumnsError::Range {
                    start: 3,
                    end: 6,
                    records: 5
                })
            );
            assert!(matches!(
                c.window(usize::MAX, 2),
                Err(ColumnsError::Range { records: 5, .. })
            ));
            let mut w = c.window(1, 4).expect("in range");
            assert_eq!(w.records(), Ok(4));
            w.set_error(3);
            assert!(store.b[1][4], "window record 3 is record 4");
            let c = store.columns();
            let e = c.split_at(6).expect_err("past the end");
            assert_eq!(
                e,
                ColumnsError::Range {
                    start: 0,
                    end: 6,
                    records: 5
                }
            );
            assert!(e.to_string().contains("0..6") && e.to_string().contains('5'));
            let (a, b) = store.columns().split_at(5).expect("all and none");
            assert_eq!((a.records(), b.records()), (Ok(5), Ok(0)));
            assert_eq!(a.with_std(), with_std);
        }
        // Columns of inconsistent lengths: the length error, not a panic.
        let mut store = Store::new(4, false);
        store.f[0].truncate(5);
        assert!(matches!(
            store.columns().split_at(2),
            Err(ColumnsError::Length {
                column: "position_m",
                ..
            })
        ));
        assert!(matches!(
            store.columns().window(0, 1),
            Err(ColumnsError::Length { .. })
        ));
    }
}
