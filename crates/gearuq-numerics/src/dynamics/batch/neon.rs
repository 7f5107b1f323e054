//! The N = 8 tiles in NEON (aarch64), one system per lane, two lanes per 128-bit vector: a group of eight
//! lanes runs as four quarters of two, one after the other over the tile. As in [`super::avx2`], lanes never
//! meet inside a kernel, so each lane sees the portable tiles' exact sequence of operations (`vfmaq_f64` and
//! `vfmsq_f64` where they have `mul_add`, plain ones elsewhere) and its power sums the same order of additions:
//! the same bits as every other kernel.
//!
//! Every function here is a safe `#[target_feature(enable = "neon")]` function (as `avx2`'s are for AVX2),
//! callable from the rest of the crate only inside an `unsafe` block; NEON is in the baseline of every aarch64
//! target, so `tile_eight` in `dispatch.rs` has nothing to check at run time. The only raw pointers are in [`load2`] and [`store2`], over `&[f64; 2]` and `&mut [f64; 2]`. Thirty-two
//! vector registers hold a quarter's state (u and v, eight each) with room for the operators, so the split
//! step keeps the AVX2 kernel's order: both increments of a coordinate pair, then its update.

use super::driver::Tile;
use super::lanes::{Aligned, Coords, Dense, Lanes, SplitLanes, State};
use std::arch::aarch64::*;

/// Lanes `2 q .. 2 q + 2` of a row (`q` is 0 to 3).
#[inline(always)]
fn quarter(row: &Lanes, q: usize) -> &[f64; 2] {
    &row.as_chunks::<2>().0[q]
}

/// Lanes `2 q .. 2 q + 2` of a row, to write.
#[inline(always)]
pub(super) fn quarter_mut(row: &mut Lanes, q: usize) -> &mut [f64; 2] {
    &mut row.as_chunks_mut::<2>().0[q]
}

/// Two lanes into a register.
#[target_feature(enable = "neon")]
#[inline]
fn load2(x: &[f64; 2]) -> float64x2_t {
    // SAFETY: `x` refers to two initialised f64s, exactly the 16 bytes the load reads; `vld1q_f64` asks for
    // no alignment beyond an f64's, which the reference has.
    unsafe { vld1q_f64(x.as_ptr()) }
}

/// A register into two lanes.
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn store2(x: &mut [f64; 2], value: float64x2_t) {
    // SAFETY: `x` is an exclusive reference to two f64s, exactly the 16 bytes the store writes, aligned as an
    // f64, which is all `vst1q_f64` asks for.
    unsafe { vst1q_f64(x.as_mut_ptr(), value) }
}

/// Quarter `q` of a row into a register.
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn load(row: &Lanes, q: usize) -> float64x2_t {
    load2(quarter(row, q))
}

/// `a * b + c`, fused (AVX's `fmadd(a, b, c)`, the portable `a.mul_add(b, c)`).
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn fmadd(a: float64x2_t, b: float64x2_t, c: float64x2_t) -> float64x2_t {
    vfmaq_f64(c, a, b)
}

/// `c - a * b`, fused (AVX's `fnmadd(a, b, c)`, the portable `(-a).mul_add(b, c)`: negating is exact).
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn fnmadd(a: float64x2_t, b: float64x2_t, c: float64x2_t) -> float64x2_t {
    vfmsq_f64(c, a, b)
}

/// Adds step `j`'s weighted powers of `u - reference` into quarter `q` of its block of the tile (the portable
/// `add_powers`). A macro, so that it is always inlined into the step loop (see `avx512`'s).
macro_rules! add_powers {
    ($u:expr, $w:expr, $rf:expr, $block:expr, $q:expr) => {{
        let (u, w, rf, q): (&[float64x2_t; 8], float64x2_t, &[f64; 8], usize) = ($u, $w, $rf, $q);
        let block: &mut Aligned<[[Lanes; 8]; 4]> = $block;
        let [s1, s2, s3, s4] = &mut block.0;
        for i in 0..8 {
            let d = vsubq_f64(u[i], vdupq_n_f64(rf[i]));
            let wd = vmulq_f64(w, d);
            let wd2 = vmulq_f64(wd, d);
            let (o1, o2, o3, o4) = (load(&s1[i], q), load(&s2[i], q), load(&s3[i], q), load(&s4[i], q));
            store2(quarter_mut(&mut s1[i], q), vaddq_f64(o1, wd));
            store2(quarter_mut(&mut s2[i], q), vaddq_f64(o2, wd2));
            store2(quarter_mut(&mut s3[i], q), fmadd(wd2, d, o3));
            store2(quarter_mut(&mut s4[i], q), fmadd(vmulq_f64(wd2, d), d, o4));
        }
    }};
}
pub(super) use add_powers;

