//! Serde helpers of the exact state snapshots ([`crate::task::LocomotionTask::snapshot`],
//! [`crate::world::RobotWorld::snapshot`]).
//!
//! Snapshots are [postcard] bytes (compact, non-self-describing: the layout is the field order of
//! the snapshot structs, so the format tag of the task snapshot changes whenever a field does).
//! Floats are written as their bit patterns, so a restore is bit-exact.

/// `#[serde(with = "crate::snapshot::rng")]`: a [`ChaCha8Rng`](rand_chacha::ChaCha8Rng) as its
/// 32-byte key, stream and word position, which restores it bit for bit (as `wary_rl::rng::RngState`).
pub(crate) mod rng {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub(crate) fn serialize<S: Serializer>(r: &ChaCha8Rng, s: S) -> Result<S::Ok, S::Error> {
        (r.get_seed(), r.get_stream(), r.get_word_pos()).serialize(s)
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<ChaCha8Rng, D::Error> {
        let (seed, stream, word_pos) = <([u8; 32], u64, u128)>::deserialize(d)?;
        let mut r = ChaCha8Rng::from_seed(seed);
        r.set_stream(stream);
        r.set_word_pos(word_pos);
        Ok(r)
    }
}
