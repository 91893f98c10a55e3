//! The on-policy runner: collect → GAE → update → log → checkpoint, with exact resume.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use wary_nn::{Checkpoint, Tape};

use crate::actor_critic::{Memory, Policy};
use crate::config::RunnerConfig;
use crate::env::{ACTOR, CRITIC, VecEnv};
use crate::log::{IterationLog, RunLog};
use crate::normalizer::Normalizer;
use crate::ppo::{Ppo, PpoConfig};
use crate::rng::{RngState, f64s_to_hex, hex_to_f64s, stream, streams};
use crate::storage::RolloutStorage;
use crate::{Error, Result};

/// The checkpoint format tag stored under `format`.
pub const CHECKPOINT_FORMAT: &str = "wary-rl-run/1";

/// What the per-iteration hook of [`Runner::learn`] sees.
pub struct IterationCtx<'a, P> {
    /// The iteration's metrics.
    pub log: &'a IterationLog,
    /// The algorithm: its learning rate may be changed here (it is checkpointed with the optimizer).
    pub ppo: &'a mut Ppo,
    /// The policy being trained.
    pub policy: &'a P,
    /// The actor observation normaliser.
    pub actor_norm: &'a Normalizer,
}

/// What [`Runner::resume`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Resumed {
    /// The checkpoint the run continues from.
    pub path: PathBuf,
    /// Its iteration.
    pub iteration: usize,
    /// Newer checkpoints that could not be loaded, with the reason (e.g. truncated files).
    pub skipped: Vec<(PathBuf, String)>,
}

/// Trains a [`Policy`] on a [`VecEnv`] with PPO.
///
/// Every random stream is derived from `RunnerConfig::seed`; everything that influences the future of
/// the run (weights, Adam moments and step, learning rate, iteration, global step, normaliser
/// statistics, the action and shuffle streams, the env's state through [`VecEnv::save_state`],
/// recurrent hidden states and episode bookkeeping) is in its checkpoints, so a resumed run continues
/// bit-for-bit as if it had never stopped.
pub struct Runner<E, P> {
    /// The environments.
    pub env: E,
    /// The policy being trained.
    pub policy: P,
    /// The PPO algorithm (optimizer state included).
    pub ppo: Ppo,
    /// Runner settings.
    pub cfg: RunnerConfig,
    /// Running normalisation of the actor observations.
    pub actor_norm: Normalizer,
    /// Running normalisation of the critic observations.
    pub critic_norm: Normalizer,
    storage: RolloutStorage,
    action_rng: ChaCha8Rng,
    shuffle_rng: ChaCha8Rng,
    iteration: usize,
    global_step: u64,
    ep_return: Vec<f64>,
    ep_len: Vec<f64>,
    recent: VecDeque<(f64, f64)>,
    episodes: u64,
    nonfinite_envs: u64,
    skipped_updates: u64,
    actor_h: Vec<f32>,
    critic_h: Vec<f32>,
    episode_start: Vec<f32>,
    /// The exploration noise `z` of each env's last step (`num_envs × num_actions`), carried into
    /// the next one when [`RunnerConfig::action_noise_correlation`] is above 0.
    action_noise: Vec<f32>,
    history: Vec<IterationLog>,
    log: Option<RunLog>,
    config_dump: String,
    tape: Tape,
    buf: Scratch,
    /// Seconds of the last collection spent in `env.step` and in policy inference.
    times: (f64, f64),
    /// Episodes that ended in the last rollout, and of them those that ended in a termination.
    rollout_ends: (usize, usize),
}

#[derive(Default)]
struct Scratch {
    actor: Vec<f32>,
    critic: Vec<f32>,
    actions: Vec<f32>,
    final_rows: Vec<usize>,
    final_obs: Vec<f32>,
    final_h: Vec<f32>,
    final_resets: Vec<f32>,
}

/// The learnt part of a run checkpoint ([`Runner::warm_start`] takes only this).
struct Learnt {
    params: wary_nn::ParamStore,
    optimizer: wary_nn::Adam,
    actor_norm: Normalizer,
    critic_norm: Normalizer,
}

fn bad_ckpt(ckpt: &Checkpoint, reason: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: ckpt.path().into(),
        reason: reason.into(),
    }
}

