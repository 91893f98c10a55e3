//! Exact snapshots of a [`LocomotionTask`]: [`LocomotionTask::snapshot`] and
//! [`LocomotionTask::restore`].
//!
//! A snapshot holds everything that influences the task's future, so that a task restored from it
//! steps bit for bit as the snapshotted one would have (`tests/snapshot.rs`):
//!
//! - every env's bookkeeping (its `ChaCha8Rng` stream as key, stream and word position; FTG phases;
//!   command; clock, push and resample timers; histories; curriculum level; spawn; last state,
//!   contacts, rewards and done flags; pending deferred reset),
//! - every env's [`NoiseField`] (stream, partition, clock, fixed regions),
//! - the [`TaskStats`] and the deferred-reset mode,
//! - every rapier world ([`RobotWorld::snapshot`](crate::world::RobotWorld::snapshot)): bodies,
//!   colliders, joints with their warm-start impulses, islands, broad phase and the narrow phase's
//!   contact manifolds with their warm-start impulses. The shared terrain heightfield is not stored:
//!   it is rebuilt from the config and seed.
//!
//! Format (postcard, see `crate::snapshot`): the tag [`SNAPSHOT_FORMAT`] (snapshots of the previous
//! [`SNAPSHOT_FORMAT_V4`], [`SNAPSHOT_FORMAT_V3`], [`SNAPSHOT_FORMAT_V2`] and [`SNAPSHOT_FORMAT_V1`]
//! still restore), then a header (the whole
//! [`TaskConfig`], the seed, a 64-bit FNV-1a hash of the terrain heights' bits, the env count and
//! envs per world), then the body (stats, mode, envs, noise fields, and one byte string per world).
//! [`LocomotionTask::restore`] checks the tag and the header before it changes anything and names
//! the first part that does not fit (`format`, `config.physics`, `seed`, `terrain`, `num_envs`,
//! `worlds[k]`, ...).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{Env, HealthConfig, LocomotionTask, TaskConfig, TaskStats};
use crate::SimError;
use crate::noise::{NoiseField, RegionNoiseConfig, legacy};

/// The format tag every task snapshot starts with; bumped whenever the layout changes.
///
/// - `wary-sim/task-snapshot-6`: spawns moved to a random distance before the cover
///   ([`CommandConfig::cover_approach`](crate::task::CommandConfig::cover_approach)) and covers
///   whose hidden hazard ends the episode on entry
///   ([`TerminationConfig::hidden_cover`](crate::task::TerminationConfig::hidden_cover)).
/// - [`SNAPSHOT_FORMAT_V5`], [`SNAPSHOT_FORMAT_V4`], [`SNAPSHOT_FORMAT_V3`],
///   [`SNAPSHOT_FORMAT_V2`] and [`SNAPSHOT_FORMAT_V1`]: still read.
pub const SNAPSHOT_FORMAT: &str = "wary-sim/task-snapshot-6";

/// The format with covers laid at their hazard's edge
/// ([`HazardCover::at_edge`](crate::noise::HazardCover::at_edge)) and a clear path for an episode
/// without a cover ([`CommandConfig::clear_path`](crate::task::CommandConfig::clear_path)), written
/// before spawns could move before the cover and before entering a cover could end an episode.
/// [`LocomotionTask::restore`] still reads it: its spawns stay where the curriculum put them and only
/// pits end episodes, as it ran.
pub const SNAPSHOT_FORMAT_V5: &str = "wary-sim/task-snapshot-5";

/// The format with covers that hide their hazard
/// ([`HazardCover::hide`](crate::noise::HazardCover::hide) and every [`NoiseField`]'s phantom floor)
/// or look for safe ground ([`HazardCover::safe`](crate::noise::HazardCover::safe)), written before
/// covers could be laid at a hazard's edge and before clear paths. [`LocomotionTask::restore`] still
/// reads it: its covers are centred on their hazard and an episode without one walks straight ahead,
/// as it ran.
pub const SNAPSHOT_FORMAT_V4: &str = "wary-sim/task-snapshot-4";

/// The format with persistent noise and the hazard cover
/// ([`RegionNoiseConfig::persistence_cell`](crate::noise::RegionNoiseConfig::persistence_cell),
/// [`RegionNoiseConfig::cover`](crate::noise::RegionNoiseConfig::cover), and both in every
/// [`NoiseField`]), written before covers could hide. [`LocomotionTask::restore`] still reads it: its
/// covers are honest, as it ran.
pub const SNAPSHOT_FORMAT_V3: &str = "wary-sim/task-snapshot-3";

/// The format with the health check (config `health`,
/// [`Contacts::penetration`](crate::world::Contacts::penetration), `DoneFlags::implausible`, the
/// `implausible_*` counters of [`TaskStats`]), written before persistent noise and the hazard cover.
/// [`LocomotionTask::restore`] still reads it: its noise is per-read, without a cover, as it ran.
pub const SNAPSHOT_FORMAT_V2: &str = "wary-sim/task-snapshot-2";

