//! `N` doubles side by side as a plain array ([`V`]) and a lane mask ([`Mask`]), for
//! kernels that LLVM vectorizes at whatever width the function is compiled for.
//!
//! `wide::f64x4` picks its instructions when the crate is compiled (SSE2 halves in
//! the default x86-64 build), so a copy of a kernel compiled with
//! `#[target_feature(enable = "avx2")]` would still run on 128-bit halves. Plain arrays
//! with element-wise operations, fully inlined, are vectorized by LLVM's SLP
//! vectorizer at the width of the function they are inlined into: two SSE2 registers,
//! one AVX register, or (`N = 8`) one AVX-512 register. The operations are IEEE
//! additions, multiplications, divisions and square roots, never fused, so every width
//! gives the same bits.

use core::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// `N` doubles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct V<const N: usize>(pub [f64; N]);

/// A lane mask: all ones (`u64::MAX`) where set, zero elsewhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Mask<const N: usize>(pub [u64; N]);

/// `[f(0), …, f(N − 1)]` by a plain loop: `core::array::from_fn` and `map` are not
/// always inlined, and an outlined copy is compiled without the caller's
/// `#[target_feature]`.
#[inline(always)]
pub(crate) fn array<T: Copy + Default, const N: usize>(f: impl Fn(usize) -> T) -> [T; N] {
    let mut out = [T::default(); N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

/// Nine lane vectors (a 3×3 matrix of lanes), `[f(0), …, f(8)]` written out: a loop
/// over `k` here is one the loop vectorizer takes across the nine elements, and where
/// AVX-512 is enabled (`-C target-cpu=native` on such a machine) it turns the
/// row/column indexing (`k / 3`, `k % 3`) into gathers from the stack, which made the
/// batched closed form three times slower than without AVX-512.
#[inline(always)]
pub(crate) fn matrix<const N: usize>(f: impl Fn(usize) -> V<N>) -> [V<N>; 9] {
    [f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7), f(8)]
}

/// A 3×3 matrix of lanes, row-major (`m[3 r + c]`).
pub(crate) type M<const N: usize> = [V<N>; 9];

/// nalgebra's `a * b` of 3×3 matrices (`gemm`: `((a₀b₀ + a₁b₁) + a₂b₂)` per element),
/// lane by lane, so that the lanes give the scalar path's bits.
#[inline(always)]
pub(crate) fn mul<const N: usize>(a: &M<N>, b: &M<N>) -> M<N> {
    matrix(|k| {
        let (i, j) = (k / 3, k % 3);
        a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j]
    })
}

macro_rules! binary {
    ($trait:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $trait for V<N> {
            type Output = Self;
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                let mut out = self.0;
                for (x, y) in out.iter_mut().zip(o.0) {
                    *x $op y;
                }
                V(out)
            }
        }
    };
}
binary!(Add, add, +=);
binary!(Sub, sub, -=);
binary!(Mul, mul, *=);
binary!(Div, div, /=);

impl<const N: usize> Neg for V<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        V(array(|i| -self.0[i]))
    }
}

macro_rules! compare {
    ($f:ident, $op:tt) => {
        #[inline(always)]
        pub(crate) fn $f(self, o: Self) -> Mask<N> {
            Mask(array(|i| if self.0[i] $op o.0[i] { u64::MAX } else { 0 }))
        }
    };
}

impl<const N: usize> V<N> {
    #[inline(always)]
    pub(crate) fn splat(x: f64) -> Self {
        V([x; N])
    }
    compare!(lt, <);
    compare!(le, <=);
    compare!(gt, >);
    compare!(ge, >=);
    compare!(eq, ==);
    /// `|x|` (clears the sign bit).
    #[inline(always)]
    pub(crate) fn abs(self) -> Self {
        V(array(|i| {
            f64::from_bits(self.0[i].to_bits() & !(1u64 << 63))
        }))
    }
    /// The larger of the two; `o` where either is NaN (`maxpd`'s rule).
    #[inline(always)]
    pub(crate) fn max(self, o: Self) -> Self {
        V(array(|i| {
            if self.0[i] > o.0[i] {
                self.0[i]
            } else {
                o.0[i]
            }
        }))
    }
    /// `√x`, correctly rounded: the hardware instruction (vectorized) with `std`,
    /// [`crate::math::sqrt`] lane by lane without.
    #[inline(always)]
    pub(crate) fn sqrt(self) -> Self {
        #[cfg(feature = "std")]
        {
            V(array(|i| self.0[i].sqrt()))
        }
        #[cfg(not(feature = "std"))]
        {
            V(array(|i| crate::math::sqrt(self.0[i])))
        }
    }
    /// Lanes that are neither NaN nor infinite. As `|x| ≤ f64::MAX`, not `|x| < ∞`:
    /// LLVM folds the latter, and-ed with other compares of the same value against
    /// 0 or ∞, into one floating-point class test, which it lowers lane by lane in
    /// integer registers on AVX2 (22 instructions more per record in the finish).
    #[inline(always)]
    pub(crate) fn is_finite(self) -> Mask<N> {
        self.abs().le(V::splat(f64::MAX))
    }
    /// Lanes that are NaN.
    #[inline(always)]
    pub(crate) fn is_nan(self) -> Mask<N> {
        !self.eq(self)
    }
    /// The bit patterns.
    #[inline(always)]
    pub(crate) fn to_bits(self) -> [u64; N] {
        array(|i| self.0[i].to_bits())
    }
    /// From bit patterns.
    #[inline(always)]
    pub(crate) fn from_bits(b: [u64; N]) -> Self {
        V(array(|i| f64::from_bits(b[i])))
    }
}

