//! The checksum of an output: a 64-bit hash of its 32-bit words in order (an f32's IEEE-754
//! bits, a token id as it is), so that two runs agree on it exactly when they agree on every
//! bit. Each word is xor-ed into the state, which is then multiplied by the 64-bit FNV prime
//! (FNV-1a over words instead of bytes, from a state of 0).
//!
//! `models/checksums.txt` holds these for the shipped models; the runtime's test
//! `runtime/tests/checksums.rs`, `bench/benches/runtime_latency.rs` and the bare-metal firmware
//! (`examples/bare-metal/`) compute them with this one function.

/// The 64-bit FNV prime.
const PRIME: u64 = 0x100_0000_01b3;

/// The hash of `words` in order.
pub fn of_words(words: impl IntoIterator<Item = u32>) -> u64 {
    words
        .into_iter()
        .fold(0u64, |h, w| (h ^ u64::from(w)).wrapping_mul(PRIME))
}

/// The hash of the bits of `values` (`-0.0` and `0.0` differ, as do NaN payloads).
pub fn of_f32(values: &[f32]) -> u64 {
    of_words(values.iter().map(|v| v.to_bits()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Worked by hand: 0 ^ 1 = 1, times the prime; then xor 2, times the prime (mod 2^64).
    #[test]
    fn hashes_words_in_order() {
        let one = PRIME;
        let two = (one ^ 2).wrapping_mul(PRIME);
        assert_eq!(of_words([1, 2]), two);
        assert_ne!(of_words([2, 1]), two, "the order counts");
        assert_eq!(of_words([]), 0);
    }

    #[test]
    fn every_bit_counts() {
        assert_eq!(of_f32(&[1.0, -2.5]), of_words([0x3f80_0000, 0xc020_0000]));
        assert_ne!(of_f32(&[0.0]), of_f32(&[-0.0]));
        assert_ne!(of_f32(&[1.0]), of_f32(&[f32::from_bits(0x3f80_0001)]));
    }
}
