//! The backlash tiles in AVX-512: [`super::contact`]'s scheme with the eight lanes of a group in one 512-bit
//! vector per coordinate. Each lane's contact state is a bit of two masks (drive, back; apart is neither), so
//! classifying a step's deflection is two compares into mask registers, and whether every lane agrees with
//! the state it was solved in is a comparison of two bytes.
//!
//! A step's operator rows are each lane's own level pair's. The step loop is [`super::avx512::split`]'s
//! with a classification after each solve. While every lane is in one state and is solved in one, the rows
//! are that level pair's, memory operands of the multiply-adds. Where the lanes read two level pairs (lanes
//! in two states that stay in them, and almost every re-solve: some lanes moving to another state), each
//! row is both pairs' rows read in place and a select over the second pair's lanes (`vblendmpd` with a lane
//! mask: no arithmetic). Lanes in two states keep them for a step or two on average between changes, so
//! gathering them into a buffer first (what three or more pairs still do, [`gather`], kept while the states
//! stay as they are) cost more than it saved. Either way each lane sees the portable kernel's operations in
//! its order, so the bits are the portable kernel's; lanes never meet, so re-solving the group for the lanes
//! that changed class gives the others their first solve's bits again.
//!
//! The steps that keep every lane's state run in [`steady`], a loop with no call in it: the state stays in
//! its 16 registers, and a step only computes its increment until its class is confirmed, so a re-solve
//! starts from the old state without a second copy of it (with both copies live, and [`gather`]'s call in
//! the loop, LLVM kept the state on the stack).
//!
//! Like [`super::avx512`], every function here is a safe `#[target_feature(enable = "avx512f")]` function,
//! entered only where the CPU has been checked (`tile_eight` in `dispatch.rs`); the raw pointers are in
//! `avx512`'s `load8` and `store8`.

use super::avx512::{add_powers, dot, finish, load8, load_state, store8};
use super::contact::Rows;
use super::driver::Tile;
use super::lanes::{Aligned, ContactLanes, Coords, Gathered, Lanes, SplitLanes, State, LANES};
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

/// Row `a`, or in the lanes of `lanes` row `b` when `BLEND` (a select: the bits are the rows' own).
#[target_feature(enable = "avx512f")]
#[inline]
fn pick<const BLEND: bool>(lanes: __mmask8, a: &Lanes, b: &Lanes) -> __m512d {
    if BLEND {
        _mm512_mask_blend_pd(lanes, load8(a), load8(b))
    } else {
        load8(a)
    }
}

/// The increment `du` of the portable `split_step` (and `avx512::split`) with the rows `r` in every lane, or
/// with `BLEND` the rows `other` in the lanes of `lanes` (lanes in two states, each pair's rows read in place:
/// a step of lanes in two states costs two loads and a select per row instead of a gather into a buffer).
/// Only the increment: the state moves (`advance`) once the contact state it was solved in is confirmed, so
/// that a re-solve starts from `u` and `v` still in registers, with no second copy of the state to spill.
#[target_feature(enable = "avx512f")]
#[inline]
fn increment<const BLEND: bool>(
    ops: &SplitLanes<8>,
    (r, other, lanes): (&Rows<'_>, &Rows<'_>, __mmask8),
    u: &[__m512d; 8],
    v: &[__m512d; 8],
) -> [__m512d; 8] {
    macro_rules! row {
        ($field:ident, $i:expr) => {
            pick::<BLEND>(lanes, &r.$field[$i], &other.$field[$i])
        };
    }
    let s = dot(&ops.line, u);
    let mut part = [_mm512_setzero_pd(); 4];
    for (m, x) in part.iter_mut().enumerate() {
        let (a, b) = (2 * m, 2 * m + 1);
        *x = _mm512_mul_pd(row!(position_dot, a), u[a]);
        *x = _mm512_fmadd_pd(row!(position_dot, b), u[b], *x);
        *x = _mm512_fmadd_pd(load8(&ops.velocity_dot[a]), v[a], *x);
        *x = _mm512_fmadd_pd(load8(&ops.velocity_dot[b]), v[b], *x);
    }
    let t = _mm512_add_pd(_mm512_add_pd(part[0], part[1]), _mm512_add_pd(part[2], part[3]));
    let t = _mm512_add_pd(t, pick::<BLEND>(lanes, r.offset, other.offset));
    // Rows read the partner's old state: the state is updated once every increment is known.
    let mut increment = [_mm512_setzero_pd(); 8];
    for (i, x) in increment.iter_mut().enumerate() {
        let mut du = _mm512_fmadd_pd(load8(&ops.position_diag[i]), u[i], row!(shift, i));
        du = _mm512_fmadd_pd(load8(&ops.position_pair[i]), u[i ^ 1], du);
        du = _mm512_fmadd_pd(load8(&ops.velocity_diag[i]), v[i], du);
        du = _mm512_fmadd_pd(load8(&ops.velocity_pair[i]), v[i ^ 1], du);
        du = _mm512_fmadd_pd(row!(mesh, i), s, du);
        *x = _mm512_fnmadd_pd(row!(correction, i), t, du);
    }
    increment
}

