//! Runs a validated job spec: builds the gear model, calls [`crate::uq::solve`] once per solver.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use indexmap::IndexMap;

use super::result::{
    AdaptiveResult, ElementResult, JobResult, SeriesResult, SolverResult, StabilityCheck, StabilityResult,
};
use super::spec::{JobSpec, SolverSpec};
use super::sweep_result::PointResult;
use crate::model::{output_by_name, schedule, GearModel, Parameter, ParameterSet, TimeGrid, COORDINATES};
use crate::uq::copula::Copula;
use crate::uq::{self, monte_carlo, Control, Distribution, Method, Problem, SolveError};

/// Why a job did not produce a result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// A solver failed; the message names it.
    #[error("solver {label}: {source}")]
    Solver { label: String, source: SolveError },
    /// The spec cannot be run (it should have been refused by validation).
    #[error("invalid spec: {0}")]
    Invalid(String),
    /// The job was cancelled.
    #[error("cancelled")]
    Cancelled,
    /// A split solver's sample blocks failed or could not be stored; the message says which and why.
    #[error("{0}")]
    Blocks(String),
}

impl RunError {
    /// The job's error for a solver's: a cancel stays a cancel, anything else is named after the solver.
    pub(super) fn of_solver(label: &str, source: SolveError) -> RunError {
        match source {
            SolveError::Cancelled => RunError::Cancelled,
            source => RunError::Solver { label: label.to_string(), source },
        }
    }
}

/// Why a split Monte Carlo solver's blocks gave no moments.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BlockError {
    /// The job was cancelled (or its attempt overtaken) while the blocks ran.
    #[error("cancelled")]
    Cancelled,
    /// A block failed or was lost; the message names the solver, the block and why.
    #[error("{0}")]
    Failed(String),
}

/// Spreads the sample blocks of a large Monte Carlo solver over other workers (other processes, other hosts)
/// and folds their moments and QoI values: how the service splits one run. [`crate::uq::monte_carlo::blocks`] says how many
/// blocks a run has; each is computed by [`run_block`] wherever it is claimed.
pub trait SampleBlocks: Sync {
    /// The moments and QoI values of the `samples`-sample run of solver `solver` (its index in the spec): every
    /// block folded in block order ([`monte_carlo::Block::fold`]), as [`crate::uq::monte_carlo::moments_with`]
    /// folds them, so the result is bitwise that of a one-process run.
    fn fold(&self, solver: usize, samples: u64, control: &dyn Control) -> Result<monte_carlo::Block, BlockError>;
    /// The `points` points of the job's sweep, each computed by [`super::sweep::run_point`] wherever it was
    /// claimed, handed back in point order (progress counts finished points).
    fn points(&self, points: usize, control: &dyn Control) -> Result<Vec<PointResult>, BlockError>;
}

/// Progress and cancellation for a whole job: solvers report their own fraction, this scales it to the job.
pub struct JobControl<'a> {
    /// Called with the job's overall fraction done.
    pub on_progress: &'a (dyn Fn(f64) + Sync),
    /// Set to stop the job.
    pub cancel: &'a AtomicBool,
    /// Where Monte Carlo solvers of more than one block run their blocks; `None` runs them here.
    pub blocks: Option<&'a dyn SampleBlocks>,
}

impl<'a> JobControl<'a> {
    /// Progress and cancellation, every solver run in this process.
    pub fn local(on_progress: &'a (dyn Fn(f64) + Sync), cancel: &'a AtomicBool) -> Self {
        JobControl { on_progress, cancel, blocks: None }
    }
}

struct SolverControl<'a> {
    job: &'a JobControl<'a>,
    start: f64,
    share: f64,
}

impl Control for SolverControl<'_> {
    fn report(&self, fraction: f64) {
        (self.job.on_progress)(self.start + self.share * fraction.clamp(0.0, 1.0));
    }
    fn cancelled(&self) -> bool {
        self.job.cancel.load(Ordering::Relaxed)
    }
}

