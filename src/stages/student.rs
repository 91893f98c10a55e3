//! Stage 2: distil the teacher into a student by DAgger (paper §2.3, Fig. 7).
//!
//! Every iteration the student drives `steps_per_iteration` policy steps of all envs (with
//! probability β the teacher's action is executed instead: β falls linearly from `beta_start` to 0
//! over `beta_iterations`, DAgger's mixture, so that early rollouts stay on the teacher's state
//! distribution), the teacher labels every step with its mean action, and the [`Distiller`] takes one
//! truncated-BPTT step on the chunk (GRU states carried between chunks, reset at episode starts).
//!
//! Inputs: the student reads the proprioception normalised with the teacher's statistics and the raw
//! noisy heights (m); the privileged target is normalised the same way, the height target is the raw
//! true heights (so σ is in metres). The statistics are the teacher's observation normaliser, fixed,
//! applied by the env adapter ([`TaskEnv::set_group_norm`]) and stored beside the student as
//! `student_norm.json`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::RngExt;
use serde::{Deserialize, Serialize};
use wary_nn::{Checkpoint, Tape};
use wary_policy::distill::{DistillBatch, DistillConfig, DistillLosses, Distiller};
use wary_policy::inference::{InferenceMode, StudentInference, StudentState};
use wary_policy::obs::{ACTION_DIM, HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM, teacher as toff};
use wary_policy::{Student, StudentConfig};
use wary_rl::actor_critic::Policy;
use wary_rl::env::{ACTOR, CRITIC, VecEnv};
use wary_rl::rng::{RngState, stream};
use wary_sim::config::Validate;
use wary_sim::task::TaskConfig;

use crate::env::{GroupNorm, HEIGHTS_TRUE, ObsSpec, Part, TaskEnv};
use crate::eval::TeacherController;
use crate::plot::{PALETTE, Panel, Series, panel_chart};
use crate::stages::teacher::TeacherStage;

/// Which student.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// The action net reads the mean belief and the per-point total variance (eq. 4).
    Uncertainty,
    /// The same without the variance input.
    Baseline,
}

impl Variant {
    /// `uncertainty` / `baseline`.
    pub fn name(self) -> &'static str {
        match self {
            Variant::Uncertainty => "uncertainty",
            Variant::Baseline => "baseline",
        }
    }
}

/// Everything stage 2 is configured by (one TOML document; unknown fields are errors).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistillStage {
    /// DAgger iterations (one BPTT chunk each).
    pub iterations: usize,
    /// Policy steps per iteration per env: the BPTT chunk length T.
    pub steps_per_iteration: usize,
    /// Directory of the teacher: `teacher.safetensors` and the `teacher.toml` it was trained with.
    pub teacher: PathBuf,
    /// β at the first iteration: the probability that the teacher's action is executed.
    pub beta_start: f32,
    /// Iterations over which β falls linearly to 0.
    pub beta_iterations: usize,
    /// Save a checkpoint every this many iterations.
    pub save_interval: usize,
    /// Seed of the env, the initialisation, the masks and the mixture.
    pub seed: u64,
    /// The students' environment (terrain curriculum, region noise, commands).
    pub task: TaskConfig,
    /// The student network (its `variance_input` is set by the variant).
    pub student: StudentConfig,
    /// The distillation loss and optimizer.
    pub distill: DistillConfig,
}

impl Default for DistillStage {
    fn default() -> Self {
        Self {
            iterations: 1000,
            steps_per_iteration: 24,
            teacher: PathBuf::from("checkpoints/teacher"),
            beta_start: 1.0,
            beta_iterations: 100,
            save_interval: 50,
            seed: 0,
            task: TaskConfig::default(),
            student: StudentConfig::default(),
            distill: DistillConfig::default(),
        }
    }
}

