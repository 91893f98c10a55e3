//! The locomotion task: N ANYmal-D robots on one shared terrain, stepped in parallel.
//!
//! - Envs are grouped [`TaskConfig::robots_per_world`] to a rapier world (16 by default: rapier batches
//!   independent robots' joints and contacts in SIMD lanes, ~1.9× faster per robot than one world each,
//!   `crates/sim/examples/world_layout.rs`); all worlds share the terrain heightfield through a
//!   reference-counted shape. The grouping is fixed by the config, never by the thread count.
//! - Envs are stepped with rayon; each env has its own `ChaCha8Rng` stream from `(seed, index)` and its
//!   own [`NoiseField`], so results are bit-identical for any rayon pool size.
//! - Observations are written into caller buffers ([`Observations`]) with the layouts of [`obs`].
//! - [`LocomotionTask::step`] applies actions for one policy step (decimation × physics steps), computes
//!   rewards ([`reward`]), terminations and time-outs, resets finished envs (with the terrain curriculum,
//!   command and domain randomisation) and leaves the post-reset state to observe. With
//!   [`LocomotionTask::set_deferred_reset`] the finished envs keep their final state until
//!   [`LocomotionTask::reset_done`], so the observation an episode ended in can be read (time-out
//!   bootstrapping); [`LocomotionTask::reset_env`] and [`LocomotionTask::place`] start one env's
//!   episode on demand (quarantine, evaluation scenarios).
//! - After every policy step each env's state is checked: non-finite, or outside the plausible envelope
//!   of [`HealthConfig`] (joint constraint error, ground penetration, base speed, base height), the env
//!   is quarantined: reported as terminated with zero reward, reset inside the step (also with deferred
//!   resets) and counted in [`TaskStats`] by cause ([`DoneFlags::unhealthy`]).

pub mod obs;
pub mod reward;
pub mod snapshot;

use std::sync::Arc;

use glam::{DVec3, Quat, Vec2, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::config::Validate;
use crate::gait::{ActionMode, Ftg, GaitConfig, action_to_targets};
use crate::noise::{Background, NoiseField, NoiseRegion, RegionNoiseConfig};
use crate::robot::{NUM_JOINTS, NUM_LEGS, RobotConfig, RobotModel};
use crate::scan::{ScanInput, ScanOutput, ScanPattern, Scanner};
use crate::terrain::{HeightGrid, TerrainConfig, TerrainMap, next_level, next_level_by_survival};
use crate::world::{Contacts, Ground, PhysicsConfig, RobotState, RobotWorld};

use obs::{HEIGHTS_DIM, PRIVILEGED, PRIVILEGED_DIM, PROPRIO, PROPRIO_DIM, Writer};
use reward::{RewardTerms, RewardWeights};

/// Velocity commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandConfig {
    /// Resample the command every this many seconds within an episode (legged_gym: 10 s).
    pub resample_seconds: f32,
    /// Range of the forward velocity command (m/s).
    pub lin_vel_x: [f32; 2],
    /// Range of the lateral velocity command (m/s).
    pub lin_vel_y: [f32; 2],
    /// Range of the yaw-rate command (rad/s).
    pub ang_vel_yaw: [f32; 2],
    /// Probability that a resampled command is a heading command (yaw rate from the heading error).
    pub heading_probability: f32,
    /// Gain from heading error to yaw rate (legged_gym: 0.5), clipped to `ang_vel_yaw`.
    pub heading_gain: f32,
    /// Commands with `|v_xy|` below this are zeroed (stand still).
    pub zero_below: f32,
    /// Probability that an episode is a walk to a goal (ours, for stage 3). With a hazard cover
    /// ([`crate::noise::HazardCover`]) the goal lies behind it: the robot is turned at its spawn to
    /// face the cover's centre (±0.3 rad) and given a goal beyond the cover's far corner on the line
    /// through its centre, to walk to at a speed drawn from `toward_cover_speed`, for the whole
    /// episode. An episode without a cover (`noise.cover.probability` < 1) draws the same and gets a
    /// goal 2-8 m straight ahead, so the command does not tell whether a cover lies on the way. With
    /// random commands the robot walks into a cover 3 m away only now and then. 0 (default) draws
    /// nothing.
    pub toward_cover: f32,
    /// Range of the speed towards the goal (m/s, uniform).
    pub toward_cover_speed: [f32; 2],
    /// With `toward_cover`, give an episode without a cover a *clear* path: the robot is turned at
    /// its spawn to the first of [`CommandConfig::CLEAR_PATH_TRIES`] random headings along which the
    /// ground is traversable from the spawn to 0.5 m past the goal (else the last one tried), so
    /// that such an episode holds no hazard on the way and only a cover marks one. `false`
    /// (default): straight ahead of the spawn's random heading, and the stream is as without it.
    pub clear_path: bool,
    /// With `toward_cover`, move the spawn of an episode with a cover back or forth along the line
    /// through the cover's centre so that the cover's near side lies a distance uniform in
    /// `[lo, hi]` m ahead of it: then where the robot is in its walk does not tell where a cover
    /// begins (at a fixed spawn it always lay a few metres away, and a policy learnt to stop after
    /// that far whatever the map showed: session 16's run Q). The spawn moves only where the ground
    /// from 0.6 m behind the new spawn to the cover's near side is traversable and within 0.1 m of
    /// the old spawn's height; else it stays. `[0, 0]` (default): the spawn stays, and the stream
    /// is as without the setting.
    pub cover_approach: [f32; 2],
}

impl CommandConfig {
    /// Headings tried for a [`CommandConfig::clear_path`].
    pub const CLEAR_PATH_TRIES: usize = 16;
}

impl Default for CommandConfig {
    fn default() -> Self {
        CommandConfig {
            resample_seconds: 10.0,
            lin_vel_x: [-1.0, 1.0],
            lin_vel_y: [-1.0, 1.0],
            ang_vel_yaw: [-1.0, 1.0],
            heading_probability: 0.5,
            heading_gain: 0.5,
            zero_below: 0.2,
            toward_cover: 0.0,
            toward_cover_speed: [0.4, 1.0],
            clear_path: false,
            cover_approach: [0.0, 0.0],
        }
    }
}

/// Domain randomisation, drawn per env at every reset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomizationConfig {
    /// Friction coefficient range (uniform).
    pub friction: [f32; 2],
    /// Mass added to the base (kg, uniform).
    pub added_mass: [f32; 2],
    /// Mean time between pushes (s); each interval is uniform in [0.5, 1.5] × this. 0 disables.
    pub push_interval: f32,
    /// Largest velocity change of a push (m/s, horizontal).
    pub push_velocity: f32,
    /// Duration over which a push's force acts (s).
    pub push_duration: f32,
    /// Motor strength multiplier range per joint (uniform).
    pub motor_strength: [f32; 2],
    /// Spread of the initial joint positions: q_default × U[1 − s, 1 + s].
    pub joint_pos_spread: f32,
}

impl Default for RandomizationConfig {
    fn default() -> Self {
        RandomizationConfig {
            friction: [0.5, 1.25],
            added_mass: [-5.0, 5.0],
            push_interval: 15.0,
            push_velocity: 1.0,
            push_duration: 0.1,
            motor_strength: [0.9, 1.1],
            joint_pos_spread: 0.2,
        }
    }
}

/// Termination conditions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationConfig {
    /// Episode length (s); reaching it is a truncation (time-out), not a termination.
    pub episode_seconds: f32,
    /// Terminate when |roll| or |pitch| exceeds this (rad).
    pub max_roll_pitch: f32,
    /// Terminate when the base is over a non-traversable cell and has dropped this far (m) below its
    /// standing height above the episode's spawn ground (it fell into a pit or gap).
    pub fall_depth: f32,
    /// Terminate on base (or hip) contact with the ground.
    pub base_contact: bool,
    /// Terminate, as a fall ([`DoneFlags::fall`]), when a foot or the base enters this episode's
    /// hazard cover where it hides its hazard ([`crate::noise::HazardCover::hide`]): the robot
    /// stepped onto ground its map cannot see, where a drop lies (ours, for stage 3). Without it a
    /// robot can walk into the cover and stop when a front foot finds no ground, and caution in
    /// front of the noise does not pay. `false` (default): only the pit itself ends the episode.
    pub hidden_cover: bool,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        TerminationConfig {
            episode_seconds: 20.0,
            max_roll_pitch: 1.0,
            fall_depth: 0.4,
            base_contact: true,
            hidden_cover: false,
        }
    }
}

