//! Stateless random numbers keyed by integers, so that a pixel's noise depends only on
//! (seed, sample, pixel) and not on the order of rendering or the region rendered.

/// SplitMix64's finaliser: a well-mixed 64-bit hash.
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hash of several keys.
pub(crate) fn hash(keys: &[u64]) -> u64 {
    keys.iter()
        .fold(0x1234_5678_9ABC_DEF0, |acc, k| mix(acc ^ mix(*k)))
}

/// An approximately standard normal number from a hash: the sum of four uniform 16-bit
/// parts (Irwin–Hall), centred and scaled to unit variance. Cheap, and smooth enough for
/// sensor noise (its tails end at ±3.46σ).
pub(crate) fn normal(h: u64) -> f32 {
    let parts = (h & 0xFFFF) + ((h >> 16) & 0xFFFF) + ((h >> 32) & 0xFFFF) + (h >> 48);
    let mean = 2.0 * 65535.0;
    // Variance of one part: (2^16)² / 12; of four: (2^16)² / 3.
    (parts as f32 - mean) / (65536.0 / 3f32.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_numbers_have_unit_variance() {
        let n = 100_000;
        let (mut sum, mut sum2) = (0.0f64, 0.0f64);
        for i in 0..n {
            let x = normal(hash(&[7, i])) as f64;
            sum += x;
            sum2 += x * x;
        }
        let mean = sum / n as f64;
        let var = sum2 / n as f64 - mean * mean;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.03,
            "{mean} {var}"
        );
    }
}