/// The state after a step of increment `du`: the portable `split_step`'s update.
#[target_feature(enable = "avx512f")]
#[inline]
fn advance(u: &mut [__m512d; 8], v: &mut [__m512d; 8], du: &[__m512d; 8], h2: __m512d) {
    for i in 0..8 {
        v[i] = _mm512_fmsub_pd(h2, du[i], v[i]);
        u[i] = _mm512_add_pd(u[i], du[i]);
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

/// The level pairs (`from[l] + to[l]`) and destination levels (`to[l]`) of a step whose lanes start in
/// `contact` and are solved in `assumed`, between stiffness levels `from_level` and `to_level` of a mesh with
/// `states` levels `3 l + s`: one entry per (start state, assumed state) that some lane has.
fn picks(from_level: usize, to_level: usize, states: usize, contact: States, assumed: States) -> (Pick, Pick) {
    let empty = || Pick { index: [0; 9], mask: [0; 9], count: 0 };
    let (mut pairs, mut to) = (empty(), empty());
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
                let pair = (from_level * 3 + c) * states + to_level * 3 + a;
                (pairs.index[pairs.count], pairs.mask[pairs.count]) = (pair, both);
                pairs.count += 1;
            }
        }
    }
    (pairs, to)
}

/// Each lane's rows of the entries of `table` that `pick` names into `out`: the first entry's rows, with
/// every other entry's blended in over its lanes (in registers, then one full store per row: a load of a row
/// just written with a masked store would wait for it, where a full store forwards).
#[target_feature(enable = "avx512f")]
#[inline]
fn gather_table(table: &[Coords<8>], pick: &Pick, out: &mut Coords<8>) {
    let first = &table[pick.index[0]];
    let mut x = [_mm512_setzero_pd(); 8];
    for i in 0..8 {
        x[i] = load8(&first[i]);
    }
    for k in 1..pick.count {
        let (entry, lanes) = (&table[pick.index[k]], pick.mask[k]);
        for i in 0..8 {
            x[i] = _mm512_mask_blend_pd(lanes, x[i], load8(&entry[i]));
        }
    }
    for i in 0..8 {
        store8(&mut out[i], x[i]);
    }
}

/// Fills `out` with each lane's rows of the level pairs `pairs` and destination levels `to`.
#[target_feature(enable = "avx512f")]
#[inline(never)]
fn gather(ops: &SplitLanes<8>, pairs: &Pick, to: &Pick, out: &mut Gathered<8>) {
    gather_table(&ops.shift, pairs, &mut out.shift);
    gather_table(&ops.mesh, pairs, &mut out.mesh);
    gather_table(&ops.position_dot, pairs, &mut out.position_dot);
    gather_table(&ops.correction, to, &mut out.correction);
    let mut offset = load8(&ops.offset[pairs.index[0]]);
    for k in 1..pairs.count {
        offset = _mm512_mask_blend_pd(pairs.mask[k], offset, load8(&ops.offset[pairs.index[k]]));
    }
    store8(&mut out.offset, offset);
}

/// The contact state of each lane at `u + du` (the state a step of increment `du` reaches), as
/// `contact::classify_lanes` finds it: the deflection summed with plain multiplies and adds in coordinate
/// order, `>= 0` drive, else `<= -b` back, else apart (NaN included, as there: it fails both ordered
/// compares). `u + du` is formed here as [`advance`] forms it, so the bits are those of the moved state.
#[target_feature(enable = "avx512f")]
#[inline]
fn classify(c: &ContactLanes<8>, u: &[__m512d; 8], du: &[__m512d; 8]) -> States {
    let mut sum = _mm512_setzero_pd();
    for i in 0..8 {
        sum = _mm512_add_pd(sum, _mm512_mul_pd(load8(&c.line[i]), _mm512_add_pd(u[i], du[i])));
    }
    let delta = _mm512_add_pd(sum, load8(&c.static_deflection));
    // `0 - b` is `-b` exactly, except that b = 0 gives +0 where `-b` is -0: the same compare either way.
    let minus_b = _mm512_sub_pd(_mm512_setzero_pd(), load8(&c.backlash));
    let drive = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(delta, _mm512_setzero_pd());
    let back = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(delta, minus_b) & !drive;
    States { drive, back }
}