impl<const N: usize> Mask<N> {
    /// Every lane set.
    #[inline(always)]
    pub(crate) fn all() -> Self {
        Mask([u64::MAX; N])
    }
    /// No lane set.
    #[inline(always)]
    pub(crate) fn none() -> Self {
        Mask([0; N])
    }
    /// `a` where set, `b` elsewhere.
    #[inline(always)]
    pub(crate) fn select(self, a: V<N>, b: V<N>) -> V<N> {
        if N == 1 {
            return V(array(|i| select_one(self.0[i], a.0[i], b.0[i])));
        }
        V(array(|i| {
            f64::from_bits((a.0[i].to_bits() & self.0[i]) | (b.0[i].to_bits() & !self.0[i]))
        }))
    }
    /// Lane `i` set ⇔ bit `i` set.
    #[inline(always)]
    pub(crate) fn bits(self) -> u32 {
        let mut out = 0;
        for (i, m) in self.0.iter().enumerate() {
            out |= ((m >> 63) as u32) << i;
        }
        out
    }
    /// Every lane set (an AND reduction).
    #[inline(always)]
    pub(crate) fn is_all(self) -> bool {
        self.0.iter().fold(u64::MAX, |a, &m| a & m) == u64::MAX
    }
    /// No lane set (cheaper than `bits() == 0`: an OR reduction).
    #[inline(always)]
    pub(crate) fn is_empty(self) -> bool {
        self.0.iter().fold(0, |a, &m| a | m) == 0
    }
}

/// One lane of [`Mask::select`] by the mask's sign bit: a `blendvpd` where the
/// bitwise form is three instructions on the critical path of a one-lane kernel.
#[inline(always)]
fn select_one(m: u64, a: f64, b: f64) -> f64 {
    if (m as i64) < 0 { a } else { b }
}

impl<const N: usize> BitAnd for Mask<N> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        Mask(array(|i| self.0[i] & o.0[i]))
    }
}

impl<const N: usize> BitOr for Mask<N> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        Mask(array(|i| self.0[i] | o.0[i]))
    }
}

impl<const N: usize> Not for Mask<N> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        Mask(array(|i| !self.0[i]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_do_what_they_say() {
        let a = V([1.0, -2.0, f64::NAN, f64::INFINITY]);
        let b = V([0.5, 4.0, 1.0, -1.0]);
        assert_eq!((a + b).0[0], 1.5);
        assert_eq!((a * b).0[1], -8.0);
        assert_eq!(a.abs().0[1], 2.0);
        assert_eq!(a.is_finite().bits(), 0b0011);
        assert_eq!(a.is_nan().bits(), 0b0100);
        assert_eq!(a.lt(b).bits(), 0b0010);
        assert_eq!(a.max(b).0, [1.0, 4.0, 1.0, f64::INFINITY]);
        let s = a.gt(b).select(a, b);
        assert_eq!(s.0, [1.0, 4.0, 1.0, f64::INFINITY]);
        assert_eq!(
            V([4.0, 9.0, 2.0, 0.0]).sqrt().0,
            [2.0, 3.0, 2f64.sqrt(), 0.0]
        );
        assert!(Mask::<4>::none().is_empty() && !Mask::<4>::all().is_empty());
        assert!(
            Mask::<4>::all().is_all() && !a.is_finite().is_all() && !Mask::<4>::none().is_all()
        );
        // One lane selects by the sign bit (`select_one`), as the bitwise form.
        assert_eq!(Mask([u64::MAX]).select(V([1.0]), V([2.0])).0, [1.0]);
        assert!(Mask([0]).select(V([1.0]), V([f64::NAN])).0[0].is_nan());
        assert_eq!((!Mask::<4>::none() & a.is_nan()).bits(), 0b0100);
        assert_eq!((a.is_nan() | a.lt(b)).bits(), 0b0110);
    }
}
