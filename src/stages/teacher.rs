//! Stage 1: the privileged teacher trained by PPO on the terrain curriculum.
//!
//! [`TeacherStage`] is the whole configuration (`configs/teacher.toml`): the task (terrain, commands,
//! rewards, randomisation), the runner, PPO and the network. [`train`] runs it in a run directory with
//! `metrics.csv` (the runner's scalars), `task_metrics.csv` (terrain level, reward terms, episode
//! ends), TensorBoard events, `learning_curve.png`, checkpoints every `runner.save_interval`
//! iterations, and resumes from the newest loadable checkpoint.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use wary_policy::{Teacher, TeacherConfig};
use wary_rl::config::RunnerConfig;
use wary_rl::log::IterationLog;
use wary_rl::ppo::PpoConfig;
use wary_rl::rng::{stream, streams};
use wary_rl::runner::{Runner, checkpoint_name, list_checkpoints};
use wary_sim::config::Validate;
use wary_sim::task::TaskConfig;
use wary_sim::task::reward::RewardTerms;

use crate::env::{EnvStats, ObsSpec, TaskEnv};
use crate::plot::{PALETTE, Panel, Series, panel_chart};

/// Everything stage 1 is configured by (one TOML document; unknown fields are errors).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeacherStage {
    /// PPO iterations to train for.
    pub iterations: usize,
    /// The locomotion task.
    pub task: TaskConfig,
    /// Runner settings (rollout length, checkpoints, seed, normalisation).
    pub runner: RunnerConfig,
    /// PPO hyper-parameters.
    pub ppo: PpoConfig,
    /// The network.
    pub teacher: TeacherConfig,
}

impl TeacherStage {
    /// Check every section; errors name the field.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.iterations > 0,
            "invalid config `iterations`: must be ≥ 1"
        );
        self.task
            .validate()
            .map_err(|e| anyhow::anyhow!("task: {e}"))?;
        self.runner.validate()?;
        self.ppo.validate()?;
        self.teacher.validate()?;
        Ok(())
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let cfg: Self = super::load_toml(path)?;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        Ok(cfg)
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> anyhow::Result<String> {
        Ok(toml::to_string(self)?)
    }
}

/// The teacher's runner.
pub type TeacherRunner = Runner<TaskEnv, Teacher>;

/// Build the env, the network and the runner for `cfg` (fresh, not resumed).
pub fn build(cfg: &TeacherStage) -> anyhow::Result<TeacherRunner> {
    let seed = cfg.runner.seed;
    let env = TaskEnv::new(cfg.task.clone(), ObsSpec::teacher(), seed)?;
    let policy = Teacher::new(&cfg.teacher, &mut stream(seed, streams::INIT))?;
    let mut runner = Runner::new(env, policy, cfg.runner.clone(), cfg.ppo.clone())?;
    runner.set_config_dump(cfg.to_toml()?);
    Ok(runner)
}

/// One row of `task_metrics.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TaskRow {
    /// Iteration.
    pub iteration: usize,
    /// Env steps so far.
    pub global_step: u64,
    /// Mean terrain level over envs after the iteration.
    pub mean_level: f64,
    /// Mean step reward (as the runner logs it, after the clip and the termination penalty).
    pub mean_step_reward: f64,
    /// Mean weighted contribution of each reward term per env step, [`RewardTerms::NAMES`] order.
    pub terms: Vec<f64>,
    /// Episodes ended by base contact, tilt, falling into a pit or gap, time-out; envs quarantined for
    /// a non-finite state, a joint error, a penetration, a base speed, a base height
    /// ([`TaskRow::ENDS`] names the columns).
    pub ends: [u64; 9],
}

impl TaskRow {
    /// The column names of [`TaskRow::ends`].
    pub const ENDS: [&'static str; 9] = [
        "ends_base_contact",
        "ends_tilt",
        "ends_fall",
        "ends_timeout",
        "ends_non_finite",
        "ends_implausible_joint_error",
        "ends_implausible_penetration",
        "ends_implausible_base_speed",
        "ends_implausible_base_height",
    ];

    /// Columns of [`TaskRow::ends`] in files written before the health check (the first five); such
    /// rows read back with zeros in the others.
    const OLD_ENDS: usize = 5;

    fn header() -> String {
        let mut h = vec!["iteration", "global_step", "mean_level", "mean_step_reward"];
        h.extend(RewardTerms::NAMES);
        h.extend(Self::ENDS);
        h.join(",")
    }