/// The first exact format, written before the health check. [`LocomotionTask::restore`] still reads
/// it: the restored task continues exactly as the old one would have, except that the health check
/// (this task's `health` config) now runs; the new fields start empty (no penetration, no quarantine,
/// zero quarantine counters). Its noise is per-read, without a cover (see [`SNAPSHOT_FORMAT_V2`]).
pub const SNAPSHOT_FORMAT_V1: &str = "wary-sim/task-snapshot-1";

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

/// The layouts of [`SNAPSHOT_FORMAT_V1`]: the current ones without the health check's fields.
mod v1 {
    use glam::Vec3;
    use rand_chacha::ChaCha8Rng;
    use serde::{Deserialize, Serialize};

    use super::OldCommands;
    use super::old_commands::{CommandConfig, TerminationConfig};
    use crate::gait::{Ftg, GaitConfig};
    use crate::noise::legacy::RegionNoiseConfig;
    use crate::robot::{NUM_JOINTS, NUM_LEGS, RobotConfig};
    use crate::task::reward::{RewardTerms, RewardWeights};
    use crate::task::{CommandKind, HealthConfig, RandomizationConfig};
    use crate::task::{
        DoneFlags as NewDone, Env as NewEnv, TaskConfig as NewConfig, TaskStats as NewStats,
    };
    use crate::terrain::TerrainConfig;
    use crate::world::{Contacts as NewContacts, PhysicsConfig, RobotState};

    #[derive(Serialize, Deserialize)]
    pub(super) struct TaskConfig {
        num_envs: usize,
        robots_per_world: usize,
        robot: RobotConfig,
        physics: PhysicsConfig,
        gait: GaitConfig,
        terrain: TerrainConfig,
        curriculum: bool,
        max_init_level: usize,
        noise: RegionNoiseConfig,
        commands: CommandConfig,
        rewards: RewardWeights,
        termination: TerminationConfig,
        randomization: RandomizationConfig,
    }

    #[derive(Serialize, Deserialize)]
    pub(super) struct Header {
        pub(super) config: TaskConfig,
        pub(super) seed: u64,
        pub(super) terrain_hash: u64,
        pub(super) num_envs: u64,
        pub(super) per_world: u64,
    }

    #[derive(Serialize, Deserialize)]
    pub(super) struct TaskStats {
        steps: u64,
        terminations: u64,
        timeouts: u64,
        non_finite_resets: u64,
    }

    #[derive(Serialize, Deserialize)]
    struct Contacts {
        foot: [bool; NUM_LEGS],
        foot_force: [Vec3; NUM_LEGS],
        foot_normal: [Vec3; NUM_LEGS],
        thigh: [bool; NUM_LEGS],
        shank: [bool; NUM_LEGS],
        base: bool,
    }

    #[derive(Serialize, Deserialize)]
    struct DoneFlags {
        base_contact: bool,
        tilt: bool,
        fall: bool,
        timeout: bool,
        non_finite: bool,
    }

    #[derive(Serialize, Deserialize)]
    pub(super) struct Env {
        #[serde(with = "crate::snapshot::rng")]
        rng: ChaCha8Rng,
        ftg: Ftg,
        state: RobotState,
        contacts: Contacts,
        command: [f32; 3],
        kind: CommandKind,
        goal_speed: f32,
        time: f32,
        next_resample: f32,
        next_push: f32,
        push_until: f32,
        level: usize,
        column: usize,
        spawn: Vec3,
        spawn_ground: f32,
        friction: f32,
        targets: [f32; NUM_JOINTS],
        actions: [[f32; 16]; 2],
        pos_err_hist: [[f32; NUM_JOINTS]; 2],
        vel_hist: [[f32; NUM_JOINTS]; 2],
        last_qd: [f32; NUM_JOINTS],
        air_time: [f32; NUM_LEGS],
        last_contact: [bool; NUM_LEGS],
        done: DoneFlags,
        reward: f32,
        terms: RewardTerms,
        torques: [f32; NUM_JOINTS],
        external_force: Vec3,
        external_torque: Vec3,
        actions_in: [f32; 16],
        pending_reset: bool,
    }

    /// Move the fields both layouts share, by name.
    macro_rules! convert {
        ($from:ident, $to:ident { $($extra:tt)* } [$($f:ident),*]) => {
            $to { $($f: $from.$f,)* $($extra)* }
        };
    }
    pub(super) use convert;

    macro_rules! config_fields {
        ($from:ident, $to:ident { $($extra:tt)* }) => {
            convert!($from, $to { $($extra)* } [num_envs, robots_per_world, robot, physics, gait,
                terrain, curriculum, max_init_level, rewards, randomization])
        };
    }

