//! Seeds that depend only on what they are for, never on scheduling:
//! episode i of (task, robot) under a base seed always gets the same one.

/// FNV-1a over the bytes, then SplitMix64 to spread the bits.
pub fn episode_seed(seed: u64, task: &str, robot: &str, index: usize) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in seed.to_le_bytes().iter().chain(task.as_bytes()).chain(&[0u8]).chain(robot.as_bytes()).chain(&(index as u64).to_le_bytes()) {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    let mut z = h.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::episode_seed;

    #[test]
    fn seeds_differ_by_every_input_and_repeat() {
        let a = episode_seed(0, "pick-n-place", "ur5", 3);
        assert_eq!(a, episode_seed(0, "pick-n-place", "ur5", 3));
        assert_ne!(a, episode_seed(1, "pick-n-place", "ur5", 3));
        assert_ne!(a, episode_seed(0, "pick-n-place", "sphere", 3));
        assert_ne!(a, episode_seed(0, "pick-n-place", "ur5", 4));
    }
}
