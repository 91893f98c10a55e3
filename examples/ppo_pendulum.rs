//! PPO on Gymnasium's `Pendulum-v1` (`wary_rl::envs::Pendulum`), with a Pendulum config of its own.
//!
//! The rsl_rl locomotion defaults do not solve Pendulum (γ 0.99 with 5 epochs stays near −900 after
//! 200k steps); this config is closer to the rl-zoo Pendulum settings (λ 0.95, 10 epochs, minibatches
//! of 64, lr 1e-3 decayed linearly to 0, clip 0.2, no entropy bonus, [64, 64] tanh nets with
//! orthogonal init) without gSDE, with γ 0.98 (γ 0.9 without gSDE was measured worse), no value-loss
//! clipping (rsl_rl's clipped value loss slowed the critic down enough to stall at ≈ −1200 for 40k
//! steps), a global gradient-norm clip of 1.0 (rsl_rl's value; SB3's 0.5 failed seeds 1, 8
//! and 9 of 0–9),
//! observation normalisation and a 0.1 reward scale for training (evaluation returns are the
//! unscaled Pendulum returns).
//!
//! Evaluation: 20 deterministic episodes (mean action) from 20 start states drawn from the stream
//! `seed ^ 0xE7A1`, the same 20 at every evaluation of a run; the last line reports **the final
//! policy** (after the last update). No checkpoint is chosen by its evaluation result.
//!
//! Measured with this config (`--seed 0..19`, 99,328 env steps each) on the current `main`: 17 of
//! 20 seeds reach ≥ −200; seeds 0–4 gave −175.3, −223.6, −156.8, −198.7, −145.2, and seeds 9 and 13
//! also miss (−296.6, −201.0). Before wary-nn's fused kernels changed the float rounding, the same
//! config passed all 20 (seed 1 at −196.9): training is chaotic in the last bits, and seed 1 has
//! little slack. Its 20 start states are a hard set (10 of them within 0.9 rad of hanging down);
//! final policies that score −130 to −185 on the other seeds' start states score −196 to −238 on
//! seed 1's, and a dynamic-programming controller reaches about −181 there. Variants tried on `main`
//! (γ 0.97, grad clip 0.5, 16 envs × 64 steps, λ 0.9) passed 16–19 of 20 and all missed seed 1.
//!
//! Trains for at most `--steps` env steps (default 100k), evaluating every `--eval-every`
//! iterations and after the last one, and writes `config.toml`, `metrics.csv`, `eval.csv`,
//! TensorBoard events, checkpoints and `learning_curve.png` (training episodes, unscaled return) /
//! `eval_curve.png` into `--out` (default
//! `runs/ppo_pendulum`). The last line prints the final mean return, the env steps and the wall time
//! (training and evaluation, in one thread).
//!
//! ```text
//! cargo run --release --example ppo_pendulum -- --seed 0
//! ```

use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use rand_chacha::ChaCha8Rng;
use wary::cli::RunArgs;
use wary_nn::Activation;
use wary_rl::actor_critic::{ActorCritic, ActorCriticConfig, InitScheme};
use wary_rl::config::{RunnerConfig, TrainConfig};
use wary_rl::env::VecEnv;
use wary_rl::envs::{Batched, Env, Pendulum};
use wary_rl::ppo::{PpoConfig, Schedule};
use wary_rl::rng::{stream, streams};
use wary_rl::runner::{Runner, evaluate};