    fn csv(&self) -> String {
        let mut v = vec![
            self.iteration.to_string(),
            self.global_step.to_string(),
            format!("{:?}", self.mean_level),
            format!("{:?}", self.mean_step_reward),
        ];
        v.extend(self.terms.iter().map(|x| format!("{x:?}")));
        v.extend(self.ends.iter().map(|x| x.to_string()));
        v.join(",")
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        let n = RewardTerms::NAMES.len();
        if f.len() != 4 + n + Self::ENDS.len() && f.len() != 4 + n + Self::OLD_ENDS {
            return None;
        }
        let mut ends = [0u64; 9];
        for (e, s) in ends.iter_mut().zip(&f[4 + n..]) {
            *e = s.parse().ok()?;
        }
        Some(Self {
            iteration: f[0].parse().ok()?,
            global_step: f[1].parse().ok()?,
            mean_level: f[2].parse().ok()?,
            mean_step_reward: f[3].parse().ok()?,
            terms: f[4..4 + n]
                .iter()
                .map(|s| s.parse().ok())
                .collect::<Option<_>>()?,
            ends,
        })
    }

    pub(crate) fn new(log: &IterationLog, stats: &EnvStats, mean_level: f64) -> Self {
        Self {
            iteration: log.iteration as usize,
            global_step: log.global_step as u64,
            mean_level,
            mean_step_reward: log.mean_step_reward,
            terms: stats.mean_terms().into_iter().map(|(_, v)| v).collect(),
            ends: [
                stats.base_contact,
                stats.tilt,
                stats.fall,
                stats.timeout,
                stats.non_finite,
                stats.implausible_joint_error,
                stats.implausible_penetration,
                stats.implausible_base_speed,
                stats.implausible_base_height,
            ],
        }
    }
}

/// `task_metrics.csv`: read back the rows up to `iteration` (after a resume) and keep appending.
pub(crate) struct TaskLog {
    path: PathBuf,
    rows: Vec<TaskRow>,
    file: std::fs::File,
}

impl TaskLog {
    pub(crate) fn open(dir: &Path, iteration: usize) -> anyhow::Result<Self> {
        let path = dir.join("task_metrics.csv");
        let mut rows = Vec::new();
        if let Ok(text) = std::fs::read_to_string(&path) {
            for (k, line) in text.lines().enumerate().skip(1) {
                let row = TaskRow::parse(line).ok_or_else(|| {
                    anyhow::anyhow!("{}: line {} is not a metrics row", path.display(), k + 1)
                })?;
                if row.iteration <= iteration {
                    rows.push(row);
                }
            }
        }
        let mut text = TaskRow::header();
        text.push('\n');
        for r in &rows {
            text.push_str(&r.csv());
            text.push('\n');
        }
        crate::cli::write_atomic(&path, text.as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(Self { path, rows, file })
    }

    pub(crate) fn push(&mut self, row: TaskRow) -> anyhow::Result<()> {
        writeln!(self.file, "{}", row.csv())
            .and_then(|_| self.file.flush())
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.path.display()))?;
        self.rows.push(row);
        Ok(())
    }
}

/// `learning_curve.png`: return, episode length, terrain level and the reward terms over env steps.
/// `dt` is the policy step (s), to show episode lengths in seconds.
pub fn plot_curves(
    path: &Path,
    history: &[IterationLog],
    rows: &[TaskRow],
    dt: f64,
) -> anyhow::Result<()> {
    let pts = |f: &dyn Fn(&IterationLog) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|h| (h.global_step, f(h))).collect()
    };
    let ret = pts(&|h| h.mean_return);
    let len = pts(&|h| h.mean_episode_length * dt);
    let level: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.global_step as f64, r.mean_level))
        .collect();
    let terms: Vec<Vec<(f64, f64)>> = (0..RewardTerms::NAMES.len())
        .map(|k| {
            rows.iter()
                .map(|r| (r.global_step as f64, r.terms[k] / dt))
                .collect()
        })
        .collect();
    let term_series: Vec<Series<'_>> = RewardTerms::NAMES
        .iter()
        .zip(&terms)
        .enumerate()
        .map(|(k, (name, p))| Series {
            label: name,
            points: p,
            color: PALETTE[k % PALETTE.len()],
        })
        .collect();
    let x = "env steps (samples)";
    panel_chart(
        path,
        (1400, 1000),
        2,
        &[
            Panel {
                title: "mean episode return (last 100 episodes)",
                x_label: x,
                y_label: "return",
                series: vec![Series {
                    label: "return",
                    points: &ret,
                    color: PALETTE[0],
                }],
                log_y: false,
            },
            Panel {
                title: "mean episode length (last 100 episodes)",
                x_label: x,
                y_label: "length (s)",
                series: vec![Series {
                    label: "episode length",
                    points: &len,
                    color: PALETTE[1],
                }],
                log_y: false,
            },
            Panel {
                title: "mean terrain level",
                x_label: x,
                y_label: "level (0 = easiest)",
                series: vec![Series {
                    label: "level",
                    points: &level,
                    color: PALETTE[2],
                }],
                log_y: false,
            },
            Panel {
                title: "reward terms (weighted, per second of episode)",
                x_label: x,
                y_label: "reward / s",
                series: term_series,
                log_y: false,
            },
        ],
    )
}