impl<E: VecEnv, P: Policy> Runner<E, P> {
    /// A runner over `env` (re-seeded with `cfg.seed` and reset) training `policy`.
    ///
    /// # Errors
    /// If a config is invalid, or the env lacks the `actor`/`critic` groups or disagrees with the
    /// policy's sizes.
    pub fn new(mut env: E, policy: P, cfg: RunnerConfig, ppo: PpoConfig) -> Result<Self> {
        cfg.validate()?;
        let ppo = Ppo::new(ppo, &policy)?;
        env.seed(cfg.seed);
        let n = env.num_envs();
        let obs = env.reset();
        let mismatch = |what: &str, env_dim: Option<usize>, pol: usize| Error::Config {
            field: format!("env.{what}"),
            reason: format!("env has {env_dim:?} features, the policy expects {pol}"),
        };
        let (da, dc) = (obs.dim(ACTOR), obs.dim(CRITIC));
        let _ = obs;
        if da != Some(policy.actor_dim()) {
            return Err(mismatch(ACTOR, da, policy.actor_dim()));
        }
        if dc != Some(policy.critic_dim()) {
            return Err(mismatch(CRITIC, dc, policy.critic_dim()));
        }
        if env.action_dim() != policy.action_dim() {
            return Err(mismatch(
                "action",
                Some(env.action_dim()),
                policy.action_dim(),
            ));
        }
        let h = policy.hidden_dim();
        let storage = RolloutStorage::new(
            n,
            cfg.num_steps_per_env,
            policy.actor_dim(),
            policy.critic_dim(),
            policy.action_dim(),
            h,
        );
        let config_dump = format!(
            "[runner]\n{}\n[ppo]\n{}",
            toml::to_string(&cfg).unwrap_or_default(),
            toml::to_string(&ppo.cfg).unwrap_or_default()
        );
        let norm = |dim: usize| {
            let mut n = Normalizer::new(dim, cfg.empirical_normalization);
            n.clip = cfg.obs_clip.unwrap_or(f32::INFINITY);
            n
        };
        Ok(Self {
            actor_norm: norm(policy.actor_dim()),
            critic_norm: norm(policy.critic_dim()),
            storage,
            action_rng: stream(cfg.seed, streams::ACTION),
            shuffle_rng: stream(cfg.seed, streams::SHUFFLE),
            iteration: 0,
            global_step: 0,
            ep_return: vec![0.0; n],
            ep_len: vec![0.0; n],
            recent: VecDeque::new(),
            episodes: 0,
            nonfinite_envs: 0,
            skipped_updates: 0,
            actor_h: vec![0.0; n * h],
            critic_h: vec![0.0; n * h],
            episode_start: vec![1.0; n],
            action_noise: vec![0.0; n * policy.action_dim()],
            history: Vec::new(),
            log: None,
            config_dump,
            tape: Tape::new(),
            buf: Scratch::default(),
            times: (0.0, 0.0),
            rollout_ends: (0, 0),
            env,
            policy,
            ppo,
            cfg,
        })
    }

    /// Replace the config text written to `config.toml` and stored in checkpoints (e.g. the full
    /// [`crate::config::TrainConfig`] including the policy section).
    pub fn set_config_dump(&mut self, toml: String) {
        self.config_dump = toml;
    }

    /// Log to `dir`: `config.toml`, `metrics.csv`, TensorBoard event files, checkpoints
    /// `model_{iteration:06}.safetensors`, and (with the `plot` feature) `learning_curve.png`. An
    /// existing `metrics.csv` is cut to the rows up to the current iteration (after a resume).
    pub fn log_to(&mut self, dir: impl AsRef<Path>) -> Result<()> {
        let log = RunLog::open(dir.as_ref(), &self.config_dump, self.iteration)?;
        self.history = log.history().to_vec();
        self.log = Some(log);
        Ok(())
    }

    /// Completed iterations.
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// Env steps taken (all envs).
    pub fn global_step(&self) -> u64 {
        self.global_step
    }

    /// The metrics of every iteration so far (including those read back from `metrics.csv`).
    pub fn history(&self) -> &[IterationLog] {
        &self.history
    }

    /// Envs quarantined (terminated without bootstrap and reset) after a non-finite observation or
    /// reward, over the whole run.
    pub fn nonfinite_envs(&self) -> u64 {
        self.nonfinite_envs
    }

    /// Minibatch updates skipped for non-finite losses or gradients, over the whole run.
    pub fn skipped_updates(&self) -> u64 {
        self.skipped_updates
    }

    /// The rollout of the last iteration.
    pub fn storage(&self) -> &RolloutStorage {
        &self.storage
    }

