//! Evaluation building blocks shared by the evaluation examples: scenario terrains, placing robots,
//! running seeded trials with a controller, and per-trial records.
//!
//! A trial is one env of a [`TaskEnv`] placed at a start pose with a fixed command; it runs for a
//! fixed number of policy steps and its record freezes at the first termination (the adapter resets
//! the env afterwards, and what it does then is ignored).

pub mod calibration;
pub mod risk;
pub mod scenarios;

use std::path::Path;

use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use wary_nn::Tape;
use wary_policy::inference::{InferenceMode, StepOutput, StudentInference, StudentState};
use wary_policy::obs::PROPRIO_DIM;
use wary_policy::{Student, Teacher};
use wary_rl::actor_critic::Policy;
use wary_rl::env::{ACTOR, VecEnv};
use wary_rl::normalizer::Normalizer;
use wary_sim::glam::Vec2;
use wary_sim::task::{RandomizationConfig, TaskConfig};
use wary_sim::terrain::{TerrainConfig, TerrainKind, TerrainMap, TerrainProportions};

use crate::env::TaskEnv;

/// Something that turns the env's current observations into actions `[N, A]`.
pub trait Controller {
    /// Write the actions for the current observations of `env`.
    fn act(&mut self, env: &TaskEnv, actions: &mut [f32]);
    /// Forget the recurrent state of the envs with `mask[i]` (new episodes).
    fn reset(&mut self, _mask: &[bool]) {}
    /// A short name for reports.
    fn name(&self) -> String;
    /// The per-point total variance `[N, 208]` of the last act, for a student (drawing).
    fn variance(&self) -> Option<&[f32]> {
        self.output().map(|o| o.total_variance.as_slice())
    }
    /// The whole output of the last act (actions, mean belief, height reconstruction and its total
    /// variance), for a student.
    fn output(&self) -> Option<&StepOutput> {
        None
    }
}

/// A trained teacher acting with its mean action on the `actor` group.
pub struct TeacherController {
    /// The network.
    pub policy: Teacher,
    /// Its observation normaliser.
    pub norm: Normalizer,
    tape: Tape,
    buf: Vec<f32>,
}

impl TeacherController {
    /// Load a run checkpoint or a shipped teacher file (`policy.*` tensors and the `norm.actor`
    /// statistics) into a network built from `cfg`. Reads the file only.
    ///
    /// # Errors
    /// If the file is missing, truncated, or does not fit the network; the error names the file.
    pub fn load(path: &Path, cfg: &wary_policy::TeacherConfig) -> anyhow::Result<Self> {
        let mut policy = Teacher::new(
            cfg,
            &mut wary_rl::rng::stream(0, wary_rl::rng::streams::INIT),
        )?;
        let mut norm = Normalizer::new(policy.actor_dim(), true);
        wary_rl::runner::load_for_eval(path, &mut policy, &mut norm).map_err(|e| {
            anyhow::anyhow!(
                "cannot load the teacher from {}: {e} (train one with `cargo run --release --example train_teacher`)",
                path.display()
            )
        })?;
        Ok(Self {
            policy,
            norm,
            tape: Tape::new(),
            buf: Vec::new(),
        })
    }
}

impl Controller for TeacherController {
    fn act(&mut self, env: &TaskEnv, actions: &mut [f32]) {
        let n = env.num_envs();
        let d = self.policy.actor_dim();
        self.buf.clear();
        self.buf.extend_from_slice(env.observations().get(ACTOR));
        self.norm.normalize(&mut self.buf);
        let mut g = self.tape.no_grad(self.policy.params());
        let x = g.input_slice(&self.buf, [n, d]);
        let out = self.policy.actor(&mut g, x, None);
        actions.copy_from_slice(g.value(out.mean));
    }

    fn name(&self) -> String {
        "teacher".into()
    }
}

/// A distilled or fine-tuned student acting with its mean actions (the action net's output) on the
/// env's `actor` group `[proprio | heights_noisy]` (`[proprio | heights_noisy | heights_missing]` for
/// a student reading the missing mask, [`crate::env::ObsSpec::for_student`]; the proprio normalised
/// with the teacher's
/// statistics by the env, see [`crate::stages::student::student_env`]), running the configured
/// `M = K·D` passes ([`InferenceMode::configured`]) with dropout masks from its own seeded stream.
pub struct StudentController {
    /// The network.
    pub student: Student,
    state: StudentState,
    inference: StudentInference,
    mode: InferenceMode,
    rng: ChaCha8Rng,
    proprio: Vec<f32>,
    heights: Vec<f32>,
    non_finite: Vec<usize>,
    flagged: Vec<bool>,
    name: String,
}

