//! Non-intrusive collocation: deterministic runs at tensor Gauss nodes of the germs, statistics by quadrature.
//!
//! The error estimate is the distance to the rule with one node fewer per germ (also run): for a converging
//! rule it bounds the error of the coarser one, so it overstates the error of the finer one rather than hides it.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, PoisonError};

use rayon::prelude::*;

use super::qoi::{
    draw_germs, rule_moments, rule_probability, surrogate_summaries, Request, TensorInterpolant, Tracker, Tracking,
};
use super::quadrature::{gauss, TensorRule};
use super::sampling::{
    checked_request, describe_failures, model_at, nominal_derived, nominal_reference, Failure, Runner,
};
use super::statistics::{quadrature_mean_std, PowerSums};
use super::{system_at, Control, Problem, Series, SolveError, SolverOutput};

/// Total probability weight below which runs that grew past the divergence bound (but stayed finite) are
/// kept in the quadrature with a warning instead of failing it: far-tail Gauss nodes (weights near 1e-20 at
/// nine standard deviations) can sit in an instability tongue without the distribution reaching it.
pub const NEGLIGIBLE_WEIGHT: f64 = 1e-9;

/// Weighted mean and std series from a tensor rule, and warnings about far-tail nodes.
pub fn rule_statistics(
    problem: &Problem,
    rule: &TensorRule,
    control: &dyn Control,
    progress: (f64, f64),
) -> Result<(Vec<Series>, Vec<String>), SolveError> {
    let out = rule_statistics_with(problem, &Request::default(), rule, control, progress)?;
    Ok((out.series, out.warnings))
}

/// What a rule gives: the coordinates' and derived outputs' series, each node's tracked QoI values (None
/// where its system could not be built), and warnings.
pub struct RuleOutput {
    /// One series per coordinate output.
    pub series: Vec<Series>,
    /// One series per derived output of the request.
    pub derived: Vec<Series>,
    /// Per node, the values of [`Request::tracked_qois`].
    pub node_values: Vec<Option<Vec<f64>>>,
    /// Caveats.
    pub warnings: Vec<String>,
}

/// [`rule_statistics`] with the derived outputs and tracked QoIs of `request` (checked against the problem).
pub fn rule_statistics_with(
    problem: &Problem,
    request: &Request,
    rule: &TensorRule,
    control: &dyn Control,
    progress: (f64, f64),
) -> Result<RuleOutput, SolveError> {
    rule_statistics_about(problem, request, rule, control, progress, &Nominal::new(problem)?)
}

/// The nominal system and trajectory, which a rule's power sums are taken about: made once for both rules of
/// a solve (the trajectory is a whole run of the reference step loop).
struct Nominal {
    system: crate::dynamics::LinearSystem,
    /// Every coordinate, point-major.
    reference: Vec<f64>,
}

impl Nominal {
    fn new(problem: &Problem) -> Result<Self, SolveError> {
        let system = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
        Ok(Nominal { system, reference: nominal_reference(problem) })
    }
}

/// Power-sum buffers of finished rules, for the next rule's blocks: a fresh 2.5 MB buffer (the paper's grid)
/// costs a page fault per page, a kept one only its zeroing. At most [`SPARE_BYTES`] are kept.
static SPARE_SUMS: Mutex<Vec<Vec<f64>>> = Mutex::new(Vec::new());

/// The most memory [`SPARE_SUMS`] keeps: the four blocks of collocation-64 on the paper's grid, and more.
const SPARE_BYTES: usize = 32 << 20;

/// Empty power sums for a block, in a kept buffer if there is one.
fn block_sums(points: usize, coords: usize) -> PowerSums {
    let spare = SPARE_SUMS.lock().unwrap_or_else(PoisonError::into_inner).pop();
    match spare {
        Some(buffer) => PowerSums::reusing(buffer, points, coords),
        None => PowerSums::new(points, coords),
    }
}

