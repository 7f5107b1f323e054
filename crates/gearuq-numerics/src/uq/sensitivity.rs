//! Sobol indices, first order `S_i = Var(E[Y | xi_i]) / Var(Y)` and total `ST_i = E[Var(Y | xi_~i)] / Var(Y)`,
//! of every output series aggregated over the grid (`sum_j Var(E[Y_j | xi_i]) / sum_j Var(Y_j)`), by three
//! estimators: from chaos modes, by conditional quadrature over a tensor rule, and by pick-freeze sampling
//! (Saltelli 2010 first order, Jansen 1999 total, with 95 % intervals). Each estimator takes the model as a
//! function of the germs, so closed-form test functions (Ishigami) go through the same code as the gear.
//! Besides series, an estimator takes scalars (QoIs, one number per run) in the same output vector, as its
//! [`Layout`] says.

use rayon::prelude::*;

use super::quadrature::Rule;

#[path = "pick_freeze.rs"]
mod pick_freeze;
pub use pick_freeze::{pick_freeze, PickFreeze};

/// The indices of one output, one entry per germ.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Indices {
    /// First-order indices.
    pub first_order: Vec<f64>,
    /// Total indices.
    pub total: Vec<f64>,
    /// 95 % intervals of the first-order indices (sampling estimators only).
    pub first_order_ci95: Option<Vec<[f64; 2]>>,
    /// 95 % intervals of the total indices (sampling estimators only).
    pub total_ci95: Option<Vec<[f64; 2]>>,
    /// The variance the indices are shares of (summed over the grid for a series); 0 for a deterministic
    /// output, whose indices are then 0.
    pub variance: f64,
}

/// How an estimator's output vector is laid out: `series` values at each of `points` grid points
/// (point-major), then `scalars` single numbers (QoIs). Output `o < series` is a series, whose indices are
/// aggregated over the grid; output `series + k` is scalar k.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Grid points of the series.
    pub points: usize,
    /// Series, each with a value at every point.
    pub series: usize,
    /// Scalars after the series.
    pub scalars: usize,
}

impl Layout {
    /// Series only.
    pub fn series(points: usize, series: usize) -> Self {
        Layout { points, series, scalars: 0 }
    }

    /// Scalars only.
    pub fn scalars(scalars: usize) -> Self {
        Layout { points: 0, series: 0, scalars }
    }

    /// Values in the output vector.
    pub fn entries(&self) -> usize {
        self.points * self.series + self.scalars
    }

    /// Outputs: the series, then the scalars.
    pub fn outputs(&self) -> usize {
        self.series + self.scalars
    }

    /// The values of the series, `points * series`, before the scalars.
    pub fn grid(&self) -> usize {
        self.points * self.series
    }

    /// The output entry `e` belongs to.
    #[inline]
    pub fn output(&self, e: usize) -> usize {
        let grid = self.grid();
        if e < grid {
            e % self.series
        } else {
            self.series + (e - grid)
        }
    }
}

/// `x / total`, or 0 where the total variance is 0 (a deterministic output).
fn share(x: f64, total: f64) -> f64 {
    if total > 0.0 {
        x / total
    } else {
        0.0
    }
}

/// Chaos modes' energies for one output, summed over the grid: each mode's square goes to the variance, to
/// the first-order sum of the germ it alone involves, and to the total sum of every germ it involves.
#[derive(Debug, Clone)]
pub struct ModeSums {
    first: Vec<f64>,
    total: Vec<f64>,
    variance: f64,
}

impl ModeSums {
    /// Empty sums over `d` germs.
    pub fn new(d: usize) -> Self {
        ModeSums { first: vec![0.0; d], total: vec![0.0; d], variance: 0.0 }
    }

    /// Adds the coefficient `c` of the basis function of multi-index `alpha` (not the constant).
    #[inline]
    pub fn add(&mut self, alpha: &[usize], c: f64) {
        let c2 = c * c;
        self.variance += c2;
        let mut involved = alpha.iter().enumerate().filter(|(_, &a)| a > 0).map(|(i, _)| i);
        if let (Some(only), None) = (involved.next(), involved.next()) {
            self.first[only] += c2;
        }
        for (i, &a) in alpha.iter().enumerate() {
            if a > 0 {
                self.total[i] += c2;
            }
        }
    }

    /// The indices.
    pub fn finish(&self) -> Indices {
        Indices {
            first_order: self.first.iter().map(|&x| share(x, self.variance)).collect(),
            total: self.total.iter().map(|&x| share(x, self.variance)).collect(),
            first_order_ci95: None,
            total_ci95: None,
            variance: self.variance,
        }
    }
}

/// Sums over one germ's pass of the tensor rule (that germ varying fastest).
struct Pass {
    /// `m[k][entry]`: the conditional mean given the germ at its node k (times nothing: weights applied).
    conditional: Vec<Vec<f64>>,
    /// Per output: `sum_g w_g sum_j E[Y_j | xi_~i = g]^2`.
    given_others: Vec<f64>,
    /// Per output: `sum_nodes w sum_j Y_j^2`.
    second: Vec<f64>,
}

