//! The N = 8 tiles in AVX-512, one system per lane: the portable tiles' exact sequence of operations (fused
//! multiply-adds where they have `mul_add`, plain ones elsewhere), so both give the same bits.
//!
//! Written with intrinsics because LLVM leaves the portable loop scalar (it does not see through the
//! lane-of-array layout), and no stable portable-SIMD API exists yet.
//!
//! Every function here is a safe `#[target_feature(enable = "avx512f")]` function: they call one another
//! (and the value intrinsics) without `unsafe`, and the rest of the crate may call them only inside an
//! `unsafe` block that has checked the CPU at run time (`tile_eight` in `dispatch.rs`). The only raw
//! pointers are in [`load8`] and [`store8`], over `&[f64; 8]` and `&mut [f64; 8]`.
//!
//! Alignment: every row the kernels load or store belongs to an [`Aligned`] (64-byte) value of the lane
//! layout, so no access splits a cache line. The intrinsics are nonetheless the unaligned ones: that keeps the
//! helpers sound for any `&[f64; 8]` (by its type only 8-byte aligned) and costs nothing, since where LLVM
//! sees the alignment (the state, the power sums) it emits aligned moves itself, and the operator loads fold
//! into the fused multiply-adds as memory operands, which need no alignment.

use super::driver::Tile;
use super::lanes::{Aligned, Coords, Dense, Lanes, SplitLanes, State};
use std::arch::x86_64::*;

/// One row of eight lanes into a register.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn load8(x: &[f64; 8]) -> __m512d {
    // SAFETY: `x` refers to eight initialised f64s, exactly the 64 bytes the load reads, and an unaligned load
    // asks for no alignment beyond what the reference has.
    unsafe { _mm512_loadu_pd(x.as_ptr()) }
}

/// A register into one row of eight lanes.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn store8(x: &mut [f64; 8], value: __m512d) {
    // SAFETY: `x` is an exclusive reference to eight f64s, exactly the 64 bytes the store writes, and an
    // unaligned store asks for no alignment beyond what the reference has.
    unsafe { _mm512_storeu_pd(x.as_mut_ptr(), value) }
}

/// Adds step `j`'s weighted powers of `u - reference` into its block of the tile (the portable
/// `add_powers`). A macro, not a function, so that it is always inlined into the step loop: as a function
/// LLVM stopped inlining it once the loop also held the trace store, and the call cost a third of the time.
macro_rules! add_powers {
    ($u:expr, $w:expr, $rf:expr, $block:expr) => {{
        let (u, w, rf): (&[__m512d; 8], __m512d, &[f64; 8]) = ($u, $w, $rf);
        let block: &mut Aligned<[[Lanes; 8]; 4]> = $block;
        let [s1, s2, s3, s4] = &mut block.0;
        for i in 0..8 {
            let d = _mm512_sub_pd(u[i], _mm512_set1_pd(rf[i]));
            let wd = _mm512_mul_pd(w, d);
            let wd2 = _mm512_mul_pd(wd, d);
            let (o1, o2, o3, o4) = (load8(&s1[i]), load8(&s2[i]), load8(&s3[i]), load8(&s4[i]));
            store8(&mut s1[i], _mm512_add_pd(o1, wd));
            store8(&mut s2[i], _mm512_add_pd(o2, wd2));
            store8(&mut s3[i], _mm512_fmadd_pd(wd2, d, o3));
            store8(&mut s4[i], _mm512_fmadd_pd(_mm512_mul_pd(wd2, d), d, o4));
        }
    }};
}

pub(super) use add_powers;

/// The 8 x 8 transposition of [`super::transpose::lanes_to_rows`]: row l of `rows` (at most eight) is lane l's
/// coordinates ([`transposed`], stored).
#[target_feature(enable = "avx512f")]
pub(super) fn transpose(lanes: &[Lanes; 8], rows: &mut [[f64; 8]]) {
    let t = transposed(std::array::from_fn(|i| load8(&lanes[i])));
    for (row, t) in rows.iter_mut().take(8).zip(t) {
        store8(row, t);
    }
}

