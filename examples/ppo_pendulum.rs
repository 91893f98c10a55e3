//! PPO on Gymnasium's `Pendulum-v1` (`wary_rl::envs::Pendulum`), with a Pendulum config of its own.
//!
//! The rsl_rl locomotion defaults do not solve Pendulum (γ 0.99 with 5 epochs stays near −900 after
//! 200k steps); this config follows the rl-zoo Pendulum settings where they matter (γ 0.9, λ 0.95,
//! 10 epochs, small minibatches, lr 1e-3, clip 0.2) without gSDE, plus observation normalisation and
//! a 0.1 reward scale for training (evaluation returns are the unscaled Pendulum returns).
//!
//! Trains for at most `--steps` env steps (default 100k), evaluating 20 deterministic episodes every
//! `--eval-every` iterations, and writes `config.toml`, `metrics.csv`, `eval.csv`, TensorBoard events,
//! checkpoints and `learning_curve.png` / `eval_curve.png` into `--out` (default `runs/ppo_pendulum`).
//! The last line prints the final mean return, the env steps and the wall time.
//!
//! ```text
//! cargo run --release --example ppo_pendulum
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
    /// Resume from the newest checkpoint in `--out`.
    #[arg(long)]
    resume: bool,
}

/// Pendulum with its reward scaled by 0.1 for training (value targets of order 1).
#[derive(Clone, Debug, Default)]
struct Scaled(Pendulum);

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
        (0.1 * r, t)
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

fn config(seed: u64, horizon: usize) -> TrainConfig {
    TrainConfig {
        runner: RunnerConfig {
            num_steps_per_env: horizon,
            save_interval: 25,
            seed,
            empirical_normalization: true,
            ..RunnerConfig::default()
        },
        ppo: PpoConfig {
            gamma: 0.9,
            lam: 0.95,
            num_learning_epochs: 10,
            num_mini_batches: 16,
            learning_rate: 1e-3,
            schedule: Schedule::Fixed,
            entropy_coef: 0.0,
            max_grad_norm: 0.5,
            ..PpoConfig::default()
        },
        policy: ActorCriticConfig {
            actor_hidden: vec![64, 64],
            critic_hidden: vec![64, 64],
            activation: Activation::Tanh,
            init: InitScheme::Orthogonal,
            init_noise_std: 1.0,
            ..ActorCriticConfig::default()
        },
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("ppo_pendulum")?;
    let seed = args.run.seed;
    let start = Instant::now();
    let cfg = config(seed, args.horizon);
    cfg.validate()?;
    let env = Batched::new(args.envs, seed, |_| Scaled::default());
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
    while runner.iteration() < iterations {
        let next = (runner.iteration() + args.eval_every).min(iterations);
        runner.learn(next, |_| {})?;
        eval_env.seed(seed ^ 0xE7A1);
        eval_env.reset();
        let rets = evaluate(
            &mut eval_env,
            &runner.policy,
            &runner.actor_norm,
            20,
            true,
            &mut eval_rng,
        );
        let mean = rets.iter().sum::<f64>() / rets.len() as f64;
        let step = runner.global_step();
        evals.push((step as f64, mean));
        eval_csv.push_str(&format!(
            "{step},{mean},{:.3}\n",
            start.elapsed().as_secs_f64()
        ));
        eprintln!(
            "steps {step:>7}  eval mean return {mean:>9.2}  wall {:.1}s",
            start.elapsed().as_secs_f64()
        );
        if mean >= -200.0 && first_solved.is_none() {
            first_solved = Some(step);
        }
    }
    std::fs::write(out.join("eval.csv"), &eval_csv)?;
    let train: Vec<(f64, f64)> = runner
        .history()
        .iter()
        .filter(|h| h.mean_return.is_finite())
        .map(|h| (h.global_step, 10.0 * h.mean_return))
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