impl StudentController {
    /// Load a student file (written by `distill_student` or `finetune_student`) for an env of
    /// `num_envs` envs; `seed` seeds the dropout masks. Reads the file only.
    ///
    /// # Errors
    /// If the file is missing or not a student checkpoint; the error names the file and the command
    /// that produces one.
    pub fn load(path: &Path, num_envs: usize, seed: u64) -> anyhow::Result<Self> {
        let student = Student::load(path).map_err(|e| {
            anyhow::anyhow!(
                "cannot load the student from {}: {e} (produce one with `cargo run --release --example distill_student` or `cargo run --release --example finetune_student`)",
                path.display()
            )
        })?;
        Ok(Self::new(student, num_envs, seed, "student"))
    }

    /// A controller around `student` for `num_envs` envs, reported as `name`.
    pub fn new(student: Student, num_envs: usize, seed: u64, name: &str) -> Self {
        Self {
            state: StudentState::new(&student, num_envs),
            mode: InferenceMode::configured(&student),
            student,
            inference: StudentInference::new(),
            rng: wary_rl::rng::stream(seed, 0x5eed_0e7a),
            proprio: Vec::new(),
            heights: Vec::new(),
            non_finite: vec![0; num_envs],
            flagged: vec![false; num_envs],
            name: name.into(),
        }
    }

    /// Report as `name`.
    pub fn with_name(mut self, name: &str) -> Self {
        self.name = name.into();
        self
    }

    /// The inference mode (`M = K·D` passes).
    pub fn mode(&self) -> InferenceMode {
        self.mode
    }

    /// Per env, the steps since its last reset at which an input was non-finite (zeroed before the
    /// student read it; 0 for a healthy run).
    pub fn non_finite_steps(&self) -> &[usize] {
        &self.non_finite
    }

    /// The output of the last [`Controller::act`]: actions, mean belief, the height reconstruction
    /// (`heights_mean`, m) and its per-point total variance (m²), `[N, ·]` each.
    pub fn last(&self) -> &StepOutput {
        self.inference.output()
    }
}

impl Controller for StudentController {
    fn act(&mut self, env: &TaskEnv, actions: &mut [f32]) {
        let n = env.num_envs();
        let d = env.spec().actor_dim();
        let hi = self.student.config().height_input();
        assert_eq!(
            d,
            PROPRIO_DIM + hi,
            "StudentController: the env's actor group must be what the student reads (ObsSpec::for_student)"
        );
        assert_eq!(
            self.state.num_envs(),
            n,
            "StudentController: built for {} envs, the env has {n}",
            self.state.num_envs()
        );
        let actor = env.observations().get(ACTOR);
        self.proprio.clear();
        self.heights.clear();
        for row in actor.chunks_exact(d) {
            self.proprio.extend_from_slice(&row[..PROPRIO_DIM]);
            self.heights.extend_from_slice(&row[PROPRIO_DIM..]);
        }
        // A diverging robot (an untrained policy feeding back its own actions) can overflow the
        // normalised inputs to ±inf: such values are zeroed and counted per env, so that one env
        // cannot stop the evaluation of the others.
        for (buf, dim) in [(&mut self.proprio, PROPRIO_DIM), (&mut self.heights, hi)] {
            for (e, row) in buf.chunks_exact_mut(dim).enumerate() {
                let mut bad = false;
                for v in row.iter_mut().filter(|v| !v.is_finite()) {
                    *v = 0.0;
                    bad = true;
                }
                if bad && !self.flagged[e] {
                    self.flagged[e] = true;
                    self.non_finite[e] += 1;
                }
            }
        }
        self.flagged.fill(false);
        let out = self
            .inference
            .step(
                &self.student,
                &mut self.state,
                &self.proprio,
                &self.heights,
                self.mode,
                &mut self.rng,
            )
            .unwrap_or_else(|e| unreachable!("StudentController: inputs were made finite: {e}"));
        actions.copy_from_slice(&out.actions);
    }

