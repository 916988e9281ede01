//! Derivation of every random stream from the run seed and a stable name
//! (ARCHITECTURE.md, Determinism): a stream depends on *what* it is for, never on
//! which process or thread draws from it.

use rand::SeedableRng;
use rand_chacha::rand_core::block::BlockRngCore;
use rand_chacha::{ChaCha8Core, ChaCha8Rng};

/// What a random stream is used for; part of its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Initial position and velocity of a particle: (particle).
    ParticleInit = 1,
    /// Velocity update of a particle: (particle, iteration).
    ParticleMove = 2,
    /// Placement of all robots at the start of a slot: (iteration, slot).
    Placement = 3,
    /// Sensor noise of one robot during one slot: (iteration, slot, robot).
    SensorNoise = 4,
    /// The pause of one robot before one evaluation: (robot, iteration, slot).
    Pause = 5,
}

/// SplitMix64 finaliser: a fast bijective mix with good avalanche.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The key of the stream named by `(seed, stream, ids)`.
fn key(seed: u64, stream: Stream, ids: &[u64]) -> [u8; 32] {
    let mut key = [0u8; 32];
    let mut h = mix(seed ^ mix(stream as u64));
    for &id in ids {
        h = mix(h ^ mix(id));
    }
    for (i, chunk) in key.chunks_mut(8).enumerate() {
        h = mix(h.wrapping_add(i as u64));
        chunk.copy_from_slice(&h.to_le_bytes());
    }
    key
}

/// The random stream named by `(seed, stream, ids)`.
pub fn rng(seed: u64, stream: Stream, ids: &[u64]) -> ChaCha8Rng {
    ChaCha8Rng::from_seed(key(seed, stream, ids))
}

/// The first 2·`n` numbers of the stream [`rng`] names, as `n` pairs in [0, 1)
/// handed to `f(i, a, b)`: bit for bit what 2·`n` calls of `random::<f64>()` on
/// it give, drawn straight from the ChaCha blocks without the generator's
/// buffer (the swarm draws two per dimension of every particle move).
#[inline]
pub fn unit_pairs(
    seed: u64,
    stream: Stream,
    ids: &[u64],
    n: usize,
    mut f: impl FnMut(usize, f64, f64),
) {
    /// Pairs in one generated block of 64 words: 4 words (two u64) a pair.
    const PAIRS: usize = 16;
    let mut core = ChaCha8Core::from_seed(key(seed, stream, ids));
    let mut block = <ChaCha8Core as BlockRngCore>::Results::default();
    let mut i = 0;
    while i < n {
        core.generate(&mut block);
        let words: &[u32] = block.as_ref();
        let m = (n - i).min(PAIRS);
        for (k, w) in words.chunks_exact(4).take(m).enumerate() {
            // A u64 of the stream is its next two words, the low one first.
            let a = u64::from(w[0]) | (u64::from(w[1]) << 32);
            let b = u64::from(w[2]) | (u64::from(w[3]) << 32);
            f(i + k, unit_f64(a), unit_f64(b));
        }
        i += m;
    }
}

/// A number in [0, 1) from 64 random bits as `rand`'s `StandardUniform` makes
/// an f64: the top 53 bits, scaled.
fn unit_f64(bits: u64) -> f64 {
    (bits >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn unit_pairs_are_the_numbers_of_one_draw_after_the_other() {
        for n in [0, 1, 2, 15, 16, 17, 24, 32, 33, 100] {
            let mut one = rng(5, Stream::ParticleMove, &[n as u64, 2]);
            let each: Vec<u64> = (0..2 * n).map(|_| one.random::<f64>().to_bits()).collect();
            let mut paired = Vec::new();
            let mut order = Vec::new();
            unit_pairs(5, Stream::ParticleMove, &[n as u64, 2], n, |i, a, b| {
                order.push(i);
                paired.extend([a.to_bits(), b.to_bits()]);
            });
            assert_eq!(each, paired, "{n} pairs");
            assert_eq!(order, (0..n).collect::<Vec<_>>());
        }
    }

    #[test]
    fn same_name_same_stream_other_name_other_stream() {
        let a: u64 = rng(7, Stream::ParticleMove, &[3, 4]).random();
        let b: u64 = rng(7, Stream::ParticleMove, &[3, 4]).random();
        let c: u64 = rng(7, Stream::ParticleMove, &[4, 3]).random();
        let d: u64 = rng(7, Stream::ParticleInit, &[3, 4]).random();
        let e: u64 = rng(8, Stream::ParticleMove, &[3, 4]).random();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, d);
        assert_ne!(a, e);
    }
}
