//! The backlash mesh in the batch kernel: the split step over the levels `3 l + s` (stiffness level l,
//! contact state s), each lane in its own contact state, found step by step by the fixed-point iteration of
//! [`crate::dynamics::backlash`]: assume the previous step's state, solve, classify the new deflection, and
//! solve again with the class where they differ, until every lane agrees (at most
//! [`MAX_CONTACT_SOLVES`] solves; a lane that has not settled by then is marked and fails its run).
//!
//! Lanes never meet, so re-solving the whole group for the lanes that changed class gives the others the
//! bits of their first solve again. A lane in drive contact uses the linear split's operators (the levels
//! `3 l`, built from the same numbers), in the same order of operations as [`super::portable`]'s split step,
//! so a run that never separates gives the linear kernel's bits. Every multiply-add is an explicit `mul_add`,
//! compiled with the FMA instruction where [`super::portable::tile_fma`] runs.

use super::driver::{Segment, Tile};
use super::lanes::{Aligned, ContactLanes, Coords, Gathered, Lanes, SplitLanes, State, LANES};
use super::portable::{add_powers, dot, tree_sum};
use crate::dynamics::backlash::MAX_CONTACT_SOLVES;
use crate::dynamics::Contact;

/// Each lane's contact state at dynamic component `u`: the class of `delta = L^T u + L^T Qs`, summed in the
/// order of [`crate::uq::qoi::Mesh::deflection`] (plain multiply-adds), so that the state, `contact_loss`
/// and `mesh_force` read the same deflection.
#[inline(always)]
pub(super) fn classify_lanes<const N: usize>(c: &ContactLanes<N>, u: &[Lanes; N]) -> [u8; LANES] {
    std::array::from_fn(|l| {
        let mut sum = 0.0;
        for (line, x) in c.line.iter().zip(u) {
            sum += line[l] * x[l];
        }
        Contact::classify(sum + c.static_deflection[l], c.backlash[l]).index() as u8
    })
}

/// One tile of one backlash group; with a non-empty `trace`, each step's state also goes there, and with empty
/// `lane_sums` no step adds its power sums.
#[inline(always)]
pub(super) fn tile<const N: usize>(
    s: &SplitLanes<N>,
    c: &ContactLanes<N>,
    state: &mut State<N>,
    tile: Tile<'_, N>,
    lane_sums: &mut [Aligned<[[Lanes; N]; 4]>],
    trace: &mut [Coords<N>],
) {
    let (traced, summed) = (!trace.is_empty(), !lane_sums.is_empty());
    let (mut u, mut v) = (state.u.0, state.v.0);
    let w = state.weight.0;
    let Tile { start, reference, half_a2, .. } = tile;
    let states = c.levels * 3;
    for (seg, steps) in tile.runs() {
        let (from_level, to_level) = (seg.pair as usize / c.levels, seg.to as usize);
        for j in steps {
            let from: [usize; LANES] = std::array::from_fn(|l| (from_level * 3 + state.contact[l] as usize) * states);
            let mut assumed = state.contact;
            let mut solves = 0;
            let (next_u, next_v) = loop {
                solves += 1;
                let to: [usize; LANES] = std::array::from_fn(|l| to_level * 3 + assumed[l] as usize);
                let (nu, nv) = step(s, &from, &to, &u, &v, half_a2);
                let class = classify_lanes(c, &nu);
                if class == assumed {
                    break (nu, nv);
                }
                if solves == MAX_CONTACT_SOLVES {
                    for l in 0..LANES {
                        if class[l] != assumed[l] && state.unsettled[l] == 0 {
                            state.unsettled[l] = j + 1;
                        }
                    }
                    break (nu, nv);
                }
                assumed = class;
            };
            state.contact = assumed;
            (u, v) = (next_u, next_v);
            if summed {
                add_powers(&u, &w, &reference[j + 1], &mut lane_sums[j - start]);
            }
            if traced {
                trace[j - start].0 = u;
            }
        }
    }
    // As the portable tile: |u| at the tile's end into the peak, NaN keeping the old peak.
    for (peak, row) in state.peak.iter_mut().zip(&u) {
        for (p, x) in peak.iter_mut().zip(row) {
            let a = x.abs();
            *p = if a > *p { a } else { *p };
        }
    }
    (state.u.0, state.v.0) = (u, v);
}

