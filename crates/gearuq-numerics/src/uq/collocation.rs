//! Non-intrusive collocation: deterministic runs at tensor Gauss nodes of the germs, statistics by quadrature.
//!
//! The error estimate is the distance to the rule with one node fewer per germ (also run): for a converging
//! rule it bounds the error of the coarser one, so it overstates the error of the finer one rather than hides it.

use rayon::prelude::*;

use super::quadrature::TensorRule;
use super::sampling::{describe_failures, nominal_reference, Failure, Runner};
use super::statistics::{Moments, PowerSums};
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
    let n = problem.system.dof();
    let points = problem.schedule.points();
    let nominal = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
    let runner = Runner::new(problem.schedule, nominal.stiffness.len(), n);
    let reference = nominal_reference(problem);
    let blocks: Vec<(usize, usize)> = (0..rule.len()).step_by(32).map(|s| (s, (s + 32).min(rule.len()))).collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    type Block = (Moments, Vec<(Failure, f64)>);
    let results: Vec<Result<Block, SolveError>> = blocks
        .par_iter()
        .map(|&(s, e)| {
            let mut sums = PowerSums::new(points, n);
            let mut failures = Vec::new();
            let (mut systems, mut weights, mut kept) = (Vec::new(), Vec::new(), Vec::new());
            for q in s..e {
                if control.cancelled() {
                    return Err(SolveError::Cancelled);
                }
                let values = problem.values_at(&rule.nodes[q]);
                match system_at(problem, &values) {
                    Ok(sys) => {
                        systems.push(sys);
                        weights.push(rule.weights[q]);
                        kept.push((q, values));
                    }
                    Err(e) => failures.push((Failure { index: q as u64, values, reason: e.to_string() }, f64::NAN)),
                }
            }
            let outcomes = runner.accumulate_batch(&systems, &weights, &reference, &mut sums);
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
            Ok((Moments::from_power_sums(&sums, &reference), failures))
        })
        .collect();
    let mut total = Moments::empty(points * n);
    let mut failures = Vec::new();
    for r in results {
        let (m, f) = r?;
        total.merge(&m);
        failures.extend(f);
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
    let (mean, std) = total.quadrature_statistics();
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v.iter().skip(i).step_by(n).copied().collect() };
    let series = problem
        .outputs
        .iter()
        .map(|&i| Series { mean: pick(&mean, i), std: pick(&std, i), ..Series::default() })
        .collect();
    Ok((series, warnings))
}

/// Solves the problem by collocation with `nodes` Gauss nodes per germ.
pub fn solve(problem: &Problem, nodes: usize, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    if nodes == 0 {
        return Err(SolveError::Invalid("collocation needs at least one node".into()));
    }
    let families: Vec<_> = problem.inputs.iter().map(|d| d.family()).collect();
    let d = families.len();
    let rule = TensorRule::gauss(&families, &vec![nodes; d]);
    let fine_share = if nodes > 1 { 0.6 } else { 1.0 };
    let (series, mut warnings) = rule_statistics(problem, &rule, control, (0.0, fine_share))?;
    let mut runs = rule.len() as u64;
    let error_estimate = if nodes > 1 {
        let coarse_rule = TensorRule::gauss(&families, &vec![nodes - 1; d]);
        runs += coarse_rule.len() as u64;
        let (coarse, coarse_warnings) =
            rule_statistics(problem, &coarse_rule, control, (fine_share, 1.0 - fine_share))?;
        warnings.extend(coarse_warnings.into_iter().map(|w| format!("(error-estimate rule) {w}")));
        Some(super::relative_l2(&coarse, &series))
    } else {
        None
    };
    Ok(SolverOutput {
        series,
        samples: None,
        runs,
        error_estimate,
        system_size: problem.system.dof(),
        warnings,
        details: None,
        sensitivity: None,
    })
}