/// Bounds of a physically plausible robot state, checked for every env after every policy step
/// ([`LocomotionTask::step`]). An env outside them (or with a non-finite state) is quarantined: its
/// transition is reported as **terminated** with zero reward, it is reset inside the step (no curriculum
/// update, also with deferred resets) and counted in [`TaskStats`] by cause ([`Implausible`]), so that
/// an exploding simulation never reaches the learner. `f32::INFINITY` disables a bound.
///
/// The bounds sit far outside what healthy robots reach. Measured envelope (`cargo test -p wary-sim
/// --test integration health_envelope -- --ignored --nocapture`, `crates/sim/tests/health.rs`):
/// 64 envs × 1500 policy steps (30 s) of uniform random
/// actions in [-1.5, 1.5] on the default terrain (levels 0–9, pushes on, seed 11), with the bounds
/// off: joint error ≤ 20.6 mm, penetration ≤ 67 mm (99.9th percentile 33 mm), base speed ≤ 2.6 m/s,
/// base angular speed ≤ 10.6 rad/s, base height above the terrain in [0.17, 1.29] m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HealthConfig {
    /// Largest joint constraint error (m): the distance between a joint's anchors on its parent and
    /// child body ([`RobotWorld::joint_error`]). The impulse joints' creep is 4.4 mm mean, 15.5 mm
    /// worst with random actions (`examples/sim_speed.rs --joint-error`; 20.6 mm in the envelope
    /// above); 0.1 m (five times the worst) means the joints have come apart, not that the solver is
    /// soft.
    pub max_joint_error: f32,
    /// Largest base linear speed (m/s). ANYmal-D walks at up to ~1.5 m/s and a push adds
    /// [`RandomizationConfig::push_velocity`] (2.6 m/s worst in the envelope above); a fall into the
    /// deepest pit (2 m) from standing height reaches ~7 m/s. 15 m/s is only reached by a launched
    /// robot.
    pub max_base_speed: f32,
    /// Largest base angular speed (rad/s). A tumbling robot turns at up to ~10 rad/s (10.6 worst in the
    /// envelope above); 50 rad/s (8 turns per second) is only reached by a launched robot.
    pub max_base_angular_speed: f32,
    /// Range of the base height above the terrain surface under it (m), `[lo, hi]`. The base stands at
    /// [`RobotConfig::base_height`] (0.6 m); over the deepest pit (2 m) it is at most ~2.6 m above the
    /// pit floor. Below `lo` (-0.25 m) the base centre is inside the terrain (or the robot left the
    /// map and fell); above `hi` (4 m) it flies.
    pub base_height: [f32; 2],
    /// Deepest penetration of any robot collider into the ground (m, [`Contacts::penetration`]).
    /// The soft contacts let feet sink a few millimetres while walking and up to ~7 cm in hard
    /// impacts (67 mm worst in the envelope above); 0.2 m (three times that, more than any link is
    /// thick) means the contact solver lost the body.
    pub max_penetration: f32,
}

impl Default for HealthConfig {
    fn default() -> Self {
        HealthConfig {
            max_joint_error: 0.1,
            max_base_speed: 15.0,
            max_base_angular_speed: 50.0,
            base_height: [-0.25, 4.0],
            max_penetration: 0.2,
        }
    }
}

impl Validate for HealthConfig {
    fn validate(&self) -> Result<(), SimError> {
        for (field, v) in [
            ("health.max_joint_error", self.max_joint_error),
            ("health.max_base_speed", self.max_base_speed),
            ("health.max_base_angular_speed", self.max_base_angular_speed),
            ("health.max_penetration", self.max_penetration),
        ] {
            // `inf` disables the bound.
            if v.is_nan() || v <= 0.0 {
                return Err(SimError::invalid(
                    field,
                    format!("must be > 0 (inf disables it), got {v}"),
                ));
            }
        }
        let [lo, hi] = self.base_height;
        if lo.is_nan() || hi.is_nan() || lo >= hi || lo == f32::INFINITY || hi == f32::NEG_INFINITY
        {
            return Err(SimError::invalid(
                "health.base_height",
                format!(
                    "must be a range [lo, hi] with lo < hi (±inf disables a side), got {:?}",
                    self.base_height
                ),
            ));
        }
        Ok(())
    }
}

/// Why the health check ([`HealthConfig`]) quarantined an env, in the order the checks run (the first
/// that fails is the cause).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Implausible {
    /// Joint constraint error above [`HealthConfig::max_joint_error`].
    JointError,
    /// Ground penetration deeper than [`HealthConfig::max_penetration`].
    Penetration,
    /// Base linear or angular speed above [`HealthConfig::max_base_speed`] /
    /// [`HealthConfig::max_base_angular_speed`].
    BaseSpeed,
    /// Base height above the terrain outside [`HealthConfig::base_height`].
    BaseHeight,
}

/// Everything the task needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Number of envs.
    pub num_envs: usize,
    /// Envs per rapier world (the last world may hold fewer). Results depend on it (not on threads).
    pub robots_per_world: usize,
    /// Robot actuators and initial pose.
    pub robot: RobotConfig,
    /// Physics stepping.
    pub physics: PhysicsConfig,
    /// Action space and FTG.
    pub gait: GaitConfig,
    /// Terrain map.
    pub terrain: TerrainConfig,
    /// Use the terrain curriculum (else envs spawn on uniformly random tiles).
    pub curriculum: bool,
    /// Highest level an env starts at (legged_gym: 5).
    pub max_init_level: usize,
    /// Observation noise of the noisy height scan.
    pub noise: RegionNoiseConfig,
    /// Commands.
    pub commands: CommandConfig,
    /// Reward weights.
    pub rewards: RewardWeights,
    /// Terminations.
    pub termination: TerminationConfig,
    /// Domain randomisation.
    pub randomization: RandomizationConfig,
    /// Bounds of a plausible physics state (quarantine of exploding envs).
    pub health: HealthConfig,
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig {
            num_envs: 64,
            robots_per_world: 16,
            robot: RobotConfig::default(),
            physics: PhysicsConfig::default(),
            gait: GaitConfig::default(),
            terrain: TerrainConfig::default(),
            curriculum: true,
            max_init_level: 5,
            noise: RegionNoiseConfig::default(),
            commands: CommandConfig::default(),
            rewards: RewardWeights::default(),
            termination: TerminationConfig::default(),
            randomization: RandomizationConfig::default(),
            health: HealthConfig::default(),
        }
    }
}

fn range_ok(field: &str, r: [f32; 2]) -> Result<(), SimError> {
    if r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be a finite range [lo, hi] with lo <= hi, got {r:?}"),
        ))
    }
}

