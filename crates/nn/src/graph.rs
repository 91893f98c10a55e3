//! Reverse-mode automatic differentiation on an explicit tape.
//!
//! A [`Tape`] owns every buffer; a [`Graph`] borrows the tape and a [`ParamStore`] for the duration of
//! one forward (and backward) pass. Handles ([`Var`]) are `Copy` indices into the tape. The same forward
//! code runs in two modes:
//!
//! - [`Tape::graph`]: records the ops so that [`Graph::backward`] can compute gradients;
//! - [`Tape::no_grad`]: computes values only (no gradient bookkeeping), for rollouts and inference.
//!
//! In both modes the tape keeps its buffers between passes: a pass that creates the same sequence of
//! nodes as the previous one reuses every buffer and allocates nothing. Gradient buffers are not
//! zero-filled before backward: the first contribution to a node's gradient writes it (a GEMM with
//! `Accum::Replace`, a copy), later ones add, and a node that receives nothing reads as zero.
//!
//! Every op reads its operands through their 2-D view (`rows` = product of all but the last axis,
//! `cols` = last axis) unless documented otherwise.

use faer::Par;

use crate::kernels::{gemm, gemm_cols};
use crate::params::{Grads, ParamId, ParamStore};
use crate::simd;
use crate::tensor::{Shape, Tensor};

/// Handle of a node of a [`Graph`]. Valid until the tape starts its next pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Var(u32);

impl Var {
    fn i(self) -> usize {
        self.0 as usize
    }
}

/// Elementwise functions of one argument.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unary {
    /// `e^x`
    Exp,
    /// `ln x`
    Log,
    /// `√x`
    Sqrt,
    /// `x²`
    Square,
    /// `|x|`
    Abs,
    /// `-x`
    Neg,
    /// `tanh x`
    Tanh,
    /// `1 / (1 + e^-x)`
    Sigmoid,
    /// `max(x, 0)`
    Relu,
    /// `x` for `x > 0`, else `α (e^x - 1)`
    Elu(f32),
    /// `x` for `x > 0`, else `slope · x`
    LeakyRelu(f32),
    /// `ln(1 + e^x)` (PyTorch's: linear above 20)
    Softplus,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Bin {
    Add,
    Sub,
    Mul,
    Div,
    Min,
    Max,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum ScalarOp {
    Add(f32),
    Mul(f32),
    Pow(f32),
}

/// How the right operand of a binary op is broadcast over the left one's `[rows, cols]` view.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Bcast {
    Same,
    Row,
    Col,
    Scalar,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Axis {
    All,
    Rows,
    Cols,
}

#[derive(Clone, Copy, Debug)]
enum Op {
    Input,
    /// A constant read in place from the pass's borrowed slices ([`Graph::input_ref`]).
    Borrowed(u32),
    Param(ParamId),
    MatMul {
        a: Var,
        b: Var,
        ta: bool,
        tb: bool,
    },
    Linear {
        x: Var,
        w: Var,
        b: Option<Var>,
    },
    /// `f(x · wᵀ + b)` in one node; `f` is one whose derivative is a function of its output.
    LinearAct {
        x: Var,
        w: Var,
        b: Option<Var>,
        f: Unary,
    },
    EnsLinear {
        x: Var,
        w: Var,
        b: Option<Var>,
        shared: bool,
    },
    Bin {
        a: Var,
        b: Var,
        op: Bin,
        bc: Bcast,
    },
    Scalar {
        a: Var,
        op: ScalarOp,
    },
    Unary {
        a: Var,
        f: Unary,
    },
    Clamp {
        a: Var,
        lo: f32,
        hi: f32,
    },
    Sum {
        a: Var,
        axis: Axis,
        scale: f32,
    },
    Concat {
        start: u32,
        count: u32,
    },
    Slice {
        a: Var,
        start: usize,
    },
    SliceRows {
        a: Var,
        start: usize,
    },
    ConcatRows {
        start: u32,
        count: u32,
    },
    Copy {
        a: Var,
    },
    Gather {
        a: Var,
        start: u32,
    },
    /// `a[idx[r]] ⊙ m[r]` with `m` a constant (no gradient).
    GatherMul {
        a: Var,
        m: Var,
        start: u32,
    },
    StopGrad,
}

#[derive(Clone, Copy, Debug)]
struct Node {
    op: Op,
    shape: Shape,
    /// Whether a gradient flows into this node.
    rg: bool,
}

/// How many [`Graph::input_ref`] inputs per pass are read in place (later ones are copied).
pub const MAX_BORROWED_INPUTS: usize = 8;

/// The buffers of a computation graph, reused from one pass to the next.
#[derive(Default)]
pub struct Tape {
    nodes: Vec<Node>,
    values: Vec<Vec<f32>>,
    grads: Vec<Vec<f32>>,
    /// Per node, during backward: its gradient buffer holds nothing yet (the first contribution
    /// writes instead of adding, so buffers are never zero-filled first).
    fresh: Vec<bool>,
    /// The pre-activation gradient of a fused [`Graph::linear_act`] node, reused.
    scratch: Vec<f32>,
    /// Per node: the pre-activation of a recording fused ELU node (empty for every other node).
    pre: Vec<Vec<f32>>,
    vars: Vec<Var>,
    idx: Vec<usize>,
    len: usize,
    grows: u64,
}

impl Tape {
    /// An empty tape.
    pub fn new() -> Self {
        Self::default()
    }

    /// Start a recording pass: ops are recorded so that [`Graph::backward`] can run.
    pub fn graph<'t>(&'t mut self, params: &'t ParamStore) -> Graph<'t> {
        self.begin();
        Graph {
            tape: self,
            params,
            record: true,
            par: Par::Seq,
            borrowed: [&[]; MAX_BORROWED_INPUTS],
            n_borrowed: 0,
        }
    }

    /// Start a value-only pass: the same ops, no gradients, buffers reused.
    pub fn no_grad<'t>(&'t mut self, params: &'t ParamStore) -> Graph<'t> {
        self.begin();
        Graph {
            tape: self,
            params,
            record: false,
            par: Par::Seq,
            borrowed: [&[]; MAX_BORROWED_INPUTS],
            n_borrowed: 0,
        }
    }

    fn begin(&mut self) {
        self.len = 0;
        self.vars.clear();
        self.idx.clear();
    }

    /// How many times a node buffer had to grow since the tape was made. Constant across passes once
    /// the tape is warm (the zero-allocation contract of the no-grad mode).
    pub fn grow_count(&self) -> u64 {
        self.grows
    }

    /// Number of nodes created by the current (or last) pass.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when the current pass has created no node.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// One forward (and backward) pass over a [`Tape`], reading parameters from a [`ParamStore`].
pub struct Graph<'t> {
    tape: &'t mut Tape,
    params: &'t ParamStore,
    record: bool,
    par: Par,
    /// The slices of this pass's [`Graph::input_ref`] inputs.
    borrowed: [&'t [f32]; MAX_BORROWED_INPUTS],
    n_borrowed: usize,
}

fn node_value<'a>(
    nodes: &[Node],
    values: &'a [Vec<f32>],
    params: &'a ParamStore,
    ext: &[&'a [f32]],
    v: Var,
) -> &'a [f32] {
    match nodes[v.i()].op {
        Op::Param(id) => params.get(id).data(),
        Op::Borrowed(slot) => ext[slot as usize],
        // a reshape shares its operand's buffer
        Op::Copy { a } => node_value(nodes, values, params, ext, a),
        _ => &values[v.i()],
    }
}

fn bcast_of(op: &str, a: Shape, b: Shape) -> Bcast {
    let (r, c) = (a.rows(), a.cols());
    if b.numel() == a.numel() && b.cols() == c {
        Bcast::Same
    } else if b.numel() == 1 {
        Bcast::Scalar
    } else if b.rows() == 1 && b.cols() == c {
        Bcast::Row
    } else if b.cols() == 1 && b.rows() == r {
        Bcast::Col
    } else {
        panic!(
            "{op}: shapes {a:?} and {b:?} do not broadcast (right operand must match, be a row [1, {c}], a column [{r}, 1] or a scalar)"
        )
    }
}

/// `max(x, 0)` keeping NaN (PyTorch's `relu(NaN)` is NaN; `f32::max` would return 0).
#[inline(always)]
fn relu(x: f32) -> f32 {
    if x < 0.0 { 0.0 } else { x }
}

/// Whether `maximum(x, y)` is `x`: on ties, and when `x` is NaN. The result is NaN when either operand
/// is (PyTorch's `maximum`), and the gradient goes to the operand returned.
#[inline(always)]
fn max_is_left(x: f32, y: f32) -> bool {
    x >= y || x.is_nan()
}

/// Whether `minimum(x, y)` is `x`: on ties, and when `x` is NaN (as [`max_is_left`]).
#[inline(always)]
fn min_is_left(x: f32, y: f32) -> bool {
    x <= y || x.is_nan()
}

/// `ln(1 + e^x)` as PyTorch computes it (linear above 20).
#[inline(always)]
fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.max(0.0) + (-x.abs()).exp().ln_1p()
    }
}

