//! # wary-nn
//!
//! A small, fast neural-network library for reinforcement learning on the CPU: one concrete f32
//! [`Tensor`], reverse-mode autodiff on an explicit tape ([`Tape`] / [`Graph`] with `Copy` handles
//! [`Var`]), parameters in a [`ParamStore`] under hierarchical PyTorch-style names, layers, optimizers
//! with PyTorch semantics, and safetensors checkpoints that load in Python.
//!
//! Dependency arrows: `wary-nn` depends on no other wary crate.
//!
//! ## Quick start
//!
//! ```
//! use rand::SeedableRng;
//! use rand_chacha::ChaCha8Rng;
//! use wary_nn::{Activation, Adam, AdamConfig, Grads, Init, Mlp, ParamStore, Tape, Tensor, mse};
//!
//! let mut rng = ChaCha8Rng::seed_from_u64(0);
//! let mut store = ParamStore::new();
//! let net = Mlp::new(&mut store, "net", &[1, 32, 1], Activation::Tanh, Init::TorchDefault, Init::TorchDefault, &mut rng);
//! let mut adam = Adam::new(AdamConfig { lr: 1e-2, ..Default::default() }, &store);
//! let xs = Tensor::from_vec((0..64).map(|i| i as f32 / 32.0 - 1.0).collect(), [64, 1]);
//! let ys = Tensor::from_vec(xs.data().iter().map(|x| x * x).collect(), [64, 1]);
//! let (mut tape, mut grads) = (Tape::new(), Grads::zeros_like(&store));
//! let mut last = f32::MAX;
//! for _ in 0..300 {
//!     grads.zero();
//!     let mut g = tape.graph(&store);
//!     let (x, y) = (g.input(&xs), g.input(&ys));
//!     let pred = net.forward(&mut g, x);
//!     let loss = mse(&mut g, pred, y);
//!     g.backward(loss, &mut grads);
//!     last = g.scalar(loss);
//!     adam.step(&mut store, &grads);
//! }
//! assert!(last < 1e-2, "loss {last}");
//! ```
//!
//! ## Features
//! - [`Graph`] ops with gradients: matmul (with transposed operands), [`Graph::linear`],
//!   [`Graph::linear_act`] (affine map and activation fused into one node; [`Mlp`] uses it) and
//!   [`Graph::ensemble_linear`], add/sub/mul/div/min/max with row, column and scalar broadcasting,
//!   scalar ops, exp, log, sqrt, square, pow, abs, neg, tanh, sigmoid, relu, elu, leaky_relu, softplus,
//!   clamp, sum/mean (all or along an axis), concat/slice along features and rows, reshape, row gather,
//!   stop_gradient.
//! - Special values as PyTorch: NaN stays NaN through every elementwise op (relu, min/max and the
//!   polynomial exp/tanh/sigmoid/elu kernels included), ±inf give PyTorch's limits (`exp(−inf) = 0`,
//!   `sigmoid(±inf) = 1/0`, `tanh(±inf) = ±1`, `elu(−inf) = −α`); the gradient of relu, leaky relu and
//!   clamp at NaN follows PyTorch's masks, that of min/max goes to the operand returned (the NaN one).
//!   ELU's gradient is α·eˣ from the input, not `y + α` (which cancels below x ≈ −6).
//! - A value-only mode ([`Tape::no_grad`]) running the same forward code; buffers are reused across
//!   passes, so a warm forward pass allocates nothing.
//! - Layers ([`layers`]): [`Linear`], [`Mlp`], [`GruCell`] with a sequence runner (reset masks,
//!   truncated BPTT), [`Dropout`] with explicit mode and RNG or masks, [`EnsembleLinear`] /
//!   [`EnsembleMlp`] (K members, one op per layer).
//! - Initialisers matching `torch.nn.init` ([`init`]); diagonal Gaussian log-prob and entropy and MSE
//!   ([`dist`]); [`Adam`]/AdamW and [`Sgd`]; global-norm clipping and finiteness checks on [`Grads`].
//! - [`Checkpoint`]: safetensors with metadata, atomic writes, checked loads.
//! - [`gradcheck`]: the central finite-difference checker used by every crate's tests.
//!
//! ## Limitations
//! - f32 only, CPU only, rank ≤ 4; ops see tensors as 2-D `[rows, last axis]`.
//! - Broadcasting is one-sided (the right operand broadcasts) and limited to rows, columns and scalars.
//! - Parallelism is faer's inside a matrix product ([`Graph::set_par`]); elementwise ops are serial.

pub mod checkpoint;
pub mod dist;
mod error;
pub mod gradcheck;
pub mod graph;
pub mod init;
pub mod kernels;
pub mod layers;
pub mod optim;
pub mod params;
pub mod simd;
mod tensor;

pub use checkpoint::{Checkpoint, Storage, load_params, save_params};
pub use dist::{gaussian_entropy, gaussian_log_prob, mse};
pub use error::{Error, Result};
pub use faer::Par;
pub use graph::{Graph, MAX_BORROWED_INPUTS, Tape, Unary, Var};
pub use init::Init;
pub use layers::{
    Activation, Dropout, DropoutMode, EnsembleLinear, EnsembleMlp, GruCell, Linear, Mlp,
};
pub use optim::{Adam, AdamConfig, Sgd};
pub use params::{Grads, ParamId, ParamStore};
pub use tensor::{Shape, Tensor};