    fn mem<'a>(
        g: &mut wary_nn::Graph,
        h: &[f32],
        resets: &'a [f32],
        hd: usize,
    ) -> Option<Memory<'a>> {
        (hd > 0).then(|| {
            let b = resets.len();
            let h0 = g.input_slice(h, [b, hd]);
            Memory {
                h0,
                resets: Some(resets),
                steps: 1,
            }
        })
    }

    /// Collect one rollout of `num_steps_per_env` steps and compute GAE.
    ///
    /// # Errors
    /// [`Error::NonFinite`] if the policy itself produces non-finite outputs, or an env still yields
    /// non-finite observations right after its quarantine reset.
    pub fn collect(&mut self) -> Result<()> {
        let n = self.env.num_envs();
        let (da, dc, na) = (
            self.policy.actor_dim(),
            self.policy.critic_dim(),
            self.policy.action_dim(),
        );
        let hd = self.policy.hidden_dim();
        self.storage.clear();
        self.storage.actor_h0.copy_from_slice(&self.actor_h);
        self.storage.critic_h0.copy_from_slice(&self.critic_h);
        let gamma = self.ppo.cfg.gamma;
        let par = self.ppo.cfg.par();
        let (mut env_s, mut inference_s) = (0.0f64, 0.0f64);
        let (mut ended, mut fell) = (0usize, 0usize);
        for _ in 0..self.cfg.num_steps_per_env {
            let ti = Instant::now();
            let rows = self.storage.current_rows();
            let obs = self.env.observations();
            self.buf.actor.clear();
            self.buf.actor.extend_from_slice(obs.get(ACTOR));
            self.buf.critic.clear();
            self.buf.critic.extend_from_slice(obs.get(CRITIC));
            self.actor_norm.update(&self.buf.actor);
            self.actor_norm.normalize(&mut self.buf.actor);
            self.critic_norm.update(&self.buf.critic);
            self.critic_norm.normalize(&mut self.buf.critic);
            {
                let mut g = self.tape.no_grad(self.policy.params());
                g.set_par(par);
                let ao = g.input_slice(&self.buf.actor, [n, da]);
                let co = g.input_slice(&self.buf.critic, [n, dc]);
                let am = Self::mem(&mut g, &self.actor_h, &self.episode_start, hd);
                let cm = Self::mem(&mut g, &self.critic_h, &self.episode_start, hd);
                let (a, c) = self.policy.evaluate(&mut g, ao, co, am, cm);
                let mean = g.value(a.mean);
                let ls = g.value(a.log_std);
                let value = g.value(c.value);
                if !mean.iter().chain(ls).chain(value).all(|x| x.is_finite()) {
                    return Err(Error::NonFinite {
                        what: format!(
                            "policy output (action mean, log-std or value) at iteration {}, global step {}",
                            self.iteration, self.global_step
                        ),
                    });
                }
                let per_row = ls.len() != na;
                self.buf.actions.resize(n * na, 0.0);
                let s = &mut self.storage;
                let rho = self.cfg.action_noise_correlation;
                let fresh = (1.0 - rho * rho).sqrt();
                for i in 0..n {
                    let mut lp = 0.0f32;
                    let carry = rho > 0.0 && self.episode_start[i] < 0.5;
                    for j in 0..na {
                        let l = if per_row { ls[i * na + j] } else { ls[j] };
                        let sigma = l.exp();
                        let xi: f32 = self.action_rng.sample(StandardNormal);
                        let z = if carry {
                            rho * self.action_noise[i * na + j] + fresh * xi
                        } else {
                            xi
                        };
                        self.action_noise[i * na + j] = z;
                        let mu = mean[i * na + j];
                        let x = mu + sigma * z;
                        // log N(x; μ, σ) with (x − μ)/σ recomputed as the graph does.
                        let zz = (x - mu) * (-l).exp();
                        lp += -0.5 * zz * zz - l;
                        self.buf.actions[i * na + j] = x;
                        s.mu[(rows.start + i) * na + j] = mu;
                        s.sigma[(rows.start + i) * na + j] = sigma;
                    }
                    s.log_probs[rows.start + i] = lp - wary_nn::dist::HALF_LN_2PI * na as f32;
                    s.values[rows.start + i] = value[i];
                }
                if hd > 0 {
                    let (ha, hc) = (a.hidden, c.hidden);
                    if let (Some(ha), Some(hc)) = (ha, hc) {
                        self.actor_h.copy_from_slice(g.value(ha));
                        self.critic_h.copy_from_slice(g.value(hc));
                    }
                }
            }
            let s = &mut self.storage;
            s.actor_obs[rows.start * da..rows.end * da].copy_from_slice(&self.buf.actor);
            s.critic_obs[rows.start * dc..rows.end * dc].copy_from_slice(&self.buf.critic);
            s.actions[rows.start * na..rows.end * na].copy_from_slice(&self.buf.actions);
            s.episode_starts[rows.clone()].copy_from_slice(&self.episode_start);

            let te = Instant::now();
            inference_s += (te - ti).as_secs_f64();
            let res = self.env.step(&self.buf.actions);
            env_s += te.elapsed().as_secs_f64();
            let mut quarantine = Vec::new();
            self.buf.final_rows.clear();
            self.buf.final_obs.clear();
            for i in 0..n {
                let k = rows.start + i;
                let (mut r, mut term, mut trunc) =
                    (res.rewards[i], res.terminated[i], res.truncated[i]);
                let finite = r.is_finite()
                    && res.obs.row_is_finite(i)
                    && (!(term || trunc) || res.final_obs.row_is_finite(i));
                if !finite {
                    // Quarantine: terminate without bootstrap, zero reward, reset the env.
                    quarantine.push(i);
                    r = 0.0;
                    term = true;
                    trunc = false;
                }
                s.rewards[k] = r;
                s.terminated[k] = term;
                s.truncated[k] = trunc;
                s.bootstrap[k] = 0.0;
                if trunc {
                    self.buf.final_rows.push(i);
                    self.buf
                        .final_obs
                        .extend_from_slice(res.final_obs.row(CRITIC, i));
                }
                self.ep_return[i] += r as f64;
                self.ep_len[i] += 1.0;
                if term || trunc {
                    ended += 1;
                    fell += usize::from(term);
                    if self.recent.len() == self.cfg.episode_window {
                        self.recent.pop_front();
                    }
                    self.recent.push_back((self.ep_return[i], self.ep_len[i]));
                    self.episodes += 1;
                    self.ep_return[i] = 0.0;
                    self.ep_len[i] = 0.0;
                }
                self.episode_start[i] = if term || trunc { 1.0 } else { 0.0 };
            }
            for &i in &quarantine {
                self.nonfinite_envs += 1;
                eprintln!(
                    "wary-rl: env {i} produced a non-finite observation or reward at global step {}; \
                     terminated without bootstrap and reset ({} so far)",
                    self.global_step, self.nonfinite_envs
                );
                self.env.reset_env(i);
                if !self.env.observations().row_is_finite(i) {
                    return Err(Error::NonFinite {
                        what: format!("env {i} is still non-finite right after its reset"),
                    });
                }
            }
            if !self.buf.final_rows.is_empty() {
                self.bootstrap_truncated(rows.start, gamma)?;
            }
            self.storage.advance();
            self.global_step += n as u64;
        }
        // V(s_T) of the observation after the last step.
        self.buf.critic.clear();
        self.buf
            .critic
            .extend_from_slice(self.env.observations().get(CRITIC));
        self.critic_norm.normalize(&mut self.buf.critic);
        let last = {
            let mut g = self.tape.no_grad(self.policy.params());
            let co = g.input_slice(&self.buf.critic, [n, dc]);
            let cm = Self::mem(&mut g, &self.critic_h, &self.episode_start, hd);
            let c = self.policy.critic(&mut g, co, cm);
            g.value(c.value).to_vec()
        };
        if !last.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFinite {
                what: format!(
                    "value of the last observation at iteration {}",
                    self.iteration
                ),
            });
        }
        let cfg = &self.ppo.cfg;
        self.storage
            .compute_returns(&last, cfg.gamma, cfg.lam, cfg.normalize_advantage);
        self.times = (env_s, inference_s);
        self.rollout_ends = (ended, fell);
        Ok(())
    }

    /// V(final observation) for the truncated envs of the step at `row0`.
    fn bootstrap_truncated(&mut self, row0: usize, _gamma: f32) -> Result<()> {
        let (dc, hd) = (self.policy.critic_dim(), self.policy.hidden_dim());
        let b = self.buf.final_rows.len();
        self.critic_norm.normalize(&mut self.buf.final_obs);
        self.buf.final_h.clear();
        for &i in &self.buf.final_rows {
            self.buf
                .final_h
                .extend_from_slice(&self.critic_h[i * hd..(i + 1) * hd]);
        }
        // The final observation continues the episode: no reset before it.
        self.buf.final_resets.clear();
        self.buf.final_resets.resize(b, 0.0);
        let mut g = self.tape.no_grad(self.policy.params());
        let co = g.input_slice(&self.buf.final_obs, [b, dc]);
        let cm = Self::mem(&mut g, &self.buf.final_h, &self.buf.final_resets, hd);
        let v = self.policy.critic(&mut g, co, cm).value;
        for (j, &i) in self.buf.final_rows.iter().enumerate() {
            let x = g.value(v)[j];
            if !x.is_finite() {
                return Err(Error::NonFinite {
                    what: format!("value of env {i}'s final observation"),
                });
            }
            self.storage.bootstrap[row0 + i] = x;
        }
        Ok(())
    }

    /// One iteration: collect, GAE, PPO update, log, and a checkpoint every `save_interval`.
    ///
    /// # Errors
    /// Non-finite state the guards cannot skip (see [`Runner::collect`]), an update where every
    /// minibatch step was skipped, non-finite parameters, or logging/checkpoint I/O.
    pub fn step_iteration(&mut self) -> Result<&IterationLog> {
        let t0 = Instant::now();
        let quarantined_before = self.nonfinite_envs;
        self.collect()?;
        let t1 = Instant::now();
        let stats = self
            .ppo
            .update(&mut self.policy, &self.storage, &mut self.shuffle_rng);
        let t2 = Instant::now();
        self.skipped_updates += stats.skipped as u64;
        if let Some(reason) = &stats.skip_reason {
            eprintln!(
                "wary-rl: iteration {}: {} of {} minibatch updates skipped: {reason}",
                self.iteration + 1,
                stats.skipped,
                stats.skipped + stats.applied
            );
        }
        if stats.applied == 0 {
            return Err(Error::NonFinite {
                what: format!(
                    "every minibatch update of iteration {} was skipped: {}",
                    self.iteration + 1,
                    stats.skip_reason.unwrap_or_default()
                ),
            });
        }
        for (_, name, t) in self.policy.params().iter() {
            if !t.is_finite() {
                return Err(Error::NonFinite {
                    what: format!("parameter `{name}` after iteration {}", self.iteration + 1),
                });
            }
        }
        self.iteration += 1;
        let (ret, len) = if self.recent.is_empty() {
            (f64::NAN, f64::NAN)
        } else {
            let k = self.recent.len() as f64;
            (
                self.recent.iter().map(|r| r.0).sum::<f64>() / k,
                self.recent.iter().map(|r| r.1).sum::<f64>() / k,
            )
        };
        let s = &self.storage;
        let steps = s.len() as f64;
        let mean_std = s.sigma.iter().map(|&x| x as f64).sum::<f64>() / s.sigma.len().max(1) as f64;
        let log = IterationLog {
            iteration: self.iteration as f64,
            global_step: self.global_step as f64,
            mean_return: ret,
            mean_episode_length: len,
            episodes: self.episodes as f64,
            termination_share: match self.rollout_ends {
                (0, _) => f64::NAN,
                (ended, fell) => fell as f64 / ended as f64,
            },
            mean_step_reward: s.rewards.iter().map(|&x| x as f64).sum::<f64>() / steps,
            value_loss: stats.value_loss as f64,
            surrogate_loss: stats.surrogate_loss as f64,
            entropy: stats.entropy as f64,
            kl: stats.kl as f64,
            kl_first: stats.kl_first as f64,
            learning_rate: stats.learning_rate as f64,
            grad_norm: stats.grad_norm as f64,
            action_std: mean_std,
            skipped_updates: stats.skipped as f64,
            nonfinite_envs: (self.nonfinite_envs - quarantined_before) as f64,
            collect_s: (t1 - t0).as_secs_f64(),
            env_s: self.times.0,
            inference_s: self.times.1,
            update_s: (t2 - t1).as_secs_f64(),
            steps_per_s: steps / (t2 - t0).as_secs_f64().max(1e-9),
        };
        if let Some(l) = &mut self.log {
            l.write(&log)?;
        }
        self.history.push(log);
        if self.log.is_some() && self.iteration.is_multiple_of(self.cfg.save_interval) {
            self.save_to_run_dir()?;
        }
        Ok(self.history.last().expect("just pushed"))
    }

    /// Run iterations until [`Runner::iteration`] reaches `until` (a resumed run continues from where
    /// it stopped), checkpointing at the end. After every iteration `on_iteration` gets an
    /// [`IterationCtx`]: the metrics, the PPO algorithm (e.g. to schedule its learning rate) and the
    /// policy with its normaliser (e.g. to evaluate). The progress bar of the `progress` feature is
    /// driven from here; the `plot` feature draws `learning_curve.png` at the end.
    ///
    /// # Errors
    /// As [`Runner::step_iteration`].
    pub fn learn(
        &mut self,
        until: usize,
        mut on_iteration: impl FnMut(IterationCtx<'_, P>),
    ) -> Result<()> {
        #[cfg(feature = "progress")]
        let bar = crate::log::progress_bar(self.iteration, until);
        while self.iteration < until {
            let log = self.step_iteration()?.clone();
            #[cfg(feature = "progress")]
            crate::log::progress_update(&bar, &log);
            on_iteration(IterationCtx {
                log: &log,
                ppo: &mut self.ppo,
                policy: &self.policy,
                actor_norm: &self.actor_norm,
            });
        }
        #[cfg(feature = "progress")]
        bar.finish();
        // save_to_run_dir is a no-op without a run directory.
        if !self.iteration.is_multiple_of(self.cfg.save_interval) {
            self.save_to_run_dir()?;
        }
        #[cfg(feature = "plot")]
        if let Some(l) = &self.log
            && let Err(e) =
                crate::plot::learning_curve(&l.dir().join("learning_curve.png"), &self.history)
        {
            eprintln!("wary-rl: learning curve not drawn: {e}");
        }
        Ok(())
    }

    fn save_to_run_dir(&mut self) -> Result<()> {
        let Some(l) = &self.log else { return Ok(()) };
        let dir = l.dir().to_path_buf();
        let path = dir.join(checkpoint_name(self.iteration));
        self.save_checkpoint(&path)?;
        if self.cfg.keep_checkpoints > 0 {
            let all = list_checkpoints(&dir)?;
            for (_, p) in all.iter().skip(self.cfg.keep_checkpoints) {
                std::fs::remove_file(p).map_err(crate::error::io(p))?;
            }
        }
        Ok(())
    }

    /// The complete run state as a [`Checkpoint`].
    pub fn checkpoint(&self) -> Checkpoint {
        let mut c = Checkpoint::new();
        c.set_meta("format", CHECKPOINT_FORMAT);
        c.set_meta("config", self.config_dump.clone());
        c.insert_params("policy", self.policy.params());
        self.ppo
            .optimizer
            .save_into(&mut c, "optim", self.policy.params());
        self.actor_norm.save_into(&mut c, "norm.actor");
        self.critic_norm.save_into(&mut c, "norm.critic");
        let rng = |r: &ChaCha8Rng| serde_json::to_string(&RngState::of(r)).unwrap_or_default();
        c.set_meta("rng.action", rng(&self.action_rng));
        c.set_meta("rng.shuffle", rng(&self.shuffle_rng));
        c.set_meta("runner.iteration", self.iteration.to_string());
        c.set_meta("runner.global_step", self.global_step.to_string());
        c.set_meta("runner.episodes", self.episodes.to_string());
        c.set_meta("runner.nonfinite_envs", self.nonfinite_envs.to_string());
        c.set_meta("runner.skipped_updates", self.skipped_updates.to_string());
        c.set_meta("runner.ep_return", f64s_to_hex(&self.ep_return));
        c.set_meta("runner.ep_len", f64s_to_hex(&self.ep_len));
        let (rr, rl): (Vec<f64>, Vec<f64>) = self.recent.iter().copied().unzip();
        c.set_meta("runner.recent_return", f64s_to_hex(&rr));
        c.set_meta("runner.recent_len", f64s_to_hex(&rl));
        let f32hex = |v: &[f32]| f64s_to_hex(&v.iter().map(|&x| x as f64).collect::<Vec<_>>());
        c.set_meta("runner.episode_start", f32hex(&self.episode_start));
        c.set_meta("runner.actor_h", f32hex(&self.actor_h));
        c.set_meta("runner.critic_h", f32hex(&self.critic_h));
        if self.cfg.action_noise_correlation > 0.0 {
            c.set_meta("runner.action_noise", f32hex(&self.action_noise));
        }
        self.env.save_state(&mut c, "env");
        c
    }

    /// Write [`Runner::checkpoint`] to `path` atomically (temp file + rename).
    pub fn save_checkpoint(&self, path: impl AsRef<Path>) -> Result<()> {
        self.checkpoint().save(path)?;
        Ok(())
    }

    /// Restore the complete run state from `ckpt`. Everything is parsed and checked before anything
    /// changes, except the env, which is restored last through [`VecEnv::load_state`].
    pub fn restore(&mut self, ckpt: &Checkpoint) -> Result<()> {
        let learnt = self.read_learnt(ckpt, "")?;
        let rng = |key: &str| -> Result<ChaCha8Rng> {
            let raw = ckpt
                .meta(key)
                .ok_or_else(|| bad_ckpt(ckpt, format!("metadata `{key}` is missing")))?;
            serde_json::from_str::<RngState>(raw)
                .ok()
                .and_then(|s| s.restore())
                .ok_or_else(|| bad_ckpt(ckpt, format!("metadata `{key}` is malformed")))
        };
        let (action_rng, shuffle_rng) = (rng("rng.action")?, rng("rng.shuffle")?);
        let n = self.env.num_envs();
        let hd = self.policy.hidden_dim();
        let f64s = |key: &str, len: Option<usize>| -> Result<Vec<f64>> {
            let raw = ckpt
                .meta(key)
                .ok_or_else(|| bad_ckpt(ckpt, format!("metadata `{key}` is missing")))?;
            let v = hex_to_f64s(raw)
                .ok_or_else(|| bad_ckpt(ckpt, format!("metadata `{key}` is malformed")))?;
            if let Some(l) = len
                && v.len() != l
            {
                return Err(bad_ckpt(
                    ckpt,
                    format!("`{key}` has {} entries, expected {l}", v.len()),
                ));
            }
            Ok(v)
        };
        let f32s = |key: &str, len: usize| -> Result<Vec<f32>> {
            Ok(f64s(key, Some(len))?
                .into_iter()
                .map(|x| x as f32)
                .collect())
        };
        let ep_return = f64s("runner.ep_return", Some(n))?;
        let ep_len = f64s("runner.ep_len", Some(n))?;
        let rr = f64s("runner.recent_return", None)?;
        let rl = f64s("runner.recent_len", Some(rr.len()))?;
        let episode_start = f32s("runner.episode_start", n)?;
        let actor_h = f32s("runner.actor_h", n * hd)?;
        let critic_h = f32s("runner.critic_h", n * hd)?;
        // Written only by runs with correlated exploration noise; a run without it draws afresh.
        let na = self.policy.action_dim();
        let action_noise = if self.cfg.action_noise_correlation > 0.0 {
            f32s("runner.action_noise", n * na)?
        } else {
            vec![0.0; n * na]
        };
        let iteration: usize = ckpt.meta_parse("runner.iteration")?;
        let global_step: u64 = ckpt.meta_parse("runner.global_step")?;
        let episodes: u64 = ckpt.meta_parse("runner.episodes")?;
        let nonfinite_envs: u64 = ckpt.meta_parse("runner.nonfinite_envs")?;
        let skipped_updates: u64 = ckpt.meta_parse("runner.skipped_updates")?;
        self.env.load_state(ckpt, "env")?;
        self.set_learnt(learnt);
        self.action_rng = action_rng;
        self.shuffle_rng = shuffle_rng;
        self.ep_return = ep_return;
        self.ep_len = ep_len;
        self.recent = rr.into_iter().zip(rl).collect();
        self.episode_start = episode_start;
        self.actor_h = actor_h;
        self.critic_h = critic_h;
        self.action_noise = action_noise;
        self.iteration = iteration;
        self.global_step = global_step;
        self.episodes = episodes;
        self.nonfinite_envs = nonfinite_envs;
        self.skipped_updates = skipped_updates;
        self.history.retain(|l| l.iteration as usize <= iteration);
        Ok(())
    }

    /// Start this run from another run's learnt state (a warm start): the policy weights, the
    /// optimiser state (Adam moments and the learning rate the schedule had reached) and both
    /// observation normalisers of `ckpt`. The other run may have had another config (rewards,
    /// curriculum, commands): only the policy's and the observations' shapes must agree. The
    /// iteration and sample counters, the RNG streams, the episode statistics and the env stay
    /// this run's own, so the warm-started run logs from iteration 0. Returns `ckpt`'s iteration.
    ///
    /// # Errors
    /// If `ckpt` is not a run checkpoint or does not fit this run's policy or observations; nothing
    /// changes then.
    pub fn warm_start(&mut self, ckpt: &Checkpoint) -> Result<usize> {
        let learnt = self.read_learnt(
            ckpt,
            ": a warm start needs a run checkpoint `model_*.safetensors` (weights, optimiser and \
             normalisers)",
        )?;
        let iteration: usize = ckpt.meta_parse("runner.iteration")?;
        self.set_learnt(learnt);
        Ok(iteration)
    }

    /// What a run has learnt, read from `ckpt` and checked against this run's shapes: the weights,
    /// the optimiser and the two normalisers. `hint` follows the error of a wrong format.
    fn read_learnt(&self, ckpt: &Checkpoint, hint: &str) -> Result<Learnt> {
        if ckpt.meta("format") != Some(CHECKPOINT_FORMAT) {
            return Err(bad_ckpt(
                ckpt,
                format!(
                    "not a {CHECKPOINT_FORMAT} checkpoint (format {:?}){hint}",
                    ckpt.meta("format")
                ),
            ));
        }
        let mut params = self.policy.params().clone();
        ckpt.load_params("policy", &mut params)?;
        let mut optimizer = self.ppo.optimizer.clone();
        optimizer.load_from(ckpt, "optim", &params)?;
        Ok(Learnt {
            actor_norm: self.actor_norm.read_from(ckpt, "norm.actor")?,
            critic_norm: self.critic_norm.read_from(ckpt, "norm.critic")?,
            params,
            optimizer,
        })
    }

    fn set_learnt(&mut self, l: Learnt) {
        self.policy.params_mut().copy_from(&l.params);
        self.ppo.optimizer = l.optimizer;
        self.actor_norm = l.actor_norm;
        self.critic_norm = l.critic_norm;
    }

    /// Continue from the newest loadable checkpoint in `dir`; newer files that fail to load (e.g.
    /// truncated by a crash of the file system) are skipped and reported, and the previous good one is
    /// used. Call [`Runner::log_to`] afterwards to keep logging into `dir`.
    ///
    /// # Errors
    /// [`Error::NoCheckpoint`] if none loads.
    pub fn resume(&mut self, dir: impl AsRef<Path>) -> Result<Resumed> {
        let dir = dir.as_ref();
        let all = list_checkpoints(dir)?;
        let mut skipped: Vec<(PathBuf, String)> = Vec::new();
        for (_, path) in &all {
            match Checkpoint::load(path)
                .map_err(Error::from)
                .and_then(|c| self.restore(&c))
            {
                Ok(()) => {
                    for (p, why) in &skipped {
                        eprintln!("wary-rl: skipped checkpoint {}: {why}", p.display());
                    }
                    return Ok(Resumed {
                        path: path.clone(),
                        iteration: self.iteration,
                        skipped,
                    });
                }
                Err(e) => skipped.push((path.clone(), e.to_string())),
            }
        }
        Err(Error::NoCheckpoint {
            dir: dir.into(),
            tried: all.len(),
            last: skipped
                .last()
                .map(|s| s.1.clone())
                .unwrap_or_else(|| "none found".into()),
        })
    }
}

