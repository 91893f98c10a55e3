//! Exact snapshots of a [`LocomotionTask`]: [`LocomotionTask::snapshot`] and
//! [`LocomotionTask::restore`].
//!
//! A snapshot holds everything that influences the task's future, so that a task restored from it
//! steps bit for bit as the snapshotted one would have (`tests/snapshot.rs`):
//!
//! - every env's bookkeeping (its `ChaCha8Rng` stream as key, stream and word position; FTG phases;
//!   command; clock, push and resample timers; histories; curriculum level; spawn; last state,
//!   contacts, rewards and done flags; pending deferred reset),
//! - every env's [`NoiseField`](crate::noise::NoiseField) (stream, partition, clock, fixed regions),
//! - the [`TaskStats`] and the deferred-reset mode,
//! - every rapier world ([`RobotWorld::snapshot`](crate::world::RobotWorld::snapshot)): bodies,
//!   colliders, joints with their warm-start impulses, islands, broad phase and the narrow phase's
//!   contact manifolds with their warm-start impulses. The shared terrain heightfield is not stored:
//!   it is rebuilt from the config and seed.
//!
//! Format (postcard, see `crate::snapshot`): the tag [`SNAPSHOT_FORMAT`], then a header (the whole
//! [`TaskConfig`], the seed, a 64-bit FNV-1a hash of the terrain heights' bits, the env count and
//! envs per world), then the body (stats, mode, envs, noise fields, and one byte string per world).
//! [`LocomotionTask::restore`] checks the tag and the header before it changes anything and names
//! the first part that does not fit (`format`, `config.physics`, `seed`, `terrain`, `num_envs`,
//! `worlds[k]`, ...).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Env, LocomotionTask, TaskConfig, TaskStats};
use crate::SimError;
use crate::noise::NoiseField;

/// The format tag every task snapshot starts with; bumped whenever the layout changes.
///
/// - `wary-sim/task-snapshot-2`: the health check (config `health`, [`Contacts::penetration`](crate::world::Contacts::penetration),
///   `DoneFlags::implausible`, the `implausible_*` counters of [`TaskStats`]).
/// - `wary-sim/task-snapshot-1`: the first exact format; no longer read.
pub const SNAPSHOT_FORMAT: &str = "wary-sim/task-snapshot-2";

#[derive(Serialize, Deserialize)]
struct Header {
    config: TaskConfig,
    seed: u64,
    terrain_hash: u64,
    num_envs: u64,
    per_world: u64,
}

#[derive(Serialize)]
struct BodyRef<'a> {
    stats: &'a TaskStats,
    deferred_reset: bool,
    envs: Vec<&'a Env>,
    noise: &'a [NoiseField],
    worlds: Vec<Vec<u8>>,
}

#[derive(Deserialize)]
struct Body {
    stats: TaskStats,
    deferred_reset: bool,
    envs: Vec<Env>,
    noise: Vec<NoiseField>,
    worlds: Vec<Vec<u8>>,
}

fn bad(field: impl Into<String>, reason: impl Into<String>) -> SimError {
    SimError::Snapshot {
        field: field.into(),
        reason: reason.into(),
    }
}

