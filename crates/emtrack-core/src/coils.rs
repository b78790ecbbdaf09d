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
//! Gauss–Legendre nodes (exact to degree 7 in each direction). A winding
//! ([`CoilShape::CircularWinding`], [`CoilShape::RectangularWinding`]) is the
//! area-weighted mean over its turns: as a transmitter with a Gauss rule of the discrete
//! turns whose order follows the distance ([`crate::winding`]), as a receiver with at
//! most [`RECEIVER_ORDER`] nodes across its layers and along its turns.
//!
//! # Reference
//! The paper, eq. 1–6 (the special case); Jackson §5.5–5.6; Simpson et al. (NASA 2001)
//! for the loop; Golub & Welsch (1969) for the winding rules.

use nalgebra::{Matrix3, Vector3};

use crate::field::dipole_field;
use crate::receiver_rule::axial_rule;
use crate::winding::{MAX_COUNT, Rules};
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
    /// A winding's dimensions or counts are inconsistent; `reason` names the key.
    #[error("coil {index}: {reason}")]
    Winding {
        /// Coil index.
        index: usize,
        /// What is wrong, naming the coil-file key.
        reason: &'static str,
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
    /// A solenoid of circular turns wound in layers: `layers` layers between
    /// `inner_radius_m` and `outer_radius_m` (the winding's inner and outer surfaces),
    /// each of `turns_per_layer` turns over `length_m` along the axis. Every turn is a
    /// circular loop ([`crate::field::circular_loop_field`]) at the midpoint of its cell:
    /// layer `i` at radius `r_i = r_in + (i + ½)(r_out − r_in)/layers`, turn `j` at
    /// `z_j = ((j + ½)/turns_per_layer − ½)·length_m` from the centre (so the pitch is
    /// `length_m/turns_per_layer`). The field per unit moment is the moment-weighted
    /// mean of the turns', `Σ A_i f_ij / Σ A_i` (`A_i = π r_i²`), evaluated with the
    /// Gauss rules of [`crate::winding`] (exact for discrete turns to ~1e-13).
    CircularWinding {
        /// Radius of the winding's inner surface, metres.
        inner_radius_m: f64,
        /// Radius of its outer surface, metres (`≥ inner_radius_m`).
        outer_radius_m: f64,
        /// Length of the winding along the axis, metres (`≥ 0`).
        length_m: f64,
        /// Number of layers (`≥ 1`).
        layers: u32,
        /// Turns in each layer (`≥ 1`).
        turns_per_layer: u32,
    },
    /// A rectangular winding: `layers` layers of `turns_per_layer` rectangular turns
    /// over `length_m`, wound on an `inner_width_m × inner_height_m` former (width along
    /// `width_axis`, as [`CoilShape::Rectangle`]) to a depth `depth_m` on every side.
    /// Layer `i` is a rectangle of `(w₀ + 2(i + ½)·depth/layers) × (h₀ + 2(i + ½)·
    /// depth/layers)`; turns are placed along the axis as for
    /// [`CoilShape::CircularWinding`], weighted by their areas.
    RectangularWinding {
        /// Width of the innermost surface, metres.
        inner_width_m: f64,
        /// Height of the innermost surface, metres.
        inner_height_m: f64,
        /// Depth of the winding on each side, metres (`≥ 0`).
        depth_m: f64,
        /// Length along the axis, metres (`≥ 0`).
        length_m: f64,
        /// Number of layers (`≥ 1`).
        layers: u32,
        /// Turns in each layer (`≥ 1`).
        turns_per_layer: u32,
        /// Direction of the width (made perpendicular to the axis and unit).
        width_axis: Vector3<f64>,
    },
}

/// One coil: axis, centre, shape. Its gain lives in the model's gain matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coil {
    pub(crate) axis: Vector3<f64>,
    pub(crate) centre_m: Vector3<f64>,
    pub(crate) shape: CoilShape,
    /// Quadrature over the layers of a winding (one member otherwise).
    pub(crate) layer_rules: Rules,
    /// Quadrature over the turns of a layer.
    pub(crate) turn_rules: Rules,
}

