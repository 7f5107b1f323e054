//! Evaluating one box: every node of its tensor Gauss-Kronrod rule is run, and the deviations from the nominal
//! trajectory are reduced to the box's Kronrod moments and its per-germ Gauss-Kronrod differences.

use rayon::prelude::*;

use super::qoi_error::LeafQoi;
use super::{germ_at_normal_score, Context, GermBox, NODES, TRUNCATION};
use crate::dynamics::DynamicsError;
use crate::uq::basis::Family;
use crate::uq::qoi::evaluate;
use crate::uq::quadrature::kronrod_interval;
use crate::uq::sampling::{model_at, record, Failure, Model};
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

/// Per-thread accumulator of a box's weighted sums.
struct Acc {
    k1: Vec<f64>,
    k2: Vec<f64>,
    g1: Vec<Vec<f64>>,
    g2: Vec<Vec<f64>>,
    buffer: Vec<f64>,
    /// The whole state of a tracked node's run (`points * dof`).
    full: Vec<f64>,
    /// Tracked nodes' QoI values, by node index.
    qoi: Vec<(usize, Vec<f64>)>,
    failures: Vec<Failure>,
    runs: u64,
    peak: Vec<f64>,
}

impl Context<'_> {
    /// Runs every node of `germ`'s rule, in parallel, and reduces them to a leaf (or a broken box if a node
    /// failed).
    pub(super) fn evaluate(&self, germ: &GermBox, control: &dyn Control) -> Result<Evaluated, SolveError> {
        let inputs = self.problem.inputs;
        let dim = inputs.len();
        let rules: Vec<IntervalRule> = germ.iter().zip(inputs).map(|(&(a, b), d)| kronrod_interval(d, a, b)).collect();
        let probability: f64 = germ.iter().zip(inputs).map(|(&(a, b), d)| d.germ_probability(a, b)).product();
        let count = NODES.pow(dim as u32);
        let entries = self.entries;
        let fresh = || Acc::new(entries, dim, self.bounds.len());
        let acc = (0..count)
            .into_par_iter()
            .with_min_len(4)
            .try_fold(fresh, |mut acc, index| {
                if control.cancelled() {
                    return Err(SolveError::Cancelled);
                }
                self.run_node(&rules, index, &mut acc);
                Ok(acc)
            })
            .try_reduce_with(|mut a, b| {
                a.merge(b);
                Ok(a)
            })
            .unwrap_or_else(|| Ok(fresh()))?;
        let mut evaluated = acc.finish(self, germ, probability);
        if let Evaluated::Leaf(leaf) = &mut evaluated {
            *leaf.qoi = self.leaf_qoi(&rules, &leaf.qoi_values);
        }
        Ok(evaluated)
    }

    /// Runs node `index` of the box's tensor rule and adds its weighted deviations into `acc` (or its failure).
    fn run_node(&self, rules: &[IntervalRule], index: usize, acc: &mut Acc) {
        let (xi, wk, gk) = node(rules, index);
        let outer = self.outer(&xi);
        let values = self.problem.values_at(&xi);
        acc.runs += 1;
        let outcome = model_at(self.problem, &values).map_err(|e| e.to_string()).and_then(|sys| {
            if self.request.is_empty() {
                return record(&sys, self.problem.schedule, &self.plan, self.problem.outputs, &mut acc.buffer)
                    .map_err(node_failure);
            }
            self.run_tracked(&sys, &values, index, acc)
        });
        if let Err(reason) = outcome {
            acc.failures.push(Failure { index: index as u64, values, reason });
            return;
        }
        acc.add_trajectory(self, wk, &gk, outer);
    }
}

