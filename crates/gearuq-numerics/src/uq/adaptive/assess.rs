//! Assessing the partition: the statistics of the global sums, the pointwise error bounds and their relative L2
//! estimate, and each leaf's share of it (its indicator).

use super::evaluate::Leaf;
use super::leaf_pass::{bounds_and_norms, Differences, LeafNorms};
use super::norms::{point_statistics, std_weights, ColumnSums, PointInputs, PointOutputs};
use super::qoi_error::{assess_qois, qoi_indicator, QoiAssessment, QoiSums};
use super::{germ_range, Context, TAIL_FACTOR, TRUNCATION};
use crate::uq::basis::Family;
use multiversion::multiversion;

/// The global state: f64 sums over the leaves and the mass accounted for only by the bound.
pub(super) struct Global {
    /// `sum_e p_e E_e[d]` and `sum_e p_e E_e[d^2]` over the leaves (`points * outputs`).
    s1: Vec<f64>,
    s2: Vec<f64>,
    /// Probability beyond the truncation.
    pub(super) tail: f64,
    /// Probability of excluded boxes.
    pub(super) excluded: f64,
    /// The divergence bound B.
    /// The divergence bound of each column group (see [`Context::group`]).
    bounds: Vec<f64>,
    /// Largest |d| met at a node of the outer band so far.
    /// The peak deviation at outer nodes, per column group.
    peak: Vec<f64>,
    /// The wanted QoIs' sums.
    qoi: QoiSums,
}

impl Global {
    /// No leaves yet; the tail mass is what the truncation of the Gaussian germs leaves out.
    pub(super) fn new(ctx: &Context) -> Self {
        let total_box: f64 = ctx
            .problem
            .inputs
            .iter()
            .map(|d| match d.family() {
                Family::Hermite => d.germ_probability(-TRUNCATION, TRUNCATION),
                Family::Laguerre { .. } => {
                    let (a, b) = germ_range(d);
                    d.germ_probability(a, b)
                }
                Family::Legendre | Family::Jacobi { .. } => 1.0,
            })
            .product();
        Global {
            s1: vec![0.0; ctx.entries],
            s2: vec![0.0; ctx.entries],
            tail: (1.0 - total_box).max(0.0),
            excluded: 0.0,
            bounds: ctx.bounds.clone(),
            peak: vec![0.0; ctx.bounds.len()],
            qoi: QoiSums::new(ctx.request.quantities.len()),
        }
    }

    /// Adds a new leaf's weighted moments to the sums and its outer-band deviation to the peak.
    pub(super) fn add(&mut self, leaf: &Leaf) {
        self.qoi.add(&leaf.qoi, leaf.probability, 1.0);
        for (p, l) in self.peak.iter_mut().zip(&leaf.peak) {
            *p = p.max(*l);
        }
        add_weighted(&mut self.s1, leaf.probability, &leaf.k1, false);
        add_weighted(&mut self.s2, leaf.probability, &leaf.k2, false);
    }

    /// Takes a leaf that is being split out of the sums (its outer-band deviation stays in the peak).
    pub(super) fn remove(&mut self, leaf: &Leaf) {
        self.qoi.add(&leaf.qoi, leaf.probability, -1.0);
        add_weighted(&mut self.s1, leaf.probability, &leaf.k1, true);
        add_weighted(&mut self.s2, leaf.probability, &leaf.k2, true);
    }

    /// Pointwise bounds the unresolved mass adds to E1 and E2.
    fn unresolved(&self, group: usize) -> (f64, f64) {
        let t = TAIL_FACTOR * self.peak[group];
        let bound = self.bounds[group];
        (self.tail * t + self.excluded * bound, self.tail * t * t + self.excluded * bound * bound)
    }
}

/// `sums[e] += p * moments[e]` (`-=` when `subtract`), entry by entry: compiled for AVX-512 and AVX2 as
/// well (a multiply and an add or subtract per entry, so the same bits).
#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn add_weighted(sums: &mut [f64], p: f64, moments: &[f32], subtract: bool) {
    let pairs = sums.iter_mut().zip(moments);
    if subtract {
        pairs.for_each(|(s, &m)| *s -= p * m as f64);
    } else {
        pairs.for_each(|(s, &m)| *s += p * m as f64);
    }
}

/// Statistics of the global sums and the pointwise error bounds.
pub(super) struct Assessment {
    /// Mean and std at every point and output (`points * outputs`).
    pub(super) mean: Vec<f64>,
    pub(super) std: Vec<f64>,
    /// Relative L2 error bound, the larger of mean and std, over the outputs.
    pub(super) estimate: f64,
    /// Pointwise weights turning a leaf's |dE[d]| and |dE[d^2]| into its share of the std bound.
    std_weight: Vec<f64>,
    mean_norm: Vec<f64>,
    std_norm: Vec<f64>,
    /// Each leaf's squared norms per column (its mean and std parts), in the leaves' order.
    leaf_norms: Vec<LeafNorms>,
    /// The part of the estimate no refinement can reduce (the unresolved mass alone).
    pub(super) floor: f64,
    /// The wanted QoIs' part: their moments' error estimates (in `estimate` and `floor` too).
    pub(super) qoi: QoiAssessment,
}

impl Assessment {
    /// Hands this pass's point-sized buffers to the next pass's assessment.
    pub(super) fn give_back(self, ctx: &Context) {
        for v in [self.mean, self.std, self.std_weight] {
            ctx.spare_assessment.give(v);
        }
    }
}

