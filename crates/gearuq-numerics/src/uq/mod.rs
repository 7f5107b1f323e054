//! Uncertainty propagation through a parametric linear system: intrusive polynomial chaos (Galerkin),
//! Monte Carlo, tensor collocation, adaptive multi-element collocation, and a Floquet stability map, on any
//! [`ParametricSystem`].
//!
//! The one entry point the service uses is [`solve`]: a [`Problem`] and a [`Method`] in, a [`SolverOutput`]
//! out. Nothing here does I/O; progress and cancellation go through the caller's [`Control`].

pub mod adaptive;
pub mod basis;
mod chunk_memory;
pub mod collocation;
pub mod copula;
pub mod designs;
pub mod distributions;
pub mod galerkin;
pub mod monte_carlo;
mod pc_draws;
mod pc_quantities;
pub mod qoi;
pub mod quadrature;
pub mod reference;
pub mod replicated;
mod sampling;
pub mod sensitivity;
pub mod special;
pub mod stability;
pub mod statistics;
pub mod sweep;
pub mod tail_mass;
mod with_indices;

#[cfg(test)]
mod collocation_tests;
#[cfg(test)]
mod contact_tests;
#[cfg(test)]
mod test_gear;

pub use with_indices::solve_with_indices;

pub use distributions::Distribution;

use crate::dynamics::{DynamicsError, LinearSystem, Schedule};

/// How smoothly the system depends on one input: polynomial degrees, None where not polynomial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Smoothness {
    /// Degree of M, C, K and F in the input.
    pub matrices: Option<u32>,
    /// Degree of the reference state (and initial state) in the input.
    pub reference: Option<u32>,
}

/// A linear system that depends on some uncertain inputs: what every solver works on.
///
/// The gear implements it; so do the test oscillators, so the solvers are checked against closed forms.
pub trait ParametricSystem: Sync {
    /// Number of uncertain inputs.
    fn dimension(&self) -> usize;
    /// Degrees of freedom of the system at one input value.
    fn dof(&self) -> usize;
    /// The deterministic system at the given input values (in the inputs' own units).
    fn system_at(&self, values: &[f64]) -> Result<LinearSystem, String>;
    /// How smoothly the system depends on input `i` (sets the quadrature the Galerkin projection needs).
    fn smoothness(&self, input: usize) -> Smoothness;
    /// The name of input `i`, for messages.
    fn input_name(&self, input: usize) -> String;
    /// The mesh of the system at `values` (built as `system`), for the gear quantities; None for a system
    /// without one (then `dte`, `mesh_force`, `dynamic_factor` and `contact_loss` are not available).
    fn mesh(&self, values: &[f64], system: &LinearSystem) -> Option<qoi::Mesh> {
        let _ = (values, system);
        None
    }
}

/// Progress reports and cancellation, polled by the solvers.
pub trait Control: Sync {
    /// The fraction of the solver's work done, 0 to 1.
    fn report(&self, fraction: f64);
    /// Whether the caller wants the solver to stop.
    fn cancelled(&self) -> bool;
}

/// A [`Control`] that ignores progress and never cancels.
pub struct Unattended;

impl Control for Unattended {
    fn report(&self, _: f64) {}
    fn cancelled(&self) -> bool {
        false
    }
}

/// A solver and its settings.
#[derive(Debug, Clone, PartialEq)]
pub enum Method {
    /// Intrusive Galerkin polynomial chaos of total order `order`.
    Pc {
        /// The total order of the basis.
        order: usize,
    },
    /// Monte Carlo with `samples` samples from the seeded generator.
    MonteCarlo {
        /// How many samples.
        samples: u64,
        /// The seed of the generator.
        seed: u64,
    },
    /// Monte Carlo on a randomised design (Latin hypercube or scrambled Sobol points): `samples` samples in
    /// `replicates` independent replicates, whose spread gives the standard errors ([`replicated`]).
    Replicated {
        /// The design: [`designs::Sampling::Lhs`] or [`designs::Sampling::Sobol`].
        sampling: designs::Sampling,
        /// How many samples in all (a multiple of `replicates`).
        samples: u64,
        /// How many independent randomisations of the design.
        replicates: u64,
        /// The seed of the randomisations.
        seed: u64,
    },
    /// Tensor Gauss collocation with `nodes` nodes per germ.
    Collocation {
        /// Gauss nodes per germ.
        nodes: usize,
    },
    /// Adaptive multi-element collocation to a relative L2 `tolerance`, within `max_runs` deterministic runs.
    Adaptive {
        /// The relative L2 tolerance.
        tolerance: f64,
        /// The most deterministic runs it may spend.
        max_runs: u64,
    },
    /// Floquet stability scan: `points` grid values per parameter over `+/- sigmas` std (normal) or the support;
    /// the exact period map, or the Newmark scheme's when `newmark`.
    Stability {
        /// Grid values per parameter.
        points: usize,
        /// Half-width of the grid in standard deviations (normal inputs; uniform ones span their support).
        sigmas: f64,
        /// The Newmark scheme's period map instead of the exact one.
        newmark: bool,
    },
}