/// The numerics' view of a spec.
pub struct Prepared {
    /// The gear with its uncertain parameters.
    pub model: GearModel,
    /// One distribution per germ: the parameters' own, or the copula's standard normals.
    pub inputs: Vec<Distribution>,
    /// The Gaussian copula over the model, when the spec has a `correlation`.
    pub copula: Option<Copula<GearModel>>,
    /// Time grid and stiffness schedule.
    pub schedule: crate::dynamics::Schedule,
    /// Coordinate indices to report.
    pub outputs: Vec<usize>,
    /// The derived outputs, quantities and contact check every solver computes besides.
    pub request: uq::qoi::Request,
}

impl Prepared {
    /// The problem the solvers take.
    pub fn problem(&self) -> Problem<'_> {
        let system: &dyn uq::ParametricSystem = match &self.copula {
            Some(copula) => copula,
            None => &self.model,
        };
        Problem { system, inputs: &self.inputs, schedule: &self.schedule, outputs: &self.outputs }
    }
}

/// Builds the model, distributions, schedule and outputs of a validated spec.
pub fn prepare(spec: &JobSpec) -> Result<Prepared, RunError> {
    let mut base = ParameterSet::guerine2015();
    for (name, &value) in &spec.model.parameters {
        let p = Parameter::from_name(name).ok_or_else(|| RunError::Invalid(format!("unknown parameter {name}")))?;
        base.set(p, value);
    }
    let mut uncertain = Vec::new();
    let mut inputs = Vec::new();
    for u in &spec.uncertain {
        let p = Parameter::from_name(&u.parameter)
            .ok_or_else(|| RunError::Invalid(format!("unknown parameter {}", u.parameter)))?;
        let d = u.distribution.distribution();
        base.set(p, d.mean());
        uncertain.push(p);
        inputs.push(d);
    }
    let grid = TimeGrid { mesh_periods: spec.time.mesh_periods, steps_per_period: spec.time.steps_per_period };
    let schedule = schedule(&base, grid);
    let outputs = spec
        .outputs
        .iter()
        .filter(|o| !output_by_name(o).is_some_and(|o| o.needs_mesh()))
        .map(|o| {
            COORDINATES.iter().position(|c| c == o).ok_or_else(|| RunError::Invalid(format!("unknown output {o}")))
        })
        .collect::<Result<_, _>>()?;
    let model = GearModel { base, uncertain, contact: spec.model.contact() };
    let copula = match &spec.correlation {
        Some(r) => Some(
            Copula::new(model.clone(), inputs.clone(), r).map_err(|e| RunError::Invalid(format!("correlation {e}")))?,
        ),
        None => None,
    };
    let inputs = match &copula {
        Some(c) => c.germs(),
        None => inputs,
    };
    let request = super::quantities::request(spec).map_err(RunError::Invalid)?;
    Ok(Prepared { model, inputs, copula, schedule, outputs, request })
}

/// The numerics' method for a solver spec.
pub fn method(solver: &SolverSpec) -> Method {
    match *solver {
        SolverSpec::Pc { order, .. } => Method::Pc { order: order as usize },
        SolverSpec::Mc { samples, seed, sampling, replicates, .. } => match (sampling.sampling(), replicates) {
            (uq::designs::Sampling::Random, _) => Method::MonteCarlo { samples, seed },
            (sampling, replicates) => Method::Replicated {
                sampling,
                samples,
                replicates: replicates.unwrap_or(uq::replicated::DEFAULT_REPLICATES),
                seed,
            },
        },
        SolverSpec::Collocation { nodes, .. } => Method::Collocation { nodes: nodes as usize },
        SolverSpec::Adaptive { tolerance, max_runs, .. } => Method::Adaptive { tolerance, max_runs },
        SolverSpec::Stability { points, sigmas, scheme, .. } => Method::Stability {
            points: points as usize,
            sigmas,
            newmark: scheme == super::spec::StabilityScheme::Newmark,
        },
    }
}

