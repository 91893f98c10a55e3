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

/// The AVX-512 token of `pulp` (x86-64 only): its intrinsics without pointers are safe methods.
#[cfg(target_arch = "x86_64")]
pub(crate) use pulp::x86::V4 as Avx512;

/// No AVX-512 off x86-64 (never constructed).
#[cfg(not(target_arch = "x86_64"))]
#[derive(Debug, Clone, Copy)]
pub(crate) struct Avx512;

/// The AVX-512 token if this CPU has AVX-512 (F, BW, CD, DQ, VL), detected once.
#[inline(always)]
pub(crate) fn avx512() -> Option<Avx512> {
    #[cfg(target_arch = "x86_64")]
    {
        static HAS: OnceLock<bool> = OnceLock::new();
        if *HAS.get_or_init(|| Avx512::try_new().is_some()) {
            return Avx512::try_new();
        }
    }
    None
}

/// Lanes per vector of [`lookup32`].
pub(crate) const LANES: usize = 16;

/// Table lookups of `L` index vectors into `C` tables of 32 `f32` each: `out[i][j][k] =
/// tables[j][idx[i][k] & 31]`. With AVX-512 every 16-lane lookup is one two-register permute
/// (`vpermt2ps`, the table held in two registers), otherwise an indexed load per lane; the values are
/// the same.
#[inline(always)]
pub(crate) fn lookup32<const C: usize, const L: usize>(
    avx512: Option<Avx512>,
    tables: &[[f32; 32]; C],
    idx: &[[u32; LANES]; L],
) -> [[[f32; LANES]; C]; L] {
    let mut out = [[[0.0f32; LANES]; C]; L];
    #[cfg(target_arch = "x86_64")]
    if let Some(simd) = avx512 {
        use std::arch::x86_64::{__m512, __m512i};
        for j in 0..C {
            let (lo, hi) = tables[j].split_at(LANES);
            let lo: __m512 = pulp::cast(<[f32; LANES]>::try_from(lo).expect("16 lanes"));
            let hi: __m512 = pulp::cast(<[f32; LANES]>::try_from(hi).expect("16 lanes"));
            for i in 0..L {
                let ix: __m512i = pulp::cast(idx[i]);
                out[i][j] = pulp::cast(simd.avx512f._mm512_permutex2var_ps(lo, ix, hi));
            }
        }
        return out;
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = avx512;
    for i in 0..L {
        for j in 0..C {
            for k in 0..LANES {
                out[i][j][k] = tables[j][(idx[i][k] & 31) as usize];
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn register_lookup_equals_indexed_lookup() {
        let mut tables = [[0.0f32; 32]; 3];
        for (j, t) in tables.iter_mut().enumerate() {
            for (b, v) in t.iter_mut().enumerate() {
                *v = (b as f32 + 0.25) * (j as f32 - 1.5) + 1e-3 * (b * b) as f32;
            }
        }
        // Every index, and indices with high bits set (only the low 5 bits count).
        let idx: [[u32; LANES]; 4] =
            std::array::from_fn(|i| std::array::from_fn(|k| (i * 16 + k) as u32 * 0x0101_0001));
        let plain = lookup32(None, &tables, &idx);
        for (i, row) in idx.iter().enumerate() {
            for j in 0..3 {
                for k in 0..LANES {
                    assert_eq!(plain[i][j][k], tables[j][(row[k] & 31) as usize]);
                }
            }
        }
        match avx512() {
            Some(simd) => assert_eq!(lookup32(Some(simd), &tables, &idx), plain),
            None => eprintln!("no AVX-512 on this CPU: only the indexed lookup was checked"),
        }
    }
}