/// Quarter `q` of the state of a group into registers: displacements, velocities.
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn load_state(state: &State<8>, q: usize) -> ([float64x2_t; 8], [float64x2_t; 8]) {
    let mut u = [vdupq_n_f64(0.0); 8];
    let mut v = [vdupq_n_f64(0.0); 8];
    for i in 0..8 {
        u[i] = load(&state.u[i], q);
        v[i] = load(&state.v[i], q);
    }
    (u, v)
}

/// Writes quarter `q` of the state back, with `|u|` at the tile's end folded into the peak as the portable
/// `if a > p { a } else { p }`: a compare and a select, so a NaN |u| keeps the old peak (NEON's own max would
/// return the NaN, and its maxNum would differ where the peak is NaN).
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn finish(state: &mut State<8>, u: &[float64x2_t; 8], v: &[float64x2_t; 8], q: usize) {
    for i in 0..8 {
        store2(quarter_mut(&mut state.u[i], q), u[i]);
        store2(quarter_mut(&mut state.v[i], q), v[i]);
        let (a, p) = (vabsq_f64(u[i]), load(&state.peak[i], q));
        store2(quarter_mut(&mut state.peak[i], q), vbslq_f64(vcgtq_f64(a, p), a, p));
    }
}

/// The dense step (the portable `dense_step`, tile by tile), one quarter of the lanes after the other; with
/// a non-empty `trace`, each step's state also goes there, an extra store that changes no arithmetic; without
/// `SUMS` no power sums (`lane_sums` may be empty).
#[target_feature(enable = "neon")]
pub(super) fn dense<const SUMS: bool>(
    ops: &Dense<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    for q in 0..4 {
        let (mut u, mut v) = load_state(state, q);
        let w = load(&state.weight, q);
        let Tile { start, reference, half_a2, .. } = tile;
        let h2 = vdupq_n_f64(half_a2);
        for (seg, steps) in tile.runs() {
            let p = &ops.transition[seg.pair as usize];
            let r = &ops.velocity_gain[seg.to as usize];
            let f = &ops.forcing[seg.pair as usize];
            for j in steps {
                let mut next = [vdupq_n_f64(0.0); 8];
                let mut from_velocity = [vdupq_n_f64(0.0); 8];
                for i in 0..8 {
                    next[i] = load(&f[i], q);
                    from_velocity[i] = vmulq_f64(load(&r[0][i], q), v[0]);
                }
                for k in 0..8 {
                    for i in 0..8 {
                        next[i] = fmadd(load(&p[k][i], q), u[k], next[i]);
                        if k > 0 {
                            from_velocity[i] = fmadd(load(&r[k][i], q), v[k], from_velocity[i]);
                        }
                    }
                }
                for i in 0..8 {
                    next[i] = vaddq_f64(next[i], from_velocity[i]);
                }
                for i in 0..8 {
                    v[i] = vsubq_f64(vmulq_f64(h2, vsubq_f64(next[i], u[i])), v[i]);
                }
                u = next;
                if SUMS {
                    add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start], q);
                }
                if traced {
                    for i in 0..8 {
                        store2(quarter_mut(&mut trace[j - start][i], q), u[i]);
                    }
                }
            }
        }
        finish(state, &u, &v, q);
    }
}

/// `L . x` as the portable `dot`: four partial products, added in a tree.
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn dot(line: &Aligned<[Lanes; 8]>, x: &[float64x2_t; 8], q: usize) -> float64x2_t {
    let mut part = [vdupq_n_f64(0.0); 4];
    for m in 0..4 {
        let low = vmulq_f64(load(&line[2 * m], q), x[2 * m]);
        part[m] = fmadd(load(&line[2 * m + 1], q), x[2 * m + 1], low);
    }
    vaddq_f64(vaddq_f64(part[0], part[1]), vaddq_f64(part[2], part[3]))
}

