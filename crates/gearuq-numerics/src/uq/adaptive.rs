//! Adaptive multi-element collocation with an error bound (in the manner of Wan and Karniadakis's ME-gPC).
//!
//! The germ space is cut into boxes (elements). In each box every germ gets the 15-point Gauss-Kronrod rule
//! of its interval, weighted by the germ's density and normalised, so the box's rule integrates the box's
//! conditional measure; the box's weight is its exact probability. The 7-point Gauss rule is nested in the
//! Kronrod one, so the difference "Gauss in germ k, Kronrod in the others" minus "Kronrod everywhere" costs no
//! run and measures the quadrature error along germ k. For a converging rule it bounds the error of the Gauss
//! rule, so it grossly overstates the error of the Kronrod value that is reported: the estimate errs on the
//! safe side.
//!
//! - **Statistics.** `mean = ref + sum_e p_e E_e[d]`, `E[d^2] = sum_e p_e E_e[d^2]`, `var = E[d^2] - (mean -
//!   ref)^2`, with `d = q - ref` and `ref` the nominal trajectory (so the sums do not cancel).
//! - **Error bound.** Pointwise, `|dmean| <= E1 = sum_e p_e sum_k |K1 - G1_k|`, `|dE[d^2]| <= E2` likewise,
//!   `|dvar| <= E2 + 2 |mean - ref| E1 + E1^2`, `|dstd| <= min(sqrt|dvar|, |dvar| / std)`; the reported estimate
//!   is the relative L2 norm of those bounds (the larger of mean and std, over the outputs).
//! - **Refinement.** Each box's indicator is its share of that bound; boxes are bisected (along the germ with
//!   the largest share) in decreasing order until half the total indicator is covered (Doerfler marking), until
//!   the estimate meets the tolerance or the run budget is spent.
//! - **Tails.** A Gaussian germ is truncated at `|xi| = TRUNCATION` (8: mass 1.2e-15). The response beyond is
//!   taken to stay within `TAIL_FACTOR` (10) times the largest deviation `|d|` met at the nodes of the outer
//!   band `TRUNCATION - 2 <= |xi| <= TRUNCATION` (an assumption: the response far out resembles the response
//!   just inside; a node there that diverges fails or excludes its box as below, it is not assumed away); the tail mass
//!   `p` then adds `p 10 |d|max` to E1 and `p (10 |d|max)^2` to E2, so it is in the estimate, not hidden.
//!   The mass of a box excluded below is charged the integrator's divergence bound `B` instead.
//! - **Instability.** A node whose response grows past `B` (the linear model no longer describes the gear)
//!   makes its box unusable. If the box is too light to matter (`p B` and `sqrt(p) B` below a hundredth of the
//!   tolerance, relative to the nominal response's RMS) it is excluded and accounted for as above; otherwise it
//!   is bisected down to a germ width of 1/32 to isolate the diverging region, and if a heavy broken box remains
//!   the solver fails, naming the diverging elements, their probability and values, like collocation. Bounded growth (inside a damped instability
//!   tongue over a finite time) is a number like any other and is simply resolved by refinement.

use multiversion::multiversion;
use rayon::prelude::*;

use super::distributions::erfc;
use super::monte_carlo::{describe_failures, nominal_reference, Failure};
use super::{system_at, Control, Distribution, Problem, Series, SolveError, SolverOutput};
use crate::dynamics::batch::StepPlan;
use crate::dynamics::{DynamicsError, Integrator, LinearSystem, Schedule, DIVERGENCE_FACTOR};

/// Where a Gaussian germ is truncated: the mass beyond `|xi| = 8` is 1.2e-15.
pub const TRUNCATION: f64 = 8.0;

/// Kronrod 15-point abscissae on [-1, 1], non-negative half, descending (QUADPACK's qk15).
const XGK: [f64; 8] = [
    0.991_455_371_120_812_6,
    0.949_107_912_342_758_5,
    0.864_864_423_359_769_1,
    0.741_531_185_599_394_4,
    0.586_087_235_467_691_1,
    0.405_845_151_377_397_2,
    0.207_784_955_007_898_5,
    0.0,
];
/// Kronrod 15-point weights for [`XGK`].
const WGK: [f64; 8] = [
    0.022_935_322_010_529_22,
    0.063_092_092_629_978_55,
    0.104_790_010_322_250_2,
    0.140_653_259_715_525_9,
    0.169_004_726_639_267_9,
    0.190_350_578_064_785_4,
    0.204_432_940_075_298_9,
    0.209_482_141_084_727_8,
];
/// Gauss 7-point weights of the odd-indexed entries of [`XGK`] (1, 3, 5, 7).
const WG: [f64; 4] =
    [0.129_484_966_168_869_7, 0.279_705_391_489_276_7, 0.381_830_050_505_118_9, 0.417_959_183_673_469_4];

/// The response beyond the truncation is taken to stay within this many times the largest deviation met.
pub const TAIL_FACTOR: f64 = 10.0;

