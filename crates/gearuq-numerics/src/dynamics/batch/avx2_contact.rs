//! The backlash tiles in AVX2 with FMA: [`super::contact`]'s scheme, four lanes per 256-bit vector, a group
//! as two halves one after the other (as [`super::avx2`] runs the linear split step). Each half finds its
//! lanes' contact states on its own: lanes never meet, so re-solving a half for the lanes that changed class
//! gives the others their first solve's bits again, and every lane sees the portable kernel's operations in
//! its order (the same bits).
//!
//! As in [`super::avx512_contact`]: while the half's lanes are all in one state the step reads that level
//! pair's rows as memory operands; otherwise each lane's rows are gathered (the first lane's, blended with the
//! rows of every other pair the half's lanes take: a select, no arithmetic) into a buffer, kept while the
//! states stay as they are. Like [`super::avx2`], every function is a safe
//! `#[target_feature(enable = "avx2,fma")]` function, entered only where the CPU has been checked
//! (`tile_eight` in `dispatch.rs`); the raw pointers are in `avx2`'s load and store helpers.

use super::avx2::{add_powers, dot, finish, half_mut, load, load_state, store4};
use super::contact::{settle, PartRows, PartStates, Rows};
use super::driver::Tile;
use super::lanes::{Aligned, ContactLanes, Coords, Gathered, Lanes, SplitLanes, State};
use std::arch::x86_64::*;

/// The contact states of a half's four lanes.
type HalfStates = PartStates<4>;

/// All ones in the lanes `select` picks, zero elsewhere: a blend mask.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn lane_mask(select: [bool; 4]) -> __m256d {
    let m = |b: bool| if b { -1_i64 } else { 0 };
    _mm256_castsi256_pd(_mm256_set_epi64x(m(select[3]), m(select[2]), m(select[1]), m(select[0])))
}

/// Half h of `rows[index[l]]` (lane l) into half h of `out`, for every row i.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn gather_table(rows: &[Coords<8>], index: &[usize; 4], h: usize, out: &mut Coords<8>) {
    let mut x = [_mm256_setzero_pd(); 8];
    for (i, x) in x.iter_mut().enumerate() {
        *x = load(&rows[index[0]][i], h);
    }
    for l in 1..4 {
        if index[..l].contains(&index[l]) {
            continue;
        }
        let mask = lane_mask(std::array::from_fn(|k| index[k] == index[l]));
        for (i, x) in x.iter_mut().enumerate() {
            *x = _mm256_blendv_pd(*x, load(&rows[index[l]][i], h), mask);
        }
    }
    for (i, x) in x.into_iter().enumerate() {
        store4(half_mut(&mut out[i], h), x);
    }
}

/// Half h of each lane's rows of the level pairs `pair` and destination levels `to` into `out`.
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
fn gather(ops: &SplitLanes<8>, pair: &[usize; 4], to: &[usize; 4], h: usize, out: &mut Gathered<8>) {
    gather_table(&ops.shift, pair, h, &mut out.shift);
    gather_table(&ops.mesh, pair, h, &mut out.mesh);
    gather_table(&ops.position_dot, pair, h, &mut out.position_dot);
    gather_table(&ops.correction, to, h, &mut out.correction);
    let mut x = load(&ops.offset[pair[0]], h);
    for l in 1..4 {
        if !pair[..l].contains(&pair[l]) {
            let mask = lane_mask(std::array::from_fn(|k| pair[k] == pair[l]));
            x = _mm256_blendv_pd(x, load(&ops.offset[pair[l]], h), mask);
        }
    }
    store4(half_mut(&mut out.offset, h), x);
}