impl Validate for TaskConfig {
    fn validate(&self) -> Result<(), SimError> {
        if self.num_envs == 0 {
            return Err(SimError::invalid("num_envs", "must be >= 1"));
        }
        if self.robots_per_world == 0 {
            return Err(SimError::invalid("robots_per_world", "must be >= 1"));
        }
        self.robot.validate()?;
        self.physics.validate()?;
        self.gait.validate()?;
        self.terrain.validate()?;
        self.noise.validate()?;
        self.rewards.validate()?;
        self.health.validate()?;
        let c = &self.commands;
        if c.resample_seconds.is_nan() || c.resample_seconds <= 0.0 {
            return Err(SimError::invalid(
                "commands.resample_seconds",
                "must be > 0",
            ));
        }
        range_ok("commands.lin_vel_x", c.lin_vel_x)?;
        range_ok("commands.lin_vel_y", c.lin_vel_y)?;
        range_ok("commands.ang_vel_yaw", c.ang_vel_yaw)?;
        if !(0.0..=1.0).contains(&c.heading_probability) {
            return Err(SimError::invalid(
                "commands.heading_probability",
                "must be in [0, 1]",
            ));
        }
        if !(0.0..=1.0).contains(&c.toward_cover) {
            return Err(SimError::invalid(
                "commands.toward_cover",
                "must be in [0, 1]",
            ));
        }
        range_ok("commands.toward_cover_speed", c.toward_cover_speed)?;
        range_ok("commands.cover_approach", c.cover_approach)?;
        if c.cover_approach[0] < 0.0 {
            return Err(SimError::invalid("commands.cover_approach", "must be >= 0"));
        }
        if c.toward_cover_speed[0] < 0.0 {
            return Err(SimError::invalid(
                "commands.toward_cover_speed",
                "must be >= 0",
            ));
        }
        let r = &self.randomization;
        range_ok("randomization.friction", r.friction)?;
        if r.friction[0] < 0.0 {
            return Err(SimError::invalid("randomization.friction", "must be >= 0"));
        }
        range_ok("randomization.added_mass", r.added_mass)?;
        range_ok("randomization.motor_strength", r.motor_strength)?;
        if !(r.push_interval >= 0.0 && r.push_velocity >= 0.0 && r.push_duration > 0.0) {
            return Err(SimError::invalid(
                "randomization.push_*",
                "intervals and speeds must be >= 0, duration > 0",
            ));
        }
        let t = &self.termination;
        if t.episode_seconds.is_nan() || t.episode_seconds <= 0.0 {
            return Err(SimError::invalid(
                "termination.episode_seconds",
                "must be > 0",
            ));
        }
        if !(t.max_roll_pitch > 0.0 && t.fall_depth > 0.0) {
            return Err(SimError::invalid(
                "termination.max_roll_pitch",
                "limits must be > 0",
            ));
        }
        Ok(())
    }
}

/// The observation buffers a caller provides, each `[num_envs, dim]` row-major.
pub struct Observations<'a> {
    /// Proprio o_p: `[n, 133]` ([`obs::PROPRIO`]).
    pub proprio: &'a mut [f32],
    /// True heights h*: `[n, 208]` (terrain minus foot height; LF, RF, LH, RH × 52 ring points).
    pub heights_true: &'a mut [f32],
    /// Noisy heights h~: `[n, 208]`.
    pub heights_noisy: &'a mut [f32],
    /// Missing mask of the noisy heights (1 = missing): `[n, 208]`.
    pub heights_missing: &'a mut [f32],
    /// Privileged state s: `[n, 50]` ([`obs::PRIVILEGED`]).
    pub privileged: &'a mut [f32],
}

/// Per-step outputs, each `[num_envs]`.
pub struct StepOutputs<'a> {
    /// Reward of the step.
    pub reward: &'a mut [f32],
    /// The episode ended by a termination (fall, contact, tilt), or the env was quarantined for a
    /// non-finite or implausible state (zero reward, no bootstrap); the env was reset.
    pub terminated: &'a mut [bool],
    /// The episode ended by the time-out; the env was reset.
    pub truncated: &'a mut [bool],
}

/// Why an env's episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct DoneFlags {
    /// Base contact.
    pub base_contact: bool,
    /// Roll or pitch over the limit.
    pub tilt: bool,
    /// Fell into a non-traversable cell, or stepped into a cover hiding one
    /// ([`TerminationConfig::hidden_cover`]).
    pub fall: bool,
    /// Time-out (truncation).
    pub timeout: bool,
    /// Non-finite physics state (the env was reset; counted in [`TaskStats::non_finite_resets`]).
    pub non_finite: bool,
    /// Finite but physically implausible state ([`HealthConfig`]; the env was reset; counted in
    /// [`TaskStats`] by cause).
    pub implausible: Option<Implausible>,
}

impl DoneFlags {
    /// A termination (not a time-out): an ordinary one ([`DoneFlags::failed`]) or a quarantine
    /// ([`DoneFlags::unhealthy`]). Terminated transitions are not bootstrapped.
    pub fn terminated(&self) -> bool {
        self.failed() || self.unhealthy()
    }
    /// An ordinary termination: base contact, tilt or fall.
    pub fn failed(&self) -> bool {
        self.base_contact || self.tilt || self.fall
    }
    /// The env was quarantined: its physics state was non-finite or implausible. Such an env is reset
    /// inside the step even with deferred resets, and its step has zero reward.
    pub fn unhealthy(&self) -> bool {
        self.non_finite || self.implausible.is_some()
    }
    /// A truncation (time-out, not terminated).
    pub fn truncated(&self) -> bool {
        !self.terminated() && self.timeout
    }
}

/// Counters over the task's lifetime.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TaskStats {
    /// Policy steps taken (per env).
    pub steps: u64,
    /// Episodes ended by an ordinary termination ([`DoneFlags::failed`]; quarantines not included).
    pub terminations: u64,
    /// Episodes ended by time-out.
    pub timeouts: u64,
    /// Envs reset because their physics state became non-finite.
    pub non_finite_resets: u64,
    /// Envs reset for a joint constraint error above [`HealthConfig::max_joint_error`].
    pub implausible_joint_error: u64,
    /// Envs reset for a penetration deeper than [`HealthConfig::max_penetration`].
    pub implausible_penetration: u64,
    /// Envs reset for a base speed above the [`HealthConfig`] bounds.
    pub implausible_base_speed: u64,
    /// Envs reset for a base height outside [`HealthConfig::base_height`].
    pub implausible_base_height: u64,
}

impl TaskStats {
    /// Every quarantine: non-finite and implausible resets.
    pub fn unhealthy_resets(&self) -> u64 {
        self.non_finite_resets
            + self.implausible_joint_error
            + self.implausible_penetration
            + self.implausible_base_speed
            + self.implausible_base_height
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
enum CommandKind {
    Velocity,
    Heading(f32),
    Goal(Vec2),
}

/// Everything of one env that decides its future (all of it goes into a snapshot).
#[derive(Serialize, Deserialize)]
struct Env {
    #[serde(with = "crate::snapshot::rng")]
    rng: ChaCha8Rng,
    ftg: Ftg,
    state: RobotState,
    contacts: Contacts,
    /// Command (v_x, v_y, yaw rate), base frame.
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
    /// The episode ended and the (deferred) reset has not happened yet.
    pending_reset: bool,
}

/// One rapier world and the envs whose robots live in it (env `k` of the group is robot `k`).
struct Group {
    world: RobotWorld,
    envs: Vec<Env>,
    targets: Vec<[f32; NUM_JOINTS]>,
    ok: Vec<bool>,
    contacts: Vec<Contacts>,
}

/// Borrow the read-only parts of the task (disjoint from `envs`, `noise`, `stats`).
macro_rules! ctx {
    ($s:expr) => {
        Ctx {
            cfg: &$s.cfg,
            model: &$s.model,
            terrain: &$s.terrain,
            nominal_feet: &$s.nominal_feet,
        }
    };
}

/// N robots on one shared terrain. See the module docs.
pub struct LocomotionTask {
    cfg: TaskConfig,
    model: Arc<RobotModel>,
    terrain: TerrainMap,
    ground: Ground,
    scanner: Scanner,
    nominal_feet: [DVec3; NUM_LEGS],
    groups: Vec<Group>,
    per_world: usize,
    num_envs: usize,
    noise: Vec<NoiseField>,
    anchors: Vec<[f32; 3]>,
    yaw: Vec<f32>,
    stats: TaskStats,
    deferred_reset: bool,
    seed: u64,
}

impl std::fmt::Debug for LocomotionTask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocomotionTask")
            .field("num_envs", &self.num_envs)
            .field("stats", &self.stats)
            .finish()
    }
}

fn uniform(rng: &mut ChaCha8Rng, r: [f32; 2]) -> f32 {
    if r[1] > r[0] {
        rng.random_range(r[0]..r[1])
    } else {
        r[0]
    }
}

