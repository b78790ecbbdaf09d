//! Gradients `∂f/∂d` of the single-coil fields of [`crate::field`] (per unit moment, at
//! offset `d` from the coil's centre), for the analytic Jacobian of the characterized
//! model ([`crate::CoilModel::signals_and_jacobian`]). In free space `f = −∇Φ` is curl-
//! and divergence-free, so the total gradient is a symmetric, traceless 3 × 3 matrix.
//!
//! * Point dipole: `∂f/∂d = [3(n·d)I + 3(dnᵀ + ndᵀ)]/r⁵ − 15(n·d)ddᵀ/r⁷`.
//! * Circular loop: beyond [`crate::multipole::MIN_RADII`] radii its multipole
//!   expansion ([`crate::multipole`]); closer, the derivatives of the elliptic form of
//!   [`crate::field::loop_field_cylindrical`] by the chain rule through `m = 4aρ/β²`,
//!   with `dK/dm = (E − (1−m)K)/(2m(1−m))` and `dD/dm = (E − 2(1−m)D)/(2m(1−m))`
//!   (closed forms in `K`, `E`, `D`; below `m = 0.05`, where they cancel, the power
//!   series of `D` and `F₂ = K − 2D` are differentiated instead). In cylindrical
//!   components `∂f/∂d = f_zz n̂n̂ᵀ + f_zρ(n̂ρ̂ᵀ + ρ̂n̂ᵀ) + f_ρρ ρ̂ρ̂ᵀ + (f_ρ/ρ)(I − n̂n̂ᵀ −
//!   ρ̂ρ̂ᵀ)`, `f_ρρ = −f_zz − f_ρ/ρ` (divergence-free), and `f_ρ/ρ = 16z/(π α²β³)·(F₂/m +
//!   D)` is finite on the axis, where `f_zρ = 0` and `ρ̂` may be any unit vector normal
//!   to `n̂`: nothing is singular there.
//! * Rectangle (four Biot–Savart segments): for a segment with end offsets `r₁`, `r₂`,
//!   `B = (r₁ × r₂)s`, `s = (l₁ + l₂)/(l₁l₂(l₁l₂ + r₁·r₂))`:
//!   `∂B/∂d = −s[w]× + (r₁ × r₂)(∇s)ᵀ`, `w = p₁ − p₂`, `∇s/s = (r₁/l₁ + r₂/l₂)/(l₁ + l₂)
//!   − r₁/l₁² − r₂/l₂² − ((l₂/l₁ + 1)r₁ + (l₁/l₂ + 1)r₂)/(l₁l₂ + r₁·r₂)`.
//!
//! # Reference
//! DLMF 19.4.1 (derivatives of `K` and `E`); Jackson §5.5–5.6; Hanson & Hirshman (2002).

use core::f64::consts::{FRAC_PI_2, PI};
use core::ops::{Add, Div, Mul, Sub};

use nalgebra::{Matrix3, Vector3};

use crate::elliptic::{carlson_rd, carlson_rf};
use crate::field::{circular_loop_field, loop_field_cylindrical};
use crate::multipole::{MIN_RADII, loop_multipole};

/// Gradient of [`crate::field::dipole_field`]. `None` at `d = 0`.
pub fn dipole_field_gradient(n: &Vector3<f64>, d: &Vector3<f64>) -> Option<Matrix3<f64>> {
    let r2 = d.norm_squared();
    if !r2.is_finite() || r2 <= 0.0 {
        return None;
    }
    let inv_r5 = 1.0 / (r2 * r2 * libm::sqrt(r2));
    let nd = n.dot(d);
    let dn = d * n.transpose();
    Some(
        (Matrix3::identity() * (3.0 * nd) + (dn + dn.transpose()) * 3.0) * inv_r5
            - d * d.transpose() * (15.0 * nd * inv_r5 / r2),
    )
}

/// A value with its derivatives along `ρ` and `z`.
#[derive(Clone, Copy)]
struct Dual {
    v: f64,
    dr: f64,
    dz: f64,
}

impl Dual {
    fn c(v: f64) -> Self {
        Self {
            v,
            dr: 0.0,
            dz: 0.0,
        }
    }
    fn sqrt(self) -> Self {
        let s = libm::sqrt(self.v);
        let k = 0.5 / s;
        Self {
            v: s,
            dr: self.dr * k,
            dz: self.dz * k,
        }
    }
    /// `g(self)` for `g` with value `g0` and derivative `g1` at `self.v`.
    fn chain(self, g0: f64, g1: f64) -> Self {
        Self {
            v: g0,
            dr: g1 * self.dr,
            dz: g1 * self.dz,
        }
    }
}

