//! The partition and how it changes: the initial boxes, evaluating the boxes awaiting it (bisecting broken
//! ones to isolate where the response diverges), marking the leaves with the largest indicators and bisecting
//! them.

use rayon::prelude::*;

use super::assess::Global;
use super::evaluate::{Broken, Evaluated, Leaf};
use super::{germ_at_normal_score, Context, GermBox, TRUNCATION};
use crate::uq::basis::Family;
use crate::uq::{Control, Distribution, SolveError};

/// A box that cannot be integrated is bisected down to this germ width before the solver gives up on it.
const BROKEN_WIDTH: f64 = 1.0 / 32.0;

/// Doerfler marking: each pass bisects the boxes with the largest indicators until they cover this fraction.
const MARKING: f64 = 0.3;

/// Boxes narrower than this in every germ are not split further (a kink would never converge).
const NARROWEST: f64 = 1e-6;

/// The initial partition of one germ (finer in one germ, coarser in many, where a box costs `15^d` runs).
pub(super) fn initial_cuts(d: &Distribution, dim: usize) -> Vec<f64> {
    let gaussian = match dim {
        1 => vec![-TRUNCATION, -4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0, TRUNCATION],
        2 => vec![-TRUNCATION, -2.0, 0.0, 2.0, TRUNCATION],
        _ => vec![-TRUNCATION, 0.0, TRUNCATION],
    };
    match d.family() {
        Family::Hermite => gaussian,
        // The same tail masses as the Gaussian cuts, from the germ's lower end 0.
        Family::Laguerre { .. } => {
            let mut cuts: Vec<f64> = gaussian.iter().map(|&z| germ_at_normal_score(d, z)).collect();
            cuts[0] = 0.0;
            cuts
        }
        Family::Legendre | Family::Jacobi { .. } => match dim {
            1 => vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            2 => vec![-1.0, 0.0, 1.0],
            _ => vec![-1.0, 1.0],
        },
    }
}

/// The initial boxes: the tensor product of every germ's initial cuts (the last germ varies fastest).
pub(super) fn initial_boxes(inputs: &[Distribution]) -> Vec<GermBox> {
    let dim = inputs.len();
    let cuts: Vec<Vec<f64>> = inputs.iter().map(|d| initial_cuts(d, dim)).collect();
    let mut boxes: Vec<GermBox> = vec![Vec::new()];
    for c in &cuts {
        let mut next = Vec::new();
        for b in &boxes {
            for w in c.windows(2) {
                let mut nb = b.clone();
                nb.push((w[0], w[1]));
                next.push(nb);
            }
        }
        boxes = next;
    }
    boxes
}

/// The two halves of `germ` cut at the midpoint of germ `k`, lower half first.
fn bisect(germ: GermBox, k: usize) -> [GermBox; 2] {
    let (lo, hi) = germ[k];
    let mid = 0.5 * (lo + hi);
    let mut left = germ.clone();
    left[k] = (lo, mid);
    let mut right = germ;
    right[k] = (mid, hi);
    [left, right]
}

/// The germ along which a broken box is bisected: its widest.
fn widest_germ(germ: &GermBox) -> usize {
    (0..germ.len()).max_by(|&x, &y| (germ[x].1 - germ[x].0).total_cmp(&(germ[y].1 - germ[y].0))).unwrap_or(0)
}

/// The germ along which a leaf is bisected: the one with the largest Gauss-Kronrod difference, mean and
/// second-moment parts together (the latter scaled by the nominal RMS).
fn split_germ(leaf: &Leaf, nominal_rms: f64) -> usize {
    if leaf.split_by_qoi && !leaf.qoi.per_germ.is_empty() {
        // The QoIs dominate the leaf's share: split where their Gauss-Kronrod difference is largest.
        return (0..leaf.qoi.per_germ.len())
            .max_by(|&x, &y| leaf.qoi.per_germ[x].total_cmp(&leaf.qoi.per_germ[y]))
            .unwrap_or(0);
    }
    (0..leaf.per_germ.len())
        .max_by(|&x, &y| {
            let (ax, ay) = (leaf.per_germ[x], leaf.per_germ[y]);
            (ax.0 + ax.1 / nominal_rms).total_cmp(&(ay.0 + ay.1 / nominal_rms))
        })
        .unwrap_or(0)
}

