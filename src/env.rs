//! The adapter from [`wary_sim::task::LocomotionTask`] to [`wary_rl::env::VecEnv`], for all three
//! training stages.
//!
//! Observation groups (each `[N, dim]`): [`PROPRIO`], [`HEIGHTS_TRUE`], [`HEIGHTS_NOISY`],
//! [`HEIGHTS_MISSING`], [`PRIVILEGED`] as the task writes them, and [`ACTOR`] / [`CRITIC`], each the
//! concatenation of the parts an [`ObsSpec`] names (the teacher: `[proprio | heights_true |
//! privileged]` for both).
//!
//! The task runs with deferred resets ([`LocomotionTask::set_deferred_reset`]): after a step the
//! adapter observes every env, keeps the rows of the envs whose episode ended as
//! [`StepResult::final_obs`] (so time-outs bootstrap from the state they ended in), resets those envs
//! and observes again. Envs the task quarantined for a non-finite or implausible physics state
//! ([`wary_sim::task::HealthConfig`]) come back terminated with zero reward and already reset; they are
//! counted by cause in [`EnvStats`].

use wary_nn::Checkpoint;
use wary_rl::env::{ACTOR, CRITIC, Observations, StepResult, VecEnv};
use wary_sim::robot::RobotModel;
use wary_sim::task::obs::{HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
use wary_sim::task::reward::RewardTerms;
use wary_sim::task::{
    Implausible, LocomotionTask, Observations as TaskObs, StepOutputs, TaskConfig,
};
use wary_sim::terrain::TerrainMap;

/// Group name of the proprioception o_p.
pub const PROPRIO: &str = "proprio";
/// Group name of the true heights h*.
pub const HEIGHTS_TRUE: &str = "heights_true";
/// Group name of the noisy heights h~.
pub const HEIGHTS_NOISY: &str = "heights_noisy";
/// Group name of the missing mask of h~ (1 = missing).
pub const HEIGHTS_MISSING: &str = "heights_missing";
/// Group name of the privileged state s.
pub const PRIVILEGED: &str = "privileged";

/// One of the task's observation parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// o_p (133).
    Proprio,
    /// h* (208).
    HeightsTrue,
    /// h~ (208).
    HeightsNoisy,
    /// Missing mask of h~ (208).
    HeightsMissing,
    /// s (50).
    Privileged,
}

impl Part {
    /// Every part, in the order of the task's buffers.
    pub const ALL: [Part; 5] = [
        Part::Proprio,
        Part::HeightsTrue,
        Part::HeightsNoisy,
        Part::HeightsMissing,
        Part::Privileged,
    ];