impl DistillStage {
    /// Check every section; errors name the field.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.iterations > 0,
            "invalid config `iterations`: must be ≥ 1"
        );
        anyhow::ensure!(
            self.steps_per_iteration > 0,
            "invalid config `steps_per_iteration`: must be ≥ 1"
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.beta_start),
            "invalid config `beta_start`: {} must be in [0, 1]",
            self.beta_start
        );
        anyhow::ensure!(
            self.save_interval > 0,
            "invalid config `save_interval`: must be ≥ 1"
        );
        self.task
            .validate()
            .map_err(|e| anyhow::anyhow!("task: {e}"))?;
        self.student.validate()?;
        self.distill.validate()?;
        Ok(())
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let cfg: Self = super::load_toml(path)?;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("config {}: {e}", path.display()))?;
        Ok(cfg)
    }

    /// β at iteration `it` (0-based).
    pub fn beta(&self, it: usize) -> f32 {
        if self.beta_iterations == 0 {
            return 0.0;
        }
        self.beta_start * (1.0 - it as f32 / self.beta_iterations as f32).max(0.0)
    }
}

/// The teacher a stage reads: its controller (acting on the critic group, which the adapter already
/// normalises with the teacher's statistics) and the normalisations of the students' groups.
pub struct TeacherLabels {
    /// The teacher.
    pub ctrl: TeacherController,
    /// Its stage config.
    pub stage: TeacherStage,
}

impl TeacherLabels {
    /// Load `dir/teacher.safetensors` with `dir/teacher.toml`.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let stage = TeacherStage::load(&dir.join("teacher.toml"))?;
        let ctrl = TeacherController::load(&dir.join("teacher.safetensors"), &stage.teacher)?;
        Ok(Self { ctrl, stage })
    }

    /// Actor normalisation of the students `[proprio | noisy heights]`: the teacher's statistics of
    /// its proprio columns, and of its **true**-height columns for the noisy heights (so a clean
    /// scan reaches the student on the scale the teacher learned perception on; a missing point,
    /// filled with 0 m, becomes `(0 − mean) / std`).
    ///
    /// Until 2026-12-18 the noisy heights went in raw (metres); a student distilled that way
    /// reconstructed the heights equally well with 90 % of the points missing as with a clean scan
    /// (it had learned to ignore them), and such students do not act correctly with this
    /// normalisation.
    pub fn actor_norm(&self) -> GroupNorm {
        self.actor_norm_reading_mask(false)
    }

    /// [`TeacherLabels::actor_norm`] for a student that also reads the missing mask
    /// ([`ObsSpec::student_reading_mask`]): the 208 mask columns pass through (0 or 1).
    pub fn actor_norm_reading_mask(&self, missing: bool) -> GroupNorm {
        let dim = PROPRIO_DIM + HEIGHTS_DIM * if missing { 2 } else { 1 };
        let mut g = GroupNorm::from_normalizer(
            &self.ctrl.norm,
            toff::PROPRIO[0]..toff::PROPRIO[0] + PROPRIO_DIM,
            dim,
            0,
        );
        let h = GroupNorm::from_normalizer(
            &self.ctrl.norm,
            toff::HEIGHTS[0]..toff::HEIGHTS[0] + HEIGHTS_DIM,
            dim,
            PROPRIO_DIM,
        );
        g.mean[PROPRIO_DIM..].copy_from_slice(&h.mean[PROPRIO_DIM..]);
        g.scale[PROPRIO_DIM..].copy_from_slice(&h.scale[PROPRIO_DIM..]);
        g
    }

    /// Normalise a students' env ([`ObsSpec::student_reading_mask`]) with the teacher's statistics:
    /// the actor group as [`TeacherLabels::actor_norm_reading_mask`] of what the group holds, the
    /// critic group as [`TeacherLabels::critic_norm`].
    pub fn normalize_student_env(&self, env: &mut TaskEnv) {
        let missing = env.spec().actor.contains(&Part::HeightsMissing);
        env.set_group_norm(false, self.actor_norm_reading_mask(missing));
        env.set_group_norm(true, self.critic_norm());
    }

    /// Critic normalisation: the teacher's whole normaliser (its observation layout).
    pub fn critic_norm(&self) -> GroupNorm {
        let d = self.ctrl.norm.dim();
        GroupNorm::from_normalizer(&self.ctrl.norm, 0..d, d, 0)
    }

    /// Mean actions `[N, 16]` of the teacher on an already normalised teacher observation.
    pub fn act(&self, tape: &mut Tape, obs: &[f32], out: &mut [f32]) {
        let n = obs.len() / self.ctrl.policy.actor_dim();
        let mut g = tape.no_grad(self.ctrl.policy.params());
        let x = g.input_slice(obs, [n, self.ctrl.policy.actor_dim()]);
        let a = self.ctrl.policy.actor(&mut g, x, None);
        out.copy_from_slice(g.value(a.mean));
    }
}