#[derive(Parser, Debug)]
#[command(about = "PPO on Pendulum-v1")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Env-step budget.
    #[arg(long, default_value_t = 100_000)]
    steps: u64,
    /// Evaluate every this many iterations.
    #[arg(long, default_value_t = 8)]
    eval_every: usize,
    /// Parallel environments.
    #[arg(long, default_value_t = 8)]
    envs: usize,
    /// Steps per env per iteration.
    #[arg(long, default_value_t = 128)]
    horizon: usize,
    /// Discount γ.
    #[arg(long, default_value_t = 0.98)]
    gamma: f32,
    /// PPO epochs per iteration.
    #[arg(long, default_value_t = 10)]
    epochs: usize,
    /// Minibatches per epoch.
    #[arg(long, default_value_t = 16)]
    minibatches: usize,
    /// Adam learning rate.
    #[arg(long, default_value_t = 1e-3)]
    lr: f32,
    /// Initial policy standard deviation.
    #[arg(long, default_value_t = 1.0)]
    init_std: f32,
    /// Reward scale used for training.
    #[arg(long, default_value_t = 0.1)]
    reward_scale: f32,
    /// Adaptive-KL learning-rate schedule (rsl_rl) instead of a fixed one.
    #[arg(long)]
    adaptive: bool,
    /// Target KL of the adaptive schedule.
    #[arg(long, default_value_t = 0.01)]
    desired_kl: f32,
    /// Keep the learning rate fixed instead of decaying it linearly to 0 over the step budget.
    #[arg(long)]
    fixed_lr: bool,
    /// rsl_rl's clipped value loss (off for Pendulum: it slows the critic down).
    #[arg(long)]
    value_clip: bool,
    /// GAE λ.
    #[arg(long, default_value_t = 0.95)]
    lam: f32,
    /// Value-loss coefficient.
    #[arg(long, default_value_t = 1.0)]
    vf_coef: f32,
    /// Global gradient-norm clip.
    #[arg(long, default_value_t = 1.0)]
    max_grad_norm: f32,
    /// Hidden width of the actor and the critic (two layers each).
    #[arg(long, default_value_t = 64)]
    width: usize,
    /// No running observation normalisation.
    #[arg(long)]
    no_obs_norm: bool,
    /// Resume from the newest checkpoint in `--out`.
    #[arg(long)]
    resume: bool,
}

/// Pendulum with its reward scaled (0.1 by default) for training (value targets of order 1).
#[derive(Clone, Debug, Default)]
struct Scaled(Pendulum, f32);

impl Env for Scaled {
    fn actor_dim(&self) -> usize {
        self.0.actor_dim()
    }
    fn action_dim(&self) -> usize {
        self.0.action_dim()
    }
    fn max_episode_steps(&self) -> usize {
        self.0.max_episode_steps()
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        self.0.reset(rng)
    }
    fn step(&mut self, a: &[f32], rng: &mut ChaCha8Rng) -> (f32, bool) {
        let (r, t) = self.0.step(a, rng);
        (self.1 * r, t)
    }
    fn observe(&self, a: &mut [f32], c: &mut [f32]) {
        self.0.observe(a, c)
    }
    fn state(&self) -> Vec<f64> {
        self.0.state()
    }
    fn set_state(&mut self, s: &[f64]) -> bool {
        self.0.set_state(s)
    }
}

