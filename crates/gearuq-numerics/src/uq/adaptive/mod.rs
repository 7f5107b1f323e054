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
//!   the largest share) in decreasing order until the marked boxes cover 30 % of the total indicator and number
//!   at least two (Doerfler marking, `MARKING`); passes repeat until the estimate meets the tolerance, the run budget
//!   is spent, or what refinement cannot reduce (the unresolved mass below) is more than half the estimate.
//! - **Tails.** A Gaussian germ is truncated at `|xi| = TRUNCATION` (8: mass 1.2e-15). The response beyond is
//!   taken to stay within `TAIL_FACTOR` (10) times the largest deviation `|d|` met at the nodes of the outer
//!   band `TRUNCATION - 2 <= |xi| <= TRUNCATION` (an assumption: the response far out resembles the response
//!   just inside; a node there that diverges fails or excludes its box as below, it is not assumed away); the
//!   tail mass `p` then adds `p 10 |d|max` to E1 and `p (10 |d|max)^2` to E2, so it is in the estimate, not
//!   hidden. The mass of a box excluded below is charged the integrator's divergence bound `B` instead.
//! - **Instability.** A node whose response grows past `B` (the linear model no longer describes the gear)
//!   makes its box unusable. If the box is too light to matter (`p B` and `sqrt(p) B` below a hundredth of the
//!   tolerance, relative to the nominal response's RMS) it is excluded and accounted for as above; otherwise it
//!   is bisected down to a germ width of 1/32 to isolate the diverging region, and if a heavy broken box remains
//!   the solver fails, naming the diverging elements, their probability and values, like collocation. Bounded
//!   growth (inside a damped instability tongue over a finite time) is a number like any other and is simply
//!   resolved by refinement.
//!
//! - **Runs.** Each box's nodes go through the batch kernel, eight to a lane group (boxes in parallel, a box's
//!   nodes in one batch), and the kernel's observer adds every lane's state at every point to the box's sums,
//!   node by node in node order: no path is stored, and the sums are the same bits whatever the thread count
//!   or instruction set. The paths are the kernel's (the split form for the gear), which round differently
//!   from the reference step loop's dense form: the results agree with it to about 1e-10 relative, not bit
//!   for bit ([`Integration::PerNode`] keeps that loop, for the systems the kernel has no size for).
//!
//! The files follow one pass of the solver: `evaluate` reduces a box's nodes into a leaf, `runs` runs them,
//! `assess` turns the leaves into statistics, the error bound and each leaf's indicator, `refine` keeps the
//! partition (initial boxes, marking, bisection) and `report` writes the result or the divergence error.

mod assess;
#[cfg(test)]
mod batch_tests;
mod evaluate;
mod leaf_pass;
mod norms;
mod qoi_error;
mod quantities;
mod reduce;
mod refine;
mod report;
mod runs;
mod spare;
mod tile;

use rayon::prelude::*;

use super::qoi::{evaluate_at, Mesh, Output, Qoi, Quantity, Request, Statistic};
use super::quadrature::KRONROD_NODES;
use super::sampling::{checked_request, nominal_derived, nominal_reference};
use super::{system_at, Control, Distribution, Problem, SolveError, SolverOutput};
use crate::dynamics::batch::StepPlan;
use assess::{assess, indicators, Global};
use refine::{initial_boxes, initial_cuts, Partition};
pub use runs::Integration;
use spare::Spare;

/// Where a Gaussian germ is truncated: the mass beyond `|xi| = 8` is 1.2e-15.
pub const TRUNCATION: f64 = 8.0;

/// The germ at the normal score `z`: the Gaussian germ itself, the others through their quantile, so a
/// Laguerre germ's partition and truncation mirror the Gaussian's (the same tail masses).
pub(super) fn germ_at_normal_score(d: &Distribution, z: f64) -> f64 {
    match d.family() {
        crate::uq::basis::Family::Hermite => z,
        _ => d.germ_quantile(crate::uq::special::normal_cdf(z), crate::uq::special::normal_cdf(-z)),
    }
}

