//! The backlash tiles in AVX-512: [`super::contact`]'s scheme with the eight lanes of a group in one 512-bit
//! vector per coordinate. Each lane's contact state is a bit of two masks (drive, back; apart is neither), so
//! classifying a step's deflection is two compares into mask registers, and whether every lane agrees with
//! the state it was solved in is a comparison of two bytes.
//!
//! A step's operator rows are each lane's own level pair's. While every lane is in one state (almost every
//! step) they are one pair's rows, read where they are used as [`super::avx512::split`] reads them;
//! otherwise each row is the first pair's, with every other pair's row blended in over that pair's lanes
//! (`vblendmpd` with a lane mask, a select: no arithmetic, no trip through the stack). Either way each lane
//! sees the portable kernel's operations in its order, so the bits are the portable kernel's; lanes never
//! meet, so re-solving the group for the lanes that changed class gives the others their first solve's bits
//! again.
//!
//! Like [`super::avx512`], every function here is a safe `#[target_feature(enable = "avx512f")]` function,
//! entered only where the CPU has been checked (`tile_eight` in [`super::driver`]); the raw pointers are in
//! `avx512`'s `load8` and `store8`.

use super::avx512::{add_powers, dot, finish, load8, load_state, store8};
use super::driver::Tile;
use super::lanes::{Aligned, ContactLanes, Coords, Lanes, SplitLanes, State, LANES};
use crate::dynamics::backlash::MAX_CONTACT_SOLVES;
use std::arch::x86_64::*;

/// The contact state of each lane of a group, as lane masks: bit l of `drive` (of `back`) is set where lane
/// l is in drive (back) contact; apart where neither is.
#[derive(Clone, Copy, PartialEq, Eq)]
struct States {
    drive: __mmask8,
    back: __mmask8,
}

impl States {
    /// From the states' [`Contact::index`](crate::dynamics::Contact::index)es, lane by lane.
    fn from_indices(index: &[u8; LANES]) -> States {
        let mask = |s: u8| (0..LANES).filter(|&l| index[l] == s).fold(0, |m, l| m | 1 << l);
        States { drive: mask(0), back: mask(2) }
    }

    /// The indices back, lane by lane.
    fn indices(self) -> [u8; LANES] {
        std::array::from_fn(|l| match (self.drive >> l & 1, self.back >> l & 1) {
            (1, _) => 0,
            (_, 1) => 2,
            _ => 1,
        })
    }

    /// The lanes in the state of index `s` (0 drive, 1 apart, 2 back).
    fn lanes(self, s: usize) -> __mmask8 {
        match s {
            0 => self.drive,
            2 => self.back,
            _ => !(self.drive | self.back),
        }
    }

    /// The one state every lane is in, if they all are in one.
    fn common(self) -> Option<usize> {
        match (self.drive, self.back) {
            (0xff, _) => Some(0),
            (_, 0xff) => Some(2),
            (0, 0) => Some(1),
            _ => None,
        }
    }

    /// The lanes whose state differs between `self` and `other`.
    fn differ(self, other: States) -> __mmask8 {
        (self.drive ^ other.drive) | (self.back ^ other.back)
    }
}

/// Which table entries a step reads, lane by lane: entry `index[0]` for every lane, overwritten by entry
/// `index[k]` in the lanes of `mask[k]` for `k` in `1..count` (the masks of the entries cover every lane
/// between them, so the first entry's own lanes are what the others leave).
struct Pick {
    index: [usize; 9],
    mask: [__mmask8; 9],
    count: usize,
}

impl Pick {
    /// One entry for every lane.
    fn one(index: usize) -> Pick {
        Pick { index: [index; 9], mask: [0xff; 9], count: 1 }
    }
}