impl Add for Dual {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            v: self.v + o.v,
            dr: self.dr + o.dr,
            dz: self.dz + o.dz,
        }
    }
}
impl Sub for Dual {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self {
            v: self.v - o.v,
            dr: self.dr - o.dr,
            dz: self.dz - o.dz,
        }
    }
}
impl Mul for Dual {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        Self {
            v: self.v * o.v,
            dr: self.dr * o.v + self.v * o.dr,
            dz: self.dz * o.v + self.v * o.dz,
        }
    }
}
impl Div for Dual {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        let q = self.v / o.v;
        Self {
            v: q,
            dr: (self.dr - q * o.dr) / o.v,
            dz: (self.dz - q * o.dz) / o.v,
        }
    }
}
impl Mul<f64> for Dual {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self {
            v: self.v * k,
            dr: self.dr * k,
            dz: self.dz * k,
        }
    }
}

/// `(D, D', F₂, F₂', F₂/m)` at `m ∈ [0, 1)`: `D = (K − E)/m`, `F₂ = K − 2D`, primes
/// `d/dm`.
fn elliptic_with_derivatives(m: f64) -> Option<[f64; 5]> {
    if !(0.0..1.0).contains(&m) {
        return None;
    }
    if m < 0.05 {
        // D = (π/2) Σ_{n≥1} c_n² (2n/(2n−1)) m^{n−1}, F₂ = −(π/2) Σ_{n≥1} c_n² n/(n+1) mⁿ,
        // c_n = (2n−1)!!/(2n)!!.
        let (mut d, mut d1, mut f2m, mut f21) = (0.0, 0.0, 0.0, 0.0);
        let mut c = 0.5;
        let mut mn1 = 1.0; // m^{n−1}
        let mut mn2 = 0.0; // m^{n−2} (0 for n = 1)
        for n in 1..60 {
            let nf = n as f64;
            let c2 = c * c;
            let td = c2 * 2.0 * nf / (2.0 * nf - 1.0);
            d += td * mn1;
            d1 += td * (nf - 1.0) * mn2;
            let tf = c2 * nf / (nf + 1.0);
            f2m += tf * mn1;
            f21 += tf * nf * mn1;
            if td * mn1 <= 1e-18 * d && n > 2 {
                break;
            }
            c *= (2.0 * nf + 1.0) / (2.0 * nf + 2.0);
            mn2 = mn1;
            mn1 *= m;
        }
        let (d, d1) = (FRAC_PI_2 * d, FRAC_PI_2 * d1);
        let (f2m, f21) = (-FRAC_PI_2 * f2m, -FRAC_PI_2 * f21);
        return Some([d, d1, f2m * m, f21, f2m]);
    }
    let mc = 1.0 - m;
    let k = carlson_rf(0.0, mc, 1.0)?;
    let d = carlson_rd(0.0, mc, 1.0)? / 3.0;
    let e = k - m * d;
    let k1 = (e - mc * k) / (2.0 * m * mc);
    let d1 = (e - 2.0 * mc * d) / (2.0 * m * mc);
    let f2 = k - 2.0 * d;
    Some([d, d1, f2, k1 - 2.0 * d1, f2 / m])
}

/// `(f_z, f_ρ/ρ, ∂f_z/∂z, ∂f_z/∂ρ)` of a loop of radius `a` at `(ρ ≥ 0, z)` from the
/// elliptic form (module documentation). `None` on the wire or for non-finite input.
pub fn loop_gradient_cylindrical(a: f64, rho: f64, z: f64) -> Option<[f64; 4]> {
    if !(a > 0.0 && a.is_finite() && rho >= 0.0 && rho.is_finite() && z.is_finite()) {
        return None;
    }
    let r = Dual {
        v: rho,
        dr: 1.0,
        dz: 0.0,
    };
    let zz = Dual {
        v: z,
        dr: 0.0,
        dz: 1.0,
    };
    let ca = Dual::c(a);
    let amr = ca - r;
    let alpha2 = amr * amr + zz * zz;
    let apr = ca + r;
    let beta2 = apr * apr + zz * zz;
    if alpha2.v.is_nan() || alpha2.v <= 0.0 || !beta2.v.is_finite() {
        return None;
    }
    let m = r * (4.0 * a) / beta2;
    let [d0, d1, f20, f21, f2m] = elliptic_with_derivatives(m.v)?;
    let dd = m.chain(d0, d1);
    let f2 = m.chain(f20, f21);
    let beta = beta2.sqrt();
    let pre = Dual::c(4.0 / (PI * a)) / (alpha2 * beta);
    let num = ca * ca + zz * zz - r * r;
    let fz = pre * (dd * num * (2.0 * a) / beta2 + amr * f2);
    let frho_over_rho = pre.v * z * (4.0 * a / beta2.v) * (f2m + d0);
    let out = [fz.v, frho_over_rho, fz.dz, fz.dr];
    out.iter().all(|v| v.is_finite()).then_some(out)
}

