//! Matrix products on row-major slices: faer's GEMM, and a hand-written kernel for one-row products.
//!
//! faer is used for every product except a single-row left operand (`m == 1`, batch-1 inference), where
//! its dispatch overhead dominates; `benches/nn.rs` (`matvec/*`) measures both paths side by side.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// `dst[m, n] (+)= op(a) · op(b)` on row-major slices.
///
/// `op(a)` is `[m, k]`: `a` is stored `[m, k]`, or `[k, m]` when `ta`. `op(b)` is `[k, n]`: `b` is stored
/// `[k, n]`, or `[n, k]` when `tb`. With `accumulate` the product is added to `dst`.
///
/// # Panics
/// If a slice length does not match its dimensions.
#[track_caller]
#[allow(clippy::too_many_arguments)] // a GEMM signature: operands, dimensions, flags
pub fn gemm(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    m: usize,
    k: usize,
    n: usize,
    ta: bool,
    tb: bool,
    accumulate: bool,
    par: Par,
) {
    assert_eq!(
        dst.len(),
        m * n,
        "gemm: dst has {} elements for [{m}, {n}]",
        dst.len()
    );
    assert_eq!(
        a.len(),
        m * k,
        "gemm: lhs has {} elements for [{m}, {k}]",
        a.len()
    );
    assert_eq!(
        b.len(),
        k * n,
        "gemm: rhs has {} elements for [{k}, {n}]",
        b.len()
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    if m == 1 {
        row_times(dst, a, b, k, n, tb, accumulate);
        return;
    }
    let lhs = if ta {
        MatRef::from_row_major_slice(a, k, m).transpose()
    } else {
        MatRef::from_row_major_slice(a, m, k)
    };
    let rhs = if tb {
        MatRef::from_row_major_slice(b, n, k).transpose()
    } else {
        MatRef::from_row_major_slice(b, k, n)
    };
    let out = MatMut::from_row_major_slice_mut(dst, m, n);
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(out, beta, lhs, rhs, 1.0f32, par);
}

/// `y[n] (+)= x[k] · op(b)`: the one-row product.
fn row_times(y: &mut [f32], x: &[f32], b: &[f32], k: usize, n: usize, tb: bool, accumulate: bool) {
    if tb {
        // b stored [n, k]: y_j = <x, b_j>, contiguous dot products.
        for (j, yj) in y.iter_mut().enumerate() {
            let d = dot(x, &b[j * k..(j + 1) * k]);
            *yj = if accumulate { *yj + d } else { d };
        }
    } else {
        // b stored [k, n]: y = sum_i x_i b_i, a sequence of axpys over contiguous rows.
        if !accumulate {
            y.fill(0.0);
        }
        for (i, &xi) in x.iter().enumerate() {
            if xi == 0.0 {
                continue;
            }
            let row = &b[i * n..(i + 1) * n];
            for (yj, &bj) in y.iter_mut().zip(row) {
                *yj += xi * bj;
            }
        }
    }
}

/// Dot product with eight independent accumulators, which the compiler turns into SIMD lanes.
#[inline]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `dst[m, n] = a[m, k] · b[n, k]^T` through faer only (no one-row kernel): the reference the bench
/// compares [`gemm`]'s one-row path against.
#[doc(hidden)]
pub fn gemm_faer_nt(dst: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize) {
    let lhs = MatRef::from_row_major_slice(a, m, k);
    let rhs = MatRef::from_row_major_slice(b, n, k).transpose();
    let out = MatMut::from_row_major_slice_mut(dst, m, n);
    matmul(out, Accum::Replace, lhs, rhs, 1.0f32, Par::Seq);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize, ta: bool, tb: bool) -> Vec<f32> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for p in 0..k {
                    let av = if ta { a[p * m + i] } else { a[i * k + p] };
                    let bv = if tb { b[j * k + p] } else { b[p * n + j] };
                    s += av as f64 * bv as f64;
                }
                c[i * n + j] = s as f32;
            }
        }
        c
    }

    #[test]
    fn gemm_matches_naive_for_all_transposes_and_row_counts() {
        for &(m, k, n) in &[(1, 7, 5), (1, 33, 17), (3, 4, 5), (17, 9, 13)] {
            let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
            for ta in [false, true] {
                for tb in [false, true] {
                    let want = naive(&a, &b, m, k, n, ta, tb);
                    let mut got = vec![1.0; m * n];
                    gemm(&mut got, &a, &b, m, k, n, ta, tb, false, Par::Seq);
                    for (g, w) in got.iter().zip(&want) {
                        assert!(
                            (g - w).abs() < 1e-4,
                            "m{m} k{k} n{n} ta{ta} tb{tb}: {g} vs {w}"
                        );
                    }
                    gemm(&mut got, &a, &b, m, k, n, ta, tb, true, Par::Seq);
                    for (g, w) in got.iter().zip(&want) {
                        assert!((g - 2.0 * w).abs() < 2e-4, "accumulate m{m} ta{ta} tb{tb}");
                    }
                }
            }
        }
    }
}