/// The level pairs (`from[l] + to[l]`) and destination levels (`to[l]`) of a step whose lanes start in
/// `contact` and are solved in `assumed`, between stiffness levels `from_level` and `to_level` of a mesh with
/// `states` levels `3 l + s`: one entry per (start state, assumed state) that some lane has.
fn picks(from_level: usize, to_level: usize, states: usize, contact: States, assumed: States) -> (Pick, Pick) {
    let pair = |c: usize, a: usize| (from_level * 3 + c) * states + to_level * 3 + a;
    if let (Some(c), Some(a)) = (contact.common(), assumed.common()) {
        return (Pick::one(pair(c, a)), Pick::one(to_level * 3 + a));
    }
    let (mut pairs, mut to) = (Pick::one(0), Pick::one(0));
    (pairs.count, to.count) = (0, 0);
    for a in 0..3 {
        let lanes = assumed.lanes(a);
        if lanes == 0 {
            continue;
        }
        (to.index[to.count], to.mask[to.count]) = (to_level * 3 + a, lanes);
        to.count += 1;
        for c in 0..3 {
            let both = lanes & contact.lanes(c);
            if both != 0 {
                (pairs.index[pairs.count], pairs.mask[pairs.count]) = (pair(c, a), both);
                pairs.count += 1;
            }
        }
    }
    (pairs, to)
}

/// Row `i` of the table entries `pick` names, lane by lane: with `MIXED` false, of its first entry only
/// (every lane reads it: a plain load, which folds into the multiply-add that uses it).
#[target_feature(enable = "avx512f")]
#[inline]
fn row<const MIXED: bool>(table: &[Coords<8>], pick: &Pick, i: usize) -> __m512d {
    let mut x = load8(&table[pick.index[0]][i]);
    if MIXED {
        for k in 1..pick.count {
            x = _mm512_mask_blend_pd(pick.mask[k], x, load8(&table[pick.index[k]][i]));
        }
    }
    x
}

/// [`row`] of a table of single rows (the offsets).
#[target_feature(enable = "avx512f")]
#[inline]
fn single<const MIXED: bool>(table: &[Aligned<Lanes>], pick: &Pick) -> __m512d {
    let mut x = load8(&table[pick.index[0]]);
    if MIXED {
        for k in 1..pick.count {
            x = _mm512_mask_blend_pd(pick.mask[k], x, load8(&table[pick.index[k]]));
        }
    }
    x
}

/// The split step of the portable `split_step` (and `avx512::split`) with each lane's rows of the level pairs
/// `pairs` and the destination levels `to`.
#[target_feature(enable = "avx512f")]
#[inline]
fn step<const MIXED: bool>(
    ops: &SplitLanes<8>,
    pairs: &Pick,
    to: &Pick,
    u: &[__m512d; 8],
    v: &[__m512d; 8],
    h2: __m512d,
) -> ([__m512d; 8], [__m512d; 8]) {
    let s = dot(&ops.line, u);
    let mut part = [_mm512_setzero_pd(); 4];
    for (m, x) in part.iter_mut().enumerate() {
        let (a, b) = (2 * m, 2 * m + 1);
        *x = _mm512_mul_pd(row::<MIXED>(&ops.position_dot, pairs, a), u[a]);
        *x = _mm512_fmadd_pd(row::<MIXED>(&ops.position_dot, pairs, b), u[b], *x);
        *x = _mm512_fmadd_pd(load8(&ops.velocity_dot[a]), v[a], *x);
        *x = _mm512_fmadd_pd(load8(&ops.velocity_dot[b]), v[b], *x);
    }
    let t = _mm512_add_pd(_mm512_add_pd(part[0], part[1]), _mm512_add_pd(part[2], part[3]));
    let t = _mm512_add_pd(t, single::<MIXED>(&ops.offset, pairs));
    // Rows read the partner's old state: the state is updated once every increment is known.
    let mut increment = [_mm512_setzero_pd(); 8];
    for (i, x) in increment.iter_mut().enumerate() {
        let mut du = _mm512_fmadd_pd(load8(&ops.position_diag[i]), u[i], row::<MIXED>(&ops.shift, pairs, i));
        du = _mm512_fmadd_pd(load8(&ops.position_pair[i]), u[i ^ 1], du);
        du = _mm512_fmadd_pd(load8(&ops.velocity_diag[i]), v[i], du);
        du = _mm512_fmadd_pd(load8(&ops.velocity_pair[i]), v[i ^ 1], du);
        du = _mm512_fmadd_pd(row::<MIXED>(&ops.mesh, pairs, i), s, du);
        *x = _mm512_fnmadd_pd(row::<MIXED>(&ops.correction, to, i), t, du);
    }
    let (mut next_u, mut next_v) = (*u, *v);
    for i in 0..8 {
        next_v[i] = _mm512_fmsub_pd(h2, increment[i], v[i]);
        next_u[i] = _mm512_add_pd(u[i], increment[i]);
    }
    (next_u, next_v)
}