fn yaw_of(q: Quat) -> f32 {
    let fwd = q * Vec3::X;
    fwd.y.atan2(fwd.x)
}

fn wrap_pi(a: f32) -> f32 {
    let mut a = a % std::f32::consts::TAU;
    if a > std::f32::consts::PI {
        a -= std::f32::consts::TAU;
    } else if a < -std::f32::consts::PI {
        a += std::f32::consts::TAU;
    }
    a
}

impl LocomotionTask {
    /// Build the task: generate the terrain for `seed`, build one world per env, reset every env.
    pub fn new(cfg: TaskConfig, seed: u64) -> Result<LocomotionTask, SimError> {
        cfg.validate()?;
        let model = RobotModel::anymal_d();
        let terrain = TerrainMap::generate(&cfg.terrain, seed)?;
        Self::with_parts(cfg, model, terrain, seed)
    }

    /// Build the task on a given robot model and terrain map.
    pub fn with_parts(
        cfg: TaskConfig,
        model: Arc<RobotModel>,
        terrain: TerrainMap,
        seed: u64,
    ) -> Result<LocomotionTask, SimError> {
        cfg.validate()?;
        let ground = Ground::from_grid(terrain.grid());
        let nominal_feet = model.foot_positions_fk(&cfg.robot.default_pose);
        let n = cfg.num_envs;
        let g = cfg.robots_per_world.min(n);
        let make_env = |i: usize| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x005e_ed0f_7a5c);
            rng.set_stream(i as u64);
            let level = if cfg.curriculum {
                rng.random_range(0..=cfg.max_init_level.min(terrain.levels() - 1))
            } else {
                rng.random_range(0..terrain.levels())
            };
            Env {
                rng,
                ftg: Ftg::new(&cfg.gait),
                state: RobotState::default(),
                contacts: Contacts::default(),
                command: [0.0; 3],
                kind: CommandKind::Velocity,
                goal_speed: 0.0,
                time: 0.0,
                next_resample: 0.0,
                next_push: 0.0,
                push_until: 0.0,
                level,
                column: i % terrain.columns(),
                spawn: Vec3::ZERO,
                spawn_ground: 0.0,
                friction: 1.0,
                targets: cfg.robot.default_pose,
                actions: [[0.0; 16]; 2],
                pos_err_hist: [[0.0; NUM_JOINTS]; 2],
                vel_hist: [[0.0; NUM_JOINTS]; 2],
                last_qd: [0.0; NUM_JOINTS],
                air_time: [0.0; NUM_LEGS],
                last_contact: [false; NUM_LEGS],
                done: DoneFlags::default(),
                reward: 0.0,
                terms: RewardTerms::default(),
                torques: [0.0; NUM_JOINTS],
                external_force: Vec3::ZERO,
                external_torque: Vec3::ZERO,
                actions_in: [0.0; 16],
                pending_reset: false,
            }
        };
        let groups: Vec<Group> = (0..n.div_ceil(g))
            .into_par_iter()
            .map(|k| {
                let envs: Vec<Env> = (k * g..((k + 1) * g).min(n)).map(make_env).collect();
                let m = envs.len();
                let starts: Vec<Vec3> = (0..m)
                    .map(|r| Vec3::new(2.0 * r as f32, 0.0, 1.0))
                    .collect();
                Group {
                    world: RobotWorld::with_robots(
                        model.clone(),
                        &ground,
                        &cfg.physics,
                        &cfg.robot,
                        &starts,
                    ),
                    envs,
                    targets: vec![cfg.robot.default_pose; m],
                    ok: vec![true; m],
                    contacts: vec![Contacts::default(); m],
                }
            })
            .collect();
        let noise = (0..n)
            .map(|i| NoiseField::new(Background::Regions(cfg.noise), seed, i as u64))
            .collect();
        let mut task = LocomotionTask {
            scanner: Scanner::new(ScanPattern::foot_rings()),
            anchors: vec![[0.0; 3]; n * NUM_LEGS],
            yaw: vec![0.0; n],
            cfg,
            model,
            terrain,
            ground,
            nominal_feet,
            groups,
            per_world: g,
            num_envs: n,
            noise,
            stats: TaskStats::default(),
            deferred_reset: false,
            seed,
        };
        task.reset_all();
        Ok(task)
    }

    /// Number of envs.
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    fn env(&self, i: usize) -> &Env {
        &self.groups[i / self.per_world].envs[i % self.per_world]
    }

    fn env_mut(&mut self, i: usize) -> &mut Env {
        let g = self.per_world;
        &mut self.groups[i / g].envs[i % g]
    }

    fn all_envs(&self) -> impl Iterator<Item = &Env> {
        self.groups.iter().flat_map(|g| g.envs.iter())
    }

    /// Action dimension (16 or 12).
    pub fn action_dim(&self) -> usize {
        self.cfg.gait.mode.dim()
    }

    /// The configuration.
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    /// The terrain map.
    pub fn terrain(&self) -> &TerrainMap {
        &self.terrain
    }

    /// The physics ground every env's world shares.
    pub fn ground(&self) -> &Ground {
        &self.ground
    }

    /// Lifetime counters.
    pub fn stats(&self) -> TaskStats {
        self.stats
    }

    /// Policy step length (s).
    pub fn policy_dt(&self) -> f32 {
        self.cfg.physics.dt * self.cfg.physics.decimation as f32
    }

    /// Kinematic state of env `i`.
    pub fn state(&self, i: usize) -> &RobotState {
        &self.env(i).state
    }

    /// Ground contacts of env `i` after the last step.
    pub fn contacts(&self, i: usize) -> &Contacts {
        &self.env(i).contacts
    }

    /// Why env `i`'s last episode ended (all false if it did not end at the last step).
    pub fn done_flags(&self, i: usize) -> DoneFlags {
        self.env(i).done
    }

    /// Current command of env `i`: (v_x, v_y, yaw rate) in its base frame.
    pub fn command(&self, i: usize) -> [f32; 3] {
        self.env(i).command
    }

    /// Current terrain level of env `i`.
    pub fn level(&self, i: usize) -> usize {
        self.env(i).level
    }

    /// Put env `i` on terrain `level` from its next reset on (e.g. to restore a curriculum).
    ///
    /// # Panics
    /// If `i` or `level` is out of range.
    #[track_caller]
    pub fn set_level(&mut self, i: usize, level: usize) {
        let levels = self.terrain.levels();
        assert!(level < levels, "set_level: level {level} of {levels}");
        self.env_mut(i).level = level;
    }

    /// Mean terrain level over envs.
    pub fn mean_level(&self) -> f32 {
        self.all_envs().map(|e| e.level as f32).sum::<f32>() / self.num_envs as f32
    }

    /// Reward terms of env `i` at the last step (unweighted), for logging.
    pub fn reward_terms(&self, i: usize) -> RewardTerms {
        self.env(i).terms
    }

    /// Escape hatch: env `i`'s physics world and its robot index in that world.
    pub fn world(&self, i: usize) -> (&RobotWorld, usize) {
        (&self.groups[i / self.per_world].world, i % self.per_world)
    }

    /// Escape hatch, mutable (e.g. to inject a state in tests).
    pub fn world_mut(&mut self, i: usize) -> (&mut RobotWorld, usize) {
        let g = self.per_world;
        (&mut self.groups[i / g].world, i % g)
    }

    /// Give env `i` a fixed velocity command until its next reset (no resampling).
    pub fn set_command(&mut self, i: usize, command: [f32; 3]) {
        let e = self.env_mut(i);
        e.command = command;
        e.kind = CommandKind::Velocity;
        e.next_resample = f32::INFINITY;
    }

    /// Goal-directed heading mode for env `i`: walk at `speed` towards the world point `goal`, turning
    /// to face it, until its next reset.
    pub fn set_goal(&mut self, i: usize, goal: Vec2, speed: f32) {
        let e = self.env_mut(i);
        e.kind = CommandKind::Goal(goal);
        e.goal_speed = speed;
        e.next_resample = f32::INFINITY;
    }

    /// Push env `i`'s base with the world-frame `force` (N) for the next `seconds` of its episode, as a
    /// randomised push would (evaluation scenarios, tests); a reset or the next randomised push ends it.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[track_caller]
    pub fn push(&mut self, i: usize, force: Vec3, seconds: f32) {
        assert!(i < self.num_envs, "push: env {i} of {}", self.num_envs);
        let e = self.env_mut(i);
        e.push_until = e.time + seconds;
        let (w, r) = self.world_mut(i);
        w.robot_mut(r).external_force = force;
    }

    /// The noise field of env `i` (e.g. to add the fixed evaluation regions).
    pub fn noise_field_mut(&mut self, i: usize) -> &mut NoiseField {
        &mut self.noise[i]
    }

    /// Reset every env (new episode for all).
    pub fn reset_all(&mut self) {
        let ctx = ctx!(self);
        self.groups.par_iter_mut().for_each(|g| {
            for (r, e) in g.envs.iter_mut().enumerate() {
                ctx.reset(e, &mut g.world, r, false);
            }
        });
        for i in 0..self.num_envs {
            self.start_noise_episode(i, true);
        }
    }

    /// A new noise episode for env `i` ([`new_noise_episode`]); with `aim`, then the command through
    /// the hazard cover if [`CommandConfig::toward_cover`] draws it.
    fn start_noise_episode(&mut self, i: usize, aim: bool) {
        let per = self.per_world;
        let g = &mut self.groups[i / per];
        let (e, slot) = (&mut g.envs[i % per], i % per);
        let cover = new_noise_episode(&mut self.noise[i], self.terrain.grid(), e.spawn);
        if aim {
            let grid = self.terrain.grid();
            aim_at_cover(
                &self.cfg.commands,
                self.cfg.robot.base_height,
                e,
                &mut g.world,
                slot,
                cover.as_ref(),
                grid,
            );
        }
    }

    /// One policy step for every env. `actions: [num_envs, action_dim]`. Finished envs are reset; the
    /// outputs say which, and observations taken afterwards show the new episode.
    ///
    /// # Panics
    /// If a buffer length does not match `num_envs` (× `action_dim`).
    #[track_caller]
    pub fn step(&mut self, actions: &[f32], out: StepOutputs<'_>) {
        let n = self.num_envs;
        let a = self.action_dim();
        assert_eq!(
            actions.len(),
            n * a,
            "step: actions must be [{n}, {a}], got {} values",
            actions.len()
        );
        assert!(
            out.reward.len() == n && out.terminated.len() == n && out.truncated.len() == n,
            "step: reward/terminated/truncated must have {n} entries, got {}/{}/{}",
            out.reward.len(),
            out.terminated.len(),
            out.truncated.len()
        );
        let ctx = ctx!(self);
        let per = self.per_world;
        let auto_reset = !self.deferred_reset;
        self.groups
            .par_iter_mut()
            .zip(actions.par_chunks(a * per))
            .zip(self.noise.par_chunks(per))
            .for_each(|((g, act), noise)| ctx.step_group(g, act, noise, auto_reset));
        let dt = ctx.policy_dt();
        let mut restarted = Vec::new();
        for (i, e) in self.groups.iter().flat_map(|g| g.envs.iter()).enumerate() {
            out.reward[i] = e.reward;
            out.terminated[i] = e.done.terminated();
            out.truncated[i] = e.done.truncated();
            let st = &mut self.stats;
            if e.done.non_finite {
                st.non_finite_resets += 1;
            } else if let Some(cause) = e.done.implausible {
                *match cause {
                    Implausible::JointError => &mut st.implausible_joint_error,
                    Implausible::Penetration => &mut st.implausible_penetration,
                    Implausible::BaseSpeed => &mut st.implausible_base_speed,
                    Implausible::BaseHeight => &mut st.implausible_base_height,
                } += 1;
            } else if e.done.failed() {
                st.terminations += 1;
            } else if e.done.timeout {
                st.timeouts += 1;
            }
            let ended = e.done.terminated() || e.done.truncated();
            if !ended {
                self.noise[i].advance(dt);
            } else if auto_reset || e.done.unhealthy() {
                restarted.push(i);
            }
        }
        for i in restarted {
            self.start_noise_episode(i, true);
        }
        self.stats.steps += 1;
    }

    /// Defer the resets of finished envs: with `true`, [`LocomotionTask::step`] leaves an env whose
    /// episode ended (termination or time-out) in its final state, so that [`LocomotionTask::observe`]
    /// shows the observation the episode ended in (needed to bootstrap time-outs); the caller then
    /// calls [`LocomotionTask::reset_done`]. Envs quarantined for a non-finite or implausible physics
    /// state ([`DoneFlags::unhealthy`]) are still reset inside the step (their final state is
    /// meaningless; they are reported as terminated, so nothing bootstraps from it). Default: `false`
    /// (reset inside the step).
    pub fn set_deferred_reset(&mut self, deferred: bool) {
        self.deferred_reset = deferred;
    }

    /// Reset every env whose episode ended at the last [`LocomotionTask::step`] and has not been reset
    /// yet (deferred mode), with the curriculum update, randomisation and a new command, as the step
    /// would have. Returns how many were reset. [`LocomotionTask::done_flags`] still tells why each
    /// ended until the next step.
    pub fn reset_done(&mut self) -> usize {
        if !self.deferred_reset {
            return 0;
        }
        // Which envs restart, read before `Ctx::reset` clears their flags.
        let pending: Vec<usize> = self
            .groups
            .iter()
            .flat_map(|g| g.envs.iter())
            .enumerate()
            .filter_map(|(i, e)| e.pending_reset.then_some(i))
            .collect();
        let ctx = ctx!(self);
        let count = self
            .groups
            .par_iter_mut()
            .map(|g| {
                let mut k = 0;
                for (r, e) in g.envs.iter_mut().enumerate() {
                    if e.pending_reset {
                        ctx.reset(e, &mut g.world, r, true);
                        k += 1;
                    }
                }
                k
            })
            .sum();
        for i in pending {
            self.start_noise_episode(i, true);
        }
        count
    }

    /// Start a new episode in env `i` with its base at the ground point `xy` facing `yaw` (rad, world
    /// frame), in the configured initial pose (randomised as at any reset): evaluation scenarios place
    /// robots with it. Its done flags are cleared.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[track_caller]
    pub fn place(&mut self, i: usize, xy: Vec2, yaw: f32) {
        assert!(i < self.num_envs, "place: env {i} of {}", self.num_envs);
        let ctx = ctx!(self);
        let per = self.per_world;
        let g = &mut self.groups[i / per];
        let (e, slot) = (&mut g.envs[i % per], i % per);
        ctx.reset(e, &mut g.world, slot, false);
        let ground = ctx.terrain.grid().height(xy.x, xy.y);
        e.spawn = Vec3::new(xy.x, xy.y, ground + ctx.cfg.robot.base_height);
        e.spawn_ground = ground;
        g.world
            .reset(slot, e.spawn, Quat::from_rotation_z(yaw), &e.targets);
        g.world.state(slot, &mut e.state);
        e.done = DoneFlags::default();
        e.pending_reset = false;
        self.start_noise_episode(i, false);
    }

    /// Start a new episode in env `i` now, without a curriculum update (e.g. to quarantine an env whose
    /// observations the caller found unusable). Its done flags are cleared.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[track_caller]
    pub fn reset_env(&mut self, i: usize) {
        assert!(i < self.num_envs, "reset_env: env {i} of {}", self.num_envs);
        let ctx = ctx!(self);
        let per = self.per_world;
        let g = &mut self.groups[i / per];
        let e = &mut g.envs[i % per];
        ctx.reset(e, &mut g.world, i % per, false);
        e.done = DoneFlags::default();
        e.pending_reset = false;
        new_noise_episode(&mut self.noise[i], self.terrain.grid(), e.spawn);
    }

    /// Write all observations of the current state.
    ///
    /// # Panics
    /// If a buffer is not `[num_envs, dim]`.
    #[track_caller]
    pub fn observe(&mut self, o: Observations<'_>) {
        let n = self.num_envs;
        for (name, len, dim) in [
            ("proprio", o.proprio.len(), PROPRIO_DIM),
            ("heights_true", o.heights_true.len(), HEIGHTS_DIM),
            ("heights_noisy", o.heights_noisy.len(), HEIGHTS_DIM),
            ("heights_missing", o.heights_missing.len(), HEIGHTS_DIM),
            ("privileged", o.privileged.len(), PRIVILEGED_DIM),
        ] {
            assert_eq!(
                len,
                n * dim,
                "observe: `{name}` must be [{n}, {dim}], got {len} values"
            );
        }
        let ctx = ctx!(self);
        let per = self.per_world;
        self.groups
            .par_iter()
            .zip(o.proprio.par_chunks_mut(PROPRIO_DIM * per))
            .zip(o.privileged.par_chunks_mut(PRIVILEGED_DIM * per))
            .for_each(|((g, p), s)| {
                for (k, e) in g.envs.iter().enumerate() {
                    ctx.proprio(e, &mut p[k * PROPRIO_DIM..(k + 1) * PROPRIO_DIM]);
                    ctx.privileged(e, &mut s[k * PRIVILEGED_DIM..(k + 1) * PRIVILEGED_DIM]);
                }
            });
        for (i, e) in self.groups.iter().flat_map(|g| g.envs.iter()).enumerate() {
            for leg in 0..NUM_LEGS {
                let f = e.state.feet[leg];
                self.anchors[i * NUM_LEGS + leg] = [f.x, f.y, f.z];
            }
            self.yaw[i] = yaw_of(e.state.base_rot);
        }
        self.scanner.scan_par(
            self.terrain.grid(),
            ScanInput {
                anchors: &self.anchors,
                yaw: &self.yaw,
            },
            &mut self.noise,
            ScanOutput {
                truth: o.heights_true,
                noisy: o.heights_noisy,
                missing: o.heights_missing,
            },
        );
    }
}