/// The partition as refinement leaves it.
pub(super) struct Partition {
    /// Evaluated boxes.
    pub(super) leaves: Vec<Leaf>,
    /// Boxes left out because a node diverged and their mass is negligible.
    pub(super) excluded: Vec<Broken>,
    /// Boxes awaiting evaluation.
    pending: Vec<GermBox>,
    /// Deterministic runs so far.
    pub(super) runs: u64,
}

impl Partition {
    /// A partition whose boxes all await evaluation.
    pub(super) fn new(pending: Vec<GermBox>) -> Self {
        Partition { leaves: Vec::new(), excluded: Vec::new(), pending, runs: 0 }
    }

    /// Evaluates the pending boxes into leaves, adding them to `global`; a broken box too heavy to leave out
    /// is bisected (along its widest germ) down to `BROKEN_WIDTH`, so the diverging region is isolated rather
    /// than the whole box condemned. Returns the broken boxes that could not be bisected further (or not
    /// within the budget): the solve fails on them.
    pub(super) fn evaluate_pending(
        &mut self,
        ctx: &Context,
        global: &mut Global,
        control: &dyn Control,
    ) -> Result<Vec<Broken>, SolveError> {
        let mut fatal: Vec<Broken> = Vec::new();
        while !self.pending.is_empty() {
            let evaluated: Vec<Result<Evaluated, SolveError>> =
                self.pending.par_iter().map(|b| ctx.evaluate(b, control)).collect();
            self.runs += ctx.per_box * self.pending.len() as u64;
            self.pending.clear();
            for r in evaluated {
                match r? {
                    Evaluated::Leaf(leaf) => {
                        global.add(&leaf);
                        self.leaves.push(leaf);
                    }
                    Evaluated::Broken(b) if ctx.negligible(b.probability) => {
                        global.excluded += b.probability;
                        self.excluded.push(b);
                    }
                    Evaluated::Broken(b) => {
                        let k = widest_germ(&b.germ);
                        let (lo, hi) = b.germ[k];
                        if hi - lo <= BROKEN_WIDTH || self.runs + 2 * ctx.per_box > ctx.settings.max_runs {
                            fatal.push(b);
                        } else {
                            self.pending.extend(bisect(b.germ, k));
                        }
                    }
                }
            }
        }
        Ok(fatal)
    }

    /// Doerfler marking: the leaves with the largest indicators, in decreasing order, until they cover
    /// `MARKING` of the total and number at least two, within what the run budget can still bisect.
    pub(super) fn mark(&self, ctx: &Context) -> Vec<usize> {
        let leaves = &self.leaves;
        let mut order: Vec<usize> = (0..leaves.len()).collect();
        order.sort_by(|&i, &j| leaves[j].indicator.total_cmp(&leaves[i].indicator));
        let total: f64 = leaves.iter().map(|l| l.indicator).sum();
        let budget = (ctx.settings.max_runs.saturating_sub(self.runs) / (2 * ctx.per_box)) as usize;
        let mut marked = Vec::new();
        let mut covered = 0.0;
        for &i in &order {
            if marked.len() >= budget || (covered >= MARKING * total && marked.len() >= 2) || leaves[i].indicator <= 0.0
            {
                break;
            }
            if leaves[i].germ.iter().all(|&(lo, hi)| hi - lo < NARROWEST) {
                continue;
            }
            covered += leaves[i].indicator;
            marked.push(i);
        }
        marked
    }

    /// Takes the `marked` leaves out of the partition and out of `global`, and queues their halves (each cut
    /// along the germ of its largest difference) for evaluation.
    pub(super) fn refine(&mut self, mut marked: Vec<usize>, ctx: &Context, global: &mut Global) {
        marked.sort_unstable_by(|a, b| b.cmp(a));
        for i in marked {
            let leaf = self.leaves.swap_remove(i);
            global.remove(&leaf);
            let k = split_germ(&leaf, ctx.nominal_rms);
            self.pending.extend(bisect(leaf.germ, k));
            for v in [leaf.k1, leaf.k2, leaf.d1, leaf.d2] {
                ctx.spare_leaf.give(v);
            }
        }
    }
}