/// One split step of a group whose lanes each take their own level pair: lane l steps from level `from[l] /
/// states` to level `to[l]` (its pair is `from[l] + to[l]`). The operations of the portable `split_step`, in
/// its order, lane by lane.
#[inline(always)]
fn step<const N: usize>(
    s: &SplitLanes<N>,
    from: &[usize; LANES],
    to: &[usize; LANES],
    u: &[Lanes; N],
    v: &[Lanes; N],
    half_a2: f64,
) -> ([Lanes; N], [Lanes; N]) {
    let pair: [usize; LANES] = std::array::from_fn(|l| from[l] + to[l]);
    let sum = dot(&s.line, u);
    let mut parts = [[0.0; LANES]; N];
    for (m, part) in parts.iter_mut().enumerate().take(N / 2) {
        let (a, b) = (2 * m, 2 * m + 1);
        for l in 0..LANES {
            let position_dot = &s.position_dot[pair[l]];
            let x = position_dot[a][l] * u[a][l];
            let x = position_dot[b][l].mul_add(u[b][l], x);
            let x = s.velocity_dot[a][l].mul_add(v[a][l], x);
            part[l] = s.velocity_dot[b][l].mul_add(v[b][l], x);
        }
    }
    let mut t = tree_sum(&parts[..N / 2]);
    for l in 0..LANES {
        t[l] += s.offset[pair[l]][l];
    }
    let (mut next_u, mut next_v) = (*u, *v);
    for i in 0..N {
        for l in 0..LANES {
            let (shift, mesh, correction) = (&s.shift[pair[l]], &s.mesh[pair[l]], &s.correction[to[l]]);
            let du = s.position_diag[i][l].mul_add(u[i][l], shift[i][l]);
            let du = s.position_pair[i][l].mul_add(u[i ^ 1][l], du);
            let du = s.velocity_diag[i][l].mul_add(v[i][l], du);
            let du = s.velocity_pair[i][l].mul_add(v[i ^ 1][l], du);
            let du = mesh[i][l].mul_add(sum[l], du);
            let increment = (-correction[i][l]).mul_add(t[l], du);
            next_v[i][l] = half_a2.mul_add(increment, -v[i][l]);
            next_u[i][l] += increment;
        }
    }
    (next_u, next_v)
}

/// The operator rows of one level pair (and its destination level) for every lane, as the vector
/// contact kernels read them.
#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
pub(super) struct Rows<'a> {
    pub(super) shift: &'a Coords<8>,
    pub(super) mesh: &'a Coords<8>,
    pub(super) position_dot: &'a Coords<8>,
    pub(super) offset: &'a Aligned<Lanes>,
    pub(super) correction: &'a Coords<8>,
}

#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
impl<'a> Rows<'a> {
    /// The rows of level pair `pair`, with those of its destination level `to`.
    pub(super) fn of(ops: &'a SplitLanes<8>, pair: usize, to: usize) -> Rows<'a> {
        Rows {
            shift: &ops.shift[pair],
            mesh: &ops.mesh[pair],
            position_dot: &ops.position_dot[pair],
            offset: &ops.offset[pair],
            correction: &ops.correction[to],
        }
    }
}

#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
impl Gathered<8> {
    /// Its rows, as the vector kernels' steps read them.
    pub(super) fn rows(&self) -> Rows<'_> {
        let Gathered { shift, mesh, position_dot, offset, correction } = self;
        Rows { shift, mesh, position_dot, offset, correction }
    }
}

/// The contact states of the `W` lanes of a part of a group (the lanes one register of the AVX2 or NEON kernel
/// holds), as `W`-bit lane masks: bit l of `drive` (of `back`) is set where lane l is in drive (back) contact;
/// apart where neither is (as `avx512_contact`'s `States` for all eight).
#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) struct PartStates<const W: usize> {
    pub(super) drive: u8,
    pub(super) back: u8,
}

#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
impl<const W: usize> PartStates<W> {
    /// Every lane of the part.
    const ALL: u8 = ((1_u16 << W) - 1) as u8;

    /// From the states' [`Contact::index`]es, lane by lane.
    pub(super) fn from_indices(index: &[u8]) -> Self {
        let mask = |s: u8| (0..W).filter(|&l| index[l] == s).fold(0, |m, l| m | 1 << l);
        PartStates { drive: mask(0), back: mask(2) }
    }

