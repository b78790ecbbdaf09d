//! The analytic Jacobian of the characterized model ([`CoilModel::signals_and_jacobian`]).
//!
//! `F[r][t] = Σ_δ w_δ A·f_t(x_δ)` with `A = Pᵀa_r` (the receiver axis in the transmitter
//! frame), `x_δ = p + o_δ`, `o_δ = Pᵀ(d_r + δ)` (the quadrature point's offset from the
//! sensor origin, transmitter frame). Under `p ← p + Δp` and `Pᵀ ← exp([ε]×)Pᵀ` both `A`
//! and `o_δ` turn by `ε × ·`, so with `J_t = ∂f_t/∂x` (symmetric):
//!
//! `∂F/∂p = Σ w_δ J_t A`, `∂F/∂ε = Σ w_δ (A × f_t + o_δ × J_t A)`,
//!
//! and `∂S[r][t] = G[r][t] ∂F[r][t]`. One pass over the quadrature points gives the
//! signals and all 54 derivatives, about 2.5 model evaluations' worth of work (against 13
//! for central differences).
//!
//! # Reference
//! The forward model of [`crate::coils`]; the rotation parameterization of
//! [`crate::solver::model_and_jacobian`].

use nalgebra::Matrix3;

use crate::solver::Jacobian;
use crate::{CoilModel, Pose};

impl CoilModel {
    /// The signals `S = G ∘ F` and their analytic Jacobian with respect to `(p, ε)`
    /// (module documentation), laid out as [`crate::solver::model_and_jacobian`]'s.
    /// `None` where [`CoilModel::coupling`] is.
    pub fn signals_and_analytic_jacobian(&self, pose: &Pose) -> Option<(Matrix3<f64>, Jacobian)> {
        let pt = pose.sensor_from_transmitter.matrix().transpose();
        let mut f = Matrix3::<f64>::zeros();
        let mut j = Jacobian::zeros();
        for (r, rx) in self.receiver.iter().enumerate() {
            let axis_tx = pt * rx.axis;
            let mut ok = true;
            rx.quadrature(self.receiver_clearance_m(r, pose), |offset, w| {
                if !ok {
                    return;
                }
                let o = pt * offset;
                let Some(fields) = self.transmitter_fields::<true>(&(pose.position_m + o)) else {
                    ok = false;
                    return;
                };
                for (t, (b, g)) in fields.iter().enumerate() {
                    f[(r, t)] += w * axis_tx.dot(b);
                    let ga = g * axis_tx;
                    let de = axis_tx.cross(b) + o.cross(&ga);
                    let row = 3 * t + r;
                    for k in 0..3 {
                        j[(row, k)] += w * ga[k];
                        j[(row, 3 + k)] += w * de[k];
                    }
                }
            });
            if !ok {
                return None;
            }
        }
        let g = self.gains.matrix();
        for t in 0..3 {
            for r in 0..3 {
                let gain = g[(r, t)];
                for k in 0..6 {
                    j[(3 * t + r, k)] *= gain;
                }
            }
        }
        let s = g.component_mul(&f);
        (s.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((s, j))
    }
}