/// What to solve: the system, its inputs' distributions, the time grid and the coordinates to report.
pub struct Problem<'a> {
    /// The parametric system.
    pub system: &'a dyn ParametricSystem,
    /// One distribution per input.
    pub inputs: &'a [Distribution],
    /// The time grid and stiffness schedule.
    pub schedule: &'a Schedule,
    /// Coordinates (indices into the system's dofs) to report.
    pub outputs: &'a [usize],
}

impl Problem<'_> {
    /// The input values at germ point `xi`.
    pub fn values_at(&self, xi: &[f64]) -> Vec<f64> {
        self.inputs.iter().zip(xi).map(|(d, &x)| d.from_germ(x)).collect()
    }

    /// The germ point of the nominal (reference) run: every germ at its mean (0 for Gaussian and uniform germs).
    pub fn nominal_germ(&self) -> Vec<f64> {
        self.inputs.iter().map(Distribution::germ_mean).collect()
    }

    /// Describes the inputs at a germ point, for messages: `wheel_radius = 1.46`.
    pub fn describe(&self, values: &[f64]) -> String {
        values
            .iter()
            .enumerate()
            .map(|(i, v)| format!("{} = {v:.6}", self.system.input_name(i)))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Mean and standard deviation series of one output coordinate (plus standard errors for Monte Carlo).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Mean at every grid point.
    pub mean: Vec<f64>,
    /// Standard deviation at every grid point.
    pub std: Vec<f64>,
    /// Standard error of the mean (Monte Carlo only).
    pub mean_stderr: Option<Vec<f64>>,
    /// Standard error of the std (Monte Carlo only).
    pub std_stderr: Option<Vec<f64>>,
}

/// What a solver returns.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SolverOutput {
    /// One series per requested output, in the order asked.
    pub series: Vec<Series>,
    /// Number of Monte Carlo samples.
    pub samples: Option<u64>,
    /// Number of deterministic runs (or, for PC, 1 coupled run).
    pub runs: u64,
    /// The solver's own estimate of its relative L2 error (the larger of mean and std).
    pub error_estimate: Option<f64>,
    /// Size of the integrated system (8 (N+1) for PC).
    pub system_size: usize,
    /// Things the user should know about these numbers (e.g. far-tail nodes that grew large).
    pub warnings: Vec<String>,
    /// Method-specific results (adaptive elements, stability maps).
    pub details: Option<Details>,
    /// Sobol indices (when asked for, from the solvers that give them).
    pub sensitivity: Option<Sensitivity>,
    /// One series per derived output asked for ([`qoi::Request::outputs`]), in order.
    pub derived: Vec<Series>,
    /// One distribution per QoI asked for ([`qoi::Request::quantities`]), in order.
    pub quantities: Vec<qoi::Summary>,
    /// `P(contact_loss > 0)` over the request's contact window, where it was checked.
    pub contact_probability: Option<f64>,
}

impl SolverOutput {
    /// Adds the contact-loss warning when `P(contact_loss > 0)` exceeds [`qoi::CONTACT_WARNING`].
    pub fn warn_contact_loss(&mut self) {
        if let Some(p) = self.contact_probability.filter(|&p| p > qoi::CONTACT_WARNING) {
            self.warnings.push(format!(
                "{CONTACT_LOSS_WARNING} P(contact_loss > 0) = {p:.4} over the steady-state window; the linear mesh lets the \
                 mesh force go negative where real teeth would separate, so these numbers are outside the model's \
                 validity (model.mesh_contact = \"backlash\" represents it)"
            ));
        }
    }
}

/// The Sobol indices of a solver's outputs ([`solve_with_indices`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sensitivity {
    /// One per coordinate output, in [`Problem::outputs`] order, aggregated over the grid.
    pub series: Vec<sensitivity::Indices>,
    /// One per derived output of the request ([`qoi::Request::outputs`]), aggregated over the grid.
    pub derived: Vec<sensitivity::Indices>,
    /// One per QoI of the request ([`qoi::Request::quantities`]), in order.
    pub quantities: Vec<sensitivity::Indices>,
}

/// Method-specific results beyond the series.
#[derive(Debug, Clone, PartialEq)]
pub enum Details {
    /// The adaptive solver's partition and bookkeeping.
    Adaptive(adaptive::Details),
    /// One stability map per uncertain parameter.
    Stability(Vec<stability::Map>),
}