/// Keeps the blocks' buffers for later rules, within [`SPARE_BYTES`].
fn keep_spare(blocks: Vec<PowerSums>) {
    let mut spare = SPARE_SUMS.lock().unwrap_or_else(PoisonError::into_inner);
    let mut bytes: usize = spare.iter().map(|b| b.capacity() * 8).sum();
    for block in blocks {
        let size = block.sums.capacity() * 8;
        if bytes + size <= SPARE_BYTES {
            bytes += size;
            spare.push(block.sums);
        }
    }
}

/// What one block of a rule's nodes hands back: the power sums of its runs (coordinates, and the derived
/// outputs when tracked), each tracked node's QoI values, and its failures (with the magnitude of a
/// divergence, NaN for other failures).
struct Block {
    sums: PowerSums,
    derived: Option<PowerSums>,
    node_values: Vec<(usize, Vec<f64>)>,
    failures: Vec<(Failure, f64)>,
}

/// [`rule_statistics_with`] about the `nominal` trajectory.
fn rule_statistics_about(
    problem: &Problem,
    request: &Request,
    rule: &TensorRule,
    control: &dyn Control,
    progress: (f64, f64),
    nominal: &Nominal,
) -> Result<RuleOutput, SolveError> {
    let n = problem.system.dof();
    let points = problem.schedule.points();
    let request = checked_request(problem, request, &nominal.system)?;
    let runner = Runner::new(problem.schedule, nominal.system.stiffness.len(), n);
    let reference = &nominal.reference;
    let derived_reference = nominal_derived(problem, &request.outputs, reference);
    let qois = request.tracked_qois();
    let tracking = Tracking { outputs: &request.outputs, reference: &derived_reference, qois: &qois };
    let nd = request.outputs.len();
    let blocks: Vec<(usize, usize)> = (0..rule.len()).step_by(32).map(|s| (s, (s + 32).min(rule.len()))).collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Block, SolveError>> = blocks
        .par_iter()
        .map(|&(s, e)| {
            let mut sums = block_sums(points, n);
            let mut failures = Vec::new();
            let (mut systems, mut weights, mut kept) = (Vec::new(), Vec::new(), Vec::new());
            for q in s..e {
                if control.cancelled() {
                    return Err(SolveError::Cancelled);
                }
                let values = problem.values_at(&rule.nodes[q]);
                match model_at(problem, &values) {
                    Ok(sys) => {
                        systems.push(sys);
                        weights.push(rule.weights[q]);
                        kept.push((q, values));
                    }
                    Err(e) => failures.push((Failure { index: q as u64, values, reason: e.to_string() }, f64::NAN)),
                }
            }
            let mut tracker = (!tracking.is_empty()).then(|| {
                let meshes =
                    kept.iter().zip(&systems).map(|((_, v), sys)| problem.system.mesh(v, sys.linear())).collect();
                Tracker::new(tracking, problem.schedule, meshes, &weights)
            });
            let outcomes = runner.accumulate_batch_tracked(&systems, &weights, reference, &mut sums, tracker.as_mut());
            let node_values: Vec<(usize, Vec<f64>)> = match &tracker {
                Some(t) => kept.iter().enumerate().map(|(run, (q, _))| (*q, t.qoi_values(run).collect())).collect(),
                None => Vec::new(),
            };
            for ((q, values), outcome) in kept.into_iter().zip(outcomes) {
                if let Err(e) = outcome {
                    let magnitude = match e {
                        crate::dynamics::DynamicsError::Diverged { magnitude, .. } => magnitude,
                        _ => f64::NAN,
                    };
                    failures.push((Failure { index: q as u64, values, reason: e.to_string() }, magnitude));
                }
            }
            let finished = done.fetch_add(e - s, std::sync::atomic::Ordering::Relaxed) + (e - s);
            control.report(progress.0 + progress.1 * finished as f64 / rule.len() as f64);
            Ok(Block { sums, derived: tracker.map(|t| t.sums), node_values, failures })
        })
        .collect();
    let (mut sums, mut derived_sums, mut failures) = (Vec::new(), Vec::new(), Vec::new());
    let mut node_values = vec![None; rule.len()];
    for r in results {
        let block = r?;
        sums.push(block.sums);
        derived_sums.extend(block.derived);
        for (q, values) in block.node_values {
            node_values[q] = Some(values);
        }
        failures.extend(block.failures);
    }
    let mut warnings = Vec::new();
    if !failures.is_empty() {
        let finite = failures.iter().all(|(_, magnitude)| magnitude.is_finite());
        let weight: f64 = failures.iter().map(|(f, _)| rule.weights[f.index as usize]).sum();
        let list: Vec<Failure> = failures.into_iter().map(|(f, _)| f).collect();
        let message = describe_failures(problem, &list, rule.len() as u64, "collocation node");
        if finite && weight <= NEGLIGIBLE_WEIGHT {
            warnings.push(format!(
                "{message}; their total probability weight is {weight:.1e}, so they are kept in the quadrature \
                 (their values are finite) but the distribution's far tail reaches an unstable region"
            ));
        } else {
            return Err(SolveError::Diverged(format!("{message}; their total probability weight is {weight:.1e}")));
        }
    }
    // The statistics in one pass over the blocks, their power sums straight to mean and std.
    let (mean, std) = quadrature_mean_std(&sums.iter().collect::<Vec<_>>(), reference);
    keep_spare(sums);
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v.iter().skip(i).step_by(n).copied().collect() };
    let series = problem
        .outputs
        .iter()
        .map(|&i| Series { mean: pick(&mean, i), std: pick(&std, i), ..Series::default() })
        .collect();
    let derived = if nd == 0 {
        Vec::new()
    } else {
        let (mean, std) = quadrature_mean_std(&derived_sums.iter().collect::<Vec<_>>(), &derived_reference);
        let pick = |v: &[f64], k: usize| -> Vec<f64> { v.iter().skip(k).step_by(nd).copied().collect() };
        (0..nd).map(|k| Series { mean: pick(&mean, k), std: pick(&std, k), ..Series::default() }).collect()
    };
    Ok(RuleOutput { series, derived, node_values, warnings })
}

