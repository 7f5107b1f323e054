//! A solver run that also gives the Sobol indices (`sensitivity: true`) of every coordinate series, every
//! derived series (`dte`, `mesh_force`) and every QoI of the request: pc from its modes (the derived series and
//! QoIs by projecting the expansion's values on its basis: `pc_quantities`), collocation by conditional
//! quadrature over its own rule (d more passes over it, the QoIs of each run taken along), Monte Carlo by
//! pick-freeze (whose A and B samples also give the moments, the derived series, the QoI distributions and the
//! contact check). Adaptive collocation gives none and says so in a warning (see [`ADAPTIVE_HAS_NO_INDICES`]);
//! stability has no series.

use super::qoi::{summarize, Accumulator, Mesh, Qoi, Request, Source};
use super::quadrature::{gauss, Rule};
use super::sampling::{checked_request, nominal_reference, record, with_contact};
use super::sensitivity::{Indices, Layout};
use super::{galerkin, monte_carlo, sensitivity, system_at, Control, Method, Problem, Series, SolveError};
use super::{Sensitivity, SolverOutput};
use crate::dynamics::batch::StepPlan;

/// Why adaptive collocation gives no indices, as its warning says.
pub const ADAPTIVE_HAS_NO_INDICES: &str =
    "adaptive collocation gives no Sobol indices: E[Y | xi_i] needs the mean over the other germs at each value \
     of xi_i, and its elements, boxes of different sizes refined where the response is rough, are no tensor \
     grid over the whole germ space, so their rules give no such conditional means (their interpolants would, \
     at the price of an estimator of their own, not built); ask pc, collocation or mc for them";

/// Runs `method` on `problem` with `request` as [`super::solve_with`] does, with the Sobol indices of the
/// coordinate series, the derived series and the QoIs where the method gives them.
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
            let runs = Runs::new(problem, request)?;
            let indices = sensitivity::tensor(&rules, runs.layout, |xi| runs.centred(xi, control))?;
            out.runs += (problem.inputs.len() * rules.iter().map(|r| r.nodes.len()).product::<usize>()) as u64;
            out.sensitivity = Some(runs.split(indices));
            Ok(out)
        }
        Method::MonteCarlo { samples, seed } => monte_carlo_with_indices(problem, request, samples, seed, control),
        Method::Replicated { sampling, .. } => Err(SolveError::Invalid(format!(
            "Sobol indices come from pick-freeze, whose A and B samples must be independent draws; {} sampling \
             places its samples as one design, so ask for mc with random sampling",
            sampling.name()
        ))),
        Method::Adaptive { .. } => {
            let mut out = super::solve_with(problem, method, request, control)?;
            out.warnings.push(ADAPTIVE_HAS_NO_INDICES.into());
            Ok(out)
        }
        Method::Stability { .. } => super::solve_with(problem, method, request, control),
    }
}

/// One deterministic run as the estimators see it: the coordinate outputs and the request's derived outputs at
/// every grid point (point-major; at each point the coordinates, then the derived outputs), then the tracked
/// QoIs ([`Request::tracked_qois`]: the wanted ones, then the contact check's).
struct Runs<'a> {
    problem: &'a Problem<'a>,
    request: Request,
    qois: Vec<Qoi>,
    plan: StepPlan,
    every_coordinate: Vec<usize>,
    layout: Layout,
    /// The nominal run's vector, to centre on (so the estimators' sums do not cancel).
    reference: Vec<f64>,
}

impl<'a> Runs<'a> {
    fn new(problem: &'a Problem<'a>, request: &Request) -> Result<Self, SolveError> {
        let values = problem.values_at(&problem.nominal_germ());
        let nominal = system_at(problem, &values)?;
        let request = checked_request(problem, request, &nominal)?;
        let qois = request.tracked_qois();
        let plan = StepPlan::new(problem.schedule, nominal.stiffness.len());
        let series = problem.outputs.len() + request.outputs.len();
        let layout = Layout { points: problem.schedule.points(), series, scalars: qois.len() };
        let every_coordinate = (0..problem.system.dof()).collect();
        let mut runs = Runs { problem, request, qois, plan, every_coordinate, layout, reference: Vec::new() };
        // The reference integrator's nominal path, as the solvers' own power sums are centred on.
        let mesh = problem.system.mesh(&values, &nominal);
        runs.reference = runs.vector(&nominal_reference(problem), mesh.as_ref());
        Ok(runs)
    }

