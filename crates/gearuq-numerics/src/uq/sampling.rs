//! The sampling engine the non-intrusive solvers share (Monte Carlo, collocation, adaptive collocation): a
//! runner that integrates many systems into weighted power sums, the nominal trajectory those sums are taken
//! about, and the record and description of the runs that failed.

use super::qoi::{Output, Request, Tracker};
use super::statistics::PowerSums;
use super::Problem;
use super::SolveError;
use crate::dynamics::batch::{accumulate_batch, accumulate_batch_observed, Observed, StepPlan, Stepper};
use crate::dynamics::{BacklashIntegrator, BacklashSystem, DynamicsError, LinearSystem, Schedule};

/// One sample's or node's deterministic system, as the runner integrates it: linear, or with the backlash
/// mesh its [`Mesh`](super::qoi::Mesh) asks for.
#[derive(Debug, Clone)]
pub(crate) enum Model {
    /// The paper's linear mesh.
    Linear(LinearSystem),
    /// The backlash mesh (`model.mesh_contact = "backlash"`).
    Backlash(BacklashSystem),
}

impl Model {
    /// The linear system (for a backlash mesh: in drive contact, the matrices it shares).
    pub(crate) fn linear(&self) -> &LinearSystem {
        match self {
            Model::Linear(s) => s,
            Model::Backlash(b) => &b.linear,
        }
    }
}

/// The system at `values` with the mesh contact of the problem: a backlash system where the mesh has backlash.
pub(crate) fn model_at(problem: &Problem, values: &[f64]) -> Result<Model, SolveError> {
    let system = super::system_at(problem, values)?;
    with_contact(problem, values, system)
}

/// `system` (built at `values`) with the mesh contact of the problem.
pub(crate) fn with_contact(problem: &Problem, values: &[f64], system: LinearSystem) -> Result<Model, SolveError> {
    let Some(mesh) = problem.system.mesh(values, &system) else { return Ok(Model::Linear(system)) };
    let Some(backlash) = mesh.backlash else { return Ok(Model::Linear(system)) };
    let line = nalgebra::DVector::from_vec(mesh.line);
    BacklashSystem::from_linear(system, line, mesh.stiffness, backlash)
        .map(Model::Backlash)
        .map_err(|e| SolveError::Model { at: problem.describe(values), reason: e.to_string() })
}

/// Runs `model` and writes the chosen outputs at every grid point into `out` (`points * outputs`,
/// point-major): the fixed-size step loop for a linear mesh, the reference backlash integrator otherwise.
pub(crate) fn record(
    model: &Model,
    schedule: &Schedule,
    plan: &StepPlan,
    outputs: &[usize],
    out: &mut [f64],
) -> Result<(), DynamicsError> {
    match model {
        Model::Linear(s) => crate::dynamics::trajectory::trajectory(s, schedule, plan, outputs, out),
        Model::Backlash(b) => crate::dynamics::trajectory::backlash_trajectory(b, schedule, outputs, out),
    }
}

/// The whole path of `model` over `schedule`, point-major (`points * dof`).
pub(crate) fn integrate_model(model: &Model, schedule: &Schedule) -> Result<Vec<f64>, DynamicsError> {
    let path = match model {
        Model::Linear(s) => crate::dynamics::integrate(s, schedule)?,
        Model::Backlash(b) => crate::dynamics::integrate_backlash(b, schedule)?.displacement,
    };
    Ok(path.iter().flat_map(|q| q.iter().copied()).collect())
}

/// A trajectory accumulator for systems of the problem's size: the fast fixed-size stepper for the sizes that
/// have one, the reference integrator otherwise.
pub(crate) struct Runner<'a> {
    schedule: &'a Schedule,
    plan: StepPlan,
    dof: usize,
}

impl<'a> Runner<'a> {
    /// A runner for `schedule` with `levels` stiffness levels and systems of `dof` degrees of freedom.
    pub(crate) fn new(schedule: &'a Schedule, levels: usize, dof: usize) -> Self {
        Runner { schedule, plan: StepPlan::new(schedule, levels), dof }
    }

