//! # wary-policy
//!
//! The ANYmal networks of the paper: the privileged teacher, the student with per-foot exteroceptive
//! encoders, an ensemble of GRU belief encoders with MC-dropout belief and height decoders, and the
//! action network that reads the belief mean and its total variance (eq. 4); distillation and
//! fine-tuning.
//!
//! Dependency arrows: `wary-policy -> wary-nn, wary-uncertainty, wary-rl`.
//!
//! ## Quick start
//!
//! ```
//! use rand::SeedableRng;
//! use rand_chacha::ChaCha8Rng;
//! use wary_policy::obs::{HEIGHTS_DIM, PROPRIO_DIM};
//! use wary_policy::{InferenceMode, Student, StudentConfig, StudentInference, StudentState};
//!
//! let mut rng = ChaCha8Rng::seed_from_u64(0);
//! // a small student: 2 members × 3 dropout passes
//! let cfg = StudentConfig { members: 2, dropout_passes: 3, gru_hidden: 32, ..StudentConfig::default() };
//! let student = Student::new(&cfg, &mut rng)?;
//! let n = 4; // envs
//! let mut state = StudentState::new(&student, n); // GRU states [K, N, H]
//! let mut step = StudentInference::new();
//! let (proprio, heights) = (vec![0.0; n * PROPRIO_DIM], vec![0.1; n * HEIGHTS_DIM]);
//! let out = step.step(&student, &mut state, &proprio, &heights, InferenceMode::configured(&student), &mut rng)?;
//! assert_eq!(out.actions.len(), n * 16);
//! assert!(out.total_variance.iter().all(|v| *v > 0.0)); // eq. 3, per height point
//! state.reset(&[true, false, false, false]); // env 0's episode ended
//! # Ok::<(), wary_policy::Error>(())
//! ```
//!
//! ## The student (paper Fig. 1 and Fig. 6)
//!
//! ```text
//!   o_p (133) ────────────────────────────┬────────────────────────────────────────┐
//!   h~ (4 × 52) ─► extero 52→80→60 ─► l_e (240) ─┐                                 │
//!                  (shared over feet)    │       ▼                                 │
//!                                        │  ┌─ member k = 1..K ─────────────────┐  │
//!                                        │  │ GRU_k [o_p|l_e] (373) → h (256)   │  │
//!                                        │  │   ├ gate σ(W h) ⊙ l_e ──┐         │  │
//!                                        │  │   ├ head 256→256→240 ───┴► b_m    │  │   D dropout
//!                                        │  │   ├ heights 256→256→416 ► ĥ_m,s_m │  │   masks per
//!                                        │  │   └ priv 256→256→100 ─► ŝ_m,s'_m  │  │   member
//!                                        └─►└───────────────────────────────────┘  │
//!                        M = K·D passes ─► b̄ = mean b_m,  Var(ĥ) = Var ĥ_m + mean e^{s_m} │
//!                                                    │               │             │
//!                                                    ▼               ▼             ▼
//!                                     action net [o_p | b̄ | Var(ĥ)] 581→256→160→128→16 ─► a
//! ```
//!
//! Where the paper's equations are implemented:
//! - eq. 1 (Gaussian NLL of the reconstruction, `s = log σ²` clamped to
//!   [`StudentConfig::log_var`], default `[-10, 10]`): [`distill`]'s height and privileged losses.
//! - eq. 2 (`M` stochastic passes `ŷ_m, s_m = f_θm(x)`, θ_m = member × dropout mask):
//!   [`student::Student::belief_step`].
//! - eq. 3 (total variance = model + data, two-pass): [`student::Student::variance_input`] via
//!   `wary_uncertainty::combine_into`, and [`inference::naive_step`].
//! - eq. 4 (the policy on `õ, b, Var(b)`): [`student::Student::act`], trained by PPO through
//!   [`finetune::FinetunePolicy`].
//!
//! ## Contents
//! - [`obs`]: the observation sizes and offsets the networks read.
//! - [`teacher::Teacher`]: the privileged teacher (stage 1), a [`wary_rl::actor_critic::Policy`].
//! - [`student`]: [`Student`] and [`StudentConfig`] (every size, K, D and p; `variance_input = false`
//!   is the baseline student, whose action net has no variance input), checkpoints with the config
//!   beside the weights.
//! - [`inference`]: [`StudentState`] (`[K, N, H]`, per-env reset), [`InferenceMode`], the batched
//!   control step [`StudentInference`] (no allocation when warm) and the naive loop [`naive_step`].
//! - [`distill`]: [`Distiller`] (stage 2): action MSE + λ_h·NLL(heights) + λ_s·NLL(privileged),
//!   truncated BPTT with carried states, per-member column subsets, Adam.
//! - [`finetune`]: [`FinetunePolicy`] (stage 3) and [`BeliefEnv`] / [`BeliefObserver`], which turn raw
//!   observations and GRU states into the actor observation `[o_p | b̄ | Var]`; [`UnfrozenPolicy`],
//!   the option with the belief encoder/decoder trainable.
//!
//! ## Limitations
//! - The observation sizes (133, 4 × 52, 50, 16) are fixed in [`obs`]; only network widths, K, D and p
//!   are configurable. The belief head, the decoders and the gate have one hidden layer each.
//! - The variance input of the action net is detached in distillation (its gradient comes from eq. 1
//!   only); [`InferenceMode::Deterministic`] computes it from the M = K dropout-free passes, a
//!   different (smaller) variance than the `K·D` passes the action net is usually trained with.
//! - Ensemble diversity in distillation comes from independent initialisation, independent dropout
//!   masks and per-member column subsets of each batch, not from separate minibatch streams (the
//!   action loss needs all members on the same samples).
//! - Fine-tuning freezes the belief encoder/decoder by default (it runs inside [`BeliefEnv`], outside
//!   the PPO parameters); [`UnfrozenPolicy`] trains it too, with dropout off in PPO (M = K) and
//!   without eq. 1 holding its variance calibrated.
//!   [`BeliefEnv::reset_env`](wary_rl::env::VecEnv::reset_env) re-encodes all envs to refresh one.
//! - The naive loop supports ELU students only. Matrix products run on one thread unless
//!   [`StudentInference::set_threads`] / [`DistillConfig::num_threads`] ask for more (rayon over
//!   faer's products, whose sums then agree with one thread to rounding, not bit for bit).

pub mod distill;
pub mod error;
pub mod finetune;
pub mod inference;
pub mod obs;
pub mod student;
pub mod teacher;

pub use distill::{DistillBatch, DistillConfig, DistillLosses, Distiller};
pub use error::{Error, Result};
pub use finetune::{BeliefEnv, BeliefObserver, FinetuneConfig, FinetunePolicy, UnfrozenPolicy};
pub use inference::{InferenceMode, StepOutput, StudentInference, StudentState, naive_step};
pub use student::{Student, StudentConfig, VarianceEncoding};
pub use teacher::{Teacher, TeacherConfig};

/// The [`wary_nn::Par`] of a thread count (`0` and `1`: sequential).
pub(crate) fn par(threads: usize) -> wary_nn::Par {
    match std::num::NonZeroUsize::new(threads) {
        Some(n) if n.get() > 1 => wary_nn::Par::Rayon(n),
        _ => wary_nn::Par::Seq,
    }
}
