//! The deterministic train/test split: a sample's side follows from a hash of the seed,
//! its source log and its start time alone.

/// Whether a sample goes to the test split: a hash of (seed, source log, start time), so
/// the split is deterministic, independent of build order, and stable as logs are added.
pub fn is_test_sample(seed: u64, source_log: &str, start_ns: i64, test_percent: u32) -> bool {
    stable_hash(seed, source_log, start_ns) % 100 < u64::from(test_percent)
}

/// A hash of (salt, source log, start time) that every machine computes alike: FNV-1a over
/// the log name, mixed with the salt and start by splitmix64's finaliser.
pub fn stable_hash(salt: u64, source_log: &str, start_ns: i64) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in source_log.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = h ^ salt.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (start_ns as u64).rotate_left(29);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_deterministic_and_about_five_percent() {
        let test = (0..10_000)
            .filter(|&i| is_test_sample(7, "log.mcap", i * 1_000_000, 5))
            .count();
        assert!((400..600).contains(&test), "{test}");
        assert_eq!(
            is_test_sample(7, "log.mcap", 42, 5),
            is_test_sample(7, "log.mcap", 42, 5)
        );
        let other_seed = (0..10_000)
            .filter(|&i| {
                is_test_sample(8, "log.mcap", i * 1_000_000, 5)
                    != is_test_sample(7, "log.mcap", i * 1_000_000, 5)
            })
            .count();
        assert!(other_seed > 500);
    }
}