/// The file name of the slim teacher (weights and observation normaliser only) in a run directory.
pub const TEACHER_FILE: &str = "teacher.safetensors";

/// Write the trained network and its actor-observation normaliser, without optimizer or env state,
/// to `path` (atomically). It loads with [`wary_rl::runner::load_for_eval`] like a run checkpoint;
/// tensor names are PyTorch `state_dict` style under `policy.` (`policy.actor.0.weight`, ...), the
/// normaliser statistics are f64 hex metadata `norm.actor.mean` / `.var` / `.count`, and the stage
/// config is stored as metadata `config`.
pub fn export(runner: &TeacherRunner, cfg: &TeacherStage, path: &Path) -> anyhow::Result<()> {
    use wary_rl::actor_critic::Policy;
    let mut c = wary_nn::Checkpoint::new();
    c.set_meta("format", "wary-teacher/1");
    c.set_meta("config", cfg.to_toml()?);
    c.set_meta("runner.iteration", runner.iteration().to_string());
    c.set_meta("runner.global_step", runner.global_step().to_string());
    c.insert_params("policy", runner.policy.params());
    runner.actor_norm.save_into(&mut c, "norm.actor");
    c.save(path)?;
    Ok(())
}

/// Load the newest loadable checkpoint of the run in `dir` and [`export`] it as
/// `dir/teacher.safetensors`; returns the iteration.
pub fn export_run(cfg: &TeacherStage, dir: &Path) -> anyhow::Result<usize> {
    let mut runner = build(cfg)?;
    let r = runner.resume(dir)?;
    export(&runner, cfg, &dir.join(TEACHER_FILE))?;
    Ok(r.iteration)
}

/// What [`train`] reports at the end.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Iterations completed.
    pub iterations: usize,
    /// Env steps (samples) in all.
    pub samples: u64,
    /// Wall time of this invocation (s).
    pub wall_s: f64,
    /// Mean return of the last iteration's window.
    pub mean_return: f64,
    /// Mean episode length (s) of the last iteration's window.
    pub mean_episode_s: f64,
    /// Mean terrain level at the end.
    pub mean_level: f64,
    /// Samples per second of this invocation (whole loop).
    pub samples_per_s: f64,
    /// Seconds of this invocation in env steps, inference and the PPO update.
    pub time_split_s: [f64; 3],
    /// The last checkpoint written.
    pub checkpoint: PathBuf,
}

/// Train (or, with `resume`, continue) the teacher in `dir` until `cfg.iterations`.
pub fn train(cfg: &TeacherStage, dir: &Path, resume: bool) -> anyhow::Result<Summary> {
    train_from(cfg, dir, resume, None)
}

/// The name of the note a warm-started run keeps in its directory: the run checkpoint it started
/// from and that checkpoint's iteration.
pub const WARM_START_FILE: &str = "warm_start.txt";

