//! Characterized coils: per-coil gain, axis, centre and finite shape, and the forward
//! model of the six coils ([`CoilModel`]) that goes past the paper's concentric,
//! orthogonal point dipoles.
//!
//! Transmitter coil `t` has a unit axis `n_t` and a centre `c_t` in the transmitter
//! frame; receiver coil `r` has a unit axis `a_r` and a centre `d_r` in the sensor
//! frame. With the sensor at `p` and `P` the paper's orientation matrix,
//!
//! `S[r][t] = G[r][t] · ⟨(Pᵀ a_r) · f_t(p + Pᵀ(d_r + δ) − c_t)⟩_δ`,
//!
//! where `f_t` is transmitter coil `t`'s field per unit moment ([`crate::field`]) and
//! `⟨·⟩_δ` the mean over the receiver coil's area (the flux divided by the area;
//! one point for a point receiver). For `n_t = e_t`, `a_r = e_r`, `c_t = d_r = 0` and
//! point coils this is exactly the paper's `S = −G ∘ (P·M)/R³`.
//!
//! The receiver mean uses a fixed quadrature: for a circular coil, 4 Gauss–Legendre
//! nodes in `ρ²` (uniform in area) × 8 equally spaced angles, exact for polynomial
//! fields of degree ≤ 7 over the disc (error ~ (b/r)⁸ for a coil of radius `b` at
//! distance `r`: 4e-9 relative for a 5 mm coil at 5 cm); for a rectangle, 4 × 4
//! Gauss–Legendre nodes (exact to degree 7 in each direction).
//!
//! # Reference
//! The paper, eq. 1–6 (the special case); Jackson §5.5–5.6; Simpson et al. (NASA 2001)
//! for the loop.

use nalgebra::{Matrix3, Vector3};

use crate::field::{circular_loop_field, dipole_field, rectangular_loop_field};
use crate::{GainMatrix, Pose, signal_matrix};

/// Why a coil description was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CoilError {
    /// The axis is zero or not finite.
    #[error("axis of coil {index} must be a finite non-zero vector")]
    Axis {
        /// Coil 0, 1, 2 (x, y, z).
        index: usize,
    },
    /// The centre is not finite.
    #[error("centre of coil {index} must be finite")]
    Centre {
        /// Coil index.
        index: usize,
    },
    /// A size (radius, width, height) is not a finite positive number.
    #[error("size of coil {index} must be finite and positive")]
    Size {
        /// Coil index.
        index: usize,
    },
    /// A gain is not a finite non-zero number.
    #[error("gain of coil pair {row},{col} must be finite and non-zero")]
    Gain {
        /// Receiver axis.
        row: usize,
        /// Transmitter axis.
        col: usize,
    },
}

/// The shape of a coil.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoilShape {
    /// A point dipole (the paper's model).
    Point,
    /// A circular loop (any number of turns wound at one radius), radius in metres.
    Circle {
        /// Radius, metres.
        radius_m: f64,
    },
    /// A rectangular loop: `width_m` along the unit vector `width_axis` (perpendicular
    /// to the coil axis), `height_m` along `axis × width_axis`.
    Rectangle {
        /// Width, metres.
        width_m: f64,
        /// Height, metres.
        height_m: f64,
        /// Direction of the width (made perpendicular to the axis and unit).
        width_axis: Vector3<f64>,
    },
}

/// One coil: axis, centre, shape. Its gain lives in the model's gain matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coil {
    axis: Vector3<f64>,
    centre_m: Vector3<f64>,
    shape: CoilShape,
}

/// A unit vector perpendicular to `n` (unit), deterministic.
fn perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let i = n.iamin();
    let mut e = Vector3::zeros();
    e[i] = 1.0;
    let v = e - n * n.dot(&e);
    v / v.norm()
}

impl Coil {
    /// The ideal point coil along coordinate axis `index` (0, 1, 2), at the origin.
    pub fn ideal(index: usize) -> Self {
        let mut axis = Vector3::zeros();
        axis[index.min(2)] = 1.0;
        Self {
            axis,
            centre_m: Vector3::zeros(),
            shape: CoilShape::Point,
        }
    }

