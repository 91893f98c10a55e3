//! Runtime SIMD dispatch through `pulp` (AVX2/FMA where the CPU has them, without `target-cpu` flags)
//! for the scanner's per-point passes, which are written as plain loops the compiler vectorizes.
//!
//! Only integer and separately rounded float operations are used inside (no fused multiply-adds, which
//! Rust never forms on its own), so every instruction set gives bit-identical results.

use std::sync::OnceLock;

/// Run `f` compiled for the best instruction set of this CPU; loops inside `f` use it when they are
/// inlined into it. Pass the closure as `dispatch(#[inline(always)] || ...)` and mark what it calls
/// `#[inline(always)]` (the scanner's kernels are): a closure that is not inlined is compiled for the
/// baseline instruction set.
#[inline(always)]
pub(crate) fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    static ARCH: OnceLock<pulp::Arch> = OnceLock::new();
    ARCH.get_or_init(pulp::Arch::new).dispatch(f)
}