/// The students' env: the stage's task with the students' observation groups (with the missing mask
/// if `missing`, [`ObsSpec::student_reading_mask`]), normalised with the teacher's statistics.
pub fn student_env(
    task: &TaskConfig,
    labels: &TeacherLabels,
    missing: bool,
    seed: u64,
) -> anyhow::Result<TaskEnv> {
    let spec = ObsSpec::student_reading_mask(missing);
    let mut env = TaskEnv::new(task.clone(), spec, seed)?;
    labels.normalize_student_env(&mut env);
    Ok(env)
}

/// One row of `distill_metrics.csv`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct DistillRow {
    /// Iteration (1-based).
    pub iteration: usize,
    /// Env steps so far.
    pub samples: u64,
    /// β of the iteration.
    pub beta: f32,
    /// The losses (before the update).
    pub action_mse: f32,
    /// Height NLL (eq. 1).
    pub heights_nll: f32,
    /// Privileged NLL.
    pub privileged_nll: f32,
    /// RMSE of the mean height reconstruction against the true heights in the rollout (m).
    pub heights_rmse: f32,
    /// Mean per-point total variance of the reconstruction in the rollout (m²).
    pub mean_total_variance: f32,
    /// Seconds of the iteration: env steps, teacher + student inference, the distillation step.
    pub env_s: f64,
    /// See `env_s`.
    pub inference_s: f64,
    /// See `env_s`.
    pub update_s: f64,
}

impl DistillRow {
    const HEADER: &'static str = "iteration,samples,beta,action_mse,heights_nll,privileged_nll,heights_rmse,mean_total_variance,env_s,inference_s,update_s";

    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            self.iteration,
            self.samples,
            self.beta,
            self.action_mse,
            self.heights_nll,
            self.privileged_nll,
            self.heights_rmse,
            self.mean_total_variance,
            self.env_s,
            self.inference_s,
            self.update_s
        )
    }

    fn parse(line: &str) -> Option<Self> {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 11 {
            return None;
        }
        Some(Self {
            iteration: f[0].parse().ok()?,
            samples: f[1].parse().ok()?,
            beta: f[2].parse().ok()?,
            action_mse: f[3].parse().ok()?,
            heights_nll: f[4].parse().ok()?,
            privileged_nll: f[5].parse().ok()?,
            heights_rmse: f[6].parse().ok()?,
            mean_total_variance: f[7].parse().ok()?,
            env_s: f[8].parse().ok()?,
            inference_s: f[9].parse().ok()?,
            update_s: f[10].parse().ok()?,
        })
    }
}

/// The student file name in a run directory (weights + config, `Student::save`).
pub const STUDENT_FILE: &str = "student.safetensors";
/// The normalisation of the student's inputs beside it.
pub const NORM_FILE: &str = "student_norm.json";

/// What [`distill`] reports.
#[derive(Clone, Debug, Serialize)]
pub struct DistillSummary {
    /// The variant.
    pub variant: Variant,
    /// Iterations completed.
    pub iterations: usize,
    /// Env steps in all.
    pub samples: u64,
    /// Wall time of this invocation (s).
    pub wall_s: f64,
    /// Mean of the last 10 iterations' action MSE.
    pub action_mse: f32,
    /// Mean of the last 10 iterations' height RMSE (m).
    pub heights_rmse: f32,
    /// Mean of the last 10 iterations' height NLL.
    pub heights_nll: f32,
    /// Seconds in env steps, inference (teacher + student) and the distillation update, summed over
    /// every iteration of the run (all sittings: the logged rows).
    pub time_split_s: [f64; 3],
    /// Where the student is.
    pub student: PathBuf,
}

