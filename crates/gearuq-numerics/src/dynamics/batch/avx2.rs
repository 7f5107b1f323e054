//! The N = 8 tiles in AVX2 with FMA, one system per lane, four lanes per 256-bit vector: a group of eight
//! lanes runs as two halves of four, one after the other over the tile. Lanes never meet inside a kernel, so
//! each lane sees the portable tiles' exact sequence of operations (fused multiply-adds where they have
//! `mul_add`, plain ones elsewhere) and its power sums the same order of additions: the same bits as the
//! portable and AVX-512 kernels.
//!
//! Like [`super::avx512`]: every function here is a safe `#[target_feature(enable = "avx2,fma")]` function,
//! callable from the rest of the crate only inside an `unsafe` block that has checked the CPU at run time
//! (`tile_eight` in `dispatch.rs`); the only raw pointers are in [`load4`] and [`store4`], over
//! `&[f64; 4]` and `&mut [f64; 4]`, with the unaligned instructions (each half of a 64-byte-aligned row is
//! 32-byte aligned, so no access splits a cache line).
//!
//! Sixteen vector registers hold just the state of a half (u and v, eight each), so the split step updates
//! each coordinate pair as soon as its two increments are known (the rows of a pair read only that pair's
//! old state and the two dot products, which are taken first), which keeps fewer values live than the
//! AVX-512 kernel's all-increments-then-update order; the arithmetic is the same.

use super::driver::Tile;
use super::lanes::{Aligned, Coords, Dense, Lanes, SplitLanes, State};
use std::arch::x86_64::*;

/// Lanes `4 h .. 4 h + 4` of a row (`h` is 0 or 1).
#[inline(always)]
fn half(row: &Lanes, h: usize) -> &[f64; 4] {
    &row.as_chunks::<4>().0[h]
}

/// Lanes `4 h .. 4 h + 4` of a row, to write.
#[inline(always)]
pub(super) fn half_mut(row: &mut Lanes, h: usize) -> &mut [f64; 4] {
    &mut row.as_chunks_mut::<4>().0[h]
}

/// Four lanes into a register.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn load4(x: &[f64; 4]) -> __m256d {
    // SAFETY: `x` refers to four initialised f64s, exactly the 32 bytes the load reads, and an unaligned load
    // asks for no alignment beyond what the reference has.
    unsafe { _mm256_loadu_pd(x.as_ptr()) }
}

/// A register into four lanes.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) fn store4(x: &mut [f64; 4], value: __m256d) {
    // SAFETY: `x` is an exclusive reference to four f64s, exactly the 32 bytes the store writes, and an
    // unaligned store asks for no alignment beyond what the reference has.
    unsafe { _mm256_storeu_pd(x.as_mut_ptr(), value) }
}

/// Half `h` of a row into a register.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) fn load(row: &Lanes, h: usize) -> __m256d {
    load4(half(row, h))
}

/// Adds step `j`'s weighted powers of `u - reference` into half `h` of its block of the tile (the portable
/// `add_powers`). A macro, so that it is always inlined into the step loop (see `avx512`'s).
macro_rules! add_powers {
    ($u:expr, $w:expr, $rf:expr, $block:expr, $h:expr) => {{
        let (u, w, rf, h): (&[__m256d; 8], __m256d, &[f64; 8], usize) = ($u, $w, $rf, $h);
        let block: &mut Aligned<[[Lanes; 8]; 4]> = $block;
        let [s1, s2, s3, s4] = &mut block.0;
        for i in 0..8 {
            let d = _mm256_sub_pd(u[i], _mm256_set1_pd(rf[i]));
            let wd = _mm256_mul_pd(w, d);
            let wd2 = _mm256_mul_pd(wd, d);
            let (o1, o2, o3, o4) = (load(&s1[i], h), load(&s2[i], h), load(&s3[i], h), load(&s4[i], h));
            store4(half_mut(&mut s1[i], h), _mm256_add_pd(o1, wd));
            store4(half_mut(&mut s2[i], h), _mm256_add_pd(o2, wd2));
            store4(half_mut(&mut s3[i], h), _mm256_fmadd_pd(wd2, d, o3));
            store4(half_mut(&mut s4[i], h), _mm256_fmadd_pd(_mm256_mul_pd(wd2, d), d, o4));
        }
    }};
}