impl Context<'_> {
    /// Whether the germ point `xi` is in the outer band of a Gaussian (or Laguerre) germ, whose deviations
    /// bound the tail beyond the truncation.
    pub(super) fn outer(&self, xi: &[f64]) -> bool {
        xi.iter().zip(self.problem.inputs).any(|(&x, d)| match d.family() {
            Family::Hermite => x.abs() >= TRUNCATION - 2.0,
            Family::Laguerre { .. } => x >= germ_at_normal_score(d, TRUNCATION - 2.0),
            Family::Legendre | Family::Jacobi { .. } => false,
        })
    }

    /// A node's run when derived outputs or QoIs are asked: the whole state is recorded, the assessed columns
    /// (the chosen coordinates, then the derived outputs) are copied out of it, and the node's QoIs are kept.
    fn run_tracked(&self, model: &Model, values: &[f64], index: usize, acc: &mut Acc) -> Result<(), String> {
        let schedule = self.problem.schedule;
        let sys = model.linear();
        let n = sys.dof();
        let all: Vec<usize> = (0..n).collect();
        acc.full.resize(schedule.points() * n, 0.0);
        record(model, schedule, &self.plan, &all, &mut acc.full).map_err(node_failure)?;
        let mesh = self.problem.system.mesh(values, sys);
        let columns = self.columns;
        for j in 0..schedule.points() {
            let q = &acc.full[j * n..(j + 1) * n];
            let row = &mut acc.buffer[j * columns..(j + 1) * columns];
            let picked = self.problem.outputs.len();
            for (x, &i) in row.iter_mut().zip(self.problem.outputs) {
                *x = q[i];
            }
            for (x, output) in row[picked..].iter_mut().zip(&self.request.outputs) {
                *x = output.value(mesh.as_ref(), schedule.level(j), q);
            }
        }
        let qois = self
            .qois
            .iter()
            .map(|qoi| evaluate(qoi, mesh.as_ref(), schedule, &acc.full).map_err(|e| e.to_string()))
            .collect::<Result<Vec<f64>, String>>()?;
        acc.qoi.push((index, qois));
        Ok(())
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

/// Why a node's run failed, for messages.
fn node_failure(e: DynamicsError) -> String {
    match e {
        DynamicsError::Diverged { magnitude, bound, .. } => {
            format!("the response grew past the divergence bound (|q| = {magnitude:.3e}, bound {bound:.3e})")
        }
        other => other.to_string(),
    }
}

impl Acc {
    /// Empty sums for `entries` values and `dim` germs.
    fn new(entries: usize, dim: usize, groups: usize) -> Self {
        Acc {
            k1: vec![0.0; entries],
            k2: vec![0.0; entries],
            g1: vec![vec![0.0; entries]; dim],
            g2: vec![vec![0.0; entries]; dim],
            buffer: vec![0.0; entries],
            full: Vec::new(),
            qoi: Vec::new(),
            failures: Vec::new(),
            runs: 0,
            peak: vec![0.0; groups],
        }
    }

    /// Turns the trajectory in `buffer` into deviations from `reference` and adds them with the node's Kronrod
    /// weight `wk` and Gauss-in-one-germ weights `gk`; `outer` nodes also raise the peak deviation.
    fn add_trajectory(&mut self, ctx: &Context, wk: f64, gk: &[f64], outer: bool) {
        let reference = &ctx.reference;
        // Plain multiply-adds: this code is not compiled per instruction set, and `mul_add` would call
        // a software fma.
        let Acc { k1, k2, g1, g2, buffer, peak, .. } = self;
        for ((x, r), (a, b)) in buffer.iter_mut().zip(reference).zip(k1.iter_mut().zip(k2.iter_mut())) {
            let d = *x - r;
            *x = d;
            *a += wk * d;
            *b += wk * d * d;
        }
        if outer {
            if peak.len() == 1 {
                peak[0] = buffer.iter().fold(peak[0], |m, d| m.max(d.abs()));
            } else {
                // Derived columns are in other units (N for the mesh force): each keeps its own peak.
                let columns = ctx.columns;
                for (e, d) in buffer.iter().enumerate() {
                    let g = ctx.group(e % columns);
                    peak[g] = peak[g].max(d.abs());
                }
            }
        }
        for (m, &g) in gk.iter().enumerate() {
            if g != 0.0 {
                for ((d, a), b) in buffer.iter().zip(g1[m].iter_mut()).zip(g2[m].iter_mut()) {
                    *a += g * d;
                    *b += g * d * d;
                }
            }
        }
    }

    /// Adds another thread's sums into these.
    fn merge(&mut self, b: Acc) {
        let (entries, dim) = (self.k1.len(), self.g1.len());
        for e in 0..entries {
            self.k1[e] += b.k1[e];
            self.k2[e] += b.k2[e];
        }
        for m in 0..dim {
            for e in 0..entries {
                self.g1[m][e] += b.g1[m][e];
                self.g2[m][e] += b.g2[m][e];
            }
        }
        self.failures.extend(b.failures);
        self.qoi.extend(b.qoi);
        self.runs += b.runs;
        for (p, q) in self.peak.iter_mut().zip(&b.peak) {
            *p = p.max(*q);
        }
    }

    /// The box `germ` of probability `probability` as these sums leave it: broken if a node failed, else a
    /// leaf with its moments in f32 and its Gauss-Kronrod differences (the split direction's norms over the
    /// columns that enter the error estimate only, [`Context::governs`]).
    fn finish(self, ctx: &Context, germ: &GermBox, probability: f64) -> Evaluated {
        if !self.failures.is_empty() {
            let mut failures = self.failures;
            failures.sort_by_key(|f| f.index);
            return Evaluated::Broken(Broken { germ: germ.clone(), probability, failures });
        }
        let (entries, dim) = (self.k1.len(), self.g1.len());
        let mut d1 = vec![0.0_f32; entries];
        let mut d2 = vec![0.0_f32; entries];
        let mut per_germ = Vec::with_capacity(dim);
        let governed: Vec<bool> = (0..ctx.columns).map(|c| ctx.governs(c)).collect();
        for m in 0..dim {
            let (mut n1, mut n2) = (0.0, 0.0);
            for e in 0..entries {
                let a = (self.k1[e] - self.g1[m][e]).abs();
                let b = (self.k2[e] - self.g2[m][e]).abs();
                d1[e] += a as f32;
                d2[e] += b as f32;
                if governed[e % ctx.columns] {
                    n1 += a * a;
                    n2 += b * b;
                }
            }
            per_germ.push((probability * n1.sqrt(), probability * n2.sqrt()));
        }
        let mut qoi = self.qoi;
        qoi.sort_by_key(|(index, _)| *index);
        Evaluated::Leaf(Leaf {
            qoi_values: qoi.into_iter().flat_map(|(_, v)| v).collect(),
            germ: germ.clone(),
            probability,
            k1: self.k1.iter().map(|&x| x as f32).collect(),
            k2: self.k2.iter().map(|&x| x as f32).collect(),
            d1,
            d2,
            per_germ,
            indicator: 0.0,
            peak: self.peak,
            qoi: Box::default(),
            split_by_qoi: false,
        })
    }
}
