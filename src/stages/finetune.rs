//! Stage 3: fine-tune a distilled student with PPO (paper eq. 4, Fig. 7).
//!
//! The student's belief encoder and decoders are frozen inside a [`BeliefEnv`], which turns the
//! adapter's `[o_p | h~]` into `[o_p | b̄ | Var(ĥ)]` (the baseline: `[o_p | b̄]`) with the configured
//! M = K·D passes; PPO trains the action net (initialised from the distilled one) and a new critic
//! on the teacher-normalised privileged observation. The empirical normaliser of the runner is off:
//! the inputs are already what the action net was distilled on.
//!
//! A run directory holds the runner's `metrics.csv`, `config.toml`, TensorBoard events and
//! checkpoints, `task_metrics.csv` (as the teacher's: mean step reward, each reward term and how
//! the episodes ended, per iteration), `finetune.toml` and, at the end, the fine-tuned student.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wary_policy::Student;
use wary_policy::finetune::{BeliefEnv, BeliefObserver, FinetuneConfig, FinetunePolicy};
use wary_policy::inference::InferenceMode;
use wary_rl::config::RunnerConfig;
use wary_rl::ppo::PpoConfig;
use wary_rl::rng::{stream, streams};
use wary_rl::runner::{Runner, list_checkpoints};
use wary_sim::config::Validate;
use wary_sim::task::TaskConfig;

use crate::env::TaskEnv;
use crate::stages::student::{STUDENT_FILE, TeacherLabels, Variant, student_env};
use crate::stages::teacher::{TaskLog, TaskRow};

/// Everything stage 3 is configured by (one TOML document; unknown fields are errors).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FinetuneStage {
    /// PPO iterations.
    pub iterations: usize,
    /// The teacher directory (for the input statistics the student was distilled with).
    pub teacher: PathBuf,
    /// Directory holding the distilled students, `{students}/distill_{variant}/student.safetensors`.
    pub students: PathBuf,
    /// The students' environment (as in stage 2).
    pub task: TaskConfig,
    /// Runner settings (`empirical_normalization` must stay off).
    pub runner: RunnerConfig,
    /// PPO hyper-parameters.
    pub ppo: PpoConfig,
    /// The fine-tuned policy (critic, initial std).
    pub finetune: FinetuneConfig,
}

impl Default for FinetuneStage {
    fn default() -> Self {
        Self {
            iterations: 500,
            teacher: PathBuf::from("checkpoints/teacher"),
            students: PathBuf::from("runs"),
            task: TaskConfig::default(),
            runner: RunnerConfig::default(),
            ppo: PpoConfig::default(),
            finetune: FinetuneConfig::default(),
        }
    }
}

impl FinetuneStage {
    /// Check every section; errors name the field.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.iterations > 0,
            "invalid config `iterations`: must be ≥ 1"
        );
        anyhow::ensure!(
            !self.runner.empirical_normalization,
            "invalid config `runner.empirical_normalization`: must be false in stage 3 (the student's inputs are fixed by distillation)"
        );
        self.task
            .validate()
            .map_err(|e| anyhow::anyhow!("task: {e}"))?;
        self.runner.validate()?;
        self.ppo.validate()?;
        self.finetune.validate()?;
        Ok(())
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let cfg: Self = super::load_toml(path)?;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        Ok(cfg)
    }

    /// The distilled student of `variant`.
    pub fn student_path(&self, variant: Variant) -> PathBuf {
        self.students
            .join(format!("distill_{}", variant.name()))
            .join(STUDENT_FILE)
    }
}

/// The record in a stage-3 run directory of the frozen student it started from (path and FNV-1a
/// checksum): `--resume` refuses a changed file.
pub const PARENT_RECORD: &str = "parent_student.json";

/// The stage-3 runner.
pub type FinetuneRunner = Runner<BeliefEnv<TaskEnv>, FinetunePolicy>;