/// The contact state of each lane at `u`, as `contact::classify_lanes` finds it: the deflection summed with
/// plain multiplies and adds in coordinate order, `>= 0` drive, else `<= -b` back, else apart (NaN included,
/// as there: it fails both ordered compares).
#[target_feature(enable = "avx512f")]
#[inline]
fn classify(c: &ContactLanes<8>, u: &[__m512d; 8]) -> States {
    let mut sum = _mm512_setzero_pd();
    for (i, x) in u.iter().enumerate() {
        sum = _mm512_add_pd(sum, _mm512_mul_pd(load8(&c.line[i]), *x));
    }
    let delta = _mm512_add_pd(sum, load8(&c.static_deflection));
    let minus_b = _mm512_sub_pd(_mm512_setzero_pd(), load8(&c.backlash));
    // `0 - b` is `-b` exactly, except that b = 0 gives +0 where `-b` is -0: the same compare either way.
    let drive = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(delta, _mm512_setzero_pd());
    let back = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(delta, minus_b) & !drive;
    States { drive, back }
}

/// One tile of one backlash group (see the module doc); with a non-empty `trace`, each step's state also
/// goes there.
#[target_feature(enable = "avx512f")]
pub(super) fn tile(
    ops: &SplitLanes<8>,
    c: &ContactLanes<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let traced = !trace.is_empty();
    let states = c.levels * 3;
    let (mut u, mut v) = load_state(state);
    let w = load8(&state.weight);
    let Tile { start, reference, half_a2, .. } = tile;
    let h2 = _mm512_set1_pd(half_a2);
    let mut contact = States::from_indices(&state.contact);
    for (seg, steps) in tile.runs() {
        let (from_level, to_level) = (seg.pair as usize / c.levels, seg.to as usize);
        for j in steps {
            let mut assumed = contact;
            let mut solves = 0;
            let (next_u, next_v) = loop {
                solves += 1;
                let (pairs, to) = picks(from_level, to_level, states, contact, assumed);
                let (nu, nv) = if pairs.count == 1 {
                    step::<false>(ops, &pairs, &to, &u, &v, h2)
                } else {
                    step::<true>(ops, &pairs, &to, &u, &v, h2)
                };
                let class = classify(c, &nu);
                if class == assumed {
                    break (nu, nv);
                }
                if solves == MAX_CONTACT_SOLVES {
                    let changed = class.differ(assumed);
                    for l in 0..LANES {
                        if changed >> l & 1 == 1 && state.unsettled[l] == 0 {
                            state.unsettled[l] = j + 1;
                        }
                    }
                    break (nu, nv);
                }
                assumed = class;
            };
            contact = assumed;
            (u, v) = (next_u, next_v);
            add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start]);
            if traced {
                for i in 0..8 {
                    store8(&mut trace[j - start][i], u[i]);
                }
            }
        }
    }
    state.contact = contact.indices();
    finish(state, &u, &v);
}