/// Where a tile's steps run: the group's state in registers, its weights and the step's constant, and
/// where each step's point goes.
struct Walk<'t, 's> {
    u: [__m512d; 8],
    v: [__m512d; 8],
    w: __m512d,
    h2: __m512d,
    start: usize,
    reference: &'t [[f64; 8]],
    lane_sums: &'s mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &'s mut [Coords<8>],
}

impl Walk<'_, '_> {
    /// Takes step `j` with the increment `du`: the state moves, its point goes into the sums (unless there
    /// are none: the driver adds a bunch of groups' sums from their traces) and the trace.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn take(&mut self, j: usize, du: &[__m512d; 8]) {
        advance(&mut self.u, &mut self.v, du, self.h2);
        if !self.lane_sums.is_empty() {
            add_powers!(&self.u, self.w, &self.reference[j + 1], &mut self.lane_sums[j - self.start]);
        }
        if !self.trace.is_empty() {
            for i in 0..8 {
                store8(&mut self.trace[j - self.start][i], self.u[i]);
            }
        }
    }
}

/// The operator rows of one segment's steps: its levels, and the rows gathered for lanes in different states
/// with the (start, assumed) states they were gathered for, kept while those stay as they are (lanes stay
/// apart for many steps, and a step's re-solves are few).
struct SegmentRows {
    from_level: usize,
    to_level: usize,
    states: usize,
    gathered_for: Option<(States, States)>,
}

impl SegmentRows {
    /// The rows of a step that leaves every lane in the state it starts in, when the lanes are in exactly two
    /// states: the rows of the first lanes' level pair, those of the others', and the others' lanes.
    fn two_states<'g>(&self, ops: &'g SplitLanes<8>, contact: States) -> Option<(Rows<'g>, Rows<'g>, __mmask8)> {
        // The states present, in index order (as `picks` lists them).
        let present = (0..3).filter(|&s| contact.lanes(s) != 0);
        let (mut first, mut second, mut more) = (None, None, false);
        for s in present {
            match (first, second) {
                (None, _) => first = Some(s),
                (Some(_), None) => second = Some(s),
                _ => more = true,
            }
        }
        let (Some(a), Some(b), false) = (first, second, more) else {
            return None;
        };
        let SegmentRows { from_level, to_level, states, .. } = *self;
        let rows = |s: usize| Rows::of(ops, (from_level * 3 + s) * states + to_level * 3 + s, to_level * 3 + s);
        Some((rows(a), rows(b), contact.lanes(b)))
    }

    /// The rows of a step whose lanes start in `contact` and are solved in `assumed`, when the lanes read
    /// exactly two level pairs: the first pair's rows, the second's, and the second's lanes. A re-solve
    /// where lanes of one state move to another (almost every re-solve) is one of these, as is a step of lanes
    /// in two states that stay in them.
    fn two_pairs<'g>(
        &self,
        ops: &'g SplitLanes<8>,
        contact: States,
        assumed: States,
    ) -> Option<(Rows<'g>, Rows<'g>, __mmask8)> {
        if contact == assumed {
            return self.two_states(ops, contact);
        }
        let (pairs, _) = picks(self.from_level, self.to_level, self.states, contact, assumed);
        if pairs.count != 2 {
            return None;
        }
        // A pair `(from_level * 3 + c) * states + to_level * 3 + a` ends in state a of level to_level: its
        // destination's index is the pair's remainder by `states`.
        let rows = |pair: usize| Rows::of(ops, pair, pair % self.states);
        Some((rows(pairs.index[0]), rows(pairs.index[1]), pairs.mask[1]))
    }

    /// The rows of a step whose lanes start in `contact` and are solved in `assumed`: one level pair's own rows
    /// where every lane shares both, else each lane's gathered into `held`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn rows<'g>(
        &mut self,
        ops: &'g SplitLanes<8>,
        held: &'g mut Gathered<8>,
        contact: States,
        assumed: States,
    ) -> Rows<'g> {
        let SegmentRows { from_level, to_level, states, .. } = *self;
        match (contact.common(), assumed.common()) {
            (Some(from), Some(to)) => {
                Rows::of(ops, (from_level * 3 + from) * states + to_level * 3 + to, to_level * 3 + to)
            }
            _ => {
                if self.gathered_for != Some((contact, assumed)) {
                    let (pairs, to) = picks(from_level, to_level, states, contact, assumed);
                    gather(ops, &pairs, &to, held);
                    self.gathered_for = Some((contact, assumed));
                }
                held.rows()
            }
        }
    }
}