/// A box that cannot be integrated is bisected down to this germ width before the solver gives up on it.
const BROKEN_WIDTH: f64 = 1.0 / 32.0;

/// Doerfler marking: each pass bisects the boxes with the largest indicators until they cover this fraction.
const MARKING: f64 = 0.3;

/// Nodes per germ and box.
const NODES: usize = 15;

/// The 15 Kronrod nodes on [-1, 1], ascending, with Kronrod and Gauss weights (0 off the Gauss nodes).
fn kronrod_rule() -> [(f64, f64, f64); NODES] {
    let mut out = [(0.0, 0.0, 0.0); NODES];
    for i in 0..8 {
        let g = if i % 2 == 1 { WG[i / 2] } else { 0.0 };
        out[i] = (-XGK[i], WGK[i], g);
        out[NODES - 1 - i] = (XGK[i], WGK[i], g);
    }
    out
}

/// Settings of the adaptive solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Target relative L2 error (the larger of mean and std, every output).
    pub tolerance: f64,
    /// Most deterministic runs.
    pub max_runs: u64,
}

/// One element of the final partition.
#[derive(Debug, Clone, PartialEq)]
pub struct Element {
    /// Bounds of the element in each germ.
    pub germ: Vec<(f64, f64)>,
    /// Bounds of the element in each parameter's own units.
    pub parameter: Vec<(f64, f64)>,
    /// The element's probability.
    pub probability: f64,
    /// The element's share of the error estimate (0 for excluded elements).
    pub indicator: f64,
    /// Whether the element was left out because a node diverged and its mass is negligible.
    pub excluded: bool,
}

/// What the adaptive solver reports beyond the series.
#[derive(Debug, Clone, PartialEq)]
pub struct Details {
    /// The final partition.
    pub elements: Vec<Element>,
    /// Whether the estimate met the tolerance (false: the run budget was spent first).
    pub converged: bool,
    /// Germ truncation of Gaussian germs.
    pub truncation: f64,
    /// Probability outside the truncated germ box.
    pub tail_probability: f64,
    /// Probability of elements excluded because a node diverged.
    pub excluded_probability: f64,
}

/// Probability of a germ interval under the germ's measure.
fn germ_probability(d: &Distribution, a: f64, b: f64) -> f64 {
    match d {
        Distribution::Normal { .. } => {
            let s = std::f64::consts::SQRT_2;
            if a >= 0.0 {
                0.5 * (erfc(a / s) - erfc(b / s))
            } else if b <= 0.0 {
                0.5 * (erfc(-b / s) - erfc(-a / s))
            } else {
                1.0 - 0.5 * (erfc(-a / s) + erfc(b / s))
            }
        }
        Distribution::Uniform { .. } => ((b.min(1.0) - a.max(-1.0)) / 2.0).max(0.0),
    }
}

/// The germ's density (up to a constant factor, which normalisation removes).
fn germ_density(d: &Distribution, x: f64) -> f64 {
    match d {
        Distribution::Normal { .. } => (-0.5 * x * x).exp(),
        Distribution::Uniform { .. } => 1.0,
    }
}

/// The box's rule along one germ: nodes, normalised Kronrod weights, normalised Gauss weights.
fn interval_rule(d: &Distribution, a: f64, b: f64) -> Vec<(f64, f64, f64)> {
    let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
    let mut rule: Vec<(f64, f64, f64)> = kronrod_rule()
        .iter()
        .map(|&(x, wk, wg)| {
            let xi = c + h * x;
            let rho = germ_density(d, xi);
            (xi, wk * rho, wg * rho)
        })
        .collect();
    let (sk, sg): (f64, f64) = rule.iter().fold((0.0, 0.0), |(a, b), r| (a + r.1, b + r.2));
    for r in rule.iter_mut() {
        r.1 /= sk;
        r.2 /= sg;
    }
    rule
}

/// Runs one deterministic system and writes the chosen outputs at every grid point into `out`
/// (`points * outputs`, point-major). Uses the same step operators as the batch stepper.
pub(crate) fn trajectory(
    system: &LinearSystem,
    schedule: &Schedule,
    plan: &StepPlan,
    outputs: &[usize],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    let integrator = Integrator::new(system, schedule)?;
    let peak = match system.dof() {
        8 => run_eight(&integrator, plan, outputs, out),
        1 => run_fixed::<1>(&integrator, plan, outputs, out),
        2 => run_fixed::<2>(&integrator, plan, outputs, out),
        _ => {
            let o = outputs.len();
            integrator.run(schedule, |j, q| {
                for (k, &i) in outputs.iter().enumerate() {
                    out[j * o + k] = q[i];
                }
                true
            })?;
            return Ok(());
        }
    };
    let bound = integrator.parts().bound;
    if peak.is_finite() && peak <= bound {
        Ok(())
    } else {
        Err(DynamicsError::Diverged { step: schedule.steps, magnitude: peak, bound })
    }
}