/// The split step of the portable `split_step` (and `avx2::split`) from the rows of `o`, half h.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn step(
    ops: &SplitLanes<8>,
    o: &Rows<'_>,
    u: &[__m256d; 8],
    v: &[__m256d; 8],
    h: usize,
    h2: __m256d,
) -> ([__m256d; 8], [__m256d; 8]) {
    let s = dot(&ops.line, u, h);
    let mut part = [_mm256_setzero_pd(); 4];
    for (m, x) in part.iter_mut().enumerate() {
        let (a, b) = (2 * m, 2 * m + 1);
        *x = _mm256_mul_pd(load(&o.position_dot[a], h), u[a]);
        *x = _mm256_fmadd_pd(load(&o.position_dot[b], h), u[b], *x);
        *x = _mm256_fmadd_pd(load(&ops.velocity_dot[a], h), v[a], *x);
        *x = _mm256_fmadd_pd(load(&ops.velocity_dot[b], h), v[b], *x);
    }
    let t = _mm256_add_pd(_mm256_add_pd(part[0], part[1]), _mm256_add_pd(part[2], part[3]));
    let t = _mm256_add_pd(t, load(o.offset, h));
    let (mut next_u, mut next_v) = (*u, *v);
    for i in 0..8 {
        let mut du = _mm256_fmadd_pd(load(&ops.position_diag[i], h), u[i], load(&o.shift[i], h));
        du = _mm256_fmadd_pd(load(&ops.position_pair[i], h), u[i ^ 1], du);
        du = _mm256_fmadd_pd(load(&ops.velocity_diag[i], h), v[i], du);
        du = _mm256_fmadd_pd(load(&ops.velocity_pair[i], h), v[i ^ 1], du);
        du = _mm256_fmadd_pd(load(&o.mesh[i], h), s, du);
        let increment = _mm256_fnmadd_pd(load(&o.correction[i], h), t, du);
        next_v[i] = _mm256_fmsub_pd(h2, increment, v[i]);
        next_u[i] = _mm256_add_pd(u[i], increment);
    }
    (next_u, next_v)
}

/// The contact state of each lane of half h at `u`, as `contact::classify_lanes` finds it: the deflection
/// summed with plain multiplies and adds in coordinate order, `>= 0` drive, `<= -b` back, else apart (NaN
/// included, as there).
#[target_feature(enable = "avx2,fma")]
#[inline]
fn classify(c: &ContactLanes<8>, u: &[__m256d; 8], h: usize) -> HalfStates {
    let mut sum = _mm256_setzero_pd();
    for (i, x) in u.iter().enumerate() {
        sum = _mm256_add_pd(sum, _mm256_mul_pd(load(&c.line[i], h), *x));
    }
    let delta = _mm256_add_pd(sum, load(&c.static_deflection, h));
    let minus_b = _mm256_xor_pd(load(&c.backlash, h), _mm256_set1_pd(-0.0));
    let drive = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GE_OQ>(delta, _mm256_setzero_pd())) as u8;
    let back = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(delta, minus_b)) as u8 & !drive;
    HalfStates { drive, back }
}

/// One tile of one backlash group (see the module doc); with a non-empty `trace`, each step's state also
/// goes there, and with empty `lane_sums` no step adds its power sums.
#[target_feature(enable = "avx2,fma")]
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
    for h in 0..2 {
        let (mut u, mut v) = load_state(state, h);
        let w = load(&state.weight, h);
        let Tile { start, reference, half_a2, .. } = tile;
        let h2 = _mm256_set1_pd(half_a2);
        let mut contact = HalfStates::from_indices(&state.contact[4 * h..4 * h + 4]);
        for (seg, steps) in tile.runs() {
            for j in steps {
                let unsettled = &mut state.unsettled[4 * h..4 * h + 4];
                let ((next_u, next_v), assumed) = settle(contact, unsettled, j, |assumed| {
                    // Opaque per solve: see `avx512_contact::tile`.
                    let (ops, c) = std::hint::black_box((ops, c));
                    let rows = picked.rows(ops, &mut held, c.levels, seg, h, contact, assumed, |pairs, to, out| {
                        gather(ops, pairs, to, h, out)
                    });
                    let (nu, nv) = step(ops, &rows, &u, &v, h, h2);
                    let class = classify(c, &nu, h);
                    ((nu, nv), class)
                });
                contact = assumed;
                (u, v) = (next_u, next_v);
                if summed {
                    add_powers!(&u, w, &reference[j + 1], &mut lane_sums[j - start], h);
                }
                if traced {
                    for i in 0..8 {
                        store4(half_mut(&mut trace[j - start][i], h), u[i]);
                    }
                }
            }
        }
        for l in 0..4 {
            state.contact[4 * h + l] = contact.lane(l) as u8;
        }
        finish(state, &u, &v, h);
    }
    state.gathered = Some(held);
}