    /// The output vector of a run's whole path (`points * dof`, point-major).
    fn vector(&self, path: &[f64], mesh: Option<&Mesh>) -> Vec<f64> {
        let (n, schedule) = (self.problem.system.dof(), self.problem.schedule);
        let mut out = Vec::with_capacity(self.layout.entries());
        for (j, q) in path.chunks_exact(n).enumerate() {
            out.extend(self.problem.outputs.iter().map(|&i| q[i]));
            out.extend(self.request.outputs.iter().map(|o| o.value(mesh, schedule.level(j), q)));
        }
        for qoi in &self.qois {
            let mut acc = Accumulator::new(*qoi);
            for j in qoi.window.first..=qoi.window.last {
                acc.observe(j, schedule.level(j), &path[j * n..(j + 1) * n], mesh);
            }
            out.push(acc.value());
        }
        out
    }

    /// The output vector at the germs `xi`.
    fn raw(&self, xi: &[f64], control: &dyn Control) -> Result<Vec<f64>, SolveError> {
        if control.cancelled() {
            return Err(SolveError::Cancelled);
        }
        let values = self.problem.values_at(xi);
        let system = system_at(self.problem, &values)?;
        let mesh = self.problem.system.mesh(&values, &system);
        let model = with_contact(self.problem, &values, system)?;
        let mut path = vec![0.0; self.problem.schedule.points() * self.problem.system.dof()];
        record(&model, self.problem.schedule, &self.plan, &self.every_coordinate, &mut path).map_err(|e| {
            SolveError::Diverged(format!(
                "the run at {} failed ({e}); Sobol indices need every run of their design",
                self.problem.describe(&values)
            ))
        })?;
        Ok(self.vector(&path, mesh.as_ref()))
    }

    /// [`Runs::raw`] minus the nominal run's vector.
    fn centred(&self, xi: &[f64], control: &dyn Control) -> Result<Vec<f64>, SolveError> {
        let mut y = self.raw(xi, control)?;
        y.iter_mut().zip(&self.reference).for_each(|(a, b)| *a -= b);
        Ok(y)
    }

    /// The estimators' indices, one per output of the layout, as coordinates, derived series and wanted QoIs
    /// (the contact check's are dropped).
    fn split(&self, mut indices: Vec<Indices>) -> Sensitivity {
        let coordinates = self.problem.outputs.len();
        let mut rest = indices.split_off(coordinates);
        let mut quantities = rest.split_off(self.request.outputs.len());
        quantities.truncate(self.request.quantities.len());
        Sensitivity { series: indices, derived: rest, quantities }
    }
}

/// Monte Carlo by pick-freeze: `samples` base samples (A from the seed's even streams, B from its odd ones),
/// `samples (d + 2)` runs and no others. The coordinate and derived series' moments, the QoI distributions
/// and the contact check come from the 2 `samples` runs of A and B.
fn monte_carlo_with_indices(
    problem: &Problem,
    request: &Request,
    samples: u64,
    seed: u64,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    if samples < 2 {
        return Err(SolveError::Invalid("Monte Carlo needs at least 2 samples".into()));
    }
    let runs = Runs::new(problem, request)?;
    let d = problem.inputs.len();
    let germs = |k: u64| monte_carlo::sample_germs(problem, seed, k);
    let result = sensitivity::pick_freeze(d, samples, runs.layout, &runs.reference, germs, |xi| runs.raw(xi, control))?;
    control.report(1.0);
    let st = result.moments.sample_statistics();
    let per_point = runs.layout.series;
    let pick = |v: &[f64], o: usize| -> Vec<f64> { v.iter().skip(o).step_by(per_point).copied().collect() };
    let mut series: Vec<Series> = (0..per_point)
        .map(|o| Series {
            mean: pick(&st.mean, o),
            std: pick(&st.std, o),
            mean_stderr: Some(pick(&st.mean_stderr, o)),
            std_stderr: Some(pick(&st.std_stderr, o)),
        })
        .collect();
    let derived = series.split_off(problem.outputs.len());
    let wanted = &runs.request.quantities;
    let quantities = wanted
        .iter()
        .zip(&result.scalars)
        .map(|(w, values)| summarize(values, w, &runs.request.probabilities, Source::Samples, None))
        .collect();
    let contact_probability = runs.request.contact_window.map(|_| {
        let lost = result.scalars.last().expect("the contact QoI is tracked last");
        lost.iter().filter(|&&share| share > 0.0).count() as f64 / lost.len() as f64
    });
    let mut out = SolverOutput {
        series,
        samples: Some(result.moments.count),
        runs: samples * (d as u64 + 2),
        system_size: problem.system.dof(),
        derived,
        quantities,
        contact_probability,
        sensitivity: Some(runs.split(result.indices)),
        ..SolverOutput::default()
    };
    out.warn_contact_loss();
    Ok(out)
}