/// A circular loop's field and its gradient at offset `d` (radius `a`, unit normal
/// `n`): the multipole expansion from [`MIN_RADII`] radii on, the elliptic form closer.
pub fn circular_loop_field_and_gradient(
    a: f64,
    n: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    if d.norm_squared() >= MIN_RADII * MIN_RADII * a * a {
        return loop_multipole::<true>(a, n, d);
    }
    let z = n.dot(d);
    let radial = d - n * z;
    let rho = radial.norm();
    let [fz, frho_over_rho, fzz, fzr] = loop_gradient_cylindrical(a, rho, z)?;
    let (_, frho) = loop_field_cylindrical(a, rho, z)?;
    let rh = if rho > 0.0 {
        radial / rho
    } else {
        crate::coils::perpendicular(n)
    };
    let frr = -fzz - frho_over_rho;
    let nn = n * n.transpose();
    let rr = rh * rh.transpose();
    let nr = n * rh.transpose();
    let j = nn * fzz
        + (nr + nr.transpose()) * fzr
        + rr * frr
        + (Matrix3::identity() - nn - rr) * frho_over_rho;
    let f = n * fz + rh * frho;
    Some((f, j))
}

/// A circular loop's field: the multipole expansion from [`MIN_RADII`] radii on (within
/// 1e-16/r³ of the elliptic form's exact value), [`circular_loop_field`] closer.
#[inline]
pub fn circular_loop_field_fast(
    a: f64,
    n: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    if d.norm_squared() >= MIN_RADII * MIN_RADII * a * a {
        return loop_multipole::<false>(a, n, d).map(|(f, _)| f);
    }
    circular_loop_field(a, n, d)
}

/// One segment's field (as [`crate::field`]'s) and gradient.
fn segment_field_and_gradient(
    r1: &Vector3<f64>,
    r2: &Vector3<f64>,
    w: &Vector3<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let (l1, l2) = (r1.norm(), r2.norm());
    let q = l1 * l2 + r1.dot(r2);
    let den = l1 * l2 * q;
    if den.is_nan() || den <= 0.0 {
        return None;
    }
    let s = (l1 + l2) / den;
    let c = r1.cross(r2);
    let grad_ln_s = (r1 / l1 + r2 / l2) / (l1 + l2)
        - r1 / (l1 * l1)
        - r2 / (l2 * l2)
        - (r1 * (l2 / l1 + 1.0) + r2 * (l1 / l2 + 1.0)) / q;
    let j = -w.cross_matrix() * s + c * (grad_ln_s * s).transpose();
    Some((c * s, j))
}

/// [`crate::field::rectangular_loop_field`] and its gradient.
pub fn rectangular_loop_field_and_gradient(
    width: f64,
    height: f64,
    n: &Vector3<f64>,
    u: &Vector3<f64>,
    d: &Vector3<f64>,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    if !(width > 0.0 && height > 0.0 && width.is_finite() && height.is_finite()) {
        return None;
    }
    let v = n.cross(u);
    let (hw, hh) = (0.5 * width, 0.5 * height);
    let corners = [
        u * hw + v * hh,
        -u * hw + v * hh,
        -u * hw - v * hh,
        u * hw - v * hh,
    ];
    let mut b = Vector3::zeros();
    let mut j = Matrix3::zeros();
    for i in 0..4 {
        let p1 = corners[i];
        let p2 = corners[(i + 1) % 4];
        let (bs, js) = segment_field_and_gradient(&(d - p1), &(d - p2), &(p1 - p2))?;
        b += bs;
        j += js;
    }
    let area = width * height;
    Some((b / area, j / area))
}
