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

/// A uniform number in [0, 1) from a hash.
pub(crate) fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// A standard normal number from two keys' hashes (Box–Muller).
pub(crate) fn normal(h: u64) -> f32 {
    let u1 = ((h >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
    let u2 = unit(mix(h)) as f64;
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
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
        assert!((0..1000).all(|i| (0.0..1.0).contains(&unit(hash(&[i])))));
    }
}
