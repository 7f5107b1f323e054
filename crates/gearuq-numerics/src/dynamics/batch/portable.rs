//! The portable kernels: a group's steps as plain loops over coordinates and lanes, for every N and for
//! CPUs without AVX-512 or AVX2. Every multiply-add that the vector kernels fuse is an explicit `mul_add` here,
//! and every sum runs in the same order, so all give the same bits.
//!
//! `mul_add` is one instruction only where the build has FMA: x86-64's baseline has none, so there each one
//! would be a call to the library's `fma` (correctly rounded, so the same bits, but about 30 times slower).
//! [`tile_fma`] is the same loops compiled with the FMA target feature, run where the CPU has it; aarch64
//! always has FMA, so there [`tile`] has the instruction inline.

use super::driver::{Segment, Tile};
use super::lanes::{Aligned, Coords, Dense, Group, Lanes, Ops, SplitLanes, LANES};

/// One tile of one group, segment by segment; with a non-empty `trace`, each step's state also goes to `trace` (one row
/// per step of the tile), a copy that changes no arithmetic. Without `SUMS` a linear group adds no power sums
/// (`lane_sums` may be empty); a backlash group adds them unless `lane_sums` is empty.
#[inline(always)]
pub(super) fn tile<const N: usize, const SUMS: bool>(
    g: &mut Group<N>,
    tile: Tile<'_, N>,
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
    trace: &mut [Coords<N>],
) {
    let traced = !trace.is_empty();
    let Group { ops, state, .. } = g;
    if let Ops::Contact(s, c) = ops {
        return super::contact::tile(s, c, state, tile, lane_sums, trace);
    }
    let (mut u, mut v) = (state.u.0, state.v.0);
    let w = state.weight.0;
    let Tile { start, reference, half_a2, .. } = tile;
    for (seg, steps) in tile.runs() {
        for j in steps {
            match ops {
                Ops::Dense(d) => dense_step(d, seg, &mut u, &mut v, half_a2),
                Ops::Split(s) => split_step(s, seg, &mut u, &mut v, half_a2),
                Ops::Contact(..) => unreachable!("run by `contact::tile`"),
            }
            if SUMS {
                add_powers(&u, &w, &reference[j + 1], &mut lane_sums[j - start]);
            }
            if traced {
                trace[j - start].0 = u;
            }
        }
    }
    // Divergence is judged on |u| at tile ends: exponential growth cannot pass the bound and fall back within
    // a tile, and checking every step would cost a register file the step loop needs.
    for (peak, row) in state.peak.iter_mut().zip(&u) {
        for (p, x) in peak.iter_mut().zip(row) {
            let a = x.abs();
            *p = if a > *p { a } else { *p };
        }
    }
    (state.u.0, state.v.0) = (u, v);
}

/// [`tile`] compiled with the FMA instruction (and the AVX it implies): every `mul_add` inlined as a
/// `vfmadd`. Callers check the CPU first (`portable_tile` in `dispatch.rs`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
pub(super) fn tile_fma<const N: usize, const SUMS: bool>(
    g: &mut Group<N>,
    tile: Tile<'_, N>,
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
    trace: &mut [Coords<N>],
) {
    self::tile::<N, SUMS>(g, tile, lane_sums, trace)
}

/// Adds one point's weighted powers of `u - reference` into its block of the tile.
#[inline(always)]
pub(super) fn add_powers<const N: usize>(
    u: &[Lanes; N],
    w: &Lanes,
    rf: &[f64; N],
    block: &mut Aligned<[[Lanes; N]; 4]>,
) {
    let [s1, s2, s3, s4] = &mut block.0;
    for i in 0..N {
        for l in 0..LANES {
            let d = u[i][l] - rf[i];
            let wd = w[l] * d;
            let wd2 = wd * d;
            s1[i][l] += wd;
            s2[i][l] += wd2;
            s3[i][l] = wd2.mul_add(d, s3[i][l]);
            s4[i][l] = (wd2 * d).mul_add(d, s4[i][l]);
        }
    }
}

/// One dense step of a group: `u' = P u + R v + f`, the position and velocity terms in separate chains.
#[inline(always)]
fn dense_step<const N: usize>(d: &Dense<N>, seg: &Segment, u: &mut [Lanes; N], v: &mut [Lanes; N], half_a2: f64) {
    let p = &d.transition[seg.pair as usize];
    let r = &d.velocity_gain[seg.to as usize];
    let mut next = d.forcing[seg.pair as usize].0;
    let mut from_velocity = [[0.0; LANES]; N];
    for i in 0..N {
        for l in 0..LANES {
            from_velocity[i][l] = r[0][i][l] * v[0][l];
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            next[i][l] = p[0][i][l].mul_add(u[0][l], next[i][l]);
        }
    }
    // Column k > 0 of both products (column 0 of R began the velocity chain): the branch out of the lane loop.
    for k in 1..N {
        for i in 0..N {
            for l in 0..LANES {
                next[i][l] = p[k][i][l].mul_add(u[k][l], next[i][l]);
                from_velocity[i][l] = r[k][i][l].mul_add(v[k][l], from_velocity[i][l]);
            }
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            next[i][l] += from_velocity[i][l];
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            v[i][l] = half_a2 * (next[i][l] - u[i][l]) - v[i][l];
        }
    }
    *u = next;
}

