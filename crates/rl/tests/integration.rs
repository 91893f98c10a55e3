//! wary-rl's integration tests, linked into one test binary (one link instead of one per file);
//! each module is one former `tests/<name>.rs`.

mod bc;
mod envs;
mod evaluate;
mod gae;
mod learns;
mod ppo_golden;
mod runner;
mod tensorboard;