    /// A coil; the axis is normalized, a rectangle's width axis made perpendicular to it.
    /// `index` only names the coil in errors.
    pub fn new(
        index: usize,
        axis: Vector3<f64>,
        centre_m: Vector3<f64>,
        shape: CoilShape,
    ) -> Result<Self, CoilError> {
        let norm = axis.norm();
        if !(norm > 0.0 && norm.is_finite()) {
            return Err(CoilError::Axis { index });
        }
        let axis = axis / norm;
        if !centre_m.iter().all(|v| v.is_finite()) {
            return Err(CoilError::Centre { index });
        }
        let ok = |v: f64| v > 0.0 && v.is_finite();
        let shape = match shape {
            CoilShape::Point => CoilShape::Point,
            CoilShape::Circle { radius_m } if ok(radius_m) => CoilShape::Circle { radius_m },
            CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis,
            } if ok(width_m) && ok(height_m) => {
                let w = width_axis - axis * axis.dot(&width_axis);
                let wn = w.norm();
                let width_axis = if wn > 1e-9 * width_axis.norm() && wn.is_finite() {
                    w / wn
                } else {
                    perpendicular(&axis)
                };
                CoilShape::Rectangle {
                    width_m,
                    height_m,
                    width_axis,
                }
            }
            _ => return Err(CoilError::Size { index }),
        };
        Ok(Self {
            axis,
            centre_m,
            shape,
        })
    }

    /// Unit axis.
    pub fn axis(&self) -> &Vector3<f64> {
        &self.axis
    }
    /// Centre, metres.
    pub fn centre_m(&self) -> &Vector3<f64> {
        &self.centre_m
    }
    /// Shape.
    pub fn shape(&self) -> &CoilShape {
        &self.shape
    }

    /// This coil's field per unit moment at `x` (same frame as the coil). `None` on the
    /// coil itself.
    pub fn field(&self, x: &Vector3<f64>) -> Option<Vector3<f64>> {
        let d = x - self.centre_m;
        match self.shape {
            CoilShape::Point => dipole_field(&self.axis, &d),
            CoilShape::Circle { radius_m } => circular_loop_field(radius_m, &self.axis, &d),
            CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis,
            } => rectangular_loop_field(width_m, height_m, &self.axis, &width_axis, &d),
        }
    }

    /// The gain-free coupling `F[r][t]` of this transmitter coil to receiver coil `rx`
    /// at `pose` (one element of [`CoilModel::coupling`], bit for bit). `None` where a
    /// receiver point lies on this coil or the result is not finite.
    pub(crate) fn coupling_to(&self, rx: &Coil, pose: &Pose) -> Option<f64> {
        let pt = pose.sensor_from_transmitter.matrix().transpose();
        let axis_tx = pt * rx.axis;
        let mut f = 0.0;
        let mut ok = true;
        rx.quadrature(|offset, w| {
            if !ok {
                return;
            }
            match self.field(&(pose.position_m + pt * offset)) {
                Some(b) => f += w * axis_tx.dot(&b),
                None => ok = false,
            }
        });
        (ok && f.is_finite()).then_some(f)
    }

    fn is_ideal(&self, index: usize) -> bool {
        self.shape == CoilShape::Point
            && self.centre_m == Vector3::zeros()
            && self.axis == Coil::ideal(index).axis
    }

    /// The quadrature points (offsets from the centre, in the coil's frame) and weights
    /// (summing to 1) of the mean over the coil's area.
    fn quadrature(&self, mut f: impl FnMut(Vector3<f64>, f64)) {
        // 4-point Gauss–Legendre on [0, 1].
        const X: [f64; 4] = [
            0.069_431_844_202_973_71,
            0.330_009_478_207_571_87,
            0.669_990_521_792_428_1,
            0.930_568_155_797_026_3,
        ];
        const W: [f64; 4] = [
            0.173_927_422_568_726_93,
            0.326_072_577_431_273_07,
            0.326_072_577_431_273_07,
            0.173_927_422_568_726_93,
        ];
        match self.shape {
            CoilShape::Point => f(self.centre_m, 1.0),
            CoilShape::Circle { radius_m } => {
                let u = perpendicular(&self.axis);
                let v = self.axis.cross(&u);
                const N: usize = 8;
                for (s, w) in X.iter().zip(W) {
                    let rho = radius_m * libm::sqrt(*s);
                    for j in 0..N {
                        let phi = core::f64::consts::TAU * (j as f64 + 0.5) / N as f64;
                        let (sp, cp) = libm::sincos(phi);
                        f(self.centre_m + (u * cp + v * sp) * rho, w / N as f64);
                    }
                }
            }
            CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis,
            } => {
                let v = self.axis.cross(&width_axis);
                for (xi, wi) in X.iter().zip(W) {
                    for (yj, wj) in X.iter().zip(W) {
                        let off = width_axis * ((xi - 0.5) * width_m) + v * ((yj - 0.5) * height_m);
                        f(self.centre_m + off, wi * wj);
                    }
                }
            }
        }
    }
}

/// The characterized forward model of the six coils with their gain matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoilModel {
    gains: GainMatrix,
    transmitter: [Coil; 3],
    receiver: [Coil; 3],
    ideal: bool,
}