    /// Integrates a batch of systems together (the fast path tiles time across them) and adds their weighted
    /// power sums about `reference` into `sums`; one outcome per system, in order. With a `tracker` (whose runs
    /// are the batch's systems, in order) it also sees every state it needs: the same power sums bit for bit,
    /// plus derived outputs and QoIs.
    pub(crate) fn accumulate_batch_tracked(
        &self,
        systems: &[Model],
        weights: &[f64],
        reference: &[f64],
        sums: &mut PowerSums,
        tracker: Option<&mut Tracker>,
    ) -> Vec<Result<(), DynamicsError>> {
        fn fixed<const N: usize>(
            runner: &Runner,
            systems: &[Model],
            weights: &[f64],
            reference: &[f64],
            sums: &mut PowerSums,
            mut tracker: Option<&mut Tracker>,
        ) -> Vec<Result<(), DynamicsError>> {
            // The steppers built move into the batch; `built` keeps only whether each one was.
            let (mut steppers, mut kept, mut runs) = (Vec::new(), Vec::new(), Vec::new());
            let built: Vec<Result<(), DynamicsError>> = systems
                .iter()
                .zip(weights)
                .enumerate()
                .map(|(run, (s, &w))| {
                    let stepper = match s {
                        Model::Linear(s) => Stepper::<N>::new(s, runner.schedule),
                        Model::Backlash(b) => Stepper::<N>::with_backlash(b, runner.schedule),
                    }?;
                    steppers.push(stepper);
                    kept.push(w);
                    runs.push(run);
                    Ok(())
                })
                .collect();
            let wanted = tracker.as_ref().and_then(|t| t.points(runner.schedule));
            let outcomes = match (tracker.as_deref_mut(), wanted) {
                (Some(t), Some(points)) => {
                    let mut observe = |seen: Observed<'_, N>| t.observe_lanes(seen, &runs);
                    accumulate_batch_observed(
                        &steppers,
                        &kept,
                        &runner.plan,
                        reference,
                        &mut sums.sums,
                        (points, &mut observe),
                    )
                }
                _ => accumulate_batch(&steppers, &kept, &runner.plan, reference, &mut sums.sums),
            };
            let mut outcomes = outcomes.into_iter();
            built
                .into_iter()
                .zip(weights)
                .map(|(b, &w)| {
                    let outcome = b.and_then(|_| outcomes.next().expect("one outcome per stepper"));
                    if outcome.is_ok() {
                        sums.finish_trajectory(w);
                        if let Some(t) = tracker.as_deref_mut() {
                            t.finish(w);
                        }
                    }
                    outcome
                })
                .collect()
        }
        // The batch kernel runs a backlash mesh in the split form only, which the gear (8 DOF) has.
        let backlash = systems.iter().any(|s| matches!(s, Model::Backlash(_)));
        match self.dof {
            8 if backlash => fixed::<8>(self, systems, weights, reference, sums, tracker),
            _ if backlash => {
                let mut tracker = tracker;
                systems
                    .iter()
                    .zip(weights)
                    .enumerate()
                    .map(|(run, (s, &w))| self.accumulate_general(s, reference, w, sums, tracker.as_deref_mut(), run))
                    .collect()
            }
            8 => fixed::<8>(self, systems, weights, reference, sums, tracker),
            1 => fixed::<1>(self, systems, weights, reference, sums, tracker),
            2 => fixed::<2>(self, systems, weights, reference, sums, tracker),
            _ => {
                let mut tracker = tracker;
                systems
                    .iter()
                    .zip(weights)
                    .enumerate()
                    .map(|(run, (s, &w))| self.accumulate_general(s, reference, w, sums, tracker.as_deref_mut(), run))
                    .collect()
            }
        }
    }

    /// The reference integrator's path for systems without a fixed-size stepper, tracked as run `run`.
    fn accumulate_general(
        &self,
        system: &Model,
        reference: &[f64],
        weight: f64,
        sums: &mut PowerSums,
        mut tracker: Option<&mut Tracker>,
        run: usize,
    ) -> Result<(), DynamicsError> {
        let n = self.dof;
        let mut observe = |j: usize, q: &nalgebra::DVector<f64>| {
            sums.add_point(j, q.as_slice(), &reference[j * n..(j + 1) * n], weight);
            if let Some(t) = tracker.as_deref_mut() {
                t.observe(run, j, q.as_slice());
            }
            true
        };
        match system {
            Model::Linear(s) => crate::dynamics::Integrator::new(s, self.schedule)?.run(self.schedule, observe)?,
            Model::Backlash(b) => {
                BacklashIntegrator::new(b, self.schedule)?.run(self.schedule, |j, q, _| observe(j, q))?
            }
        }
        sums.finish_trajectory(weight);
        if let Some(t) = tracker {
            t.finish(weight);
        }
        Ok(())
    }
}