/// The read-only context an env step needs (shared across rayon workers).
struct Ctx<'a> {
    cfg: &'a TaskConfig,
    model: &'a RobotModel,
    terrain: &'a TerrainMap,
    nominal_feet: &'a [DVec3; NUM_LEGS],
}

impl Ctx<'_> {
    fn policy_dt(&self) -> f32 {
        self.cfg.physics.dt * self.cfg.physics.decimation as f32
    }

    /// New episode: curriculum level, spawn, randomisation, command.
    fn reset(&self, e: &mut Env, w: &mut RobotWorld, slot: usize, curriculum_update: bool) {
        let cfg = self.cfg;
        let tile = cfg.terrain.tile_size;
        e.pending_reset = false;
        let traversable = self.terrain.column_kinds()[e.column].is_traversable();
        if curriculum_update && cfg.curriculum && !traversable {
            // Pits and walls: judged by survival, so that stopping at the edge is not demoted.
            e.level = next_level_by_survival(
                e.level,
                self.terrain.levels(),
                !e.done.terminated(),
                &mut e.rng,
            );
        } else if curriculum_update && cfg.curriculum {
            let walked = Vec2::new(
                e.state.base_pos.x - e.spawn.x,
                e.state.base_pos.y - e.spawn.y,
            )
            .length();
            let commanded =
                Vec2::new(e.command[0], e.command[1]).length() * cfg.termination.episode_seconds;
            e.level = next_level(
                e.level,
                self.terrain.levels(),
                walked,
                commanded,
                tile,
                &mut e.rng,
            );
        } else if curriculum_update {
            e.level = e.rng.random_range(0..self.terrain.levels());
        }
        let centre = self.terrain.tile_centre(e.level, e.column);
        let xy = centre + Vec2::new(e.rng.random_range(-1.0..1.0), e.rng.random_range(-1.0..1.0));
        let ground = self.terrain.grid().height(xy.x, xy.y);
        let yaw = e
            .rng
            .random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let r = &cfg.randomization;
        let mut q = cfg.robot.default_pose;
        for v in &mut q {
            *v *= 1.0 + r.joint_pos_spread * e.rng.random_range(-1.0f32..1.0);
        }
        e.spawn = Vec3::new(xy.x, xy.y, ground + cfg.robot.base_height);
        e.spawn_ground = ground;
        w.reset(slot, e.spawn, Quat::from_rotation_z(yaw), &q);
        e.friction = uniform(&mut e.rng, r.friction);
        w.set_friction(slot, e.friction);
        w.set_added_base_mass(slot, uniform(&mut e.rng, r.added_mass));
        for k in 0..NUM_JOINTS {
            w.robot_mut(slot).strength[k] = uniform(&mut e.rng, r.motor_strength);
        }
        e.torques = [0.0; NUM_JOINTS];
        e.external_force = Vec3::ZERO;
        e.external_torque = Vec3::ZERO;
        e.ftg = Ftg::new(&cfg.gait);
        e.time = 0.0;
        e.actions = [[0.0; 16]; 2];
        e.pos_err_hist = [[0.0; NUM_JOINTS]; 2];
        e.vel_hist = [[0.0; NUM_JOINTS]; 2];
        e.last_qd = [0.0; NUM_JOINTS];
        e.air_time = [0.0; NUM_LEGS];
        e.last_contact = [false; NUM_LEGS];
        e.targets = q;
        e.next_push = if r.push_interval > 0.0 {
            r.push_interval * e.rng.random_range(0.5..1.5)
        } else {
            f32::INFINITY
        };
        e.push_until = 0.0;
        self.resample_command(e);
        w.state(slot, &mut e.state);
        e.contacts = Contacts::default();
    }

    /// One policy step of every env of a group: targets, `decimation` physics steps of the shared
    /// world, then each env's rewards, terminations and resets. `actions: [group size, action_dim]`,
    /// `noise` the group's noise fields.
    fn step_group(&self, g: &mut Group, actions: &[f32], noise: &[NoiseField], auto_reset: bool) {
        let a = self.cfg.gait.mode.dim();
        for (r, e) in g.envs.iter_mut().enumerate() {
            self.pre_step(e, &mut g.world, r, &actions[r * a..(r + 1) * a]);
            g.targets[r] = e.targets;
            g.ok[r] = true;
        }
        for _ in 0..self.cfg.physics.decimation {
            g.world.step(&g.targets, &self.cfg.robot, &mut g.ok);
        }
        g.world.contacts(&mut g.contacts);
        for (r, e) in g.envs.iter_mut().enumerate() {
            e.contacts = g.contacts[r];
            let hidden = noise[r]
                .cover()
                .filter(|_| noise[r].cover_floor().is_some());
            self.post_step(e, &mut g.world, r, g.ok[r], hidden, auto_reset);
        }
    }

    fn resample_command(&self, e: &mut Env) {
        let c = &self.cfg.commands;
        e.command[0] = uniform(&mut e.rng, c.lin_vel_x);
        e.command[1] = uniform(&mut e.rng, c.lin_vel_y);
        e.command[2] = uniform(&mut e.rng, c.ang_vel_yaw);
        e.kind = if e.rng.random::<f32>() < c.heading_probability {
            CommandKind::Heading(
                e.rng
                    .random_range(-std::f32::consts::PI..std::f32::consts::PI),
            )
        } else {
            CommandKind::Velocity
        };
        if Vec2::new(e.command[0], e.command[1]).length() < c.zero_below {
            e.command[0] = 0.0;
            e.command[1] = 0.0;
        }
        e.next_resample = e.time + c.resample_seconds;
    }

    fn update_command(&self, e: &mut Env) {
        let c = &self.cfg.commands;
        if e.time >= e.next_resample {
            self.resample_command(e);
        }
        let yaw = yaw_of(e.state.base_rot);
        match e.kind {
            CommandKind::Velocity => {}
            CommandKind::Heading(h) => {
                e.command[2] =
                    (c.heading_gain * wrap_pi(h - yaw)).clamp(c.ang_vel_yaw[0], c.ang_vel_yaw[1]);
            }
            CommandKind::Goal(g) => {
                let d = g - Vec2::new(e.state.base_pos.x, e.state.base_pos.y);
                let heading = d.y.atan2(d.x);
                let err = wrap_pi(heading - yaw);
                let speed = if d.length() < 0.25 { 0.0 } else { e.goal_speed };
                // Walk towards the goal in the base frame, turning to face it.
                e.command[0] = speed * err.cos().max(0.0);
                e.command[1] = speed * err.sin() * err.cos().max(0.0);
                e.command[2] = (c.heading_gain * err).clamp(c.ang_vel_yaw[0], c.ang_vel_yaw[1]);
            }
        }
    }

    /// Before physics: action to joint targets, pushes.
    fn pre_step(&self, e: &mut Env, w: &mut RobotWorld, slot: usize, action: &[f32]) {
        let cfg = self.cfg;
        let dt = self.policy_dt();
        e.done = DoneFlags::default();
        // Actions to joint targets (non-finite actions are treated as zero).
        let mut act = [0.0f32; 16];
        for (a, v) in act.iter_mut().zip(action) {
            *a = if v.is_finite() { *v } else { 0.0 };
        }
        action_to_targets(
            self.model,
            &cfg.gait,
            &cfg.robot.default_pose,
            self.nominal_feet,
            &mut e.ftg,
            dt,
            &act[..cfg.gait.mode.dim()],
            &mut e.targets,
        );
        // Pushes: a horizontal force over `push_duration` giving a velocity change up to push_velocity.
        let r = &cfg.randomization;
        if e.time >= e.next_push {
            let mass = self.model.urdf.total_mass() as f32;
            let dv = Vec2::new(e.rng.random_range(-1.0..1.0), e.rng.random_range(-1.0..1.0))
                * r.push_velocity;
            w.robot_mut(slot).external_force = Vec3::new(dv.x, dv.y, 0.0) * mass / r.push_duration;
            e.push_until = e.time + r.push_duration;
            e.next_push = e.time + r.push_interval * e.rng.random_range(0.5..1.5);
        } else if e.time >= e.push_until {
            w.robot_mut(slot).external_force = Vec3::ZERO;
        }
        e.actions_in = act;
    }

    /// After physics: state, rewards, terminations, histories, reset if done.
    /// `hidden`: this episode's cover, if it hides its hazard.
    fn post_step(
        &self,
        e: &mut Env,
        world: &mut RobotWorld,
        slot: usize,
        ok: bool,
        hidden: Option<&NoiseRegion>,
        auto_reset: bool,
    ) {
        let cfg = self.cfg;
        let dt = self.policy_dt();
        let act = e.actions_in;
        e.time += dt;
        let prev_qd = e.state.qd;
        world.state(slot, &mut e.state);
        let robot = world.robot(slot);
        e.torques = robot.torques;
        e.external_force = robot.external_force;
        e.external_torque = robot.external_torque;
        let st = &e.state;
        let finite = ok
            && st.base_pos.is_finite()
            && st.base_linvel.is_finite()
            && st.base_angvel.is_finite()
            && st.q.iter().chain(st.qd.iter()).all(|v| v.is_finite());
        if !finite {
            e.done.non_finite = true;
        } else {
            e.done.implausible = self.implausible(e, world, slot);
        }
        if e.done.unhealthy() {
            // Quarantine: nothing of this state reaches the outputs.
            e.reward = 0.0;
            e.terms = RewardTerms::default();
            self.reset(e, world, slot, false);
            return;
        }
        self.update_command(e);

        // Rewards.
        let inv = e.state.base_rot.inverse();
        let v = inv * e.state.base_linvel;
        let w = inv * e.state.base_angvel;
        let g = inv * Vec3::NEG_Z;
        let rw = &cfg.rewards;
        let mut t = RewardTerms::default();
        let dv = Vec2::new(e.command[0] - v.x, e.command[1] - v.y);
        t.tracking_lin_vel = (-dv.length_squared() / rw.tracking_sigma).exp();
        t.tracking_ang_vel = (-(e.command[2] - w.z).powi(2) / rw.tracking_sigma).exp();
        t.lin_vel_z = v.z * v.z;
        t.ang_vel_xy = w.x * w.x + w.y * w.y;
        t.orientation = g.x * g.x + g.y * g.y;
        t.torques = e.torques.iter().map(|x| x * x).sum();
        t.dof_acc = (0..NUM_JOINTS)
            .map(|k| ((e.state.qd[k] - prev_qd[k]) / dt).powi(2))
            .sum();
        t.action_rate = (0..16).map(|k| (act[k] - e.actions[0][k]).powi(2)).sum();
        let moving = Vec2::new(e.command[0], e.command[1]).length() > 0.1;
        for leg in 0..NUM_LEGS {
            let contact = e.contacts.foot[leg];
            let first = contact && !e.last_contact[leg] && e.air_time[leg] > 0.0;
            e.air_time[leg] += dt;
            if first && moving {
                t.feet_air_time += e.air_time[leg] - 0.5;
            }
            if contact {
                e.air_time[leg] = 0.0;
            }
            e.last_contact[leg] = contact;
        }
        t.collision = e
            .contacts
            .thigh
            .iter()
            .chain(e.contacts.shank.iter())
            .filter(|&&c| c)
            .count() as f32;
        let mut reward = t.total(rw, dt);

        // Terminations.
        let tc = &cfg.termination;
        let (roll, pitch) = {
            let (_, p, r) = e.state.base_rot.to_euler(glam::EulerRot::ZYX);
            (r, p)
        };
        e.done.base_contact = tc.base_contact && e.contacts.base;
        e.done.tilt = roll.abs() > tc.max_roll_pitch || pitch.abs() > tc.max_roll_pitch;
        let (bx, by) = (e.state.base_pos.x, e.state.base_pos.y);
        e.done.fall = !self.terrain.grid().is_traversable(bx, by)
            && e.state.base_pos.z < e.spawn_ground + cfg.robot.base_height - tc.fall_depth;
        if let (true, Some(c)) = (tc.hidden_cover, hidden) {
            let inside = |p: Vec3| c.contains(p.x, p.y);
            e.done.fall |= inside(e.state.base_pos) || e.state.feet.iter().any(|&f| inside(f));
        }
        e.done.timeout = e.time >= tc.episode_seconds - 1e-4;
        if e.done.terminated() {
            reward += rw.termination;
        }
        e.reward = reward;
        e.terms = t;

        // Histories.
        e.actions[1] = e.actions[0];
        e.actions[0] = act;
        e.pos_err_hist[1] = e.pos_err_hist[0];
        e.vel_hist[1] = e.vel_hist[0];
        for k in 0..NUM_JOINTS {
            e.pos_err_hist[0][k] = e.targets[k] - e.state.q[k];
            e.vel_hist[0][k] = e.state.qd[k];
        }
        e.last_qd = e.state.qd;
        if e.done.terminated() || e.done.truncated() {
            if auto_reset {
                self.reset(e, world, slot, true);
            } else {
                e.pending_reset = true;
            }
        }
    }

    /// The first [`HealthConfig`] bound a finite env's state (after `post_step` read it) violates.
    fn implausible(&self, e: &Env, world: &RobotWorld, slot: usize) -> Option<Implausible> {
        let h = &self.cfg.health;
        let st = &e.state;
        let height = st.base_pos.z - self.terrain.grid().height(st.base_pos.x, st.base_pos.y);
        // `within` is false for a NaN reading: it counts as implausible.
        let within = |v: f32, max: f32| v <= max;
        if !within(world.joint_error(slot), h.max_joint_error) {
            Some(Implausible::JointError)
        } else if !within(e.contacts.penetration, h.max_penetration) {
            Some(Implausible::Penetration)
        } else if !(within(st.base_linvel.length(), h.max_base_speed)
            && within(st.base_angvel.length(), h.max_base_angular_speed))
        {
            Some(Implausible::BaseSpeed)
        } else if !(height >= h.base_height[0] && height <= h.base_height[1]) {
            Some(Implausible::BaseHeight)
        } else {
            None
        }
    }

    fn proprio(&self, e: &Env, out: &mut [f32]) {
        let inv = e.state.base_rot.inverse();
        let v = inv * e.state.base_linvel;
        let w = inv * e.state.base_angvel;
        let g = inv * Vec3::NEG_Z;
        let mut wr = Writer::new(out, &PROPRIO);
        wr.put(
            "command",
            [e.command[0] * 2.0, e.command[1] * 2.0, e.command[2] * 0.25],
        );
        wr.put("gravity", g.to_array());
        wr.put("base_lin_vel", v.to_array());
        wr.put("base_ang_vel", w.to_array());
        let d = &self.cfg.robot.default_pose;
        wr.put("joint_pos", (0..NUM_JOINTS).map(|k| e.state.q[k] - d[k]));
        wr.put("joint_vel", e.state.qd);
        wr.put(
            "joint_pos_err_hist",
            e.pos_err_hist.iter().flatten().copied(),
        );
        wr.put("joint_vel_hist", e.vel_hist.iter().flatten().copied());
        wr.put("prev_actions", e.actions.iter().flatten().copied());
        wr.put(
            "leg_phase",
            e.ftg
                .phase
                .iter()
                .map(|p| p.sin())
                .chain(e.ftg.phase.iter().map(|p| p.cos())),
        );
        let freq = if self.cfg.gait.mode == ActionMode::Ftg {
            e.ftg.frequency
        } else {
            [0.0; 4]
        };
        wr.put("leg_freq", freq);
        wr.put("padding", []);
        wr.finish();
    }

    fn privileged(&self, e: &Env, out: &mut [f32]) {
        let c = &e.contacts;
        let b = |x: bool| if x { 1.0 } else { 0.0 };
        let mut wr = Writer::new(out, &PRIVILEGED);
        wr.put("foot_contact", c.foot.map(b));
        wr.put("foot_force", c.foot_force.iter().flat_map(|f| f.to_array()));
        wr.put(
            "foot_normal",
            c.foot_normal.iter().flat_map(|f| f.to_array()),
        );
        wr.put("friction", [e.friction; 4]);
        wr.put(
            "thigh_shank_contact",
            c.thigh.map(b).into_iter().chain(c.shank.map(b)),
        );
        let f = e.external_force * 0.01;
        let t = e.external_torque * 0.1;
        wr.put("external_wrench", [f.x, f.y, f.z, t.x, t.y, t.z]);
        wr.put("feet_air_time", e.air_time);
        wr.finish();
    }
}