/// The progress of the two rules run at once: each part's fraction (as f64 bits), reported as their weighted sum.
struct Joint<'a> {
    control: &'a dyn Control,
    done: [AtomicU64; 2],
    shares: [f64; 2],
}

impl Joint<'_> {
    fn part(&self, part: usize) -> JointPart<'_> {
        JointPart { joint: self, part }
    }
}

/// One rule's view of a [`Joint`] progress.
struct JointPart<'a> {
    joint: &'a Joint<'a>,
    part: usize,
}

impl Control for JointPart<'_> {
    fn report(&self, fraction: f64) {
        let j = self.joint;
        j.done[self.part].store(fraction.to_bits(), Ordering::Relaxed);
        let done = |p: usize| f64::from_bits(j.done[p].load(Ordering::Relaxed));
        j.control.report(j.shares[0] * done(0) + j.shares[1] * done(1));
    }
    fn cancelled(&self) -> bool {
        self.joint.control.cancelled()
    }
}

/// Solves the problem by collocation with `nodes` Gauss nodes per germ.
pub fn solve(problem: &Problem, nodes: usize, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    solve_with(problem, &Request::default(), nodes, control)
}

/// [`solve`], with the derived outputs, QoIs and contact check of `request`: QoI moments by the rule, their
/// distribution by draws of the tensor interpolant through the nodes.
pub fn solve_with(
    problem: &Problem,
    request: &Request,
    nodes: usize,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    if nodes == 0 {
        return Err(SolveError::Invalid("collocation needs at least one node".into()));
    }
    let families: Vec<_> = problem.inputs.iter().map(|d| d.family()).collect();
    let d = families.len();
    // The coarse rule only estimates the error of the series: with none asked for (a sweep's points keep QoIs
    // only), it is not run.
    let estimate = nodes > 1 && !(problem.outputs.is_empty() && request.outputs.is_empty());
    let fine_share = if estimate { 0.6 } else { 1.0 };
    // The nominal run (serial) beside the two rules' eigenproblems.
    let (nominal, (rule, coarse_rule)) = rayon::join(
        || Nominal::new(problem),
        || {
            rayon::join(
                || TensorRule::gauss(&families, &vec![nodes; d]),
                || estimate.then(|| TensorRule::gauss(&families, &vec![nodes - 1; d])),
            )
        },
    );
    let nominal = nominal?;
    // Both rules at once: each one's serial part (merging its blocks, the statistics) overlaps the other's runs.
    // A rule's blocks and their merge order do not depend on it, so neither do the results.
    let progress =
        Joint { control, done: [AtomicU64::new(0), AtomicU64::new(0)], shares: [fine_share, 1.0 - fine_share] };
    let (fine, coarse) = rayon::join(
        || rule_statistics_about(problem, request, &rule, &progress.part(0), (0.0, 1.0), &nominal),
        || {
            let r = coarse_rule.as_ref()?;
            Some(rule_statistics_about(problem, &Request::default(), r, &progress.part(1), (0.0, 1.0), &nominal))
        },
    );
    let fine = fine?;
    let (series, mut warnings) = (fine.series, fine.warnings);
    let mut runs = rule.len() as u64;
    let error_estimate = match (&coarse_rule, coarse) {
        (Some(coarse_rule), Some(coarse)) => {
            let coarse = coarse?;
            runs += coarse_rule.len() as u64;
            warnings.extend(coarse.warnings.into_iter().map(|w| format!("(error-estimate rule) {w}")));
            Some(super::relative_l2(&coarse.series, &series))
        }
        _ => None,
    };
    let mut out = SolverOutput {
        series,
        samples: None,
        runs,
        error_estimate,
        system_size: problem.system.dof(),
        warnings,
        details: None,
        derived: fine.derived,
        ..SolverOutput::default()
    };
    let tracked = fine.node_values.iter().flatten().next().map_or(0, Vec::len);
    if tracked > 0 {
        let axes: Vec<Vec<f64>> = families.iter().map(|&f| gauss(f, nodes).nodes).collect();
        interpolant_quantities(problem, request, &rule, &axes, &fine.node_values, &mut out);
    }
    out.warn_contact_loss();
    Ok(out)
}