/// Why a solver failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// The system could not be built at some input value.
    #[error("the model cannot be built at {at}: {reason}")]
    Model {
        /// The inputs, as `name = value` pairs.
        at: String,
        /// Why the model could not be built.
        reason: String,
    },
    /// The response diverged.
    #[error("{0}")]
    Diverged(String),
    /// The request makes no sense for this problem.
    #[error("{0}")]
    Invalid(String),
    /// Integration failed for another reason.
    #[error("integration failed: {0}")]
    Dynamics(DynamicsError),
    /// The caller cancelled.
    #[error("cancelled")]
    Cancelled,
}

/// Runs one solver on one problem: the narrow entry point the service calls.
pub fn solve(problem: &Problem, method: &Method, control: &dyn Control) -> Result<SolverOutput, SolveError> {
    solve_with(problem, method, &qoi::Request::default(), control)
}

/// [`solve`], with the derived outputs, QoI distributions and contact check of `request` (the stability
/// scan, which integrates no distribution, ignores it).
pub fn solve_with(
    problem: &Problem,
    method: &Method,
    request: &qoi::Request,
    control: &dyn Control,
) -> Result<SolverOutput, SolveError> {
    if problem.inputs.len() != problem.system.dimension() {
        return Err(SolveError::Invalid(format!(
            "{} distributions for {} inputs",
            problem.inputs.len(),
            problem.system.dimension()
        )));
    }
    if let Some(&bad) = problem.outputs.iter().find(|&&o| o >= problem.system.dof()) {
        return Err(SolveError::Invalid(format!("output {bad} does not exist")));
    }
    refuse_linear_only(problem, method)?;
    let mut out = match *method {
        Method::Pc { order } => galerkin::solve_with(problem, request, order, control),
        Method::MonteCarlo { samples, seed } => monte_carlo::solve_with(problem, request, samples, seed, control),
        Method::Replicated { sampling, samples, replicates, seed } => {
            replicated::solve_with(problem, request, sampling, (samples, replicates), seed, control)
        }
        Method::Collocation { nodes } => collocation::solve_with(problem, request, nodes, control),
        Method::Adaptive { tolerance, max_runs } => {
            adaptive::solve_with(problem, request, adaptive::Settings { tolerance, max_runs }, control)
        }
        Method::Stability { points, sigmas, newmark } => {
            stability::solve(problem, stability::Settings { points, sigmas, newmark }, control)
        }
    }?;
    // The warning says the linear mesh is outside its validity where teeth separate; a backlash mesh models
    // the separation (its contact_probability stays in the output).
    if has_backlash(problem) {
        out.warnings.retain(|w| !w.starts_with(CONTACT_LOSS_WARNING));
    }
    Ok(out)
}

/// How the contact-loss warning of [`SolverOutput::warn_contact_loss`] begins.
const CONTACT_LOSS_WARNING: &str = "contact loss:";

/// Whether the problem's mesh has backlash (its nominal system's [`qoi::Mesh`] says so).
pub fn has_backlash(problem: &Problem) -> bool {
    let values = problem.values_at(&problem.nominal_germ());
    let Ok(system) = problem.system.system_at(&values) else { return false };
    problem.system.mesh(&values, &system).is_some_and(|m| m.backlash.is_some())
}

/// Refuses `pc` and `stability`, which analyse the linear mesh, for a backlash mesh.
pub(crate) fn refuse_linear_only(problem: &Problem, method: &Method) -> Result<(), SolveError> {
    if matches!(method, Method::Pc { .. } | Method::Stability { .. }) && has_backlash(problem) {
        return Err(SolveError::Invalid(LinearOnly(method).to_string()));
    }
    Ok(())
}

/// The refusal of a linear-model method (`pc`, `stability`) for a backlash mesh, naming the ones that apply.
struct LinearOnly<'a>(&'a Method);

impl std::fmt::Display for LinearOnly<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            Method::Pc { .. } => f.write_str(
                "intrusive pc needs the linear mesh: the backlash mesh's force has no exact Galerkin projection; \
                 mc, collocation and adaptive apply to it",
            ),
            _ => f.write_str(
                "the stability scan is a Floquet analysis of the linear mesh, which a backlash mesh is not; \
                 mc, collocation and adaptive apply to it",
            ),
        }
    }
}

/// Relative L2 distance between two series sets, the larger over mean and std and over outputs.
pub fn relative_l2(a: &[Series], b: &[Series]) -> f64 {
    fn rel(x: &[f64], y: &[f64]) -> f64 {
        let num: f64 = x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
        let den: f64 = y.iter().map(|b| b * b).sum();
        if den == 0.0 {
            if num == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        } else {
            (num / den).sqrt()
        }
    }
    a.iter().zip(b).map(|(s, t)| rel(&s.mean, &t.mean).max(rel(&s.std, &t.std))).fold(0.0, f64::max)
}

/// Builds the system at `values`, turning a model error into a [`SolveError`] that names the point.
pub(crate) fn system_at(problem: &Problem, values: &[f64]) -> Result<LinearSystem, SolveError> {
    problem.system.system_at(values).map_err(|reason| SolveError::Model { at: problem.describe(values), reason })
}
