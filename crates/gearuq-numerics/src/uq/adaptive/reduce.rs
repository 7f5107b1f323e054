//! A lane group's contribution to a box's sums at one point, vectorised across the assessed columns.
//!
//! [`Acc::add_point`] takes one node at a time and was the solver's largest cost through the batch kernel:
//! per lane and point it gathered the columns and added them into the sums column after column in scalar code.
//! Here a group's lanes are gathered into rows first (one per lane) and each row is added into the point's sums
//! with the columns as the vector (the loops are compiled for AVX-512 and AVX2 as well). Every entry still
//! receives its nodes one by one in node order, with the same expressions (plain multiplies and adds, no
//! fused multiply-add), so the sums are bit for bit those of [`Acc::add_point`] whatever the build
//! (`adaptive::reduce::tests`).

use multiversion::multiversion;

use super::evaluate::{Acc, Node};
use super::Context;
use crate::dynamics::batch::{lanes_to_rows, LANES};

/// The weights of a lane group's nodes, lane by lane, as its sums take them.
pub(super) struct GroupWeights {
    /// The Kronrod weight of each lane's node.
    pub(super) kronrod: Vec<f64>,
    /// Per germ k, each lane's weight with Gauss in germ k and Kronrod in the others (germ-major).
    pub(super) gauss: Vec<Vec<f64>>,
    /// The lanes whose node lies in the outer band.
    pub(super) outer: Vec<usize>,
}

impl GroupWeights {
    /// The weights of `nodes`, one per lane (at most [`LANES`]).
    pub(super) fn new(nodes: &[&Node]) -> Self {
        debug_assert!(nodes.len() <= LANES);
        let dim = nodes.first().map_or(0, |n| n.gk.len());
        GroupWeights {
            kronrod: nodes.iter().map(|n| n.wk).collect(),
            gauss: (0..dim).map(|m| nodes.iter().map(|n| n.gk[m]).collect()).collect(),
            outer: nodes.iter().enumerate().filter(|(_, n)| n.outer).map(|(l, _)| l).collect(),
        }
    }

    /// How many lanes hold a node.
    pub(super) fn used(&self) -> usize {
        self.kronrod.len()
    }
}

impl Acc {
    /// Adds the group's rows (`rows`: one row of the assessed columns per lane, lane-major, as many as the
    /// group has nodes) at `point` into the sums: [`Acc::add_point`] for each lane in turn, the rows turned
    /// into deviations in place. With `overwrite` (the box's first group) the point's sums are written as if
    /// they held zeros, whatever they hold.
    pub(super) fn add_rows(
        &mut self,
        ctx: &Context,
        point: usize,
        weights: &GroupWeights,
        rows: &mut [f64],
        overwrite: bool,
    ) {
        let columns = ctx.columns;
        let at = point * columns;
        let rows = &mut rows[..weights.used() * columns];
        let reference = &ctx.reference[at..at + columns];
        let (k, g) = ((&mut self.k1[..], &mut self.k2[..]), (&mut self.g1[..], &mut self.g2[..]));
        add_group(rows, reference, weights, at, k, g, overwrite);
        for &l in &weights.outer {
            raise_peaks(&mut self.peak, &rows[l * columns..(l + 1) * columns]);
        }
    }
}

/// `peak[c] = max(peak[c], |d[c]|)`: each column's peak deviation at outer nodes (the maximum of the same
/// values whatever their order, NaN left out, so the group peaks taken from these at the end are those of a
/// node-by-node loop); compiled for AVX-512 and AVX2 as well.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn raise_peaks(peak: &mut [f64], d: &[f64]) {
    for (p, d) in peak.iter_mut().zip(d) {
        *p = p.max(d.abs());
    }
}