    macro_rules! env_fields {
        ($from:ident, $to:ident { $($extra:tt)* }) => {
            convert!($from, $to { $($extra)* } [rng, ftg, state, command, kind, goal_speed, time,
                next_resample, next_push, push_until, level, column, spawn, spawn_ground, friction,
                targets, actions, pos_err_hist, vel_hist, last_qd, air_time, last_contact, reward,
                terms, torques, external_force, external_torque, actions_in, pending_reset])
        };
    }

    impl TaskConfig {
        /// The current config, with the health check of `health`.
        pub(super) fn upgrade(self, health: HealthConfig) -> crate::task::TaskConfig {
            let (noise, commands) = (self.noise.upgrade(), self.commands.upgrade());
            let termination = self.termination.upgrade();
            config_fields!(
                self,
                NewConfig {
                    health,
                    noise,
                    commands,
                    termination
                }
            )
        }
    }

    impl TaskStats {
        pub(super) fn upgrade(self) -> crate::task::TaskStats {
            convert!(self, NewStats { ..Default::default() }
                [steps, terminations, timeouts, non_finite_resets])
        }
    }

    impl Env {
        pub(super) fn upgrade(self) -> crate::task::Env {
            let (contacts, done) = (self.contacts, self.done);
            let c = convert!(contacts, NewContacts { penetration: 0.0 }
                [foot, foot_force, foot_normal, thigh, shank, base]);
            let d = convert!(done, NewDone { implausible: None }
                [base_contact, tilt, fall, timeout, non_finite]);
            env_fields!(
                self,
                NewEnv {
                    contacts: c,
                    done: d
                }
            )
        }
    }

    #[cfg(test)]
    impl TaskConfig {
        /// The old config of `c` (its health config dropped).
        pub(super) fn downgrade(c: crate::task::TaskConfig) -> Self {
            let noise = RegionNoiseConfig::downgrade(c.noise);
            let commands = CommandConfig::downgrade(c.commands);
            let termination = TerminationConfig::downgrade(c.termination);
            config_fields!(
                c,
                TaskConfig {
                    noise,
                    commands,
                    termination
                }
            )
        }
    }

    #[cfg(test)]
    impl TaskStats {
        pub(super) fn downgrade(s: crate::task::TaskStats) -> Self {
            convert!(s, TaskStats {} [steps, terminations, timeouts, non_finite_resets])
        }
    }

    #[cfg(test)]
    impl Env {
        /// The old layout of `e` (its health-check fields dropped).
        pub(super) fn downgrade(e: &crate::task::Env) -> Self {
            let bytes = postcard::to_stdvec(e).expect("serializes");
            let e: crate::task::Env = postcard::from_bytes(&bytes).expect("decodes");
            let (contacts, done) = (e.contacts, e.done);
            let c = convert!(contacts, Contacts {}
                [foot, foot_force, foot_normal, thigh, shank, base]);
            let d = convert!(done, DoneFlags {}
                [base_contact, tilt, fall, timeout, non_finite]);
            env_fields!(
                e,
                Env {
                    contacts: c,
                    done: d
                }
            )
        }
    }
}

#[derive(Deserialize)]
struct BodyV1 {
    stats: v1::TaskStats,
    deferred_reset: bool,
    envs: Vec<v1::Env>,
    noise: Vec<crate::noise::legacy::NoiseField>,
    worlds: Vec<Vec<u8>>,
}

/// A command config layout of an old format.
trait OldCommands: Sized {
    /// The current config, with the settings the old format did not have turned off.
    fn upgrade(self) -> crate::task::CommandConfig;

    /// The old layout of `c` (the newer settings dropped; tests write old snapshots).
    #[cfg(test)]
    fn downgrade(c: crate::task::CommandConfig) -> Self;
}

/// The command configs of formats 1-3, before
/// [`CommandConfig::toward_cover`](crate::task::CommandConfig::toward_cover), of format 4, before
/// [`CommandConfig::clear_path`](crate::task::CommandConfig::clear_path), and of format 5, before
/// [`CommandConfig::cover_approach`](crate::task::CommandConfig::cover_approach). Upgraded, commands
/// are random (formats 1-3), an episode without a cover walks straight ahead (1-4) and spawns stay
/// (1-5), as those snapshots ran. And the termination config of formats 1-5, before
/// [`TerminationConfig::hidden_cover`](crate::task::TerminationConfig::hidden_cover).
mod old_commands {
    use serde::{Deserialize, Serialize};

    use super::OldCommands;
    use super::v1::convert;
    use crate::task::{CommandConfig as NewCommands, TerminationConfig as NewTermination};