/// The statistics of the global sums and the error bound, the unresolved mass included.
pub(super) fn assess(ctx: &Context, global: &Global, leaves: &[Leaf]) -> Assessment {
    let entries = ctx.entries;
    let outputs = ctx.columns;
    // What the unresolved mass adds to E1 and E2, per column.
    let unresolved: Vec<(f64, f64)> = (0..outputs).map(|o| global.unresolved(ctx.group(o))).collect();
    let spare = &ctx.spare_assessment;
    let mut e1 = spare.filled(unresolved.iter().map(|u| u.0).cycle().take(entries));
    let mut e2 = spare.filled(unresolved.iter().map(|u| u.1).cycle().take(entries));
    // Every entry of these is written before any is read (the weights by `std_weights`, the mean and std by
    // `point_statistics`).
    let mut mean = spare.to_overwrite(entries);
    let mut std = spare.to_overwrite(entries);
    let mut std_weight = spare.to_overwrite(entries);
    std_weights(&global.s1, &global.s2, &mut std_weight);
    // The bounds and the leaves' norms in one pass over the leaves' differences, one run of entries per thread
    // (the same bits for any thread count: see `leaf_pass`).
    let parts = rayon::current_num_threads();
    let differences: Vec<Differences> = leaves.iter().map(|l| (l.probability, &l.d1[..], &l.d2[..])).collect();
    let leaf_norms = bounds_and_norms(&differences, (&global.s1, &std_weight), outputs, (&mut e1, &mut e2), parts);
    let mut sums = ColumnSums::zeros(outputs);
    let inputs = PointInputs {
        s1: &global.s1,
        s2: &global.s2,
        reference: &ctx.reference,
        e1: &e1,
        e2: &e2,
        unresolved: &unresolved,
    };
    let mut written = PointOutputs { mean: &mut mean, std: &mut std };
    point_statistics(&inputs, &mut written, &mut sums);
    let ColumnSums { fmean2, fstd2, dmean2, dstd2, mean2, std2 } = sums;
    spare.give(e1);
    spare.give(e2);
    let rel = |d: f64, n: f64| {
        if n > 0.0 {
            (d / n).sqrt()
        } else if d > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    };
    let qoi =
        assess_qois(ctx, &global.qoi, leaves.iter().map(|l| (l.probability, &*l.qoi)), (global.tail, global.excluded));
    let governed = || (0..outputs).filter(|&o| ctx.governs(o));
    let estimate =
        governed().map(|o| rel(dmean2[o], mean2[o]).max(rel(dstd2[o], std2[o]))).fold(qoi.estimate, f64::max);
    let floor = governed().map(|o| rel(fmean2[o], mean2[o]).max(rel(fstd2[o], std2[o]))).fold(qoi.floor, f64::max);
    Assessment {
        mean,
        std,
        estimate,
        std_weight,
        mean_norm: mean2.iter().map(|x| x.sqrt()).collect(),
        std_norm: std2.iter().map(|x| x.sqrt()).collect(),
        leaf_norms,
        floor,
        qoi,
    }
}

/// A leaf's (the `index`th of the assessed ones) share of the bound, the series' and the QoIs' (the larger),
/// and whether the QoIs' is the larger.
pub(super) fn indicators(ctx: &Context, a: &Assessment, index: usize, leaf: &Leaf) -> (f64, bool) {
    let series = indicator(ctx, a, index);
    let qoi = qoi_indicator(&a.qoi, &leaf.qoi, leaf.probability);
    (series.max(qoi), qoi > series)
}

/// The `index`th leaf's share of the series' bound: the larger of its mean and std parts, over the outputs
/// (relative L2).
fn indicator(ctx: &Context, a: &Assessment, index: usize) -> f64 {
    let outputs = ctx.columns;
    let (m, s) = &a.leaf_norms[index];
    (0..outputs)
        .filter(|&o| ctx.governs(o))
        .map(|o| {
            let rm = if a.mean_norm[o] > 0.0 { m[o].sqrt() / a.mean_norm[o] } else { 0.0 };
            let rs = if a.std_norm[o] > 0.0 { s[o].sqrt() / a.std_norm[o] } else { 0.0 };
            rm.max(rs)
        })
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compiled_global_sums_give_the_entry_loops_bits() {
        let n = 1001;
        let start: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 / 7.0 - 70.0).collect();
        let moments: Vec<f32> = (0..n).map(|i| ((i * 104_729) % 997) as f32 / 3.0 - 150.0).collect();
        let p = 0.037_431_9;
        for subtract in [false, true] {
            let mut sums = start.clone();
            add_weighted(&mut sums, p, &moments, subtract);
            let mut expected = start.clone();
            for e in 0..n {
                if subtract {
                    expected[e] -= p * moments[e] as f64;
                } else {
                    expected[e] += p * moments[e] as f64;
                }
            }
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&sums), bits(&expected), "subtract {subtract}");
            assert_ne!(sums, start);
        }
        // Adding and then taking out a leaf brings the sums back to within round-off.
        let mut sums = start.clone();
        add_weighted(&mut sums, p, &moments, false);
        add_weighted(&mut sums, p, &moments, true);
        for (s, t) in sums.iter().zip(&start) {
            assert!((s - t).abs() <= 1e-13 * t.abs().max(1.0));
        }
    }
}