/// The germ range the partition covers: Gaussian germs truncated at +/- [`TRUNCATION`], a Laguerre germ where
/// its upper tail holds the Gaussian's mass beyond it, the bounded germs whole.
pub(super) fn germ_range(d: &Distribution) -> (f64, f64) {
    match d.family() {
        crate::uq::basis::Family::Hermite => (-TRUNCATION, TRUNCATION),
        crate::uq::basis::Family::Laguerre { .. } => (0.0, germ_at_normal_score(d, TRUNCATION)),
        _ => (-1.0, 1.0),
    }
}

/// The response beyond the truncation is taken to stay within this many times the largest deviation met.
pub const TAIL_FACTOR: f64 = 10.0;

/// Nodes per germ and box.
const NODES: usize = KRONROD_NODES;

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

/// A germ box.
type GermBox = Vec<(f64, f64)>;

/// Shared context of one solve.
struct Context<'a> {
    problem: &'a Problem<'a>,
    settings: Settings,
    plan: StepPlan,
    /// How the nodes are integrated.
    integration: Integration,
    /// Nominal trajectory, the assessed columns only, point-major.
    reference: Vec<f64>,
    entries: usize,
    /// Columns of the assessed series: the coordinate outputs, then the derived ones.
    columns: usize,
    /// The derived outputs, QoIs and contact check asked for (checked against the problem).
    request: Request,
    /// The QoIs each node evaluates ([`Request::tracked_qois`]).
    qois: Vec<Qoi>,
    /// The wanted QoIs' values at the nominal inputs: the reference their moments are taken about.
    qoi_reference: Vec<f64>,
    /// Their scales (the nominal value's size, 1 where it is zero), to compare QoIs of other units.
    qoi_scale: Vec<f64>,
    /// Their divergence bounds, in their units: what an excluded box's mass is charged.
    qoi_bounds: Vec<f64>,
    /// The divergence bound of each column group: the coordinates share `bound`, each derived column has its
    /// own, in its units (see [`Context::group`]).
    bounds: Vec<f64>,
    /// Deterministic runs per box: `15^d`.
    per_box: u64,
    /// The integrator's divergence bound B, from the nominal system.
    bound: f64,
    /// The nominal response's RMS, the smallest over the outputs: the scale that makes B and second-moment
    /// differences comparable with the response.
    nominal_rms: f64,
    /// Split leaves' f32 vectors, for the next pass's leaves.
    spare_leaf: Spare<f32>,
    /// A pass's assessment buffers, for the next pass's.
    spare_assessment: Spare<f64>,
}

impl<'a> Context<'a> {
    /// The nominal system's trajectory, step plan and divergence bound.
    fn new(
        problem: &'a Problem<'a>,
        settings: Settings,
        request: &Request,
        integration: Integration,
    ) -> Result<Self, SolveError> {
        let dim = problem.inputs.len();
        let n = problem.system.dof();
        let points = problem.schedule.points();
        let nominal = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
        let request = checked_request(problem, request, &nominal)?;
        // The derived outputs are more columns of the assessed series: the tolerance governs them too.
        let outputs = problem.outputs.len() + request.outputs.len();
        let full = nominal_reference(problem);
        let derived = nominal_derived(problem, &request.outputs, &full);
        let nd = request.outputs.len();
        let mut reference = Vec::with_capacity(points * outputs);
        for j in 0..points {
            reference.extend(problem.outputs.iter().map(|&i| full[j * n + i]));
            reference.extend_from_slice(&derived[j * nd..(j + 1) * nd]);
        }
        let bound = problem.schedule.divergence_bound(&nominal);
        let nominal_rms = nominal_rms(&reference, outputs, points);
        // A derived column's bound: the coordinates' bound through the line of action (and the stiffness).
        let values = problem.values_at(&problem.nominal_germ());
        let mesh = problem.system.mesh(&values, &nominal);
        let derived_bounds: Vec<f64> = request
            .outputs
            .iter()
            .map(|o| {
                let line = mesh.as_ref().map_or(1.0, |m| m.line.iter().map(|l| l.abs()).sum::<f64>());
                let k = mesh.as_ref().map_or(1.0, |m| m.stiffness.iter().fold(0.0_f64, |a, &b| a.max(b.abs())));
                match o {
                    Output::MeshForce => bound * line * k,
                    // An indicator never leaves [0, 1].
                    Output::Separated => 1.0,
                    _ => bound * line,
                }
            })
            .collect();
        let wanted: Vec<Qoi> = request.quantities.iter().map(|w| w.qoi).collect();
        // No QoI wanted, no second nominal run (it would give no value).
        let qoi_reference = if wanted.is_empty() {
            Vec::new()
        } else {
            evaluate_at(problem.system, &values, problem.schedule, &wanted)
                .ok()
                .filter(|v| v.iter().all(|x| x.is_finite()))
                .unwrap_or_else(|| vec![0.0; wanted.len()])
        };
        let qoi_scale = qoi_reference.iter().map(|x| if *x != 0.0 { x.abs() } else { 1.0 }).collect();
        let qoi_bounds = wanted.iter().map(|q| qoi_bound(q, bound, mesh.as_ref())).collect();
        Ok(Context {
            problem,
            qoi_reference,
            qoi_scale,
            qoi_bounds,
            settings,
            plan: StepPlan::new(problem.schedule, nominal.stiffness.len()),
            integration,
            reference,
            entries: points * outputs,
            columns: outputs,
            bounds: std::iter::once(bound).chain(derived_bounds).collect(),
            qois: request.tracked_qois(),
            request,
            per_box: NODES.pow(dim as u32) as u64,
            bound,
            nominal_rms,
            spare_leaf: Spare::new(),
            spare_assessment: Spare::new(),
        })
    }