    /// Formats 1-3: random velocity and heading commands only.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub(super) struct CommandConfig {
        resample_seconds: f32,
        lin_vel_x: [f32; 2],
        lin_vel_y: [f32; 2],
        ang_vel_yaw: [f32; 2],
        heading_probability: f32,
        heading_gain: f32,
        zero_below: f32,
    }

    macro_rules! command_fields {
        ($from:ident, $to:ident { $($extra:tt)* }) => {
            convert!($from, $to { $($extra)* } [resample_seconds, lin_vel_x, lin_vel_y,
                ang_vel_yaw, heading_probability, heading_gain, zero_below])
        };
    }

    impl OldCommands for CommandConfig {
        /// The walks to a goal turned off; their speed range (unused then) is today's default, as
        /// a config file written before it existed reads today.
        fn upgrade(self) -> NewCommands {
            let d = NewCommands::default();
            command_fields!(
                self,
                NewCommands {
                    toward_cover: 0.0,
                    toward_cover_speed: d.toward_cover_speed,
                    clear_path: false,
                    cover_approach: [0.0, 0.0]
                }
            )
        }

        #[cfg(test)]
        fn downgrade(c: NewCommands) -> Self {
            command_fields!(c, CommandConfig {})
        }
    }

    /// Format 4's layout: that of formats 1-3, then the walks to a goal (`toward_cover`,
    /// `toward_cover_speed`). Format-4 snapshots written before those settings existed (commit
    /// `a29bb2f` added them without a new tag) have the formats 1-3 layout and do not restore.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub(super) struct CommandConfigV4 {
        before: CommandConfig,
        toward_cover: f32,
        toward_cover_speed: [f32; 2],
    }

    impl OldCommands for CommandConfigV4 {
        fn upgrade(self) -> NewCommands {
            NewCommands {
                toward_cover: self.toward_cover,
                toward_cover_speed: self.toward_cover_speed,
                ..self.before.upgrade()
            }
        }

        #[cfg(test)]
        fn downgrade(c: NewCommands) -> Self {
            CommandConfigV4 {
                before: CommandConfig::downgrade(c),
                toward_cover: c.toward_cover,
                toward_cover_speed: c.toward_cover_speed,
            }
        }
    }

    /// The termination config of formats 1-5, before
    /// [`TerminationConfig::hidden_cover`](crate::task::TerminationConfig::hidden_cover).
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub(super) struct TerminationConfig {
        episode_seconds: f32,
        max_roll_pitch: f32,
        fall_depth: f32,
        base_contact: bool,
    }

    impl TerminationConfig {
        /// The current config: only the pit itself ends an episode.
        pub(super) fn upgrade(self) -> crate::task::TerminationConfig {
            convert!(self, NewTermination { hidden_cover: false }
                [episode_seconds, max_roll_pitch, fall_depth, base_contact])
        }

        /// The old layout of `c` (its `hidden_cover` dropped).
        #[cfg(test)]
        pub(super) fn downgrade(c: crate::task::TerminationConfig) -> Self {
            convert!(c, TerminationConfig {}
                [episode_seconds, max_roll_pitch, fall_depth, base_contact])
        }
    }

    /// Format 5's layout: that of format 4, then `clear_path` (postcard writes a nested struct's
    /// fields in place, as if they were this one's).
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub(super) struct CommandConfigV5 {
        before: CommandConfigV4,
        clear_path: bool,
    }

    impl OldCommands for CommandConfigV5 {
        fn upgrade(self) -> NewCommands {
            NewCommands {
                clear_path: self.clear_path,
                ..self.before.upgrade()
            }
        }

        #[cfg(test)]
        fn downgrade(c: NewCommands) -> Self {
            CommandConfigV5 {
                before: CommandConfigV4::downgrade(c),
                clear_path: c.clear_path,
            }
        }
    }
}

/// The layouts of [`SNAPSHOT_FORMAT_V2`] to [`SNAPSHOT_FORMAT_V5`]: the current ones with an older
/// noise layout, `N` for the config and `F` for the fields (`crate::noise::legacy` before persistent
/// noise and the cover, `crate::noise::legacy::v3` before covers could hide,
/// `crate::noise::legacy::v4` before they could be laid at a hazard's edge, the current ones for
/// format 5), and an older command layout `C` (formats 2-3: before the walks to a goal; format 4:
/// before clear paths; format 5: before spawns could move before the cover).
mod old_noise {
    use serde::{Deserialize, Serialize};

    use super::OldCommands;
    use super::old_commands::{CommandConfig, TerminationConfig};
    use super::v1::convert;
    use crate::gait::GaitConfig;
    use crate::noise::RegionNoiseConfig;
    use crate::robot::RobotConfig;
    use crate::task::reward::RewardWeights;
    use crate::task::{Env, HealthConfig, RandomizationConfig, TaskConfig as NewConfig, TaskStats};
    use crate::terrain::TerrainConfig;
    use crate::world::PhysicsConfig;

    #[derive(Serialize, Deserialize)]
    pub(super) struct TaskConfig<N, C = CommandConfig> {
        num_envs: usize,
        robots_per_world: usize,
        robot: RobotConfig,
        physics: PhysicsConfig,
        gait: GaitConfig,
        terrain: TerrainConfig,
        curriculum: bool,
        max_init_level: usize,
        noise: N,
        commands: C,
        rewards: RewardWeights,
        termination: TerminationConfig,
        randomization: RandomizationConfig,
        health: HealthConfig,
    }