/// `model_{iteration:06}.safetensors`.
pub fn checkpoint_name(iteration: usize) -> String {
    format!("model_{iteration:06}.safetensors")
}

/// The checkpoints `model_*.safetensors` in `dir` as `(iteration, path)`, newest first.
pub fn list_checkpoints(dir: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let mut out = Vec::new();
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(out),
        Err(e) => {
            return Err(Error::Io {
                path: dir.into(),
                source: e,
            });
        }
    };
    for entry in rd {
        let entry = entry.map_err(crate::error::io(dir))?;
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if let Some(it) = name
            .strip_prefix("model_")
            .and_then(|s| s.strip_suffix(".safetensors"))
            .and_then(|s| s.parse::<usize>().ok())
        {
            out.push((it, entry.path()));
        }
    }
    out.sort_by_key(|c| std::cmp::Reverse(c.0));
    Ok(out)
}

/// Load a run checkpoint's policy weights and observation normaliser for evaluation. Reads the file
/// only (it is never modified); returns the checkpoint's iteration.
///
/// # Errors
/// If the file is unreadable, truncated, or does not fit `policy` / `actor_norm`.
pub fn load_for_eval<P: Policy + ?Sized>(
    path: impl AsRef<Path>,
    policy: &mut P,
    actor_norm: &mut Normalizer,
) -> Result<usize> {
    let ckpt = Checkpoint::load(path)?;
    let mut store = policy.params().clone();
    ckpt.load_params("policy", &mut store)?;
    let norm = actor_norm.read_from(&ckpt, "norm.actor")?;
    let it = ckpt.meta_parse("runner.iteration")?;
    policy.params_mut().copy_from(&store);
    *actor_norm = norm;
    Ok(it)
}