    /// Whether a broken box of probability `p` is too light to matter: charged the bound B, it would move the
    /// estimate by less than a hundredth of the tolerance.
    /// The group of column `c`: 0 for every coordinate column, 1 + k for derived column k, each with its own
    /// peak and divergence bound in the unresolved mass.
    fn group(&self, c: usize) -> usize {
        let coordinates = self.problem.outputs.len();
        if c < coordinates {
            0
        } else {
            1 + c - coordinates
        }
    }

    /// Whether column `c` enters the error estimate. The `separated` indicator does not: a step function of
    /// the germs at every step, its quadrature error falls only with the width of the boxes its jumps lie
    /// in, so governing it by the tolerance would spend the run budget on it. It is reported by the same
    /// Kronrod rules, without an error bound.
    fn governs(&self, c: usize) -> bool {
        let coordinates = self.problem.outputs.len();
        c < coordinates || !self.request.outputs[c - coordinates].is_indicator()
    }

    fn negligible(&self, p: f64) -> bool {
        let b = self.bound / self.nominal_rms;
        p * b < 0.01 * self.settings.tolerance && p.sqrt() * b < 0.01 * self.settings.tolerance
    }
}

/// A QoI's divergence bound: the coordinates' bound `bound` carried through its output (the line of action, the
/// stiffness, the static force), twice for a peak-to-peak; 1 for the contact-loss share.
fn qoi_bound(qoi: &Qoi, bound: f64, mesh: Option<&Mesh>) -> f64 {
    let line = mesh.map_or(1.0, |m| m.line.iter().map(|l| l.abs()).sum::<f64>());
    let k = mesh.map_or(1.0, |m| m.stiffness.iter().fold(0.0_f64, |a, &b| a.max(b.abs())));
    let force = bound * line * k + mesh.map_or(0.0, |m| m.static_force.abs());
    match qoi.quantity {
        Quantity::ContactLoss => 1.0,
        Quantity::DynamicFactor => force / mesh.map_or(1.0, |m| m.static_force.abs().max(f64::MIN_POSITIVE)),
        Quantity::Statistic { output, statistic } => {
            let b = match output {
                Output::Coordinate(_) => bound,
                Output::Dte => bound * line,
                Output::MeshForce => force,
                Output::Separated => 1.0,
            };
            if statistic == Statistic::PeakToPeak {
                2.0 * b
            } else {
                b
            }
        }
    }
}

/// The RMS of the nominal response (outputs only, point-major), the smallest over the outputs.
fn nominal_rms(reference: &[f64], outputs: usize, points: usize) -> f64 {
    let mut s = vec![0.0; outputs];
    for (e, r) in reference.iter().enumerate() {
        s[e % outputs] += r * r;
    }
    s.iter().map(|x| (x / points as f64).sqrt()).fold(f64::INFINITY, f64::min).max(f64::MIN_POSITIVE)
}

