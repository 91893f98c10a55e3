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

/// `y[n] (+)= x[k] · op(b)`: the one-row product, vectorised through runtime SIMD dispatch.
fn row_times(y: &mut [f32], x: &[f32], b: &[f32], k: usize, n: usize, tb: bool, accumulate: bool) {
    crate::simd::dispatch(
        #[inline(always)]
        || {
            if tb {
                // b stored [n, k]: y_j = <x, b_j>; four rows at a time share each load of x.
                let mut j = 0;
                while j + 4 <= n {
                    let d = dot4(x, &b[j * k..(j + 4) * k], k);
                    for (l, dl) in d.into_iter().enumerate() {
                        y[j + l] = if accumulate { y[j + l] + dl } else { dl };
                    }
                    j += 4;
                }
                for j in j..n {
                    let d = dot(x, &b[j * k..(j + 1) * k]);
                    y[j] = if accumulate { y[j] + d } else { d };
                }
            } else {
                // b stored [k, n]: y = sum_i x_i b_i, a sequence of axpys over contiguous rows.
                if !accumulate {
                    y.fill(0.0);
                }
                for (i, &xi) in x.iter().enumerate() {
                    let row = &b[i * n..(i + 1) * n];
                    for (yj, &bj) in y.iter_mut().zip(row) {
                        *yj = xi.mul_add(bj, *yj);
                    }
                }
            }
        },
    )
}

/// Four dot products `<x, w_l>` for the rows of `w: [4, k]`, with 8-wide accumulators.
#[inline(always)]
fn dot4(x: &[f32], w: &[f32], k: usize) -> [f32; 4] {
    let (w0, rest) = w.split_at(k);
    let (w1, rest) = rest.split_at(k);
    let (w2, w3) = rest.split_at(k);
    let mut acc = [[0.0f32; 8]; 4];
    let chunks = k / 8;
    for c in 0..chunks {
        let o = c * 8;
        let xs = &x[o..o + 8];
        for (a, wr) in acc.iter_mut().zip([w0, w1, w2, w3]) {
            let ws = &wr[o..o + 8];
            for l in 0..8 {
                a[l] = xs[l].mul_add(ws[l], a[l]);
            }
        }
    }
    let mut out = [0.0f32; 4];
    for (r, (a, wr)) in acc.iter().zip([w0, w1, w2, w3]).enumerate() {
        let mut s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
        for i in chunks * 8..k {
            s = x[i].mul_add(wr[i], s);
        }
        out[r] = s;
    }
    out
}

/// Dot product with eight independent fused multiply-add accumulators (SIMD lanes once inlined
/// into a dispatched caller).
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let chunks = n / 8;
    for c in 0..chunks {
        let (x, y) = (&a[c * 8..c * 8 + 8], &b[c * 8..c * 8 + 8]);
        for l in 0..8 {
            acc[l] = x[l].mul_add(y[l], acc[l]);
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for i in chunks * 8..n {
        s = a[i].mul_add(b[i], s);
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
