//! Runtime SIMD dispatch through `pulp` (AVX-512 or AVX2/FMA where the CPU has them, without
//! `target-cpu` flags) for the scanner's per-point passes, which are written as plain loops the
//! compiler vectorizes, plus the few steps the compiler cannot find on its own ([`lookup32`]: 32-entry
//! table lookups as in-register permutes, through `pulp`'s safe intrinsics).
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

/// The instruction set the scanner's explicit SIMD steps use (detected once, see [`isa`]). The
/// results never depend on it.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Isa {
    /// AVX-512 (F, BW, CD, DQ, VL): `pulp`'s x86-v4 token, whose pointer-free intrinsics are safe methods.
    #[cfg(target_arch = "x86_64")]
    Avx512(pulp::x86::V4),
    /// AVX2 and FMA: `pulp`'s x86-v3 token.
    #[cfg(target_arch = "x86_64")]
    Avx2(pulp::x86::V3),
    /// Anything else: plain code.
    Plain,
}

impl Isa {
    /// Whether this is [`Isa::Avx512`].
    #[inline(always)]
    pub(crate) fn is_avx512(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        if let Isa::Avx512(_) = self {
            return true;
        }
        false
    }
}

/// The best [`Isa`] of this CPU, detected once.
#[inline(always)]
pub(crate) fn isa() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        static BEST: OnceLock<u8> = OnceLock::new();
        let best = *BEST.get_or_init(|| {
            if pulp::x86::V4::try_new().is_some() {
                2
            } else {
                pulp::x86::V3::try_new().is_some() as u8
            }
        });
        match best {
            2 => {
                if let Some(v4) = pulp::x86::V4::try_new() {
                    return Isa::Avx512(v4);
                }
            }
            1 => {
                if let Some(v3) = pulp::x86::V3::try_new() {
                    return Isa::Avx2(v3);
                }
            }
            _ => {}
        }
    }
    Isa::Plain
}

/// Whether the grid reads take each cell row's two samples as one 8-byte word (the `PAIRS` parameter
/// of `HeightGrid::heights_lanes`): where AVX-512 gathers them. The values are the same either way.
#[inline(always)]
pub(crate) fn pairs() -> bool {
    isa().is_avx512()
}

/// `$body` with the const `$p: bool` equal to the run-time `$pairs` (see [`pairs`]): both
/// instantiations are compiled and one is picked, e.g.
/// `with_pairs!(pairs(), P => grid.heights_block::<P>(xs, ys, out))`.
macro_rules! with_pairs {
    ($pairs:expr, $p:ident => $body:expr) => {
        if $pairs {
            const $p: bool = true;
            $body
        } else {
            const $p: bool = false;
            $body
        }
    };
}
pub(crate) use with_pairs;

/// Lanes per vector of [`lookup32`].
pub(crate) const LANES: usize = 16;

/// Table lookups of `L` index vectors into `C` tables of 32 `f32` each: `out[i][j][k] =
/// tables[j][idx[i][k] & 31]`, the same values on every [`Isa`]. With AVX-512 every 16-lane lookup is
/// one two-register permute (`vpermt2ps`, the table held in two registers); with AVX2 four 8-entry
/// permutes and three blends per 8 lanes; otherwise an indexed load per lane.
#[inline(always)]
pub(crate) fn lookup32<const C: usize, const L: usize>(
    isa: Isa,
    tables: &[[f32; 32]; C],
    idx: &[[u32; LANES]; L],
) -> [[[f32; LANES]; C]; L] {
    let mut out = [[[0.0f32; LANES]; C]; L];
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512(simd) => {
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
        }
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2(simd) => {
            use std::arch::x86_64::{__m256, __m256i};
            // Per 8 lanes: bit 3 and bit 4 of the index moved to the sign bit select the blends.
            let mut halves = [[[0u32; 8]; 2]; L];
            for i in 0..L {
                halves[i] = pulp::cast(idx[i]);
            }
            for j in 0..C {
                let t: [__m256; 4] = pulp::cast(tables[j]);
                for i in 0..L {
                    let mut both = [[0.0f32; 8]; 2];
                    for (h, half) in halves[i].iter().enumerate() {
                        let ix: __m256i = pulp::cast(*half);
                        let b3 = simd
                            .avx
                            ._mm256_castsi256_ps(simd.avx2._mm256_slli_epi32::<28>(ix));
                        let b4 = simd
                            .avx
                            ._mm256_castsi256_ps(simd.avx2._mm256_slli_epi32::<27>(ix));
                        let q: [__m256; 4] = t.map(|v| simd.avx2._mm256_permutevar8x32_ps(v, ix));
                        let lo = simd.avx._mm256_blendv_ps(q[0], q[1], b3);
                        let hi = simd.avx._mm256_blendv_ps(q[2], q[3], b3);
                        both[h] = pulp::cast(simd.avx._mm256_blendv_ps(lo, hi, b4));
                    }
                    out[i][j] = pulp::cast(both);
                }
            }
        }
        Isa::Plain => {
            for i in 0..L {
                for j in 0..C {
                    for k in 0..LANES {
                        out[i][j][k] = tables[j][(idx[i][k] & 31) as usize];
                    }
                }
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
        let plain = lookup32(Isa::Plain, &tables, &idx);
        for (i, row) in idx.iter().enumerate() {
            for j in 0..3 {
                for k in 0..LANES {
                    assert_eq!(plain[i][j][k], tables[j][(row[k] & 31) as usize]);
                }
            }
        }
        #[cfg(target_arch = "x86_64")]
        {
            if let Some(v3) = pulp::x86::V3::try_new() {
                assert_eq!(lookup32(Isa::Avx2(v3), &tables, &idx), plain, "AVX2");
            }
            if let Some(v4) = pulp::x86::V4::try_new() {
                assert_eq!(lookup32(Isa::Avx512(v4), &tables, &idx), plain, "AVX-512");
            }
        }
    }
}