/// FNV-1a over the bits of every height.
fn terrain_hash(task: &LocomotionTask) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in task.terrain.grid().heights() {
        h = (h ^ v.to_bits() as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The first top-level config field that differs, if any.
fn config_difference(a: &TaskConfig, b: &TaskConfig) -> Option<&'static str> {
    macro_rules! fields {
        ($($f:ident),*) => {
            $(if a.$f != b.$f { return Some(stringify!($f)); })*
        };
    }
    fields!(
        num_envs,
        robots_per_world,
        robot,
        physics,
        gait,
        terrain,
        curriculum,
        max_init_level,
        noise,
        commands,
        rewards,
        termination,
        randomization,
        health
    );
    None
}

impl LocomotionTask {
    /// The task's complete state as bytes (see [`snapshot`](self) for what it holds and the format).
    /// Worlds are written in parallel; the bytes do not depend on the thread count.
    pub fn snapshot(&self) -> Vec<u8> {
        let header = Header {
            config: self.cfg.clone(),
            seed: self.seed,
            terrain_hash: terrain_hash(self),
            num_envs: self.num_envs as u64,
            per_world: self.per_world as u64,
        };
        let body = BodyRef {
            stats: &self.stats,
            deferred_reset: self.deferred_reset,
            envs: self.all_envs().collect(),
            noise: &self.noise,
            worlds: self.groups.par_iter().map(|g| g.world.snapshot()).collect(),
        };
        let mut out = postcard::to_stdvec(SNAPSHOT_FORMAT).expect("serializes");
        out.extend(postcard::to_stdvec(&header).expect("header serializes"));
        out.extend(postcard::to_stdvec(&body).expect("body serializes"));
        out
    }

    /// Put this task into the state of `bytes`, a [`LocomotionTask::snapshot`] of a task built with
    /// the same config, seed (terrain) and model: afterwards it continues exactly as that task would
    /// have. Worlds are decoded in parallel.
    ///
    /// # Errors
    /// [`SimError::Snapshot`] naming the part that does not decode or does not fit this task (wrong
    /// format tag, another config field, seed or terrain, env count, a malformed world or env). On
    /// error the task is unchanged.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let (format, rest) = postcard::take_from_bytes::<String>(bytes)
            .map_err(|e| bad("format", format!("does not decode: {e}")))?;
        if format != SNAPSHOT_FORMAT {
            return Err(bad(
                "format",
                format!("is {format:?}, expected {SNAPSHOT_FORMAT:?}"),
            ));
        }
        let (h, rest) = postcard::take_from_bytes::<Header>(rest)
            .map_err(|e| bad("header", format!("does not decode: {e}")))?;
        if let Some(f) = config_difference(&h.config, &self.cfg) {
            return Err(bad(
                format!("config.{f}"),
                "differs from this task's config",
            ));
        }
        if h.num_envs != self.num_envs as u64 || h.per_world != self.per_world as u64 {
            return Err(bad(
                "num_envs",
                format!(
                    "snapshot has {} envs ({} per world), this task {} ({})",
                    h.num_envs, h.per_world, self.num_envs, self.per_world
                ),
            ));
        }
        if h.seed != self.seed {
            return Err(bad(
                "seed",
                format!("snapshot of seed {}, this task has {}", h.seed, self.seed),
            ));
        }
        if h.terrain_hash != terrain_hash(self) {
            return Err(bad("terrain", "heights differ from this task's terrain"));
        }
        let body: Body =
            postcard::from_bytes(rest).map_err(|e| bad("body", format!("does not decode: {e}")))?;
        if body.envs.len() != self.num_envs
            || body.noise.len() != self.num_envs
            || body.worlds.len() != self.groups.len()
        {
            return Err(bad(
                "envs",
                format!(
                    "{} envs, {} noise fields and {} worlds for a task of {} envs in {} worlds",
                    body.envs.len(),
                    body.noise.len(),
                    body.worlds.len(),
                    self.num_envs,
                    self.groups.len()
                ),
            ));
        }
        let worlds = self
            .groups
            .par_iter()
            .zip(body.worlds.par_iter())
            .enumerate()
            .map(|(k, (g, b))| {
                g.world.decode(b).map_err(|e| match e {
                    SimError::Snapshot { reason, .. } => bad(format!("worlds[{k}]"), reason),
                    e => e,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.groups
            .par_iter_mut()
            .zip(worlds)
            .for_each(|(g, w)| g.world.apply(w));
        let mut envs = body.envs.into_iter();
        for g in &mut self.groups {
            for e in &mut g.envs {
                *e = envs.next().expect("counted above");
            }
        }
        self.noise = body.noise;
        self.stats = body.stats;
        self.deferred_reset = body.deferred_reset;
        Ok(())
    }
}