/// The trajectory at the inputs' means (with the problem's mesh contact), flattened point-major: the shift that
/// keeps power sums from cancelling. Zero where the nominal system itself cannot be integrated.
pub(crate) fn nominal_reference(problem: &Problem) -> Vec<f64> {
    let n = problem.system.dof();
    let zero = vec![0.0; problem.schedule.points() * n];
    let values = problem.values_at(&problem.nominal_germ());
    let Ok(model) = model_at(problem, &values) else { return zero };
    integrate_model(&model, problem.schedule).unwrap_or(zero)
}

/// The derived outputs' series along the nominal trajectory `coordinates` (point-major, as
/// [`nominal_reference`] gives it): the reference their power sums are taken about. Zero without a mesh.
pub(crate) fn nominal_derived(problem: &Problem, outputs: &[Output], coordinates: &[f64]) -> Vec<f64> {
    let points = problem.schedule.points();
    let zero = vec![0.0; points * outputs.len()];
    let values = problem.values_at(&problem.nominal_germ());
    let Ok(system) = problem.system.system_at(&values) else { return zero };
    let Some(mesh) = problem.system.mesh(&values, &system) else { return zero };
    let n = problem.system.dof();
    let mut out = Vec::with_capacity(zero.len());
    for j in 0..points {
        let q = &coordinates[j * n..(j + 1) * n];
        out.extend(outputs.iter().map(|o| o.value(Some(&mesh), problem.schedule.level(j), q)));
    }
    out
}

/// `request` checked against the problem (whose nominal system is `nominal`): every output and window must
/// exist; a system without a mesh refuses the gear quantities and drops the contact check.
pub(crate) fn checked_request(
    problem: &Problem,
    request: &Request,
    nominal: &LinearSystem,
) -> Result<Request, SolveError> {
    let mut request = request.clone();
    let values = problem.values_at(&problem.nominal_germ());
    let has_mesh = problem.system.mesh(&values, nominal).is_some();
    if !has_mesh {
        request.contact_window = None;
    }
    let dof = problem.system.dof();
    for output in &request.outputs {
        if output.needs_mesh() && !has_mesh {
            return Err(SolveError::Invalid(format!("{output:?} needs a system with a mesh")));
        }
    }
    for qoi in request.tracked_qois() {
        let label = qoi.label(&[]);
        if qoi.quantity.needs_mesh() && !has_mesh {
            return Err(SolveError::Invalid(format!("{label} needs a system with a mesh")));
        }
        if let crate::uq::qoi::Quantity::Statistic { output: Output::Coordinate(i), .. } = qoi.quantity {
            if i >= dof {
                return Err(SolveError::Invalid(format!("{label}: coordinate {i} does not exist")));
            }
        }
        qoi.window.check(problem.schedule).map_err(|e| SolveError::Invalid(format!("{label}: {e}")))?;
    }
    Ok(request)
}

/// A sample or node whose system could not be built or integrated.
#[derive(Debug, Clone)]
pub(crate) struct Failure {
    /// The sample's or node's index in its run.
    pub index: u64,
    /// The input values there, in the inputs' own units.
    pub values: Vec<f64>,
    /// Why it failed.
    pub reason: String,
}

/// Describes failed samples or nodes: how many, which values, and the range they span.
pub(crate) fn describe_failures(problem: &Problem, failures: &[Failure], total: u64, what: &str) -> String {
    let shown: Vec<String> = failures
        .iter()
        .take(5)
        .map(|f| format!("{what} {} at {}: {}", f.index, problem.describe(&f.values), f.reason))
        .collect();
    let mut ranges = Vec::new();
    for i in 0..problem.inputs.len() {
        let lo = failures.iter().map(|f| f.values[i]).fold(f64::INFINITY, f64::min);
        let hi = failures.iter().map(|f| f.values[i]).fold(f64::NEG_INFINITY, f64::max);
        ranges.push(format!("{} in [{lo:.6}, {hi:.6}]", problem.system.input_name(i)));
    }
    format!(
        "{} of {total} {what}s diverged or could not be integrated ({}); the failing values span {}",
        failures.len(),
        shown.join("; "),
        ranges.join(", ")
    )
}