/// Deterministic runs of the initial partition: the least `max_runs` the solver accepts.
pub fn initial_runs(inputs: &[Distribution]) -> u64 {
    let dim = inputs.len();
    let boxes: u64 = inputs.iter().map(|d| initial_cuts(d, dim).len() as u64 - 1).product();
    boxes.saturating_mul((NODES as u64).saturating_pow(dim as u32))
}

/// Refuses settings and problems the solver cannot start on.
fn check(problem: &Problem, settings: Settings) -> Result<(), SolveError> {
    if !(settings.tolerance > 0.0 && settings.tolerance.is_finite()) {
        return Err(SolveError::Invalid("the adaptive tolerance must be a positive number".into()));
    }
    let dim = problem.inputs.len();
    if dim == 0 {
        return Err(SolveError::Invalid("adaptive collocation needs at least one uncertain input".into()));
    }
    let least = initial_runs(problem.inputs);
    if settings.max_runs < least {
        return Err(SolveError::Invalid(format!(
            "adaptive collocation needs at least {least} runs for its initial partition in {dim} germs"
        )));
    }
    Ok(())
}

/// The fraction done: how far the estimate has come from the first one towards the tolerance (on a log
/// scale), or the share of the run budget spent if that is further.
fn progress(first: f64, estimate: f64, runs: u64, settings: Settings) -> f64 {
    let progress = if estimate <= settings.tolerance {
        1.0
    } else {
        let by_error = (first / estimate).ln() / (first / settings.tolerance).ln();
        by_error.max(runs as f64 / settings.max_runs as f64)
    };
    progress.clamp(0.0, 1.0)
}

/// Solves the problem by adaptive multi-element collocation.
pub fn solve(problem: &Problem, settings: Settings, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    solve_with(problem, &Request::default(), settings, control)
}

/// [`solve`], with the derived outputs (assessed with the coordinates, so the tolerance governs them), QoIs
/// (moments by the elements' Kronrod rules, distributions by draws of each element's interpolant) and contact
/// check of `request`.
pub fn solve_with(
    problem: &Problem,
    request: &Request,
    settings: Settings,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    solve_integrated(problem, request, settings, control, Integration::Batch)
}

