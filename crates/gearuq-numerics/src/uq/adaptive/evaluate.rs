//! Evaluating one box: every node of its tensor Gauss-Kronrod rule is run (see `runs`), and the deviations
//! from the nominal trajectory are reduced, node by node in node order, to the box's Kronrod moments and its
//! per-germ Gauss-Kronrod differences.

use std::cell::RefCell;

use multiversion::multiversion;

use super::qoi_error::LeafQoi;
use super::tile::Streamed;
use super::{germ_at_normal_score, Context, GermBox, NODES, TRUNCATION};
use crate::dynamics::DynamicsError;
use crate::uq::basis::Family;
use crate::uq::qoi::Mesh;
use crate::uq::quadrature::kronrod_interval;
use crate::uq::sampling::Failure;
use crate::uq::{Control, SolveError};

/// One germ's rule on a box: nodes, normalised Kronrod weights, normalised Gauss weights.
pub(super) type IntervalRule = Vec<(f64, f64, f64)>;

/// An evaluated element: its box, probability, Kronrod moments and per-germ Gauss-Kronrod differences.
pub(super) struct Leaf {
    pub(super) germ: GermBox,
    pub(super) probability: f64,
    /// `E_e[d]` and `E_e[d^2]` by the Kronrod rule (`points * outputs`), stored in f32 to bound memory (the
    /// global sums are kept in f64 and only subtract these when the leaf is split).
    pub(super) k1: Vec<f32>,
    pub(super) k2: Vec<f32>,
    /// `sum_k |K1 - G1_k|` and `sum_k |K2 - G2_k|`.
    pub(super) d1: Vec<f32>,
    pub(super) d2: Vec<f32>,
    /// `|K - G_k|` norms per germ (mean part, second-moment part), for choosing the split direction.
    pub(super) per_germ: Vec<(f64, f64)>,
    /// Share of the error estimate.
    pub(super) indicator: f64,
    /// Largest |d| at any node of the outer band of a Gaussian germ, per column group.
    pub(super) peak: Vec<f64>,
    /// The tracked QoIs' values at every node, node-major (empty when none are tracked).
    pub(super) qoi_values: Vec<f64>,
    /// The wanted QoIs' moments and Gauss-Kronrod differences.
    pub(super) qoi: Box<LeafQoi>,
    /// Whether the QoIs' share of the indicator is the larger (then they choose the split direction).
    pub(super) split_by_qoi: bool,
}

/// An element that could not be used: a node diverged.
pub(super) struct Broken {
    pub(super) germ: GermBox,
    pub(super) probability: f64,
    pub(super) failures: Vec<Failure>,
}

/// What evaluating a box gives.
pub(super) enum Evaluated {
    Leaf(Leaf),
    Broken(Broken),
}

/// The sums of one box, filled node by node in node order (every entry's sum is thus the same whatever
/// the thread count or the batch kernel's instruction set).
pub(super) struct Acc {
    pub(super) k1: Vec<f64>,
    pub(super) k2: Vec<f64>,
    pub(super) g1: Vec<Vec<f64>>,
    pub(super) g2: Vec<Vec<f64>>,
    /// One node's assessed columns at one point (turned into deviations by [`Acc::add_point`]).
    pub(super) row: Vec<f64>,
    /// A lane group's rows at one point, lane-major (turned into deviations by [`Acc::add_rows`]).
    pub(super) rows: Vec<f64>,
    /// Tracked nodes' QoI values, by node index.
    pub(super) qoi: Vec<(usize, Vec<f64>)>,
    pub(super) failures: Vec<Failure>,
    /// Each column's largest |d| at an outer node (see [`Acc::group_peaks`]).
    pub(super) peak: Vec<f64>,
    /// Whether `k1`, `k2`, `g1`, `g2` still hold what an earlier box left (reused without zeros): the batch
    /// path's first lane group then writes `0.0 + x` into every entry instead of adding into it (the bits of
    /// adding into zeros); the node-by-node path zeroes them first ([`Acc::written`]).
    pub(super) unwritten: bool,
    /// The leaf written a tile at a time, when the box's sums hold one tile ([`Context::streams_boxes`]).
    pub(super) streamed: Option<Streamed>,
}

/// One node of a box's tensor rule, as its run and the box's sums need it.
pub(super) struct Node {
    /// Its index in the box's rule (the last germ varies fastest).
    pub(super) index: usize,
    /// The input values there, in the inputs' own units.
    pub(super) values: Vec<f64>,
    /// Its Kronrod weight.
    pub(super) wk: f64,
    /// Per germ k, its weight with Gauss in germ k and Kronrod in the others.
    pub(super) gk: Vec<f64>,
    /// Whether it lies in the outer band (its deviations bound the tail).
    pub(super) outer: bool,
}