/// A rough relative cost of each solver, to spread the job's progress bar over them.
fn cost(solver: &SolverSpec, dimension: usize) -> f64 {
    match *solver {
        SolverSpec::Pc { order, .. } => {
            (uq::basis::Basis::size(dimension, order as usize) as f64 * 8.0 / 8.0).powi(2) / 4.0 + 1.0
        }
        SolverSpec::Mc { samples, .. } => samples as f64 / 20.0,
        SolverSpec::Collocation { nodes, .. } => 2.0 * (nodes as f64).powi(dimension as i32) / 20.0,
        // A typical adaptive solve spends a few times its initial partition (15^d runs per element).
        SolverSpec::Adaptive { max_runs, .. } => (4.0 * 15f64.powi(dimension as i32) * 8.0).min(max_runs as f64) / 20.0,
        // A monodromy matrix costs about a quarter of a run; the bisections add about half the grid again.
        SolverSpec::Stability { points, .. } => dimension as f64 * points as f64 * 1.5 / 80.0,
    }
}

type DetailFields =
    (Option<Vec<ElementResult>>, Option<AdaptiveResult>, Option<StabilityResult>, Option<Vec<StabilityResult>>);

/// The result fields of a solver's method-specific details.
fn details(d: Option<uq::Details>) -> DetailFields {
    match d {
        None => (None, None, None, None),
        Some(uq::Details::Adaptive(a)) => {
            let elements = a
                .elements
                .iter()
                .map(|e| ElementResult {
                    bounds: e.parameter.iter().map(|&(l, h)| [l, h]).collect(),
                    germ_bounds: e.germ.iter().map(|&(l, h)| [l, h]).collect(),
                    probability: e.probability,
                    indicator: e.indicator,
                    excluded: e.excluded,
                })
                .collect();
            let info = AdaptiveResult {
                converged: a.converged,
                elements: a.elements.len(),
                truncation: a.truncation,
                tail_probability: a.tail_probability,
                excluded_probability: a.excluded_probability,
            };
            (Some(elements), Some(info), None, None)
        }
        Some(uq::Details::Stability(maps)) => {
            let mut all: Vec<StabilityResult> = maps
                .into_iter()
                .map(|m| StabilityResult {
                    parameter: m.parameter,
                    values: m.values,
                    max_multiplier: m.max_multiplier,
                    unstable_intervals: m.unstable_intervals.iter().map(|&(l, h)| [l, h]).collect(),
                    probability_unstable: m.probability_unstable,
                    range: [m.range.0, m.range.1],
                    checks: m
                        .checks
                        .iter()
                        .map(|c| StabilityCheck {
                            value: c.value,
                            multiplier: c.multiplier,
                            newmark_multiplier: c.newmark_multiplier,
                            integrated: c.integrated,
                        })
                        .collect(),
                })
                .collect();
            if all.is_empty() {
                return (None, None, None, None);
            }
            let first = all.remove(0);
            (None, None, Some(first), if all.is_empty() { None } else { Some(all) })
        }
    }
}