/// [`solve_with`], each node integrated as `integration` says ([`Integration::PerNode`]: the reference step
/// loop, node after node, as before the batch kernel; the same results to round-off).
pub fn solve_integrated(
    problem: &Problem,
    request: &Request,
    settings: Settings,
    control: &dyn Control,
    integration: Integration,
) -> Result<SolverOutput, SolveError> {
    check(problem, settings)?;
    let ctx = Context::new(problem, settings, request, integration)?;
    let mut global = Global::new(&ctx);
    let mut partition = Partition::new(initial_boxes(problem.inputs));
    let mut first_estimate: Option<f64> = None;
    let (assessment, converged) = loop {
        let fatal = partition.evaluate_pending(&ctx, &mut global, control)?;
        if !fatal.is_empty() {
            return Err(report::divergence(&ctx, fatal));
        }
        let a = assess(&ctx, &global, &partition.leaves);
        partition.leaves.par_iter_mut().enumerate().for_each(|(i, leaf)| {
            (leaf.indicator, leaf.split_by_qoi) = indicators(&ctx, &a, i, leaf);
        });
        let first = *first_estimate.get_or_insert(a.estimate.max(settings.tolerance * 1.0001));
        control.report(progress(first, a.estimate, partition.runs, settings));
        if a.estimate <= settings.tolerance {
            break (a, true);
        }
        // What refinement cannot reduce already dominates: stop rather than spend the budget for nothing.
        if a.floor > 0.5 * a.estimate {
            break (a, false);
        }
        let marked = partition.mark(&ctx);
        if marked.is_empty() {
            break (a, false);
        }
        partition.refine(marked, &ctx, &mut global);
        a.give_back(&ctx);
    };
    Ok(report::output(&ctx, &global, partition, assessment, converged))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uq::quadrature::kronrod_interval;

    #[test]
    fn gear_short_grid_meets_the_tolerance_against_a_composite_reference() {
        use crate::uq::test_gear::{paper_gear, RADIUS_AT_10_PERCENT as inputs};
        let (model, sched) = paper_gear(10);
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

    /// The QoIs' moments, by a germ rule: `nodes` with their `weights` (normalised here).
    fn qoi_moments(problem: &Problem, qoi: &Qoi, nodes: &[(Vec<f64>, f64)]) -> (f64, f64) {
        let values: Vec<(f64, f64)> = nodes
            .par_iter()
            .map(|(xi, w)| {
                let v = crate::uq::qoi::evaluate_at(problem.system, &problem.values_at(xi), problem.schedule, &[*qoi]);
                (v.unwrap()[0], *w)
            })
            .collect();
        let total: f64 = values.iter().map(|v| v.1).sum();
        let mean = values.iter().map(|(v, w)| v * w).sum::<f64>() / total;
        let var = values.iter().map(|(v, w)| w * (v - mean) * (v - mean)).sum::<f64>() / total;
        (mean, var.sqrt())
    }

    #[test]
    fn the_tolerance_governs_a_qois_moments_beyond_what_the_coordinates_need() {
        use crate::uq::qoi::{Quantity, Statistic, Wanted, Window};
        use crate::uq::test_gear::{paper_gear, RADIUS_AT_10_PERCENT as inputs};
        let (model, sched) = paper_gear(10);
        // No coordinate series: their bound alone is met by the initial partition, which leaves the QoI's
        // moments off by about 1e-4.
        let problem = Problem { system: &model, inputs: &inputs, schedule: &sched, outputs: &[] };
        let window = Window::default_for(10, 100);
        let quantity = Quantity::Statistic { output: Output::MeshForce, statistic: Statistic::MaxAbs };
        let qoi = Qoi { quantity, window };
        let request =
            Request { quantities: vec![Wanted { qoi, thresholds: vec![] }], draws: 100, ..Request::default() };
        let settings = Settings { tolerance: 3e-5, max_runs: 20_000 };
        // The truth: a composite Gauss rule, checked against one twice as fine.
        let composite = |elements: usize| -> Vec<(Vec<f64>, f64)> {
            let rule = crate::uq::reference::composite(&inputs[0], 8.0, elements, 8);
            rule.nodes.into_iter().zip(rule.weights).collect()
        };
        let truth = qoi_moments(&problem, &qoi, &composite(800));
        let coarser = qoi_moments(&problem, &qoi, &composite(400));
        let relative = |(m, s): (f64, f64)| -> f64 {
            ((m - truth.0).abs() / truth.0.abs().max(truth.1)).max((s - truth.1).abs() / truth.1)
        };
        assert!(relative(coarser) < 3e-6, "the reference is not converged: {truth:?} vs {coarser:?}");
        // Refined for the coordinates alone, the partition leaves the QoI's moments off by more than the tolerance.
        let plain = solve(&problem, settings, &crate::uq::Unattended).unwrap();
        let Some(crate::uq::Details::Adaptive(details)) = &plain.details else { panic!("adaptive details") };
        let mut nodes = Vec::new();
        for e in details.elements.iter().filter(|e| !e.excluded) {
            let rules: Vec<_> = e.germ.iter().zip(&inputs).map(|(&(a, b), d)| kronrod_interval(d, a, b)).collect();
            nodes.extend((0..NODES).map(|i| {
                let (xi, w, _) = evaluate::node(&rules, i);
                (xi, e.probability * w)
            }));
        }
        let coordinates_only = relative(qoi_moments(&problem, &qoi, &nodes));
        eprintln!("coordinates only: QoI error {coordinates_only:.2e} after {} runs", plain.runs);
        assert!(coordinates_only > settings.tolerance, "the QoI needed no more refinement: {coordinates_only}");
        // With the QoI asked for, refinement goes on until its moments are within the tolerance, as estimated.
        let out = solve_with(&problem, &request, settings, &crate::uq::Unattended).unwrap();
        let s = &out.quantities[0];
        let estimate = s.error_estimate.expect("the adaptive solver estimates a QoI's error");
        let error = relative((s.mean, s.std));
        assert!(out.runs > plain.runs, "{} runs, {} for the coordinates", out.runs, plain.runs);
        assert!(estimate <= settings.tolerance && error <= estimate, "error {error}, estimate {estimate}");
        assert!(out.error_estimate.unwrap() >= estimate);
        eprintln!("coordinates only: {coordinates_only:.2e} ({} runs); with the QoI: error {error:.2e}, estimate {estimate:.2e} ({} runs)", plain.runs, out.runs);
    }
}