/// Nodes of a box integrated together: one batch of the kernel, whose steppers and models are held at once.
/// The box's sums do not depend on it (each lane's path is its own, and the sums go node by node).
const WAVE: usize = 64 * crate::dynamics::batch::LANES;

impl Context<'_> {
    /// Runs every node of `germ`'s rule and reduces them to a leaf (or a broken box if a node failed). The
    /// nodes go through the batch kernel ([`Context::run_nodes`]), a wave of [`WAVE`] at a time; boxes are
    /// evaluated in parallel by the caller.
    pub(super) fn evaluate(&self, germ: &GermBox, control: &dyn Control) -> Result<Evaluated, SolveError> {
        let dim = self.problem.inputs.len();
        let acc = if self.streams_boxes() {
            debug_assert!(NODES.pow(dim as u32) <= WAVE, "one batch holds the box's nodes");
            Acc::streamed(self)
        } else {
            Acc::new(self.entries, dim, self.columns)
        };
        self.evaluate_with(germ, control, acc)
    }

    /// [`Context::evaluate`] with the box's sums `acc` (a streamed box's or the whole box's: tests compare them).
    pub(super) fn evaluate_with(
        &self,
        germ: &GermBox,
        control: &dyn Control,
        mut acc: Acc,
    ) -> Result<Evaluated, SolveError> {
        let inputs = self.problem.inputs;
        let rules: Vec<IntervalRule> = germ.iter().zip(inputs).map(|(&(a, b), d)| kronrod_interval(d, a, b)).collect();
        let probability: f64 = germ.iter().zip(inputs).map(|(&(a, b), d)| d.germ_probability(a, b)).product();
        let count = NODES.pow(inputs.len() as u32);
        for first in (0..count).step_by(WAVE) {
            if control.cancelled() {
                return Err(SolveError::Cancelled);
            }
            let nodes: Vec<Node> = (first..count.min(first + WAVE))
                .map(|index| {
                    let (xi, wk, gk) = node(&rules, index);
                    Node { index, values: self.problem.values_at(&xi), wk, gk, outer: self.outer(&xi) }
                })
                .collect();
            self.run_nodes(&nodes, &mut acc);
        }
        let mut evaluated = acc.finish(self, germ, probability);
        if let Evaluated::Leaf(leaf) = &mut evaluated {
            *leaf.qoi = self.leaf_qoi(&rules, &leaf.qoi_values);
        }
        Ok(evaluated)
    }

    /// Whether the germ point `xi` is in the outer band of a Gaussian (or Laguerre) germ, whose deviations
    /// bound the tail beyond the truncation.
    pub(super) fn outer(&self, xi: &[f64]) -> bool {
        xi.iter().zip(self.problem.inputs).any(|(&x, d)| match d.family() {
            Family::Hermite => x.abs() >= TRUNCATION - 2.0,
            Family::Laguerre { .. } => x >= germ_at_normal_score(d, TRUNCATION - 2.0),
            Family::Legendre | Family::Jacobi { .. } => false,
        })
    }

    /// Writes the assessed columns of the state `q` at a point of level `level` into `row`: the chosen
    /// coordinates, then the derived outputs (through the node's `mesh`).
    pub(super) fn fill_row(&self, q: &[f64], mesh: Option<&Mesh>, level: usize, row: &mut [f64]) {
        let picked = self.problem.outputs.len();
        for (x, &i) in row.iter_mut().zip(self.problem.outputs) {
            *x = q[i];
        }
        for (x, output) in row[picked..].iter_mut().zip(&self.request.outputs) {
            *x = output.value(mesh, level, q);
        }
    }
}

/// Node `index` of the tensor rule (the last germ varies fastest): its germ point, its Kronrod weight, and
/// for each germ k its weight with Gauss in germ k and Kronrod in the others.
pub(super) fn node(rules: &[IntervalRule], index: usize) -> (Vec<f64>, f64, Vec<f64>) {
    let dim = rules.len();
    let mut xi = vec![0.0; dim];
    let mut wk = 1.0;
    let mut gk = vec![1.0; dim];
    let mut rest = index;
    for k in (0..dim).rev() {
        let (x, w, g) = rules[k][rest % NODES];
        rest /= NODES;
        xi[k] = x;
        wk *= w;
        for (m, gm) in gk.iter_mut().enumerate() {
            *gm *= if m == k { g } else { w };
        }
    }
    (xi, wk, gk)
}

thread_local! {
    /// Sums of boxes this thread has finished, kept for the next box: a box's sums are a few megabytes (four
    /// per germ and entry), which fresh from the allocator cost a page fault per page on every box.
    static SPARE_SUMS: RefCell<Vec<Vec<f64>>> = const { RefCell::new(Vec::new()) };
}

/// Most spare sums a thread keeps (two per germ and two more: a box of up to three germs).
const SPARE: usize = 8;