    /// The group name.
    pub fn name(self) -> &'static str {
        match self {
            Part::Proprio => PROPRIO,
            Part::HeightsTrue => HEIGHTS_TRUE,
            Part::HeightsNoisy => HEIGHTS_NOISY,
            Part::HeightsMissing => HEIGHTS_MISSING,
            Part::Privileged => PRIVILEGED,
        }
    }

    /// Values per env.
    pub fn dim(self) -> usize {
        match self {
            Part::Proprio => PROPRIO_DIM,
            Part::HeightsTrue | Part::HeightsNoisy | Part::HeightsMissing => HEIGHTS_DIM,
            Part::Privileged => PRIVILEGED_DIM,
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Which parts the actor and the critic groups concatenate.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObsSpec {
    /// Parts of [`ACTOR`], in order.
    pub actor: Vec<Part>,
    /// Parts of [`CRITIC`], in order.
    pub critic: Vec<Part>,
}

impl ObsSpec {
    /// The teacher's: `[proprio | heights_true | privileged]` for both heads.
    pub fn teacher() -> Self {
        let p = vec![Part::Proprio, Part::HeightsTrue, Part::Privileged];
        Self {
            actor: p.clone(),
            critic: p,
        }
    }

    /// The students': the actor sees `[proprio | heights_noisy]` (what the student's encoder reads,
    /// wary_policy's `RAW_ACTOR_DIM`), the critic the teacher's `[proprio | heights_true |
    /// privileged]` (the teacher labels from it in stage 2; the privileged critic of stage 3).
    pub fn student() -> Self {
        Self {
            actor: vec![Part::Proprio, Part::HeightsNoisy],
            critic: vec![Part::Proprio, Part::HeightsTrue, Part::Privileged],
        }
    }

    /// The students' groups for a student that also reads the scan's missing mask
    /// (`wary_policy::StudentConfig::missing_input`): actor `[proprio | heights_noisy |
    /// heights_missing]`; `false` is [`ObsSpec::student`].
    pub fn student_reading_mask(missing: bool) -> Self {
        let mut s = Self::student();
        if missing {
            s.actor.push(Part::HeightsMissing);
        }
        s
    }

    /// The students' groups for `student` ([`ObsSpec::student_reading_mask`] of its config).
    pub fn for_student(student: &wary_policy::Student) -> Self {
        Self::student_reading_mask(student.config().missing_input)
    }

    /// Width of the actor group.
    pub fn actor_dim(&self) -> usize {
        Self::dim(&self.actor)
    }

    /// Width of the critic group.
    pub fn critic_dim(&self) -> usize {
        Self::dim(&self.critic)
    }

    fn dim(parts: &[Part]) -> usize {
        parts.iter().map(|p| p.dim()).sum()
    }

    fn groups(&self) -> Vec<(&'static str, usize)> {
        let mut g: Vec<(&str, usize)> = Part::ALL.iter().map(|p| (p.name(), p.dim())).collect();
        g.push((ACTOR, Self::dim(&self.actor)));
        g.push((CRITIC, Self::dim(&self.critic)));
        g
    }
}

/// A fixed per-column normalisation of one observation group, `clamp((x − mean) · scale, ±clip)`
/// computed in f64 exactly as `wary_rl::normalizer::Normalizer::normalize` does, so a group
/// normalised here equals the same columns normalised by the normaliser it was taken from. Columns
/// with `scale = 1, mean = 0` pass through.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupNorm {
    /// Per-column mean.
    pub mean: Vec<f64>,
    /// Per-column `1 / (std + eps)`.
    pub scale: Vec<f64>,
    /// Clip of the normalised values (infinite: none).
    pub clip: f32,
}

impl GroupNorm {
    /// The identity on `dim` columns.
    pub fn identity(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            scale: vec![1.0; dim],
            clip: f32::INFINITY,
        }
    }

    /// Columns `src_cols` of `norm`'s statistics placed at `dst_start..` of a `dim`-column identity.
    pub fn from_normalizer(
        norm: &wary_rl::normalizer::Normalizer,
        src_cols: std::ops::Range<usize>,
        dim: usize,
        dst_start: usize,
    ) -> Self {
        let mut g = Self::identity(dim);
        g.clip = norm.clip;
        for (k, j) in src_cols.enumerate() {
            g.mean[dst_start + k] = norm.mean()[j];
            g.scale[dst_start + k] = 1.0 / (norm.var()[j].sqrt() + norm.eps);
        }
        g
    }

    /// Normalise rows `x: [rows, dim]` in place.
    pub fn apply(&self, x: &mut [f32]) {
        let d = self.mean.len();
        for row in x.chunks_exact_mut(d) {
            for j in 0..d {
                if self.scale[j] == 1.0 && self.mean[j] == 0.0 {
                    continue;
                }
                let z = ((row[j] as f64 - self.mean[j]) * self.scale[j]) as f32;
                row[j] = z.clamp(-self.clip, self.clip);
            }
        }
    }
}

