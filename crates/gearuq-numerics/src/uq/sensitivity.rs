//! Sobol indices, first order `S_i = Var(E[Y | xi_i]) / Var(Y)` and total `ST_i = E[Var(Y | xi_~i)] / Var(Y)`,
//! of every output series aggregated over the grid (`sum_j Var(E[Y_j | xi_i]) / sum_j Var(Y_j)`), by three
//! estimators: from chaos modes, by conditional quadrature over a tensor rule, and by pick-freeze sampling
//! (Saltelli 2010 first order, Jansen 1999 total, with 95 % intervals). Each estimator takes the model as a
//! function of the germs, so closed-form test functions (Ishigami) go through the same code as the gear.

use rayon::prelude::*;

use super::quadrature::Rule;
use super::statistics::{Moments, PowerSums};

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

/// Indices by conditional quadrature over the tensor product of `rules`: `f(xi)` is the output series at a
/// node (`entries` values, point-major with `outputs` per point), best centred on a reference path. Each germ
/// takes one pass over the rule with that germ varying fastest: `Var(E[Y | xi_i])` from the conditional means
/// over the others' nodes, `ST_i = 1 - Var(E[Y | xi_~i]) / Var(Y)` from the conditional means over its own.
/// Costs `d` times the rule's runs.
pub fn tensor<E: Send>(
    rules: &[Rule],
    outputs: usize,
    entries: usize,
    f: impl Fn(&[f64]) -> Result<Vec<f64>, E> + Sync,
) -> Result<Vec<Indices>, E> {
    let d = rules.len();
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
                            pass.second[e % outputs] += wg * wk * v * v;
                        }
                    }
                    for (e, &v) in given.iter().enumerate() {
                        pass.given_others[e % outputs] += wg * v * v;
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
            mean2[e % outputs] += m * m;
        }
        let mut cond2 = vec![0.0; outputs];
        for (k, m) in pass.conditional.iter().enumerate() {
            let wk = rules[i].weights[k];
            for (e, &v) in m.iter().enumerate() {
                cond2[e % outputs] += wk * v * v;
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
        })
        .collect())
}

/// Base samples per task of the pick-freeze estimator (a fixed split, merged in order).
const PICK_FREEZE_CHUNK: u64 = 64;

/// What the pick-freeze estimator gives: the indices, and the moments of the A and B samples.
pub struct PickFreeze {
    /// One entry per output.
    pub indices: Vec<Indices>,
    /// Moments of the 2N samples of A and B, per entry (`points * outputs`).
    pub moments: Moments,
}

/// Running sums of one chunk: per (germ, output) sums of the Saltelli and Jansen terms and their squares.
struct Terms {
    u: Vec<f64>,
    u2: Vec<f64>,
    v: Vec<f64>,
    v2: Vec<f64>,
}

/// Pick-freeze indices from `samples` base samples: `germs(k)` is the k-th independent draw of the germs (A's
/// row n is draw 2n, B's draw 2n + 1), `f` the output series (`points * outputs`, point-major), `reference`
/// a path to centre on. Costs `samples (d + 2)` runs. First order `mean(f(B) (f(A_B^i) - f(A)))`, total
/// `mean((f(A) - f(A_B^i))^2) / 2`, each summed over the grid and divided by the summed variance of A and B
/// together; the intervals are +/- 1.96 standard errors of the numerator's mean, over that variance.
pub fn pick_freeze<E: Send>(
    d: usize,
    samples: u64,
    points: usize,
    outputs: usize,
    reference: &[f64],
    germs: impl Fn(u64) -> Vec<f64> + Sync,
    f: impl Fn(&[f64]) -> Result<Vec<f64>, E> + Sync,
) -> Result<PickFreeze, E> {
    let entries = points * outputs;
    let chunks: Vec<(u64, u64)> =
        (0..samples).step_by(PICK_FREEZE_CHUNK as usize).map(|s| (s, (s + PICK_FREEZE_CHUNK).min(samples))).collect();
    let parts: Vec<Result<(Moments, Terms), E>> = chunks
        .par_iter()
        .map(|&(start, end)| {
            let mut sums = PowerSums::new(points, outputs);
            let size = d * outputs;
            let mut t = Terms { u: vec![0.0; size], u2: vec![0.0; size], v: vec![0.0; size], v2: vec![0.0; size] };
            for n in start..end {
                let (a, b) = (germs(2 * n), germs(2 * n + 1));
                let (ya, yb) = (f(&a)?, f(&b)?);
                for y in [&ya, &yb] {
                    for p in 0..points {
                        sums.add_point(p, &y[p * outputs..(p + 1) * outputs], &reference[p * outputs..], 1.0);
                    }
                    sums.finish_trajectory(1.0);
                }
                for i in 0..d {
                    let mut ab = a.clone();
                    ab[i] = b[i];
                    let yab = f(&ab)?;
                    let (mut u, mut v) = (vec![0.0; outputs], vec![0.0; outputs]);
                    for e in 0..entries {
                        let r = reference[e];
                        let (fa, fb, fab) = (ya[e] - r, yb[e] - r, yab[e] - r);
                        u[e % outputs] += fb * (fab - fa);
                        v[e % outputs] += 0.5 * (fa - fab) * (fa - fab);
                    }
                    for o in 0..outputs {
                        let k = i * outputs + o;
                        t.u[k] += u[o];
                        t.u2[k] += u[o] * u[o];
                        t.v[k] += v[o];
                        t.v2[k] += v[o] * v[o];
                    }
                }
            }
            Ok((Moments::from_power_sums(&sums, reference), t))
        })
        .collect();
    let mut moments = Moments::empty(entries);
    let size = d * outputs;
    let mut t = Terms { u: vec![0.0; size], u2: vec![0.0; size], v: vec![0.0; size], v2: vec![0.0; size] };
    for part in parts {
        let (m, p) = part?;
        moments.merge(&m);
        for k in 0..size {
            t.u[k] += p.u[k];
            t.u2[k] += p.u2[k];
            t.v[k] += p.v[k];
            t.v2[k] += p.v2[k];
        }
    }
    let st = moments.sample_statistics();
    let mut variance = vec![0.0; outputs];
    for (e, s) in st.std.iter().enumerate() {
        variance[e % outputs] += s * s;
    }
    let n = samples as f64;
    let interval = |sum: f64, sum2: f64, total: f64| -> (f64, [f64; 2]) {
        let mean = sum / n;
        let spread = ((sum2 / n - mean * mean).max(0.0) * n / (n - 1.0)).sqrt();
        let half = 1.96 * spread / n.sqrt();
        (share(mean, total), [share(mean - half, total), share(mean + half, total)])
    };
    let indices = (0..outputs)
        .map(|o| {
            let firsts: Vec<(f64, [f64; 2])> =
                (0..d).map(|i| interval(t.u[i * outputs + o], t.u2[i * outputs + o], variance[o])).collect();
            let totals: Vec<(f64, [f64; 2])> =
                (0..d).map(|i| interval(t.v[i * outputs + o], t.v2[i * outputs + o], variance[o])).collect();
            Indices {
                first_order: firsts.iter().map(|x| x.0).collect(),
                total: totals.iter().map(|x| x.0).collect(),
                first_order_ci95: Some(firsts.iter().map(|x| x.1).collect()),
                total_ci95: Some(totals.iter().map(|x| x.1).collect()),
            }
        })
        .collect();
    Ok(PickFreeze { indices, moments })
}

#[cfg(test)]
#[path = "sensitivity_tests.rs"]
mod tests;