/// Runs every solver of a validated spec, in order.
pub fn run_job(spec: &JobSpec, job_id: &str, control: &JobControl) -> Result<JobResult, RunError> {
    if spec.sweep.is_some() {
        return super::sweep::run_sweep(spec, job_id, control);
    }
    let prepared = prepare(spec)?;
    let problem = prepared.problem();
    let costs: Vec<f64> = spec.solvers.iter().map(|s| cost(s, prepared.inputs.len())).collect();
    let total: f64 = costs.iter().sum();
    let mut start = 0.0;
    let mut solvers = Vec::with_capacity(spec.solvers.len());
    for (index, (solver, c)) in spec.solvers.iter().zip(&costs).enumerate() {
        let ctl = SolverControl { job: control, start, share: c / total };
        let began = Instant::now();
        // A split run's blocks hand back their moments and their samples' QoI values.
        let split = match (solver, control.blocks) {
            // Pick-freeze runs in process: its A, B and A_B^i samples go together. So do lhs and sobol designs,
            // whose replicates' spread needs each replicate's moments whole.
            (&SolverSpec::Mc { samples, sampling, .. }, Some(blocks))
                if monte_carlo::blocks(samples) > 1 && !spec.sensitivity && sampling.is_random() =>
            {
                Some((blocks, samples))
            }
            _ => None,
        };
        let request = &super::quantities::for_solver(&prepared.request, solver);
        let mut out = match split {
            Some((blocks, samples)) => match blocks.fold(index, samples, &ctl) {
                Ok(run) => {
                    let mut out = monte_carlo::output_with(&problem, request, &run.moments, Some(&run.values));
                    out.warnings.extend(uq::tail_mass::warnings(&problem, &run.moments));
                    out
                }
                Err(BlockError::Cancelled) => return Err(RunError::Cancelled),
                Err(BlockError::Failed(why)) => return Err(RunError::Blocks(why)),
            },
            None if spec.sensitivity => uq::solve_with_indices(&problem, &method(solver), request, &ctl)
                .map_err(|e| RunError::of_solver(solver.label(), e))?,
            None => uq::solve_with(&problem, &method(solver), request, &ctl)
                .map_err(|e| RunError::of_solver(solver.label(), e))?,
        };
        let elapsed_s = began.elapsed().as_secs_f64();
        start += c / total;
        let (elements, adaptive, stability, stability_others) = details(out.details.take());
        // The spec's outputs in its order: coordinates from the series, the gear quantities (dte, mesh_force,
        // separated) from the derived ones (a solver without series, the stability scan, has neither).
        let (mut coordinates, mut derived) = (out.series.into_iter(), std::mem::take(&mut out.derived).into_iter());
        let series: IndexMap<String, SeriesResult> = spec
            .outputs
            .iter()
            .filter_map(|name| {
                let s = match output_by_name(name) {
                    Some(o) if o.needs_mesh() => derived.next(),
                    _ => coordinates.next(),
                }?;
                let result =
                    SeriesResult { mean: s.mean, std: s.std, mean_stderr: s.mean_stderr, std_stderr: s.std_stderr };
                Some((name.clone(), result))
            })
            .collect();
        let quantities = super::quantities::results(spec, std::mem::take(&mut out.quantities));
        let sensitivity = out.sensitivity.take().map(|s| super::sensitivity::result(spec, s, &mut out.warnings));
        solvers.push(SolverResult {
            label: solver.label().to_string(),
            method: solver.method().to_string(),
            elapsed_s,
            series,
            samples: out.samples,
            error_estimate: out.error_estimate,
            runs: out.runs,
            system_size: out.system_size,
            warnings: out.warnings,
            elements,
            adaptive,
            stability,
            stability_others,
            sensitivity,
            quantities,
            sweep: None,
        });
    }
    (control.on_progress)(1.0);
    Ok(JobResult { job_id: job_id.to_string(), t: prepared.schedule.times(), solvers })
}

/// The moments and QoI values of block `block` of solver `solver` (a Monte Carlo solver) of a validated spec:
/// one batch of a split run, wherever a worker claimed it. Errors name the solver as [`run_job`]'s do.
pub fn run_block(
    spec: &JobSpec,
    solver: usize,
    block: u64,
    control: &dyn Control,
) -> Result<monte_carlo::Block, RunError> {
    let Some(&SolverSpec::Mc { samples, seed, ref label, sampling, .. }) = spec.solvers.get(solver) else {
        return Err(RunError::Invalid(format!("solver {solver} of the spec is not a Monte Carlo solver")));
    };
    if !sampling.is_random() {
        return Err(RunError::Invalid(format!(
            "solver {label} samples a design ({}), which runs whole, not in blocks",
            sampling.sampling().name()
        )));
    }
    let prepared = prepare(spec)?;
    let problem = prepared.problem();
    monte_carlo::block_with(&problem, &prepared.request, samples, block, seed, control)
        .map_err(|e| RunError::of_solver(label, e))
}