/// A new noise episode for an env spawned at `spawn`: a new partition, then the hazard cover (if the
/// noise config has one) over the non-traversable ground of `grid` near the spawn, returned.
fn new_noise_episode(
    field: &mut NoiseField,
    grid: &HeightGrid,
    spawn: Vec3,
) -> Option<NoiseRegion> {
    field.reset_episode();
    let ground = grid.height(spawn.x, spawn.y);
    field.draw_cover(Vec2::new(spawn.x, spawn.y), ground, |x, y| {
        !grid.is_traversable(x, y)
    })
}

/// [`CommandConfig::cover_approach`]: the spawn `d` m before the near side of `cover` on the line from
/// `spawn` through the cover's centre, if the ground from 0.6 m behind it to that side is traversable,
/// inside the map and within 0.1 m of `ground` (the old spawn's height); else `None`.
fn approach_spawn(
    spawn: Vec2,
    ground: f32,
    cover: &NoiseRegion,
    d: f32,
    grid: &HeightGrid,
) -> Option<Vec2> {
    const STEP: f32 = 0.05;
    const BEHIND: f32 = 0.6;
    let (lo, hi) = (Vec2::from(cover.min), Vec2::from(cover.max));
    let to_centre = 0.5 * (lo + hi) - spawn;
    let dir = to_centre.normalize_or_zero();
    // From the centre of the square to its side along `dir`.
    let reach = 0.5 * (hi.x - lo.x) / dir.x.abs().max(dir.y.abs()).max(1e-6);
    let near = to_centre.length() - reach;
    if near <= 0.0 {
        return None;
    }
    let at = spawn + (near - d) * dir;
    let (min, max) = (grid.origin(), grid.max_corner());
    let steps = ((d + BEHIND) / STEP).ceil() as usize;
    let fits = (0..=steps).all(|k| {
        let p = at + dir * ((k as f32 * STEP).min(d + BEHIND) - BEHIND);
        p.cmpge(min).all()
            && p.cmple(max).all()
            && grid.is_traversable(p.x, p.y)
            && (grid.height(p.x, p.y) - ground).abs() <= 0.1
    });
    fits.then_some(at)
}