/// Statistics the adapter gathers between two [`TaskEnv::drain_stats`] calls.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct EnvStats {
    /// Env steps counted.
    pub steps: u64,
    /// Sum over env steps of each reward term's weighted contribution ([`RewardTerms::NAMES`]).
    pub term_sums: [f64; 10],
    /// Sum of the rewards.
    pub reward_sum: f64,
    /// Episodes ended by base contact.
    pub base_contact: u64,
    /// Episodes ended by tilt.
    pub tilt: u64,
    /// Episodes ended by falling into a non-traversable cell.
    pub fall: u64,
    /// Episodes ended by the time-out.
    pub timeout: u64,
    /// Envs quarantined (reported as terminated, reset) for a non-finite physics state.
    pub non_finite: u64,
    /// Envs quarantined for a joint constraint error above `health.max_joint_error`
    /// ([`wary_sim::task::HealthConfig`]).
    pub implausible_joint_error: u64,
    /// Envs quarantined for a ground penetration deeper than `health.max_penetration`.
    pub implausible_penetration: u64,
    /// Envs quarantined for a base speed above `health.max_base_speed` / `max_base_angular_speed`.
    pub implausible_base_speed: u64,
    /// Envs quarantined for a base height outside `health.base_height`.
    pub implausible_base_height: u64,
}

impl EnvStats {
    /// Every quarantine: non-finite and implausible physics states.
    pub fn unhealthy(&self) -> u64 {
        self.non_finite
            + self.implausible_joint_error
            + self.implausible_penetration
            + self.implausible_base_speed
            + self.implausible_base_height
    }

    /// Mean contribution per env step of each term, `(name, value)`.
    pub fn mean_terms(&self) -> Vec<(&'static str, f64)> {
        let n = self.steps.max(1) as f64;
        RewardTerms::NAMES
            .iter()
            .zip(self.term_sums)
            .map(|(&k, s)| (k, s / n))
            .collect()
    }
}

/// Format tag of [`TaskEnv`]'s checkpoint state (see [`VecEnv::save_state`] on [`TaskEnv`]).
pub const STATE_FORMAT: &str = "wary-task-env/snapshot-1";

/// The format of checkpoints written before the exact snapshot existed: the seed and each env's
/// curriculum level only. They still load (the episodes under way restart on their levels, so the
/// run continues from the same curriculum but not bit-for-bit), with a warning on stderr.
pub const LEGACY_LEVELS_FORMAT: &str = "wary-task-env/levels-1";

/// A [`LocomotionTask`] as a [`VecEnv`]: see the module docs.
pub struct TaskEnv {
    cfg: TaskConfig,
    /// A fixed terrain (evaluation scenarios) instead of the one the config generates.
    terrain: Option<TerrainMap>,
    task: LocomotionTask,
    spec: ObsSpec,
    seed: u64,
    built_with: u64,
    fresh: bool,
    parts: [Vec<f32>; 5],
    /// Fixed normalisation of the actor and critic groups.
    norms: [Option<GroupNorm>; 2],
    res: StepResult,
    stats: EnvStats,
}

impl std::fmt::Debug for TaskEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskEnv")
            .field("task", &self.task)
            .field("spec", &self.spec)
            .finish()
    }
}

impl TaskEnv {
    /// Build the task for `seed` (terrain, worlds, every env reset) with the observation `spec`.
    ///
    /// # Errors
    /// If the task config is invalid.
    pub fn new(cfg: TaskConfig, spec: ObsSpec, seed: u64) -> Result<Self, wary_sim::SimError> {
        Self::with_terrain(cfg, None, spec, seed)
    }

    /// As [`TaskEnv::new`] on a given terrain map (e.g. an evaluation scenario) instead of the one
    /// `cfg.terrain` generates.
    ///
    /// # Errors
    /// If the task config is invalid.
    pub fn with_terrain(
        cfg: TaskConfig,
        terrain: Option<TerrainMap>,
        spec: ObsSpec,
        seed: u64,
    ) -> Result<Self, wary_sim::SimError> {
        let task = Self::build(&cfg, terrain.as_ref(), seed)?;
        let n = cfg.num_envs;
        let parts = Part::ALL.map(|p| vec![0.0; n * p.dim()]);
        let groups = spec.groups();
        let mut env = Self {
            res: StepResult::new(n, &groups),
            cfg,
            terrain,
            task,
            spec,
            seed,
            built_with: seed,
            fresh: true,
            parts,
            norms: [None, None],
            stats: EnvStats::default(),
        };
        env.observe_into_obs();
        Ok(env)
    }