    /// The state index of lane l (0 drive, 1 apart, 2 back).
    pub(super) fn lane(self, l: usize) -> usize {
        match (self.drive >> l & 1, self.back >> l & 1) {
            (1, _) => 0,
            (_, 1) => 2,
            _ => 1,
        }
    }

    /// The one state every lane is in, if they all are in one.
    pub(super) fn common(self) -> Option<usize> {
        match (self.drive, self.back) {
            (d, _) if d == Self::ALL => Some(0),
            (_, b) if b == Self::ALL => Some(2),
            (0, 0) => Some(1),
            _ => None,
        }
    }
}

/// Which rows a part's solve reads, and the part's gathered rows: the AVX2 and NEON kernels' scheme. While
/// the part's lanes start in one state and are solved in one, the level pair's own rows (memory operands);
/// otherwise each lane's, gathered into the group's buffer once for as long as the states and the segment
/// stay as they are.
#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
pub(super) struct PartRows<const W: usize> {
    /// What the buffer holds: the part, its start and assumed states, and the segment's level pair.
    gathered_for: Option<(usize, PartStates<W>, PartStates<W>, u16)>,
}

#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
impl<const W: usize> PartRows<W> {
    /// Nothing gathered yet (a tile's buffer may hold an earlier tile's rows: they are never read).
    pub(super) fn new() -> Self {
        PartRows { gathered_for: None }
    }

    /// The rows of part `part` (lanes `W part ..`) solved from `contact` into `assumed` in segment `seg` of a
    /// mesh of `levels` stiffness levels; `gather(pairs, to, out)` copies each lane's rows of its level pair and
    /// destination level into `out`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn rows<'g>(
        &mut self,
        ops: &'g SplitLanes<8>,
        held: &'g mut Gathered<8>,
        levels: usize,
        seg: &Segment,
        part: usize,
        contact: PartStates<W>,
        assumed: PartStates<W>,
        gather: impl FnOnce(&[usize; W], &[usize; W], &mut Gathered<8>),
    ) -> Rows<'g> {
        let (from_level, to_level, states) = (seg.pair as usize / levels, seg.to as usize, levels * 3);
        if let (Some(from), Some(to)) = (contact.common(), assumed.common()) {
            return Rows::of(ops, (from_level * 3 + from) * states + to_level * 3 + to, to_level * 3 + to);
        }
        let key = (part, contact, assumed, seg.pair);
        if self.gathered_for != Some(key) {
            let to: [usize; W] = std::array::from_fn(|l| to_level * 3 + assumed.lane(l));
            let pairs: [usize; W] = std::array::from_fn(|l| (from_level * 3 + contact.lane(l)) * states + to[l]);
            gather(&pairs, &to, held);
            self.gathered_for = Some(key);
        }
        held.rows()
    }
}

/// One step of a part's lanes by the fixed-point iteration: `solve(assumed)` solves the step in the states
/// assumed (first `contact`, the states the step starts in) and classifies the result; where the class
/// differs, solve again in it, at most [`MAX_CONTACT_SOLVES`] times. Returns the last solve and the states it
/// was solved in; a lane still unsettled then gets `step + 1` in `unsettled` (its part's `W` entries) unless
/// it has a step there already.
#[cfg_attr(not(any(target_arch = "x86_64", target_arch = "aarch64")), allow(dead_code))]
#[inline(always)]
pub(super) fn settle<const W: usize, T>(
    contact: PartStates<W>,
    unsettled: &mut [usize],
    step: usize,
    mut solve: impl FnMut(PartStates<W>) -> (T, PartStates<W>),
) -> (T, PartStates<W>) {
    let (mut assumed, mut solves) = (contact, 0);
    loop {
        solves += 1;
        let (next, class) = solve(assumed);
        if class == assumed {
            return (next, assumed);
        }
        if solves == MAX_CONTACT_SOLVES {
            let changed = (class.drive ^ assumed.drive) | (class.back ^ assumed.back);
            for (l, unsettled) in unsettled.iter_mut().enumerate().take(W) {
                if changed >> l & 1 == 1 && *unsettled == 0 {
                    *unsettled = step + 1;
                }
            }
            return (next, assumed);
        }
        assumed = class;
    }
}