#[inline(always)]
fn map1(out: &mut [f32], x: &[f32], f: impl Fn(f32) -> f32) {
    let x = &x[..out.len()];
    for (o, &v) in out.iter_mut().zip(x) {
        *o = f(v);
    }
}

/// `out = f(x)` elementwise, vectorised.
fn unary_forward(f: Unary, x: &[f32], out: &mut [f32]) {
    simd::dispatch(
        #[inline(always)]
        || match f {
            Unary::Exp => map1(out, x, simd::exp),
            Unary::Log => map1(out, x, f32::ln),
            Unary::Sqrt => map1(out, x, f32::sqrt),
            Unary::Square => map1(out, x, |v| v * v),
            Unary::Abs => map1(out, x, f32::abs),
            Unary::Neg => map1(out, x, |v| -v),
            Unary::Tanh => map1(out, x, simd::tanh),
            Unary::Sigmoid => map1(out, x, simd::sigmoid),
            Unary::Relu => map1(out, x, relu),
            Unary::Elu(a) => map1(out, x, |v| if v > 0.0 { v } else { a * simd::expm1(v) }),
            Unary::LeakyRelu(s) => map1(out, x, |v| if v > 0.0 { v } else { s * v }),
            Unary::Softplus => map1(out, x, softplus),
        },
    )
}

/// `*d = v` when writing a fresh gradient buffer (`W`), `*d += v` when accumulating into it.
#[inline(always)]
fn put<const W: bool>(d: &mut f32, v: f32) {
    if W { *d = v } else { *d += v }
}

#[inline(always)]
fn acc_unary<const W: bool>(
    gx: &mut [f32],
    gy: &[f32],
    x: &[f32],
    y: &[f32],
    d: impl Fn(f32, f32) -> f32,
) {
    let n = gx.len();
    let (gy, x, y) = (&gy[..n], &x[..n], &y[..n]);
    for i in 0..n {
        put::<W>(&mut gx[i], gy[i] * d(x[i], y[i]));
    }
}

/// `gx (+)= gy · f'(x)` given input `x` and output `y`, vectorised; `write` overwrites `gx`.
fn unary_backward(f: Unary, x: &[f32], y: &[f32], gy: &[f32], gx: &mut [f32], write: bool) {
    if write {
        unary_backward_w::<true>(f, x, y, gy, gx)
    } else {
        unary_backward_w::<false>(f, x, y, gy, gx)
    }
}

fn unary_backward_w<const W: bool>(f: Unary, x: &[f32], y: &[f32], gy: &[f32], gx: &mut [f32]) {
    simd::dispatch(
        #[inline(always)]
        || match f {
            Unary::Exp => acc_unary::<W>(gx, gy, x, y, |_, y| y),
            Unary::Log => acc_unary::<W>(gx, gy, x, y, |x, _| 1.0 / x),
            Unary::Sqrt => acc_unary::<W>(gx, gy, x, y, |_, y| 0.5 / y),
            Unary::Square => acc_unary::<W>(gx, gy, x, y, |x, _| 2.0 * x),
            // sign(x): 0 at ±0, NaN at NaN
            Unary::Abs => acc_unary::<W>(gx, gy, x, y, |x, _| {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    x * 0.0
                }
            }),
            Unary::Neg => acc_unary::<W>(gx, gy, x, y, |_, _| -1.0),
            Unary::Tanh => acc_unary::<W>(gx, gy, x, y, |_, y| 1.0 - y * y),
            Unary::Sigmoid => acc_unary::<W>(gx, gy, x, y, |_, y| y * (1.0 - y)),
            Unary::Relu => acc_unary::<W>(gx, gy, x, y, |x, _| if x > 0.0 { 1.0 } else { 0.0 }),
            // α·e^x, not `y + α`: that sum cancels for x below about −6 (100 % error below −17)
            Unary::Elu(a) => {
                acc_unary::<W>(
                    gx,
                    gy,
                    x,
                    y,
                    |x, _| {
                        if x > 0.0 { 1.0 } else { a * simd::exp(x) }
                    },
                )
            }
            Unary::LeakyRelu(s) => {
                acc_unary::<W>(gx, gy, x, y, |x, _| if x > 0.0 { 1.0 } else { s })
            }
            Unary::Softplus => {
                acc_unary::<W>(
                    gx,
                    gy,
                    x,
                    y,
                    |x, _| if x > 20.0 { 1.0 } else { simd::sigmoid(x) },
                )
            }
        },
    )
}

#[inline(always)]
fn bin_loop(
    out: &mut [f32],
    a: &[f32],
    b: &[f32],
    bc: Bcast,
    c: usize,
    f: impl Fn(f32, f32) -> f32,
) {
    match bc {
        Bcast::Same => {
            let (a, b) = (&a[..out.len()], &b[..out.len()]);
            for i in 0..out.len() {
                out[i] = f(a[i], b[i]);
            }
        }
        Bcast::Row => {
            let b = &b[..c];
            for (o, x) in out.chunks_exact_mut(c).zip(a.chunks_exact(c)) {
                for j in 0..c {
                    o[j] = f(x[j], b[j]);
                }
            }
        }
        Bcast::Col | Bcast::Scalar => {
            for (r, (o, x)) in out.chunks_exact_mut(c).zip(a.chunks_exact(c)).enumerate() {
                let y = if bc == Bcast::Col { b[r] } else { b[0] };
                for j in 0..c {
                    o[j] = f(x[j], y);
                }
            }
        }
    }
}

/// `out = a ∘ b` with `b` broadcast, vectorised.
fn bin_forward(op: Bin, bc: Bcast, a: &[f32], b: &[f32], out: &mut [f32], c: usize) {
    if out.is_empty() {
        return;
    }
    simd::dispatch(
        #[inline(always)]
        || match op {
            Bin::Add => bin_loop(out, a, b, bc, c, |x, y| x + y),
            Bin::Sub => bin_loop(out, a, b, bc, c, |x, y| x - y),
            Bin::Mul => bin_loop(out, a, b, bc, c, |x, y| x * y),
            Bin::Div => bin_loop(out, a, b, bc, c, |x, y| x / y),
            Bin::Min => bin_loop(
                out,
                a,
                b,
                bc,
                c,
                |x, y| if min_is_left(x, y) { x } else { y },
            ),
            Bin::Max => bin_loop(
                out,
                a,
                b,
                bc,
                c,
                |x, y| if max_is_left(x, y) { x } else { y },
            ),
        },
    )
}

#[derive(Clone, Copy, PartialEq)]
enum Side {
    Left,
    Right,
}

/// Accumulate `g · ∂f/∂(side)` into that operand's gradient (reduced over broadcast axes).
#[inline(always)]
fn bin_back_loop<const W: bool>(
    side: Side,
    bc: Bcast,
    a: &[f32],
    b: &[f32],
    g: &[f32],
    dst: &mut [f32],
    c: usize,
    d: impl Fn(f32, f32) -> f32,
) {
    let n = g.len();
    match (side, bc) {
        (Side::Left, Bcast::Same) | (Side::Right, Bcast::Same) => {
            let (a, b, dst) = (&a[..n], &b[..n], &mut dst[..n]);
            for i in 0..n {
                put::<W>(&mut dst[i], g[i] * d(a[i], b[i]));
            }
        }
        (Side::Left, Bcast::Row) => {
            let b = &b[..c];
            for ((dd, x), gg) in dst
                .chunks_exact_mut(c)
                .zip(a.chunks_exact(c))
                .zip(g.chunks_exact(c))
            {
                for j in 0..c {
                    put::<W>(&mut dd[j], gg[j] * d(x[j], b[j]));
                }
            }
        }
        (Side::Right, Bcast::Row) => {
            let (b, dst) = (&b[..c], &mut dst[..c]);
            for (x, gg) in a.chunks_exact(c).zip(g.chunks_exact(c)) {
                for j in 0..c {
                    dst[j] += gg[j] * d(x[j], b[j]);
                }
            }
        }
        (Side::Left, Bcast::Col | Bcast::Scalar) => {
            for (r, ((dd, x), gg)) in dst
                .chunks_exact_mut(c)
                .zip(a.chunks_exact(c))
                .zip(g.chunks_exact(c))
                .enumerate()
            {
                let y = if bc == Bcast::Col { b[r] } else { b[0] };
                for j in 0..c {
                    put::<W>(&mut dd[j], gg[j] * d(x[j], y));
                }
            }
        }
        (Side::Right, Bcast::Col | Bcast::Scalar) => {
            for (r, (x, gg)) in a.chunks_exact(c).zip(g.chunks_exact(c)).enumerate() {
                let bi = if bc == Bcast::Col { r } else { 0 };
                let y = b[bi];
                let mut s = 0.0;
                for j in 0..c {
                    s += gg[j] * d(x[j], y);
                }
                dst[bi] += s;
            }
        }
    }
}