struct State {
    student: Student,
    distiller: Distiller,
    state: StudentState,
    rng: rand_chacha::ChaCha8Rng,
    iteration: usize,
    samples: u64,
}

fn ckpt_name(it: usize) -> String {
    format!("distill_{it:06}.safetensors")
}

fn save(dir: &Path, st: &State, env: &TaskEnv) -> anyhow::Result<()> {
    let mut c = Checkpoint::new();
    c.set_meta("format", "wary-distill-run/1");
    c.insert_params("student", st.student.params());
    st.distiller
        .optimizer
        .save_into(&mut c, "optim", st.student.params());
    c.insert("distiller.hidden", st.distiller.hidden().clone());
    c.insert("rollout.hidden", st.state.hidden().clone());
    let rng =
        |r: &rand_chacha::ChaCha8Rng| serde_json::to_string(&RngState::of(r)).unwrap_or_default();
    c.set_meta("rng.mixture", rng(&st.rng));
    c.set_meta("rng.distiller", rng(st.distiller.rng()));
    c.set_meta("iteration", st.iteration.to_string());
    c.set_meta("samples", st.samples.to_string());
    env.save_state(&mut c, "env");
    c.save(dir.join(ckpt_name(st.iteration)))?;
    // Keep the three newest.
    let mut all: Vec<(usize, PathBuf)> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let n = e.file_name().to_string_lossy().to_string();
            let it = n
                .strip_prefix("distill_")?
                .strip_suffix(".safetensors")?
                .parse()
                .ok()?;
            Some((it, e.path()))
        })
        .collect();
    all.sort_by_key(|x| std::cmp::Reverse(x.0));
    for (_, p) in all.iter().skip(3) {
        std::fs::remove_file(p).ok();
    }
    Ok(())
}

fn restore(dir: &Path, st: &mut State, env: &mut TaskEnv) -> anyhow::Result<Option<PathBuf>> {
    let mut all: Vec<(usize, PathBuf)> = match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().to_string();
                let it = n
                    .strip_prefix("distill_")?
                    .strip_suffix(".safetensors")?
                    .parse()
                    .ok()?;
                Some((it, e.path()))
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    all.sort_by_key(|x| std::cmp::Reverse(x.0));
    let mut failed = Vec::new();
    for (_, path) in all {
        let attempt = (|| -> anyhow::Result<()> {
            let c = Checkpoint::load(&path)?;
            anyhow::ensure!(
                c.meta("format") == Some("wary-distill-run/1"),
                "not a distillation checkpoint"
            );
            let mut store = st.student.params().clone();
            c.load_params("student", &mut store)?;
            let mut optim = st.distiller.optimizer.clone();
            optim.load_from(&c, "optim", &store)?;
            let rng = |k: &str| -> anyhow::Result<rand_chacha::ChaCha8Rng> {
                let raw = c
                    .meta(k)
                    .ok_or_else(|| anyhow::anyhow!("metadata `{k}` is missing"))?;
                serde_json::from_str::<RngState>(raw)
                    .ok()
                    .and_then(|s| s.restore())
                    .ok_or_else(|| anyhow::anyhow!("metadata `{k}` is malformed"))
            };
            let (mix, dis) = (rng("rng.mixture")?, rng("rng.distiller")?);
            let dh = c
                .tensor_shaped("distiller.hidden", st.distiller.hidden().dims())?
                .clone();
            let rh = c
                .tensor_shaped("rollout.hidden", st.state.hidden().dims())?
                .clone();
            let iteration: usize = c.meta_parse("iteration")?;
            let samples: u64 = c.meta_parse("samples")?;
            env.load_state(&c, "env")?;
            st.student.params_mut().copy_from(&store);
            st.distiller.optimizer = optim;
            st.distiller.set_rng(dis);
            st.distiller.set_hidden(dh)?;
            *st.state.hidden_mut() = rh;
            st.rng = mix;
            st.iteration = iteration;
            st.samples = samples;
            Ok(())
        })();
        match attempt {
            Ok(()) => {
                for f in &failed {
                    eprintln!("skipped {f}");
                }
                return Ok(Some(path));
            }
            Err(e) => failed.push(format!("{}: {e}", path.display())),
        }
    }
    // Checkpoints that exist but none of which loads: refuse rather than start afresh over them.
    anyhow::ensure!(
        failed.is_empty(),
        "--resume: none of the {} checkpoints in {} loads (nothing was changed):\n  {}",
        failed.len(),
        dir.display(),
        failed.join("\n  ")
    );
    Ok(None)
}