/// [`CommandConfig::toward_cover`]: with that probability (drawn from the env's stream only if it is
/// above 0), turn the just-spawned robot of env `e` (slot `slot` of `w`) to face `cover` and command
/// it to a goal beyond the cover. An episode without a cover gets a goal 2-8 m straight ahead instead,
/// so that the kind of command does not tell whether a cover lies on the way.
fn aim_at_cover(
    c: &CommandConfig,
    base_height: f32,
    e: &mut Env,
    w: &mut RobotWorld,
    slot: usize,
    cover: Option<&NoiseRegion>,
    grid: &HeightGrid,
) {
    if c.toward_cover <= 0.0 || e.rng.random::<f32>() >= c.toward_cover {
        return;
    }
    let spawn = Vec2::new(e.spawn.x, e.spawn.y);
    let goal = match cover {
        Some(cover) => {
            let (lo, hi) = (Vec2::from(cover.min), Vec2::from(cover.max));
            let centre = 0.5 * (lo + hi);
            let to_centre = centre - spawn;
            // A spawn inside the cover keeps its random heading and walks out through the cover's
            // far side.
            let line = if to_centre.length() > 0.3 {
                to_centre.y.atan2(to_centre.x)
            } else {
                yaw_of(e.state.base_rot)
            };
            let yaw = line + e.rng.random_range(-0.3..0.3f32);
            if c.cover_approach[1] > 0.0 && to_centre.length() > 0.3 {
                let d = uniform(&mut e.rng, c.cover_approach);
                if let Some(xy) = approach_spawn(spawn, e.spawn_ground, cover, d, grid) {
                    e.spawn_ground = grid.height(xy.x, xy.y);
                    e.spawn = Vec3::new(xy.x, xy.y, e.spawn_ground + base_height);
                }
            }
            w.reset(slot, e.spawn, Quat::from_rotation_z(yaw), &e.targets);
            w.state(slot, &mut e.state);
            centre + Vec2::from_angle(line) * (0.5 * (hi - lo).length() + 1.0)
        }
        None if c.clear_path => {
            let distance = e.rng.random_range(2.0..8.0f32);
            let clear = |yaw: f32| {
                let dir = Vec2::from_angle(yaw);
                let steps = ((distance + 0.5) / 0.05).ceil() as usize;
                (0..=steps).all(|k| {
                    let p = spawn + dir * (0.05 * k as f32);
                    grid.is_traversable(p.x, p.y)
                })
            };
            let mut yaw = 0.0;
            for _ in 0..CommandConfig::CLEAR_PATH_TRIES {
                yaw = e
                    .rng
                    .random_range(-std::f32::consts::PI..std::f32::consts::PI);
                if clear(yaw) {
                    break;
                }
            }
            w.reset(slot, e.spawn, Quat::from_rotation_z(yaw), &e.targets);
            w.state(slot, &mut e.state);
            spawn + Vec2::from_angle(yaw) * distance
        }
        None => {
            let ahead = Vec2::from_angle(yaw_of(e.state.base_rot));
            spawn + ahead * e.rng.random_range(2.0..8.0f32)
        }
    };
    e.kind = CommandKind::Goal(goal);
    e.goal_speed = uniform(&mut e.rng, c.toward_cover_speed);
    e.next_resample = f32::INFINITY;
}