pub(super) use add_powers;

/// Half `h` of the state of a group into registers: displacements, velocities.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) fn load_state(state: &State<8>, h: usize) -> ([__m256d; 8], [__m256d; 8]) {
    let mut u = [_mm256_setzero_pd(); 8];
    let mut v = [_mm256_setzero_pd(); 8];
    for i in 0..8 {
        u[i] = load(&state.u[i], h);
        v[i] = load(&state.v[i], h);
    }
    (u, v)
}

/// Writes half `h` of the state back, with `|u|` at the tile's end folded into the peak: max_pd keeps the old
/// peak where |u| is NaN, like the portable path (|u| clears the sign bit, exactly like `f64::abs`).
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) fn finish(state: &mut State<8>, u: &[__m256d; 8], v: &[__m256d; 8], h: usize) {
    let sign = _mm256_set1_pd(-0.0);
    for i in 0..8 {
        store4(half_mut(&mut state.u[i], h), u[i]);
        store4(half_mut(&mut state.v[i], h), v[i]);
        let peak = _mm256_max_pd(_mm256_andnot_pd(sign, u[i]), load(&state.peak[i], h));
        store4(half_mut(&mut state.peak[i], h), peak);
    }
}

/// The dense step (the portable `dense_step`, tile by tile), one half of the lanes after the other; with
/// a non-empty `trace`, each step's state also goes there, an extra store that changes no arithmetic; without
/// `SUMS` no power sums (`lane_sums` may be empty).
#[target_feature(enable = "avx2,fma")]
pub(super) fn dense<const SUMS: bool>(
    ops: &Dense<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    for h in 0..2 {
        let (mut u, mut v) = load_state(state, h);
        let w = load(&state.weight, h);
        let Tile { start, reference, half_a2, .. } = tile;
        let h2 = _mm256_set1_pd(half_a2);
        for (seg, steps) in tile.runs() {
            let p = &ops.transition[seg.pair as usize];
            let r = &ops.velocity_gain[seg.to as usize];
            let f = &ops.forcing[seg.pair as usize];
            for j in steps {
                // Opaque per step: see `split`.
                let (p, r, f) = std::hint::black_box((p, r, f));
                let mut next = [_mm256_setzero_pd(); 8];
                let mut from_velocity = [_mm256_setzero_pd(); 8];
                for i in 0..8 {
                    next[i] = load(&f[i], h);
                    from_velocity[i] = _mm256_mul_pd(load(&r[0][i], h), v[0]);
                }
                for k in 0..8 {
                    for i in 0..8 {
                        next[i] = _mm256_fmadd_pd(load(&p[k][i], h), u[k], next[i]);
                        if k > 0 {
                            from_velocity[i] = _mm256_fmadd_pd(load(&r[k][i], h), v[k], from_velocity[i]);
                        }
                    }
                }
                for i in 0..8 {
                    next[i] = _mm256_add_pd(next[i], from_velocity[i]);
                }
                for i in 0..8 {
                    v[i] = _mm256_sub_pd(_mm256_mul_pd(h2, _mm256_sub_pd(next[i], u[i])), v[i]);
                }
                u = next;
                if SUMS {
                    add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start], h);
                }
                if traced {
                    for i in 0..8 {
                        store4(half_mut(&mut trace[j - start][i], h), u[i]);
                    }
                }
            }
        }
        finish(state, &u, &v, h);
    }
}