/// Train (or, with `resume`, continue) the `variant` student in `dir` until `cfg.iterations`.
pub fn distill(
    cfg: &DistillStage,
    variant: Variant,
    dir: &Path,
    resume: bool,
) -> anyhow::Result<DistillSummary> {
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", dir.display()))?;
    let labels = TeacherLabels::load(&cfg.teacher)?;
    let mut scfg = cfg.student.clone();
    scfg.variance_input = variant == Variant::Uncertainty;
    let seed = cfg.seed;
    let mut env = student_env(&cfg.task, &labels, scfg.missing_input, seed)?;
    let n = env.num_envs();
    let student = Student::new(&scfg, &mut stream(seed, 0x57d))?;
    let distiller = Distiller::new(cfg.distill.clone(), &student, n)?;
    let mut st = State {
        state: StudentState::new(&student, n),
        student,
        distiller,
        rng: stream(seed, 0xb37a),
        iteration: 0,
        samples: 0,
    };
    if resume {
        match restore(dir, &mut st, &mut env)? {
            Some(p) => eprintln!("resumed from {} (iteration {})", p.display(), st.iteration),
            None => eprintln!(
                "--resume: no checkpoint in {} yet, starting fresh",
                dir.display()
            ),
        }
    } else {
        anyhow::ensure!(
            !dir.join(ckpt_name(cfg.save_interval)).exists() && !dir.join(STUDENT_FILE).exists(),
            "{} already holds a distillation run: pass --resume to continue it, or choose another --out",
            dir.display()
        );
    }
    std::fs::write(dir.join("distill.toml"), toml::to_string(cfg)?)?;
    crate::cli::write_json(
        &dir.join(NORM_FILE),
        &labels.actor_norm_reading_mask(scfg.missing_input),
    )?;
    let csv_path = dir.join("distill_metrics.csv");
    let mut rows: Vec<DistillRow> = std::fs::read_to_string(&csv_path)
        .map(|t| {
            t.lines()
                .skip(1)
                .filter_map(DistillRow::parse)
                .filter(|r| r.iteration <= st.iteration)
                .collect()
        })
        .unwrap_or_default();
    {
        let mut text = format!("{}\n", DistillRow::HEADER);
        for r in &rows {
            text.push_str(&r.csv());
            text.push('\n');
        }
        crate::cli::write_atomic(&csv_path, text.as_bytes())?;
    }
    let mut csv = std::fs::OpenOptions::new().append(true).open(&csv_path)?;

    let t_len = cfg.steps_per_iteration;
    let mode = InferenceMode::configured(&st.student);
    let mut inference = StudentInference::new();
    // The M = K·D passes of the rollout run between env steps: the update's threads.
    inference.set_threads(cfg.distill.num_threads);
    let mut tape = Tape::new();
    let (da, dc) = (env.spec().actor_dim(), env.spec().critic_dim());
    // [h~] or [h~ | mask]: what the student's encoder reads, the env's actor columns after o_p
    let hi = st.student.config().height_input();
    debug_assert_eq!(da, PROPRIO_DIM + hi);
    let mut buf = ChunkBuffers::new(t_len, n, hi);
    let mut teacher_a = vec![0.0f32; n * ACTION_DIM];
    let mut exec = vec![0.0f32; n * ACTION_DIM];
    let mut starts = vec![true; n];
    let bar = indicatif::ProgressBar::new(cfg.iterations as u64);
    bar.set_position(st.iteration as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] it {pos}/{len} (eta {eta}) | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let t0 = Instant::now();
    while st.iteration < cfg.iterations {
        let beta = cfg.beta(st.iteration);
        let (mut te, mut ti) = (0.0, 0.0);
        let (mut se, mut sv, mut cnt) = (0.0f64, 0.0f64, 0usize);
        for t in 0..t_len {
            let tic = Instant::now();
            let obs = env.observations();
            let actor = obs.get(ACTOR);
            let critic = obs.get(CRITIC);
            let truth = obs.get(HEIGHTS_TRUE);
            for i in 0..n {
                let a = &actor[i * da..(i + 1) * da];
                let c = &critic[i * dc..(i + 1) * dc];
                let r = t * n + i;
                buf.proprio[r * PROPRIO_DIM..(r + 1) * PROPRIO_DIM]
                    .copy_from_slice(&a[..PROPRIO_DIM]);
                buf.heights[r * hi..(r + 1) * hi].copy_from_slice(&a[PROPRIO_DIM..]);
                buf.privileged[r * PRIVILEGED_DIM..(r + 1) * PRIVILEGED_DIM]
                    .copy_from_slice(&c[toff::PRIVILEGED[0]..toff::PRIVILEGED[0] + PRIVILEGED_DIM]);
                buf.resets[r] = if starts[i] { 1.0 } else { 0.0 };
            }
            buf.true_heights[t * n * HEIGHTS_DIM..(t + 1) * n * HEIGHTS_DIM].copy_from_slice(truth);
            labels.act(&mut tape, critic, &mut teacher_a);
            buf.teacher[t * n * ACTION_DIM..(t + 1) * n * ACTION_DIM].copy_from_slice(&teacher_a);
            st.state.reset(&starts);
            let p = &buf.proprio[t * n * PROPRIO_DIM..(t + 1) * n * PROPRIO_DIM];
            let h = &buf.heights[t * n * hi..(t + 1) * n * hi];
            let out = inference.step(&st.student, &mut st.state, p, h, mode, &mut st.rng)?;
            for i in 0..n {
                let use_teacher = beta > 0.0 && st.rng.random::<f32>() < beta;
                let src = if use_teacher {
                    &teacher_a
                } else {
                    &out.actions
                };
                exec[i * ACTION_DIM..(i + 1) * ACTION_DIM]
                    .copy_from_slice(&src[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
            }
            buf.variance[t * n * HEIGHTS_DIM..(t + 1) * n * HEIGHTS_DIM]
                .copy_from_slice(&out.total_variance);
            for (k, (m, v)) in out.heights_mean.iter().zip(&out.total_variance).enumerate() {
                let y = truth[k];
                se += ((m - y) as f64).powi(2);
                sv += *v as f64;
                cnt += 1;
            }
            let toc = Instant::now();
            ti += (toc - tic).as_secs_f64();
            let res = env.step(&exec);
            for i in 0..n {
                starts[i] = res.terminated[i] || res.truncated[i];
            }
            te += toc.elapsed().as_secs_f64();
        }
        let tu0 = Instant::now();
        let batch = DistillBatch {
            steps: t_len,
            envs: n,
            proprio: &buf.proprio,
            heights: &buf.heights,
            true_heights: &buf.true_heights,
            privileged: &buf.privileged,
            teacher_actions: &buf.teacher,
            resets: &buf.resets,
            variance: Some(&buf.variance),
        };
        let l: DistillLosses = st.distiller.step(&mut st.student, &batch)?;
        let tu = tu0.elapsed().as_secs_f64();
        st.iteration += 1;
        st.samples += (t_len * n) as u64;
        let row = DistillRow {
            iteration: st.iteration,
            samples: st.samples,
            beta,
            action_mse: l.action,
            heights_nll: l.heights_nll,
            privileged_nll: l.privileged_nll,
            heights_rmse: (se / cnt.max(1) as f64).sqrt() as f32,
            mean_total_variance: (sv / cnt.max(1) as f64) as f32,
            env_s: te,
            inference_s: ti,
            update_s: tu,
        };
        writeln!(csv, "{}", row.csv())?;
        bar.set_position(st.iteration as u64);
        bar.set_message(format!(
            "action mse {:.4} | height rmse {:.3} m | beta {:.2} | {:.0} samples/s",
            row.action_mse,
            row.heights_rmse,
            beta,
            (t_len * n) as f64 / (te + ti + tu).max(1e-9)
        ));
        rows.push(row);
        if st.iteration.is_multiple_of(cfg.save_interval) {
            save(dir, &st, &env)?;
            st.student.save(dir.join(STUDENT_FILE))?;
            plot_distill(&dir.join("distill_curves.png"), &rows).ok();
        }
    }
    bar.finish();
    save(dir, &st, &env)?;
    st.student.save(dir.join(STUDENT_FILE))?;
    if let Err(e) = plot_distill(&dir.join("distill_curves.png"), &rows) {
        eprintln!("distillation curves not drawn: {e}");
    }
    let split = rows.iter().fold([0.0f64; 3], |a, r| {
        [a[0] + r.env_s, a[1] + r.inference_s, a[2] + r.update_s]
    });
    let last: Vec<&DistillRow> = rows.iter().rev().take(10).collect();
    let k = last.len().max(1) as f32;
    Ok(DistillSummary {
        variant,
        iterations: st.iteration,
        samples: st.samples,
        wall_s: t0.elapsed().as_secs_f64(),
        action_mse: last.iter().map(|r| r.action_mse).sum::<f32>() / k,
        heights_rmse: last.iter().map(|r| r.heights_rmse).sum::<f32>() / k,
        heights_nll: last.iter().map(|r| r.heights_nll).sum::<f32>() / k,
        time_split_s: split,
        student: dir.join(STUDENT_FILE),
    })
}

/// The `[T·N, dim]` time-major buffers of one chunk.
struct ChunkBuffers {
    proprio: Vec<f32>,
    heights: Vec<f32>,
    true_heights: Vec<f32>,
    privileged: Vec<f32>,
    teacher: Vec<f32>,
    resets: Vec<f32>,
    /// The rollout's per-point total variance (the action net's input in the update).
    variance: Vec<f32>,
}

impl ChunkBuffers {
    /// Buffers of `t` steps × `n` envs for height inputs of `hi` values per env.
    fn new(t: usize, n: usize, hi: usize) -> Self {
        let r = t * n;
        Self {
            proprio: vec![0.0; r * PROPRIO_DIM],
            heights: vec![0.0; r * hi],
            true_heights: vec![0.0; r * HEIGHTS_DIM],
            privileged: vec![0.0; r * PRIVILEGED_DIM],
            teacher: vec![0.0; r * ACTION_DIM],
            resets: vec![0.0; r],
            variance: vec![0.0; r * HEIGHTS_DIM],
        }
    }
}

/// `distill_curves.png`: action MSE, height RMSE / NLL and mean total variance over samples.
pub fn plot_distill(path: &Path, rows: &[DistillRow]) -> anyhow::Result<()> {
    let pts = |f: &dyn Fn(&DistillRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter().map(|r| (r.samples as f64, f(r))).collect()
    };
    let (a, rm, nll, var) = (
        pts(&|r| r.action_mse as f64),
        pts(&|r| r.heights_rmse as f64),
        pts(&|r| r.heights_nll as f64),
        pts(&|r| (r.mean_total_variance as f64).sqrt()),
    );
    let x = "env steps (samples)";
    panel_chart(
        path,
        (1400, 900),
        2,
        &[
            Panel {
                title: "action MSE against the teacher",
                x_label: x,
                y_label: "MSE",
                series: vec![Series {
                    label: "action",
                    points: &a,
                    color: PALETTE[0],
                }],
                log_y: true,
            },
            Panel {
                title: "height reconstruction RMSE (rollout)",
                x_label: x,
                y_label: "RMSE (m)",
                series: vec![Series {
                    label: "RMSE",
                    points: &rm,
                    color: PALETTE[1],
                }],
                log_y: false,
            },
            Panel {
                title: "height NLL (eq. 1)",
                x_label: x,
                y_label: "NLL",
                series: vec![Series {
                    label: "NLL",
                    points: &nll,
                    color: PALETTE[2],
                }],
                log_y: false,
            },
            Panel {
                title: "mean predicted σ (sqrt of eq. 3 total variance)",
                x_label: x,
                y_label: "σ (m)",
                series: vec![Series {
                    label: "σ",
                    points: &var,
                    color: PALETTE[3],
                }],
                log_y: false,
            },
        ],
    )
}