/// [`train`], and when the run starts fresh and `init` names a run checkpoint (`model_*.safetensors`
/// of an earlier run, possibly with another config), start from its weights, optimiser state and
/// normalisers ([`wary_rl::runner::Runner::warm_start`]) instead of a new network. The run still counts
/// its own iterations from 0, with this config's curriculum and commands; [`WARM_START_FILE`] in
/// `dir` records where it started. A resumed run continues from its own checkpoints and ignores
/// `init`.
pub fn train_from(
    cfg: &TeacherStage,
    dir: &Path,
    resume: bool,
    init: Option<&Path>,
) -> anyhow::Result<Summary> {
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let mut runner = build(cfg)?;
    let fresh = list_checkpoints(dir)?.is_empty();
    if let (true, Some(path)) = (fresh, init) {
        let ckpt = wary_nn::Checkpoint::load(path)?;
        let it = runner
            .warm_start(&ckpt)
            .map_err(|e| anyhow::anyhow!("warm start from {}: {e}", path.display()))?;
        std::fs::write(
            dir.join(WARM_START_FILE),
            format!("{}\niteration {it}\n", path.display()),
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        eprintln!("warm start from {} (its iteration {it})", path.display());
    } else if let Some(path) = init {
        eprintln!(
            "--init-from {} ignored: {} holds this run's own checkpoints",
            path.display(),
            dir.display()
        );
    }
    if resume {
        if fresh {
            eprintln!(
                "--resume: no checkpoint in {} yet, starting fresh",
                dir.display()
            );
        } else {
            let r = runner.resume(dir)?;
            eprintln!(
                "resumed from {} (iteration {})",
                r.path.display(),
                r.iteration
            );
        }
    } else {
        anyhow::ensure!(
            list_checkpoints(dir)?.is_empty(),
            "{} already holds checkpoints: pass --resume to continue that run, or choose another --out",
            dir.display()
        );
    }
    runner.log_to(dir)?;
    std::fs::write(dir.join("teacher.toml"), cfg.to_toml()?)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let mut tlog = TaskLog::open(dir, runner.iteration())?;
    let start_it = runner.iteration();
    let bar = indicatif::ProgressBar::new(cfg.iterations as u64);
    bar.set_position(start_it as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] it {pos}/{len} (eta {eta}) | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let dt = (cfg.task.physics.dt * cfg.task.physics.decimation as f32) as f64;
    let t0 = Instant::now();
    let (mut te, mut ti, mut tu) = (0.0, 0.0, 0.0);
    let steps0 = runner.global_step();
    let save_every = cfg.runner.save_interval;
    while runner.iteration() < cfg.iterations {
        let log = runner.step_iteration()?.clone();
        te += log.env_s;
        ti += log.inference_s;
        tu += log.update_s;
        let stats = runner.env.drain_stats();
        let level = runner.env.task().mean_level() as f64;
        if stats.unhealthy() > 0 {
            bar.println(format!(
                "iteration {}: {} envs quarantined and reset (non-finite {}, joint error {}, \
                 penetration {}, base speed {}, base height {})",
                log.iteration,
                stats.unhealthy(),
                stats.non_finite,
                stats.implausible_joint_error,
                stats.implausible_penetration,
                stats.implausible_base_speed,
                stats.implausible_base_height
            ));
        }
        tlog.push(TaskRow::new(&log, &stats, level))?;
        bar.set_position(log.iteration as u64);
        bar.set_message(format!(
            "return {:.2} | len {:.1} s | level {:.2} | {:.0} samples/s | {:.2e} samples",
            log.mean_return,
            log.mean_episode_length * dt,
            level,
            log.steps_per_s,
            log.global_step
        ));
        if runner.iteration().is_multiple_of(save_every)
            && let Err(e) = plot_curves(
                &dir.join("learning_curve.png"),
                runner.history(),
                &tlog.rows,
                dt,
            )
        {
            bar.println(format!("learning curve not drawn: {e}"));
        }
    }
    bar.finish();
    let it = runner.iteration();
    let checkpoint = dir.join(checkpoint_name(it));
    if !checkpoint.exists() {
        runner.save_checkpoint(&checkpoint)?;
    }
    export(&runner, cfg, &dir.join(TEACHER_FILE))?;
    if let Err(e) = plot_curves(
        &dir.join("learning_curve.png"),
        runner.history(),
        &tlog.rows,
        dt,
    ) {
        eprintln!("learning curve not drawn: {e}");
    }
    let wall = t0.elapsed().as_secs_f64();
    let last = runner.history().last().cloned().unwrap_or_default();
    Ok(Summary {
        iterations: it,
        samples: runner.global_step(),
        wall_s: wall,
        mean_return: last.mean_return,
        mean_episode_s: last.mean_episode_length * dt,
        mean_level: runner.env.task().mean_level() as f64,
        samples_per_s: (runner.global_step() - steps0) as f64 / wall.max(1e-9),
        time_split_s: [te, ti, tu],
        checkpoint,
    })
}
