//! What a solve hands back: the series and the final partition, or the error that names where the response
//! diverges on mass too heavy to leave out.

use super::assess::{Assessment, Global};
use super::evaluate::Broken;
use super::refine::Partition;
use super::{Context, Details, Element, GermBox, TRUNCATION};
use crate::uq::sampling::{describe_failures, Failure};
use crate::uq::{Series, SolveError, SolverOutput};

/// The error for broken boxes that could not be left out: the heaviest first (eight shown), their total
/// probability, and their failed nodes.
pub(super) fn divergence(ctx: &Context, mut fatal: Vec<Broken>) -> SolveError {
    let problem = ctx.problem;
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
    SolveError::Diverged(format!(
        "adaptive collocation: the response diverges on {} element{} of total probability {mass:.3e}, \
         too heavy to leave out at tolerance {:.1e}: {}{}; {}",
        fatal.len(),
        if fatal.len() == 1 { "" } else { "s" },
        ctx.settings.tolerance,
        shown.join("; "),
        if fatal.len() > 8 { "; ..." } else { "" },
        describe_failures(problem, &failures, ctx.per_box * fatal.len() as u64, "node")
    ))
}

/// The solver's output: one series per output from the final assessment, and the partition (leaves and
/// excluded boxes, sorted by their lower germ bounds) with its bookkeeping.
pub(super) fn output(
    ctx: &Context,
    global: &Global,
    partition: Partition,
    assessment: Assessment,
    converged: bool,
) -> SolverOutput {
    let problem = ctx.problem;
    let outputs = problem.outputs.len();
    let columns = ctx.columns;
    let pick = |v: &[f64], i: usize| -> Vec<f64> { v.iter().skip(i).step_by(columns).copied().collect() };
    let column =
        |i: usize| Series { mean: pick(&assessment.mean, i), std: pick(&assessment.std, i), ..Series::default() };
    let series = (0..outputs).map(column).collect();
    let derived = (outputs..columns).map(column).collect();
    let (quantities, contact_probability) =
        super::quantities::summaries(ctx, &partition.leaves, &assessment.qoi.errors);
    let to_parameter = |g: &GermBox| -> Vec<(f64, f64)> {
        g.iter().zip(problem.inputs).map(|(&(a, b), d)| (d.from_germ(a), d.from_germ(b))).collect()
    };
    let Partition { leaves, excluded, runs, .. } = partition;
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
        tail_probability: global.tail,
        excluded_probability: excluded.iter().map(|b| b.probability).sum::<f64>() + 0.0,
    };
    let mut out = SolverOutput {
        series,
        samples: None,
        runs,
        error_estimate: Some(assessment.estimate),
        system_size: problem.system.dof(),
        warnings: Vec::new(),
        details: Some(crate::uq::Details::Adaptive(details)),
        sensitivity: None,
        derived,
        quantities,
        contact_probability,
    };
    out.warn_contact_loss();
    out
}