    fn build(
        cfg: &TaskConfig,
        terrain: Option<&TerrainMap>,
        seed: u64,
    ) -> Result<LocomotionTask, wary_sim::SimError> {
        let mut task = match terrain {
            Some(t) => {
                LocomotionTask::with_parts(cfg.clone(), RobotModel::anymal_d(), t.clone(), seed)?
            }
            None => LocomotionTask::new(cfg.clone(), seed)?,
        };
        task.set_deferred_reset(true);
        Ok(task)
    }

    /// The task (e.g. for evaluation: commands, states, terrain).
    pub fn task(&self) -> &LocomotionTask {
        &self.task
    }

    /// The task, mutable (set commands, goals, noise regions).
    pub fn task_mut(&mut self) -> &mut LocomotionTask {
        &mut self.task
    }

    /// The observation spec.
    pub fn spec(&self) -> &ObsSpec {
        &self.spec
    }

    /// Normalise the actor (`critic = false`) or critic group with `norm` from now on (stages 2 and 3
    /// feed the students the teacher's statistics).
    ///
    /// # Panics
    /// If `norm` does not have the group's width.
    #[track_caller]
    pub fn set_group_norm(&mut self, critic: bool, norm: GroupNorm) {
        let dim = if critic {
            self.spec.critic_dim()
        } else {
            self.spec.actor_dim()
        };
        assert_eq!(
            norm.mean.len(),
            dim,
            "set_group_norm: the group has {dim} columns"
        );
        self.norms[critic as usize] = Some(norm);
        compose(&self.parts, &self.spec, &self.norms, &mut self.res.obs);
    }

    /// Re-read every observation of the current state (after changing the task from outside).
    pub fn refresh(&mut self) {
        self.observe_into_obs();
    }

    /// The statistics since the last call, and start counting anew.
    pub fn drain_stats(&mut self) -> EnvStats {
        std::mem::take(&mut self.stats)
    }

    /// Restore a [`LEGACY_LEVELS_FORMAT`] env state.
    fn load_levels(&mut self, ckpt: &Checkpoint, prefix: &str) -> wary_rl::Result<()> {
        let bad = |reason: String| wary_rl::Error::Checkpoint {
            path: ckpt.path().into(),
            reason,
        };
        let key = format!("{prefix}.levels");
        let raw = ckpt
            .meta(&key)
            .ok_or_else(|| bad(format!("metadata `{key}` is missing")))?;
        let levels: Vec<usize> = raw
            .split(',')
            .map(|x| x.parse::<usize>())
            .collect::<Result<_, _>>()
            .map_err(|e| bad(format!("metadata `{key}`: {e}")))?;
        let n = self.task.num_envs();
        let max = self.task.terrain().levels();
        if levels.len() != n || levels.iter().any(|&l| l >= max) {
            return Err(bad(format!(
                "`{key}` has {} levels (max {:?}), the task has {n} envs and {max} levels",
                levels.len(),
                levels.iter().max()
            )));
        }
        let seed: u64 = ckpt.meta_parse(&format!("{prefix}.seed"))?;
        let mut task =
            Self::build(&self.cfg, self.terrain.as_ref(), seed).map_err(|e| bad(e.to_string()))?;
        for (i, &l) in levels.iter().enumerate() {
            task.set_level(i, l);
            task.reset_env(i);
        }
        eprintln!(
            "{}: env state in the old `{LEGACY_LEVELS_FORMAT}` format: curriculum levels restored, \
             episodes restarted (the run does not continue bit-for-bit)",
            ckpt.path().display()
        );
        self.task = task;
        self.seed = seed;
        self.built_with = seed;
        self.fresh = false;
        self.observe_into_obs();
        Ok(())
    }

    fn observe_parts(&mut self) {
        let [p, ht, hn, hm, s] = &mut self.parts;
        self.task.observe(TaskObs {
            proprio: p,
            heights_true: ht,
            heights_noisy: hn,
            heights_missing: hm,
            privileged: s,
        });
    }