/// Register `l` of the result holds element `l` of each of `r`'s eight: an 8 x 8 transposition in three rounds
/// of two-source shuffles (pairs of elements, of pairs, of quads), 24 shuffles in registers instead of the
/// eight gathers the compiler makes of the loop.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn transposed(r: [__m512d; 8]) -> [__m512d; 8] {
    // Round 1: rows 2m and 2m+1 swap their off-diagonal elements of each 2 x 2 block.
    let a: [__m512d; 8] = std::array::from_fn(|i| {
        let (p, q) = (r[i & !1], r[i | 1]);
        if i & 1 == 0 {
            _mm512_unpacklo_pd(p, q)
        } else {
            _mm512_unpackhi_pd(p, q)
        }
    });
    // Round 2: rows i and i+2 swap their off-diagonal pairs of each 4 x 4 block.
    let low = _mm512_set_epi64(13, 12, 5, 4, 9, 8, 1, 0);
    let high = _mm512_set_epi64(15, 14, 7, 6, 11, 10, 3, 2);
    let b: [__m512d; 8] = std::array::from_fn(|i| {
        let (p, q) = (a[i & !2], a[i | 2]);
        _mm512_permutex2var_pd(p, if i & 2 == 0 { low } else { high }, q)
    });
    // Round 3: rows i and i+4 swap their off-diagonal quads.
    std::array::from_fn(|i| {
        let (p, q) = (b[i & !4], b[i | 4]);
        if i & 4 == 0 {
            _mm512_shuffle_f64x2::<0b01_00_01_00>(p, q)
        } else {
            _mm512_shuffle_f64x2::<0b11_10_11_10>(p, q)
        }
    })
}

/// The state of a group into registers: displacements, velocities.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn load_state(state: &State<8>) -> ([__m512d; 8], [__m512d; 8]) {
    let mut u = [_mm512_setzero_pd(); 8];
    let mut v = [_mm512_setzero_pd(); 8];
    for i in 0..8 {
        u[i] = load8(&state.u[i]);
        v[i] = load8(&state.v[i]);
    }
    (u, v)
}

/// Writes the state back, with `|u|` at the tile's end folded into the peak: max_pd keeps the old peak
/// where |u| is NaN, like the portable path.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn finish(state: &mut State<8>, u: &[__m512d; 8], v: &[__m512d; 8]) {
    for i in 0..8 {
        store8(&mut state.u[i], u[i]);
        store8(&mut state.v[i], v[i]);
        let peak = _mm512_max_pd(_mm512_abs_pd(u[i]), load8(&state.peak[i]));
        store8(&mut state.peak[i], peak);
    }
}

/// The dense step (the portable `dense_step`, tile by tile); with a non-empty `trace`, each step's state also goes to
/// `trace` (one row per step of the tile), an extra store that changes no arithmetic. Without `SUMS` the power
/// sums are skipped (`lane_sums` may be empty): the same states, without the 32 stores of each step's sums.
#[target_feature(enable = "avx512f")]
pub(super) fn dense<const SUMS: bool>(
    ops: &Dense<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    let (mut u, mut v) = load_state(state);
    let w = load8(&state.weight);
    let Tile { start, reference, half_a2, .. } = tile;
    let h2 = _mm512_set1_pd(half_a2);
    for (seg, steps) in tile.runs() {
        let p = &ops.transition[seg.pair as usize];
        let r = &ops.velocity_gain[seg.to as usize];
        let h = &ops.forcing[seg.pair as usize];
        for j in steps {
            // Opaque per step: see `split`.
            let (p, r, h) = std::hint::black_box((p, r, h));
            let mut next = [_mm512_setzero_pd(); 8];
            let mut from_velocity = [_mm512_setzero_pd(); 8];
            for i in 0..8 {
                next[i] = load8(&h[i]);
                from_velocity[i] = _mm512_mul_pd(load8(&r[0][i]), v[0]);
            }
            for k in 0..8 {
                for i in 0..8 {
                    next[i] = _mm512_fmadd_pd(load8(&p[k][i]), u[k], next[i]);
                    if k > 0 {
                        from_velocity[i] = _mm512_fmadd_pd(load8(&r[k][i]), v[k], from_velocity[i]);
                    }
                }
            }
            for i in 0..8 {
                next[i] = _mm512_add_pd(next[i], from_velocity[i]);
            }
            for i in 0..8 {
                v[i] = _mm512_sub_pd(_mm512_mul_pd(h2, _mm512_sub_pd(next[i], u[i])), v[i]);
            }
            u = next;
            if SUMS {
                add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start]);
            }
            if traced {
                for i in 0..8 {
                    store8(&mut trace[j - start][i], u[i]);
                }
            }
        }
    }
    finish(state, &u, &v);
}

