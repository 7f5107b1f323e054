//! The job spec of API.md, as normalised: every default filled in.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A job spec: the gear, the uncertain parameters, the solvers, the outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSpec {
    /// A free-form name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// The preset whose values the model starts from (`guerine2015`).
    pub preset: String,
    /// Overrides of preset values, by the API names of MODEL.md.
    #[schema(value_type = Object)]
    pub model: BTreeMap<String, f64>,
    /// The time grid.
    pub time: TimeSpec,
    /// The uncertain parameters, each with its distribution.
    pub uncertain: Vec<UncertainSpec>,
    /// The solvers to run, each with a unique label.
    pub solvers: Vec<SolverSpec>,
    /// Coordinates to report, in the order of Q.
    pub outputs: Vec<String>,
}

/// The time grid: whole mesh periods, a whole number of steps in each.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TimeSpec {
    /// Number of mesh periods.
    pub mesh_periods: u32,
    /// Steps per mesh period.
    pub steps_per_period: u32,
}

/// One uncertain parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UncertainSpec {
    /// The parameter's API name.
    pub parameter: String,
    /// Its distribution, in the parameter's own units.
    pub distribution: DistributionSpec,
}

/// A distribution of an uncertain parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DistributionSpec {
    /// Gaussian.
    Normal { mean: f64, std: f64 },
    /// Uniform on [low, high].
    Uniform { low: f64, high: f64 },
}

/// A solver with its settings and label.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "method", rename_all = "lowercase", deny_unknown_fields)]
pub enum SolverSpec {
    /// Intrusive Galerkin polynomial chaos.
    Pc { order: u32, label: String },
    /// Monte Carlo.
    Mc { samples: u64, seed: u64, label: String },
    /// Tensor Gauss collocation.
    Collocation { nodes: u32, label: String },
    /// Adaptive multi-element collocation to a relative L2 tolerance, within a run budget.
    Adaptive { tolerance: f64, max_runs: u64, label: String },
    /// Floquet stability scan of each uncertain parameter (no series).
    Stability { points: u32, sigmas: f64, scheme: StabilityScheme, label: String },
}

impl SolverSpec {
    /// The solver's label.
    pub fn label(&self) -> &str {
        match self {
            SolverSpec::Pc { label, .. }
            | SolverSpec::Mc { label, .. }
            | SolverSpec::Collocation { label, .. }
            | SolverSpec::Adaptive { label, .. }
            | SolverSpec::Stability { label, .. } => label,
        }
    }

    /// The method's API name.
    pub fn method(&self) -> &'static str {
        match self {
            SolverSpec::Pc { .. } => "pc",
            SolverSpec::Mc { .. } => "mc",
            SolverSpec::Collocation { .. } => "collocation",
            SolverSpec::Adaptive { .. } => "adaptive",
            SolverSpec::Stability { .. } => "stability",
        }
    }
}

/// Which period map a stability scan uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum StabilityScheme {
    /// Exact matrix exponentials of the continuous model (independent of the time step).
    Exact,
    /// The Newmark scheme's discrete period map (what the time integration of the job does).
    Newmark,
}

/// Sizes past which a job is refused before it is queued.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Limits {
    /// Most time steps in a job's grid.
    pub max_steps: u64,
    /// Most Monte Carlo samples in one solver.
    pub max_samples: u64,
    /// Most sample-steps (samples x steps) summed over a job's Monte Carlo and collocation runs.
    pub max_sample_steps: u64,
    /// Highest PC order.
    pub max_pc_order: u32,
    /// Largest coupled Galerkin system (8 x basis size).
    pub max_galerkin_size: u64,
    /// Most collocation runs (nodes ^ germs) in one solver.
    pub max_collocation_runs: u64,
    /// Most uncertain parameters.
    pub max_uncertain: usize,
    /// Most solvers in one job.
    pub max_solvers: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_steps: 1_000_000,
            max_samples: 10_000_000,
            max_sample_steps: 20_000_000_000,
            max_pc_order: 16,
            max_galerkin_size: 1_600,
            max_collocation_runs: 1_000_000,
            max_uncertain: 6,
            max_solvers: 16,
        }
    }
}