    fn reset(&mut self, mask: &[bool]) {
        self.state.reset(mask);
        for (c, r) in self.non_finite.iter_mut().zip(mask) {
            if *r {
                *c = 0;
            }
        }
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn output(&self) -> Option<&StepOutput> {
        Some(self.inference.output())
    }
}

/// The persistence of the students' scan noise in training (`configs/distill.toml`,
/// `task.noise.persistence_cell`), which the evaluations use by default: a region's noise stays fixed
/// over the episode in 30 cm world cells.
pub const STUDENT_PERSISTENCE_CELL: f32 = 0.3;

/// Evaluation settings of a task config: no curriculum, no domain randomisation or pushes, `n` envs,
/// and the rest (robot, physics, gait, rewards, terminations, noise) as trained.
pub fn eval_task(trained: &TaskConfig, n: usize) -> TaskConfig {
    TaskConfig {
        num_envs: n,
        curriculum: false,
        randomization: RandomizationConfig {
            friction: [1.0, 1.0],
            added_mass: [0.0, 0.0],
            push_interval: 0.0,
            push_velocity: 0.0,
            push_duration: 0.1,
            motor_strength: [1.0, 1.0],
            joint_pos_spread: 0.0,
        },
        ..trained.clone()
    }
}

/// A map of one terrain kind: `levels` rows of `columns` tiles of `tile` m, with a `border` m flat
/// frame. Flat ground is `TerrainKind::Flat` with one level.
pub fn kind_map(
    kind: TerrainKind,
    levels: usize,
    columns: usize,
    tile: f32,
    border: f32,
    seed: u64,
) -> anyhow::Result<TerrainMap> {
    let cfg = TerrainConfig {
        tile_size: tile,
        levels,
        columns,
        border,
        proportions: TerrainProportions::only(kind),
        ..TerrainConfig::default()
    };
    Ok(TerrainMap::generate(&cfg, seed)?)
}

/// Paint the axis-aligned world rectangle `[x0, x1] × [y0, y1]` of `map` to `height` (m), marking it
/// non-traversable when `obstacle`.
pub fn paint_box(
    map: &mut TerrainMap,
    x0: f32,
    x1: f32,
    y0: f32,
    y1: f32,
    height: f32,
    obstacle: bool,
) {
    let grid = map.grid_mut();
    let (o, r) = (grid.origin(), grid.resolution());
    for iy in 0..grid.ny() {
        for ix in 0..grid.nx() {
            let (x, y) = (o.x + ix as f32 * r, o.y + iy as f32 * r);
            if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) {
                grid.set(ix, iy, height, !obstacle);
            }
        }
    }
}

/// What happened in one trial.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TrialRecord {
    /// Env index (its seeded stream).
    pub env: usize,
    /// Base position (world, m) at every policy step.
    pub path: Vec<[f32; 3]>,
    /// Base velocity in the yaw frame at every step: forward, lateral (m/s), yaw rate (rad/s).
    pub velocity: Vec<[f32; 3]>,
    /// Foot contacts at every step (LF, RF, LH, RH).
    pub contacts: Vec<[bool; 4]>,
    /// Step of the first termination, if any.
    pub ended_at: Option<usize>,
    /// Why it ended: `base_contact`, `tilt`, `fall`, `non_finite` or `implausible_joint_error`,
    /// `implausible_penetration`, `implausible_base_speed`, `implausible_base_height` (the health
    /// check's quarantines; empty: it ran to the end).
    pub end_cause: String,
    /// Step at which the task's episode time-out cut the trial (the record stops there: the adapter
    /// then resets the env, and its new episode is not part of the trial).
    pub timed_out_at: Option<usize>,
}

impl TrialRecord {
    /// Whether the trial ended by a termination (fall, base contact, tilt) or a quarantine (a
    /// non-finite or implausible physics state).
    pub fn terminated(&self) -> bool {
        self.ended_at.is_some()
    }
}

/// The command of a trial.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub enum Command {
    /// A fixed velocity command (v_x, v_y, yaw rate) in the base frame.
    Velocity([f32; 3]),
    /// Walk at `speed` (m/s) towards a world point, turning to face it.
    Goal {
        /// The goal (world, m).
        at: [f32; 2],
        /// Speed (m/s).
        speed: f32,
    },
}

