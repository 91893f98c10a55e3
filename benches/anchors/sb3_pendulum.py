"""Stable-Baselines3 PPO on Gymnasium Pendulum-v1 with the rl-zoo settings: the anchor of wary's
`ppo_pendulum` example (issue #4).

Install (into the anchors venv, which already has PyTorch 2.15):

    .venv-anchors/bin/pip install stable-baselines3 gymnasium

Run (one thread, from the repository root):

    OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 .venv-anchors/bin/python \
        benches/anchors/sb3_pendulum.py --seed 0 --out runs/sb3_pendulum

Hyper-parameters: rl-baselines3-zoo `hyperparams/ppo.yml`, entry `Pendulum-v1` (tuned): 4 envs,
n_steps 1024, gamma 0.9, gae_lambda 0.95, n_epochs 10, ent_coef 0.0, learning_rate 1e-3,
clip_range 0.2, use_sde True, sde_sample_freq 4, 1e5 timesteps; everything else SB3's PPO defaults
(batch_size 64, vf_coef 0.5, max_grad_norm 0.5, per-minibatch advantage normalisation, MlpPolicy with
[64, 64] tanh actor and critic, orthogonal init, log_std_init 0). The zoo wraps each env in a Monitor
and uses no VecNormalize for Pendulum; so does this script.

Evaluation: after every rollout (4096 steps, before the update on it) and after the last update, the
deterministic policy plays 20 episodes, one on each env of a separate 20-env vector re-seeded with
10_000 + seed every time (the same 20 start states each time), as wary's example does. The time spent evaluating is measured and
subtracted, so `train_wall_s` is the wall time of training alone; `wall_s` includes evaluation.

Output: `eval.csv` (global_step, mean_return, std_return, train_wall_s, wall_s) in `--out`, one line
per evaluation on stdout, and a last line with the final mean return, env steps, the training wall
time, the total wall time, the process CPU time and the training steps/s.
"""

import argparse
import os
import time

import numpy as np
import torch

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy


class EvalEveryRollout(BaseCallback):
    """Evaluates 20 deterministic episodes at the end of every rollout (before the update) and once
    at the end of training; keeps the evaluation time out of the training wall time."""

    def __init__(self, eval_env, eval_seed, episodes, t0, rows):
        super().__init__()
        self.eval_env, self.eval_seed, self.episodes = eval_env, eval_seed, episodes
        self.t0, self.rows = t0, rows
        self.eval_s = 0.0

    def evaluate(self):
        t = time.perf_counter()
        # The same 20 start states at every evaluation (one episode per env).
        self.eval_env.seed(self.eval_seed)
        rets, _ = evaluate_policy(
            self.model,
            self.eval_env,
            n_eval_episodes=self.episodes,
            deterministic=True,
            return_episode_rewards=True,
        )
        self.eval_s += time.perf_counter() - t
        wall = time.perf_counter() - self.t0
        row = (self.num_timesteps, float(np.mean(rets)), float(np.std(rets)), wall - self.eval_s, wall)
        self.rows.append(row)
        print(
            f"steps {row[0]:>7}  eval mean return {row[1]:>9.2f} (std {row[2]:.1f})  "
            f"train wall {row[3]:.1f}s  wall {row[4]:.1f}s",
            flush=True,
        )

    def _on_step(self):
        return True

    def _on_rollout_end(self):
        # Evaluated before the update on this rollout: the policy that collected the
        # `num_timesteps` steps so far.
        if self.num_timesteps > self.model.n_steps * self.model.n_envs:
            self.evaluate()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--out", default="runs/sb3_pendulum")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
    os.makedirs(args.out, exist_ok=True)

    env = make_vec_env("Pendulum-v1", n_envs=4, seed=args.seed)
    eval_seed = 10_000 + args.seed
    eval_env = make_vec_env("Pendulum-v1", n_envs=args.episodes, seed=eval_seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=1024,
        gae_lambda=0.95,
        gamma=0.9,
        n_epochs=10,
        ent_coef=0.0,
        learning_rate=1e-3,
        clip_range=0.2,
        use_sde=True,
        sde_sample_freq=4,
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    rows = []
    t0 = time.perf_counter()
    c0 = time.process_time()
    cb = EvalEveryRollout(eval_env, eval_seed, args.episodes, t0, rows)
    model.learn(total_timesteps=args.steps, callback=cb)
    # The final policy (after the last update).
    cb.evaluate()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    with open(os.path.join(args.out, "eval.csv"), "w") as f:
        f.write("global_step,mean_return,std_return,train_wall_s,wall_s\n")
        for r in rows:
            f.write(f"{r[0]},{r[1]:.3f},{r[2]:.3f},{r[3]:.3f},{r[4]:.3f}\n")
    steps, ret, train_wall = rows[-1][0], rows[-1][1], rows[-1][3]
    print(
        f"sb3_pendulum: mean return {ret:.1f} over {args.episodes} deterministic episodes after "
        f"{steps} env steps, train wall {train_wall:.1f}s ({steps / train_wall:.0f} steps/s), "
        f"wall incl. eval {wall:.1f}s, CPU {cpu:.1f}s, torch {torch.__version__}, "
        f"gymnasium {gym.__version__}, threads {torch.get_num_threads()}"
    )


if __name__ == "__main__":
    main()
