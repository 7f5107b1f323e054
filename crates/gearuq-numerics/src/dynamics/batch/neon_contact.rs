//! The backlash tiles in NEON (aarch64): [`super::contact`]'s scheme, two lanes per 128-bit vector, a group as
//! four quarters one after the other (as [`super::neon`] runs the linear split step). Each quarter finds its
//! lanes' contact states on its own: lanes never meet, so re-solving a quarter for the lanes that changed class
//! gives the other lane its first solve's bits again, and every lane sees the portable kernel's operations in
//! its order (the same bits).
//!
//! As in [`super::avx2_contact`]: while the quarter's two lanes are in one state the step reads that level
//! pair's rows as memory operands; otherwise each lane's rows are copied into a buffer (two lanes: plain
//! copies, no arithmetic), kept while the states stay as they are. Every function is a safe
//! `#[target_feature(enable = "neon")]` function, entered from `tile_eight` in `dispatch.rs` (NEON is in every
//! aarch64 target's baseline); the raw pointers are in `neon`'s load and store helpers.

use super::contact::{settle, PartRows, PartStates, Rows};
use super::driver::Tile;
use super::lanes::{Aligned, ContactLanes, Coords, Gathered, Lanes, SplitLanes, State};
use super::neon::{
    add_powers, correction_term, dot, finish, fmadd, load, load_state, pair_increments, quarter_mut, store2,
    update_pair,
};
use std::arch::aarch64::*;

/// The contact states of a quarter's two lanes.
type QuarterStates = PartStates<2>;

/// Quarter q of `rows[index[l]]` (lane l of the quarter) into quarter q of `out`, for every row: copies, so
/// the bits are the rows' own.
fn gather_table(rows: &[Coords<8>], index: &[usize; 2], q: usize, out: &mut Coords<8>) {
    for (i, row) in out.iter_mut().enumerate() {
        for (l, &k) in index.iter().enumerate() {
            row[2 * q + l] = rows[k][i][2 * q + l];
        }
    }
}

/// Quarter q of each lane's rows of the level pairs `pair` and destination levels `to` into `out`.
#[inline(never)]
fn gather(ops: &SplitLanes<8>, pair: &[usize; 2], to: &[usize; 2], q: usize, out: &mut Gathered<8>) {
    gather_table(&ops.shift, pair, q, &mut out.shift);
    gather_table(&ops.mesh, pair, q, &mut out.mesh);
    gather_table(&ops.position_dot, pair, q, &mut out.position_dot);
    gather_table(&ops.correction, to, q, &mut out.correction);
    for (l, &k) in pair.iter().enumerate() {
        out.offset[2 * q + l] = ops.offset[k][2 * q + l];
    }
}

/// The split step of the portable `split_step` (and `neon::split`) from the rows of `o`, quarter q: every
/// increment from the old state, then the update, into a copy (a re-solve starts again from `u`, `v`).
#[target_feature(enable = "neon")]
#[inline]
fn step(
    ops: &SplitLanes<8>,
    o: &Rows<'_>,
    u: &[float64x2_t; 8],
    v: &[float64x2_t; 8],
    q: usize,
    h2: float64x2_t,
) -> ([float64x2_t; 8], [float64x2_t; 8]) {
    let s = dot(&ops.line, u, q);
    let t = correction_term(ops, o.position_dot, o.offset, u, v, q);
    let (mut next_u, mut next_v) = (*u, *v);
    for m in 0..4 {
        let increment = pair_increments(ops, o.shift, o.mesh, o.correction, u, v, s, t, m, q);
        update_pair(&mut next_u, &mut next_v, increment, h2, m);
    }
    (next_u, next_v)
}

/// The contact state of each lane of quarter q at `u`, as `contact::classify_lanes` finds it: the deflection
/// summed with plain multiplies and adds in coordinate order, `>= 0` drive, `<= -b` back, else apart (NaN
/// included, as there: both ordered compares are false for it).
#[target_feature(enable = "neon")]
#[inline]
fn classify(c: &ContactLanes<8>, u: &[float64x2_t; 8], q: usize) -> QuarterStates {
    let mut sum = vdupq_n_f64(0.0);
    for (i, x) in u.iter().enumerate() {
        sum = vaddq_f64(sum, vmulq_f64(load(&c.line[i], q), *x));
    }
    let delta = vaddq_f64(sum, load(&c.static_deflection, q));
    let minus_b = vnegq_f64(load(&c.backlash, q));
    let drive = lane_bits(vcgeq_f64(delta, vdupq_n_f64(0.0)));
    let back = lane_bits(vcleq_f64(delta, minus_b)) & !drive;
    QuarterStates { drive, back }
}

/// A comparison's two lanes as the bits of a 2-bit mask.
#[target_feature(enable = "neon")]
#[inline]
fn lane_bits(m: uint64x2_t) -> u8 {
    (vgetq_lane_u64::<0>(m) & 1 | (vgetq_lane_u64::<1>(m) & 1) << 1) as u8
}

/// One tile of one backlash group (see the module doc); with a non-empty `trace`, each step's state also
/// goes there, and with empty `lane_sums` no step adds its power sums.
#[target_feature(enable = "neon")]
pub(super) fn tile(
    ops: &SplitLanes<8>,
    c: &ContactLanes<8>,
    state: &mut State<8>,
    tile: Tile<'_, 8>,
    lane_sums: &mut [Aligned<[[Lanes; 8]; 4]>],
    trace: &mut [Coords<8>],
) {
    let (traced, summed) = (!trace.is_empty(), !lane_sums.is_empty());
    // The group's buffer of gathered rows, kept across its tiles (see `avx512_contact::tile`).
    let mut held = state.gathered.take().unwrap_or_else(Gathered::boxed);
    let mut picked = PartRows::new();
    for q in 0..4 {
        let (mut u, mut v) = load_state(state, q);
        let w = load(&state.weight, q);
        let Tile { start, reference, half_a2, .. } = tile;
        let h2 = vdupq_n_f64(half_a2);
        let mut contact = QuarterStates::from_indices(&state.contact[2 * q..2 * q + 2]);
        for (seg, steps) in tile.runs() {
            for j in steps {
                let unsettled = &mut state.unsettled[2 * q..2 * q + 2];
                let ((next_u, next_v), assumed) = settle(contact, unsettled, j, |assumed| {
                    // Opaque per solve: see `avx512_contact::tile`.
                    let (ops, c) = std::hint::black_box((ops, c));
                    let rows = picked.rows(ops, &mut held, c.levels, seg, q, contact, assumed, |pairs, to, out| {
                        gather(ops, pairs, to, q, out)
                    });
                    let (nu, nv) = step(ops, &rows, &u, &v, q, h2);
                    let class = classify(c, &nu, q);
                    ((nu, nv), class)
                });
                contact = assumed;
                (u, v) = (next_u, next_v);
                if summed {
                    add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start], q);
                }
                if traced {
                    for i in 0..8 {
                        store2(quarter_mut(&mut trace[j - start][i], q), u[i]);
                    }
                }
            }
        }
        for l in 0..2 {
            state.contact[2 * q + l] = contact.lane(l) as u8;
        }
        finish(state, &u, &v, q);
    }
    state.gathered = Some(held);
}
