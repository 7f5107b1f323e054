//! What the surrogate methods (pc, collocation, adaptive) share for their QoI distributions: seeded germ
//! draws, tensor Lagrange interpolation through a rule's nodes, moments by a rule, and the summaries.

use rayon::prelude::*;

use super::{summarize, Request, Source, Summary};
use crate::uq::Problem;

/// The germs of `count` seeded draws: draw i uses ChaCha8 on stream i of `seed`, as Monte Carlo sample i.
pub(crate) fn draw_germs(problem: &Problem, seed: u64, count: u64) -> Vec<Vec<f64>> {
    (0..count).into_par_iter().map(|i| crate::uq::monte_carlo::sample_germs(problem, seed, i)).collect()
}

/// The Lagrange interpolant on a tensor grid: one sorted set of distinct nodes per germ, values in tensor
/// order (the last germ fastest, as [`crate::uq::quadrature::TensorRule`] lists its nodes).
///
/// Beyond the outermost node of an axis it holds the edge value: a germ is clamped to the nodes' hull on each
/// axis before the basis is taken. The polynomial through n nodes, extrapolated into a Gaussian germ's tail,
/// grows like xi^(n-1) and soon leaves anything a run could give (a negative RMS); nothing past the nodes
/// says more than the edge node does.
pub(crate) struct TensorInterpolant {
    axes: Vec<Vec<f64>>,
    barycentric: Vec<Vec<f64>>,
    /// Each axis's smallest and largest node.
    hull: Vec<(f64, f64)>,
}

impl TensorInterpolant {
    /// The interpolant on the grid of `axes`.
    pub(crate) fn new(axes: Vec<Vec<f64>>) -> Self {
        let barycentric = axes
            .iter()
            .map(|x| {
                (0..x.len())
                    .map(|i| 1.0 / (0..x.len()).filter(|&k| k != i).map(|k| x[i] - x[k]).product::<f64>())
                    .collect()
            })
            .collect();
        let hull = axes
            .iter()
            .map(|x| x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &n| (lo.min(n), hi.max(n))))
            .collect();
        TensorInterpolant { axes, barycentric, hull }
    }

    /// Each axis's Lagrange basis at germ point `xi` clamped to the nodes' hull (barycentric form; exact at a
    /// node).
    fn basis(&self, xi: &[f64]) -> Vec<Vec<f64>> {
        self.axes
            .iter()
            .zip(&self.barycentric)
            .zip(self.hull.iter().zip(xi))
            .map(|((nodes, w), (&(lo, hi), &x))| {
                // Inside the hull x is unchanged (so are the bits); outside it lands on the edge node.
                let x = if x < lo {
                    lo
                } else if x > hi {
                    hi
                } else {
                    x
                };
                if let Some(hit) = nodes.iter().position(|&n| n == x) {
                    return (0..nodes.len()).map(|i| if i == hit { 1.0 } else { 0.0 }).collect();
                }
                let terms: Vec<f64> = nodes.iter().zip(w).map(|(&n, &wi)| wi / (x - n)).collect();
                let total: f64 = terms.iter().sum();
                terms.iter().map(|t| t / total).collect()
            })
            .collect()
    }

    /// The interpolants of `columns` values per node (`values[node * columns + c]`) at `xi`.
    pub(crate) fn eval(&self, values: &[f64], columns: usize, xi: &[f64]) -> Vec<f64> {
        let basis = self.basis(xi);
        let mut out = vec![0.0; columns];
        let count: usize = self.axes.iter().map(Vec::len).product();
        for node in 0..count {
            let (mut rest, mut weight) = (node, 1.0);
            for (k, b) in basis.iter().enumerate().rev() {
                let size = self.axes[k].len();
                weight *= b[rest % size];
                rest /= size;
            }
            if weight != 0.0 {
                for (o, v) in out.iter_mut().zip(&values[node * columns..(node + 1) * columns]) {
                    *o += weight * v;
                }
            }
        }
        out
    }
}

/// Mean and std of values under weights summing to (about) one, two-pass; normalised by the weights' sum.
pub(crate) fn rule_moments(values: &[f64], weights: &[f64]) -> (f64, f64) {
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return (0.0, 0.0);
    }
    let mean = values.iter().zip(weights).map(|(v, w)| w * v).sum::<f64>() / total;
    let var = values.iter().zip(weights).map(|(v, w)| w * (v - mean) * (v - mean)).sum::<f64>() / total;
    (mean, var.max(0.0).sqrt())
}

/// The contact probability by a rule: the weight of the nodes whose `contact_loss` is positive.
pub(crate) fn rule_probability(lost: &[f64], weights: &[f64]) -> f64 {
    let total: f64 = weights.iter().sum();
    let lost: f64 = lost.iter().zip(weights).filter(|(v, _)| **v > 0.0).map(|(_, w)| w).sum();
    if total > 0.0 {
        (lost / total).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// The summaries of the wanted QoIs from surrogate draws (`draws[k]`, QoI k's values) and the method's
/// own moments (`moments[k]`). Each drawn value is first kept inside its quantity's range
/// ([`super::Quantity::range`]): an interpolant may overshoot between nodes where no run could (an RMS below 0,
/// a contact-loss share above 1).
pub(crate) fn surrogate_summaries(request: &Request, moments: &[(f64, f64)], draws: Vec<Vec<f64>>) -> Vec<Summary> {
    request
        .quantities
        .iter()
        .zip(moments)
        .zip(draws)
        .filter(|(_, v)| !v.is_empty())
        .map(|((wanted, &m), mut v)| {
            let (lo, hi) = wanted.qoi.quantity.range();
            for x in &mut v {
                // Comparisons, not f64::clamp, so a value in range (-0.0 included) keeps its bits.
                if *x < lo {
                    *x = lo;
                } else if *x > hi {
                    *x = hi;
                }
            }
            summarize(&v, wanted, &request.probabilities, Source::Surrogate, Some(m))
        })
        .collect()
}
