//! The error bound of the wanted QoIs' moments, so that the tolerance governs them as it governs the series.
//!
//! A QoI is one number per node, so each leaf reduces its nodes' values exactly as the series' steps: with
//! `d = Q - Q_nominal` (the nominal run's value, so the sums do not cancel), the Kronrod moments `K1 = E_e[d]`,
//! `K2 = E_e[d^2]` and, per germ k, the moments `G1_k`, `G2_k` with the nested Gauss rule in germ k. Globally
//! `|dmean| <= E1 = sum_e p_e sum_k |K1 - G1_k|` and `|dE[d^2]| <= E2` likewise, plus the unresolved mass
//! (the tail charged `TAIL_FACTOR` times the largest `|d|` at the outer band's nodes, excluded boxes the QoI's
//! divergence bound); `|dvar| <= E2 + 2 |mean - Q_nominal| E1 + E1^2` and `|dstd| <= min(sqrt|dvar|, |dvar| /
//! std)`. The QoI's relative error is the larger of `E1 / max(|mean|, std)` (a mean near zero is measured
//! against the spread) and `|dstd| / std`; the solver's estimate is the largest over the series and the QoIs.

use super::evaluate::{node, IntervalRule};
use super::{Context, TAIL_FACTOR};

/// One leaf's reduction of the wanted QoIs' node values.
#[derive(Debug, Clone, Default)]
pub(super) struct LeafQoi {
    /// `E_e[d]` and `E_e[d^2]` by the Kronrod rule, per QoI.
    k1: Vec<f64>,
    k2: Vec<f64>,
    /// `sum_k |K1 - G1_k|` and `sum_k |K2 - G2_k|`, per QoI.
    d1: Vec<f64>,
    d2: Vec<f64>,
    /// Per germ, the largest relative `|K1 - G1_k|` over the QoIs (divided by the QoI's nominal scale), for
    /// choosing the split direction when the QoIs dominate.
    pub(super) per_germ: Vec<f64>,
    /// The largest `|d|` at the outer band's nodes, per QoI.
    peak: Vec<f64>,
}

impl Context<'_> {
    /// The reduction of a leaf's node values (`values`: node-major, [`Context::qois`] per node, the wanted
    /// ones first) over its rules.
    pub(super) fn leaf_qoi(&self, rules: &[IntervalRule], values: &[f64]) -> LeafQoi {
        let wanted = self.request.quantities.len();
        let tracked = self.qois.len();
        let dim = rules.len();
        if wanted == 0 || values.is_empty() {
            return LeafQoi::default();
        }
        let mut k1 = vec![0.0; wanted];
        let mut k2 = vec![0.0; wanted];
        let mut g1 = vec![vec![0.0; wanted]; dim];
        let mut g2 = vec![vec![0.0; wanted]; dim];
        let mut peak = vec![0.0_f64; wanted];
        for (index, row) in values.chunks_exact(tracked).enumerate() {
            let (xi, wk, gk) = node(rules, index);
            let outer = self.outer(&xi);
            for k in 0..wanted {
                let d = row[k] - self.qoi_reference[k];
                k1[k] += wk * d;
                k2[k] += wk * d * d;
                for m in 0..dim {
                    g1[m][k] += gk[m] * d;
                    g2[m][k] += gk[m] * d * d;
                }
                if outer {
                    peak[k] = peak[k].max(d.abs());
                }
            }
        }
        let mut d1 = vec![0.0; wanted];
        let mut d2 = vec![0.0; wanted];
        let mut per_germ = vec![0.0_f64; dim];
        for m in 0..dim {
            for k in 0..wanted {
                let a = (k1[k] - g1[m][k]).abs();
                d1[k] += a;
                d2[k] += (k2[k] - g2[m][k]).abs();
                per_germ[m] = per_germ[m].max(a / self.qoi_scale[k]);
            }
        }
        LeafQoi { k1, k2, d1, d2, per_germ, peak }
    }
}

/// The global sums of the QoIs' moments over the leaves, and the outer band's peak deviation.
#[derive(Debug, Clone)]
pub(super) struct QoiSums {
    s1: Vec<f64>,
    s2: Vec<f64>,
    peak: Vec<f64>,
}

impl QoiSums {
    /// No leaves yet, for `wanted` QoIs.
    pub(super) fn new(wanted: usize) -> Self {
        QoiSums { s1: vec![0.0; wanted], s2: vec![0.0; wanted], peak: vec![0.0; wanted] }
    }