/// The QoI summaries and contact probability of a collocation rule: moments by the rule over the nodes
/// that ran, distributions by draws of the tensor interpolant through them.
fn interpolant_quantities(
    problem: &Problem,
    request: &Request,
    rule: &TensorRule,
    axes: &[Vec<f64>],
    node_values: &[Option<Vec<f64>>],
    out: &mut SolverOutput,
) {
    let tracked = node_values.iter().flatten().next().map_or(0, Vec::len);
    let (mut columns, mut weights) = (vec![Vec::new(); tracked], Vec::new());
    let mut table = vec![0.0; rule.len() * tracked];
    for (q, v) in node_values.iter().enumerate() {
        if let Some(v) = v {
            weights.push(rule.weights[q]);
            for (k, x) in v.iter().enumerate() {
                columns[k].push(*x);
                table[q * tracked + k] = *x;
            }
        }
    }
    let wanted = request.quantities.len();
    let moments: Vec<(f64, f64)> = columns[..wanted].iter().map(|c| rule_moments(c, &weights)).collect();
    if request.contact_window.is_some() {
        out.contact_probability = Some(rule_probability(&columns[tracked - 1], &weights));
    }
    if wanted == 0 {
        return;
    }
    let interpolant = TensorInterpolant::new(axes.to_vec());
    let germs = draw_germs(problem, request.seed, request.draws);
    let drawn: Vec<Vec<f64>> = germs.par_iter().map(|xi| interpolant.eval(&table, tracked, xi)).collect();
    let draws: Vec<Vec<f64>> = (0..wanted).map(|k| drawn.iter().map(|v| v[k]).collect()).collect();
    out.quantities = surrogate_summaries(request, &moments, draws);
}