/// `L . x` as the portable `dot`: four partial products, added in a tree.
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(super) fn dot(line: &Aligned<[Lanes; 8]>, x: &[__m256d; 8], h: usize) -> __m256d {
    let mut part = [_mm256_setzero_pd(); 4];
    for m in 0..4 {
        let low = _mm256_mul_pd(load(&line[2 * m], h), x[2 * m]);
        part[m] = _mm256_fmadd_pd(load(&line[2 * m + 1], h), x[2 * m + 1], low);
    }
    _mm256_add_pd(_mm256_add_pd(part[0], part[1]), _mm256_add_pd(part[2], part[3]))
}

/// The split step (the portable `split_step`, tile by tile), one half of the lanes after the other; `trace`
/// and `SUMS` as for [`dense`].
#[target_feature(enable = "avx2,fma")]
pub(super) fn split<const SUMS: bool>(
    ops: &SplitLanes<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    for h in 0..2 {
        let (mut u, mut v) = load_state(state, h);
        let w = load(&state.weight, h);
        let Tile { start, reference, half_a2, .. } = tile;
        let h2 = _mm256_set1_pd(half_a2);
        for (seg, steps) in tile.runs() {
            let pair = seg.pair as usize;
            let (shift, mesh, position_dot) = (&ops.shift[pair], &ops.mesh[pair], &ops.position_dot[pair]);
            let (offset, correction) = (&ops.offset[pair], &ops.correction[seg.to as usize]);
            for j in steps {
                // Opaque per step, so LLVM keeps the operators as memory operands of the fused multiply-adds
                // instead of hoisting them out of the loop into (spilled) registers: see `avx512::split`.
                let ops = std::hint::black_box(ops);
                let (shift, mesh, position_dot) = std::hint::black_box((shift, mesh, position_dot));
                let (offset, correction) = std::hint::black_box((offset, correction));
                let s = dot(&ops.line, &u, h);
                let mut part = [_mm256_setzero_pd(); 4];
                for (m, x) in part.iter_mut().enumerate() {
                    let (a, b) = (2 * m, 2 * m + 1);
                    *x = _mm256_mul_pd(load(&position_dot[a], h), u[a]);
                    *x = _mm256_fmadd_pd(load(&position_dot[b], h), u[b], *x);
                    *x = _mm256_fmadd_pd(load(&ops.velocity_dot[a], h), v[a], *x);
                    *x = _mm256_fmadd_pd(load(&ops.velocity_dot[b], h), v[b], *x);
                }
                let t = _mm256_add_pd(_mm256_add_pd(part[0], part[1]), _mm256_add_pd(part[2], part[3]));
                let t = _mm256_add_pd(t, load(offset, h));
                for m in 0..4 {
                    // The two rows of a pair read the pair's old state: both increments come before the update.
                    let mut increment = [_mm256_setzero_pd(); 2];
                    for (x, i) in increment.iter_mut().zip([2 * m, 2 * m + 1]) {
                        let mut du = _mm256_fmadd_pd(load(&ops.position_diag[i], h), u[i], load(&shift[i], h));
                        du = _mm256_fmadd_pd(load(&ops.position_pair[i], h), u[i ^ 1], du);
                        du = _mm256_fmadd_pd(load(&ops.velocity_diag[i], h), v[i], du);
                        du = _mm256_fmadd_pd(load(&ops.velocity_pair[i], h), v[i ^ 1], du);
                        du = _mm256_fmadd_pd(load(&mesh[i], h), s, du);
                        *x = _mm256_fnmadd_pd(load(&correction[i], h), t, du);
                    }
                    for (x, i) in increment.into_iter().zip([2 * m, 2 * m + 1]) {
                        v[i] = _mm256_fmsub_pd(h2, x, v[i]);
                        u[i] = _mm256_add_pd(u[i], x);
                    }
                }
                if SUMS {
                    add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start], h);
                }
                if traced {
                    for i in 0..8 {
                        store4(half_mut(&mut trace[j - start][i], h), u[i]);
                    }
                }
            }
        }
        finish(state, &u, &v, h);
    }
}