/// Backward of a binary op for one operand, vectorised; `write` overwrites a fresh `dst`.
fn bin_backward(
    op: Bin,
    bc: Bcast,
    side: Side,
    a: &[f32],
    b: &[f32],
    g: &[f32],
    dst: &mut [f32],
    c: usize,
    write: bool,
) {
    if g.is_empty() {
        if write {
            dst.fill(0.0);
        }
        return;
    }
    // the operand's gradient is a reduction over broadcast axes: start it from zero
    let reduces = side == Side::Right && bc != Bcast::Same;
    if write && reduces {
        dst.fill(0.0);
    }
    if write && !reduces {
        bin_backward_w::<true>(op, bc, side, a, b, g, dst, c)
    } else {
        bin_backward_w::<false>(op, bc, side, a, b, g, dst, c)
    }
}

fn bin_backward_w<const W: bool>(
    op: Bin,
    bc: Bcast,
    side: Side,
    a: &[f32],
    b: &[f32],
    g: &[f32],
    dst: &mut [f32],
    c: usize,
) {
    let left = side == Side::Left;
    simd::dispatch(
        #[inline(always)]
        || match (op, left) {
            (Bin::Add, _) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |_, _| 1.0),
            (Bin::Sub, true) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |_, _| 1.0),
            (Bin::Sub, false) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |_, _| -1.0),
            (Bin::Mul, true) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |_, y| y),
            (Bin::Mul, false) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |x, _| x),
            (Bin::Div, true) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |_, y| 1.0 / y),
            (Bin::Div, false) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |x, y| -x / (y * y)),
            // the gradient goes to the operand the forward pass returned (ties: the left one)
            (Bin::Min, true) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |x, y| {
                if min_is_left(x, y) { 1.0 } else { 0.0 }
            }),
            (Bin::Min, false) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |x, y| {
                if min_is_left(x, y) { 0.0 } else { 1.0 }
            }),
            (Bin::Max, true) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |x, y| {
                if max_is_left(x, y) { 1.0 } else { 0.0 }
            }),
            (Bin::Max, false) => bin_back_loop::<W>(side, bc, a, b, g, dst, c, |x, y| {
                if max_is_left(x, y) { 0.0 } else { 1.0 }
            }),
        },
    )
}

/// The logistic function, stable for large |x|.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// Whether [`Graph::linear_act`] fuses `f`: those whose derivative is exact as a function of the output
/// `y = f(x)` (leaky ReLU needs a positive slope, so that `y > 0 ⇔ x > 0`), and ELU with a positive α,
/// whose derivative is computed from the pre-activation the node keeps ([`elu_keeps_input`]).
#[inline(always)]
fn fusable(f: Unary) -> bool {
    match f {
        Unary::Exp | Unary::Tanh | Unary::Sigmoid | Unary::Relu => true,
        Unary::Elu(a) => a > 0.0,
        Unary::LeakyRelu(s) => s > 0.0,
        _ => false,
    }
}

/// Whether a fused node of `f` keeps its pre-activation for the backward pass: ELU, whose derivative
/// α·e^x written through the output, `y + α`, cancels for x below about −6.
#[inline(always)]
fn elu_keeps_input(f: Unary) -> bool {
    matches!(f, Unary::Elu(_))
}

#[inline(always)]
fn bias_act_rows(out: &mut [f32], bias: Option<&[f32]>, n: usize, f: impl Fn(f32) -> f32) {
    match bias {
        Some(b) => {
            let b = &b[..n];
            for row in out.chunks_exact_mut(n) {
                for j in 0..n {
                    row[j] = f(row[j] + b[j]);
                }
            }
        }
        None => out.iter_mut().for_each(|v| *v = f(*v)),
    }
}

/// `pre = out + bias` and `out = f(pre)` row by row, in one vectorised pass.
#[inline(always)]
fn bias_act_rows_keep(
    out: &mut [f32],
    pre: &mut [f32],
    bias: Option<&[f32]>,
    n: usize,
    f: impl Fn(f32) -> f32,
) {
    let pre = &mut pre[..out.len()];
    match bias {
        Some(b) => {
            let b = &b[..n];
            for (row, z) in out.chunks_exact_mut(n).zip(pre.chunks_exact_mut(n)) {
                for j in 0..n {
                    z[j] = row[j] + b[j];
                    row[j] = f(z[j]);
                }
            }
        }
        None => {
            for (o, z) in out.iter_mut().zip(pre) {
                *z = *o;
                *o = f(*z);
            }
        }
    }
}

/// ELU's fused forward that also keeps the pre-activation in `pre` (for its backward pass).
fn bias_elu_forward_keep(a: f32, out: &mut [f32], pre: &mut [f32], bias: Option<&[f32]>, n: usize) {
    if out.is_empty() {
        return;
    }
    simd::dispatch(
        #[inline(always)]
        || {
            bias_act_rows_keep(out, pre, bias, n, |v| {
                if v > 0.0 { v } else { a * simd::expm1(v) }
            })
        },
    )
}

/// `out = f(out + bias)` row by row, in one vectorised pass (`f` one of [`fusable`]'s).
fn bias_act_forward(f: Unary, out: &mut [f32], bias: Option<&[f32]>, n: usize) {
    if out.is_empty() {
        return;
    }
    simd::dispatch(
        #[inline(always)]
        || match f {
            Unary::Exp => bias_act_rows(out, bias, n, simd::exp),
            Unary::Tanh => bias_act_rows(out, bias, n, simd::tanh),
            Unary::Sigmoid => bias_act_rows(out, bias, n, simd::sigmoid),
            Unary::Relu => bias_act_rows(out, bias, n, relu),
            Unary::Elu(a) => {
                bias_act_rows(
                    out,
                    bias,
                    n,
                    |v| {
                        if v > 0.0 { v } else { a * simd::expm1(v) }
                    },
                )
            }
            Unary::LeakyRelu(s) => bias_act_rows(out, bias, n, |v| if v > 0.0 { v } else { s * v }),
            _ => unreachable!("bias_act_forward: {f:?} is not fused"),
        },
    )
}

#[inline(always)]
fn act_back_rows(
    gz: &mut [f32],
    gy: &[f32],
    y: &[f32],
    gb: Option<&mut [f32]>,
    n: usize,
    d: impl Fn(f32) -> f32,
) {
    let len = gz.len();
    let (gy, y) = (&gy[..len], &y[..len]);
    match gb {
        // row by row, so that the bias sums read each row while it is still in L1
        Some(gb) => {
            let gb = &mut gb[..n];
            for ((z, g), v) in gz
                .chunks_exact_mut(n)
                .zip(gy.chunks_exact(n))
                .zip(y.chunks_exact(n))
            {
                for j in 0..n {
                    z[j] = g[j] * d(v[j]);
                    gb[j] += z[j];
                }
            }
        }
        None => {
            for i in 0..len {
                gz[i] = gy[i] * d(y[i]);
            }
        }
    }
}

/// `gz = gy · f'` and, when given, `gb += Σ_rows gz` (the bias gradient), vectorised. `y` is the
/// output, or for ELU ([`elu_keeps_input`]) the pre-activation.
fn act_backward(f: Unary, gy: &[f32], y: &[f32], gz: &mut [f32], gb: Option<&mut [f32]>, n: usize) {
    simd::dispatch(
        #[inline(always)]
        || match f {
            Unary::Exp => act_back_rows(gz, gy, y, gb, n, |y| y),
            Unary::Tanh => act_back_rows(gz, gy, y, gb, n, |y| 1.0 - y * y),
            Unary::Sigmoid => act_back_rows(gz, gy, y, gb, n, |y| y * (1.0 - y)),
            Unary::Relu => act_back_rows(gz, gy, y, gb, n, |y| if y > 0.0 { 1.0 } else { 0.0 }),
            // `y` holds the pre-activation here
            Unary::Elu(a) => act_back_rows(gz, gy, y, gb, n, |z| {
                if z > 0.0 { 1.0 } else { a * simd::exp(z) }
            }),
            Unary::LeakyRelu(s) => {
                act_back_rows(gz, gy, y, gb, n, |y| if y > 0.0 { 1.0 } else { s })
            }
            _ => unreachable!("act_backward: {f:?} is not fused"),
        },
    )
}