/// `L . x` per lane: the N/2 partial products `L_2m x_2m + L_2m+1 x_2m+1`, added in [`tree_sum`]'s order.
#[inline(always)]
pub(super) fn dot<const N: usize>(line: &[Lanes; N], x: &[Lanes; N]) -> Lanes {
    let mut parts = [[0.0; LANES]; N];
    for m in 0..N / 2 {
        for l in 0..LANES {
            parts[m][l] = line[2 * m + 1][l].mul_add(x[2 * m + 1][l], line[2 * m][l] * x[2 * m][l]);
        }
    }
    tree_sum(&parts[..N / 2])
}

/// One split step of a group: the [module doc](super)'s formula, [`Fused::step`](super::split::Fused::step)
/// lane by lane.
#[inline(always)]
fn split_step<const N: usize>(s: &SplitLanes<N>, seg: &Segment, u: &mut [Lanes; N], v: &mut [Lanes; N], half_a2: f64) {
    let pair = seg.pair as usize;
    let (shift, mesh, position_dot) = (&s.shift[pair], &s.mesh[pair], &s.position_dot[pair]);
    let (offset, correction) = (&s.offset[pair], &s.correction[seg.to as usize]);
    let sum = dot(&s.line, u);
    let mut parts = [[0.0; LANES]; N];
    for (m, part) in parts.iter_mut().enumerate().take(N / 2) {
        let (a, b) = (2 * m, 2 * m + 1);
        for l in 0..LANES {
            let x = position_dot[a][l] * u[a][l];
            let x = position_dot[b][l].mul_add(u[b][l], x);
            let x = s.velocity_dot[a][l].mul_add(v[a][l], x);
            part[l] = s.velocity_dot[b][l].mul_add(v[b][l], x);
        }
    }
    let mut t = tree_sum(&parts[..N / 2]);
    for l in 0..LANES {
        t[l] += offset[l];
    }
    let mut increment = [[0.0; LANES]; N];
    for i in 0..N {
        for l in 0..LANES {
            let du = s.position_diag[i][l].mul_add(u[i][l], shift[i][l]);
            let du = s.position_pair[i][l].mul_add(u[i ^ 1][l], du);
            let du = s.velocity_diag[i][l].mul_add(v[i][l], du);
            let du = s.velocity_pair[i][l].mul_add(v[i ^ 1][l], du);
            let du = mesh[i][l].mul_add(sum[l], du);
            increment[i][l] = (-correction[i][l]).mul_add(t[l], du);
        }
    }
    for i in 0..N {
        for l in 0..LANES {
            v[i][l] = half_a2.mul_add(increment[i][l], -v[i][l]);
            u[i][l] += increment[i][l];
        }
    }
}

/// The pairwise sum, lane by lane, of N/2 partial dot products, in a fixed tree (every kernel adds in this
/// order; [`tree_sum_deep`] defines it). The gear's four parts, `(p0 + p1) + (p2 + p3)`, and the shorter cases
/// are written out so that the sum inlines into the kernel: LLVM inlines no recursive function, and a call per
/// step would also keep the lanes from being vectorised.
#[inline(always)]
pub(super) fn tree_sum(parts: &[Lanes]) -> Lanes {
    match parts {
        [] => [0.0; LANES],
        [p] => *p,
        [p0, p1] => add_lanes(p0, p1),
        [p0, p1, p2, p3] => add_lanes(&add_lanes(p0, p1), &add_lanes(p2, p3)),
        _ => tree_sum_deep(parts),
    }
}

/// The tree of [`tree_sum`] for any length: the sum of the first `len / 2` parts plus the sum of the rest.
fn tree_sum_deep(parts: &[Lanes]) -> Lanes {
    match parts.len() {
        0 => [0.0; LANES],
        1 => parts[0],
        n => add_lanes(&tree_sum_deep(&parts[..n / 2]), &tree_sum_deep(&parts[n / 2..])),
    }
}

/// `a + b`, lane by lane.
#[inline(always)]
fn add_lanes(a: &Lanes, b: &Lanes) -> Lanes {
    std::array::from_fn(|l| a[l] + b[l])
}