#[multiversion(targets("x86_64+avx512f+avx512vl+avx512dq+avx2+fma", "x86_64+avx2+fma"))]
fn run_eight(integrator: &Integrator, plan: &StepPlan, outputs: &[usize], out: &mut [f64]) -> f64 {
    run_fixed::<8>(integrator, plan, outputs, out)
}

/// The step loop in fixed-size arrays; returns the largest |q| (NaN if the run blew up).
#[inline(always)]
fn run_fixed<const N: usize>(integrator: &Integrator, plan: &StepPlan, outputs: &[usize], out: &mut [f64]) -> f64 {
    let parts = integrator.parts();
    let columns = |m: &nalgebra::DMatrix<f64>| {
        let mut c = [[0.0; N]; N];
        for (k, col) in c.iter_mut().enumerate() {
            for (i, x) in col.iter_mut().enumerate() {
                *x = m[(i, k)];
            }
        }
        c
    };
    let vector = |v: &nalgebra::DVector<f64>| {
        let mut c = [0.0; N];
        c.copy_from_slice(v.as_slice());
        c
    };
    let transition: Vec<[[f64; N]; N]> = parts.transition.iter().map(columns).collect();
    let gain: Vec<[[f64; N]; N]> = parts.velocity_gain.iter().map(columns).collect();
    let forcing: Vec<[f64; N]> = parts.forcing.iter().map(vector).collect();
    let mut u = vector(parts.initial_displacement);
    let mut v = vector(parts.initial_velocity);
    let o = outputs.len();
    for (k, &i) in outputs.iter().enumerate() {
        out[k] = u[i];
    }
    let mut peak = 0.0_f64;
    for (j, (&pair, &to)) in plan.pair.iter().zip(&plan.to).enumerate() {
        let p = &transition[pair as usize];
        let r = &gain[to as usize];
        let mut next = forcing[pair as usize];
        for k in 0..N {
            let (uk, vk) = (u[k], v[k]);
            for i in 0..N {
                next[i] = p[k][i].mul_add(uk, next[i]);
                next[i] = r[k][i].mul_add(vk, next[i]);
            }
        }
        for i in 0..N {
            v[i] = parts.half_a2 * (next[i] - u[i]) - v[i];
            peak = peak.max(next[i].abs());
        }
        u = next;
        let row = &mut out[(j + 1) * o..(j + 2) * o];
        for (k, &i) in outputs.iter().enumerate() {
            row[k] = u[i];
        }
    }
    if u.iter().chain(&v).any(|x| !x.is_finite()) {
        peak = f64::NAN;
    }
    peak
}

/// A germ box.
type GermBox = Vec<(f64, f64)>;

/// An evaluated element: its box, probability, Kronrod moments and per-germ Gauss-Kronrod differences.
struct Leaf {
    germ: GermBox,
    probability: f64,
    /// `E_e[d]` and `E_e[d^2]` by the Kronrod rule (`points * outputs`), stored in f32 to bound memory (the
    /// global sums are kept in f64 and only subtract these when the leaf is split).
    k1: Vec<f32>,
    k2: Vec<f32>,
    /// `sum_k |K1 - G1_k|` and `sum_k |K2 - G2_k|`.
    d1: Vec<f32>,
    d2: Vec<f32>,
    /// `|K - G_k|` norms per germ (mean part, second-moment part), for choosing the split direction.
    per_germ: Vec<(f64, f64)>,
    /// Share of the error estimate.
    indicator: f64,
    /// Largest |d| at any node of the outer band of a Gaussian germ.
    peak: f64,
}

/// An element that could not be used: a node diverged.
struct Broken {
    germ: GermBox,
    probability: f64,
    failures: Vec<Failure>,
}

/// What evaluating a box gives.
enum Evaluated {
    Leaf(Leaf),
    Broken(Broken),
}

/// Shared context of one solve.
struct Context<'a> {
    problem: &'a Problem<'a>,
    plan: StepPlan,
    /// Nominal trajectory, outputs only, point-major.
    reference: Vec<f64>,
    entries: usize,
}

/// Per-thread accumulator of a box's weighted sums.
struct Acc {
    k1: Vec<f64>,
    k2: Vec<f64>,
    g1: Vec<Vec<f64>>,
    g2: Vec<Vec<f64>>,
    buffer: Vec<f64>,
    failures: Vec<Failure>,
    runs: u64,
    peak: f64,
}