/// `L . x` as the portable `dot`: four partial products, added in a tree.
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) fn dot(line: &Aligned<[Lanes; 8]>, x: &[__m512d; 8]) -> __m512d {
    let mut part = [_mm512_setzero_pd(); 4];
    for m in 0..4 {
        part[m] = _mm512_fmadd_pd(load8(&line[2 * m + 1]), x[2 * m + 1], _mm512_mul_pd(load8(&line[2 * m]), x[2 * m]));
    }
    _mm512_add_pd(_mm512_add_pd(part[0], part[1]), _mm512_add_pd(part[2], part[3]))
}

/// The split step (the portable `split_step`, tile by tile); `trace` and `SUMS` as for [`dense`].
#[target_feature(enable = "avx512f")]
pub(super) fn split<const SUMS: bool>(
    ops: &SplitLanes<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    let (mut u, mut v) = load_state(state);
    let w = load8(&state.weight);
    let Tile { start, reference, half_a2, .. } = tile;
    let h2 = _mm512_set1_pd(half_a2);
    for (seg, steps) in tile.runs() {
        let pair = seg.pair as usize;
        let (shift, mesh, position_dot) = (&ops.shift[pair], &ops.mesh[pair], &ops.position_dot[pair]);
        let (offset, correction) = (&ops.offset[pair], &ops.correction[seg.to as usize]);
        for j in steps {
            // Opaque per step, so LLVM cannot hoist the ~70 invariant operator loads out of the loop: it
            // would spill them to the stack and the state with them (a store-load round trip on the
            // critical path every step). Loading them from `ops` where they are used costs the same.
            let ops = std::hint::black_box(ops);
            let (shift, mesh, position_dot) = std::hint::black_box((shift, mesh, position_dot));
            let (offset, correction) = std::hint::black_box((offset, correction));
            let s = dot(&ops.line, &u);
            let mut part = [_mm512_setzero_pd(); 4];
            for (m, x) in part.iter_mut().enumerate() {
                let (a, b) = (2 * m, 2 * m + 1);
                *x = _mm512_mul_pd(load8(&position_dot[a]), u[a]);
                *x = _mm512_fmadd_pd(load8(&position_dot[b]), u[b], *x);
                *x = _mm512_fmadd_pd(load8(&ops.velocity_dot[a]), v[a], *x);
                *x = _mm512_fmadd_pd(load8(&ops.velocity_dot[b]), v[b], *x);
            }
            let t = _mm512_add_pd(_mm512_add_pd(part[0], part[1]), _mm512_add_pd(part[2], part[3]));
            let t = _mm512_add_pd(t, load8(offset));
            // Rows read the partner's old state: the state is updated once every increment is known.
            let mut increment = [_mm512_setzero_pd(); 8];
            for i in 0..8 {
                let mut du = _mm512_fmadd_pd(load8(&ops.position_diag[i]), u[i], load8(&shift[i]));
                du = _mm512_fmadd_pd(load8(&ops.position_pair[i]), u[i ^ 1], du);
                du = _mm512_fmadd_pd(load8(&ops.velocity_diag[i]), v[i], du);
                du = _mm512_fmadd_pd(load8(&ops.velocity_pair[i]), v[i ^ 1], du);
                du = _mm512_fmadd_pd(load8(&mesh[i]), s, du);
                increment[i] = _mm512_fnmadd_pd(load8(&correction[i]), t, du);
            }
            for i in 0..8 {
                v[i] = _mm512_fmsub_pd(h2, increment[i], v[i]);
                u[i] = _mm512_add_pd(u[i], increment[i]);
            }
            if SUMS {
                add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start]);
            }
            if traced {
                for i in 0..8 {
                    store8(&mut trace[j - start][i], u[i]);
                }
            }
        }
    }
    finish(state, &u, &v);
}