/// Place env `i` at `starts[i]` = (xy, yaw), give it `commands[i]`, and run `steps` policy steps of
/// `ctrl`; `on_step(step, env)` sees the env after every step (and may change it, e.g. move a noise
/// region, then [`TaskEnv::refresh`] the observations the next act reads). Returns one record per env.
pub fn run_trials(
    env: &mut TaskEnv,
    ctrl: &mut dyn Controller,
    starts: &[(Vec2, f32)],
    commands: &[Command],
    steps: usize,
    on_step: impl FnMut(usize, &mut TaskEnv, &dyn Controller),
) -> Vec<TrialRecord> {
    run_trials_prepared(env, ctrl, starts, commands, steps, |_| {}, on_step)
}

/// [`run_trials`] with `prepare(env)` called once after the envs are placed (which starts new noise
/// episodes) and before the first observation: for what a placement would undo, such as a noise
/// field's cover.
pub fn run_trials_prepared(
    env: &mut TaskEnv,
    ctrl: &mut dyn Controller,
    starts: &[(Vec2, f32)],
    commands: &[Command],
    steps: usize,
    prepare: impl FnOnce(&mut TaskEnv),
    mut on_step: impl FnMut(usize, &mut TaskEnv, &dyn Controller),
) -> Vec<TrialRecord> {
    let n = env.num_envs();
    assert!(
        starts.len() == n && commands.len() == n,
        "run_trials: {n} envs need {n} starts and commands, got {} and {}",
        starts.len(),
        commands.len()
    );
    for (i, (xy, yaw)) in starts.iter().enumerate() {
        let t = env.task_mut();
        t.place(i, *xy, *yaw);
        match commands[i] {
            Command::Velocity(c) => t.set_command(i, c),
            Command::Goal { at, speed } => t.set_goal(i, Vec2::from(at), speed),
        }
    }
    prepare(env);
    env.refresh();
    ctrl.reset(&vec![true; n]);
    let mut rec: Vec<TrialRecord> = (0..n)
        .map(|env| TrialRecord {
            env,
            ..Default::default()
        })
        .collect();
    let mut actions = vec![0.0f32; n * env.action_dim()];
    for step in 0..steps {
        ctrl.act(env, &mut actions);
        let res = env.step(&actions);
        let ended: Vec<(bool, bool)> = (0..n)
            .map(|i| (res.terminated[i], res.truncated[i]))
            .collect();
        for (i, r) in rec.iter_mut().enumerate() {
            if r.ended_at.is_some() {
                continue;
            }
            let task = env.task();
            let flags = task.done_flags(i);
            let (term, trunc) = ended[i];
            if term || flags.unhealthy() {
                use wary_sim::task::Implausible;
                r.ended_at = Some(step);
                r.end_cause = if flags.fall {
                    "fall"
                } else if flags.base_contact {
                    "base_contact"
                } else if flags.tilt {
                    "tilt"
                } else {
                    match flags.implausible {
                        Some(Implausible::JointError) => "implausible_joint_error",
                        Some(Implausible::Penetration) => "implausible_penetration",
                        Some(Implausible::BaseSpeed) => "implausible_base_speed",
                        Some(Implausible::BaseHeight) => "implausible_base_height",
                        None => "non_finite",
                    }
                }
                .into();
                continue;
            }
            if r.timed_out_at.is_some() {
                continue;
            }
            if trunc {
                r.timed_out_at = Some(step);
                continue;
            }
            let s = task.state(i);
            let p = s.base_pos;
            let yaw = {
                let f = s.base_rot * wary_sim::glam::Vec3::X;
                f.y.atan2(f.x)
            };
            let (c, sn) = (yaw.cos(), yaw.sin());
            let v = s.base_linvel;
            r.path.push([p.x, p.y, p.z]);
            r.velocity
                .push([c * v.x + sn * v.y, -sn * v.x + c * v.y, s.base_angvel.z]);
            r.contacts.push(task.contacts(i).foot);
        }
        // Keep the commands fixed across the adapter's resets of ended envs.
        for (i, r) in rec.iter().enumerate() {
            if r.ended_at.is_none() {
                continue;
            }
            env.task_mut().set_command(i, [0.0; 3]);
        }
        on_step(step, env, &*ctrl);
    }
    rec
}

/// A 95 % Wilson score interval for `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n, z) = (k as f64, n as f64, 1.959_964);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * ((p * (1.0 - p) + z * z / (4.0 * n)) / n).sqrt() / d;
    ((c - h).max(0.0), (c + h).min(1.0))
}