impl Context<'_> {
    fn evaluate(&self, germ: &GermBox, control: &dyn Control) -> Result<Evaluated, SolveError> {
        let inputs = self.problem.inputs;
        let dim = inputs.len();
        let rules: Vec<Vec<(f64, f64, f64)>> =
            germ.iter().zip(inputs).map(|(&(a, b), d)| interval_rule(d, a, b)).collect();
        let probability: f64 = germ.iter().zip(inputs).map(|(&(a, b), d)| germ_probability(d, a, b)).product();
        let count = NODES.pow(dim as u32);
        let entries = self.entries;
        let fresh = || Acc {
            k1: vec![0.0; entries],
            k2: vec![0.0; entries],
            g1: vec![vec![0.0; entries]; dim],
            g2: vec![vec![0.0; entries]; dim],
            buffer: vec![0.0; entries],
            failures: Vec::new(),
            runs: 0,
            peak: 0.0,
        };
        let acc = (0..count)
            .into_par_iter()
            .with_min_len(4)
            .try_fold(fresh, |mut acc, index| {
                if control.cancelled() {
                    return Err(SolveError::Cancelled);
                }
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
                let outer = xi.iter().zip(inputs).any(|(x, d)| {
                    matches!(d, Distribution::Normal { .. }) && x.abs() >= TRUNCATION - 2.0
                });
                let values = self.problem.values_at(&xi);
                acc.runs += 1;
                let outcome = system_at(self.problem, &values).map_err(|e| e.to_string()).and_then(|sys| {
                    trajectory(&sys, self.problem.schedule, &self.plan, self.problem.outputs, &mut acc.buffer)
                        .map_err(|e| match e {
                            DynamicsError::Diverged { magnitude, bound, .. } => {
                                format!("the response grew past the divergence bound (|q| = {magnitude:.3e}, bound {bound:.3e})")
                            }
                            other => other.to_string(),
                        })
                });
                if let Err(reason) = outcome {
                    acc.failures.push(Failure { index: index as u64, values, reason });
                    return Ok(acc);
                }
                // Plain multiply-adds: this code is not compiled per instruction set, and `mul_add` would call
                // a software fma.
                let Acc { k1, k2, g1, g2, buffer, peak, .. } = &mut acc;
                for ((x, r), (a, b)) in buffer.iter_mut().zip(&self.reference).zip(k1.iter_mut().zip(k2.iter_mut())) {
                    let d = *x - r;
                    *x = d;
                    *a += wk * d;
                    *b += wk * d * d;
                }
                if outer {
                    *peak = buffer.iter().fold(*peak, |m, d| m.max(d.abs()));
                }
                for (m, &g) in gk.iter().enumerate() {
                    if g != 0.0 {
                        for ((d, a), b) in buffer.iter().zip(g1[m].iter_mut()).zip(g2[m].iter_mut()) {
                            *a += g * d;
                            *b += g * d * d;
                        }
                    }
                }
                Ok(acc)
            })
            .try_reduce_with(|mut a, b| {
                for e in 0..entries {
                    a.k1[e] += b.k1[e];
                    a.k2[e] += b.k2[e];
                }
                for m in 0..dim {
                    for e in 0..entries {
                        a.g1[m][e] += b.g1[m][e];
                        a.g2[m][e] += b.g2[m][e];
                    }
                }
                a.failures.extend(b.failures);
                a.runs += b.runs;
                a.peak = a.peak.max(b.peak);
                Ok(a)
            })
            .unwrap_or_else(|| Ok(fresh()))?;
        if !acc.failures.is_empty() {
            let mut failures = acc.failures;
            failures.sort_by_key(|f| f.index);
            return Ok(Evaluated::Broken(Broken { germ: germ.clone(), probability, failures }));
        }
        let mut d1 = vec![0.0_f32; entries];
        let mut d2 = vec![0.0_f32; entries];
        let mut per_germ = Vec::with_capacity(dim);
        for m in 0..dim {
            let (mut n1, mut n2) = (0.0, 0.0);
            for e in 0..entries {
                let a = (acc.k1[e] - acc.g1[m][e]).abs();
                let b = (acc.k2[e] - acc.g2[m][e]).abs();
                d1[e] += a as f32;
                d2[e] += b as f32;
                n1 += a * a;
                n2 += b * b;
            }
            per_germ.push((probability * n1.sqrt(), probability * n2.sqrt()));
        }
        Ok(Evaluated::Leaf(Leaf {
            germ: germ.clone(),
            probability,
            k1: acc.k1.iter().map(|&x| x as f32).collect(),
            k2: acc.k2.iter().map(|&x| x as f32).collect(),
            d1,
            d2,
            per_germ,
            indicator: 0.0,
            peak: acc.peak,
        }))
    }
}

/// The global state: f64 sums over the leaves and the mass accounted for only by the bound.
struct Global {
    s1: Vec<f64>,
    s2: Vec<f64>,
    /// Probability beyond the truncation.
    tail: f64,
    /// Probability of excluded boxes.
    excluded: f64,
    /// The divergence bound B.
    bound: f64,
    /// Largest |d| met at a node of the outer band so far.
    peak: f64,
}

impl Global {
    /// Pointwise bounds the unresolved mass adds to E1 and E2.
    fn unresolved(&self) -> (f64, f64) {
        let t = TAIL_FACTOR * self.peak;
        (self.tail * t + self.excluded * self.bound, self.tail * t * t + self.excluded * self.bound * self.bound)
    }
}