/// Gathers the `outputs` coordinates of a group's first `used` lanes into `rows`, one row per lane (the kernel
/// hands the state coordinate by coordinate): all of them in order, the common case, as a fixed-size
/// transposition (the gear's in [`lanes_to_rows`], in shuffles; other sizes as the compiler vectorises it).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn gather_rows<const N: usize>(lanes: &[[f64; LANES]; N], outputs: &[usize], used: usize, rows: &mut [f64]) {
    let all = outputs.len() == N && outputs.iter().enumerate().all(|(c, &i)| c == i);
    if let (true, Some(eight)) = (all, (lanes as &dyn std::any::Any).downcast_ref::<[[f64; LANES]; 8]>()) {
        let (whole, _) = rows.as_chunks_mut::<8>();
        lanes_to_rows(eight, &mut whole[..used]);
    } else if all {
        for (l, row) in rows.as_chunks_mut::<N>().0.iter_mut().take(used).enumerate() {
            for c in 0..N {
                row[c] = lanes[c][l];
            }
        }
    } else if !outputs.is_empty() {
        for (l, row) in rows.chunks_exact_mut(outputs.len()).take(used).enumerate() {
            for (x, &i) in row.iter_mut().zip(outputs) {
                *x = lanes[i][l];
            }
        }
    }
}

/// Columns taken together: one AVX-512 vector (two AVX2 ones).
const BLOCK: usize = 8;

/// The block of `s` from `first`.
#[inline(always)]
fn block(s: &mut [f64], first: usize) -> &mut [f64; BLOCK] {
    (&mut s[first..first + BLOCK]).try_into().expect("a whole block")
}

/// The sums' block of `s` from `first` to add into: zeros when `overwrite` (`0.0 + x` then gives the bits of
/// adding into zeroed sums, `-0.0` included), else what it holds.
#[inline(always)]
fn start(s: &mut [f64], first: usize, overwrite: bool) -> [f64; BLOCK] {
    if overwrite {
        [0.0; BLOCK]
    } else {
        *block(s, first)
    }
}

/// Turns each row (lane-major, `reference.len()` columns) into its deviation `d` from `reference` and adds it
/// with its lane's Kronrod weight `w` into `k` at `at` (`w d` and `w d d`) and with its Gauss-in-one-germ
/// weights into `g` (skipping the lanes of weight zero, as [`Acc::add_point`] does: a diverged lane's NaN
/// stays out), lane after lane. Whole blocks of columns keep their sums in registers over the lanes; the
/// columns beyond the last whole block go one lane at a time through memory. With `overwrite`, the sums at
/// `at` are taken as zeros whatever they hold (the box's first group: no pass of zeros over the box's sums).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn add_group(
    rows: &mut [f64],
    reference: &[f64],
    weights: &GroupWeights,
    at: usize,
    k: (&mut [f64], &mut [f64]),
    g: (&mut [Vec<f64>], &mut [Vec<f64>]),
    overwrite: bool,
) {
    let columns = reference.len();
    let whole = columns - columns % BLOCK;
    if overwrite && whole < columns {
        let tail = at + whole..at + columns;
        k.0[tail.clone()].fill(0.0);
        k.1[tail.clone()].fill(0.0);
        for sums in g.0.iter_mut().chain(g.1.iter_mut()) {
            sums[tail.clone()].fill(0.0);
        }
    }
    if let ([gauss], [g1], [g2]) = (&weights.gauss[..], &mut g.0[..], &mut g.1[..]) {
        // One germ, the common case: the Kronrod and the Gauss sums in one loop over the lanes (four chains of
        // adds in flight instead of two, each still taking the lanes in order).
        for first in (0..whole).step_by(BLOCK) {
            let r: [f64; BLOCK] = reference[first..first + BLOCK].try_into().expect("a whole block");
            let (mut k1, mut k2) = (start(k.0, at + first, overwrite), start(k.1, at + first, overwrite));
            let (mut s1, mut s2) = (start(g1, at + first, overwrite), start(g2, at + first, overwrite));
            for ((row, &w), &wg) in rows.chunks_exact_mut(columns).zip(&weights.kronrod).zip(gauss) {
                let d = block(row, first);
                for c in 0..BLOCK {
                    d[c] -= r[c];
                    k1[c] += w * d[c];
                    k2[c] += w * d[c] * d[c];
                }
                if wg != 0.0 {
                    for c in 0..BLOCK {
                        s1[c] += wg * d[c];
                        s2[c] += wg * d[c] * d[c];
                    }
                }
            }
            (*block(k.0, at + first), *block(k.1, at + first)) = (k1, k2);
            (*block(g1, at + first), *block(g2, at + first)) = (s1, s2);
        }
        if whole < columns {
            add_tail(rows, reference, weights, at, k, g);
        }
        return;
    }
    for first in (0..whole).step_by(BLOCK) {
        let r: [f64; BLOCK] = reference[first..first + BLOCK].try_into().expect("a whole block");
        let (mut k1, mut k2) = (start(k.0, at + first, overwrite), start(k.1, at + first, overwrite));
        for (row, &w) in rows.chunks_exact_mut(columns).zip(&weights.kronrod) {
            let d = block(row, first);
            for c in 0..BLOCK {
                d[c] -= r[c];
                k1[c] += w * d[c];
                k2[c] += w * d[c] * d[c];
            }
        }
        (*block(k.0, at + first), *block(k.1, at + first)) = (k1, k2);
        for ((gauss, g1), g2) in weights.gauss.iter().zip(g.0.iter_mut()).zip(g.1.iter_mut()) {
            let (mut s1, mut s2) = (start(g1, at + first, overwrite), start(g2, at + first, overwrite));
            for (row, &w) in rows.chunks_exact_mut(columns).zip(gauss) {
                if w == 0.0 {
                    continue;
                }
                let d = block(row, first);
                for c in 0..BLOCK {
                    s1[c] += w * d[c];
                    s2[c] += w * d[c] * d[c];
                }
            }
            (*block(g1, at + first), *block(g2, at + first)) = (s1, s2);
        }
    }
    if whole < columns {
        add_tail(rows, reference, weights, at, k, g);
    }
}