    /// Observe and write every group of `res.obs`.
    fn observe_into_obs(&mut self) {
        self.observe_parts();
        compose(&self.parts, &self.spec, &self.norms, &mut self.res.obs);
    }
}

fn compose(
    parts: &[Vec<f32>; 5],
    spec: &ObsSpec,
    norms: &[Option<GroupNorm>; 2],
    obs: &mut Observations,
) {
    for p in Part::ALL {
        obs.get_mut(p.name()).copy_from_slice(&parts[p.index()]);
    }
    for (k, (group, list)) in [(ACTOR, &spec.actor), (CRITIC, &spec.critic)]
        .into_iter()
        .enumerate()
    {
        let dim = ObsSpec::dim(list);
        let out = obs.get_mut(group);
        for (i, row) in out.chunks_exact_mut(dim).enumerate() {
            let mut at = 0;
            for p in list {
                let d = p.dim();
                row[at..at + d].copy_from_slice(&parts[p.index()][i * d..(i + 1) * d]);
                at += d;
            }
        }
        if let Some(norm) = &norms[k] {
            norm.apply(out);
        }
    }
}

impl VecEnv for TaskEnv {
    fn num_envs(&self) -> usize {
        self.task.num_envs()
    }

    fn action_dim(&self) -> usize {
        self.task.action_dim()
    }

    fn seed(&mut self, seed: u64) {
        self.seed = seed;
    }

    /// Rebuild the task from the current seed (terrain, every env's stream) unless it is untouched
    /// since it was built with that seed, and observe.
    fn reset(&mut self) -> &Observations {
        if !(self.fresh && self.built_with == self.seed) {
            // The config was validated when this env was built.
            self.task = Self::build(&self.cfg, self.terrain.as_ref(), self.seed)
                .expect("validated task config");
            self.built_with = self.seed;
        }
        self.fresh = true;
        self.observe_into_obs();
        &self.res.obs
    }

    fn observations(&self) -> &Observations {
        &self.res.obs
    }

    fn step(&mut self, actions: &[f32]) -> &StepResult {
        self.fresh = false;
        let res = &mut self.res;
        self.task.step(
            actions,
            StepOutputs {
                reward: &mut res.rewards,
                terminated: &mut res.terminated,
                truncated: &mut res.truncated,
            },
        );
        let n = self.task.num_envs();
        let dt = self.task.policy_dt();
        let w = self.task.config().rewards;
        let mut any_done = false;
        for i in 0..n {
            let t = self.task.reward_terms(i).weighted(&w, dt);
            for (s, x) in self.stats.term_sums.iter_mut().zip(t) {
                *s += x as f64;
            }
            self.stats.reward_sum += self.res.rewards[i] as f64;
            let d = self.task.done_flags(i);
            self.stats.base_contact += d.base_contact as u64;
            self.stats.tilt += d.tilt as u64;
            self.stats.fall += d.fall as u64;
            self.stats.timeout += (d.timeout && !d.terminated()) as u64;
            self.stats.non_finite += d.non_finite as u64;
            if let Some(cause) = d.implausible {
                *match cause {
                    Implausible::JointError => &mut self.stats.implausible_joint_error,
                    Implausible::Penetration => &mut self.stats.implausible_penetration,
                    Implausible::BaseSpeed => &mut self.stats.implausible_base_speed,
                    Implausible::BaseHeight => &mut self.stats.implausible_base_height,
                } += 1;
            }
            any_done |= self.res.terminated[i] || self.res.truncated[i];
        }
        self.stats.steps += n as u64;
        self.observe_into_obs();
        if any_done {
            for i in 0..n {
                if self.res.terminated[i] || self.res.truncated[i] {
                    self.res.final_obs.copy_row_from(&self.res.obs, i);
                }
            }
            self.task.reset_done();
            self.observe_into_obs();
        }
        &self.res
    }

    fn reset_env(&mut self, env: usize) {
        self.task.reset_env(env);
        self.observe_into_obs();
    }