/// Statistics of the global sums and the pointwise error bounds.
struct Assessment {
    mean: Vec<f64>,
    std: Vec<f64>,
    /// Relative L2 error bound, the larger of mean and std, over the outputs.
    estimate: f64,
    /// Pointwise weights turning a leaf's |dE[d]| and |dE[d^2]| into its share of the std bound.
    std_weight: Vec<f64>,
    mean_norm: Vec<f64>,
    std_norm: Vec<f64>,
    /// The part of the estimate no refinement can reduce (the unresolved mass alone).
    floor: f64,
}

fn assess(ctx: &Context, global: &Global, leaves: &[Leaf]) -> Assessment {
    let entries = ctx.entries;
    let outputs = ctx.problem.outputs.len();
    let (u1, u2) = global.unresolved();
    let mut e1: Vec<f64> = vec![u1; entries];
    let mut e2: Vec<f64> = vec![u2; entries];
    const CHUNK: usize = 8192;
    e1.par_chunks_mut(CHUNK).zip(e2.par_chunks_mut(CHUNK)).enumerate().for_each(|(c, (a, b))| {
        let offset = c * CHUNK;
        for leaf in leaves {
            let (d1, d2) = (&leaf.d1[offset..offset + a.len()], &leaf.d2[offset..offset + b.len()]);
            for i in 0..a.len() {
                a[i] += leaf.probability * d1[i] as f64;
                b[i] += leaf.probability * d2[i] as f64;
            }
        }
    });
    let mut mean = vec![0.0; entries];
    let mut std = vec![0.0; entries];
    let mut dmean2 = vec![0.0; outputs];
    let mut dstd2 = vec![0.0; outputs];
    let mut fmean2 = vec![0.0; outputs];
    let mut fstd2 = vec![0.0; outputs];
    let mut mean2 = vec![0.0; outputs];
    let mut std2 = vec![0.0; outputs];
    let mut std_weight = vec![0.0; entries];
    for e in 0..entries {
        let o = e % outputs;
        let m = global.s1[e];
        mean[e] = ctx.reference[e] + m;
        let var = (global.s2[e] - m * m).max(0.0);
        std[e] = var.sqrt();
        let dvar = e2[e] + 2.0 * m.abs() * e1[e] + e1[e] * e1[e];
        let dstd = if std[e] > 0.0 { dvar.sqrt().min(dvar / std[e]) } else { dvar.sqrt() };
        // A leaf's share of the std bound, linearised: |d std| ~ (|dE2| + 2 |m| |dE1|) / std.
        std_weight[e] = if std[e] > 0.0 { 1.0 / std[e] } else { 0.0 };
        let fvar = u2 + 2.0 * m.abs() * u1 + u1 * u1;
        let fstd = if std[e] > 0.0 { fvar.sqrt().min(fvar / std[e]) } else { fvar.sqrt() };
        fmean2[o] += u1 * u1;
        fstd2[o] += fstd * fstd;
        dmean2[o] += e1[e] * e1[e];
        dstd2[o] += dstd * dstd;
        mean2[o] += mean[e] * mean[e];
        std2[o] += var;
    }
    let rel = |d: f64, n: f64| {
        if n > 0.0 {
            (d / n).sqrt()
        } else if d > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    };
    let estimate = (0..outputs).map(|o| rel(dmean2[o], mean2[o]).max(rel(dstd2[o], std2[o]))).fold(0.0, f64::max);
    let floor = (0..outputs).map(|o| rel(fmean2[o], mean2[o]).max(rel(fstd2[o], std2[o]))).fold(0.0, f64::max);
    Assessment {
        mean,
        std,
        estimate,
        std_weight,
        mean_norm: mean2.iter().map(|x| x.sqrt()).collect(),
        std_norm: std2.iter().map(|x| x.sqrt()).collect(),
        floor,
    }
}

/// A leaf's share of the bound: the larger of its mean and std parts, over the outputs (relative L2).
fn indicator(ctx: &Context, global: &Global, a: &Assessment, leaf: &Leaf) -> f64 {
    let outputs = ctx.problem.outputs.len();
    let mut m = vec![0.0; outputs];
    let mut s = vec![0.0; outputs];
    for e in 0..ctx.entries {
        let o = e % outputs;
        let d1 = leaf.probability * leaf.d1[e] as f64;
        let d2 = leaf.probability * leaf.d2[e] as f64;
        m[o] += d1 * d1;
        let ds = (d2 + 2.0 * global.s1[e].abs() * d1) * a.std_weight[e];
        s[o] += ds * ds;
    }
    (0..outputs)
        .map(|o| {
            let rm = if a.mean_norm[o] > 0.0 { m[o].sqrt() / a.mean_norm[o] } else { 0.0 };
            let rs = if a.std_norm[o] > 0.0 { s[o].sqrt() / a.std_norm[o] } else { 0.0 };
            rm.max(rs)
        })
        .fold(0.0, f64::max)
}