/// The input and weight gradients of `y = x · wᵀ (+ b)` given `gz = ∂L/∂y` (`[rows, n]`, `w: [n, k]`).
#[allow(clippy::too_many_arguments)]
fn linear_backward(
    nodes: &[Node],
    values: &[Vec<f32>],
    params: &ParamStore,
    ext: &[&[f32]],
    gbufs: &mut [Vec<f32>],
    fresh: &mut [bool],
    vars: &[Var],
    gz: &[f32],
    x: Var,
    w: Var,
    rows: usize,
    n: usize,
    k: usize,
    par: Par,
) {
    let val = |v: Var| node_value(nodes, values, params, ext, v);
    if nodes[x.i()].rg {
        if let Op::Concat { start, count } = nodes[x.i()].op {
            // Input of concatenated features: each part that needs a gradient gets its block of
            // `gz · w` directly (parts without one, e.g. observations, cost nothing), and the concat
            // node's own buffer is bypassed.
            let mut off = 0;
            for &p in &vars[start as usize..(start + count) as usize] {
                let c = nodes[p.i()].shape.cols();
                if nodes[p.i()].rg {
                    let acc = !std::mem::replace(&mut fresh[p.i()], false);
                    gemm_cols(&mut gbufs[p.i()], gz, val(w), rows, n, k, off, c, acc, par);
                }
                off += c;
            }
        } else {
            let acc = !std::mem::replace(&mut fresh[x.i()], false);
            gemm(
                &mut gbufs[x.i()],
                gz,
                val(w),
                rows,
                n,
                k,
                false,
                false,
                acc,
                par,
            );
        }
    }
    if nodes[w.i()].rg {
        let acc = !std::mem::replace(&mut fresh[w.i()], false);
        gemm(
            &mut gbufs[w.i()],
            gz,
            val(x),
            n,
            rows,
            k,
            true,
            false,
            acc,
            par,
        );
    }
}

/// `dst (+)= src`; `write` overwrites.
fn put_into(dst: &mut [f32], src: &[f32], write: bool) {
    if write {
        dst.copy_from_slice(src);
    } else {
        add_into(dst, src);
    }
}

fn add_into(dst: &mut [f32], src: &[f32]) {
    simd::dispatch(
        #[inline(always)]
        || {
            for (d, s) in dst.iter_mut().zip(src) {
                *d += s;
            }
        },
    )
}

impl<'t> Graph<'t> {
    /// Set the parallelism of matrix products (default [`Par::Seq`]).
    pub fn set_par(&mut self, par: Par) {
        self.par = par;
    }

    /// Whether this pass records for backward.
    pub fn is_recording(&self) -> bool {
        self.record
    }