/// `entries` values to be overwritten: spare sums of that length as the last box left them (no pass of zeros:
/// the box's first lane group writes every entry, see [`Acc::unwritten`]), else zeros.
fn to_overwrite(entries: usize) -> Vec<f64> {
    match SPARE_SUMS.with_borrow_mut(Vec::pop) {
        Some(v) if v.len() == entries => v,
        Some(mut v) => {
            v.clear();
            v.resize(entries, 0.0);
            v
        }
        None => {
            // Zeros written, not `vec![0.0; entries]`: calloc's fresh pages would be read first by the sums
            // (the zero page mapped) and fault again when written.
            let mut v = Vec::with_capacity(entries);
            v.resize(entries, 0.0);
            v
        }
    }
}

/// Keeps `sums` for this thread's next box.
fn give_back(sums: Vec<f64>) {
    SPARE_SUMS.with_borrow_mut(|spare| {
        if spare.len() < SPARE {
            spare.push(sums);
        }
    });
}

/// Adds one germ's Gauss-Kronrod differences `|K1 - G1|`, `|K2 - G2|` to `d1`, `d2` and returns their squared
/// norms over the `governed` columns (`governed.len()` columns a point), added to `n1`, `n2` (what the
/// entries before these gave: a box finished a tile at a time continues its norms). Point after point, the columns
/// inside: the norms take the entries in order, as a loop over the entries would; compiled for AVX-512 and
/// AVX2 as well (the same operations per entry, so the same bits). With `first` (the first germ), `d1`, `d2`
/// are taken as zeros whatever they hold: `0.0 + x` written, the bits of adding into zeros, without a pass of
/// zeros over them first.
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
pub(super) fn add_differences(
    (k1, k2): (&[f64], &[f64]),
    (g1, g2): (&[f64], &[f64]),
    governed: &[bool],
    (d1, d2): (&mut [f32], &mut [f32]),
    first: bool,
    (mut n1, mut n2): (f64, f64),
) -> (f64, f64) {
    let columns = governed.len();
    if columns == 0 {
        return (n1, n2);
    }
    let moments = k1.chunks_exact(columns).zip(k2.chunks_exact(columns));
    let gauss = g1.chunks_exact(columns).zip(g2.chunks_exact(columns));
    let differences = d1.chunks_exact_mut(columns).zip(d2.chunks_exact_mut(columns));
    for (((k1, k2), (g1, g2)), (d1, d2)) in moments.zip(gauss).zip(differences) {
        for c in 0..columns {
            let a = (k1[c] - g1[c]).abs();
            let b = (k2[c] - g2[c]).abs();
            let (was1, was2) = if first { (0.0, 0.0) } else { (d1[c], d2[c]) };
            d1[c] = was1 + a as f32;
            d2[c] = was2 + b as f32;
            if governed[c] {
                n1 += a * a;
                n2 += b * b;
            }
        }
    }
    (n1, n2)
}

/// Why a node's run failed, for messages.
pub(super) fn node_failure(e: DynamicsError) -> String {
    match e {
        DynamicsError::Diverged { magnitude, bound, .. } => {
            format!("the response grew past the divergence bound (|q| = {magnitude:.3e}, bound {bound:.3e})")
        }
        other => other.to_string(),
    }
}

impl Acc {
    /// Sums for `entries` values (`columns` a point) and `dim` germs, not yet written ([`Acc::unwritten`]).
    pub(super) fn new(entries: usize, dim: usize, columns: usize) -> Self {
        Acc {
            k1: to_overwrite(entries),
            k2: to_overwrite(entries),
            g1: (0..dim).map(|_| to_overwrite(entries)).collect(),
            g2: (0..dim).map(|_| to_overwrite(entries)).collect(),
            row: vec![0.0; columns],
            rows: vec![0.0; crate::dynamics::batch::LANES * columns],
            qoi: Vec::new(),
            failures: Vec::new(),
            peak: vec![0.0; columns],
            unwritten: true,
            streamed: None,
        }
    }

    /// The sums zeroed if they still hold an earlier box's values, for a caller that adds into them.
    pub(super) fn written(&mut self) -> &mut Self {
        if self.unwritten {
            for sums in [&mut self.k1, &mut self.k2].into_iter().chain(&mut self.g1).chain(&mut self.g2) {
                sums.fill(0.0);
            }
            self.unwritten = false;
        }
        self
    }