impl CoilModel {
    /// A model from its gains `G[r][t]` and coils (x, y, z each).
    pub fn new(gains: GainMatrix, transmitter: [Coil; 3], receiver: [Coil; 3]) -> Self {
        let ideal = (0..3).all(|i| transmitter[i].is_ideal(i) && receiver[i].is_ideal(i));
        Self {
            gains,
            transmitter,
            receiver,
            ideal,
        }
    }

    /// The paper's model: concentric, orthogonal point dipoles with gains `G`.
    pub fn ideal(gains: GainMatrix) -> Self {
        Self::new(
            gains,
            [0, 1, 2].map(Coil::ideal),
            [0, 1, 2].map(Coil::ideal),
        )
    }

    /// Gains `G[r][t]`.
    pub fn gains(&self) -> &GainMatrix {
        &self.gains
    }
    /// Transmitter coils x, y, z.
    pub fn transmitter(&self) -> &[Coil; 3] {
        &self.transmitter
    }
    /// Receiver coils x, y, z.
    pub fn receiver(&self) -> &[Coil; 3] {
        &self.receiver
    }
    /// Whether this is exactly the paper's model (then [`CoilModel::signals`] is
    /// [`signal_matrix`] and the analytic Jacobian is used).
    pub fn is_ideal(&self) -> bool {
        self.ideal
    }

    /// The same coils with other gains.
    pub fn with_gains(mut self, gains: GainMatrix) -> Self {
        self.gains = gains;
        self
    }

    /// The gain-free coupling `F[r][t]` (so that `S = G ∘ F`). `None` where a receiver
    /// point lies on a transmitter coil or the input is not finite.
    pub fn coupling(&self, pose: &Pose) -> Option<Matrix3<f64>> {
        let pt = pose.sensor_from_transmitter.matrix().transpose();
        let mut f = Matrix3::<f64>::zeros();
        for (r, rx) in self.receiver.iter().enumerate() {
            let axis_tx = pt * rx.axis;
            let mut ok = true;
            rx.quadrature(|offset, w| {
                if !ok {
                    return;
                }
                let x = pose.position_m + pt * offset;
                for (t, tx) in self.transmitter.iter().enumerate() {
                    match tx.field(&x) {
                        Some(b) => f[(r, t)] += w * axis_tx.dot(&b),
                        None => ok = false,
                    }
                }
            });
            if !ok {
                return None;
            }
        }
        f.iter().all(|v: &f64| v.is_finite()).then_some(f)
    }

    /// The model signals `S = G ∘ F`.
    pub fn signals(&self, pose: &Pose) -> Option<Matrix3<f64>> {
        if self.ideal {
            let s = signal_matrix(&self.gains, pose);
            return s.iter().all(|v| v.is_finite()).then_some(s);
        }
        Some(self.gains.matrix().component_mul(&self.coupling(pose)?))
    }
}

/// A small sphere near the tracker, a field distorter: in the transmitter's field `B` at
/// its centre it becomes an induced dipole `m = 4π a³ K · B/μ0` (a sphere in a uniform
/// field), whose field the receiver sees on top of the direct one. `K = (μr − 1)/(μr + 2)`:
/// 1 for a ferromagnetic sphere (μr → ∞), −1/2 for a perfect conductor at high
/// frequency (eddy currents exclude the field).
///
/// In the normalized units of [`crate::field`] (fields per unit moment, `μ0/4π`
/// absorbed in the gains) the induced moment is `a³K·f_t(c)`.
///
/// # Reference
/// Jackson, *Classical Electrodynamics*, 3rd ed., §5.11 (magnetizable sphere in a
/// uniform field, eq. 5.115) and problem 5.34 / §8.1 (perfectly conducting sphere).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre in the transmitter frame, metres.
    pub centre_m: Vector3<f64>,
    /// Radius, metres.
    pub radius_m: f64,
    /// `K = (μr − 1)/(μr + 2)`, in `[−1/2, 1]`.
    pub response: f64,
}

impl Sphere {
    /// The signals the sphere adds to `model`'s at `pose` (receivers as points at their
    /// centres: the scattered field is a small correction). `None` if the sphere sits on
    /// a coil.
    pub fn scattered_signals(&self, model: &CoilModel, pose: &Pose) -> Option<Matrix3<f64>> {
        let pt = pose.sensor_from_transmitter.matrix().transpose();
        let k = self.radius_m * self.radius_m * self.radius_m * self.response;
        let mut f = Matrix3::<f64>::zeros();
        for (t, tx) in model.transmitter().iter().enumerate() {
            let moment = tx.field(&self.centre_m)? * k;
            for (r, rx) in model.receiver().iter().enumerate() {
                let x = pose.position_m + pt * rx.centre_m() - self.centre_m;
                f[(r, t)] = (pt * rx.axis()).dot(&dipole_field(&moment, &x)?);
            }
        }
        let s = model.gains().matrix().component_mul(&f);
        s.iter().all(|v| v.is_finite()).then_some(s)
    }
}