/// The split step's two increments of the coordinate pair `(2 m, 2 m + 1)` (the portable `split_step`'s
/// `increment` rows), from the old state `u`, `v`, the mesh dot product `s` and the correction's `t`.
#[target_feature(enable = "neon")]
#[inline]
#[allow(clippy::too_many_arguments)]
pub(super) fn pair_increments(
    ops: &SplitLanes<8>,
    shift: &Coords<8>,
    mesh: &Coords<8>,
    correction: &Coords<8>,
    u: &[float64x2_t; 8],
    v: &[float64x2_t; 8],
    s: float64x2_t,
    t: float64x2_t,
    m: usize,
    q: usize,
) -> [float64x2_t; 2] {
    [2 * m, 2 * m + 1].map(|i| {
        let mut du = fmadd(load(&ops.position_diag[i], q), u[i], load(&shift[i], q));
        du = fmadd(load(&ops.position_pair[i], q), u[i ^ 1], du);
        du = fmadd(load(&ops.velocity_diag[i], q), v[i], du);
        du = fmadd(load(&ops.velocity_pair[i], q), v[i ^ 1], du);
        du = fmadd(load(&mesh[i], q), s, du);
        fnmadd(load(&correction[i], q), t, du)
    })
}

/// The split step's correction term `t` (the portable `split_step`'s `t`): the position and velocity dot
/// products in a tree, plus the offset.
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn correction_term(
    ops: &SplitLanes<8>,
    position_dot: &Coords<8>,
    offset: &Aligned<Lanes>,
    u: &[float64x2_t; 8],
    v: &[float64x2_t; 8],
    q: usize,
) -> float64x2_t {
    let mut part = [vdupq_n_f64(0.0); 4];
    for (m, x) in part.iter_mut().enumerate() {
        let (a, b) = (2 * m, 2 * m + 1);
        *x = vmulq_f64(load(&position_dot[a], q), u[a]);
        *x = fmadd(load(&position_dot[b], q), u[b], *x);
        *x = fmadd(load(&ops.velocity_dot[a], q), v[a], *x);
        *x = fmadd(load(&ops.velocity_dot[b], q), v[b], *x);
    }
    let t = vaddq_f64(vaddq_f64(part[0], part[1]), vaddq_f64(part[2], part[3]));
    vaddq_f64(t, load(offset, q))
}

/// Applies a pair's increments: `v' = half_a2 x - v` fused (the portable `half_a2.mul_add(x, -v)`), `u' = u + x`.
#[target_feature(enable = "neon")]
#[inline]
pub(super) fn update_pair(
    u: &mut [float64x2_t; 8],
    v: &mut [float64x2_t; 8],
    increment: [float64x2_t; 2],
    h2: float64x2_t,
    m: usize,
) {
    for (x, i) in increment.into_iter().zip([2 * m, 2 * m + 1]) {
        v[i] = fmadd(h2, x, vnegq_f64(v[i]));
        u[i] = vaddq_f64(u[i], x);
    }
}

/// The split step (the portable `split_step`, tile by tile), one quarter of the lanes after the other; `trace`
/// and `SUMS` as for [`dense`].
#[target_feature(enable = "neon")]
pub(super) fn split<const SUMS: bool>(
    ops: &SplitLanes<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    for q in 0..4 {
        let (mut u, mut v) = load_state(state, q);
        let w = load(&state.weight, q);
        let Tile { start, reference, half_a2, .. } = tile;
        let h2 = vdupq_n_f64(half_a2);
        for (seg, steps) in tile.runs() {
            let pair = seg.pair as usize;
            let (shift, mesh, position_dot) = (&ops.shift[pair], &ops.mesh[pair], &ops.position_dot[pair]);
            let (offset, correction) = (&ops.offset[pair], &ops.correction[seg.to as usize]);
            for j in steps {
                let s = dot(&ops.line, &u, q);
                let t = correction_term(ops, position_dot, offset, &u, &v, q);
                for m in 0..4 {
                    // The two rows of a pair read the pair's old state: both increments come before the update.
                    let increment = pair_increments(ops, shift, mesh, correction, &u, &v, s, t, m, q);
                    update_pair(&mut u, &mut v, increment, h2, m);
                }
                if SUMS {
                    add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start], q);
                }
                if traced {
                    for i in 0..8 {
                        store2(quarter_mut(&mut trace[j - start][i], q), u[i]);
                    }
                }
            }
        }
        finish(state, &u, &v, q);
    }
}