/// Build the env (with the frozen student), the policy and the runner.
pub fn build(cfg: &FinetuneStage, student: &Path) -> anyhow::Result<FinetuneRunner> {
    let labels = TeacherLabels::load(&cfg.teacher)?;
    let student = Student::load(student).map_err(|e| {
        anyhow::anyhow!("{e} (distil one with `cargo run --release --example distill_student`)")
    })?;
    let seed = cfg.runner.seed;
    let env = student_env(&cfg.task, &labels, student.config().missing_input, seed)?;
    let n = wary_rl::env::VecEnv::num_envs(&env);
    let mode = InferenceMode::configured(&student);
    let policy = FinetunePolicy::new(&student, &cfg.finetune, &mut stream(seed, streams::INIT))?;
    let mut observer = BeliefObserver::new(student, n, mode, stream(seed, 0xbe11));
    // The rollout's M = K·D passes run between env steps: the same threads as the update.
    observer.set_threads(cfg.ppo.num_threads);
    observer.set_variance_gain(
        cfg.finetune.variance_input_gain,
        cfg.finetune.variance_input_center,
    );
    let env = BeliefEnv::with_critic_heights(env, observer, cfg.finetune.critic_noisy_heights)?;
    let mut runner = Runner::new(env, policy, cfg.runner.clone(), cfg.ppo.clone())?;
    runner.set_config_dump(toml::to_string(cfg)?);
    Ok(runner)
}

/// Fine-tune the `variant` student in `dir` until `cfg.iterations` (resuming if asked); returns the
/// runner for the caller's summary.
pub fn finetune(
    cfg: &FinetuneStage,
    variant: Variant,
    dir: &Path,
    resume: bool,
) -> anyhow::Result<FinetuneRunner> {
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let parent = cfg.student_path(variant);
    let mut runner = build(cfg, &parent)?;
    let bytes = std::fs::read(&parent)
        .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", parent.display()))?;
    let checksum = format!("{:016x}", wary_policy::student::fnv64(&bytes));
    let record = dir.join(PARENT_RECORD);
    if resume && !list_checkpoints(dir)?.is_empty() {
        // The checkpoints hold the action net and critic only; the frozen student comes from the
        // file. Resuming on another file would feed the trained actor another belief or variance.
        match std::fs::read_to_string(&record) {
            Ok(text) => {
                let want: serde_json::Value = serde_json::from_str(&text)
                    .map_err(|e| anyhow::anyhow!("{}: {e}", record.display()))?;
                let want = want["fnv64"].as_str().unwrap_or_default().to_string();
                anyhow::ensure!(
                    want == checksum,
                    "{} started from a frozen student with FNV-1a {want}; {} now has {checksum}: \
                     resuming would feed the run's action net another belief encoder or variance \
                     (restore that file, or start a new run in another --out)",
                    dir.display(),
                    parent.display()
                );
            }
            Err(_) => eprintln!(
                "warning: {} has no {PARENT_RECORD} (a run from before it existed): cannot check \
                 that {} is the student it started from",
                dir.display(),
                parent.display()
            ),
        }
        let r = runner.resume(dir)?;
        eprintln!(
            "resumed from {} (iteration {})",
            r.path.display(),
            r.iteration
        );
    } else {
        anyhow::ensure!(
            list_checkpoints(dir)?.is_empty(),
            "{} already holds checkpoints: pass --resume to continue that run, or choose another --out",
            dir.display()
        );
        crate::cli::write_json(
            &record,
            &serde_json::json!({ "student": parent.display().to_string(), "fnv64": checksum }),
        )?;
    }
    runner.log_to(dir)?;
    std::fs::write(dir.join("finetune.toml"), toml::to_string(cfg)?)?;
    // `task_metrics.csv` as the teacher's: reward terms and how episodes ended, per iteration.
    let mut tlog = TaskLog::open(dir, runner.iteration())?;
    let bar = wary_rl::log::progress_bar(runner.iteration(), cfg.iterations);
    while runner.iteration() < cfg.iterations {
        let log = runner.step_iteration()?.clone();
        wary_rl::log::progress_update(&bar, &log);
        let task = runner.env.inner_mut();
        let stats = task.drain_stats();
        let level = task.task().mean_level() as f64;
        tlog.push(TaskRow::new(&log, &stats, level))?;
    }
    bar.finish();
    // No iterations left: the final checkpoint and `learning_curve.png`.
    runner.learn(cfg.iterations, |_| {})?;
    // The fine-tuned student: the distilled one with the PPO action net written back.
    let mut student = runner.env.observer().student().clone();
    runner.policy.write_action_net(&mut student)?;
    student.save(dir.join(STUDENT_FILE))?;
    Ok(runner)
}
