//! The message checksum.

use crc::{CRC_64_ECMA_182, Crc};

const CRC: Crc<u64> = Crc::<u64>::new(&CRC_64_ECMA_182);

/// CRC-64/ECMA-182 of `bytes`: polynomial `0x42F0E1EBA9EA3693`, initial value 0, no
/// reflection, no final XOR. The check value of `"123456789"` is `0x6C40DF5F0B497347`.
///
/// This is not CRC-64/XZ (reflected, inverted), a common mix-up.
///
/// # Reference
/// OpenIGTLink `header.md` (CRC, "based on ECMA-182"); the C library's `igtl_util.c`
/// (`crc64`, table for polynomial `0x42F0E1EBA9EA3693`, initial value 0).
pub fn crc64(bytes: &[u8]) -> u64 {
    CRC.checksum(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc64(b"123456789"), 0x6C40_DF5F_0B49_7347);
        assert_eq!(crc64(b""), 0);
    }
}