    macro_rules! config_fields {
        ($from:ident, $to:ident { $($extra:tt)* }) => {
            convert!($from, $to { $($extra)* } [num_envs, robots_per_world, robot, physics, gait,
                terrain, curriculum, max_init_level, rewards, randomization, health])
        };
    }

    impl<N, C: OldCommands> TaskConfig<N, C> {
        /// The current config, its noise config upgraded by `upgrade`.
        pub(super) fn upgrade(self, upgrade: impl FnOnce(N) -> RegionNoiseConfig) -> NewConfig {
            let (noise, commands) = (upgrade(self.noise), self.commands.upgrade());
            let termination = self.termination.upgrade();
            config_fields!(
                self,
                NewConfig {
                    noise,
                    commands,
                    termination
                }
            )
        }

        /// The old config of `c`, its noise config downgraded by `downgrade`.
        #[cfg(test)]
        pub(super) fn downgrade(
            c: NewConfig,
            downgrade: impl FnOnce(RegionNoiseConfig) -> N,
        ) -> Self {
            let (noise, commands) = (downgrade(c.noise), C::downgrade(c.commands));
            let termination = TerminationConfig::downgrade(c.termination);
            config_fields!(
                c,
                TaskConfig {
                    noise,
                    commands,
                    termination
                }
            )
        }
    }

    #[derive(Serialize, Deserialize)]
    pub(super) struct Header<N, C = CommandConfig> {
        pub(super) config: TaskConfig<N, C>,
        pub(super) seed: u64,
        pub(super) terrain_hash: u64,
        pub(super) num_envs: u64,
        pub(super) per_world: u64,
    }

    #[derive(Deserialize)]
    pub(super) struct Body<F> {
        pub(super) stats: TaskStats,
        pub(super) deferred_reset: bool,
        pub(super) envs: Vec<Env>,
        pub(super) noise: Vec<F>,
        pub(super) worlds: Vec<Vec<u8>>,
    }
}

/// The command layout of formats 1-3.
type OldCommands13 = old_commands::CommandConfig;

fn header_error(e: postcard::Error) -> SimError {
    bad("header", format!("does not decode: {e}"))
}

fn body_error(e: postcard::Error) -> SimError {
    bad("body", format!("does not decode: {e}"))
}

/// The header of an [`old_noise`] format with command layout `C`, its noise config upgraded by
/// `upgrade`, and the bytes after it.
fn old_noise_header<
    N: serde::de::DeserializeOwned,
    C: OldCommands + serde::de::DeserializeOwned,
>(
    bytes: &[u8],
    upgrade: impl FnOnce(N) -> RegionNoiseConfig,
) -> Result<(Header, &[u8]), SimError> {
    let (h, rest) =
        postcard::take_from_bytes::<old_noise::Header<N, C>>(bytes).map_err(header_error)?;
    let h = Header {
        config: h.config.upgrade(upgrade),
        seed: h.seed,
        terrain_hash: h.terrain_hash,
        num_envs: h.num_envs,
        per_world: h.per_world,
    };
    Ok((h, rest))
}