/// Takes the steps `steps` while every lane's step ends in the state `contact` it started in (solved with
/// `rows`, that state's), and returns the first step that does not, untaken, with the states its solve
/// found. The loop of almost every step: nothing in it is a call, so the state stays in registers (a call,
/// like [`gather`]'s, would have every vector register saved around it).
#[target_feature(enable = "avx512f")]
#[inline]
fn steady<const BLEND: bool>(
    walk: &mut Walk<'_, '_>,
    ops: &SplitLanes<8>,
    c: &ContactLanes<8>,
    rows: (&Rows<'_>, &Rows<'_>, __mmask8),
    contact: States,
    steps: std::ops::Range<usize>,
) -> Option<(usize, States)> {
    for j in steps {
        // Opaque per step, so LLVM cannot hoist the ~60 invariant operator rows out of the loop into registers
        // it does not have (see `avx512::split`): they stay memory operands.
        let (ops, c, rows) = std::hint::black_box((ops, c, rows));
        let du = increment::<BLEND>(ops, rows, &walk.u, &walk.v);
        let class = classify(c, &walk.u, &du);
        if class != contact {
            return Some((j, class));
        }
        walk.take(j, &du);
    }
    None
}

/// One tile of one backlash group (see the module doc); with a non-empty `trace`, each step's state also
/// goes there, and with empty `lane_sums` no step adds its power sums.
#[target_feature(enable = "avx512f")]
pub(super) fn tile(
    ops: &SplitLanes<8>,
    c: &ContactLanes<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let (u, v) = load_state(state);
    let Tile { start, reference, half_a2, .. } = tile;
    let (w, h2) = (load8(&state.weight), _mm512_set1_pd(half_a2));
    let mut walk = Walk { u, v, w, h2, start, reference, lane_sums, trace };
    let mut contact = States::from_indices(&state.contact);
    // The group's own buffer, kept across its tiles: zeroing one per tile (16 steps) was 2 % of a backlash run.
    let mut held = state.gathered.take().unwrap_or_else(Gathered::boxed);
    for (seg, steps) in tile.runs() {
        let (from_level, to_level) = (seg.pair as usize / c.levels, seg.to as usize);
        let mut segment = SegmentRows { from_level, to_level, states: c.levels * 3, gathered_for: None };
        let mut j = steps.start;
        while j < steps.end {
            let found = match segment.two_pairs(ops, contact, contact) {
                Some((a, b, lanes)) => steady::<true>(&mut walk, ops, c, (&a, &b, lanes), contact, j..steps.end),
                None => {
                    let rows = segment.rows(ops, &mut held, contact, contact);
                    steady::<false>(&mut walk, ops, c, (&rows, &rows, 0), contact, j..steps.end)
                }
            };
            let Some((k, found)) = found else {
                break;
            };
            // Step k's solve left some lane's state: solve it again in the states found, until they agree.
            let (mut assumed, mut solves) = (found, 1);
            let du = loop {
                solves += 1;
                let (ops, c) = std::hint::black_box((ops, c));
                let du = match segment.two_pairs(ops, contact, assumed) {
                    Some((a, b, lanes)) => increment::<true>(ops, (&a, &b, lanes), &walk.u, &walk.v),
                    None => {
                        let rows = segment.rows(ops, &mut held, contact, assumed);
                        increment::<false>(ops, (&rows, &rows, 0), &walk.u, &walk.v)
                    }
                };
                let class = classify(c, &walk.u, &du);
                if class == assumed {
                    break du;
                }
                if solves == MAX_CONTACT_SOLVES {
                    let changed = class.differ(assumed);
                    for l in 0..LANES {
                        if changed >> l & 1 == 1 && state.unsettled[l] == 0 {
                            state.unsettled[l] = k + 1;
                        }
                    }
                    break du;
                }
                assumed = class;
            };
            contact = assumed;
            walk.take(k, &du);
            j = k + 1;
        }
    }
    state.contact = contact.indices();
    state.gathered = Some(held);
    finish(state, &walk.u, &walk.v);
}
