//! FNV-1a 64-bit digests of bit patterns: how host and target compare outputs exactly.

/// FNV-1a 64 offset basis.
pub const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

/// Incremental FNV-1a 64 digest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Self(FNV_OFFSET)
    }
}

impl Fnv64 {
    /// A fresh digest.
    pub const fn new() -> Self {
        Self(FNV_OFFSET)
    }
    /// Feeds bytes.
    pub fn bytes(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(FNV_PRIME);
        }
    }
    /// Feeds the IEEE-754 bit patterns of `values` (little-endian), so `-0.0 != 0.0`
    /// and every NaN payload counts.
    pub fn f32s(&mut self, values: &[f32]) {
        for v in values {
            self.bytes(&v.to_bits().to_le_bytes());
        }
    }
    /// Feeds int8 values.
    pub fn i8s(&mut self, values: &[i8]) {
        for &v in values {
            self.bytes(&[v as u8]);
        }
    }
    /// The digest so far.
    pub const fn finish(&self) -> u64 {
        self.0
    }
}

/// Digest of a slice of `f32` bit patterns.
pub fn digest_f32(values: &[f32]) -> u64 {
    let mut d = Fnv64::new();
    d.f32s(values);
    d.finish()
}

/// Digest of a slice of int8 values.
pub fn digest_i8(values: &[i8]) -> u64 {
    let mut d = Fnv64::new();
    d.i8s(values);
    d.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_vectors() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(Fnv64::new().finish(), 0xcbf29ce484222325);
        let mut d = Fnv64::new();
        d.bytes(b"a");
        assert_eq!(d.finish(), 0xaf63dc4c8601ec8c);
        let mut d = Fnv64::new();
        d.bytes(b"foobar");
        assert_eq!(d.finish(), 0x85944171f73967e8);
    }

    #[test]
    fn sign_of_zero_counts() {
        assert_ne!(digest_f32(&[0.0]), digest_f32(&[-0.0]));
    }
}
