//! The unit tests' generator of random inputs: xorshift64 (shifts 13, 7, 17), one
//! sequence per seed, so that every run of a test sees the same numbers.

/// Uniform numbers in `[−1, 1)` from `seed` (made odd: a zero state would stay zero).
///
/// `x ← x ⊕ (x ≪ 13)`, `x ← x ⊕ (x ≫ 7)`, `x ← x ⊕ (x ≪ 17)`; the top 53 bits `b` give
/// `2·b/2⁵³ − 1`.
///
/// # Reference
/// G. Marsaglia, "Xorshift RNGs", Journal of Statistical Software 8(14), 2003.
pub(crate) fn uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut state = seed | 1;
    move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

#[cfg(test)]
mod tests {
    /// The sequence of a seed is fixed, within `[−1, 1)`, and 0 is a seed like another.
    #[test]
    fn uniform_is_reproducible_and_in_range() {
        let (mut a, mut b) = (super::uniform(7), super::uniform(7));
        for _ in 0..1000 {
            let x = a();
            assert_eq!(x.to_bits(), b().to_bits());
            assert!((-1.0..1.0).contains(&x));
        }
        let mut z = super::uniform(0);
        let first = z();
        assert!((0..10).any(|_| z() != first), "seed 0 must not be stuck");
    }
}