/// Returns of `episodes` evaluation episodes: every env runs until it has completed
/// `⌈episodes / N⌉` episodes, and the first ones (env-major) are returned. `deterministic` uses the
/// mean action; otherwise actions are sampled from `rng`. The env is used as given (seed it first).
pub fn evaluate<E: VecEnv + ?Sized, P: Policy + ?Sized>(
    env: &mut E,
    policy: &P,
    actor_norm: &Normalizer,
    episodes: usize,
    deterministic: bool,
    rng: &mut (impl Rng + ?Sized),
) -> Vec<f64> {
    let n = env.num_envs();
    let (da, na, hd) = (policy.actor_dim(), policy.action_dim(), policy.hidden_dim());
    let quota = episodes.div_ceil(n);
    let mut done: Vec<Vec<f64>> = vec![Vec::new(); n];
    let mut ret = vec![0.0f64; n];
    let mut h = vec![0.0f32; n * hd];
    let mut starts = vec![1.0f32; n];
    let mut tape = Tape::new();
    let mut obs = Vec::new();
    let mut actions = vec![0.0f32; n * na];
    while done.iter().any(|d| d.len() < quota) {
        obs.clear();
        obs.extend_from_slice(env.observations().get(ACTOR));
        actor_norm.normalize(&mut obs);
        {
            let mut g = tape.no_grad(policy.params());
            let x = g.input_slice(&obs, [n, da]);
            let mem = (hd > 0).then(|| Memory {
                h0: g.input_slice(&h, [n, hd]),
                resets: Some(&starts),
                steps: 1,
            });
            let out = policy.actor(&mut g, x, mem);
            let mean = g.value(out.mean);
            let ls = g.value(out.log_std);
            for i in 0..n * na {
                actions[i] = if deterministic {
                    mean[i]
                } else {
                    let l = if ls.len() == na { ls[i % na] } else { ls[i] };
                    let z: f32 = rng.sample(StandardNormal);
                    mean[i] + l.exp() * z
                };
            }
            if let Some(hv) = out.hidden {
                h.copy_from_slice(g.value(hv));
            }
        }
        let res = env.step(&actions);
        for i in 0..n {
            ret[i] += res.rewards[i] as f64;
            let end = res.terminated[i] || res.truncated[i];
            starts[i] = if end { 1.0 } else { 0.0 };
            if end {
                if done[i].len() < quota {
                    done[i].push(ret[i]);
                }
                ret[i] = 0.0;
            }
        }
    }
    done.into_iter().flatten().take(episodes).collect()
}