    /// The parameter store this pass reads.
    pub fn params(&self) -> &'t ParamStore {
        self.params
    }

    fn alloc(&mut self, op: Op, shape: Shape, rg: bool) -> (Var, Vec<f32>) {
        let t = &mut *self.tape;
        let i = t.len;
        t.len += 1;
        let node = Node {
            op,
            shape,
            rg: rg && self.record,
        };
        if i < t.nodes.len() {
            t.nodes[i] = node;
        } else {
            t.nodes.push(node);
            t.values.push(Vec::new());
            t.grads.push(Vec::new());
            t.pre.push(Vec::new());
        }
        let mut buf = std::mem::take(&mut t.values[i]);
        let n = if matches!(op, Op::Param(_) | Op::Copy { .. } | Op::Borrowed(_)) {
            0
        } else {
            shape.numel()
        };
        if buf.capacity() < n {
            t.grows += 1;
        }
        buf.resize(n, 0.0);
        (Var(i as u32), buf)
    }

    fn put(&mut self, v: Var, buf: Vec<f32>) -> Var {
        self.tape.values[v.i()] = buf;
        v
    }

    fn node(&self, v: Var) -> Node {
        self.tape.nodes[v.i()]
    }

    /// The shape of a node.
    pub fn shape(&self, v: Var) -> Shape {
        self.node(v).shape
    }

    /// The value of a node, row-major.
    pub fn value(&self, v: Var) -> &[f32] {
        node_value(
            &self.tape.nodes,
            &self.tape.values,
            self.params,
            &self.borrowed,
            v,
        )
    }

    /// The value of a single-element node.
    ///
    /// # Panics
    /// If the node has more than one element.
    #[track_caller]
    pub fn scalar(&self, v: Var) -> f32 {
        let s = self.shape(v);
        assert_eq!(s.numel(), 1, "Graph::scalar: node has shape {s:?}");
        self.value(v)[0]
    }

    /// A copy of a node's value.
    pub fn tensor(&self, v: Var) -> Tensor {
        Tensor::from_slice(self.value(v), self.shape(v))
    }

    fn rg(&self, v: Var) -> bool {
        self.tape.nodes[v.i()].rg
    }

    // ----- leaves -------------------------------------------------------------------------------

    /// A constant input (no gradient), copied into a reused buffer.
    pub fn input(&mut self, t: &Tensor) -> Var {
        self.input_slice(t.data(), t.shape())
    }

    /// A constant input from a slice (no gradient), copied into a reused buffer.
    ///
    /// # Panics
    /// If `data.len()` does not match `shape`.
    #[track_caller]
    pub fn input_slice(&mut self, data: &[f32], shape: impl Into<Shape>) -> Var {
        let shape = shape.into();
        assert_eq!(
            data.len(),
            shape.numel(),
            "Graph::input: {} values for shape {shape:?}",
            data.len()
        );
        let (v, mut buf) = self.alloc(Op::Input, shape, false);
        buf.copy_from_slice(data);
        self.put(v, buf)
    }

    /// A constant input read in place from `data` for the duration of the pass (no copy: e.g. a
    /// minibatch's observations). The first [`MAX_BORROWED_INPUTS`] of a pass are borrowed, later
    /// ones are copied as [`Graph::input_slice`] does; either way the values are the same.
    ///
    /// # Panics
    /// If `data.len()` does not match `shape`.
    #[track_caller]
    pub fn input_ref(&mut self, data: &'t [f32], shape: impl Into<Shape>) -> Var {
        if self.n_borrowed == MAX_BORROWED_INPUTS {
            return self.input_slice(data, shape);
        }
        let shape = shape.into();
        assert_eq!(
            data.len(),
            shape.numel(),
            "Graph::input_ref: {} values for shape {shape:?}",
            data.len()
        );
        let slot = self.n_borrowed;
        self.borrowed[slot] = data;
        self.n_borrowed += 1;
        let (v, buf) = self.alloc(Op::Borrowed(slot as u32), shape, false);
        self.put(v, buf)
    }

    /// A constant whose buffer is filled by `fill` (e.g. a dropout mask), without a temporary.
    pub fn constant_with(&mut self, shape: impl Into<Shape>, fill: impl FnOnce(&mut [f32])) -> Var {
        let (v, mut buf) = self.alloc(Op::Input, shape.into(), false);
        fill(&mut buf);
        self.put(v, buf)
    }

    /// A differentiable input: after [`Graph::backward`], [`Graph::grad`] returns its gradient.
    pub fn leaf(&mut self, t: &Tensor) -> Var {
        let (v, mut buf) = self.alloc(Op::Input, t.shape(), true);
        buf.copy_from_slice(t.data());
        self.put(v, buf)
    }

    /// A parameter, read in place from the store (no copy). Its gradient goes to [`Grads`].
    pub fn param(&mut self, id: ParamId) -> Var {
        let shape = self.params.get(id).shape();
        let (v, buf) = self.alloc(Op::Param(id), shape, true);
        self.put(v, buf)
    }

    /// A parameter used as a constant: no gradient flows into it (a frozen sub-network).
    pub fn param_frozen(&mut self, id: ParamId) -> Var {
        let shape = self.params.get(id).shape();
        let (v, buf) = self.alloc(Op::Param(id), shape, false);
        self.put(v, buf)
    }

    // ----- products -----------------------------------------------------------------------------

    /// Matrix product `op(a) · op(b)` of 2-D views, where `op` transposes when the flag is set.
    ///
    /// `a: [m, k]` (or `[k, m]` with `ta`), `b: [k, n]` (or `[n, k]` with `tb`) → `[m, n]`.
    ///
    /// # Panics
    /// If the inner dimensions differ.
    #[track_caller]
    pub fn matmul_t(&mut self, a: Var, b: Var, ta: bool, tb: bool) -> Var {
        let (sa, sb) = (self.shape(a), self.shape(b));
        let (m, k) = if ta {
            (sa.cols(), sa.rows())
        } else {
            (sa.rows(), sa.cols())
        };
        let (k2, n) = if tb {
            (sb.cols(), sb.rows())
        } else {
            (sb.rows(), sb.cols())
        };
        assert_eq!(
            k, k2,
            "matmul: inner dimensions differ: {sa:?} (ta={ta}) x {sb:?} (tb={tb})"
        );
        let rg = self.rg(a) || self.rg(b);
        let (v, mut buf) = self.alloc(Op::MatMul { a, b, ta, tb }, Shape::new(&[m, n]), rg);
        gemm(
            &mut buf,
            self.value(a),
            self.value(b),
            m,
            k,
            n,
            ta,
            tb,
            false,
            self.par,
        );
        self.put(v, buf)
    }

    /// Matrix product `a · b` of 2-D views: `[m, k] x [k, n] → [m, n]`.
    ///
    /// # Panics
    /// If the inner dimensions differ.
    #[track_caller]
    pub fn matmul(&mut self, a: Var, b: Var) -> Var {
        self.matmul_t(a, b, false, false)
    }

    /// Affine map `x · wᵀ + b` with PyTorch's weight layout.
    ///
    /// `x: [..., in]`, `w: [out, in]`, `b: [out]` → `[..., out]`.
    ///
    /// # Panics
    /// If `x`'s last axis is not `in` or `b` is not `[out]`.
    #[track_caller]
    pub fn linear(&mut self, x: Var, w: Var, b: Option<Var>) -> Var {
        let (v, mut buf, n) = self.affine("linear", x, w, b, |x, w, b| Op::Linear { x, w, b });
        if let Some(b) = b {
            let bias = self.value(b);
            for row in buf.chunks_exact_mut(n) {
                add_into(row, bias);
            }
        }
        self.put(v, buf)
    }

    /// The node of an affine map and its `x · wᵀ` product (bias not yet added), after checking the
    /// shapes as [`Graph::linear`] documents; `n` is the output width.
    #[track_caller]
    fn affine(
        &mut self,
        name: &str,
        x: Var,
        w: Var,
        b: Option<Var>,
        op: impl FnOnce(Var, Var, Option<Var>) -> Op,
    ) -> (Var, Vec<f32>, usize) {
        let (sx, sw) = (self.shape(x), self.shape(w));
        assert!(
            sw.rank() == 2 && sx.cols() == sw.dims()[1],
            "{name}: input {sx:?} does not fit weight {sw:?} ([out, in])"
        );
        let (rows, k, n) = (sx.rows(), sw.dims()[1], sw.dims()[0]);
        if let Some(b) = b {
            let sb = self.shape(b);
            assert_eq!(
                sb.numel(),
                n,
                "{name}: bias {sb:?} does not fit weight {sw:?}"
            );
        }
        let rg = self.rg(x) || self.rg(w) || b.is_some_and(|b| self.rg(b));
        let (v, mut buf) = self.alloc(op(x, w, b), sx.with_cols(n), rg);
        gemm(
            &mut buf,
            self.value(x),
            self.value(w),
            rows,
            k,
            n,
            false,
            true,
            false,
            self.par,
        );
        (v, buf, n)
    }

    /// An affine map followed by an elementwise function, `f(x · wᵀ + b)`, as one node: the bias add
    /// and `f` run in one pass over the product, and the backward pass needs no pre-activation buffer
    /// (except ELU's, which a recording pass writes in that same pass: its derivative α·eˣ written
    /// through the output, `y + α`, would cancel for x below about −6). Shapes as [`Graph::linear`].
    /// Functions whose derivative is not a function of their output (e.g. `Exp` is, `Abs` is not) fall
    /// back to [`Graph::linear`] then [`Graph::unary`]; the values and gradients are the same either way.
    ///
    /// # Panics
    /// As [`Graph::linear`].
    #[track_caller]
    pub fn linear_act(&mut self, x: Var, w: Var, b: Option<Var>, f: Unary) -> Var {
        if !fusable(f) {
            let y = self.linear(x, w, b);
            return self.unary(y, f);
        }
        let (v, mut buf, n) = self.affine("linear_act", x, w, b, |x, w, b| Op::LinearAct {
            x,
            w,
            b,
            f,
        });
        match f {
            // a recording ELU node keeps its pre-activation for the backward pass
            Unary::Elu(a) if self.rg(v) => {
                let mut pre = std::mem::take(&mut self.tape.pre[v.i()]);
                if pre.capacity() < buf.len() {
                    self.tape.grows += 1;
                }
                pre.resize(buf.len(), 0.0);
                let bias = b.map(|b| self.value(b));
                bias_elu_forward_keep(a, &mut buf, &mut pre, bias, n);
                self.tape.pre[v.i()] = pre;
            }
            _ => {
                let bias = b.map(|b| self.value(b));
                bias_act_forward(f, &mut buf, bias, n);
            }
        }
        self.put(v, buf)
    }

    /// K affine maps at once, one per ensemble member: `y[k] = x[k] · w[k]ᵀ + b[k]`.
    ///
    /// `x: [K, B, in]` (or `[B, in]`, shared by all members), `w: [K, out, in]`, `b: [K, out]` →
    /// `[K, B, out]`.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn ensemble_linear(&mut self, x: Var, w: Var, b: Option<Var>) -> Var {
        let (sx, sw) = (self.shape(x), self.shape(w));
        assert_eq!(
            sw.rank(),
            3,
            "ensemble_linear: weight {sw:?} is not [K, out, in]"
        );
        let (kk, n, k) = (sw.dims()[0], sw.dims()[1], sw.dims()[2]);
        let shared = sx.rank() == 2;
        assert!(
            (shared && sx.dims()[1] == k)
                || (sx.rank() == 3 && sx.dims()[0] == kk && sx.dims()[2] == k),
            "ensemble_linear: input {sx:?} does not fit weight {sw:?} (want [{kk}, B, {k}] or [B, {k}])"
        );
        let bsz = if shared { sx.dims()[0] } else { sx.dims()[1] };
        if let Some(b) = b {
            let sb = self.shape(b);
            assert_eq!(
                sb.numel(),
                kk * n,
                "ensemble_linear: bias {sb:?} does not fit [{kk}, {n}]"
            );
        }
        let rg = self.rg(x) || self.rg(w) || b.is_some_and(|b| self.rg(b));
        let (v, mut buf) = self.alloc(
            Op::EnsLinear { x, w, b, shared },
            Shape::new(&[kk, bsz, n]),
            rg,
        );
        let xv = self.value(x);
        let wv = self.value(w);
        for m in 0..kk {
            let xm = if shared {
                xv
            } else {
                &xv[m * bsz * k..(m + 1) * bsz * k]
            };
            let out = &mut buf[m * bsz * n..(m + 1) * bsz * n];
            gemm(
                out,
                xm,
                &wv[m * n * k..(m + 1) * n * k],
                bsz,
                k,
                n,
                false,
                true,
                false,
                self.par,
            );
            if let Some(b) = b {
                let bias = &self.value(b)[m * n..(m + 1) * n];
                for row in out.chunks_exact_mut(n) {
                    add_into(row, bias);
                }
            }
        }
        self.put(v, buf)
    }

    // ----- elementwise --------------------------------------------------------------------------

    #[track_caller]
    fn binary(&mut self, name: &str, a: Var, b: Var, op: Bin) -> Var {
        let (sa, sb) = (self.shape(a), self.shape(b));
        let bc = bcast_of(name, sa, sb);
        let rg = self.rg(a) || self.rg(b);
        let (v, mut buf) = self.alloc(Op::Bin { a, b, op, bc }, sa, rg);
        bin_forward(op, bc, self.value(a), self.value(b), &mut buf, sa.cols());
        self.put(v, buf)
    }

    /// `a + b`; `b` may be `a`'s shape, a row `[1, cols]`, a column `[rows, 1]` or a scalar.
    ///
    /// # Panics
    /// If the shapes do not broadcast.
    #[track_caller]
    pub fn add(&mut self, a: Var, b: Var) -> Var {
        self.binary("add", a, b, Bin::Add)
    }

    /// `a - b`, broadcasting `b` as in [`Graph::add`].
    ///
    /// # Panics
    /// If the shapes do not broadcast.
    #[track_caller]
    pub fn sub(&mut self, a: Var, b: Var) -> Var {
        self.binary("sub", a, b, Bin::Sub)
    }

    /// `a ⊙ b`, broadcasting `b` as in [`Graph::add`].
    ///
    /// # Panics
    /// If the shapes do not broadcast.
    #[track_caller]
    pub fn mul(&mut self, a: Var, b: Var) -> Var {
        self.binary("mul", a, b, Bin::Mul)
    }

    /// `a / b`, broadcasting `b` as in [`Graph::add`].
    ///
    /// # Panics
    /// If the shapes do not broadcast.
    #[track_caller]
    pub fn div(&mut self, a: Var, b: Var) -> Var {
        self.binary("div", a, b, Bin::Div)
    }

    /// Elementwise minimum (PPO's clipped surrogate), broadcasting `b` as in [`Graph::add`]. On ties
    /// the gradient goes to `a`.
    ///
    /// # Panics
    /// If the shapes do not broadcast.
    #[track_caller]
    pub fn minimum(&mut self, a: Var, b: Var) -> Var {
        self.binary("minimum", a, b, Bin::Min)
    }

    /// Elementwise maximum, broadcasting `b` as in [`Graph::add`]. On ties the gradient goes to `a`.
    ///
    /// # Panics
    /// If the shapes do not broadcast.
    #[track_caller]
    pub fn maximum(&mut self, a: Var, b: Var) -> Var {
        self.binary("maximum", a, b, Bin::Max)
    }

    fn scalar_op(&mut self, a: Var, op: ScalarOp) -> Var {
        let sa = self.shape(a);
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::Scalar { a, op }, sa, rg);
        let av = self.value(a);
        match op {
            ScalarOp::Add(c) => buf.iter_mut().zip(av).for_each(|(o, &x)| *o = x + c),
            ScalarOp::Mul(c) => buf.iter_mut().zip(av).for_each(|(o, &x)| *o = x * c),
            ScalarOp::Pow(p) => buf.iter_mut().zip(av).for_each(|(o, &x)| *o = x.powf(p)),
        }
        self.put(v, buf)
    }

    /// `a + c`.
    pub fn add_scalar(&mut self, a: Var, c: f32) -> Var {
        self.scalar_op(a, ScalarOp::Add(c))
    }

    /// `a · c`.
    pub fn mul_scalar(&mut self, a: Var, c: f32) -> Var {
        self.scalar_op(a, ScalarOp::Mul(c))
    }

    /// `c - a`.
    pub fn rsub_scalar(&mut self, c: f32, a: Var) -> Var {
        let n = self.neg(a);
        self.add_scalar(n, c)
    }

    /// `a^p` elementwise.
    pub fn pow(&mut self, a: Var, p: f32) -> Var {
        self.scalar_op(a, ScalarOp::Pow(p))
    }

    /// An elementwise function.
    pub fn unary(&mut self, a: Var, f: Unary) -> Var {
        let sa = self.shape(a);
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::Unary { a, f }, sa, rg);
        unary_forward(f, self.value(a), &mut buf);
        self.put(v, buf)
    }

    /// `e^a`.
    pub fn exp(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Exp)
    }
    /// `ln a`.
    pub fn log(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Log)
    }
    /// `√a`.
    pub fn sqrt(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Sqrt)
    }
    /// `a²`.
    pub fn square(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Square)
    }
    /// `|a|`.
    pub fn abs(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Abs)
    }
    /// `-a`.
    pub fn neg(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Neg)
    }
    /// `tanh a`.
    pub fn tanh(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Tanh)
    }
    /// `σ(a)`.
    pub fn sigmoid(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Sigmoid)
    }
    /// `max(a, 0)`.
    pub fn relu(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Relu)
    }
    /// ELU with `α = 1` (PyTorch's default).
    pub fn elu(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Elu(1.0))
    }
    /// Leaky ReLU with the given negative slope.
    pub fn leaky_relu(&mut self, a: Var, slope: f32) -> Var {
        self.unary(a, Unary::LeakyRelu(slope))
    }
    /// `ln(1 + e^a)`.
    pub fn softplus(&mut self, a: Var) -> Var {
        self.unary(a, Unary::Softplus)
    }

    /// Clamp to `[lo, hi]`, as PyTorch's `clamp`: `min(max(a, lo), hi)`, so `lo > hi` gives `hi`
    /// everywhere, and NaN in `a`, `lo` or `hi` gives NaN. The gradient passes where `lo ≤ a ≤ hi`,
    /// bounds included (PyTorch's `clamp_backward`: `where(self >= min & self <= max, grad, 0)`), and
    /// is zero outside, at NaN and everywhere when `lo > hi`.
    pub fn clamp(&mut self, a: Var, lo: f32, hi: f32) -> Var {
        let sa = self.shape(a);
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::Clamp { a, lo, hi }, sa, rg);
        let av = self.value(a);
        if lo.is_nan() || hi.is_nan() {
            buf.fill(f32::NAN);
        } else {
            simd::dispatch(
                #[inline(always)]
                || {
                    for (o, &x) in buf.iter_mut().zip(av) {
                        // `f32::clamp` panics when lo > hi; max/min vectorise and NaN is put back
                        #[allow(clippy::manual_clamp)]
                        let c = x.max(lo).min(hi);
                        *o = if x.is_nan() { x } else { c };
                    }
                },
            );
        }
        self.put(v, buf)
    }

    // ----- reductions ---------------------------------------------------------------------------

    fn reduce(&mut self, a: Var, axis: Axis, mean: bool) -> Var {
        let sa = self.shape(a);
        let (r, c) = (sa.rows(), sa.cols());
        let (shape, count) = match axis {
            Axis::All => (Shape::new(&[]), sa.numel()),
            Axis::Rows => (Shape::new(&[1, c]), r),
            Axis::Cols => (sa.with_cols(1), c),
        };
        let scale = if mean { 1.0 / count.max(1) as f32 } else { 1.0 };
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::Sum { a, axis, scale }, shape, rg);
        let av = self.value(a);
        match axis {
            Axis::All => {
                let s: f64 = av.iter().map(|&x| x as f64).sum();
                buf[0] = s as f32 * scale;
            }
            Axis::Rows => {
                buf.fill(0.0);
                for row in av.chunks_exact(c) {
                    add_into(&mut buf, row);
                }
                buf.iter_mut().for_each(|x| *x *= scale);
            }
            Axis::Cols => {
                for (o, row) in buf.iter_mut().zip(av.chunks_exact(c.max(1))) {
                    *o = row.iter().sum::<f32>() * scale;
                }
            }
        }
        self.put(v, buf)
    }

    /// Sum of all elements → scalar (accumulated in f64).
    pub fn sum(&mut self, a: Var) -> Var {
        self.reduce(a, Axis::All, false)
    }

    /// Mean of all elements → scalar (accumulated in f64).
    pub fn mean(&mut self, a: Var) -> Var {
        self.reduce(a, Axis::All, true)
    }

    /// Sum along an axis of the 2-D view: `axis = 0` sums over rows (`[r, c] → [1, c]`), `axis = 1`
    /// over the last axis (`[..., c] → [..., 1]`).
    ///
    /// # Panics
    /// If `axis > 1`.
    #[track_caller]
    pub fn sum_axis(&mut self, a: Var, axis: usize) -> Var {
        let ax = match axis {
            0 => Axis::Rows,
            1 => Axis::Cols,
            _ => panic!("sum_axis: axis {axis} of the 2-D view must be 0 or 1"),
        };
        self.reduce(a, ax, false)
    }

    /// Mean along an axis of the 2-D view, as [`Graph::sum_axis`].
    ///
    /// # Panics
    /// If `axis > 1`.
    #[track_caller]
    pub fn mean_axis(&mut self, a: Var, axis: usize) -> Var {
        let ax = match axis {
            0 => Axis::Rows,
            1 => Axis::Cols,
            _ => panic!("mean_axis: axis {axis} of the 2-D view must be 0 or 1"),
        };
        self.reduce(a, ax, true)
    }

    // ----- structure ----------------------------------------------------------------------------

    /// Concatenate along the last axis. All parts must have the same leading shape.
    ///
    /// # Panics
    /// If `parts` is empty or the leading shapes differ.
    #[track_caller]
    pub fn concat(&mut self, parts: &[Var]) -> Var {
        assert!(!parts.is_empty(), "concat: no parts");
        let s0 = self.shape(parts[0]);
        let r = s0.rows();
        let mut cols = 0;
        for &p in parts {
            let s = self.shape(p);
            assert!(
                s.rows() == r
                    && s.rank() == s0.rank()
                    && s.dims()[..s.rank().saturating_sub(1)]
                        == s0.dims()[..s0.rank().saturating_sub(1)],
                "concat: part {s:?} does not match leading shape of {s0:?}"
            );
            cols += s.cols();
        }
        let start = self.tape.vars.len() as u32;
        self.tape.vars.extend_from_slice(parts);
        let rg = parts.iter().any(|&p| self.rg(p));
        let (v, mut buf) = self.alloc(
            Op::Concat {
                start,
                count: parts.len() as u32,
            },
            s0.with_cols(cols),
            rg,
        );
        let mut off = 0;
        for &p in parts {
            let c = self.shape(p).cols();
            let pv = self.value(p);
            for i in 0..r {
                buf[i * cols + off..i * cols + off + c].copy_from_slice(&pv[i * c..(i + 1) * c]);
            }
            off += c;
        }
        self.put(v, buf)
    }

    /// Columns `start..start + len` of the last axis.
    ///
    /// # Panics
    /// If the range is out of bounds.
    #[track_caller]
    pub fn slice(&mut self, a: Var, start: usize, len: usize) -> Var {
        let sa = self.shape(a);
        let (r, c) = (sa.rows(), sa.cols());
        assert!(
            start + len <= c,
            "slice: columns {start}..{} of shape {sa:?}",
            start + len
        );
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::Slice { a, start }, sa.with_cols(len), rg);
        let av = self.value(a);
        for i in 0..r {
            buf[i * len..(i + 1) * len].copy_from_slice(&av[i * c + start..i * c + start + len]);
        }
        self.put(v, buf)
    }

    /// Rows `start..start + n` of the 2-D view → `[n, cols]`.
    ///
    /// # Panics
    /// If the range is out of bounds.
    #[track_caller]
    pub fn slice_rows(&mut self, a: Var, start: usize, n: usize) -> Var {
        let sa = self.shape(a);
        let (r, c) = (sa.rows(), sa.cols());
        assert!(
            start + n <= r,
            "slice_rows: rows {start}..{} of shape {sa:?}",
            start + n
        );
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::SliceRows { a, start }, Shape::new(&[n, c]), rg);
        buf.copy_from_slice(&self.value(a)[start * c..(start + n) * c]);
        self.put(v, buf)
    }

    /// Stack 2-D views on top of each other (concatenate along rows) → `[Σ rows, cols]`.
    ///
    /// # Panics
    /// If `parts` is empty or the column counts differ.
    #[track_caller]
    pub fn concat_rows(&mut self, parts: &[Var]) -> Var {
        assert!(!parts.is_empty(), "concat_rows: no parts");
        let c = self.shape(parts[0]).cols();
        let mut rows = 0;
        for &p in parts {
            let s = self.shape(p);
            assert_eq!(
                s.cols(),
                c,
                "concat_rows: part {s:?} does not have {c} columns"
            );
            rows += s.rows();
        }
        let start = self.tape.vars.len() as u32;
        self.tape.vars.extend_from_slice(parts);
        let rg = parts.iter().any(|&p| self.rg(p));
        let (v, mut buf) = self.alloc(
            Op::ConcatRows {
                start,
                count: parts.len() as u32,
            },
            Shape::new(&[rows, c]),
            rg,
        );
        let mut off = 0;
        for &p in parts {
            let pv = self.value(p);
            buf[off..off + pv.len()].copy_from_slice(pv);
            off += pv.len();
        }
        self.put(v, buf)
    }

    /// The same values under a new shape (no copy: the node reads its operand's buffer).
    ///
    /// # Panics
    /// If the element counts differ.
    #[track_caller]
    pub fn reshape(&mut self, a: Var, shape: impl Into<Shape>) -> Var {
        let shape = shape.into();
        let sa = self.shape(a);
        assert_eq!(
            sa.numel(),
            shape.numel(),
            "reshape: {sa:?} -> {shape:?} changes the element count"
        );
        let rg = self.rg(a);
        let (v, buf) = self.alloc(Op::Copy { a }, shape, rg);
        self.put(v, buf)
    }

    /// Rows of the 2-D view picked by `indices` (repeats allowed) → `[indices.len(), cols]`.
    ///
    /// # Panics
    /// If an index is out of bounds.
    #[track_caller]
    pub fn gather_rows(&mut self, a: Var, indices: &[usize]) -> Var {
        let sa = self.shape(a);
        let (r, c) = (sa.rows(), sa.cols());
        if let Some(&bad) = indices.iter().find(|&&i| i >= r) {
            panic!("gather_rows: index {bad} out of bounds for {r} rows of {sa:?}");
        }
        let start = self.tape.idx.len() as u32;
        self.tape.idx.extend_from_slice(indices);
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(Op::Gather { a, start }, Shape::new(&[indices.len(), c]), rg);
        let av = self.value(a);
        for (o, &i) in buf.chunks_exact_mut(c.max(1)).zip(indices) {
            o.copy_from_slice(&av[i * c..(i + 1) * c]);
        }
        self.put(v, buf)
    }

    /// `gather_rows(a, indices) ⊙ m` in one sweep, for a constant `m` of the gathered shape (no
    /// gradient flows into `m`): the tiling and masking of MC-dropout passes without the
    /// intermediate copy. Shapes as [`Graph::gather_rows`].
    ///
    /// # Panics
    /// If an index is out of bounds, `m` needs a gradient, or `m` does not hold `indices.len()`
    /// rows of `a`'s width.
    #[track_caller]
    pub fn gather_rows_mul(&mut self, a: Var, indices: &[usize], m: Var) -> Var {
        let sa = self.shape(a);
        let (r, c) = (sa.rows(), sa.cols());
        if let Some(&bad) = indices.iter().find(|&&i| i >= r) {
            panic!("gather_rows_mul: index {bad} out of bounds for {r} rows of {sa:?}");
        }
        let sm = self.shape(m);
        assert!(
            sm.numel() == indices.len() * c,
            "gather_rows_mul: multiplier {sm:?} for {} rows × {c}",
            indices.len()
        );
        assert!(
            !self.rg(m),
            "gather_rows_mul: the multiplier must be a constant (no gradient)"
        );
        let start = self.tape.idx.len() as u32;
        self.tape.idx.extend_from_slice(indices);
        let rg = self.rg(a);
        let (v, mut buf) = self.alloc(
            Op::GatherMul { a, m, start },
            Shape::new(&[indices.len(), c]),
            rg,
        );
        let (av, mv) = (self.value(a), self.value(m));
        for ((o, mr), &i) in buf
            .chunks_exact_mut(c.max(1))
            .zip(mv.chunks_exact(c.max(1)))
            .zip(indices)
        {
            for ((o, &x), &k) in o.iter_mut().zip(&av[i * c..(i + 1) * c]).zip(mr) {
                *o = x * k;
            }
        }
        self.put(v, buf)
    }

    /// The same value with no gradient flowing back (`detach`).
    pub fn stop_gradient(&mut self, a: Var) -> Var {
        let sa = self.shape(a);
        let (v, mut buf) = self.alloc(Op::StopGrad, sa, false);
        buf.copy_from_slice(self.value(a));
        self.put(v, buf)
    }

    // ----- backward -----------------------------------------------------------------------------

    /// Back-propagate from a scalar `loss`, adding parameter gradients into `grads` (which must match
    /// the store; see [`Grads::reset`]). Gradients of [`Graph::leaf`] nodes are then in
    /// [`Graph::grad`].
    ///
    /// # Panics
    /// If the pass is not recording, `loss` is not a single element, or `grads` does not match the
    /// store.
    #[track_caller]
    pub fn backward(&mut self, loss: Var, grads: &mut Grads) {
        assert!(
            self.record,
            "backward: this pass was started with Tape::no_grad"
        );
        let sl = self.shape(loss);
        assert_eq!(
            sl.numel(),
            1,
            "backward: loss has shape {sl:?}, expected one element"
        );
        assert_eq!(
            grads.len(),
            self.params.len(),
            "backward: grads do not match the parameter store"
        );
        let par = self.par;
        let params = self.params;
        let ext = &self.borrowed[..];
        let Tape {
            nodes,
            values,
            grads: gbufs,
            fresh,
            scratch,
            pre,
            vars,
            idx,
            ..
        } = &mut *self.tape;
        let last = loss.i();
        fresh.clear();
        fresh.resize(last + 1, true);
        for i in 0..=last {
            if nodes[i].rg {
                let g = &mut gbufs[i];
                let n = nodes[i].shape.numel();
                if g.len() != n {
                    g.clear();
                    g.resize(n, 0.0);
                }
            }
        }
        if !nodes[last].rg {
            return;
        }
        gbufs[last][0] = 1.0;
        fresh[last] = false;
        let val = |v: Var| node_value(nodes, values, params, ext, v);
        // Whether `v`'s gradient is still unwritten (then this contribution overwrites it); marks it
        // written.
        let first = |fresh: &mut Vec<bool>, v: Var| std::mem::replace(&mut fresh[v.i()], false);
        for i in (0..=last).rev() {
            let node = nodes[i];
            if !node.rg {
                continue;
            }
            if fresh[i] {
                // nothing flowed into this node: its gradient is zero and so are its contributions
                gbufs[i].fill(0.0);
                fresh[i] = false;
                continue;
            }
            let gout = std::mem::take(&mut gbufs[i]);
            let y = &values[i];
            match node.op {
                Op::Input | Op::Borrowed(_) => {}
                Op::Param(id) => add_into(grads.get_mut(id).data_mut(), &gout),
                Op::MatMul { a, b, ta, tb } => {
                    let (sa, sb) = (nodes[a.i()].shape, nodes[b.i()].shape);
                    let (m, k) = if ta {
                        (sa.cols(), sa.rows())
                    } else {
                        (sa.rows(), sa.cols())
                    };
                    let n = if tb { sb.rows() } else { sb.cols() };
                    if nodes[a.i()].rg {
                        let acc = !first(fresh, a);
                        let ga = &mut gbufs[a.i()];
                        if ta {
                            gemm(ga, val(b), &gout, k, n, m, tb, true, acc, par);
                        } else {
                            gemm(ga, &gout, val(b), m, n, k, false, !tb, acc, par);
                        }
                    }
                    if nodes[b.i()].rg {
                        let acc = !first(fresh, b);
                        let gb = &mut gbufs[b.i()];
                        if tb {
                            gemm(gb, &gout, val(a), n, m, k, true, ta, acc, par);
                        } else {
                            gemm(gb, val(a), &gout, k, m, n, !ta, false, acc, par);
                        }
                    }
                }
                Op::Linear { x, w, b } => {
                    let sw = nodes[w.i()].shape;
                    let (n, k) = (sw.dims()[0], sw.dims()[1]);
                    let rows = node.shape.rows();
                    let gb = match b.filter(|b| nodes[b.i()].rg) {
                        Some(b) => {
                            let gb = &mut gbufs[b.i()];
                            if first(fresh, b) {
                                gb.fill(0.0);
                            }
                            Some(std::mem::take(gb))
                        }
                        None => None,
                    };
                    if let (Some(b), Some(mut gbv)) = (b, gb) {
                        for row in gout.chunks_exact(n) {
                            add_into(&mut gbv, row);
                        }
                        gbufs[b.i()] = gbv;
                    }
                    linear_backward(
                        nodes, values, params, ext, gbufs, fresh, vars, &gout, x, w, rows, n, k,
                        par,
                    );
                }
                Op::LinearAct { x, w, b, f } => {
                    let sw = nodes[w.i()].shape;
                    let (n, k) = (sw.dims()[0], sw.dims()[1]);
                    let rows = node.shape.rows();
                    // grow only (a shrinking resize followed by a growing one would zero-fill)
                    if scratch.len() < gout.len() {
                        scratch.resize(gout.len(), 0.0);
                    }
                    let mut gz = std::mem::take(scratch);
                    let gzs = &mut gz[..gout.len()];
                    // ELU's derivative is computed from the kept pre-activation
                    let y = if elu_keeps_input(f) { &pre[i][..] } else { y };
                    match b.filter(|b| nodes[b.i()].rg) {
                        Some(b) => {
                            let mut gb = std::mem::take(&mut gbufs[b.i()]);
                            if first(fresh, b) {
                                gb.fill(0.0);
                            }
                            act_backward(f, &gout, y, gzs, Some(&mut gb), n);
                            gbufs[b.i()] = gb;
                        }
                        None => act_backward(f, &gout, y, gzs, None, n),
                    }
                    linear_backward(
                        nodes, values, params, ext, gbufs, fresh, vars, gzs, x, w, rows, n, k, par,
                    );
                    *scratch = gz;
                }
                Op::EnsLinear { x, w, b, shared } => {
                    let sw = nodes[w.i()].shape;
                    let (kk, n, k) = (sw.dims()[0], sw.dims()[1], sw.dims()[2]);
                    let bsz = node.shape.dims()[1];
                    let first_x = nodes[x.i()].rg && first(fresh, x);
                    let first_w = nodes[w.i()].rg && first(fresh, w);
                    let bias = b.filter(|b| nodes[b.i()].rg);
                    if let Some(b) = bias
                        && first(fresh, b)
                    {
                        gbufs[b.i()].fill(0.0);
                    }
                    for m in 0..kk {
                        let go = &gout[m * bsz * n..(m + 1) * bsz * n];
                        if nodes[x.i()].rg {
                            let gx = &mut gbufs[x.i()];
                            let (gx, acc) = if shared {
                                (&mut gx[..], !(first_x && m == 0))
                            } else {
                                (&mut gx[m * bsz * k..(m + 1) * bsz * k], !first_x)
                            };
                            gemm(
                                gx,
                                go,
                                &val(w)[m * n * k..(m + 1) * n * k],
                                bsz,
                                n,
                                k,
                                false,
                                false,
                                acc,
                                par,
                            );
                        }
                        if nodes[w.i()].rg {
                            let xv = val(x);
                            let xm = if shared {
                                xv
                            } else {
                                &xv[m * bsz * k..(m + 1) * bsz * k]
                            };
                            let gw = &mut gbufs[w.i()][m * n * k..(m + 1) * n * k];
                            gemm(gw, go, xm, n, bsz, k, true, false, !first_w, par);
                        }
                        if let Some(b) = bias {
                            let gb = &mut gbufs[b.i()][m * n..(m + 1) * n];
                            for row in go.chunks_exact(n) {
                                add_into(gb, row);
                            }
                        }
                    }
                }
                Op::Bin { a, b, op, bc } => {
                    let c = node.shape.cols();
                    let (av, bv) = (val(a), val(b));
                    if nodes[a.i()].rg {
                        let w = first(fresh, a);
                        bin_backward(op, bc, Side::Left, av, bv, &gout, &mut gbufs[a.i()], c, w);
                    }
                    if nodes[b.i()].rg {
                        let w = first(fresh, b);
                        bin_backward(op, bc, Side::Right, av, bv, &gout, &mut gbufs[b.i()], c, w);
                    }
                }
                Op::Scalar { a, op } => {
                    let av = val(a);
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    match op {
                        ScalarOp::Add(_) => add_into(ga, &gout),
                        ScalarOp::Mul(c) => ga.iter_mut().zip(&gout).for_each(|(d, g)| *d += g * c),
                        ScalarOp::Pow(p) => {
                            for ((d, g), &x) in ga.iter_mut().zip(&gout).zip(av) {
                                *d += g * p * x.powf(p - 1.0);
                            }
                        }
                    }
                }
                Op::Unary { a, f } => {
                    if nodes[a.i()].rg {
                        let w = first(fresh, a);
                        unary_backward(f, val(a), y, &gout, &mut gbufs[a.i()], w);
                    }
                }
                Op::Clamp { a, lo, hi } => {
                    let av = val(a);
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    for ((d, g), &x) in ga.iter_mut().zip(&gout).zip(av) {
                        if x >= lo && x <= hi {
                            *d += g;
                        }
                    }
                }
                Op::Sum { a, axis, scale } => {
                    let sa = nodes[a.i()].shape;
                    let c = sa.cols();
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    match axis {
                        Axis::All => {
                            let g = gout[0] * scale;
                            ga.iter_mut().for_each(|d| *d += g);
                        }
                        Axis::Rows => {
                            for row in ga.chunks_exact_mut(c) {
                                for (d, g) in row.iter_mut().zip(&gout) {
                                    *d += g * scale;
                                }
                            }
                        }
                        Axis::Cols => {
                            for (row, g) in ga.chunks_exact_mut(c.max(1)).zip(&gout) {
                                let g = g * scale;
                                row.iter_mut().for_each(|d| *d += g);
                            }
                        }
                    }
                }
                Op::Concat { start, count } => {
                    let (r, cols) = (node.shape.rows(), node.shape.cols());
                    let mut off = 0;
                    for &p in &vars[start as usize..(start + count) as usize] {
                        let c = nodes[p.i()].shape.cols();
                        if nodes[p.i()].rg {
                            let w = first(fresh, p);
                            let gp = &mut gbufs[p.i()];
                            for i in 0..r {
                                put_into(
                                    &mut gp[i * c..(i + 1) * c],
                                    &gout[i * cols + off..i * cols + off + c],
                                    w,
                                );
                            }
                        }
                        off += c;
                    }
                }
                Op::Slice { a, start } => {
                    let c = nodes[a.i()].shape.cols();
                    let len = node.shape.cols();
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    for (i, g) in gout.chunks_exact(len.max(1)).enumerate() {
                        add_into(&mut ga[i * c + start..i * c + start + len], g);
                    }
                }
                Op::Copy { a } => {
                    if first(fresh, a) {
                        // the operand's gradient is this one: hand the buffer over instead of
                        // copying it (the reshape's own gradient buffer is stale afterwards)
                        let mut gout = gout;
                        std::mem::swap(&mut gbufs[a.i()], &mut gout);
                        gbufs[i] = gout;
                        continue;
                    } else {
                        add_into(&mut gbufs[a.i()], &gout);
                    }
                }
                Op::SliceRows { a, start } => {
                    let c = node.shape.cols();
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    add_into(&mut ga[start * c..start * c + gout.len()], &gout);
                }
                Op::ConcatRows { start, count } => {
                    let mut off = 0;
                    for &p in &vars[start as usize..(start + count) as usize] {
                        let n = nodes[p.i()].shape.numel();
                        if nodes[p.i()].rg {
                            let w = first(fresh, p);
                            put_into(&mut gbufs[p.i()], &gout[off..off + n], w);
                        }
                        off += n;
                    }
                }
                Op::Gather { a, start } => {
                    let c = node.shape.cols();
                    let n = node.shape.rows();
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    for (g, &row) in gout
                        .chunks_exact(c.max(1))
                        .zip(&idx[start as usize..start as usize + n])
                    {
                        add_into(&mut ga[row * c..(row + 1) * c], g);
                    }
                }
                Op::GatherMul { a, m, start } => {
                    let c = node.shape.cols();
                    let n = node.shape.rows();
                    let mv = val(m);
                    let ga = &mut gbufs[a.i()];
                    if first(fresh, a) {
                        ga.fill(0.0);
                    }
                    for ((g, mr), &row) in gout
                        .chunks_exact(c.max(1))
                        .zip(mv.chunks_exact(c.max(1)))
                        .zip(&idx[start as usize..start as usize + n])
                    {
                        for ((a, &g), &k) in ga[row * c..(row + 1) * c].iter_mut().zip(g).zip(mr) {
                            *a += g * k;
                        }
                    }
                }
                Op::StopGrad => {}
            }
            gbufs[i] = gout;
        }
    }

    /// The gradient of a node after [`Graph::backward`] (of a [`Graph::leaf`], typically).
    ///
    /// Leaves and parameters always hold their full gradient; an intermediate concat that feeds a
    /// linear layer passes that layer's share straight to its parts and does not hold it itself, and
    /// a reshape hands its gradient buffer to its operand.
    ///
    /// # Panics
    /// If the node carries no gradient.
    #[track_caller]
    pub fn grad(&self, v: Var) -> &[f32] {
        assert!(self.rg(v), "grad: node {v:?} carries no gradient");
        &self.tape.grads[v.i()]
    }
}