/// The body of an [`old_noise`] format, its noise fields upgraded by `upgrade`.
fn old_noise_body<F: serde::de::DeserializeOwned>(
    bytes: &[u8],
    upgrade: impl FnMut(F) -> NoiseField,
) -> Result<Body, SimError> {
    let b: old_noise::Body<F> = postcard::from_bytes(bytes).map_err(body_error)?;
    Ok(Body {
        stats: b.stats,
        deferred_reset: b.deferred_reset,
        envs: b.envs,
        noise: b.noise.into_iter().map(upgrade).collect(),
        worlds: b.worlds,
    })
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

/// The format number (1-6), header and body bytes of `bytes`; a format-1 config gets the health
/// check `health`, which that format did not have.
fn read_header(bytes: &[u8], health: HealthConfig) -> Result<(u8, Header, &[u8]), SimError> {
    let (format, rest) = postcard::take_from_bytes::<String>(bytes)
        .map_err(|e| bad("format", format!("does not decode: {e}")))?;
    let known = [
        SNAPSHOT_FORMAT_V1,
        SNAPSHOT_FORMAT_V2,
        SNAPSHOT_FORMAT_V3,
        SNAPSHOT_FORMAT_V4,
        SNAPSHOT_FORMAT_V5,
        SNAPSHOT_FORMAT,
    ];
    let Some(k) = known.iter().position(|&f| f == format) else {
        let older: Vec<String> = known[..5].iter().rev().map(|f| format!("{f:?}")).collect();
        return Err(bad(
            "format",
            format!(
                "is {format:?}, expected {SNAPSHOT_FORMAT:?} (or {})",
                older.join(", ")
            ),
        ));
    };
    let (h, rest) = match k + 1 {
        1 => {
            let (h, rest) = postcard::take_from_bytes::<v1::Header>(rest).map_err(header_error)?;
            let h = Header {
                config: h.config.upgrade(health),
                seed: h.seed,
                terrain_hash: h.terrain_hash,
                num_envs: h.num_envs,
                per_world: h.per_world,
            };
            (h, rest)
        }
        2 => old_noise_header::<_, OldCommands13>(rest, legacy::RegionNoiseConfig::upgrade)?,
        3 => old_noise_header::<_, OldCommands13>(rest, legacy::v3::RegionNoiseConfig::upgrade)?,
        4 => old_noise_header::<_, old_commands::CommandConfigV4>(
            rest,
            legacy::v4::RegionNoiseConfig::upgrade,
        )?,
        5 => old_noise_header::<RegionNoiseConfig, old_commands::CommandConfigV5>(rest, |n| n)?,
        _ => postcard::take_from_bytes::<Header>(rest).map_err(header_error)?,
    };
    Ok((k as u8 + 1, h, rest))
}

/// The config and seed a task snapshot ([`LocomotionTask::snapshot`], any format
/// [`LocomotionTask::restore`] reads) was written with, in today's layout: the config a task must
/// be built with to restore it. Only the format tag and the header are read, so the start of a
/// snapshot is enough. A format-1 snapshot, written before the health check, gets the default one.
///
/// # Errors
/// [`SimError::Snapshot`] naming `format` or `header` if they do not decode.
pub fn snapshot_config(bytes: &[u8]) -> Result<(TaskConfig, u64), SimError> {
    let (_, h, _) = read_header(bytes, HealthConfig::default())?;
    Ok((h.config, h.seed))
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
        let (format, h, rest) = read_header(bytes, self.cfg.health)?;
        let (v1, v2, v3, v4) = (format == 1, format == 2, format == 3, format == 4);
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
        let body: Body = if v1 {
            let b: BodyV1 = postcard::from_bytes(rest).map_err(body_error)?;
            Body {
                stats: b.stats.upgrade(),
                deferred_reset: b.deferred_reset,
                envs: b.envs.into_iter().map(v1::Env::upgrade).collect(),
                noise: b.noise.into_iter().map(|f| f.upgrade()).collect(),
                worlds: b.worlds,
            }
        } else if v2 {
            old_noise_body(rest, legacy::NoiseField::upgrade)?
        } else if v3 {
            old_noise_body(rest, legacy::v3::NoiseField::upgrade)?
        } else if v4 {
            old_noise_body(rest, legacy::v4::NoiseField::upgrade)?
        } else {
            postcard::from_bytes(rest).map_err(body_error)?
        };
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::{Observations, StepOutputs};
    use crate::terrain::TerrainConfig;

    fn cfg() -> TaskConfig {
        let mut c = TaskConfig {
            num_envs: 3,
            robots_per_world: 2,
            terrain: TerrainConfig {
                resolution: 0.1,
                tile_size: 4.0,
                levels: 2,
                columns: 2,
                border: 2.0,
                ..TerrainConfig::default()
            },
            max_init_level: 1,
            ..TaskConfig::default()
        };
        c.termination.episode_seconds = 0.5;
        c.randomization.push_interval = 0.2;
        c
    }

    /// `task`'s state in the old format, as the code before the health check wrote it.
    fn snapshot_v1(task: &LocomotionTask) -> Vec<u8> {
        #[derive(Serialize)]
        struct BodyV1 {
            stats: v1::TaskStats,
            deferred_reset: bool,
            envs: Vec<v1::Env>,
            noise: Vec<crate::noise::legacy::NoiseField>,
            worlds: Vec<Vec<u8>>,
        }
        let header = v1::Header {
            config: v1::TaskConfig::downgrade(task.cfg.clone()),
            seed: task.seed,
            terrain_hash: terrain_hash(task),
            num_envs: task.num_envs as u64,
            per_world: task.per_world as u64,
        };
        let body = BodyV1 {
            stats: v1::TaskStats::downgrade(task.stats),
            deferred_reset: task.deferred_reset,
            envs: task.all_envs().map(v1::Env::downgrade).collect(),
            noise: task
                .noise
                .iter()
                .map(crate::noise::legacy::NoiseField::downgrade)
                .collect(),
            worlds: task.groups.iter().map(|g| g.world.snapshot()).collect(),
        };
        let mut out = postcard::to_stdvec(SNAPSHOT_FORMAT_V1).unwrap();
        out.extend(postcard::to_stdvec(&header).unwrap());
        out.extend(postcard::to_stdvec(&body).unwrap());
        out
    }

    /// `task`'s state in an [`old_noise`] format tagged `format`, its noise downgraded by `config`
    /// and `field` and its commands to layout `C`, as the code of that format wrote it.
    fn snapshot_old_noise<N: Serialize, F: Serialize, C: OldCommands + Serialize>(
        task: &LocomotionTask,
        format: &str,
        config: impl FnOnce(RegionNoiseConfig) -> N,
        field: impl FnMut(&NoiseField) -> F,
    ) -> Vec<u8> {
        #[derive(Serialize)]
        struct BodyRef<'a, F> {
            stats: &'a TaskStats,
            deferred_reset: bool,
            envs: Vec<&'a Env>,
            noise: Vec<F>,
            worlds: Vec<Vec<u8>>,
        }
        let header = old_noise::Header::<N, C> {
            config: old_noise::TaskConfig::downgrade(task.cfg.clone(), config),
            seed: task.seed,
            terrain_hash: terrain_hash(task),
            num_envs: task.num_envs as u64,
            per_world: task.per_world as u64,
        };
        let body = BodyRef {
            stats: &task.stats,
            deferred_reset: task.deferred_reset,
            envs: task.all_envs().collect(),
            noise: task.noise.iter().map(field).collect(),
            worlds: task.groups.iter().map(|g| g.world.snapshot()).collect(),
        };
        let mut out = postcard::to_stdvec(format).unwrap();
        out.extend(postcard::to_stdvec(&header).unwrap());
        out.extend(postcard::to_stdvec(&body).unwrap());
        out
    }

    /// `task`'s state in the format before persistent noise, as the code of that time wrote it.
    fn snapshot_v2(task: &LocomotionTask) -> Vec<u8> {
        snapshot_old_noise::<_, _, OldCommands13>(
            task,
            SNAPSHOT_FORMAT_V2,
            legacy::RegionNoiseConfig::downgrade,
            legacy::NoiseField::downgrade,
        )
    }

    /// `task`'s state in format 3, as the code before covers could hide wrote it.
    fn snapshot_v3(task: &LocomotionTask) -> Vec<u8> {
        snapshot_old_noise::<_, _, OldCommands13>(
            task,
            SNAPSHOT_FORMAT_V3,
            legacy::v3::RegionNoiseConfig::downgrade,
            legacy::v3::NoiseField::downgrade,
        )
    }

    /// `task`'s state in format 4, as the code before covers could be laid at a hazard's edge wrote
    /// it.
    fn snapshot_v4(task: &LocomotionTask) -> Vec<u8> {
        snapshot_old_noise::<_, _, old_commands::CommandConfigV4>(
            task,
            SNAPSHOT_FORMAT_V4,
            legacy::v4::RegionNoiseConfig::downgrade,
            legacy::v4::NoiseField::downgrade,
        )
    }

    /// `task`'s state in format 5, as the code before spawns could move before the cover wrote it.
    fn snapshot_v5(task: &LocomotionTask) -> Vec<u8> {
        snapshot_old_noise::<_, _, old_commands::CommandConfigV5>(
            task,
            SNAPSHOT_FORMAT_V5,
            |n| n,
            NoiseField::clone,
        )
    }

    /// A task of config `c` (seed 2), stepped 30 times, written by `write` in an old format: the
    /// bytes restore into a fresh task of the same config, which then continues bit for bit and
    /// snapshots as the original does. Returns the old bytes.
    fn assert_restores_exactly(
        c: &TaskConfig,
        write: impl Fn(&LocomotionTask) -> Vec<u8>,
    ) -> Vec<u8> {
        let mut a = LocomotionTask::new(c.clone(), 2).unwrap();
        for k in 0..30 {
            step_bits(&mut a, k);
        }
        if c.noise.cover.probability > 0.0 {
            assert!(a.noise.iter().any(|f| f.cover().is_some()));
        }
        let old = write(&a);
        let mut b = LocomotionTask::new(c.clone(), 2).unwrap();
        b.restore(&old).unwrap();
        assert_eq!(a.stats(), b.stats());
        for k in 30..60 {
            assert!(step_bits(&mut a, k) == step_bits(&mut b, k), "step {k}");
        }
        assert!(a.snapshot() == b.snapshot());
        old
    }

    /// `old` does not restore into `other`, and the error names `field`.
    fn assert_refused(mut other: LocomotionTask, old: &[u8], field: &str) {
        match other.restore(old) {
            Err(SimError::Snapshot { field: f, .. }) => assert_eq!(f, field),
            r => panic!("{r:?}"),
        }
    }

    /// A snapshot in format 5 (covers at their hazard's edge, clear paths) restores and continues bit
    /// for bit; a task whose spawns move before the cover is another config.
    #[test]
    fn a_format_5_snapshot_still_restores_exactly() {
        let mut c = cfg();
        c.noise.persistence_cell = 0.1;
        c.noise.cover.probability = 1.0;
        c.noise.cover.hide = 0.5;
        c.noise.cover.at_edge = true;
        c.commands.toward_cover = 1.0;
        c.commands.clear_path = true;
        let old = assert_restores_exactly(&c, snapshot_v5);
        // Format 5 wrote the command config as today's without the trailing `cover_approach`
        // (two f32, 8 bytes).
        let now = postcard::to_stdvec(&c.commands).unwrap();
        let v5 =
            postcard::to_stdvec(&old_commands::CommandConfigV5::downgrade(c.commands)).unwrap();
        assert_eq!(v5, now[..now.len() - 8]);
        let mut d = c.clone();
        d.termination.hidden_cover = true;
        assert_refused(
            LocomotionTask::new(d, 2).unwrap(),
            &old,
            "config.termination",
        );
        c.commands.cover_approach = [0.5, 2.0];
        assert_refused(LocomotionTask::new(c, 2).unwrap(), &old, "config.commands");
    }

    /// A snapshot in format 4 (covers that hide and look for safe ground) restores and continues bit
    /// for bit; a task whose covers are laid at the hazard's edge is another config.
    #[test]
    fn a_format_4_snapshot_still_restores_exactly() {
        let mut c = cfg();
        c.noise.persistence_cell = 0.1;
        c.noise.cover.probability = 1.0;
        c.noise.cover.hide = 0.5;
        c.noise.cover.safe = 0.3;
        c.commands.toward_cover = 0.75;
        let old = assert_restores_exactly(&c, snapshot_v4);
        // Format 4 wrote the command config as today's up to `toward_cover_speed` (52 bytes: six
        // f32 and four [f32; 2]).
        let now = postcard::to_stdvec(&c.commands).unwrap();
        let v4 =
            postcard::to_stdvec(&old_commands::CommandConfigV4::downgrade(c.commands)).unwrap();
        assert_eq!(v4, now[..52]);
        c.noise.cover.at_edge = true;
        assert_refused(LocomotionTask::new(c, 2).unwrap(), &old, "config.noise");
    }

    /// A snapshot in format 3 (persistent noise and an honest cover in every episode) restores and
    /// continues bit for bit; a task whose covers hide is another config.
    #[test]
    fn a_format_3_snapshot_still_restores_exactly() {
        let mut c = cfg();
        c.noise.persistence_cell = 0.1;
        c.noise.cover.probability = 1.0;
        let old = assert_restores_exactly(&c, snapshot_v3);
        c.noise.cover.hide = 0.5;
        assert_refused(LocomotionTask::new(c, 2).unwrap(), &old, "config.noise");
    }

    /// A snapshot in the format before persistent noise (per-read noise, no cover, as the task of
    /// the default config) restores and continues bit for bit.
    #[test]
    fn a_format_2_snapshot_still_restores_exactly() {
        let old = assert_restores_exactly(&cfg(), snapshot_v2);
        // Formats 1-3 wrote the command config as today's first seven fields (40 bytes: four f32
        // and three [f32; 2]); the walks to a goal came with format 4.
        let commands = cfg().commands;
        let now = postcard::to_stdvec(&commands).unwrap();
        assert_eq!(
            postcard::to_stdvec(&OldCommands13::downgrade(commands)).unwrap(),
            now[..40]
        );
        let mut toward = cfg();
        toward.commands.toward_cover = 0.5;
        assert_refused(
            LocomotionTask::new(toward, 2).unwrap(),
            &old,
            "config.commands",
        );
        // A task with persistent noise is another config: refused, naming the field.
        let mut c = cfg();
        c.noise.persistence_cell = 0.1;
        assert_refused(LocomotionTask::new(c, 2).unwrap(), &old, "config.noise");
    }

    fn step_bits(task: &mut LocomotionTask, k: usize) -> Vec<u32> {
        let n = task.num_envs();
        let actions: Vec<f32> = (0..n * task.action_dim())
            .map(|i| ((i * 7 + k * 13) as f32 * 0.37).sin())
            .collect();
        let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
        task.step(
            &actions,
            StepOutputs {
                reward: &mut r,
                terminated: &mut te,
                truncated: &mut tr,
            },
        );
        let mut p = vec![0.0; n * super::super::obs::PROPRIO_DIM];
        let mut h = vec![0.0; n * super::super::obs::HEIGHTS_DIM];
        let mut hn = h.clone();
        let mut hm = h.clone();
        let mut s = vec![0.0; n * super::super::obs::PRIVILEGED_DIM];
        task.observe(Observations {
            proprio: &mut p,
            heights_true: &mut h,
            heights_noisy: &mut hn,
            heights_missing: &mut hm,
            privileged: &mut s,
        });
        p.iter()
            .chain(&hn)
            .chain(&s)
            .chain(&r)
            .map(|v| v.to_bits())
            .chain(te.iter().chain(&tr).map(|&b| b as u32))
            .collect()
    }

    /// A snapshot in the format before the health check restores and continues bit for bit.
    #[test]
    fn a_format_1_snapshot_still_restores_exactly() {
        let old = assert_restores_exactly(&cfg(), snapshot_v1);
        // The old header is still checked.
        assert_refused(LocomotionTask::new(cfg(), 3).unwrap(), &old, "seed");
    }
}