/// [`add_group`]'s columns beyond the last whole block, one lane at a time through memory.
#[inline(always)]
fn add_tail(
    rows: &mut [f64],
    reference: &[f64],
    weights: &GroupWeights,
    at: usize,
    k: (&mut [f64], &mut [f64]),
    g: (&mut [Vec<f64>], &mut [Vec<f64>]),
) {
    let columns = reference.len();
    let whole = columns - columns % BLOCK;
    let (r, tail) = (&reference[whole..], at + whole..at + columns);
    let (k1, k2) = (&mut k.0[tail.clone()], &mut k.1[tail.clone()]);
    for (row, &w) in rows.chunks_exact_mut(columns).zip(&weights.kronrod) {
        for (((x, r), a), b) in row[whole..].iter_mut().zip(r).zip(k1.iter_mut()).zip(k2.iter_mut()) {
            *x -= r;
            *a += w * *x;
            *b += w * *x * *x;
        }
    }
    for ((gauss, g1), g2) in weights.gauss.iter().zip(g.0.iter_mut()).zip(g.1.iter_mut()) {
        let (s1, s2) = (&mut g1[tail.clone()], &mut g2[tail.clone()]);
        for (row, &w) in rows.chunks_exact(columns).zip(gauss) {
            if w == 0.0 {
                continue;
            }
            for ((d, a), b) in row[whole..].iter().zip(s1.iter_mut()).zip(s2.iter_mut()) {
                *a += w * d;
                *b += w * d * d;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::super::{Context, Integration, Settings};
    use super::*;
    use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
    use crate::uq::qoi::{Output, Request};
    use crate::uq::{Distribution, Problem};

    /// The group's sums equal the node-by-node ones bit for bit: three coordinates and two derived columns
    /// (five: part of a block), all eight (a whole block), all eight and two derived (a whole block and part
    /// of one), one germ and two (each its own loop), lanes of zero Gauss weight, outer lanes, a part-filled
    /// group; the first group writing over what an earlier box left (NaN, zeros of both signs) gives the bits
    /// of adding into zeroed sums.
    #[test]
    fn a_groups_rows_give_the_node_by_node_sums_bit_for_bit() {
        let base = ParameterSet::guerine2015();
        let sched = schedule(&base, TimeGrid { mesh_periods: 1, steps_per_period: 20 });
        let parameters = [Parameter::WheelRadius, Parameter::MeshStiffnessMean];
        let inputs = [Distribution::Normal { mean: 1.0, std: 0.1 }, Distribution::Uniform { low: 1.8e8, high: 2.2e8 }];
        let derived = Request { outputs: vec![Output::Dte, Output::MeshForce], ..Request::default() };
        let settings = Settings { tolerance: 1e-3, max_runs: 20_000 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let all: Vec<usize> = (0..8).collect();
        let cases = [
            (1, &[0, 1, 5][..], &derived, 5),
            (1, &all[..], &Request::default(), 8),
            (1, &all[..], &derived, 10),
            (2, &[0, 1, 5][..], &derived, 5),
            (2, &all[..], &derived, 10),
        ];
        for (germs, outputs, request, columns) in cases {
            let model = GearModel::linear(base.clone(), parameters[..germs].to_vec());
            let problem = Problem { system: &model, inputs: &inputs[..germs], schedule: &sched, outputs };
            let ctx = Context::new(&problem, settings, request, Integration::Batch).unwrap();
            assert_eq!(ctx.columns, columns);
            let mut by_node = Acc::new(ctx.entries, germs, ctx.columns);
            let mut by_group = Acc::new(ctx.entries, germs, ctx.columns);
            let stale = [f64::NAN, -0.0, 0.0, 3.5, -1e300];
            let by_group_sums = [&mut by_group.k1, &mut by_group.k2].into_iter().chain(&mut by_group.g1);
            for sums in by_group_sums.chain(&mut by_group.g2) {
                sums.iter_mut().enumerate().for_each(|(e, x)| *x = stale[e % stale.len()]);
            }
            by_node.written();
            let mut expected_peak = vec![0.0_f64; ctx.bounds.len()];
            for used in [LANES, 3] {
                let nodes: Vec<Node> = (0..used)
                    .map(|index| Node {
                        index,
                        values: vec![],
                        wk: rng.random::<f64>(),
                        gk: (0..germs).map(|_| if rng.random::<bool>() { 0.0 } else { rng.random::<f64>() }).collect(),
                        outer: rng.random::<bool>(),
                    })
                    .collect();
                let weights = GroupWeights::new(&nodes.iter().collect::<Vec<_>>());
                for point in 0..sched.points() {
                    let mut rows: Vec<f64> = (0..used * ctx.columns).map(|_| rng.random::<f64>() * 1e-6).collect();
                    let reference = &ctx.reference[point * ctx.columns..(point + 1) * ctx.columns];
                    for (node, row) in nodes.iter().zip(rows.chunks_exact(ctx.columns)) {
                        // The group peaks as the node-by-node loop once raised them, column after column.
                        if node.outer {
                            for (c, (x, r)) in row.iter().zip(reference).enumerate() {
                                let g = ctx.group(c);
                                expected_peak[g] = expected_peak[g].max((x - r).abs());
                            }
                        }
                        by_node.row.copy_from_slice(row);
                        by_node.add_point(&ctx, point, node);
                    }
                    // The full group first: it writes every entry.
                    by_group.add_rows(&ctx, point, &weights, &mut rows, used == LANES);
                }
            }
            let bits = |acc: &Acc| -> Vec<u64> {
                let all = acc.k1.iter().chain(&acc.k2).chain(acc.g1.iter().flatten()).chain(acc.g2.iter().flatten());
                all.chain(&acc.peak).map(|x| x.to_bits()).collect()
            };
            assert!(by_node.peak.iter().any(|&p| p > 0.0) && by_node.g1.iter().flatten().any(|&x| x != 0.0));
            assert_eq!(bits(&by_node), bits(&by_group), "{germs} germs, {columns} columns");
            let peak_bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(peak_bits(&by_group.group_peaks(&ctx)), peak_bits(&expected_peak), "{germs} germs, {columns}");
            assert!(expected_peak.iter().all(|&p| p > 0.0));
        }
    }

    /// The rows hold each lane's chosen coordinates, in the outputs' order (all eight in order, or some).
    #[test]
    fn gathered_rows_hold_each_lanes_outputs() {
        let lanes: [[f64; LANES]; 8] = std::array::from_fn(|i| std::array::from_fn(|l| (10 * i + l) as f64));
        let all: Vec<usize> = (0..8).collect();
        for outputs in [&all[..], &[5, 0, 1][..]] {
            let mut rows = vec![-1.0; LANES * outputs.len()];
            gather_rows(&lanes, outputs, 3, &mut rows);
            for (k, x) in rows.iter().enumerate() {
                let (l, c) = (k / outputs.len(), k % outputs.len());
                let want = if l < 3 { (10 * outputs[c] + l) as f64 } else { -1.0 };
                assert_eq!(*x, want, "lane {l}, column {c}");
            }
        }
    }
}
