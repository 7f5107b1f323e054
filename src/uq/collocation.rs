//! Non-intrusive collocation: deterministic runs at tensor Gauss nodes of the germs, statistics by quadrature.
//!
//! The error estimate is the distance to the rule with one node fewer per germ (also run): for a converging
//! rule it bounds the error of the coarser one, so it overstates the error of the finer one rather than hides it.

use rayon::prelude::*;

use super::monte_carlo::{describe_failures, nominal_reference, Failure, Runner};
use super::quadrature::TensorRule;
use super::statistics::{Moments, PowerSums};
use super::{system_at, Control, Problem, Series, SolveError, SolverOutput};

/// Weighted mean and std series from a tensor rule with `nodes` per germ; also returns the number of runs.
pub(crate) fn rule_statistics(
    problem: &Problem,
    rule: &TensorRule,
    control: &dyn Control,
    progress: (f64, f64),
) -> Result<Vec<Series>, SolveError> {
    let n = problem.system.dof();
    let points = problem.schedule.points();
    let nominal = system_at(problem, &problem.values_at(&vec![0.0; problem.inputs.len()]))?;
    let runner = Runner::new(problem.schedule, nominal.stiffness.len(), n);
    let reference = nominal_reference(problem);
    let blocks: Vec<(usize, usize)> = (0..rule.len()).step_by(16).map(|s| (s, (s + 16).min(rule.len()))).collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<(Moments, Vec<Failure>), SolveError>> = blocks
        .par_iter()
        .map(|&(s, e)| {
            let mut sums = PowerSums::new(points, n);
            let mut failures = Vec::new();
            for q in s..e {
                if control.cancelled() {
                    return Err(SolveError::Cancelled);
                }
                let values = problem.values_at(&rule.nodes[q]);
                let outcome = system_at(problem, &values).map_err(|e| e.to_string()).and_then(|sys| {
                    runner.accumulate(&sys, &reference, rule.weights[q], &mut sums).map_err(|e| e.to_string())
                });
                if let Err(reason) = outcome {
                    failures.push(Failure { index: q as u64, values, reason });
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
    if !failures.is_empty() {
        return Err(SolveError::Diverged(describe_failures(problem, &failures, rule.len() as u64, "collocation node")));
    }
    let (mean, std) = total.quadrature_statistics();
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v.iter().skip(i).step_by(n).copied().collect() };
    Ok(problem
        .outputs
        .iter()
        .map(|&i| Series { mean: pick(&mean, i), std: pick(&std, i), ..Series::default() })
        .collect())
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
    let series = rule_statistics(problem, &rule, control, (0.0, fine_share))?;
    let mut runs = rule.len() as u64;
    let error_estimate = if nodes > 1 {
        let coarse_rule = TensorRule::gauss(&families, &vec![nodes - 1; d]);
        runs += coarse_rule.len() as u64;
        let coarse = rule_statistics(problem, &coarse_rule, control, (fine_share, 1.0 - fine_share))?;
        Some(super::relative_l2(&coarse, &series))
    } else {
        None
    };
    Ok(SolverOutput { series, samples: None, runs, error_estimate, system_size: problem.system.dof(), details: None })
}
