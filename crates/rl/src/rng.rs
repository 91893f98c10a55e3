//! Seeded random streams and their exact save/restore.
//!
//! Every stream is a [`ChaCha8Rng`] derived from `(seed, stream index)`; its position is saved as the
//! seed, stream and word position, which restores it bit-for-bit.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Stream indices of the runner's own generators (environments use `ENV_BASE + index`).
pub mod streams {
    /// Policy action sampling.
    pub const ACTION: u64 = 1;
    /// Minibatch shuffling.
    pub const SHUFFLE: u64 = 2;
    /// Network initialisation.
    pub const INIT: u64 = 3;
    /// First environment stream.
    pub const ENV_BASE: u64 = 1 << 32;
}

/// The stream `index` of `seed`: independent of every other `(seed, index)` pair.
pub fn stream(seed: u64, index: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(index);
    r
}

/// The exact position of a [`ChaCha8Rng`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    /// The 32-byte key, hex.
    pub seed: String,
    /// Stream number.
    pub stream: u64,
    /// Word position, as a decimal string (u128).
    pub word_pos: String,
}

impl RngState {
    /// Capture `rng`.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        let seed = rng.get_seed().iter().map(|b| format!("{b:02x}")).collect();
        Self {
            seed,
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// Rebuild the generator; `None` if a field is malformed.
    pub fn restore(&self) -> Option<ChaCha8Rng> {
        if self.seed.len() != 64 {
            return None;
        }
        let mut key = [0u8; 32];
        for (i, k) in key.iter_mut().enumerate() {
            *k = u8::from_str_radix(self.seed.get(2 * i..2 * i + 2)?, 16).ok()?;
        }
        let mut r = ChaCha8Rng::from_seed(key);
        r.set_stream(self.stream);
        r.set_word_pos(self.word_pos.parse().ok()?);
        Some(r)
    }
}

/// Encode f64 values exactly (bit patterns, hex) for checkpoint metadata.
pub fn f64s_to_hex(xs: &[f64]) -> String {
    xs.iter()
        .map(|x| format!("{:016x}", x.to_bits()))
        .collect::<Vec<_>>()
        .join(",")
}

/// Decode [`f64s_to_hex`]; `None` if malformed.
pub fn hex_to_f64s(s: &str) -> Option<Vec<f64>> {
    if s.is_empty() {
        return Some(Vec::new());
    }
    s.split(',')
        .map(|h| u64::from_str_radix(h, 16).ok().map(f64::from_bits))
        .collect()
}
