//! Derivation of every random stream from the run seed and a stable name
//! (ARCHITECTURE.md, Determinism): a stream depends on *what* it is for, never on
//! which process or thread draws from it.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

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
}

/// SplitMix64 finaliser: a fast bijective mix with good avalanche.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The random stream named by `(seed, stream, ids)`.
pub fn rng(seed: u64, stream: Stream, ids: &[u64]) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    let mut h = mix(seed ^ mix(stream as u64));
    for &id in ids {
        h = mix(h ^ mix(id));
    }
    for (i, chunk) in key.chunks_mut(8).enumerate() {
        h = mix(h.wrapping_add(i as u64));
        chunk.copy_from_slice(&h.to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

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
