//! A coil's field per unit moment ([`Coil::field`]) and its gradient
//! ([`Coil::field_and_gradient`]), from the single-loop fields of [`crate::field`] (the
//! circular loop by its multipole expansion far away, [`crate::multipole`]) and their
//! gradients ([`crate::field_gradient`]), summed over a winding's turns with the rules
//! of [`crate::winding`] (the same nodes for the field and its gradient).
//!
//! # Reference
//! See [`crate::coils`], [`crate::multipole`] and [`crate::field_gradient`].

use nalgebra::{Matrix3, Vector3};

use crate::coils::{Coil, CoilModel, CoilShape};
use crate::field::{dipole_field, rectangular_loop_field};
use crate::field_gradient::{
    circular_loop_field_and_gradient, circular_loop_field_fast, dipole_field_gradient,
    rectangular_loop_field_and_gradient,
};
use crate::multipole::{MIN_RADII, loop_multipole_lanes};
use crate::winding::order_needed;

/// A field and (if computed) its gradient.
type FieldGrad = (Vector3<f64>, Matrix3<f64>);

impl Coil {
    /// This coil's field per unit moment at `x` (same frame as the coil). `None` on the
    /// coil itself.
    pub fn field(&self, x: &Vector3<f64>) -> Option<Vector3<f64>> {
        self.field_impl::<false>(x).map(|(f, _)| f)
    }

    /// This coil's field per unit moment at `x` and its gradient `∂f/∂x` (symmetric).
    /// `None` on the coil itself.
    pub fn field_and_gradient(&self, x: &Vector3<f64>) -> Option<FieldGrad> {
        self.field_impl::<true>(x)
    }

    pub(crate) fn field_impl<const G: bool>(&self, x: &Vector3<f64>) -> Option<FieldGrad> {
        let d = x - self.centre_m;
        let n = self.axis;
        let circle = |a: f64, d: &Vector3<f64>| -> Option<FieldGrad> {
            if G {
                circular_loop_field_and_gradient(a, &n, d)
            } else {
                Some((circular_loop_field_fast(a, &n, d)?, Matrix3::zeros()))
            }
        };
        let rectangle = |w: f64, h: f64, u: &Vector3<f64>, d: &Vector3<f64>| {
            if G {
                rectangular_loop_field_and_gradient(w, h, &n, u, d)
            } else {
                Some((rectangular_loop_field(w, h, &n, u, d)?, Matrix3::zeros()))
            }
        };
        match self.shape {
            CoilShape::Point => {
                let f = dipole_field(&n, &d)?;
                let j = if G {
                    dipole_field_gradient(&n, &d)?
                } else {
                    Matrix3::zeros()
                };
                Some((f, j))
            }
            CoilShape::Circle { radius_m } => circle(radius_m, &d),
            CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis,
            } => rectangle(width_m, height_m, &width_axis, &d),
            CoilShape::CircularWinding {
                inner_radius_m,
                outer_radius_m,
                length_m,
                ..
            } => {
                let depth = outer_radius_m - inner_radius_m;
                let mid = 0.5 * (inner_radius_m + outer_radius_m);
                let h_layers = self.layer_rules.half_span() * depth;
                let h_turns = self.turn_rules.half_span() * length_m;
                let r_max = mid + h_layers;
                let clearance = d.norm() - libm::sqrt(r_max * r_max + h_turns * h_turns);
                self.winding_mean::<G>(
                    order_needed(clearance, h_layers),
                    order_needed(clearance, h_turns),
                    |tl, tt| {
                        let a = mid + tl * depth;
                        Some((a * a, circle(a, &(d - n * (tt * length_m)))?))
                    },
                )
            }
            CoilShape::RectangularWinding {
                inner_width_m,
                inner_height_m,
                depth_m,
                length_m,
                width_axis,
                ..
            } => {
                let (w0, h0) = (inner_width_m + depth_m, inner_height_m + depth_m);
                let spread = 2.0 * self.layer_rules.half_span() * depth_m;
                let h_turns = self.turn_rules.half_span() * length_m;
                let (w_max, h_max) = (w0 + spread, h0 + spread);
                let clearance = d.norm()
                    - 0.5 * libm::sqrt(w_max * w_max + h_max * h_max + 4.0 * h_turns * h_turns);
                // A corner moves √2 times as far as a side when the layer changes.
                let h_layers = core::f64::consts::SQRT_2 * 0.5 * spread;
                self.winding_mean::<G>(
                    order_needed(clearance, h_layers),
                    order_needed(clearance, h_turns),
                    |tl, tt| {
                        let (w, h) = (w0 + 2.0 * depth_m * tl, h0 + 2.0 * depth_m * tl);
                        let x = d - n * (tt * length_m);
                        Some((w * h, rectangle(w, h, &width_axis, &x)?))
                    },
                )
            }
        }
    }

    /// `Σ ω_i ω_j A_i f_ij / Σ ω_i ω_j A_i` (and the same mean of the gradients if `G`)
    /// over the layer rule of order `q_layers` and the turn rule of order `q_turns`,
    /// `turn(t_layer, t_turn) = (A, (f, ∂f))`.
    fn winding_mean<const G: bool>(
        &self,
        q_layers: usize,
        q_turns: usize,
        mut turn: impl FnMut(f64, f64) -> Option<(f64, FieldGrad)>,
    ) -> Option<FieldGrad> {
        let mut b = Vector3::zeros();
        let mut j = Matrix3::zeros();
        let mut area = 0.0;
        let mut ok = true;
        let turns = &self.turn_rules;
        self.layer_rules.for_each(q_layers, |tl, wl| {
            turns.for_each(q_turns, |tt, wt| {
                if !ok {
                    return;
                }
                match turn(tl, tt) {
                    Some((a, (f, g))) => {
                        let w = wl * wt * a;
                        b += f * w;
                        if G {
                            j += g * w;
                        }
                        area += w;
                    }
                    None => ok = false,
                }
            })
        });
        let (b, j) = (b / area, j / area);
        (ok && area > 0.0 && b.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((b, j))
    }
}

impl CoilModel {
    /// The three transmitter coils' fields (and gradients if `G`) at `x`: for three
    /// circles far enough for their expansions, in one interleaved pass
    /// ([`loop_multipole_lanes`], bit for bit [`Coil::field_impl`]'s); otherwise coil by
    /// coil. `None` if any is undefined there.
    pub(crate) fn transmitter_fields<const G: bool>(
        &self,
        x: &Vector3<f64>,
    ) -> Option<[FieldGrad; 3]> {
        let tx = &self.transmitter;
        let radius = |c: &Coil| match c.shape {
            CoilShape::Circle { radius_m } => Some(radius_m),
            _ => None,
        };
        if let (Some(a0), Some(a1), Some(a2)) = (radius(&tx[0]), radius(&tx[1]), radius(&tx[2])) {
            let a = [a0, a1, a2];
            let d: [Vector3<f64>; 3] = core::array::from_fn(|t| x - tx[t].centre_m);
            if (0..3).all(|t| d[t].norm_squared() >= MIN_RADII * MIN_RADII * a[t] * a[t]) {
                let [f0, f1, f2] =
                    loop_multipole_lanes::<G, 3>(a, [&tx[0].axis, &tx[1].axis, &tx[2].axis], d);
                return Some([f0?, f1?, f2?]);
            }
        }
        Some([
            tx[0].field_impl::<G>(x)?,
            tx[1].field_impl::<G>(x)?,
            tx[2].field_impl::<G>(x)?,
        ])
    }
}