/// A unit vector perpendicular to `n` (unit), deterministic.
pub(crate) fn perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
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
            layer_rules: Rules::new(1),
            turn_rules: Rules::new(1),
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
        let unit_width = |width_axis: Vector3<f64>| {
            let w = width_axis - axis * axis.dot(&width_axis);
            let wn = w.norm();
            if wn > 1e-9 * width_axis.norm() && wn.is_finite() {
                w / wn
            } else {
                perpendicular(&axis)
            }
        };
        let winding = |reason: &'static str| CoilError::Winding { index, reason };
        let counts = |layers: u32, turns: u32| -> Result<(), CoilError> {
            if !(1..=MAX_COUNT).contains(&layers) {
                return Err(winding("layers must be an integer from 1 to 1000000"));
            }
            if !(1..=MAX_COUNT).contains(&turns) {
                return Err(winding(
                    "turns_per_layer must be an integer from 1 to 1000000",
                ));
            }
            Ok(())
        };
        let length = |length_m: f64, turns: u32| -> Result<(), CoilError> {
            if !(length_m >= 0.0 && length_m.is_finite()) {
                return Err(winding("length_m must be finite and not negative"));
            }
            if length_m == 0.0 && turns > 1 {
                return Err(winding(
                    "a layer of several turns (turns_per_layer > 1) needs length_m > 0",
                ));
            }
            Ok(())
        };
        let (mut layers, mut turns) = (1, 1);
        let shape = match shape {
            CoilShape::Point => CoilShape::Point,
            CoilShape::Circle { radius_m } if ok(radius_m) => CoilShape::Circle { radius_m },
            CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis,
            } if ok(width_m) && ok(height_m) => CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis: unit_width(width_axis),
            },
            CoilShape::CircularWinding {
                inner_radius_m,
                outer_radius_m,
                length_m,
                layers: l,
                turns_per_layer: t,
            } => {
                counts(l, t)?;
                if !ok(inner_radius_m) {
                    return Err(winding("inner_radius_m must be finite and positive"));
                }
                if !(outer_radius_m >= inner_radius_m && outer_radius_m.is_finite()) {
                    return Err(winding(
                        "outer_radius_m must be finite and at least inner_radius_m",
                    ));
                }
                if outer_radius_m == inner_radius_m && l > 1 {
                    return Err(winding(
                        "a winding of several layers needs outer_radius_m > inner_radius_m",
                    ));
                }
                length(length_m, t)?;
                (layers, turns) = (l, t);
                shape
            }
            CoilShape::RectangularWinding {
                inner_width_m,
                inner_height_m,
                depth_m,
                length_m,
                layers: l,
                turns_per_layer: t,
                width_axis,
            } => {
                counts(l, t)?;
                if !(ok(inner_width_m) && ok(inner_height_m)) {
                    return Err(winding(
                        "inner_width_m and inner_height_m must be finite and positive",
                    ));
                }
                if !(depth_m >= 0.0 && depth_m.is_finite()) {
                    return Err(winding("depth_m must be finite and not negative"));
                }
                if depth_m == 0.0 && l > 1 {
                    return Err(winding("a winding of several layers needs depth_m > 0"));
                }
                length(length_m, t)?;
                (layers, turns) = (l, t);
                CoilShape::RectangularWinding {
                    inner_width_m,
                    inner_height_m,
                    depth_m,
                    length_m,
                    layers: l,
                    turns_per_layer: t,
                    width_axis: unit_width(width_axis),
                }
            }
            _ => return Err(CoilError::Size { index }),
        };
        Ok(Self {
            axis,
            centre_m,
            shape,
            layer_rules: Rules::new(layers),
            turn_rules: Rules::new(turns),
        })
    }

    /// The coil's area-turns `Σ_i A_i`, m²: its dipole moment per unit current
    /// (`π r²` for a circle, `w·h` for a rectangle, the sum over every turn of a
    /// winding: `π·T·(L·r̄² + Δr²(L² − 1)/(12L))` for `L` layers of `T` turns,
    /// `r̄ = (r_in + r_out)/2`, `Δr = r_out − r_in`; `T·(L·W·H + 4d²(L² − 1)/(12L))`
    /// with `W = w₀ + d`, `H = h₀ + d` for a rectangular one). `None` for a point coil.
    /// The field functions are per unit moment; a coil file's `area_m2` and `turns`
    /// factors are where this goes into the gain.
    pub fn area_turns_m2(&self) -> Option<f64> {
        let spread = |n: u32| {
            let n = n as f64;
            (n * n - 1.0) / (12.0 * n)
        };
        match self.shape {
            CoilShape::Point => None,
            CoilShape::Circle { radius_m } => Some(core::f64::consts::PI * radius_m * radius_m),
            CoilShape::Rectangle {
                width_m, height_m, ..
            } => Some(width_m * height_m),
            CoilShape::CircularWinding {
                inner_radius_m,
                outer_radius_m,
                layers,
                turns_per_layer,
                ..
            } => {
                let mid = 0.5 * (inner_radius_m + outer_radius_m);
                let dr = outer_radius_m - inner_radius_m;
                Some(
                    core::f64::consts::PI
                        * turns_per_layer as f64
                        * (layers as f64 * mid * mid + dr * dr * spread(layers)),
                )
            }
            CoilShape::RectangularWinding {
                inner_width_m,
                inner_height_m,
                depth_m,
                layers,
                turns_per_layer,
                ..
            } => {
                let (w, h) = (inner_width_m + depth_m, inner_height_m + depth_m);
                Some(
                    turns_per_layer as f64
                        * (layers as f64 * w * h + 4.0 * depth_m * depth_m * spread(layers)),
                )
            }
        }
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

    /// The gain-free coupling `F[r][t]` of this transmitter coil to receiver coil `rx`
    /// at `pose` (one element of [`CoilModel::coupling`], bit for bit). `None` where a
    /// receiver point lies on this coil or the result is not finite.
    ///
    /// `clearance_m` selects the receiver's quadrature: the model's
    /// [`CoilModel::receiver_clearance_m`] (so that a coil perturbed for a finite
    /// difference keeps its rule).
    pub(crate) fn coupling_to(&self, rx: &Coil, pose: &Pose, clearance_m: f64) -> Option<f64> {
        let pt = pose.sensor_from_transmitter.matrix().transpose();
        let axis_tx = pt * rx.axis;
        let mut f = 0.0;
        let mut ok = true;
        rx.quadrature(clearance_m, |offset, w| {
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

    /// The radius of the sphere about the centre that holds the coil's wires, metres.
    pub fn extent_m(&self) -> f64 {
        match self.shape {
            CoilShape::Point => 0.0,
            CoilShape::Circle { radius_m } => radius_m,
            CoilShape::Rectangle {
                width_m, height_m, ..
            } => 0.5 * libm::sqrt(width_m * width_m + height_m * height_m),
            CoilShape::CircularWinding {
                inner_radius_m: _,
                outer_radius_m,
                length_m,
                ..
            } => {
                let h = self.turn_rules.half_span() * length_m;
                libm::sqrt(outer_radius_m * outer_radius_m + h * h)
            }
            CoilShape::RectangularWinding {
                inner_width_m,
                inner_height_m,
                depth_m,
                length_m,
                ..
            } => {
                let (w, h) = (
                    inner_width_m + 2.0 * depth_m,
                    inner_height_m + 2.0 * depth_m,
                );
                let l = self.turn_rules.half_span() * length_m;
                0.5 * libm::sqrt(w * w + h * h + 4.0 * l * l)
            }
        }
    }

    /// The clearance of receiver `rx`'s centre from this (transmitter) coil's wires at
    /// `pose`: distance between the centres less this coil's [`Coil::extent_m`]
    /// (it selects the receiver's quadrature, [`crate::receiver_rule`]).
    pub(crate) fn clearance_m(&self, rx: &Coil, pose: &Pose) -> f64 {
        let pt = pose.sensor_from_transmitter.matrix().transpose();
        (pose.position_m + pt * rx.centre_m - self.centre_m).norm() - self.extent_m()
    }

    fn is_ideal(&self, index: usize) -> bool {
        self.shape == CoilShape::Point
            && self.centre_m == Vector3::zeros()
            && self.axis == Coil::ideal(index).axis
    }

    /// The quadrature points (offsets from the centre, in the coil's frame) and weights
    /// (summing to 1) of the mean over the coil's area — for a winding, over every
    /// turn's area weighted by that area (the flux linked by the winding over its
    /// area-turns), with at most [`RECEIVER_ORDER`] nodes across the layers and along
    /// the turns. A circle, or a circular winding's turn, at `clearance_m` from the
    /// nearest source may use the axial rule of [`crate::receiver_rule`] instead of its
    /// area rule (fewer points, its error bound below 1e-12).
    pub(crate) fn quadrature(&self, clearance_m: f64, mut f: impl FnMut(Vector3<f64>, f64)) {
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
                let (c, n) = (self.centre_m, self.axis);
                if axial_rule(radius_m, clearance_m, |t, w| f(c + n * t, w)) {
                    return;
                }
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
            CoilShape::CircularWinding {
                inner_radius_m,
                outer_radius_m,
                length_m,
                ..
            } => {
                let u = perpendicular(&self.axis);
                let v = self.axis.cross(&u);
                let depth = outer_radius_m - inner_radius_m;
                let mid = 0.5 * (inner_radius_m + outer_radius_m);
                let radius = |tl: f64| mid + tl * depth;
                let mut total = 0.0;
                self.layer_rules.for_each(RECEIVER_ORDER, |tl, wl| {
                    let a = radius(tl);
                    total += wl * a * a;
                });
                const N: usize = 8;
                let turns = &self.turn_rules;
                self.layer_rules.for_each(RECEIVER_ORDER, |tl, wl| {
                    let a = radius(tl);
                    let wa = wl * a * a / total;
                    turns.for_each(RECEIVER_ORDER, |tt, wt| {
                        let c = self.centre_m + self.axis * (tt * length_m);
                        let turn_clearance = clearance_m - libm::fabs(tt * length_m);
                        let n = self.axis;
                        if axial_rule(a, turn_clearance, |t, w| f(c + n * t, wa * wt * w)) {
                            return;
                        }
                        for (s, w) in X.iter().zip(W) {
                            let rho = a * libm::sqrt(*s);
                            for j in 0..N {
                                let phi = core::f64::consts::TAU * (j as f64 + 0.5) / N as f64;
                                let (sp, cp) = libm::sincos(phi);
                                f(c + (u * cp + v * sp) * rho, wa * wt * w / N as f64);
                            }
                        }
                    })
                });
            }
            CoilShape::RectangularWinding {
                inner_width_m,
                inner_height_m,
                depth_m,
                length_m,
                width_axis,
                ..
            } => {
                let v = self.axis.cross(&width_axis);
                let (w0, h0) = (inner_width_m + depth_m, inner_height_m + depth_m);
                let size = |tl: f64| (w0 + 2.0 * depth_m * tl, h0 + 2.0 * depth_m * tl);
                let mut total = 0.0;
                self.layer_rules.for_each(RECEIVER_ORDER, |tl, wl| {
                    let (w, h) = size(tl);
                    total += wl * w * h;
                });
                let turns = &self.turn_rules;
                self.layer_rules.for_each(RECEIVER_ORDER, |tl, wl| {
                    let (width, height) = size(tl);
                    let wa = wl * width * height / total;
                    turns.for_each(RECEIVER_ORDER, |tt, wt| {
                        let c = self.centre_m + self.axis * (tt * length_m);
                        for (xi, wi) in X.iter().zip(W) {
                            for (yj, wj) in X.iter().zip(W) {
                                let off =
                                    width_axis * ((xi - 0.5) * width) + v * ((yj - 0.5) * height);
                                f(c + off, wa * wt * wi * wj);
                            }
                        }
                    })
                });
            }
        }
    }
}

/// Nodes of a receiver winding's mean across its layers and along its turns (each):
/// the rule of [`crate::winding`] of this order, exact for fields polynomial of degree
/// ≤ 7 along each (like the 4-node area rules).
pub const RECEIVER_ORDER: usize = 4;

/// The characterized forward model of the six coils with their gain matrix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoilModel {
    pub(crate) gains: GainMatrix,
    pub(crate) transmitter: [Coil; 3],
    pub(crate) receiver: [Coil; 3],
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
            rx.quadrature(self.receiver_clearance_m(r, pose), |offset, w| {
                if !ok {
                    return;
                }
                match self.transmitter_fields::<false>(&(pose.position_m + pt * offset)) {
                    Some(b) => {
                        for (t, (b, _)) in b.iter().enumerate() {
                            f[(r, t)] += w * axis_tx.dot(b);
                        }
                    }
                    None => ok = false,
                }
            });
            if !ok {
                return None;
            }
        }
        f.iter().all(|v: &f64| v.is_finite()).then_some(f)
    }

    /// The clearance of receiver `r`'s centre from the nearest transmitter coil's wires
    /// at `pose` (the least [`Coil::clearance_m`]), metres: it selects the receiver's
    /// quadrature ([`crate::receiver_rule`]).
    pub fn receiver_clearance_m(&self, r: usize, pose: &Pose) -> f64 {
        let rx = &self.receiver[r.min(2)];
        self.transmitter
            .iter()
            .map(|tx| tx.clearance_m(rx, pose))
            .fold(f64::INFINITY, f64::min)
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
