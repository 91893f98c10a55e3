//! Matrix products on row-major slices, through faer's GEMM.
//!
//! A hand-written one-row kernel (eight FMA accumulators, four weight rows per pass, runtime AVX2
//! dispatch) was measured against faer for batch-1 products and lost (256×256: 32 µs vs faer's 11 µs on
//! the same loaded machine), so every product, batch 1 included, goes through faer.
//!
//! For the large-batch training products the same holds: a packed AVX-512 GEMM in safe Rust (pulp
//! `V4`, 12×32 register tile, A read in place or packed `[k][12]`, B packed `[k][32]`, k blocks of 256)
//! was measured on every forward/backward shape of the teacher network at batch 4096 (best of 40
//! calls each, one thread): 80–86 ms summed over the network against faer's 70–75 ms, with faer at
//! 120–147 GFLOP/s on the 4096-row shapes. It was not kept; faer (its `private-gemm-x86` AVX-512
//! kernels) is the one GEMM.
//!
//! The `teacher_gemms` criterion group times the 36 products of the teacher update alone, and
//! `benches/anchors/teacher_gemms.py` the same list through PyTorch's BLAS (MKL). Back to back on a
//! quiet machine faer took 97–111 ms against MKL's 92–107 ms; a 12×32 intrinsics kernel with the
//! same blocking (tried outside the crate, since it needs `unsafe`) was 1.2–1.4× slower than faer.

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
    check_len("gemm", "dst", dst, m, n);
    check_len("gemm", "lhs", a, m, k);
    check_len("gemm", "rhs", b, k, n);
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
    product(
        MatMut::from_row_major_slice_mut(dst, m, n),
        lhs,
        rhs,
        accumulate,
        par,
    );
}

/// `dst[m, cols] (+)= a[m, k] · b[:, col0..col0 + cols]` where `b` is stored row-major `[k, n]`: the
/// product with a block of columns of `b`, without copying the block.
///
/// # Panics
/// If a slice length does not match its dimensions or the column block is out of range.
#[track_caller]
#[allow(clippy::too_many_arguments)] // a GEMM signature: operands, dimensions, flags
pub fn gemm_cols(
    dst: &mut [f32],
    a: &[f32],
    b: &[f32],
    m: usize,
    k: usize,
    n: usize,
    col0: usize,
    cols: usize,
    accumulate: bool,
    par: Par,
) {
    assert!(
        col0 + cols <= n,
        "gemm_cols: columns {col0}..{} of {n}",
        col0 + cols
    );
    check_len("gemm_cols", "dst", dst, m, cols);
    check_len("gemm_cols", "lhs", a, m, k);
    check_len("gemm_cols", "rhs", b, k, n);
    let lhs = MatRef::from_row_major_slice(a, m, k);
    let rhs = MatRef::from_row_major_slice(b, k, n).subcols(col0, cols);
    product(
        MatMut::from_row_major_slice_mut(dst, m, cols),
        lhs,
        rhs,
        accumulate,
        par,
    );
}

/// Panics unless `x` holds the `rows × cols` elements its role in `op` needs.
#[track_caller]
fn check_len(op: &str, role: &str, x: &[f32], rows: usize, cols: usize) {
    assert_eq!(
        x.len(),
        rows * cols,
        "{op}: {role} has {} elements for [{rows}, {cols}]",
        x.len()
    );
}

/// `out (+)= lhs · rhs` through faer; an empty inner dimension gives zeros (or leaves `out`).
fn product(
    mut out: MatMut<'_, f32>,
    lhs: MatRef<'_, f32>,
    rhs: MatRef<'_, f32>,
    accumulate: bool,
    par: Par,
) {
    if out.nrows() == 0 || out.ncols() == 0 {
        return;
    }
    if lhs.ncols() == 0 {
        if !accumulate {
            out.fill(0.0);
        }
        return;
    }
    let beta = if accumulate {
        Accum::Add
    } else {
        Accum::Replace
    };
    matmul(out, beta, lhs, rhs, 1.0f32, par);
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
    fn gemm_cols_is_the_product_with_a_column_block() {
        let (m, k, n) = (5, 7, 11);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
        let full = naive(&a, &b, m, k, n, false, false);
        for (c0, c) in [(0, 4), (3, 5), (6, 5), (0, 11)] {
            let mut got = vec![f32::NAN; m * c];
            gemm_cols(&mut got, &a, &b, m, k, n, c0, c, false, Par::Seq);
            for i in 0..m {
                for j in 0..c {
                    assert!((got[i * c + j] - full[i * n + c0 + j]).abs() < 1e-4);
                }
            }
            gemm_cols(&mut got, &a, &b, m, k, n, c0, c, true, Par::Seq);
            for i in 0..m {
                for j in 0..c {
                    assert!((got[i * c + j] - 2.0 * full[i * n + c0 + j]).abs() < 2e-4);
                }
            }
        }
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