    /// Adds (`sign` 1) or takes out (`sign` -1) a leaf of probability `p`; adding also raises the peak.
    pub(super) fn add(&mut self, leaf: &LeafQoi, p: f64, sign: f64) {
        for k in 0..leaf.k1.len().min(self.s1.len()) {
            self.s1[k] += sign * p * leaf.k1[k];
            self.s2[k] += sign * p * leaf.k2[k];
            if sign > 0.0 {
                self.peak[k] = self.peak[k].max(leaf.peak[k]);
            }
        }
    }
}

/// The QoIs' part of an assessment.
#[derive(Debug, Clone, Default)]
pub(super) struct QoiAssessment {
    /// Each wanted QoI's relative error estimate of its moments.
    pub(super) errors: Vec<f64>,
    /// The largest of them (0 without QoIs).
    pub(super) estimate: f64,
    /// The part no refinement can reduce (the unresolved mass alone).
    pub(super) floor: f64,
    /// Per QoI, `|mean - Q_nominal|`, the mean's scale and the std: what turns a leaf's differences into its
    /// share of the bound.
    offset: Vec<f64>,
    mean_scale: Vec<f64>,
    std: Vec<f64>,
}

/// The relative size `d / n`: huge (but finite: it is reported) when `n` is zero and `d` is not.
fn relative(d: f64, n: f64) -> f64 {
    if d > 0.0 {
        (d / n.max(f64::MIN_POSITIVE)).min(f64::MAX)
    } else {
        0.0
    }
}

/// The bound on a standard deviation's error from the bound `dvar` on its variance's.
fn std_bound(dvar: f64, std: f64) -> f64 {
    if std > 0.0 {
        dvar.sqrt().min(dvar / std)
    } else {
        dvar.sqrt()
    }
}

/// The QoIs' moments' error bound over `leaves` (each with its probability), with the unresolved mass: `tail`
/// (charged `TAIL_FACTOR` times the peak) and `excluded` (charged each QoI's divergence bound).
pub(super) fn assess_qois<'l>(
    ctx: &Context,
    sums: &QoiSums,
    leaves: impl Iterator<Item = (f64, &'l LeafQoi)>,
    (tail, excluded): (f64, f64),
) -> QoiAssessment {
    let wanted = sums.s1.len();
    if wanted == 0 {
        return QoiAssessment::default();
    }
    let unresolved: Vec<(f64, f64)> = (0..wanted)
        .map(|k| {
            let (t, b) = (TAIL_FACTOR * sums.peak[k], ctx.qoi_bounds[k]);
            (tail * t + excluded * b, tail * t * t + excluded * b * b)
        })
        .collect();
    let mut e1: Vec<f64> = unresolved.iter().map(|u| u.0).collect();
    let mut e2: Vec<f64> = unresolved.iter().map(|u| u.1).collect();
    for (p, leaf) in leaves {
        for k in 0..leaf.d1.len().min(wanted) {
            e1[k] += p * leaf.d1[k];
            e2[k] += p * leaf.d2[k];
        }
    }
    let mut a = QoiAssessment::default();
    for k in 0..wanted {
        let m = sums.s1[k];
        let mean = ctx.qoi_reference[k] + m;
        let std = (sums.s2[k] - m * m).max(0.0).sqrt();
        let scale = mean.abs().max(std);
        let error = |e1: f64, e2: f64| {
            let dstd = std_bound(e2 + 2.0 * m.abs() * e1 + e1 * e1, std);
            relative(e1, scale).max(relative(dstd, std))
        };
        a.errors.push(error(e1[k], e2[k]));
        a.floor = a.floor.max(error(unresolved[k].0, unresolved[k].1));
        a.offset.push(m.abs());
        a.mean_scale.push(scale);
        a.std.push(std);
    }
    a.estimate = a.errors.iter().copied().fold(0.0, f64::max);
    a
}

/// A leaf's share of the QoIs' bound: the larger of its mean and std parts, over the QoIs (linearised as the
/// series' indicator is).
pub(super) fn qoi_indicator(a: &QoiAssessment, leaf: &LeafQoi, p: f64) -> f64 {
    (0..a.errors.len().min(leaf.d1.len()))
        .map(|k| {
            let (d1, d2) = (p * leaf.d1[k], p * leaf.d2[k]);
            let mean = relative(d1, a.mean_scale[k]);
            let ds = if a.std[k] > 0.0 { (d2 + 2.0 * a.offset[k] * d1) / a.std[k] } else { 0.0 };
            mean.max(relative(ds, a.std[k]))
        })
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max)
}