impl Pass {
    fn new(n: usize, entries: usize, outputs: usize) -> Self {
        Pass { conditional: vec![vec![0.0; entries]; n], given_others: vec![0.0; outputs], second: vec![0.0; outputs] }
    }

    fn merge(&mut self, other: Pass) {
        for (a, b) in self.conditional.iter_mut().zip(other.conditional) {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
        self.given_others.iter_mut().zip(other.given_others).for_each(|(x, y)| *x += y);
        self.second.iter_mut().zip(other.second).for_each(|(x, y)| *x += y);
    }
}

/// Relative size below which a variance is round-off of the second moment it was computed from.
const ROUND_OFF: f64 = 1e-12;

/// Groups of other germs' nodes handled by one task (a fixed split, so the sums do not depend on threads).
const GROUPS_PER_TASK: usize = 8;

/// Indices by conditional quadrature over the tensor product of `rules`: `f(xi)` is the output vector at a
/// node (as `layout` says), best centred on a reference path. Each germ
/// takes one pass over the rule with that germ varying fastest: `Var(E[Y | xi_i])` from the conditional means
/// over the others' nodes, `ST_i = 1 - Var(E[Y | xi_~i]) / Var(Y)` from the conditional means over its own.
/// Costs `d` times the rule's runs.
pub fn tensor<E: Send>(
    rules: &[Rule],
    layout: Layout,
    f: impl Fn(&[f64]) -> Result<Vec<f64>, E> + Sync,
) -> Result<Vec<Indices>, E> {
    let d = rules.len();
    let (outputs, entries) = (layout.outputs(), layout.entries());
    let mut first = vec![vec![0.0; d]; outputs];
    let mut total = vec![vec![0.0; d]; outputs];
    let mut variance = vec![0.0; outputs];
    for i in 0..d {
        let others: Vec<usize> = (0..d).filter(|&k| k != i).collect();
        let groups: usize = others.iter().map(|&k| rules[k].nodes.len()).product();
        let n = rules[i].nodes.len();
        let tasks: Vec<(usize, usize)> =
            (0..groups).step_by(GROUPS_PER_TASK).map(|s| (s, (s + GROUPS_PER_TASK).min(groups))).collect();
        let parts: Vec<Result<Pass, E>> = tasks
            .par_iter()
            .map(|&(start, end)| {
                let mut pass = Pass::new(n, entries, outputs);
                let mut xi = vec![0.0; d];
                for g in start..end {
                    // The others' node indices of group g (the last of them varying fastest).
                    let mut rest = g;
                    let mut wg = 1.0;
                    for &k in others.iter().rev() {
                        let len = rules[k].nodes.len();
                        xi[k] = rules[k].nodes[rest % len];
                        wg *= rules[k].weights[rest % len];
                        rest /= len;
                    }
                    let mut given = vec![0.0; entries];
                    for k in 0..n {
                        xi[i] = rules[i].nodes[k];
                        let y = f(&xi)?;
                        let wk = rules[i].weights[k];
                        for (e, &v) in y.iter().enumerate() {
                            given[e] += wk * v;
                            pass.conditional[k][e] += wg * v;
                            pass.second[layout.output(e)] += wg * wk * v * v;
                        }
                    }
                    for (e, &v) in given.iter().enumerate() {
                        pass.given_others[layout.output(e)] += wg * v * v;
                    }
                }
                Ok(pass)
            })
            .collect();
        let mut pass = Pass::new(n, entries, outputs);
        for p in parts {
            pass.merge(p?);
        }
        // The mean from this pass, and sum_j mean_j^2 per output.
        let mut mean = vec![0.0; entries];
        for (k, m) in pass.conditional.iter().enumerate() {
            let wk = rules[i].weights[k];
            mean.iter_mut().zip(m).for_each(|(a, b)| *a += wk * b);
        }
        let mut mean2 = vec![0.0; outputs];
        for (e, &m) in mean.iter().enumerate() {
            mean2[layout.output(e)] += m * m;
        }
        let mut cond2 = vec![0.0; outputs];
        for (k, m) in pass.conditional.iter().enumerate() {
            let wk = rules[i].weights[k];
            for (e, &v) in m.iter().enumerate() {
                cond2[layout.output(e)] += wk * v * v;
            }
        }
        for o in 0..outputs {
            // A variance at round-off of the second moment is a deterministic output's: zero.
            let v = pass.second[o] - mean2[o];
            let v = if v <= ROUND_OFF * pass.second[o] { 0.0 } else { v };
            if i == 0 {
                variance[o] = v;
            }
            first[o][i] = cond2[o] - mean2[o];
            total[o][i] = v - (pass.given_others[o] - mean2[o]);
        }
    }
    Ok((0..outputs)
        .map(|o| Indices {
            first_order: first[o].iter().map(|&x| share(x, variance[o])).collect(),
            total: total[o].iter().map(|&x| share(x, variance[o])).collect(),
            first_order_ci95: None,
            total_ci95: None,
            variance: variance[o],
        })
        .collect())
}

#[cfg(test)]
#[path = "sensitivity_tests.rs"]
mod tests;