/// The initial partition of one germ (finer in one germ, coarser in many, where a box costs `15^d` runs).
fn initial_cuts(d: &Distribution, dim: usize) -> Vec<f64> {
    match (d, dim) {
        (Distribution::Normal { .. }, 1) => vec![-TRUNCATION, -4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0, TRUNCATION],
        (Distribution::Normal { .. }, 2) => vec![-TRUNCATION, -2.0, 0.0, 2.0, TRUNCATION],
        (Distribution::Normal { .. }, _) => vec![-TRUNCATION, 0.0, TRUNCATION],
        (Distribution::Uniform { .. }, 1) => vec![-1.0, -0.5, 0.0, 0.5, 1.0],
        (Distribution::Uniform { .. }, 2) => vec![-1.0, 0.0, 1.0],
        (Distribution::Uniform { .. }, _) => vec![-1.0, 1.0],
    }
}

/// Deterministic runs of the initial partition: the least `max_runs` the solver accepts.
pub fn initial_runs(inputs: &[Distribution]) -> u64 {
    let dim = inputs.len();
    let boxes: u64 = inputs.iter().map(|d| initial_cuts(d, dim).len() as u64 - 1).product();
    boxes.saturating_mul((NODES as u64).saturating_pow(dim as u32))
}

/// Solves the problem by adaptive multi-element collocation.
pub fn solve(problem: &Problem, settings: Settings, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    if !(settings.tolerance > 0.0 && settings.tolerance.is_finite()) {
        return Err(SolveError::Invalid("the adaptive tolerance must be a positive number".into()));
    }
    let dim = problem.inputs.len();
    if dim == 0 {
        return Err(SolveError::Invalid("adaptive collocation needs at least one uncertain input".into()));
    }
    let per_box = NODES.pow(dim as u32) as u64;
    let least = initial_runs(problem.inputs);
    if settings.max_runs < least {
        return Err(SolveError::Invalid(format!(
            "adaptive collocation needs at least {least} runs for its initial partition in {dim} germs"
        )));
    }
    let n = problem.system.dof();
    let outputs = problem.outputs.len();
    let points = problem.schedule.points();
    let nominal = system_at(problem, &problem.values_at(&vec![0.0; dim]))?;
    let full = nominal_reference(problem);
    let reference: Vec<f64> =
        (0..points).flat_map(|j| problem.outputs.iter().map(move |&i| (j, i))).map(|(j, i)| full[j * n + i]).collect();
    let ctx = Context {
        problem,
        plan: StepPlan::new(problem.schedule, nominal.stiffness.len()),
        reference,
        entries: points * outputs,
    };
    let bound = DIVERGENCE_FACTOR * nominal.scale(problem.schedule.steps as f64 * problem.schedule.dt);
    // The box and its tail mass.
    let total_box: f64 = problem
        .inputs
        .iter()
        .map(|d| match d {
            Distribution::Normal { .. } => germ_probability(d, -TRUNCATION, TRUNCATION),
            Distribution::Uniform { .. } => 1.0,
        })
        .product();
    let mut global = Global {
        s1: vec![0.0; ctx.entries],
        s2: vec![0.0; ctx.entries],
        tail: (1.0 - total_box).max(0.0),
        excluded: 0.0,
        bound,
        peak: 0.0,
    };
    // A scale for deciding whether a diverged box is negligible: the nominal response's RMS per output.
    let nominal_rms = {
        let mut s = vec![0.0; outputs];
        for (e, r) in ctx.reference.iter().enumerate() {
            s[e % outputs] += r * r;
        }
        s.iter().map(|x| (x / points as f64).sqrt()).fold(f64::INFINITY, f64::min).max(f64::MIN_POSITIVE)
    };
    let negligible = |p: f64| {
        let b = bound / nominal_rms;
        p * b < 0.01 * settings.tolerance && p.sqrt() * b < 0.01 * settings.tolerance
    };

    let cuts: Vec<Vec<f64>> = problem.inputs.iter().map(|d| initial_cuts(d, dim)).collect();
    let mut pending: Vec<GermBox> = vec![Vec::new()];
    for c in &cuts {
        let mut next = Vec::new();
        for b in &pending {
            for w in c.windows(2) {
                let mut nb = b.clone();
                nb.push((w[0], w[1]));
                next.push(nb);
            }
        }
        pending = next;
    }
    let mut leaves: Vec<Leaf> = Vec::new();
    let mut excluded: Vec<Broken> = Vec::new();
    let mut runs: u64 = 0;
    let mut first_estimate: Option<f64> = None;
    let (estimate, converged, assessment) = loop {
        // Evaluate the pending boxes; a broken box too heavy to leave out is bisected (along its widest germ)
        // down to `BROKEN_WIDTH`, so the diverging region is isolated rather than the whole box condemned.
        let mut fatal: Vec<Broken> = Vec::new();
        while !pending.is_empty() {
            let evaluated: Vec<Result<Evaluated, SolveError>> =
                pending.par_iter().map(|b| ctx.evaluate(b, control)).collect();
            runs += per_box * pending.len() as u64;
            pending.clear();
            for r in evaluated {
                match r? {
                    Evaluated::Leaf(leaf) => {
                        global.peak = global.peak.max(leaf.peak);
                        for e in 0..ctx.entries {
                            global.s1[e] += leaf.probability * leaf.k1[e] as f64;
                            global.s2[e] += leaf.probability * leaf.k2[e] as f64;
                        }
                        leaves.push(leaf);
                    }
                    Evaluated::Broken(b) if negligible(b.probability) => {
                        global.excluded += b.probability;
                        excluded.push(b);
                    }
                    Evaluated::Broken(b) => {
                        let k = (0..dim)
                            .max_by(|&x, &y| (b.germ[x].1 - b.germ[x].0).total_cmp(&(b.germ[y].1 - b.germ[y].0)))
                            .unwrap_or(0);
                        let (lo, hi) = b.germ[k];
                        if hi - lo <= BROKEN_WIDTH || runs + 2 * per_box > settings.max_runs {
                            fatal.push(b);
                        } else {
                            let mid = 0.5 * (lo + hi);
                            let mut left = b.germ.clone();
                            left[k] = (lo, mid);
                            let mut right = b.germ;
                            right[k] = (mid, hi);
                            pending.push(left);
                            pending.push(right);
                        }
                    }
                }
            }
        }
        if !fatal.is_empty() {
            fatal.sort_by(|a, b| b.probability.total_cmp(&a.probability));
            let values = |x: f64, k: usize| problem.inputs[k].from_germ(x);
            let mass: f64 = fatal.iter().map(|b| b.probability).sum();
            let shown: Vec<String> = fatal
                .iter()
                .take(8)
                .map(|b| {
                    let range: Vec<String> = b
                        .germ
                        .iter()
                        .enumerate()
                        .map(|(k, &(lo, hi))| {
                            format!("{} in [{:.6}, {:.6}]", problem.system.input_name(k), values(lo, k), values(hi, k))
                        })
                        .collect();
                    format!("{} (probability {:.3e})", range.join(", "), b.probability)
                })
                .collect();
            let failures: Vec<Failure> = fatal.iter().flat_map(|b| b.failures.iter().cloned()).collect();
            return Err(SolveError::Diverged(format!(
                "adaptive collocation: the response diverges on {} element{} of total probability {mass:.3e}, too heavy to leave out at tolerance {:.1e}: {}{}; {}",
                fatal.len(),
                if fatal.len() == 1 { "" } else { "s" },
                settings.tolerance,
                shown.join("; "),
                if fatal.len() > 8 { "; ..." } else { "" },
                describe_failures(problem, &failures, per_box * fatal.len() as u64, "node")
            )));
        }
        pending.clear();
        let a = assess(&ctx, &global, &leaves);
        leaves.par_iter_mut().for_each(|leaf| leaf.indicator = indicator(&ctx, &global, &a, leaf));
        let first = *first_estimate.get_or_insert(a.estimate.max(settings.tolerance * 1.0001));
        let progress = if a.estimate <= settings.tolerance {
            1.0
        } else {
            let by_error = (first / a.estimate).ln() / (first / settings.tolerance).ln();
            by_error.max(runs as f64 / settings.max_runs as f64)
        };
        control.report(progress.clamp(0.0, 1.0));
        if a.estimate <= settings.tolerance {
            break (a.estimate, true, a);
        }
        // What refinement cannot reduce already dominates: stop rather than spend the budget for nothing.
        if a.floor > 0.5 * a.estimate {
            break (a.estimate, false, a);
        }
        // Doerfler marking: the largest indicators covering half their total, within the budget.
        let mut order: Vec<usize> = (0..leaves.len()).collect();
        order.sort_by(|&i, &j| leaves[j].indicator.total_cmp(&leaves[i].indicator));
        let total: f64 = leaves.iter().map(|l| l.indicator).sum();
        let budget = (settings.max_runs.saturating_sub(runs) / (2 * per_box)) as usize;
        let mut marked = Vec::new();
        let mut covered = 0.0;
        for &i in &order {
            if marked.len() >= budget || (covered >= MARKING * total && marked.len() >= 2) || leaves[i].indicator <= 0.0
            {
                break;
            }
            // Boxes narrower than this in every germ are not split further (a kink would never converge).
            if leaves[i].germ.iter().all(|&(lo, hi)| hi - lo < 1e-6) {
                continue;
            }
            covered += leaves[i].indicator;
            marked.push(i);
        }
        if marked.is_empty() {
            break (a.estimate, false, a);
        }
        marked.sort_unstable_by(|a, b| b.cmp(a));
        for i in marked {
            let leaf = leaves.swap_remove(i);
            for e in 0..ctx.entries {
                global.s1[e] -= leaf.probability * leaf.k1[e] as f64;
                global.s2[e] -= leaf.probability * leaf.k2[e] as f64;
            }
            let k = (0..dim)
                .max_by(|&x, &y| {
                    let (ax, ay) = (leaf.per_germ[x], leaf.per_germ[y]);
                    (ax.0 + ax.1 / nominal_rms).total_cmp(&(ay.0 + ay.1 / nominal_rms))
                })
                .unwrap_or(0);
            let (lo, hi) = leaf.germ[k];
            let mid = 0.5 * (lo + hi);
            let mut left = leaf.germ.clone();
            left[k] = (lo, mid);
            let mut right = leaf.germ;
            right[k] = (mid, hi);
            pending.push(left);
            pending.push(right);
        }
    };
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v.iter().skip(i).step_by(outputs).copied().collect() };
    let series = (0..outputs)
        .map(|i| Series { mean: pick(&assessment.mean, i), std: pick(&assessment.std, i), ..Series::default() })
        .collect();
    let to_parameter = |g: &GermBox| -> Vec<(f64, f64)> {
        g.iter().zip(problem.inputs).map(|(&(a, b), d)| (d.from_germ(a), d.from_germ(b))).collect()
    };
    let mut elements: Vec<Element> = leaves
        .iter()
        .map(|l| Element {
            germ: l.germ.clone(),
            parameter: to_parameter(&l.germ),
            probability: l.probability,
            indicator: l.indicator,
            excluded: false,
        })
        .chain(excluded.iter().map(|b| Element {
            germ: b.germ.clone(),
            parameter: to_parameter(&b.germ),
            probability: b.probability,
            indicator: 0.0,
            excluded: true,
        }))
        .collect();
    elements.sort_by(|a, b| {
        a.germ
            .iter()
            .zip(&b.germ)
            .map(|(x, y)| x.0.total_cmp(&y.0))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let details = Details {
        elements,
        converged,
        truncation: TRUNCATION,
        tail_probability: (1.0 - total_box).max(0.0),
        excluded_probability: excluded.iter().map(|b| b.probability).sum::<f64>() + 0.0,
    };
    Ok(SolverOutput {
        series,
        samples: None,
        runs,
        error_estimate: Some(estimate),
        system_size: n,
        warnings: Vec::new(),
        details: Some(super::Details::Adaptive(details)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uq::basis::Family;
    use crate::uq::quadrature::gauss;

    #[test]
    fn kronrod_rule_contains_gauss_and_is_exact_to_degree_22() {
        let rule = kronrod_rule();
        let g7 = gauss(Family::Legendre, 7);
        let gauss_nodes: Vec<(f64, f64)> = rule.iter().filter(|r| r.2 > 0.0).map(|r| (r.0, r.2)).collect();
        assert_eq!(gauss_nodes.len(), 7);
        for ((x, w), (y, v)) in gauss_nodes.iter().zip(g7.nodes.iter().zip(&g7.weights)) {
            assert!((x - y).abs() < 1e-15 && (w / 2.0 - v).abs() < 1e-15, "{x} {y} {w} {v}");
        }
        for k in 0..=22 {
            let m: f64 = rule.iter().map(|r| r.1 * r.0.powi(k)).sum();
            let exact = if k % 2 == 0 { 2.0 / (k as f64 + 1.0) } else { 0.0 };
            assert!((m - exact).abs() < 1e-14, "degree {k}: {m} vs {exact}");
        }
    }

    #[test]
    fn gear_short_grid_meets_the_tolerance_against_a_composite_reference() {
        use crate::model::{schedule, GearModel, Parameter, ParameterSet, TimeGrid};
        let base = ParameterSet::guerine2015();
        let sched = schedule(&base, TimeGrid { mesh_periods: 10, steps_per_period: 100 });
        let model = GearModel { base, uncertain: vec![Parameter::WheelRadius] };
        let inputs = [Distribution::Normal { mean: 1.0, std: 0.1 }];
        let outputs = [0, 1, 5];
        let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &outputs };
        let truth =
            crate::uq::reference::statistics(&problem, &crate::uq::reference::composite(&inputs[0], 8.0, 160, 8));
        let finer =
            crate::uq::reference::statistics(&problem, &crate::uq::reference::composite(&inputs[0], 8.0, 320, 8));
        assert!(crate::uq::relative_l2(&truth, &finer) < 1e-9);
        let out = solve(&problem, Settings { tolerance: 1e-3, max_runs: 20_000 }, &crate::uq::Unattended).unwrap();
        let error = crate::uq::relative_l2(&out.series, &finer);
        let estimate = out.error_estimate.unwrap();
        assert!(estimate <= 1e-3 && error <= estimate, "error {error}, estimate {estimate}");
    }

    #[test]
    fn germ_probabilities_add_up() {
        let d = Distribution::Normal { mean: 1.0, std: 0.1 };
        let cuts = [-8.0, -3.0, -0.5, 0.0, 2.0, 8.0];
        let total: f64 = cuts.windows(2).map(|w| germ_probability(&d, w[0], w[1])).sum();
        assert!((total - (1.0 - erfc(8.0 / std::f64::consts::SQRT_2))).abs() < 1e-15);
        assert!((germ_probability(&d, -1.0, 1.0) - 0.682_689_492_137_085_9).abs() < 1e-14);
    }
}