    /// Stores the task's exact snapshot ([`LocomotionTask::snapshot`]) and the seed: restoring
    /// continues bit for bit. Format `wary-task-env/snapshot-1`: metadata `{prefix}.format`,
    /// `{prefix}.seed` and `{prefix}.snapshot_bytes` (the byte count), and the f32 tensor
    /// `{prefix}.snapshot` of `ceil(bytes / 3)` values, each holding three bytes as the integer
    /// `b0 + 256 b1 + 65536 b2` (exact in f32, never NaN), the last one zero-padded; and the current
    /// observations as `{prefix}.obs.{part}` (`[N, dim]` per [`Part`]), since observing again would
    /// draw the noisy scan anew.
    fn save_state(&self, ckpt: &mut Checkpoint, prefix: &str) {
        let bytes = self.task.snapshot();
        ckpt.set_meta(format!("{prefix}.format"), STATE_FORMAT);
        ckpt.set_meta(format!("{prefix}.seed"), self.seed.to_string());
        ckpt.set_meta(format!("{prefix}.snapshot_bytes"), bytes.len().to_string());
        let data: Vec<f32> = bytes
            .chunks(3)
            .map(|c| {
                let v = c.iter().rev().fold(0u32, |acc, &b| (acc << 8) | b as u32);
                v as f32
            })
            .collect();
        let n = data.len();
        ckpt.insert(
            format!("{prefix}.snapshot"),
            wary_nn::Tensor::from_vec(data, &[n][..]),
        );
        // The current observations: observing again would draw the noisy scan anew.
        let envs = self.task.num_envs();
        for p in Part::ALL {
            ckpt.insert(
                format!("{prefix}.obs.{}", p.name()),
                wary_nn::Tensor::from_vec(self.parts[p.index()].clone(), &[envs, p.dim()][..]),
            );
        }
    }

    fn load_state(&mut self, ckpt: &Checkpoint, prefix: &str) -> wary_rl::Result<()> {
        let bad = |key: &str, reason: String| wary_rl::Error::Checkpoint {
            path: ckpt.path().into(),
            reason: format!("`{key}`: {reason}"),
        };
        let key = format!("{prefix}.format");
        match ckpt.meta(&key) {
            Some(STATE_FORMAT) => {}
            Some(LEGACY_LEVELS_FORMAT) => return self.load_levels(ckpt, prefix),
            other => {
                return Err(bad(
                    &key,
                    format!("is {other:?}, expected {STATE_FORMAT:?}"),
                ));
            }
        }
        let seed: u64 = ckpt.meta_parse(&format!("{prefix}.seed"))?;
        let len: usize = ckpt.meta_parse(&format!("{prefix}.snapshot_bytes"))?;
        let key = format!("{prefix}.snapshot");
        let t = ckpt.tensor_shaped(&key, &[len.div_ceil(3)])?;
        let mut bytes = Vec::with_capacity(len + 2);
        for &v in t.data() {
            if !((0.0..16_777_216.0).contains(&v) && v.fract() == 0.0) {
                return Err(bad(&key, format!("holds {v}, not a 3-byte integer")));
            }
            let v = v as u32;
            bytes.extend([v as u8, (v >> 8) as u8, (v >> 16) as u8]);
        }
        bytes.truncate(len);
        let mut task = Self::build(&self.cfg, self.terrain.as_ref(), seed)
            .map_err(|e| bad(&key, e.to_string()))?;
        task.restore(&bytes).map_err(|e| bad(&key, e.to_string()))?;
        let envs = task.num_envs();
        let mut parts = Vec::with_capacity(Part::ALL.len());
        for p in Part::ALL {
            let t = ckpt.tensor_shaped(&format!("{prefix}.obs.{}", p.name()), &[envs, p.dim()])?;
            parts.push(t.data().to_vec());
        }
        self.task = task;
        for (dst, src) in self.parts.iter_mut().zip(parts) {
            *dst = src;
        }
        compose(&self.parts, &self.spec, &self.norms, &mut self.res.obs);
        self.seed = seed;
        self.built_with = seed;
        self.fresh = false;
        Ok(())
    }
}