fn config(seed: u64, a: &Args) -> TrainConfig {
    TrainConfig {
        runner: RunnerConfig {
            num_steps_per_env: a.horizon,
            save_interval: 25,
            seed,
            empirical_normalization: !a.no_obs_norm,
            ..RunnerConfig::default()
        },
        ppo: PpoConfig {
            gamma: a.gamma,
            lam: a.lam,
            value_loss_coef: a.vf_coef,
            num_learning_epochs: a.epochs,
            num_mini_batches: a.minibatches,
            learning_rate: a.lr,
            schedule: if a.adaptive {
                Schedule::Adaptive
            } else {
                Schedule::Fixed
            },
            desired_kl: a.desired_kl,
            entropy_coef: 0.0,
            max_grad_norm: a.max_grad_norm,
            use_clipped_value_loss: a.value_clip,
            ..PpoConfig::default()
        },
        policy: ActorCriticConfig {
            actor_hidden: vec![a.width, a.width],
            critic_hidden: vec![a.width, a.width],
            activation: Activation::Tanh,
            init: InitScheme::Orthogonal,
            init_noise_std: a.init_std,
            ..ActorCriticConfig::default()
        },
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("ppo_pendulum")?;
    let seed = args.run.seed;
    let start = Instant::now();
    let cfg = config(seed, &args);
    cfg.validate()?;
    let env = Batched::new(args.envs, seed, |_| {
        Scaled(Pendulum::new(), args.reward_scale)
    });
    let policy = ActorCritic::new(3, 3, 1, &cfg.policy, &mut stream(seed, streams::INIT))?;
    let mut runner = Runner::new(env, policy, cfg.runner.clone(), cfg.ppo.clone())?;
    runner.set_config_dump(cfg.to_toml());
    if args.resume {
        let r = runner.resume(&out).context("resume")?;
        eprintln!(
            "resumed from {} (iteration {})",
            r.path.display(),
            r.iteration
        );
    }
    runner.log_to(&out)?;
    let per_iter = (args.envs * args.horizon) as u64;
    let iterations = (args.steps / per_iter) as usize;
    let mut eval_env = Batched::new(20, seed ^ 0xE7A1, |_| Pendulum::new());
    let mut eval_rng = stream(seed, 77);
    let mut evals: Vec<(f64, f64)> = Vec::new();
    let mut eval_csv = String::from("global_step,mean_return,wall_s\n");
    let mut first_solved: Option<u64> = None;
    let (lr0, anneal, eval_every) = (args.lr, !args.fixed_lr, args.eval_every);
    runner.learn(iterations, |it| {
        if anneal {
            // Linear learning-rate decay to 0 over the step budget (SB3-style), set per iteration.
            let frac = 1.0 - it.log.global_step / (iterations as f64 * per_iter as f64);
            it.ppo.optimizer.set_lr(lr0 * frac.max(0.0) as f32);
        }
        let i = it.log.iteration as usize;
        if !i.is_multiple_of(eval_every) && i != iterations {
            return;
        }
        eval_env.seed(seed ^ 0xE7A1);
        eval_env.reset();
        let rets = evaluate(
            &mut eval_env,
            it.policy,
            it.actor_norm,
            20,
            true,
            &mut eval_rng,
        );
        let mean = rets.iter().sum::<f64>() / rets.len() as f64;
        let step = it.log.global_step;
        evals.push((step, mean));
        let wall = start.elapsed().as_secs_f64();
        eval_csv.push_str(&format!("{step},{mean},{wall:.3}\n"));
        let worst = rets.iter().copied().fold(f64::INFINITY, f64::min);
        eprintln!(
            "steps {step:>7}  eval mean return {mean:>9.2}  worst episode {worst:>8.1}  wall {wall:.1}s"
        );
        if mean >= -200.0 && first_solved.is_none() {
            first_solved = Some(step as u64);
        }
    })?;
    std::fs::write(out.join("eval.csv"), &eval_csv)?;
    // The runner drew `learning_curve.png` in the training reward (scaled by `reward_scale`); redraw it
    // in Pendulum's own units so it reads like `eval_curve.png`.
    if let Err(e) = wary_rl::plot::learning_curve_scaled(
        &out.join("learning_curve.png"),
        runner.history(),
        1.0 / args.reward_scale as f64,
        "mean training episode return (unscaled)",
    ) {
        eprintln!("learning curve not redrawn: {e}");
    }
    let train: Vec<(f64, f64)> = runner
        .history()
        .iter()
        .filter(|h| h.mean_return.is_finite())
        .map(|h| (h.global_step, h.mean_return / args.reward_scale as f64))
        .collect();
    let series = [
        wary::plot::Series {
            label: "eval (20 deterministic episodes)",
            points: &evals,
            color: wary::plot::PALETTE[0],
        },
        wary::plot::Series {
            label: "training episodes (unscaled)",
            points: &train,
            color: wary::plot::PALETTE[1],
        },
    ];
    if let Err(e) = wary::plot::line_chart(
        &out.join("eval_curve.png"),
        "PPO on Pendulum-v1",
        "env steps",
        "mean return",
        &series,
        false,
    ) {
        eprintln!("eval curve not drawn: {e}");
    }
    let (steps, final_ret) = evals.last().copied().unwrap_or((0.0, f64::NAN));
    println!(
        "ppo_pendulum: mean return {final_ret:.1} over 20 deterministic episodes after {steps} env steps \
         (first >= -200 at {}), wall {:.1}s",
        first_solved.map_or("never".to_string(), |s| format!("{s} steps")),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