    /// Turns `row` (the node's assessed columns at `point`) into deviations from the nominal trajectory and
    /// adds them with the node's Kronrod weight and Gauss-in-one-germ weights; an outer node also raises the
    /// peak deviation of each column's group.
    #[inline]
    pub(super) fn add_point(&mut self, ctx: &Context, point: usize, node: &Node) {
        let columns = self.row.len();
        let at = point * columns..(point + 1) * columns;
        let reference = &ctx.reference[at.clone()];
        // Plain multiply-adds: this code is not compiled per instruction set, and `mul_add` would call a
        // software fma.
        let Acc { k1, k2, g1, g2, row, peak, .. } = self;
        let wk = node.wk;
        for ((x, r), (a, b)) in row.iter_mut().zip(reference).zip(k1[at.clone()].iter_mut().zip(&mut k2[at.clone()])) {
            let d = *x - r;
            *x = d;
            *a += wk * d;
            *b += wk * d * d;
        }
        for (m, &g) in node.gk.iter().enumerate() {
            if g != 0.0 {
                for ((d, a), b) in row.iter().zip(&mut g1[m][at.clone()]).zip(&mut g2[m][at.clone()]) {
                    *a += g * d;
                    *b += g * d * d;
                }
            }
        }
        if node.outer {
            super::reduce::raise_peaks(peak, row);
        }
    }

    /// The peak deviation at outer nodes per column group (derived columns are in other units, N for the mesh
    /// force: each keeps its own peak), from the columns' peaks.
    pub(super) fn group_peaks(&self, ctx: &Context) -> Vec<f64> {
        let mut peak = vec![0.0_f64; ctx.bounds.len()];
        for (c, p) in self.peak.iter().enumerate() {
            let g = ctx.group(c);
            peak[g] = peak[g].max(*p);
        }
        peak
    }

    /// The box `germ` of probability `probability` as these sums leave it: broken if a node failed, else a
    /// leaf with its moments in f32 and its Gauss-Kronrod differences (the split direction's norms over the
    /// columns that enter the error estimate only, [`Context::governs`]).
    fn finish(mut self, ctx: &Context, germ: &GermBox, probability: f64) -> Evaluated {
        let streamed = self.streamed.take();
        if !self.failures.is_empty() {
            let mut failures = self.failures;
            failures.sort_by_key(|f| f.index);
            match streamed {
                Some(leaf) => leaf.give_back(ctx),
                None => [self.k1, self.k2].into_iter().chain(self.g1).chain(self.g2).for_each(give_back),
            }
            return Evaluated::Broken(Broken { germ: germ.clone(), probability, failures });
        }
        let peak = self.group_peaks(ctx);
        let (k1, k2, d1, d2, norms) = match streamed {
            Some(leaf) => (leaf.k1, leaf.k2, leaf.d1, leaf.d2, vec![leaf.norms]),
            None => self.whole_box_leaf(ctx),
        };
        let mut qoi = self.qoi;
        qoi.sort_by_key(|(index, _)| *index);
        Evaluated::Leaf(Leaf {
            qoi_values: qoi.into_iter().flat_map(|(_, v)| v).collect(),
            germ: germ.clone(),
            probability,
            k1,
            k2,
            d1,
            d2,
            per_germ: norms.into_iter().map(|(n1, n2)| (probability * n1.sqrt(), probability * n2.sqrt())).collect(),
            indicator: 0.0,
            peak,
            qoi: Box::default(),
            split_by_qoi: false,
        })
    }

    /// A leaf's f32 moments and differences, and each germ's squared difference norms, from the whole box's
    /// sums (handed back for the thread's next box).
    #[allow(clippy::type_complexity)]
    fn whole_box_leaf(&mut self, ctx: &Context) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<(f64, f64)>) {
        // No node added anything (none ran): the sums are zeros, not what an earlier box left.
        self.written();
        let (entries, dim) = (self.k1.len(), self.g1.len());
        // Written by the first germ's differences before any is read (zeros if there is no germ, never the case).
        let (mut d1, mut d2) = if dim > 0 {
            (ctx.spare_leaf.to_overwrite(entries), ctx.spare_leaf.to_overwrite(entries))
        } else {
            (ctx.spare_leaf.zeros(entries), ctx.spare_leaf.zeros(entries))
        };
        let governed: Vec<bool> = (0..ctx.columns).map(|c| ctx.governs(c)).collect();
        let norms = (0..dim)
            .map(|m| {
                let (k, g) = ((&self.k1[..], &self.k2[..]), (&self.g1[m][..], &self.g2[m][..]));
                add_differences(k, g, &governed, (&mut d1, &mut d2), m == 0, (0.0, 0.0))
            })
            .collect();
        let k1 = ctx.spare_leaf.filled(self.k1.iter().map(|&x| x as f32));
        let k2 = ctx.spare_leaf.filled(self.k2.iter().map(|&x| x as f32));
        for sums in [&mut self.k1, &mut self.k2].into_iter().chain(&mut self.g1).chain(&mut self.g2) {
            give_back(std::mem::take(sums));
        }
        (k1, k2, d1, d2, norms)
    }
}

#[cfg(test)]
#[path = "evaluate_tests.rs"]
mod tests;
