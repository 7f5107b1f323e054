//! A solver run that also gives the Sobol indices of every output (`sensitivity: true`): pc from its modes,
//! collocation by conditional quadrature over its own rule (d more passes over it), Monte Carlo by
//! pick-freeze (whose A and B samples also give the moments). Adaptive collocation gives none (its elements'
//! rules are not tensor rules over the whole germ space) and says so in a warning; stability has no series.
//! The indices are of the coordinate series only; the request's derived outputs and QoIs come out as
//! [`super::solve_with`] gives them, with no indices.

use super::qoi::Request;
use super::quadrature::{gauss, Rule};
use super::sampling::{model_at, nominal_reference, record};
use super::SolverOutput;
use super::{galerkin, monte_carlo, sensitivity, system_at, Control, Method, Problem, Series, SolveError};
use crate::dynamics::batch::StepPlan;

/// Runs `method` on `problem` with `request` as [`super::solve_with`] does, with Sobol indices of the
/// coordinate series where the method gives them.
pub fn solve_with_indices(
    problem: &Problem,
    method: &Method,
    request: &Request,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    super::refuse_linear_only(problem, method)?;
    match *method {
        Method::Pc { order } => galerkin::solve_indexed(problem, request, order, true, control),
        Method::Collocation { nodes } => {
            let mut out = super::solve_with(problem, method, request, control)?;
            let rules: Vec<Rule> = problem.inputs.iter().map(|d| gauss(d.family(), nodes)).collect();
            let runs = Paths::new(problem)?;
            let entries = problem.schedule.points() * problem.outputs.len();
            let indices = sensitivity::tensor(&rules, problem.outputs.len(), entries, |xi| runs.centred(xi, control))?;
            out.runs += (problem.inputs.len() * rules.iter().map(|r| r.nodes.len()).product::<usize>()) as u64;
            out.sensitivity = Some(indices);
            Ok(out)
        }
        Method::MonteCarlo { samples, seed } => monte_carlo_with_indices(problem, request, samples, seed, control),
        Method::Adaptive { .. } => {
            let mut out = super::solve_with(problem, method, request, control)?;
            out.warnings.push(
                "adaptive collocation gives no Sobol indices: its elements' rules are not tensor rules over the \
                 whole germ space, so it has no conditional means to take; ask pc, collocation or mc for them"
                    .into(),
            );
            Ok(out)
        }
        Method::Stability { .. } => super::solve_with(problem, method, request, control),
    }
}

/// One deterministic run's output path, centred on the nominal path (so the estimators' sums do not cancel).
struct Paths<'a> {
    problem: &'a Problem<'a>,
    plan: StepPlan,
    reference: Vec<f64>,
}

impl<'a> Paths<'a> {
    fn new(problem: &'a Problem<'a>) -> Result<Self, SolveError> {
        let nominal = system_at(problem, &problem.values_at(&problem.nominal_germ()))?;
        let plan = StepPlan::new(problem.schedule, nominal.stiffness.len());
        let n = problem.system.dof();
        let full = nominal_reference(problem);
        let reference =
            full.chunks(n).flat_map(|q| problem.outputs.iter().map(|&i| q[i]).collect::<Vec<_>>()).collect();
        Ok(Paths { problem, plan, reference })
    }

    /// The outputs at every grid point (point-major) at the germs `xi`.
    fn raw(&self, xi: &[f64], control: &dyn Control) -> Result<Vec<f64>, SolveError> {
        if control.cancelled() {
            return Err(SolveError::Cancelled);
        }
        let values = self.problem.values_at(xi);
        let system = model_at(self.problem, &values)?;
        let mut out = vec![0.0; self.reference.len()];
        record(&system, self.problem.schedule, &self.plan, self.problem.outputs, &mut out).map_err(|e| {
            SolveError::Diverged(format!(
                "the run at {} failed ({e}); Sobol indices need every run of their design",
                self.problem.describe(&values)
            ))
        })?;
        Ok(out)
    }

    /// [`Paths::raw`] minus the nominal path.
    fn centred(&self, xi: &[f64], control: &dyn Control) -> Result<Vec<f64>, SolveError> {
        let mut y = self.raw(xi, control)?;
        y.iter_mut().zip(&self.reference).for_each(|(a, b)| *a -= b);
        Ok(y)
    }
}

/// Monte Carlo by pick-freeze: `samples` base samples (A from the seed's even streams, B from its odd ones),
/// `samples (d + 2)` runs; the series' moments come from the 2 `samples` runs of A and B. The derived
/// outputs and QoIs of `request`, when it asks for any, come with its contact check from a plain Monte Carlo
/// run of `samples` more samples (its coordinate series are dropped: A and B's are kept); a request with only
/// the contact check gets none (pick-freeze's runs keep no per-sample values).
fn monte_carlo_with_indices(
    problem: &Problem,
    request: &Request,
    samples: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    let paths = Paths::new(problem)?;
    let (points, outputs) = (problem.schedule.points(), problem.outputs.len());
    let d = problem.inputs.len();
    let germs = |k: u64| monte_carlo::sample_germs(problem, seed, k);
    let result =
        sensitivity::pick_freeze(d, samples, points, outputs, &paths.reference, germs, |xi| paths.raw(xi, control))?;
    control.report(1.0);
    let st = result.moments.sample_statistics();
    let pick = |v: &[f64], o: usize| -> Vec<f64> { v.iter().skip(o).step_by(outputs).copied().collect() };
    let series = (0..outputs)
        .map(|o| Series {
            mean: pick(&st.mean, o),
            std: pick(&st.std, o),
            mean_stderr: Some(pick(&st.mean_stderr, o)),
            std_stderr: Some(pick(&st.std_stderr, o)),
        })
        .collect();
    let mut out = SolverOutput {
        series,
        samples: Some(result.moments.count),
        runs: samples * (d as u64 + 2),
        error_estimate: None,
        system_size: problem.system.dof(),
        warnings: Vec::new(),
        details: None,
        sensitivity: Some(result.indices),
        ..SolverOutput::default()
    };
    if !request.outputs.is_empty() || !request.quantities.is_empty() {
        let plain = monte_carlo::solve_with(problem, request, samples, seed, control)?;
        out.runs += plain.runs;
        out.warnings.extend(plain.warnings);
        out.derived = plain.derived;
        out.quantities = plain.quantities;
        out.contact_probability = plain.contact_probability;
    }
    Ok(out)
}
