//! Seed derivation: independent, stable random streams per purpose (world, each detector), so
//! that adding a detector never changes another's output.

/// FNV-1a 64-bit hash of `text`: stable across platforms and Rust versions (unlike `std`'s).
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// SplitMix64 finaliser, to spread nearby seeds over the whole state space.
fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of the random stream named `stream` under the run seed `seed`.
pub fn derive_seed(seed: u64, stream: &str) -> u64 {
    splitmix(seed ^ splitmix(fnv1a(stream)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_stable_and_distinct() {
        assert_eq!(fnv1a(""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a("a"), 0xaf63_dc4c_8601_ec8c);
        assert_ne!(derive_seed(1, "lidar_good"), derive_seed(1, "camera_poor"));
        assert_ne!(derive_seed(1, "x"), derive_seed(2, "x"));
        assert_eq!(derive_seed(5, "x"), derive_seed(5, "x"));
    }
}
